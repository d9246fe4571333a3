//! The reference-tracking task of masac, defined once.
//!
//! Every part of the project that needs the task's reward or its metric calls this crate: the
//! simulator's environments compute the reward of a step with [`RewardFn::reward`], the
//! Experience-Assembling buffer recomputes the rewards of relabelled rows with the very same
//! function, and the evaluation reports [`rmse_per_joint`]. Keeping one implementation is what
//! guarantees that the environment and the buffer never disagree about what a reward is.
//!
//! The default reward is the paper's Eq. 13 with the sign that makes it a reward:
//! `r_i = -scale * |achieved_i - reference_i|` (per agent, L1).

use thiserror::Error;

/// Errors of the task definitions.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum TaskError {
    /// An unknown reward kind was named.
    #[error("unknown reward kind {0:?}: expected \"l1\" or \"l2\"")]
    UnknownRewardKind(String),
    /// The scale is not a positive finite number.
    #[error("reward scale must be positive and finite, got {0}")]
    BadScale(f64),
    /// Two arrays that must have the same length do not.
    #[error("length mismatch: {what} has {got} values, expected {expected}")]
    Length {
        what: &'static str,
        expected: usize,
        got: usize,
    },
}

/// How the distance between an achieved vector and its reference becomes a reward.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RewardKind {
    /// `-scale * sum_k |a_k - r_k|`: the paper's Eq. 13 (the default).
    #[default]
    L1,
    /// `-scale * sqrt(sum_k (a_k - r_k)^2)`.
    L2,
}

impl RewardKind {
    /// Parses `"l1"` or `"l2"` (case-insensitive).
    pub fn parse(name: &str) -> Result<Self, TaskError> {
        match name.to_ascii_lowercase().as_str() {
            "l1" => Ok(Self::L1),
            "l2" => Ok(Self::L2),
            _ => Err(TaskError::UnknownRewardKind(name.to_string())),
        }
    }

    /// The canonical lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Self::L1 => "l1",
            Self::L2 => "l2",
        }
    }
}

/// The reward function of one agent: a kind and a positive scale.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RewardFn {
    pub kind: RewardKind,
    pub scale: f64,
}

impl Default for RewardFn {
    fn default() -> Self {
        Self {
            kind: RewardKind::L1,
            scale: 1.0,
        }
    }
}

impl RewardFn {
    /// A reward function, checking the scale.
    pub fn new(kind: RewardKind, scale: f64) -> Result<Self, TaskError> {
        if !(scale.is_finite() && scale > 0.0) {
            return Err(TaskError::BadScale(scale));
        }
        Ok(Self { kind, scale })
    }

    /// The reward of one agent whose achieved vector is `achieved` and whose reference is
    /// `reference` (same length; for the Agile Eye one motor angle each).
    #[inline]
    pub fn reward(&self, achieved: &[f64], reference: &[f64]) -> f64 {
        debug_assert_eq!(achieved.len(), reference.len());
        let d = match self.kind {
            RewardKind::L1 => achieved
                .iter()
                .zip(reference)
                .map(|(a, r)| (a - r).abs())
                .sum::<f64>(),
            RewardKind::L2 => achieved
                .iter()
                .zip(reference)
                .map(|(a, r)| (a - r) * (a - r))
                .sum::<f64>()
                .sqrt(),
        };
        -self.scale * d
    }

    /// Rewards of `n` agents at once: `achieved` and `reference` hold `n * dim` values, agent-major;
    /// `out` receives `n` rewards.
    pub fn rewards_into(
        &self,
        achieved: &[f64],
        reference: &[f64],
        dim: usize,
        out: &mut [f64],
    ) -> Result<(), TaskError> {
        let n = out.len();
        for (what, got) in [("achieved", achieved.len()), ("reference", reference.len())] {
            if got != n * dim {
                return Err(TaskError::Length {
                    what,
                    expected: n * dim,
                    got,
                });
            }
        }
        for (i, o) in out.iter_mut().enumerate() {
            let s = i * dim..(i + 1) * dim;
            *o = self.reward(&achieved[s.clone()], &reference[s]);
        }
        Ok(())
    }
}

/// The metric of the paper's Eq. 14 and Table I: for each joint, the root-mean-square error
/// between `achieved` and `reference` over `steps` instants. Both hold `steps * joints` values,
/// time-major. The caller decides which instants enter (the evaluation excludes t_0).
pub fn rmse_per_joint(
    achieved: &[f64],
    reference: &[f64],
    joints: usize,
) -> Result<Vec<f64>, TaskError> {
    if achieved.len() != reference.len() {
        return Err(TaskError::Length {
            what: "reference",
            expected: achieved.len(),
            got: reference.len(),
        });
    }
    if joints == 0 || !achieved.len().is_multiple_of(joints) {
        return Err(TaskError::Length {
            what: "achieved",
            expected: joints.max(1) * (achieved.len() / joints.max(1)),
            got: achieved.len(),
        });
    }
    let steps = achieved.len() / joints;
    let mut sum = vec![0.0; joints];
    for t in 0..steps {
        for j in 0..joints {
            let d = achieved[t * joints + j] - reference[t * joints + j];
            sum[j] += d * d;
        }
    }
    Ok(sum
        .into_iter()
        .map(|s| {
            if steps == 0 {
                f64::NAN
            } else {
                (s / steps as f64).sqrt()
            }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn l1_reward_is_negative_absolute_error() {
        let r = RewardFn::default();
        assert_eq!(r.reward(&[0.3], &[0.1]), -0.19999999999999998);
        assert_eq!(r.reward(&[0.1], &[0.1]), 0.0);
        let r2 = RewardFn::new(RewardKind::L1, 10.0).unwrap();
        assert!((r2.reward(&[1.0, -1.0], &[0.0, 0.0]) + 20.0).abs() < 1e-15);
    }

    #[test]
    fn l2_reward_is_negative_euclidean_error() {
        let r = RewardFn::new(RewardKind::L2, 2.0).unwrap();
        assert!((r.reward(&[3.0, 4.0], &[0.0, 0.0]) + 10.0).abs() < 1e-12);
    }

    #[test]
    fn bad_scale_and_kind_are_rejected() {
        assert!(RewardFn::new(RewardKind::L1, 0.0).is_err());
        assert!(RewardFn::new(RewardKind::L1, f64::NAN).is_err());
        assert_eq!(RewardKind::parse("L2").unwrap(), RewardKind::L2);
        assert!(RewardKind::parse("huber").is_err());
    }

    #[test]
    fn rewards_into_checks_lengths() {
        let r = RewardFn::default();
        let mut out = [0.0; 3];
        r.rewards_into(&[1.0, 2.0, 3.0], &[1.0, 1.0, 1.0], 1, &mut out)
            .unwrap();
        assert_eq!(out, [0.0, -1.0, -2.0]);
        assert!(r
            .rewards_into(&[1.0], &[1.0, 1.0, 1.0], 1, &mut out)
            .is_err());
    }

    #[test]
    fn rmse_matches_hand_computation() {
        // two joints, three steps
        let a = [0.0, 1.0, 0.0, 1.0, 0.0, 1.0];
        let r = [1.0, 1.0, -1.0, 1.0, 1.0, 3.0];
        let e = rmse_per_joint(&a, &r, 2).unwrap();
        assert!((e[0] - 1.0).abs() < 1e-15);
        assert!((e[1] - (4.0f64 / 3.0).sqrt()).abs() < 1e-15);
        assert!(rmse_per_joint(&a, &r[..5], 2).is_err());
    }
}
