//! Ring semantics, validation, sampling, and Experience Assembling on hand-built trajectories
//! whose matches and assembled rows are known in advance.

mod common;
use common::*;
use ea_buffer::{
    Buffer, BufferError, Dims, EaConfig, MatchMode, Norm, RewardFn, RewardKind, Row, SampleOut,
};

fn dims(n: usize, rd: usize) -> Dims {
    Dims {
        num_agents: n,
        obs_dim: 2,
        ref_dim: rd,
        achieved_dim: rd,
        dyn_dim: 3,
        act_dim: 1,
    }
}

fn rv_simple(d: &Dims, ep: u64, step: u64) -> RefVals {
    let f = |field: u64, w: usize| (0..w).map(|k| val(ep, step, field, k)).collect::<Vec<_>>();
    let (wa, wr) = (d.joint_achieved(), d.joint_ref());
    RefVals {
        achieved: f(10, wa),
        reference: f(11, wr),
        next_achieved: f(12, wa),
        next_reference: f(13, wr),
    }
}

fn real_rows(b: &Buffer) -> Vec<(u64, Row)> {
    let mut v: Vec<_> = b
        .snapshot()
        .into_iter()
        .filter(|r| !r.0)
        .map(|r| (r.1, r.2))
        .collect();
    v.sort_by_key(|r| r.0);
    v
}

fn assembled_rows(b: &Buffer) -> Vec<(u64, Row)> {
    let mut v: Vec<_> = b
        .snapshot()
        .into_iter()
        .filter(|r| r.0)
        .map(|r| (r.1, r.2))
        .collect();
    v.sort_by_key(|r| r.0);
    v
}

#[test]
fn ring_overwrites_the_oldest_rows() {
    ring_overwrites(ea_buffer::Layout::Columns);
    ring_overwrites(ea_buffer::Layout::Rows);
}

fn ring_overwrites(layout: ea_buffer::Layout) {
    let d = dims(3, 1);
    let b = Buffer::with_layout(5, d, EaConfig::disabled(), 0, layout).unwrap();
    assert_eq!(b.layout(), layout);
    let rf = RewardFn::default();
    for step in 0..8u64 {
        let mut x = Batch::new(true);
        x.push(&d, 7, step, &rv_simple(&d, 7, step), false, false, &rf);
        assert_eq!(b.add(&x.t()).unwrap(), step);
        assert_eq!(b.len(), (step as usize + 1).min(5));
    }
    let rows = real_rows(&b);
    assert_eq!(
        rows.iter().map(|r| r.0).collect::<Vec<_>>(),
        vec![3, 4, 5, 6, 7]
    );
    for (t, r) in &rows {
        assert_eq!(r.step as u64, *t);
        assert_eq!(r.episode, 7);
        check_row_body(&d, r).unwrap();
        let rv = rv_simple(&d, 7, *t);
        assert_eq!(
            r.next_reference, rv.next_reference,
            "f64 references are stored exactly"
        );
        assert!(!r.assembled());
    }
    // a batch larger than the capacity keeps its last rows
    let mut x = Batch::new(true);
    for step in 100..112 {
        x.push(&d, 8, step, &rv_simple(&d, 8, step), false, false, &rf);
    }
    b.add(&x.t()).unwrap();
    let steps: Vec<u32> = real_rows(&b).iter().map(|r| r.1.step).collect();
    assert_eq!(steps, vec![107, 108, 109, 110, 111]);
}

#[test]
fn bad_input_stores_nothing() {
    let d = dims(3, 1);
    let b = Buffer::new(16, d, EaConfig::disabled(), 0).unwrap();
    let rf = RewardFn::default();
    let mut x = Batch::new(true);
    for step in 0..4 {
        x.push(&d, 1, step, &rv_simple(&d, 1, step), false, false, &rf);
    }
    // wrong shape
    let mut y = x.clone();
    y.obs.pop();
    match b.add(&y.t()) {
        Err(BufferError::Shape { field: "obs", .. }) => {}
        e => panic!("{e:?}"),
    }
    // NaN in the last row
    let mut y = x.clone();
    *y.next_obs.last_mut().unwrap() = f64::NAN;
    match b.add(&y.t()) {
        Err(BufferError::NonFinite {
            field: "next_obs",
            row: 3,
            ..
        }) => {}
        e => panic!("{e:?}"),
    }
    // too large for float32
    let mut y = x.clone();
    y.action[2] = 1e39;
    assert!(matches!(
        b.add(&y.t()),
        Err(BufferError::NonFinite {
            field: "action",
            row: 0,
            element: 2,
            ..
        })
    ));
    // infinite reference (stored as f64)
    let mut y = x.clone();
    y.reference[5] = f64::INFINITY;
    assert!(matches!(
        b.add(&y.t()),
        Err(BufferError::NonFinite {
            field: "reference",
            row: 1,
            element: 2,
            ..
        })
    ));
    let mut y = x.clone();
    y.episode[1] = u64::MAX;
    assert!(matches!(
        b.add(&y.t()),
        Err(BufferError::InvalidValue {
            what: "episode",
            ..
        })
    ));
    let mut y = x.clone();
    y.truncated.pop();
    assert!(matches!(
        b.add(&y.t()),
        Err(BufferError::Shape {
            field: "truncated",
            ..
        })
    ));
    assert_eq!(b.len(), 0);
    assert_eq!(b.stats().rows_added_total, 0);
    b.add(&x.t()).unwrap();
    assert_eq!(b.len(), 4);
}

#[test]
fn invalid_configuration_is_rejected() {
    let d = dims(3, 1);
    let bad = |c: EaConfig| Buffer::new(100, d, c, 0).unwrap_err();
    assert!(matches!(
        bad(EaConfig {
            tolerance: 0.0,
            ..Default::default()
        }),
        BufferError::InvalidValue {
            what: "tolerance",
            ..
        }
    ));
    assert!(matches!(
        bad(EaConfig {
            max_assembled_share: 1.0,
            ..Default::default()
        }),
        BufferError::InvalidValue { .. }
    ));
    assert!(matches!(
        bad(EaConfig {
            min_segment_len: 0,
            ..Default::default()
        }),
        BufferError::InvalidValue { .. }
    ));
    assert!(matches!(
        bad(EaConfig {
            max_segment_len: Some(0),
            ..Default::default()
        }),
        BufferError::InvalidValue { .. }
    ));
    assert!(Buffer::new(0, d, EaConfig::disabled(), 0).is_err());
    assert!(
        Buffer::new(1, d, EaConfig::default(), 0).is_err(),
        "no room for two regions"
    );
    let d0 = Dims { num_agents: 0, ..d };
    assert!(Buffer::new(10, d0, EaConfig::disabled(), 0).is_err());
    let big = Dims {
        ref_dim: 3,
        achieved_dim: 3,
        ..d
    };
    assert!(
        Buffer::new(10, big, EaConfig::default(), 0).is_err(),
        "joint key of 9 dims"
    );
    assert!(Buffer::new(
        10,
        big,
        EaConfig {
            match_mode: MatchMode::PerAgent,
            ..Default::default()
        },
        0
    )
    .is_ok());
}

struct Out {
    obs: Vec<f32>,
    reward: Vec<f32>,
    episode: Vec<i64>,
    step: Vec<i64>,
    assembled: Vec<bool>,
    next_reference: Vec<f32>,
}

fn sample(b: &Buffer, n: usize, frac: Option<f64>, replace: bool) -> Result<Out, BufferError> {
    let d = b.dims();
    let mut o = Out {
        obs: vec![0.0; n * d.num_agents * d.obs_dim],
        reward: vec![0.0; n * d.num_agents],
        episode: vec![0; n],
        step: vec![0; n],
        assembled: vec![false; n],
        next_reference: vec![0.0; n * d.joint_ref()],
    };
    let mut so = SampleOut {
        obs: Some(&mut o.obs),
        reward: Some(&mut o.reward),
        episode: Some(&mut o.episode),
        step: Some(&mut o.step),
        assembled: Some(&mut o.assembled),
        next_reference: Some(&mut o.next_reference),
        ..Default::default()
    };
    b.sample(n, frac, replace, &mut so)?;
    Ok(o)
}

#[test]
fn sampling_returns_stored_rows_and_reports_empty() {
    let d = dims(3, 1);
    let b = Buffer::new(50, d, EaConfig::disabled(), 42).unwrap();
    assert!(matches!(
        sample(&b, 4, None, true),
        Err(BufferError::Empty { available: 0, .. })
    ));
    let rf = RewardFn::default();
    let mut x = Batch::new(false); // rewards computed by the buffer
    for step in 0..30 {
        x.push(&d, 3, step, &rv_simple(&d, 3, step), false, false, &rf);
    }
    b.add(&x.t()).unwrap();
    let o = sample(&b, 256, None, true).unwrap();
    for i in 0..256 {
        let (ep, st) = (o.episode[i] as u64, o.step[i] as u64);
        assert_eq!(ep, 3);
        assert!(st < 30);
        assert_eq!(o.obs[i * 6] as f64, val(ep, st, 1, 0) as f32 as f64);
        let rv = rv_simple(&d, ep, st);
        for k in 0..3 {
            let want = rf.reward(&rv.next_achieved[k..k + 1], &rv.next_reference[k..k + 1]) as f32;
            assert_eq!(
                o.reward[i * 3 + k].to_bits(),
                want.to_bits(),
                "computed reward"
            );
        }
        assert!(!o.assembled[i]);
    }
    // without replacement: distinct rows, and no more than stored
    let o = sample(&b, 30, None, false).unwrap();
    let mut steps = o.step.clone();
    steps.sort_unstable();
    assert_eq!(steps, (0..30).collect::<Vec<i64>>());
    assert!(matches!(
        sample(&b, 31, None, false),
        Err(BufferError::Empty {
            requested: 31,
            available: 30,
            ..
        })
    ));
    // same seed, same draws
    let b2 = Buffer::new(50, d, EaConfig::disabled(), 42).unwrap();
    b2.add(&x.t()).unwrap();
    let b3 = Buffer::new(50, d, EaConfig::disabled(), 42).unwrap();
    b3.add(&x.t()).unwrap();
    assert_eq!(
        sample(&b2, 64, None, true).unwrap().step,
        sample(&b3, 64, None, true).unwrap().step
    );
    // bad fraction
    assert!(matches!(
        sample(&b, 4, Some(1.5), true),
        Err(BufferError::InvalidValue { .. })
    ));
}

/// Two episodes with exactly one joint match (see the crate docs for the definition):
/// A (id 1) achieves 0.1(u+1) * (1, -1) at the end of step u; B (id 2) asks for
/// (2, 2), (0.25, -0.3), (0.4, -0.4), (3, 3). A's step 3 (p = 4) matches B's step 2 (q = 3).
fn two_episodes(d: &Dims, rf: &RewardFn) -> Batch {
    assert_eq!((d.num_agents, d.ref_dim), (2, 1));
    let mut x = Batch::new(true);
    for u in 0..5u64 {
        let a = |t: u64| vec![0.1 * t as f64, -0.1 * t as f64];
        let r = |t: u64| vec![5.0 + t as f64, 5.0 + t as f64];
        let rv = RefVals {
            achieved: a(u),
            reference: r(u),
            next_achieved: a(u + 1),
            next_reference: r(u + 1),
        };
        x.push(d, 1, u, &rv, false, false, rf);
    }
    let refs = [
        [1.5, 1.5],
        [2.0, 2.0],
        [0.25, -0.3],
        [0.4, -0.4],
        [3.0, 3.0],
    ];
    for u in 0..4u64 {
        let a = |t: u64| vec![10.0 + t as f64, 10.0 + t as f64];
        let rv = RefVals {
            achieved: a(u),
            reference: refs[u as usize].to_vec(),
            next_achieved: a(u + 1),
            next_reference: refs[u as usize + 1].to_vec(),
        };
        x.push(d, 2, u, &rv, false, u == 3, rf);
    }
    x
}

fn ea(k: usize, max_seg: Option<usize>, mode: MatchMode) -> EaConfig {
    EaConfig {
        tolerance: 0.01,
        norm: Norm::L2,
        match_mode: mode,
        matches_per_trajectory: k,
        max_segment_len: max_seg,
        ..Default::default()
    }
}

#[test]
fn joint_match_assembles_the_known_segment() {
    let d = dims(2, 1);
    let rf = RewardFn::default();
    let b = Buffer::new(40, d, ea(4, None, MatchMode::Joint), 9).unwrap();
    b.add(&two_episodes(&d, &rf).t()).unwrap();
    // B ended by its truncated row, A not yet: B is a source, A is not; B has no match.
    let rep = b.assemble();
    assert_eq!(
        (
            rep.rows_indexed,
            rep.episodes,
            rep.matches,
            rep.rows_assembled
        ),
        (9, 1, 0, 0)
    );
    b.end_episode(&[1]);
    let rep = b.assemble();
    assert_eq!((rep.episodes, rep.matches, rep.rows_assembled), (1, 1, 3));
    // a second pass does nothing new
    assert_eq!(b.assemble().rows_assembled, 0);
    let asm = assembled_rows(&b);
    assert_eq!(asm.len(), 3);
    let real = real_rows(&b);
    let row = |ep: u64, step: u32| {
        real.iter()
            .find(|r| r.1.episode == ep && r.1.step == step)
            .unwrap()
            .1
            .clone()
    };
    for (t, (_, r)) in asm.iter().enumerate() {
        let src = row(1, 1 + t as u32); // A at p-m .. p-1 = 1 .. 3
        let rrow = row(2, t as u32); // B at q-m .. q-1 = 0 .. 2
        assert!(r.assembled() && r.relabelled(0) && r.relabelled(1));
        assert_eq!(
            (r.episode, r.step, r.ref_episode, r.ref_step),
            (1, 1 + t as u32, 2, t as u32)
        );
        assert_eq!(r.obs, src.obs);
        assert_eq!(r.action, src.action);
        assert_eq!(r.next_obs, src.next_obs);
        assert_eq!(r.dyn_state, src.dyn_state);
        assert_eq!(r.achieved, src.achieved);
        assert_eq!(r.next_achieved, src.next_achieved);
        assert_eq!(r.reference, rrow.reference);
        assert_eq!(r.next_reference, rrow.next_reference);
        for k in 0..2 {
            let want =
                rf.reward(&src.next_achieved[k..k + 1], &rrow.next_reference[k..k + 1]) as f32;
            assert_eq!(r.reward[k].to_bits(), want.to_bits());
        }
    }
    // the hand-computed values
    let rw: Vec<Vec<f32>> = asm.iter().map(|r| r.1.reward.clone()).collect();
    assert_eq!(
        rw[0],
        vec![(-(2.0 - 0.2f64)) as f32, (-(2.0 + 0.2f64)) as f32]
    );
    assert_eq!(
        rw[2],
        vec![0.0, 0.0],
        "the matched pair ends the segment with zero error"
    );
    assert_eq!(asm[2].1.next_reference, vec![0.4, -0.4]);
    let s = b.stats();
    assert_eq!(
        (
            s.rows_real,
            s.rows_assembled,
            s.asm.matches_found,
            s.asm.episodes_assembled
        ),
        (9, 3, 1, 2)
    );
}

#[test]
fn segment_cap_and_limits() {
    let d = dims(2, 1);
    let rf = RewardFn::default();
    let b = Buffer::new(40, d, ea(4, Some(2), MatchMode::Joint), 9).unwrap();
    b.add(&two_episodes(&d, &rf).t()).unwrap();
    b.end_episode(&[1]);
    b.assemble();
    let asm = assembled_rows(&b);
    assert_eq!(
        asm.iter()
            .map(|r| (r.1.step, r.1.ref_step))
            .collect::<Vec<_>>(),
        vec![(2, 1), (3, 2)]
    );
    // zero matches per trajectory: nothing
    let b = Buffer::new(40, d, ea(0, None, MatchMode::Joint), 9).unwrap();
    b.add(&two_episodes(&d, &rf).t()).unwrap();
    b.end_episode(&[1, 2]);
    assert_eq!(b.assemble().rows_assembled, 0);
    // a min segment longer than any match: nothing
    let c = EaConfig {
        min_segment_len: 4,
        ..ea(4, None, MatchMode::Joint)
    };
    let b = Buffer::new(40, d, c, 9).unwrap();
    b.add(&two_episodes(&d, &rf).t()).unwrap();
    b.end_episode(&[1, 2]);
    assert_eq!(b.assemble().rows_assembled, 0);
    // a tolerance that misses
    let c = EaConfig {
        tolerance: 1e-12,
        ..ea(4, None, MatchMode::Joint)
    };
    let b = Buffer::new(40, d, c, 9).unwrap();
    let mut x = two_episodes(&d, &rf);
    x.next_reference[2 * 7] += 1e-9; // B step 2, agent 0
    b.add(&x.t()).unwrap();
    b.end_episode(&[1, 2]);
    assert_eq!(b.assemble().rows_assembled, 0);
}

#[test]
fn per_agent_matches_relabel_one_agent() {
    let d = dims(2, 1);
    let rf = RewardFn::new(RewardKind::L2, 2.0).unwrap();
    let b = Buffer::new(
        60,
        d,
        EaConfig {
            reward: rf,
            ..ea(10, None, MatchMode::PerAgent)
        },
        3,
    )
    .unwrap();
    b.add(&two_episodes(&d, &rf).t()).unwrap();
    b.end_episode(&[1]);
    let rep = b.assemble();
    // agent 0: A3 (0.4) ~ B2 (0.4), m = 3; agent 1: A2 (-0.3) ~ B1 (-0.3), m = 2 and A3 ~ B2, m = 3
    assert_eq!((rep.matches, rep.rows_assembled), (3, 8));
    let asm = assembled_rows(&b);
    let real = real_rows(&b);
    let row = |ep: u64, step: u32| {
        real.iter()
            .find(|r| r.1.episode == ep && r.1.step == step)
            .unwrap()
            .1
            .clone()
    };
    let mut seen = vec![];
    for (_, r) in &asm {
        let k = (0..2).find(|&k| r.relabelled(k)).unwrap();
        assert!(!r.relabelled(1 - k));
        let src = row(1, r.step);
        let rrow = row(2, r.ref_step);
        assert_eq!(r.reference[k], rrow.reference[k]);
        assert_eq!(r.next_reference[k], rrow.next_reference[k]);
        assert_eq!(
            r.reference[1 - k],
            src.reference[1 - k],
            "the other agent keeps its own"
        );
        assert_eq!(r.reward[1 - k], src.reward[1 - k]);
        let want = rf.reward(&src.next_achieved[k..k + 1], &rrow.next_reference[k..k + 1]) as f32;
        assert_eq!(r.reward[k].to_bits(), want.to_bits());
        seen.push((k, r.step, r.ref_step));
    }
    seen.sort_unstable();
    // A2 ~ B1 (m = 2) relabels A1, A2 with B0, B1; A3 ~ B2 (m = 3) relabels A1..A3 with B0..B2
    assert_eq!(
        seen,
        vec![
            (0, 1, 0),
            (0, 2, 1),
            (0, 3, 2),
            (1, 1, 0),
            (1, 1, 0),
            (1, 2, 1),
            (1, 2, 1),
            (1, 3, 2)
        ]
    );
}

#[test]
fn recomputed_reward_equals_the_environment_reward_bit_for_bit() {
    // Relabelling a row with the reference it already had must give back the env's reward.
    let d = dims(2, 1);
    let rf = RewardFn::default();
    let b = Buffer::new(40, d, ea(4, None, MatchMode::Joint), 1).unwrap();
    let mut x = Batch::new(true);
    let ach = [0.123456789012345, -0.98765432109876];
    for (ep, next_ref) in [(1u64, [7.0, 7.0]), (2, ach)] {
        let rv = RefVals {
            achieved: vec![0.0, 0.0],
            reference: vec![0.0, 0.0],
            next_achieved: ach.to_vec(),
            next_reference: next_ref.to_vec(),
        };
        x.push(&d, ep, 0, &rv, true, false, &rf);
    }
    b.add(&x.t()).unwrap();
    b.assemble();
    let asm = assembled_rows(&b);
    // episode 1 (achieved = ach) matches episode 2's reference (= ach) exactly; episode 2 too
    // matches episode 1? no: episode 1's reference is 7.
    assert_eq!(asm.len(), 1);
    let real2 = real_rows(&b)
        .into_iter()
        .find(|r| r.1.episode == 2)
        .unwrap()
        .1;
    assert_eq!(asm[0].1.reward, real2.reward);
}

#[test]
fn fraction_of_assembled_rows_in_a_batch() {
    let d = dims(2, 1);
    let rf = RewardFn::default();
    let b = Buffer::new(40, d, ea(4, None, MatchMode::Joint), 9).unwrap();
    b.add(&two_episodes(&d, &rf).t()).unwrap();
    // no assembled rows yet: a fraction with replacement gives an all-real batch ...
    let o = sample(&b, 64, Some(0.5), true).unwrap();
    assert!(o.assembled.iter().all(|a| !a));
    // ... and without replacement it is an error
    assert!(matches!(
        sample(&b, 4, Some(0.5), false),
        Err(BufferError::Empty {
            what: "assembled",
            ..
        })
    ));
    b.end_episode(&[1]);
    b.assemble();
    let o = sample(&b, 64, Some(0.25), true).unwrap();
    assert_eq!(o.assembled.iter().filter(|&&a| a).count(), 16);
    let o = sample(&b, 4, Some(0.5), false).unwrap();
    assert_eq!(o.assembled.iter().filter(|&&a| a).count(), 2);
    let o = sample(&b, 12, None, false).unwrap();
    assert_eq!(
        o.assembled.iter().filter(|&&a| a).count(),
        3,
        "all 9 real + 3 assembled"
    );
    let o = sample(&b, 10, Some(1.0), true).unwrap();
    assert!(o.assembled.iter().all(|&a| a));
    for i in 0..10 {
        assert_eq!(o.episode[i], 1);
    }
}

#[test]
fn background_assembler_assembles_ended_episodes() {
    let d = dims(2, 1);
    let rf = RewardFn::default();
    let b = Buffer::new(40, d, ea(4, None, MatchMode::Joint), 9).unwrap();
    b.start_assembler(std::time::Duration::from_millis(5))
        .unwrap();
    assert!(b
        .start_assembler(std::time::Duration::from_millis(5))
        .is_err());
    b.add(&two_episodes(&d, &rf).t()).unwrap();
    b.end_episode(&[1]);
    let t0 = std::time::Instant::now();
    while b.len_assembled() < 3 && t0.elapsed().as_secs() < 10 {
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    assert_eq!(b.len_assembled(), 3);
    assert!(b.stats().assembler_running);
    assert!(b.stop_assembler().unwrap());
    assert!(!b.stop_assembler().unwrap());
    b.check_index().unwrap();
}

#[test]
fn a_capacity_beyond_memory_is_an_error_not_an_abort() {
    let d = dims(3, 1);
    match Buffer::new(4_000_000_000, d, EaConfig::default(), 0) {
        Err(BufferError::InvalidValue {
            what: "capacity",
            message,
        }) => assert!(message.contains("GiB"), "{message}"),
        other => panic!("{other:?}"),
    }
}

/// References with a preview: `ref_dim = 3 > achieved_dim = 1`. Per agent, a reference is
/// `(target, preview 1, preview 2)`; the achieved value is compared with `target` only.
/// A (id 1) achieves 0.1(u+1) * (1, -1) at the end of step u and is asked for
/// (5 + t, 100 + t, 200 + t); B (id 2) asks for the targets (2, 2), (0.25, -0.3), (0.4, -0.4),
/// (3, 3) after its steps 0..3, with previews (30 + t, 40 + t) that match nothing; C (id 3) is a
/// trap: its targets (70 + t) match nothing but its previews equal A's achieved values, so a
/// buffer that matched on anything but the first component would relabel A with C.
fn preview_episodes(d: &Dims, rf: &RewardFn) -> Batch {
    assert_eq!((d.num_agents, d.ref_dim, d.achieved_dim), (2, 3, 1));
    let mut x = Batch::new(false); // rewards computed by the buffer
    let a = |t: u64| vec![0.1 * t as f64, -0.1 * t as f64];
    for u in 0..5u64 {
        let r = |t: u64| {
            let t = t as f64;
            vec![5.0 + t, 100.0 + t, 200.0 + t, 5.0 + t, 100.0 + t, 200.0 + t]
        };
        let rv = RefVals {
            achieved: a(u),
            reference: r(u),
            next_achieved: a(u + 1),
            next_reference: r(u + 1),
        };
        x.push(d, 1, u, &rv, false, false, rf);
    }
    let targets = [
        [1.5, 1.5],
        [2.0, 2.0],
        [0.25, -0.3],
        [0.4, -0.4],
        [3.0, 3.0],
    ];
    let rb = |t: usize| {
        let [x0, x1] = targets[t];
        let p = t as f64;
        vec![x0, 30.0 + p, 40.0 + p, x1, 30.5 + p, 40.5 + p]
    };
    for u in 0..4u64 {
        let b = |t: u64| vec![10.0 + t as f64, 10.0 + t as f64];
        let rv = RefVals {
            achieved: b(u),
            reference: rb(u as usize),
            next_achieved: b(u + 1),
            next_reference: rb(u as usize + 1),
        };
        x.push(d, 2, u, &rv, false, u == 3, rf);
    }
    for u in 0..5u64 {
        let c = |t: u64| vec![-50.0 - t as f64, -50.0 - t as f64];
        let rc = |t: u64| {
            let (p, q) = (a(t)[0], a(t)[1]);
            vec![70.0 + t as f64, p, p, 70.0 + t as f64, q, q]
        };
        let rv = RefVals {
            achieved: c(u),
            reference: rc(u),
            next_achieved: c(u + 1),
            next_reference: rc(u + 1),
        };
        x.push(d, 3, u, &rv, false, u == 4, rf);
    }
    x
}

#[test]
fn references_with_a_preview_match_and_reward_on_their_first_components() {
    let d = dims(2, 3).with_achieved_dim(1);
    assert_eq!((d.joint_achieved(), d.joint_ref()), (2, 6));
    let rf = RewardFn::default();
    for layout in [ea_buffer::Layout::Columns, ea_buffer::Layout::Rows] {
        let b = Buffer::with_layout(60, d, ea(4, None, MatchMode::Joint), 9, layout).unwrap();
        b.add(&preview_episodes(&d, &rf).t()).unwrap();
        // real rows: the buffer's reward compares next_achieved with the target only
        let real = real_rows(&b);
        assert_eq!(real.len(), 14);
        for (_, r) in &real {
            assert_eq!((r.achieved.len(), r.reference.len()), (2, 6));
            for k in 0..2 {
                let want = -(r.next_achieved[k] - r.next_reference[3 * k]).abs();
                assert_eq!(r.reward[k], want as f32, "real row reward");
            }
        }
        let row = |ep: u64, step: u32| {
            real.iter()
                .find(|r| r.1.episode == ep && r.1.step == step)
                .unwrap()
                .1
                .clone()
        };
        assert_eq!(row(1, 0).reward, vec![-(5.9f64) as f32, -(6.1f64) as f32]);
        // B and C ended (truncated rows); A ends now. Only A's step 3 matches B's step 2.
        b.end_episode(&[1]);
        let rep = b.assemble();
        assert_eq!((rep.episodes, rep.matches, rep.rows_assembled), (3, 1, 3));
        let asm = assembled_rows(&b);
        assert_eq!(asm.len(), 3);
        for (t, (_, r)) in asm.iter().enumerate() {
            let src = row(1, 1 + t as u32);
            let rrow = row(2, t as u32);
            assert_eq!(
                (r.episode, r.step, r.ref_episode, r.ref_step),
                (1, 1 + t as u32, 2, t as u32)
            );
            assert!(r.assembled() && r.relabelled(0) && r.relabelled(1));
            assert_eq!(r.achieved, src.achieved);
            assert_eq!(r.next_achieved, src.next_achieved);
            assert_eq!(r.obs, src.obs);
            // the whole reference, preview included, is B's
            assert_eq!(r.reference, rrow.reference);
            assert_eq!(r.next_reference, rrow.next_reference);
            assert_eq!(r.next_reference, {
                let [x0, x1] = [[2.0, 2.0], [0.25, -0.3], [0.4, -0.4]][t];
                let p = t as f64 + 1.0;
                vec![x0, 30.0 + p, 40.0 + p, x1, 30.5 + p, 40.5 + p]
            });
        }
        // hand-computed rewards: -|next_achieved - target|, the previews play no part
        let rw: Vec<Vec<f32>> = asm.iter().map(|r| r.1.reward.clone()).collect();
        let e = |achieved: f64, target: f64| -(achieved - target).abs() as f32;
        assert_eq!(
            rw,
            vec![
                vec![e(0.1 * 2.0, 2.0), e(-0.1 * 2.0, 2.0)],
                vec![e(0.1 * 3.0, 0.25), e(-0.1 * 3.0, -0.3)],
                vec![0.0, 0.0],
            ]
        );
        assert_eq!((rw[0][0], rw[0][1], rw[1][0]), (-1.8, -2.2, -0.05));
        assert!(rw[1][1].abs() < 1e-15 && rw[2][0] == 0.0);
        // the index query: the achieved vector against the targets
        let mut found = [false; 3];
        let (mut ep, mut st, mut dist) = ([0i64; 3], [0i64; 3], [0f64; 3]);
        b.find_matches(
            &[0.4, -0.4, 0.1, 0.1, 2.0, 2.0],
            None,
            &mut found,
            &mut ep,
            &mut st,
            &mut dist,
        )
        .unwrap();
        assert_eq!(
            found,
            [true, false, true],
            "C's previews (0.1, 0.1) are not targets"
        );
        assert_eq!((ep[0], st[0], dist[0]), (2, 2, 0.0));
        assert_eq!((ep[2], st[2]), (2, 0));
        // queries have achieved_dim values per agent, not ref_dim
        assert!(matches!(
            b.find_matches(
                &[0.0; 6],
                None,
                &mut [false],
                &mut [0],
                &mut [0],
                &mut [0.0]
            ),
            Err(BufferError::Shape { .. })
        ));
        b.check_index().unwrap();
    }
    // per agent: agent 0: A3 ~ B2 (m = 3); agent 1: A2 ~ B1 (m = 2) and A3 ~ B2 (m = 3)
    let b = Buffer::new(80, d, ea(10, None, MatchMode::PerAgent), 3).unwrap();
    b.add(&preview_episodes(&d, &rf).t()).unwrap();
    b.end_episode(&[1]);
    let rep = b.assemble();
    assert_eq!((rep.matches, rep.rows_assembled), (3, 8));
    let real = real_rows(&b);
    let row = |ep: u64, step: u32| {
        real.iter()
            .find(|r| r.1.episode == ep && r.1.step == step)
            .unwrap()
            .1
            .clone()
    };
    let mut seen = vec![];
    for (_, r) in assembled_rows(&b) {
        assert_eq!(r.ref_episode, 2);
        let k = (0..2).find(|&k| r.relabelled(k)).unwrap();
        let (src, rrow) = (row(1, r.step), row(2, r.ref_step));
        let (mine, other) = (3 * k..3 * k + 3, 3 * (1 - k)..3 * (1 - k) + 3);
        assert_eq!(r.reference[mine.clone()], rrow.reference[mine.clone()]);
        assert_eq!(r.next_reference[mine.clone()], rrow.next_reference[mine]);
        assert_eq!(r.reference[other.clone()], src.reference[other.clone()]);
        assert_eq!(r.next_reference[other.clone()], src.next_reference[other]);
        let want = -(src.next_achieved[k] - rrow.next_reference[3 * k]).abs();
        assert_eq!(r.reward[k], want as f32);
        assert_eq!(r.reward[1 - k], src.reward[1 - k]);
        seen.push((k, r.step, r.ref_step));
    }
    seen.sort_unstable();
    assert_eq!(
        seen,
        vec![
            (0, 1, 0),
            (0, 2, 1),
            (0, 3, 2),
            (1, 1, 0),
            (1, 1, 0),
            (1, 2, 1),
            (1, 2, 1),
            (1, 3, 2)
        ]
    );
    let mut found = [false; 2];
    let (mut ep, mut st, mut dist) = ([0i64; 2], [0i64; 2], [0f64; 2]);
    b.find_matches(
        &[-0.3, -0.1],
        Some(1),
        &mut found,
        &mut ep,
        &mut st,
        &mut dist,
    )
    .unwrap();
    assert_eq!(found, [true, false]);
    assert_eq!((ep[0], st[0]), (2, 1));
}

#[test]
fn achieved_dim_is_validated() {
    let d = dims(3, 2);
    for bad in [0, 3] {
        match Buffer::new(10, d.with_achieved_dim(bad), EaConfig::disabled(), 0) {
            Err(BufferError::InvalidValue {
                what: "achieved_dim",
                message,
            }) => assert!(message.contains("ref_dim = 2"), "{message}"),
            other => panic!("achieved_dim = {bad}: {other:?}"),
        }
    }
    assert_eq!(Dims::new(3, 2, 2, 3, 1), d);
    assert_eq!(d.achieved_dim, d.ref_dim);
    // the matching limit applies to the achieved vector: a joint key of 3 x 3 = 9 dimensions is
    // refused, 3 x 1 (ref_dim 3) or 3 x 2 (ref_dim 8) is fine
    let big = dims(3, 3);
    match Buffer::new(10, big, EaConfig::default(), 0) {
        Err(BufferError::InvalidValue {
            what: "ref_dim", ..
        }) => {}
        other => panic!("{other:?}"),
    }
    assert!(Buffer::new(10, big.with_achieved_dim(1), EaConfig::default(), 0).is_ok());
    assert!(Buffer::new(10, dims(3, 8).with_achieved_dim(2), EaConfig::default(), 0).is_ok());
    match Buffer::new(10, dims(3, 8).with_achieved_dim(3), EaConfig::default(), 0) {
        Err(BufferError::InvalidValue {
            what: "achieved_dim",
            ..
        }) => {}
        other => panic!("{other:?}"),
    }
    let per_agent = EaConfig {
        match_mode: MatchMode::PerAgent,
        ..Default::default()
    };
    assert!(Buffer::new(10, dims(3, 12).with_achieved_dim(8), per_agent, 0).is_ok());
    assert!(Buffer::new(10, dims(3, 12).with_achieved_dim(9), per_agent, 0).is_err());
    // input shapes follow achieved_dim
    let d = dims(2, 3).with_achieved_dim(1);
    let b = Buffer::new(20, d, EaConfig::disabled(), 0).unwrap();
    let rf = RewardFn::default();
    let mut x = preview_episodes(&d, &rf);
    b.add(&x.t()).unwrap();
    x.achieved.push(0.0);
    match b.add(&x.t()) {
        Err(BufferError::Shape {
            field: "achieved",
            expected,
            ..
        }) => assert_eq!(expected, "(14, 2, 1)"),
        other => panic!("{other:?}"),
    }
}
