//! Times `Buffer::sample(256)` in Rust (no Python), all fields, at several capacities.
//! Run: `cargo run --release -p ea_buffer --example sample_speed`
use ea_buffer::{Buffer, Dims, EaConfig, Layout, SampleOut, Transitions};
use std::time::Instant;

fn main() {
    let d = Dims {
        num_agents: 3,
        obs_dim: 2,
        ref_dim: 1,
        achieved_dim: 1,
        dyn_dim: 6,
        act_dim: 1,
    };
    let caps: Vec<usize> = std::env::var("CAPS")
        .map(|s| s.split(',').map(|x| x.parse().unwrap()).collect())
        .unwrap_or(vec![10_000, 100_000, 1_000_000]);
    for (cap, layout) in caps
        .iter()
        .flat_map(|&c| [(c, Layout::Columns), (c, Layout::Rows)])
    {
        let b = Buffer::with_layout(cap, d, EaConfig::disabled(), 0, layout).unwrap();
        let n = 1_000.min(cap);
        let v = |w: usize| {
            (0..n * w)
                .map(|i| (i % 97) as f64 * 0.01)
                .collect::<Vec<f64>>()
        };
        let (o, r, dy, a, rw) = (v(6), v(3), v(6), v(3), v(3));
        let fl = vec![false; n];
        let ep: Vec<u64> = (0..n as u64).collect();
        let t = Transitions {
            obs: &o,
            achieved: &r,
            reference: &r,
            dyn_state: &dy,
            action: &a,
            reward: Some(&rw),
            next_obs: &o,
            next_achieved: &r,
            next_reference: &r,
            next_dyn_state: &dy,
            terminated: &fl,
            truncated: &fl,
            episode: &ep,
            step: &ep,
        };
        let t0 = Instant::now();
        for _ in 0..cap / n {
            b.add(&t).unwrap();
        }
        let add_s = t0.elapsed().as_secs_f64();
        let bs = 256;
        let mut f6 = vec![0f32; bs * 6];
        let mut f6b = vec![0f32; bs * 6];
        let mut f6c = vec![0f32; bs * 6];
        let mut f6d = vec![0f32; bs * 6];
        let mut f6e = vec![0f32; bs * 6];
        let mut f6f = vec![0f32; bs * 6];
        let mut f3: Vec<Vec<f32>> = (0..6).map(|_| vec![0f32; bs * 3]).collect();
        let mut bools: Vec<Vec<bool>> = (0..3).map(|_| vec![false; bs]).collect();
        let mut ints: Vec<Vec<i64>> = (0..2).map(|_| vec![0; bs]).collect();
        let iters = 20_000;
        let t0 = Instant::now();
        for _ in 0..iters {
            let [a3, b3, c3, d3, e3, g3] = &mut f3[..] else {
                unreachable!()
            };
            let [t1, t2, t3] = &mut bools[..] else {
                unreachable!()
            };
            let [i1, i2] = &mut ints[..] else {
                unreachable!()
            };
            let mut out = SampleOut {
                obs: Some(&mut f6),
                next_obs: Some(&mut f6b),
                dyn_state: Some(&mut f6c),
                next_dyn_state: Some(&mut f6d),
                achieved: Some(a3),
                reference: Some(b3),
                next_achieved: Some(c3),
                next_reference: Some(d3),
                action: Some(e3),
                reward: Some(g3),
                terminated: Some(t1),
                truncated: Some(t2),
                assembled: Some(t3),
                episode: Some(i1),
                step: Some(i2),
                ..Default::default()
            };
            b.sample(bs, None, true, &mut out).unwrap();
        }
        let _ = (&mut f6e, &mut f6f);
        println!(
            "capacity {cap}: add {:.0} rows/s (batches of 10k), sample(256) {:.2} us",
            cap as f64 / add_s,
            t0.elapsed().as_secs_f64() / iters as f64 * 1e6
        );
    }
}
