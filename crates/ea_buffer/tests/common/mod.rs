//! Test helpers: owned batches of transitions whose every value is a known function of
//! (episode, step), so that any stored or sampled row can be checked completely.
#![allow(dead_code)]

use ea_buffer::{Dims, RewardFn, Row, Transitions};

/// A deterministic value for (episode, step, field, element): exactly representable in f32.
pub fn val(ep: u64, step: u64, field: u64, k: usize) -> f64 {
    let mut h = ep.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ step.wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ field.wrapping_mul(0x1656_67B1_9E37_79F9)
        ^ (k as u64).wrapping_mul(0x85EB_CA77_C2B2_AE63);
    h ^= h >> 29;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 32;
    ((h % 20001) as f64 - 10000.0) / 1024.0
}

/// An owned batch.
#[derive(Debug, Clone, Default)]
pub struct Batch {
    pub obs: Vec<f64>,
    pub achieved: Vec<f64>,
    pub reference: Vec<f64>,
    pub dyn_state: Vec<f64>,
    pub action: Vec<f64>,
    pub reward: Vec<f64>,
    pub next_obs: Vec<f64>,
    pub next_achieved: Vec<f64>,
    pub next_reference: Vec<f64>,
    pub next_dyn_state: Vec<f64>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    pub episode: Vec<u64>,
    pub step: Vec<u64>,
    pub with_reward: bool,
}

/// Reference-space values of one row.
#[derive(Debug, Clone)]
pub struct RefVals {
    pub achieved: Vec<f64>,
    pub reference: Vec<f64>,
    pub next_achieved: Vec<f64>,
    pub next_reference: Vec<f64>,
}

impl Batch {
    pub fn new(with_reward: bool) -> Self {
        Self {
            with_reward,
            ..Default::default()
        }
    }

    pub fn len(&self) -> usize {
        self.terminated.len()
    }

    /// Adds a row whose non-reference fields are `val(ep, step, ..)` and whose reference-space
    /// fields are given. The reward (if kept) is `rf` of next_achieved / the first
    /// `achieved_dim` components of next_reference.
    #[allow(clippy::too_many_arguments)]
    pub fn push(
        &mut self,
        d: &Dims,
        ep: u64,
        step: u64,
        rv: &RefVals,
        term: bool,
        trunc: bool,
        rf: &RewardFn,
    ) {
        let n = d.num_agents;
        let f = |field: u64, w: usize| (0..w).map(move |k| val(ep, step, field, k));
        self.obs.extend(f(1, n * d.obs_dim));
        self.dyn_state.extend(f(2, d.dyn_dim));
        self.action.extend(f(3, n * d.act_dim));
        self.next_obs.extend(f(4, n * d.obs_dim));
        self.next_dyn_state.extend(f(5, d.dyn_dim));
        self.achieved.extend_from_slice(&rv.achieved);
        self.reference.extend_from_slice(&rv.reference);
        self.next_achieved.extend_from_slice(&rv.next_achieved);
        self.next_reference.extend_from_slice(&rv.next_reference);
        assert_eq!(rv.achieved.len(), n * d.achieved_dim);
        assert_eq!(rv.reference.len(), n * d.ref_dim);
        let (ad, rd) = (d.achieved_dim, d.ref_dim);
        for k in 0..n {
            // the achieved vector against the first `achieved_dim` components of the reference
            self.reward.push(rf.reward(
                &rv.next_achieved[k * ad..(k + 1) * ad],
                &rv.next_reference[k * rd..k * rd + ad],
            ));
        }
        self.terminated.push(term);
        self.truncated.push(trunc);
        self.episode.push(ep);
        self.step.push(step);
    }

    pub fn t(&self) -> Transitions<'_> {
        Transitions {
            obs: &self.obs,
            achieved: &self.achieved,
            reference: &self.reference,
            dyn_state: &self.dyn_state,
            action: &self.action,
            reward: self.with_reward.then_some(&self.reward[..]),
            next_obs: &self.next_obs,
            next_achieved: &self.next_achieved,
            next_reference: &self.next_reference,
            next_dyn_state: &self.next_dyn_state,
            terminated: &self.terminated,
            truncated: &self.truncated,
            episode: &self.episode,
            step: &self.step,
        }
    }
}

/// Checks the non-reference fields of a stored row against `val(episode, step, ..)`.
pub fn check_row_body(d: &Dims, r: &Row) -> Result<(), String> {
    let (ep, step) = (r.episode, r.step as u64);
    let n = d.num_agents;
    let chk = |name: &str, got: &[f32], field: u64| -> Result<(), String> {
        for (k, &g) in got.iter().enumerate() {
            let want = val(ep, step, field, k) as f32;
            if g.to_bits() != want.to_bits() {
                return Err(format!("{name}[{k}] of ({ep}, {step}): {g} != {want}"));
            }
        }
        Ok(())
    };
    assert_eq!(r.obs.len(), n * d.obs_dim);
    chk("obs", &r.obs, 1)?;
    chk("dyn_state", &r.dyn_state, 2)?;
    chk("action", &r.action, 3)?;
    chk("next_obs", &r.next_obs, 4)?;
    chk("next_dyn_state", &r.next_dyn_state, 5)?;
    Ok(())
}
