//! Ring semantics, episode bookkeeping and the index, against a brute-force model over random
//! operation sequences (proptest).

mod common;
use common::*;
use ea_buffer::{Buffer, Dims, EaConfig, Layout, MatchMode, RewardFn, SampleOut};
use proptest::prelude::*;
use std::collections::{BTreeMap, BTreeSet, HashMap};

#[derive(Debug, Clone)]
enum Op {
    /// Add `n` rows to episode slot `e` (0..4), repeating a step with `dup`, ending with `end`.
    Add {
        e: usize,
        n: usize,
        dup: bool,
        end: bool,
    },
    End {
        e: usize,
    },
    /// Start a fresh episode in slot `e`.
    Fresh {
        e: usize,
    },
    Assemble,
    Index,
    Sample {
        n: usize,
    },
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        6 => (0..4usize, 1..9usize, proptest::bool::weighted(0.1), proptest::bool::weighted(0.1))
            .prop_map(|(e, n, dup, end)| Op::Add { e, n, dup, end }),
        1 => (0..4usize).prop_map(|e| Op::End { e }),
        1 => (0..4usize).prop_map(|e| Op::Fresh { e }),
        2 => Just(Op::Assemble),
        1 => Just(Op::Index),
        1 => (1..40usize).prop_map(|n| Op::Sample { n }),
    ]
}

fn rv(d: &Dims, ep: u64, step: u64) -> RefVals {
    // coarse values so that assembly finds matches too
    let f = |field: u64, w: usize| {
        (0..w)
            .map(|k| (val(ep, step, field, k).abs() * 64.0).round() % 5.0 * 0.1)
            .collect::<Vec<_>>()
    };
    let (wa, wr) = (d.joint_achieved(), d.joint_ref());
    RefVals {
        achieved: f(10, wa),
        reference: f(11, wr),
        next_achieved: f(12, wa),
        next_reference: f(13, wr),
    }
}

/// (ticket, episode, step, ended-flag row)
type MRow = (u64, u64, u64, bool);

fn run(ops: Vec<Op>, cap: usize, per_agent: bool, rows: bool) -> Result<(), TestCaseError> {
    let d = Dims {
        num_agents: 2,
        obs_dim: 2,
        ref_dim: 1,
        achieved_dim: 1,
        dyn_dim: 1,
        act_dim: 1,
    };
    let rf = RewardFn::default();
    let cfg = EaConfig {
        tolerance: 0.05,
        match_mode: if per_agent {
            MatchMode::PerAgent
        } else {
            MatchMode::Joint
        },
        ..Default::default()
    };
    let layout = if rows { Layout::Rows } else { Layout::Columns };
    let b = Buffer::with_layout(cap, d, cfg, 7, layout).unwrap();
    let real_cap = b.capacity_real();
    let mut model: Vec<MRow> = vec![];
    let mut next_ticket = 0u64;
    let mut ep_of_slot = [0u64, 1, 2, 3];
    let mut next_ep = 4u64;
    let mut steps: HashMap<u64, u64> = HashMap::new();
    for op in ops {
        match op.clone() {
            Op::Add { e, n, dup, end } => {
                let ep = ep_of_slot[e];
                let mut x = Batch::new(true);
                for i in 0..n {
                    let s = steps.entry(ep).or_insert(0);
                    let step = if dup && i == 0 && *s > 0 { *s - 1 } else { *s };
                    *s = step + 1;
                    let last = end && i == n - 1;
                    x.push(&d, ep, step, &rv(&d, ep, step), last, false, &rf);
                    model.push((next_ticket, ep, step, last));
                    next_ticket += 1;
                }
                prop_assert_eq!(b.add(&x.t()).unwrap(), next_ticket - n as u64);
            }
            Op::End { e } => b.end_episode(&[ep_of_slot[e]]),
            Op::Fresh { e } => {
                ep_of_slot[e] = next_ep;
                next_ep += 1;
            }
            Op::Assemble => {
                b.assemble();
            }
            Op::Index => {
                b.index_now();
            }
            Op::Sample { n } => {
                let mut ep = vec![0i64; n];
                let mut st = vec![0i64; n];
                let mut obs = vec![0f32; n * 4];
                let mut out = SampleOut {
                    episode: Some(&mut ep),
                    step: Some(&mut st),
                    obs: Some(&mut obs),
                    ..Default::default()
                };
                match b.sample(n, None, true, &mut out) {
                    Ok(()) => {
                        for i in 0..n {
                            prop_assert_eq!(
                                obs[i * 4] as f64,
                                val(ep[i] as u64, st[i] as u64, 1, 0) as f32 as f64
                            );
                        }
                    }
                    Err(_) => prop_assert!(b.is_empty()),
                }
            }
        }
        // ring semantics: the real rows are exactly the last `real_cap` tickets
        let lo = model.len().saturating_sub(real_cap);
        let stored = &model[lo..];
        prop_assert_eq!(b.len_real(), stored.len());
        let mut snap: Vec<(u64, u64, u64)> = b
            .snapshot()
            .into_iter()
            .filter(|r| !r.0)
            .map(|r| {
                check_row_body(&d, &r.2).unwrap();
                (r.1, r.2.episode, r.2.step as u64)
            })
            .collect();
        snap.sort_unstable();
        let want: Vec<(u64, u64, u64)> = stored.iter().map(|r| (r.0, r.1, r.2)).collect();
        prop_assert_eq!(&snap, &want);
        if matches!(op, Op::Assemble | Op::Index) {
            check_index(&b, &model, real_cap)?;
        }
    }
    b.index_now();
    check_index(&b, &model, real_cap)?;
    // every assembled row is a relabelled copy of a stored-or-overwritten real row
    for (asm, _, r) in b.snapshot() {
        if asm {
            prop_assert!(r.assembled());
            check_row_body(&d, &r).map_err(TestCaseError::fail)?;
        }
    }
    Ok(())
}

/// After catching up, the index holds exactly the stored rows minus the losers of repeated
/// (episode, step) pairs, and each episode's table holds its rows.
fn check_index(b: &Buffer, model: &[MRow], real_cap: usize) -> Result<(), TestCaseError> {
    b.check_index().map_err(TestCaseError::fail)?;
    let lo = model.len().saturating_sub(real_cap);
    let mut newest: BTreeMap<(u64, u64), u64> = BTreeMap::new();
    for r in &model[lo..] {
        newest.insert((r.1, r.2), r.0);
    }
    let want: BTreeSet<(u64, u64, u64)> = newest.iter().map(|(&(e, s), &t)| (t, e, s)).collect();
    let got: BTreeSet<(u64, u64, u64)> = b
        .indexed_rows()
        .into_iter()
        .map(|(_, t, e, s)| (t, e, s as u64))
        .collect();
    prop_assert_eq!(&got, &want);
    let mut counts: BTreeMap<u64, usize> = BTreeMap::new();
    for &(_, e, _) in &want {
        *counts.entry(e).or_default() += 1;
    }
    let got: BTreeMap<u64, usize> = b
        .episodes()
        .into_iter()
        .filter(|e| e.1 > 0)
        .map(|e| (e.0, e.1))
        .collect();
    prop_assert_eq!(&got, &counts);
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn buffer_matches_the_model(ops in proptest::collection::vec(op(), 1..60), cap in 4usize..40, per_agent in any::<bool>(), rows in any::<bool>()) {
        run(ops, cap, per_agent, rows)?;
    }
}
