//! Experience Assembling against a brute-force reference implementation on random data: the
//! same assembled rows, in the same order, bit for bit. The reference scans every stored row
//! for every query (no index), follows the definition in the crate docs literally, and shares
//! with the buffer only the seeded order in which a source's rows are tried. Achieved vectors
//! may be shorter than references (`achieved_dim < ref_dim`): they are compared with the first
//! `achieved_dim` components of each agent's reference, and relabelling copies whole references.

mod common;
use common::*;
use ea_buffer::{
    source_order, Buffer, Dims, EaConfig, Layout, MatchMode, Norm, RewardFn, RewardKind, Row,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;

/// The assembled rows the definition prescribes for `sources` (sorted), given the stored real
/// rows.
fn reference_assembly(
    d: &Dims,
    cfg: &EaConfig,
    seed: u64,
    real: &[Row],
    sources: &[u64],
) -> Vec<Row> {
    let mut eps: BTreeMap<u64, Vec<&Row>> = BTreeMap::new();
    for r in real {
        eps.entry(r.episode).or_default().push(r);
    }
    for v in eps.values_mut() {
        v.sort_by_key(|r| r.step);
    }
    // consecutive stored steps ending at each row
    let run = |v: &Vec<&Row>, i: usize| {
        let mut k = i;
        while k > 0 && v[k - 1].step + 1 == v[k].step {
            k -= 1;
        }
        i - k + 1
    };
    let (n, rd, ad) = (d.num_agents, d.ref_dim, d.achieved_dim);
    // the matched part of a reference: each agent's first `achieved_dim` components
    let prefix = |v: &[f64], agents: &[usize]| -> Vec<f64> {
        agents
            .iter()
            .flat_map(|&k| v[k * rd..k * rd + ad].iter().copied())
            .collect()
    };
    let cap = cfg.max_segment_len.unwrap_or(usize::MAX);
    let mut out = vec![];
    for &ep in sources {
        let Some(rows_i) = eps.get(&ep) else { continue };
        let mut found = 0;
        'outer: for pos in source_order(seed, ep, rows_i.len()) {
            let a = rows_i[pos];
            let agents: Vec<Option<usize>> = match cfg.match_mode {
                MatchMode::Joint => vec![None],
                MatchMode::PerAgent => (0..n).map(Some).collect(),
            };
            for agent in agents {
                if found >= cfg.matches_per_trajectory {
                    break 'outer;
                }
                let ks: Vec<usize> = match agent {
                    None => (0..n).collect(),
                    Some(k) => vec![k],
                };
                let key: Vec<f64> = ks
                    .iter()
                    .flat_map(|&k| a.next_achieved[k * ad..(k + 1) * ad].iter().copied())
                    .collect();
                let mut best: Option<(f64, u64, u32, usize, usize)> = None;
                for (&ej, rows_j) in &eps {
                    if ej == ep {
                        continue;
                    }
                    for (pb, b) in rows_j.iter().enumerate() {
                        let dist = cfg.norm.dist(&key, &prefix(&b.next_reference, &ks));
                        if dist > cfg.tolerance {
                            continue;
                        }
                        let m = run(rows_i, pos).min(run(rows_j, pb)).min(cap);
                        if m < cfg.min_segment_len {
                            continue;
                        }
                        let c = (dist, ej, b.step, pb, m);
                        if best.is_none_or(|x| (c.0, c.1, c.2) < (x.0, x.1, x.2)) {
                            best = Some(c);
                        }
                    }
                }
                let Some((_, ej, _, pb, m)) = best else {
                    continue;
                };
                let rows_j = &eps[&ej];
                for t in 0..m {
                    let src = rows_i[pos + 1 - m + t];
                    let rf = rows_j[pb + 1 - m + t];
                    let mut row = src.clone();
                    let mut mask = 0;
                    for &k in &ks {
                        let s = k * rd..(k + 1) * rd;
                        row.reference[s.clone()].copy_from_slice(&rf.reference[s.clone()]);
                        row.next_reference[s.clone()].copy_from_slice(&rf.next_reference[s]);
                        row.reward[k] = cfg.reward.reward(
                            &src.next_achieved[k * ad..(k + 1) * ad],
                            &rf.next_reference[k * rd..k * rd + ad],
                        ) as f32;
                        mask |= 1 << k;
                    }
                    row.flags = (src.flags & 3) | 4 | (mask << 8);
                    row.ref_episode = ej;
                    row.ref_step = rf.step;
                    out.push(row);
                }
                found += 1;
            }
        }
    }
    out
}

fn quantized(rng: &mut ChaCha8Rng, w: usize) -> Vec<f64> {
    (0..w)
        .map(|_| rng.random_range(0..7) as f64 * 0.05)
        .collect()
}

fn add_episode(b: &Buffer, d: &Dims, rng: &mut ChaCha8Rng, ep: u64, len: u64, rf: &RewardFn) {
    let mut x = Batch::new(true);
    let (ja, jr) = (d.joint_achieved(), d.joint_ref());
    let mut ach = quantized(rng, ja);
    let mut rf_v = quantized(rng, jr);
    for step in 0..len {
        let na = quantized(rng, ja);
        let nr = quantized(rng, jr);
        let rv = RefVals {
            achieved: ach.clone(),
            reference: rf_v.clone(),
            next_achieved: na.clone(),
            next_reference: nr.clone(),
        };
        x.push(d, ep, step, &rv, false, false, rf);
        ach = na;
        rf_v = nr;
    }
    // add in a few batches
    let mut i = 0;
    while i < x.len() {
        let k = rng.random_range(1..=4).min(x.len() - i);
        let part = slice(&x, d, i, k);
        b.add(&part.t()).unwrap();
        i += k;
    }
}

fn slice(x: &Batch, d: &Dims, i: usize, k: usize) -> Batch {
    let n = d.num_agents;
    let s = |v: &Vec<f64>, w: usize| v[i * w..(i + k) * w].to_vec();
    Batch {
        obs: s(&x.obs, n * d.obs_dim),
        achieved: s(&x.achieved, d.joint_achieved()),
        reference: s(&x.reference, d.joint_ref()),
        dyn_state: s(&x.dyn_state, d.dyn_dim),
        action: s(&x.action, n * d.act_dim),
        reward: s(&x.reward, n),
        next_obs: s(&x.next_obs, n * d.obs_dim),
        next_achieved: s(&x.next_achieved, d.joint_achieved()),
        next_reference: s(&x.next_reference, d.joint_ref()),
        next_dyn_state: s(&x.next_dyn_state, d.dyn_dim),
        terminated: x.terminated[i..i + k].to_vec(),
        truncated: x.truncated[i..i + k].to_vec(),
        episode: x.episode[i..i + k].to_vec(),
        step: x.step[i..i + k].to_vec(),
        with_reward: true,
    }
}

fn real_rows(b: &Buffer) -> Vec<Row> {
    b.snapshot()
        .into_iter()
        .filter(|r| !r.0)
        .map(|r| r.2)
        .collect()
}

fn assembled(b: &Buffer) -> Vec<Row> {
    let mut v: Vec<_> = b.snapshot().into_iter().filter(|r| r.0).collect();
    v.sort_by_key(|r| r.1);
    v.into_iter().map(|r| r.2).collect()
}

#[test]
fn assembly_equals_brute_force_on_random_data() {
    let mut total_rows = 0;
    let mut preview_rows = 0;
    for case in 0..60u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(case);
        // achieved_dim < ref_dim in most cases (a reference with a preview), = in the rest
        let ref_dim = rng.random_range(1..=3);
        let d = Dims {
            num_agents: rng.random_range(1..=3),
            obs_dim: 2,
            ref_dim,
            achieved_dim: rng.random_range(1..=ref_dim.min(2)),
            dyn_dim: rng.random_range(0..=2),
            act_dim: 1,
        };
        let rf = RewardFn::new(
            if rng.random_bool(0.5) {
                RewardKind::L1
            } else {
                RewardKind::L2
            },
            rng.random_range(0.5..2.0),
        )
        .unwrap();
        let cfg = EaConfig {
            tolerance: [0.03, 0.05, 0.08][rng.random_range(0..3)],
            norm: [Norm::L1, Norm::L2, Norm::Linf][rng.random_range(0..3)],
            match_mode: if rng.random_bool(0.5) {
                MatchMode::Joint
            } else {
                MatchMode::PerAgent
            },
            matches_per_trajectory: rng.random_range(1..=5),
            max_segment_len: if rng.random_bool(0.5) {
                None
            } else {
                Some(rng.random_range(1..=5))
            },
            min_segment_len: rng.random_range(1..=2),
            max_assembled_share: 0.9,
            batch_assembled_fraction: None,
            reward: rf,
            ..Default::default()
        };
        let cfg = EaConfig {
            max_segment_len: cfg.max_segment_len.map(|m| m.max(cfg.min_segment_len)),
            ..cfg
        };
        let real_cap = rng.random_range(40..120);
        let layout = if case % 2 == 0 {
            Layout::Columns
        } else {
            Layout::Rows
        };
        let b = Buffer::with_layout(real_cap * 10, d, cfg, case, layout).unwrap();
        assert!(b.capacity_real() >= real_cap);
        let mut expected = vec![];
        let mut next_ep = 0u64;
        // two phases: some episodes, a pass over part of them; more episodes (overwriting the
        // oldest rows), a pass over the rest
        let mut pending: Vec<u64> = vec![];
        for phase in 0..2 {
            for _ in 0..rng.random_range(4..9) {
                let len = rng.random_range(1..16);
                add_episode(&b, &d, &mut rng, next_ep, len, &rf);
                pending.push(next_ep);
                next_ep += 1;
            }
            let (now, later): (Vec<u64>, Vec<u64>) = if phase == 0 {
                pending.iter().partition(|_| rng.random_bool(0.6))
            } else {
                (pending.clone(), vec![])
            };
            b.end_episode(&now);
            let mut sources = now.clone();
            sources.sort_unstable();
            let real = real_rows(&b);
            expected.extend(reference_assembly(&d, &cfg, case, &real, &sources));
            let rep = b.assemble();
            b.check_index().unwrap();
            assert_eq!(rep.segments_aborted, 0);
            pending = later;
        }
        let got = assembled(&b);
        assert!(
            expected.len() <= b.capacity_assembled(),
            "case {case}: test sized too small"
        );
        assert_eq!(got.len(), expected.len(), "case {case}: {cfg:?}");
        for (i, (g, e)) in got.iter().zip(&expected).enumerate() {
            assert_eq!(g, e, "case {case}, assembled row {i}");
        }
        total_rows += got.len();
        if d.achieved_dim < d.ref_dim {
            preview_rows += got.len();
        }
    }
    assert!(
        preview_rows > 200,
        "the random cases must exercise achieved_dim < ref_dim (got {preview_rows} rows)"
    );
    assert!(
        total_rows > 500,
        "the random cases must exercise assembly (got {total_rows} rows)"
    );
}
