//! Fused forward and backward passes of ensembles of small ReLU MLPs, the networks of masac's
//! learners (every agent's actor, every agent's twin critics).
//!
//! torch runs such a network as a chain of separate kernels (a batched product, a bias, a ReLU,
//! a cast to bfloat16 and back) that each pass over activations larger than a core's cache;
//! here each layer is one product ([`gemm`]: bfloat16 or float32 operands, float32 sums; see
//! [`operand`]) followed by one pass that adds the bias, applies the ReLU and rounds to the
//! operand type while the product is still in the cache ([`mlp`]). The product runs on the fastest unit the CPU has, detected at run
//! time ([`Kernel`]): Intel AMX tiles, AVX512-BF16 dot products, float32 FMA microkernels on
//! AVX-512 or AVX2, or portable loops; the loops around it are compiled for the same vector
//! level ([`Simd`]). The members of an ensemble can be spread over threads ([`Threads`]) with
//! the same results.
//!
//! On top of the passes, [`sac`] runs a whole gradient step of masac's (MA)SAC learner in one
//! call: the losses, the policies' squashing, Adam and the Polyak averaging included.
//!
//! The crate is pure Rust (no Python, no torch); `masac._native` wraps it for the learners.

pub mod bf16;
pub mod gemm;
pub mod layout;
pub mod mlp;
pub mod operand;
pub mod sac;
pub mod threads;

pub use gemm::{Kernel, KernelError, Product, Simd, KERNEL_ENV};
pub use mlp::{Keep, MlpError, MlpShape, ParamGrads, Threads, Workspace};
pub use operand::Operand;
pub use sac::{AdamSlots, Batch, Hyper, Params, SacShape, SacUpdate, Stats, StepTimes};
