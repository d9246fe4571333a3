//! What the products of the fused passes multiply: bfloat16 or float32 operands.
//!
//! Every pass is written once, generic over an [`Operand`]: the type the network's input, its
//! activations, its weights and its gradients are rounded to before a product. The sums, the
//! biases, the output layer and everything around the passes are float32 either way.
//!
//! - **bfloat16** (`u16`, the raw bits; see [`crate::bf16`]): half the memory, and the operand
//!   that AMX tiles and AVX512-BF16's dot products multiply natively. It rounds every operand
//!   to 8 significant bits.
//! - **float32** (`f32`): no rounding at all, so the passes compute what torch's float32 does
//!   (in another summation order). On a CPU whose products are float32 fused multiply-adds
//!   anyway (AVX2, AVX-512F without BF16, the portable loops) the products cost the same:
//!   there bfloat16 operands are widened to float32 before they are multiplied. What moves
//!   around them is twice the bytes (a few per cent of a whole update, BENCHMARKS.md).
//!
//! Float32 products run on the float32 FMA kernels only: a kernel asked for with AMX tiles or
//! AVX512-BF16 computes them on the FMA kernel of its vector level ([`Operand::kernel_for`]).
//! The AVX2 microkernel multiplies them on AVX-512 CPUs too (a 512-bit float32 microkernel is
//! not written yet).

use crate::bf16;
use crate::gemm::{self, Kernel};
use crate::layout;

/// An element type the products multiply (see the module's documentation): `u16` holding
/// bfloat16 bits, or `f32`.
pub trait Operand: Copy + Default + PartialEq + Send + Sync + std::fmt::Debug + 'static {
    /// Two operands of consecutive rows of a pair-packed matrix, the even row's first in
    /// memory (see [`crate::gemm`]'s layouts).
    type Pair: Copy + Default + Send + Sync + 'static;

    /// `"bf16"` or `"fp32"`.
    const NAME: &'static str;

    /// `x` rounded to this type (to nearest, ties to even; a NaN stays a NaN).
    fn from_f32(x: f32) -> Self;

    /// The float32 of the same value (exact).
    fn to_f32(self) -> f32;

    /// `lo` and `hi` as one pair.
    fn pair(lo: Self, hi: Self) -> Self::Pair;

    /// The operands of a slice of pairs, in memory order.
    fn unpair(pairs: &[Self::Pair]) -> &[Self];

    /// The operands of a slice of pairs, to write.
    fn unpair_mut(pairs: &mut [Self::Pair]) -> &mut [Self];

    /// Whether a ReLU output is active (above zero): where its gradient passes.
    fn is_positive(self) -> bool;

    /// The kernel these operands' products run on when `kernel` is asked for: `kernel`
    /// itself for bfloat16, its vector level's FMA kernel for float32.
    fn kernel_for(kernel: Kernel) -> Kernel;

    /// The multiple every dimension of a product must be on `kernel` (see
    /// [`Kernel::granule`]).
    fn granule(kernel: Kernel) -> usize;

    /// `dst (cols, rows) = src (rows, cols)` for pairs, leading dimensions `ld_src` and
    /// `ld_dst`; `rows` and `cols` are multiples of 16. `avx512`: the caller runs AVX-512.
    #[allow(clippy::too_many_arguments)]
    fn transpose_pairs(
        dst: &mut [Self::Pair],
        ld_dst: usize,
        src: &[Self::Pair],
        ld_src: usize,
        rows: usize,
        cols: usize,
        avx512: bool,
    );

    /// The product of [`gemm::gemm`] on checked arguments.
    ///
    /// # Safety
    /// `kernel` is `Self::kernel_for` of a kernel token, and the slices hold what
    /// [`gemm::gemm`] checks.
    #[allow(clippy::too_many_arguments)]
    unsafe fn product(
        kernel: Kernel,
        c: &mut [f32],
        a: &[Self],
        lda: usize,
        bp: &[Self],
        m: usize,
        n: usize,
        kd: usize,
    );
}

/// bfloat16 operands, as their raw bits.
impl Operand for u16 {
    type Pair = u32;
    const NAME: &'static str = "bf16";

    #[inline(always)]
    fn from_f32(x: f32) -> u16 {
        bf16::from_f32(x)
    }

    #[inline(always)]
    fn to_f32(self) -> f32 {
        bf16::to_f32(self)
    }

    #[inline(always)]
    fn pair(lo: u16, hi: u16) -> u32 {
        lo as u32 | (hi as u32) << 16
    }

    #[inline(always)]
    fn unpair(pairs: &[u32]) -> &[u16] {
        layout::as_u16(pairs)
    }

    #[inline(always)]
    fn unpair_mut(pairs: &mut [u32]) -> &mut [u16] {
        layout::as_u16_mut(pairs)
    }

    #[inline(always)]
    fn is_positive(self) -> bool {
        // sign clear and not zero
        self != 0 && self & 0x8000 == 0
    }

    fn kernel_for(kernel: Kernel) -> Kernel {
        kernel
    }

    fn granule(kernel: Kernel) -> usize {
        kernel.granule()
    }

    #[inline(always)]
    fn transpose_pairs(
        dst: &mut [u32],
        ld_dst: usize,
        src: &[u32],
        ld_src: usize,
        rows: usize,
        cols: usize,
        avx512: bool,
    ) {
        layout::transpose_u32(dst, ld_dst, src, ld_src, rows, cols, avx512)
    }

    #[inline(always)]
    unsafe fn product(
        kernel: Kernel,
        c: &mut [f32],
        a: &[u16],
        lda: usize,
        bp: &[u16],
        m: usize,
        n: usize,
        kd: usize,
    ) {
        gemm::product_bf16(kernel, c, a, lda, bp, m, n, kd)
    }
}

/// float32 operands.
impl Operand for f32 {
    type Pair = [f32; 2];
    const NAME: &'static str = "fp32";

    #[inline(always)]
    fn from_f32(x: f32) -> f32 {
        x
    }

    #[inline(always)]
    fn to_f32(self) -> f32 {
        self
    }

    #[inline(always)]
    fn pair(lo: f32, hi: f32) -> [f32; 2] {
        [lo, hi]
    }

    #[inline(always)]
    fn unpair(pairs: &[[f32; 2]]) -> &[f32] {
        pairs.as_flattened()
    }

    #[inline(always)]
    fn unpair_mut(pairs: &mut [[f32; 2]]) -> &mut [f32] {
        pairs.as_flattened_mut()
    }

    #[inline(always)]
    fn is_positive(self) -> bool {
        self > 0.0
    }

    fn kernel_for(kernel: Kernel) -> Kernel {
        kernel.fma()
    }

    fn granule(_kernel: Kernel) -> usize {
        // the float32 kernels work on panels of 16 columns, at every vector level
        16
    }

    #[inline(always)]
    fn transpose_pairs(
        dst: &mut [[f32; 2]],
        ld_dst: usize,
        src: &[[f32; 2]],
        ld_src: usize,
        rows: usize,
        cols: usize,
        _avx512: bool,
    ) {
        layout::transpose(dst, ld_dst, src, ld_src, rows, cols)
    }

    #[inline(always)]
    unsafe fn product(
        kernel: Kernel,
        c: &mut [f32],
        a: &[f32],
        lda: usize,
        bp: &[f32],
        m: usize,
        n: usize,
        kd: usize,
    ) {
        gemm::product_f32(kernel, c, a, lda, bp, m, n, kd)
    }
}
