//! Dimensions and the Experience-Assembling configuration.

use crate::error::{BufferError, Result};
use tracking_task::{RewardFn, RewardKind};

/// The most agents a buffer supports (the per-agent relabel mask is a bit field).
pub const MAX_AGENTS: usize = 24;
/// The most dimensions of the matching space (the grid index visits `3^d` cells per query).
pub const MAX_MATCH_DIM: usize = 8;

/// The shape of one transition.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dims {
    pub num_agents: usize,
    /// Per-agent observation o_i.
    pub obs_dim: usize,
    /// Per-agent reference s_ref_i (stored and relabelled whole).
    pub ref_dim: usize,
    /// Per-agent achieved vector (the part of o_i a reference describes), `1..=ref_dim`. It is
    /// compared with the first `achieved_dim` components of a reference (matching, rewards);
    /// the rest of a reference (e.g. a preview of later reference values) is carried along.
    /// [`Dims::new`] sets it to `ref_dim`.
    pub achieved_dim: usize,
    /// Shared dynamic state s_d (may be 0).
    pub dyn_dim: usize,
    /// Per-agent action.
    pub act_dim: usize,
}

impl Dims {
    /// Dimensions with `achieved_dim = ref_dim` (the achieved vector is the whole reference).
    pub fn new(
        num_agents: usize,
        obs_dim: usize,
        ref_dim: usize,
        dyn_dim: usize,
        act_dim: usize,
    ) -> Self {
        Self {
            num_agents,
            obs_dim,
            ref_dim,
            achieved_dim: ref_dim,
            dyn_dim,
            act_dim,
        }
    }

    /// The same dimensions with another `achieved_dim`.
    pub fn with_achieved_dim(self, achieved_dim: usize) -> Self {
        Self {
            achieved_dim,
            ..self
        }
    }

    /// Checks the dimensions.
    pub fn validate(&self) -> Result<()> {
        if self.num_agents == 0 || self.num_agents > MAX_AGENTS {
            return Err(BufferError::invalid(
                "num_agents",
                format!("must be in 1..={MAX_AGENTS}, got {}", self.num_agents),
            ));
        }
        for (what, v) in [
            ("obs_dim", self.obs_dim),
            ("ref_dim", self.ref_dim),
            ("act_dim", self.act_dim),
        ] {
            if v == 0 {
                return Err(BufferError::invalid(what, "must be at least 1"));
            }
        }
        for (what, v) in [
            ("obs_dim", self.obs_dim),
            ("ref_dim", self.ref_dim),
            ("dyn_dim", self.dyn_dim),
            ("act_dim", self.act_dim),
        ] {
            if v > 4096 {
                return Err(BufferError::invalid(
                    what,
                    format!("must be at most 4096, got {v}"),
                ));
            }
        }
        if self.achieved_dim == 0 || self.achieved_dim > self.ref_dim {
            return Err(BufferError::invalid(
                "achieved_dim",
                format!(
                    "must be in 1..=ref_dim = {}, got {}",
                    self.ref_dim, self.achieved_dim
                ),
            ));
        }
        Ok(())
    }

    /// `num_agents * ref_dim`: the length of a joint reference vector.
    #[inline]
    pub fn joint_ref(&self) -> usize {
        self.num_agents * self.ref_dim
    }

    /// `num_agents * achieved_dim`: the length of a joint achieved vector (and of the joint
    /// matching key, the agents' reference prefixes).
    #[inline]
    pub fn joint_achieved(&self) -> usize {
        self.num_agents * self.achieved_dim
    }
}

/// The norm of the matching test `||achieved - reference|| <= tolerance`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Norm {
    L1,
    /// Euclidean (the default).
    #[default]
    L2,
    /// Maximum absolute difference.
    Linf,
}

impl Norm {
    pub fn parse(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "l1" => Ok(Self::L1),
            "l2" => Ok(Self::L2),
            "linf" | "max" | "inf" => Ok(Self::Linf),
            _ => Err(BufferError::invalid(
                "norm",
                format!("expected \"l1\", \"l2\" or \"linf\", got {s:?}"),
            )),
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Self::L1 => "l1",
            Self::L2 => "l2",
            Self::Linf => "linf",
        }
    }
    /// The distance between `a` and `b` (same length).
    #[inline]
    pub fn dist(self, a: &[f64], b: &[f64]) -> f64 {
        let it = a.iter().zip(b).map(|(x, y)| (x - y).abs());
        match self {
            Self::L1 => it.sum(),
            Self::L2 => it.map(|d| d * d).sum::<f64>().sqrt(),
            Self::Linf => it.fold(0.0, f64::max),
        }
    }
}

/// Which vectors the matching test compares.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MatchMode {
    /// All agents jointly: the norm of the concatenated `num_agents * achieved_dim` vector.
    #[default]
    Joint,
    /// Each agent on its own: a match of agent k relabels agent k only.
    PerAgent,
}

impl MatchMode {
    pub fn parse(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().replace('-', "_").as_str() {
            "joint" => Ok(Self::Joint),
            "per_agent" => Ok(Self::PerAgent),
            _ => Err(BufferError::invalid(
                "match_mode",
                format!("expected \"joint\" or \"per_agent\", got {s:?}"),
            )),
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Self::Joint => "joint",
            Self::PerAgent => "per_agent",
        }
    }
}

/// The Experience-Assembling configuration (see the crate documentation for the definition).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EaConfig {
    /// Whether assembly runs at all. When false, the whole capacity holds real rows.
    pub enabled: bool,
    /// The matching tolerance (> 0, in the units of the reference).
    pub tolerance: f64,
    /// The norm of the matching test.
    pub norm: Norm,
    /// Joint or per-agent matching.
    pub match_mode: MatchMode,
    /// At most this many matches (segments) per source trajectory; each episode is a source once.
    pub matches_per_trajectory: usize,
    /// Caps the segment length `m = min(p, q)`; `None` = the paper's uncapped `m`.
    pub max_segment_len: Option<usize>,
    /// Matches whose segment would be shorter are not used.
    pub min_segment_len: usize,
    /// The share of the capacity reserved for assembled rows (their own ring region: assembled
    /// rows never evict real ones). In `(0, 1)`.
    pub max_assembled_share: f64,
    /// The default share of assembled rows in a sampled batch; `None` = uniform over all rows.
    pub batch_assembled_fraction: Option<f64>,
    /// The task's reward function, used to recompute the rewards of relabelled rows.
    pub reward: RewardFn,
}

impl Default for EaConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            tolerance: 0.01,
            norm: Norm::L2,
            match_mode: MatchMode::Joint,
            matches_per_trajectory: 4,
            max_segment_len: None,
            min_segment_len: 1,
            max_assembled_share: 0.5,
            batch_assembled_fraction: None,
            reward: RewardFn {
                kind: RewardKind::L1,
                scale: 1.0,
            },
        }
    }
}

impl EaConfig {
    /// A configuration with assembly switched off.
    pub fn disabled() -> Self {
        Self {
            enabled: false,
            ..Self::default()
        }
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return Err(BufferError::invalid(
                "tolerance",
                format!("must be positive and finite, got {}", self.tolerance),
            ));
        }
        if self.min_segment_len == 0 {
            return Err(BufferError::invalid(
                "min_segment_len",
                "must be at least 1",
            ));
        }
        if let Some(m) = self.max_segment_len {
            if m < self.min_segment_len {
                return Err(BufferError::invalid(
                    "max_segment_len",
                    format!(
                        "must be at least min_segment_len = {}, got {m}",
                        self.min_segment_len
                    ),
                ));
            }
        }
        if !(self.max_assembled_share > 0.0 && self.max_assembled_share < 1.0) {
            return Err(BufferError::invalid(
                "max_assembled_share",
                format!("must be in (0, 1), got {}", self.max_assembled_share),
            ));
        }
        if let Some(f) = self.batch_assembled_fraction {
            check_fraction("batch_assembled_fraction", f)?;
        }
        if !(self.reward.scale.is_finite() && self.reward.scale > 0.0) {
            return Err(BufferError::invalid(
                "reward_scale",
                format!("must be positive and finite, got {}", self.reward.scale),
            ));
        }
        Ok(())
    }

    /// Dimension of one matching key: the joint achieved vector or one agent's (compared with
    /// the first `achieved_dim` components of each agent's reference).
    pub fn key_dim(&self, dims: &Dims) -> usize {
        match self.match_mode {
            MatchMode::Joint => dims.joint_achieved(),
            MatchMode::PerAgent => dims.achieved_dim,
        }
    }
}

pub(crate) fn check_fraction(what: &'static str, f: f64) -> Result<()> {
    if !(0.0..=1.0).contains(&f) {
        return Err(BufferError::invalid(
            what,
            format!("must be in [0, 1], got {f}"),
        ));
    }
    Ok(())
}
