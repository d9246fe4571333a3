//! # `ea_buffer`: a lock-free multi-agent replay buffer with Experience Assembling
//!
//! The second half of the MASAC-EA method (the paper's Section III-A and Algorithm 1,
//! lines 13–25) as a pure Rust crate; Python sees it as `masac.buffer` (bindings in
//! `crates/masac_py/src/buffer.rs`). The user-facing definition, with every choice the paper
//! leaves open, is in `docs/experience_assembling.md`; the summary follows.
//!
//! ## Data model
//! A transition (a *row*) of `N` agents holds, per agent, the observation `o_i` (`obs_dim`),
//! the *achieved* vector (the part of `o_i` a reference describes — for the Agile Eye the motor
//! angle; `achieved_dim`), the reference `s_ref_i` (`ref_dim >= achieved_dim`: its first
//! `achieved_dim` components are what the achieved vector is compared with, the rest — e.g. a
//! preview of later reference values — is carried along and relabelled with it), the action
//! (`act_dim`) and the reward; the shared dynamic state `s_d` (`dyn_dim`); the same four state parts at the next
//! time; `terminated` / `truncated`; the episode id and the step within it; whether the row is
//! real or assembled (and which agents were relabelled, from which episode and step).
//! Storage is preallocated and column-oriented ([`store`]): one contiguous array per field —
//! or, with [`Layout::Rows`], one array of 64-byte-padded row records, which samples large
//! buffers several times faster (a random row is 4–5 adjacent cache lines instead of one line
//! per field). Observations, dynamic states, actions and rewards are `f32`; achieved vectors
//! and references are `f64`.
//!
//! The capacity is split into two rings over the same columns: real rows, and (with EA
//! enabled) `floor(capacity * max_assembled_share)` slots for assembled rows. Each ring
//! overwrites its own oldest rows; assembled rows never evict real ones.
//!
//! ## Experience Assembling, precisely
//! Write `E` for an episode's stored rows in step order, `E[u]` for its row at step `u`, and
//! let the *time* `p` of a row at step `u` be `p = u + 1` (the row ends at time `p`: its
//! `next_achieved` is `achieved(E, p)` and its `next_reference` is `s_ref(E, p)`).
//!
//! 1. **Index.** Every stored real row `b` is indexed under its key `next_reference[b]`
//!    restricted to each agent's first `achieved_dim` components (jointly: the
//!    `N * achieved_dim` vector; per agent: one key per agent) in a uniform hash grid
//!    of cell side `tolerance` ([`index`]). The index follows the ring: rows are added in
//!    ticket order as they are committed and removed when overwritten.
//! 2. **Sources.** An episode becomes a *source* once it has ended (`end_episode`, or a row
//!    with `terminated` / `truncated`) and every row claimed before the end has been indexed.
//!    Each episode is a source exactly once, in the first pass after it ended, against every
//!    real row stored at that time. Assembled rows are never sources nor references.
//! 3. **Match.** For a source `E_i`, its rows `a` are tried in a seeded random order
//!    ([`assemble::source_order`]). Row `a` (time `p = step(a) + 1`) matches row `b` of
//!    another episode `E_j` (`j != i`, time `q = step(b) + 1`) when
//!    `||next_achieved[a] - next_reference[b]|| <= tolerance` (the reference's first
//!    `achieved_dim` components per agent), i.e.
//!    `||achieved(E_i, p) - s_ref(E_j, q)|| <= tolerance`, with the configured norm (L1, L2 or
//!    L∞) over all agents jointly (default) or over one agent's vectors (`per_agent`). Of all
//!    matching `b`, the one with the smallest `(distance, episode id, step)` is used.
//! 4. **Segment.** `m = min(p', q', max_segment_len)` where `p'` (`q'`) is the number of
//!    consecutive stored steps of `E_i` (`E_j`) ending at `a` (`b`) — `p` and `q` themselves
//!    when the episodes are stored from step 0. Matches with `m < min_segment_len` are
//!    skipped. The segment is the rows of `E_i` at steps `p-m .. p-1`, each with its
//!    `reference` and `next_reference` replaced by those of the row of `E_j` at steps
//!    `q-m .. q-1` (the `t`-th with the `t`-th; all `ref_dim` components), and its reward
//!    recomputed (on the first `achieved_dim` components) by the task's
//!    reward function [`tracking_task::RewardFn`]:
//!    `r_k = f(next_achieved_k, new next_reference_k)` for every relabelled agent `k`
//!    (`f = -scale * |.|_1`, the paper's Eq. 13, by default). Everything else (observations,
//!    dynamic state, action, next state, flags) is `E_i`'s, unchanged. Jointly, every agent is
//!    relabelled; per agent, only the matched agent `k` (the others keep their real reference
//!    and reward). The last row of a segment pairs `achieved(E_i, p)` with `s_ref(E_j, q)`.
//! 5. **Limits.** At most `matches_per_trajectory` matches per source (in per-agent mode an
//!    (agent, row) pair counts as one). Assembled rows go to their own ring region, so their
//!    share of the buffer is at most `max_assembled_share`; `sample` can fix their share of a
//!    batch (`assembled_fraction`).
//!
//! ## Concurrency
//! Writers, samplers, the assembler and `save` run at once. The hot paths (`add`, `sample`)
//! take no lock: an atomic cursor hands out tickets, a per-slot sequence number (seqlock)
//! publishes whole rows ([`ring`]), and the data is stored in atomics so a racing read is
//! detected and retried rather than undefined. The assembler's index sits behind a mutex that
//! only assembly passes (and `save`) take. The protocol is model-checked with loom
//! (`tests/loom.rs`) and stress-tested with checksummed rows (`tests/stress.rs`).
//!
//! ## Modules
//! Dependencies run one way, bottom to top (`tests/structure.rs` checks it):
//! [`error`], `sync` (atomics, swapped for loom's) and [`config`]; [`index`] (the hash grid),
//! [`store`] (the preallocated rows) and [`ring`] (the slot protocol); `storage` (the real and
//! the assembled ring over one store); [`assemble`] (the index of the real rows and the
//! assembly pass, reading and appending rows through the storage); [`buffer`] (the public
//! [`Buffer`]: the storage, the index behind its lock, the ended episodes and the background
//! assembler thread); [`persist`] (the file format).

pub mod assemble;
pub mod buffer;
pub mod config;
pub mod error;
pub mod index;
pub mod persist;
pub mod ring;
mod storage;
pub mod store;
mod sync;

pub use assemble::{source_order, AsmStats, PassReport};
pub use buffer::{Buffer, Stats};
pub use config::{Dims, EaConfig, MatchMode, Norm, MAX_AGENTS, MAX_MATCH_DIM};
pub use error::{BufferError, Result};
pub use persist::{FORMAT_VERSION, OLDEST_FORMAT_VERSION};
pub use store::{Layout, Row, SampleOut, Transitions};
pub use tracking_task::{RewardFn, RewardKind};
