//! Stress: 4 writer threads, 2 sampler threads and the background assembler, for a few
//! seconds. Every row carries a checksum (in `dyn_state[0]`) and every value of it is a known
//! function of (episode, step) — of (ref_episode, ref_step) for relabelled references — so a
//! sampler checks each sampled row completely: a torn, mixed or corrupted row fails the test.
//! At the end no row is lost: the ring holds exactly the last `capacity_real` tickets.

mod common;
use common::*;
use ea_buffer::{Buffer, Dims, EaConfig, Layout, RewardFn, SampleOut};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

const D: Dims = Dims {
    num_agents: 3,
    obs_dim: 2,
    ref_dim: 1,
    achieved_dim: 1,
    dyn_dim: 2,
    act_dim: 1,
};
const LEN: u64 = 40;

/// Reference-space values: a few levels, so that references of one episode match what others
/// achieved.
fn refs(ep: u64, step: u64) -> RefVals {
    let lvl = |f: u64, s: u64| {
        (0..3)
            .map(|k| ((ep * 7 + s * 3 + f + k as u64) % 6) as f64 * 0.125)
            .collect::<Vec<_>>()
    };
    RefVals {
        achieved: lvl(0, step),
        reference: lvl(1, step),
        next_achieved: lvl(0, step + 1),
        next_reference: lvl(1, step + 1),
    }
}

fn checksum(ep: u64, step: u64) -> f64 {
    ((ep.wrapping_mul(2654435761) ^ step.wrapping_mul(40503)) % 65536) as f64
}

fn episode_batch(ep: u64, from: u64, to: u64, rf: &RewardFn) -> Batch {
    let mut x = Batch::new(true);
    for s in from..to {
        x.push(&D, ep, s, &refs(ep, s), false, s == LEN - 1, rf);
        x.dyn_state[(s - from) as usize * 2] = checksum(ep, s);
    }
    x
}

struct Sampled {
    obs: Vec<f32>,
    achieved: Vec<f32>,
    reference: Vec<f32>,
    dyn_state: Vec<f32>,
    action: Vec<f32>,
    reward: Vec<f32>,
    next_obs: Vec<f32>,
    next_achieved: Vec<f32>,
    next_reference: Vec<f32>,
    truncated: Vec<bool>,
    assembled: Vec<bool>,
    relabelled: Vec<bool>,
    episode: Vec<i64>,
    step: Vec<i64>,
    ref_episode: Vec<i64>,
    ref_step: Vec<i64>,
}

fn verify(s: &Sampled, i: usize, rf: &RewardFn) -> Result<(), String> {
    let (ep, st) = (s.episode[i] as u64, s.step[i] as u64);
    let (rep, rst) = (s.ref_episode[i] as u64, s.ref_step[i] as u64);
    let e = |what: &str| Err(format!("row {i} ({ep}, {st}) ref ({rep}, {rst}): {what}"));
    if s.dyn_state[i * 2] as f64 != checksum(ep, st) {
        return e("checksum");
    }
    let f32s = |v: &[f32], w: usize, field: u64| {
        (0..w).all(|k| v[i * w + k] == val(ep, st, field, k) as f32)
    };
    if !(f32s(&s.obs, 6, 1) && f32s(&s.action, 3, 3) && f32s(&s.next_obs, 6, 4))
        || s.dyn_state[i * 2 + 1] != val(ep, st, 2, 1) as f32
    {
        return e("body");
    }
    let own = refs(ep, st);
    let other = refs(rep, rst);
    for k in 0..3 {
        if s.achieved[i * 3 + k] != own.achieved[k] as f32
            || s.next_achieved[i * 3 + k] != own.next_achieved[k] as f32
        {
            return e("achieved");
        }
        let relab = s.relabelled[i * 3 + k];
        if relab != s.assembled[i] {
            return e("relabelled flag (joint mode relabels every agent)");
        }
        let src = if relab { &other } else { &own };
        if s.reference[i * 3 + k] != src.reference[k] as f32
            || s.next_reference[i * 3 + k] != src.next_reference[k] as f32
        {
            return e("reference");
        }
        let want = rf.reward(&own.next_achieved[k..k + 1], &src.next_reference[k..k + 1]) as f32;
        if s.reward[i * 3 + k] != want {
            return e("reward");
        }
    }
    if !s.assembled[i] && (rep, rst) != (ep, st) {
        return e("ref of a real row");
    }
    if s.truncated[i] != (st == LEN - 1) {
        return e("truncated flag");
    }
    Ok(())
}

fn stress(capacity: usize, layout: Layout, seconds: f64, interval_ms: u64) -> (u64, u64, u64) {
    let rf = RewardFn::default();
    let cfg = EaConfig {
        tolerance: 0.01,
        matches_per_trajectory: 3,
        max_segment_len: Some(8),
        ..Default::default()
    };
    let b = Arc::new(Buffer::with_layout(capacity, D, cfg, 1, layout).unwrap());
    b.start_assembler(Duration::from_millis(interval_ms))
        .unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let written = Arc::new(AtomicU64::new(0));
    let checked = Arc::new(AtomicU64::new(0));
    let checked_asm = Arc::new(AtomicU64::new(0));
    let mut hs = vec![];
    for w in 0..4u64 {
        let (b, stop, written) = (b.clone(), stop.clone(), written.clone());
        hs.push(std::thread::spawn(move || {
            let mut rng = ChaCha8Rng::seed_from_u64(w);
            let mut e = 0u64;
            while !stop.load(Ordering::Relaxed) {
                let ep = w * 1_000_000 + e;
                let mut s = 0;
                while s < LEN {
                    let k = rng.random_range(1..=12).min(LEN - s);
                    b.add(&episode_batch(ep, s, s + k, &rf).t()).unwrap();
                    written.fetch_add(k, Ordering::Relaxed);
                    s += k;
                }
                if rng.random_bool(0.5) {
                    b.end_episode(&[ep]); // also ended by its truncated last row
                }
                e += 1;
            }
        }));
    }
    for r in 0..2u64 {
        let (b, stop, checked, checked_asm) = (
            b.clone(),
            stop.clone(),
            checked.clone(),
            checked_asm.clone(),
        );
        hs.push(std::thread::spawn(move || {
            let n = 64;
            let mut rng = ChaCha8Rng::seed_from_u64(100 + r);
            while !stop.load(Ordering::Relaxed) {
                if b.is_empty() {
                    std::thread::yield_now();
                    continue;
                }
                let mut s = Sampled {
                    obs: vec![0.0; n * 6],
                    achieved: vec![0.0; n * 3],
                    reference: vec![0.0; n * 3],
                    dyn_state: vec![0.0; n * 2],
                    action: vec![0.0; n * 3],
                    reward: vec![0.0; n * 3],
                    next_obs: vec![0.0; n * 6],
                    next_achieved: vec![0.0; n * 3],
                    next_reference: vec![0.0; n * 3],
                    truncated: vec![false; n],
                    assembled: vec![false; n],
                    relabelled: vec![false; n * 3],
                    episode: vec![0; n],
                    step: vec![0; n],
                    ref_episode: vec![0; n],
                    ref_step: vec![0; n],
                };
                let frac = [None, Some(0.5), Some(0.0)][rng.random_range(0..3)];
                let mut o = SampleOut {
                    obs: Some(&mut s.obs),
                    achieved: Some(&mut s.achieved),
                    reference: Some(&mut s.reference),
                    dyn_state: Some(&mut s.dyn_state),
                    action: Some(&mut s.action),
                    reward: Some(&mut s.reward),
                    next_obs: Some(&mut s.next_obs),
                    next_achieved: Some(&mut s.next_achieved),
                    next_reference: Some(&mut s.next_reference),
                    truncated: Some(&mut s.truncated),
                    assembled: Some(&mut s.assembled),
                    relabelled: Some(&mut s.relabelled),
                    episode: Some(&mut s.episode),
                    step: Some(&mut s.step),
                    ref_episode: Some(&mut s.ref_episode),
                    ref_step: Some(&mut s.ref_step),
                    ..Default::default()
                };
                b.sample(n, frac, true, &mut o).unwrap();
                for i in 0..n {
                    if let Err(m) = verify(&s, i, &rf) {
                        panic!("corrupted sample: {m}");
                    }
                }
                checked.fetch_add(n as u64, Ordering::Relaxed);
                checked_asm.fetch_add(
                    s.assembled.iter().filter(|&&a| a).count() as u64,
                    Ordering::Relaxed,
                );
            }
        }));
    }
    // A roomy ring runs on (60 s at most) until a sampler has read an assembled row: on a
    // loaded machine, or under qemu, the assembler's first matches can come after `seconds`
    // (a qemu-aarch64 run once had none within 21.5 s).
    let roomy = capacity >= 1 << 10;
    let t0 = Instant::now();
    while t0.elapsed().as_secs_f64() < seconds
        || (roomy
            && checked_asm.load(Ordering::Relaxed) == 0
            && t0.elapsed().as_secs_f64() < seconds + 60.0)
    {
        std::thread::sleep(Duration::from_millis(20));
    }
    stop.store(true, Ordering::Relaxed);
    for h in hs {
        h.join().expect("a stress thread failed");
    }
    b.stop_assembler().unwrap();
    // nothing lost: every written row was counted, and the ring holds the last tickets
    let total = written.load(Ordering::Relaxed);
    let st = b.stats();
    assert_eq!(st.rows_added_total, total);
    let real_cap = b.capacity_real() as u64;
    let mut tickets: Vec<u64> = b
        .snapshot()
        .into_iter()
        .filter(|r| !r.0)
        .map(|r| r.1)
        .collect();
    tickets.sort_unstable();
    let want: Vec<u64> = (total.saturating_sub(real_cap)..total).collect();
    assert_eq!(tickets, want);
    b.assemble();
    b.check_index().unwrap();
    assert!(st.asm.passes > 0);
    (
        checked.load(Ordering::Relaxed),
        checked_asm.load(Ordering::Relaxed),
        st.asm.rows_assembled_total,
    )
}

#[test]
fn four_writers_two_samplers_and_the_assembler() {
    // a roomy ring: assembly finds matches while rows are written and sampled
    let (checked, checked_asm, assembled) = stress(1 << 14, Layout::Columns, 1.5, 2);
    eprintln!("large ring: {checked} rows verified ({checked_asm} assembled), {assembled} assembled in total");
    assert!(checked > 10_000 && checked_asm > 0 && assembled > 0);
    // a tiny ring that writers lap while others write and samplers read the same slots
    let (checked, _, _) = stress(48, Layout::Columns, 1.0, 1);
    eprintln!("tiny ring: {checked} rows verified");
    assert!(checked > 1_000);
    // the row-record layout, roomy then tiny
    let (checked, checked_asm, _) = stress(1 << 14, Layout::Rows, 1.0, 2);
    eprintln!("rows layout, large ring: {checked} rows verified ({checked_asm} assembled)");
    assert!(checked > 10_000 && checked_asm > 0);
    let (checked, _, _) = stress(48, Layout::Rows, 0.5, 1);
    eprintln!("rows layout, tiny ring: {checked} rows verified");
    assert!(checked > 1_000);
}
