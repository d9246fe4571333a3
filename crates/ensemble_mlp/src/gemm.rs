//! The one matrix product of the fused passes: `C = A · B` with bfloat16 operands and float32
//! accumulation, on the fastest unit the CPU offers: Intel AMX tiles, else float32 FMA
//! microkernels on AVX-512F or AVX2 registers, else portable loops.
//!
//! Layouts (all dimensions multiples of the kernel's [`Kernel::granule`]: [`TILE`] = 32 for AMX
//! and the 512-bit kernels, 16 for AVX2 and the portable loops; the callers pad with zeros):
//! - `A` is `m x kd` bfloat16, row-major with leading dimension `lda`;
//! - `B` (`kd x n`) is *pair-packed*: `bp[(p * n + j) * 2 + r] = B[2p + r][j]`, the layout AMX's
//!   `TDPBF16PS` reads (two consecutive rows of `B` interleaved), which any row-major matrix
//!   reaches with [`crate::layout::pair_rows`];
//! - `C` is `m x n` float32, row-major, overwritten.
//!
//! The AMX kernel works on blocks of 32 x 32 of `C` held in four accumulator tiles, loading two
//! tiles of `A` (16 x 32) and two of `B` (16 pair-rows x 16 columns) per step of 32 along `kd`.
//!
//! The FMA kernels widen the bfloat16 operands to float32 (exact: a bfloat16 is the upper half
//! of a float32) and sum each entry of `C` as one chain of fused multiply-adds along `kd`, pair
//! by pair, the odd element of a pair first: `c = fma(A[i][2p], B[2p][j], fma(A[i][2p+1],
//! B[2p+1][j], c))` for `p = 0, 1, ...`, the order `VDPBF16PS` sums in. Every entry is summed
//! that way whatever the register width, so the AVX-512, AVX2 and portable kernels give the
//! same bits (the portable loops use `f32::mul_add`, the same correctly rounded operation), and
//! so does the AVX512-BF16 kernel (tested on an AMD Zen 5; it flushes values below 2^-126 to
//! zero, which the others keep); AMX's tiles sum in an order of their own.
//!
//! A [`Kernel`] is a token: it can only be had from detection ([`Kernel::detect`],
//! [`Kernel::available`], [`Kernel::by_name`]) or from the `unsafe` [`Kernel::new_unchecked`],
//! so that safe code never runs an instruction the CPU lacks.

use crate::operand::Operand;

/// The coarsest granularity of [`gemm`]'s dimensions (AMX's tiles, the 512-bit kernels' blocks
/// of 32 columns): a multiple of it suits every kernel.
pub const TILE: usize = 32;

/// The environment variable that forces a kernel by name (`amx`, `avx512`, `avx2`,
/// `portable`; see [`Kernel::from_env`]): how CI runs the AVX2 and portable paths on an
/// AVX-512 CPU.
pub const KERNEL_ENV: &str = "MASAC_SIMD";

/// The vector instructions the element-wise loops around the products are compiled for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Simd {
    /// AVX-512 F, BW, VL and DQ (512-bit registers).
    Avx512,
    /// AVX2 and FMA (256-bit registers).
    Avx2,
    /// The target's baseline (SSE2 on x86-64, NEON on aarch64).
    Portable,
}

/// The unit the matrix products run on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Product {
    /// Intel AMX tiles (`TDPBF16PS`): Sapphire Rapids and later, Linux 5.16 or later.
    AmxTiles,
    /// AVX512-BF16's pair dot products (`VDPBF16PS`) on 512-bit registers: Cooper Lake, Zen 4
    /// and later.
    DotBf16,
    /// float32 fused multiply-adds on the widened operands, at the [`Simd`] level's width.
    Fma,
}

/// How the passes compute: the product's unit and the loops' vector level, a combination this
/// process can run (see the module's documentation: only detection makes one).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Kernel {
    product: Product,
    simd: Simd,
}

/// A kernel asked for by name that this process cannot run, or a name that is none.
#[derive(Debug, Clone, thiserror::Error, PartialEq, Eq)]
pub enum KernelError {
    #[error("expected 'amx', 'avx512-bf16', 'avx512', 'avx2' or 'portable', got {0:?}")]
    Unknown(String),
    #[error("'{name}' asked for, but {reason}")]
    Unavailable { name: &'static str, reason: String },
}

impl Kernel {
    /// The portable loops: any CPU.
    pub const PORTABLE: Kernel = Kernel {
        product: Product::Fma,
        simd: Simd::Portable,
    };

    /// A kernel from its parts, unchecked.
    ///
    /// # Safety
    /// The CPU and the OS must provide what the parts use for as long as the kernel is used:
    /// [`Simd::Avx512`] needs AVX-512 F, BW, VL and DQ, AVX2 and FMA (float32 operands run the
    /// AVX2 microkernel at that level); [`Simd::Avx2`] needs AVX2 and FMA;
    /// [`Product::AmxTiles`] needs AMX-TILE and AMX-BF16, the tile state granted to this
    /// process, and [`Simd::Avx512`]; [`Product::DotBf16`] needs AVX512-BF16 and
    /// [`Simd::Avx512`].
    pub const unsafe fn new_unchecked(product: Product, simd: Simd) -> Kernel {
        Kernel { product, simd }
    }

    /// The fastest kernel this process may use (AMX, else AVX-512, else AVX2, else portable),
    /// detected once.
    pub fn detect() -> Kernel {
        Kernel::available()[0]
    }

    /// Every kernel this process may use, the fastest first (the portable one last).
    pub fn available() -> Vec<Kernel> {
        static AVAILABLE: std::sync::OnceLock<Vec<Kernel>> = std::sync::OnceLock::new();
        AVAILABLE
            .get_or_init(|| {
                let mut k = Vec::new();
                // SAFETY (each): the parts' requirements were just detected
                if avx512_usable() {
                    if amx_status().is_ok() {
                        k.push(unsafe { Kernel::new_unchecked(Product::AmxTiles, Simd::Avx512) });
                    }
                    if avx512_bf16_usable() {
                        k.push(unsafe { Kernel::new_unchecked(Product::DotBf16, Simd::Avx512) });
                    }
                    k.push(unsafe { Kernel::new_unchecked(Product::Fma, Simd::Avx512) });
                }
                if avx2_usable() {
                    k.push(unsafe { Kernel::new_unchecked(Product::Fma, Simd::Avx2) });
                }
                k.push(Kernel::PORTABLE);
                k
            })
            .clone()
    }

    /// The kernel named `name` (see [`Kernel::name`]), if this process can run it.
    pub fn by_name(name: &str) -> Result<Kernel, KernelError> {
        let (name, reason): (&'static str, String) = match name {
            "portable" => return Ok(Kernel::PORTABLE),
            "amx" => ("amx", amx_status().err().unwrap_or_default()),
            "avx512-bf16" => (
                "avx512-bf16",
                "this CPU lacks AVX512-BF16 or one of AVX-512 F, BW, VL, DQ".into(),
            ),
            "avx512" => (
                "avx512",
                "this CPU lacks one of AVX-512 F, BW, VL, DQ".into(),
            ),
            "avx2" => ("avx2", "this CPU lacks AVX2 or FMA".into()),
            other => return Err(KernelError::Unknown(other.to_string())),
        };
        Kernel::available()
            .into_iter()
            .find(|k| k.name() == name)
            .ok_or(KernelError::Unavailable { name, reason })
    }

    /// The kernel named by the environment variable [`KERNEL_ENV`] when it is set (and not
    /// empty), else [`Kernel::detect`]'s.
    pub fn from_env() -> Result<Kernel, KernelError> {
        match std::env::var(KERNEL_ENV) {
            Ok(name) if !name.is_empty() => Kernel::by_name(&name),
            _ => Ok(Kernel::detect()),
        }
    }

    /// `"amx"`, `"avx512-bf16"`, `"avx512"`, `"avx2"` or `"portable"`.
    pub fn name(self) -> &'static str {
        match (self.product, self.simd) {
            (Product::AmxTiles, _) => "amx",
            (Product::DotBf16, _) => "avx512-bf16",
            (Product::Fma, Simd::Avx512) => "avx512",
            (Product::Fma, Simd::Avx2) => "avx2",
            (Product::Fma, Simd::Portable) => "portable",
        }
    }

    /// The multiple every dimension of this kernel's [`gemm`] must be: [`TILE`] (32) on AMX
    /// tiles and the 512-bit kernels (blocks of 32 columns), 16 on AVX2 and the portable loops.
    /// A finer granule pads less: a network input of 33 is 48 wide rather than 64, and since a
    /// padded pair of zeros adds nothing to a sum, the results' bits do not depend on it.
    pub fn granule(self) -> usize {
        match (self.product, self.simd) {
            (Product::Fma, Simd::Avx2 | Simd::Portable) => 16,
            _ => TILE,
        }
    }

    /// The float32 FMA kernel of this kernel's vector level (itself, for an FMA kernel): the
    /// one float32 operands run on (see [`crate::operand`]).
    pub fn fma(self) -> Kernel {
        Kernel {
            product: Product::Fma,
            simd: self.simd,
        }
    }

    /// The unit the products run on.
    pub fn product(self) -> Product {
        self.product
    }

    /// The vector level of the loops.
    pub fn simd(self) -> Simd {
        self.simd
    }

    /// Why AMX is not usable here, or `None` where it is (the CPU's, or on Linux the
    /// permission request's, reason).
    pub fn amx_unavailable_reason() -> Option<String> {
        amx_status().err()
    }
}

#[cfg(target_arch = "x86_64")]
fn avx512_usable() -> bool {
    // every feature the AVX-512 copies of the loops enable, and the AVX2 microkernel's
    avx2_usable()
        && std::is_x86_feature_detected!("avx512f")
        && std::is_x86_feature_detected!("avx512bw")
        && std::is_x86_feature_detected!("avx512vl")
        && std::is_x86_feature_detected!("avx512dq")
}

#[cfg(target_arch = "x86_64")]
fn avx512_bf16_usable() -> bool {
    std::is_x86_feature_detected!("avx512bf16")
}

#[cfg(not(target_arch = "x86_64"))]
fn avx512_bf16_usable() -> bool {
    false
}

#[cfg(target_arch = "x86_64")]
fn avx2_usable() -> bool {
    std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
}

#[cfg(not(target_arch = "x86_64"))]
fn avx512_usable() -> bool {
    false
}

#[cfg(not(target_arch = "x86_64"))]
fn avx2_usable() -> bool {
    false
}

/// Whether AMX is usable in this process (detected once), else why not.
fn amx_status() -> Result<(), String> {
    static STATUS: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    STATUS.get_or_init(amx_request).clone()
}

#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
fn amx_request() -> Result<(), String> {
    use std::arch::x86_64::__cpuid_count;
    // CPUID leaf 7: EDX bit 22 AMX-BF16, bit 24 AMX-TILE
    let leaf7 = __cpuid_count(7, 0);
    if leaf7.edx & (1 << 22) == 0 || leaf7.edx & (1 << 24) == 0 {
        return Err("this CPU has no AMX tiles (AMX-TILE and AMX-BF16)".into());
    }
    if !avx512_usable() {
        return Err("this CPU has AMX but lacks one of AVX-512 F, BW, VL, DQ".into());
    }
    // The tile data (XTILEDATA, state component 18) is off until a process asks for it.
    const ARCH_REQ_XCOMP_PERM: libc::c_long = 0x1023;
    const XFEATURE_XTILEDATA: libc::c_long = 18;
    // SAFETY: a plain syscall with integer arguments; it only changes this process's permissions
    let granted = unsafe {
        libc::syscall(
            libc::SYS_arch_prctl,
            ARCH_REQ_XCOMP_PERM,
            XFEATURE_XTILEDATA,
        )
    };
    if granted == 0 {
        Ok(())
    } else {
        Err(format!(
            "Linux refused this process the AMX tile state (arch_prctl(ARCH_REQ_XCOMP_PERM): {}; Linux 5.16 or later grants it)",
            std::io::Error::last_os_error()
        ))
    }
}

#[cfg(not(all(target_arch = "x86_64", target_os = "linux")))]
fn amx_request() -> Result<(), String> {
    Err("AMX is used on x86-64 Linux only".into())
}

/// `c (m x n) = a (m x kd, leading dimension lda) · B (pair-packed in bp)`, with bfloat16
/// (`u16`) or float32 operands (see [`crate::operand`]); see the module's documentation for the
/// layouts. Float32 operands run on `kernel`'s FMA kernel ([`Operand::kernel_for`]). Panics if
/// a dimension is not a multiple of the operands' granule on the kernel
/// ([`Operand::granule`]) or a slice is too short (the callers size them).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub fn gemm<E: Operand>(
    kernel: Kernel,
    c: &mut [f32],
    a: &[E],
    lda: usize,
    bp: &[E],
    m: usize,
    n: usize,
    kd: usize,
) {
    let kernel = E::kernel_for(kernel);
    let g = E::granule(kernel);
    assert!(
        m.is_multiple_of(g) && n.is_multiple_of(g) && kd.is_multiple_of(g),
        "gemm: dimensions must be multiples of {g} for {} operands on the {} kernel",
        E::NAME,
        kernel.name()
    );
    assert!(
        m == 0
            || (lda >= kd
                && a.len() >= (m - 1) * lda + kd
                && bp.len() >= kd * n
                && c.len() >= m * n)
    );
    if m == 0 || n == 0 {
        return;
    }
    // SAFETY: the kernel is `kernel_for` of a token and the lengths are checked above
    unsafe { E::product(kernel, c, a, lda, bp, m, n, kd) }
}

/// [`gemm`]'s bfloat16 products on checked arguments.
///
/// # Safety
/// `kernel` is a token's (see [`Kernel`]); the slices hold what [`gemm`] checks.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(crate) unsafe fn product_bf16(
    kernel: Kernel,
    c: &mut [f32],
    a: &[u16],
    lda: usize,
    bp: &[u16],
    m: usize,
    n: usize,
    kd: usize,
) {
    #[cfg(target_arch = "x86_64")]
    let (c_ptr, a_ptr, b_ptr) = (c.as_mut_ptr(), a.as_ptr(), bp.as_ptr());
    match (kernel.product, kernel.simd) {
        // SAFETY (each): the kernel token guarantees the instructions (see `Kernel`), and every
        // access stays inside the slices (the caller's contract)
        #[cfg(target_arch = "x86_64")]
        (Product::AmxTiles, _) => unsafe { gemm_amx(c_ptr, a_ptr, lda, b_ptr, m, n, kd) },
        #[cfg(target_arch = "x86_64")]
        (Product::DotBf16, _) => unsafe { gemm_dot_bf16(c_ptr, a_ptr, lda, b_ptr, m, n, kd) },
        #[cfg(target_arch = "x86_64")]
        (Product::Fma, Simd::Avx512) => unsafe {
            gemm_fma_avx512(c_ptr, a_ptr, lda, b_ptr, m, n, kd)
        },
        #[cfg(target_arch = "x86_64")]
        (Product::Fma, Simd::Avx2) => unsafe { gemm_fma_avx2(c_ptr, a_ptr, lda, b_ptr, m, n, kd) },
        _ => gemm_portable(c, a, lda, bp, m, n, kd),
    }
}

/// [`gemm`]'s float32 products on checked arguments: the AVX2 microkernel at the AVX-512 and
/// AVX2 levels (every AVX-512 CPU has AVX2 and FMA: detection checks them), else the portable
/// loops. Both sum every entry as one chain of fused multiply-adds in the order of the
/// bfloat16 FMA kernels, so they give the same bits.
///
/// # Safety
/// `kernel` is an FMA kernel of a token's vector level; the slices hold what [`gemm`] checks.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(crate) unsafe fn product_f32(
    kernel: Kernel,
    c: &mut [f32],
    a: &[f32],
    lda: usize,
    bp: &[f32],
    m: usize,
    n: usize,
    kd: usize,
) {
    match kernel.simd {
        // SAFETY: the level's token implies AVX2 and FMA (see `Kernel::new_unchecked`); the
        // accesses stay inside the slices (the caller's contract)
        #[cfg(target_arch = "x86_64")]
        Simd::Avx512 | Simd::Avx2 => unsafe {
            gemm_f32_avx2(c.as_mut_ptr(), a.as_ptr(), lda, bp.as_ptr(), m, n, kd)
        },
        _ => gemm_portable(c, a, lda, bp, m, n, kd),
    }
}

/// The portable loops: each entry one chain of `mul_add`s in the order of `kd` (the FMA
/// kernels' arithmetic). A pair of zero operands is skipped: adding `0 * b` (finite `b`) to a
/// sum that started at `+0` changes no bit.
fn gemm_portable<E: Operand>(
    c: &mut [f32],
    a: &[E],
    lda: usize,
    bp: &[E],
    m: usize,
    n: usize,
    kd: usize,
) {
    for i in 0..m {
        let row = &mut c[i * n..(i + 1) * n];
        row.fill(0.0);
        for p in 0..kd / 2 {
            let a0 = a[i * lda + 2 * p].to_f32();
            let a1 = a[i * lda + 2 * p + 1].to_f32();
            if a0 == 0.0 && a1 == 0.0 {
                continue;
            }
            let b = &bp[p * n * 2..(p + 1) * n * 2];
            for (j, cj) in row.iter_mut().enumerate() {
                let s = a1.mul_add(b[2 * j + 1].to_f32(), *cj);
                *cj = a0.mul_add(b[2 * j].to_f32(), s);
            }
        }
    }
}

/// The AVX-512 FMA kernel: blocks of 8 rows x 32 columns of `C` in 16 registers; per pair of
/// `kd`, two words of `B` per column (one load of 16 pairs) widened into its two rows, each
/// row of `A`'s pair broadcast and widened the same way.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn gemm_fma_avx512(
    c: *mut f32,
    a: *const u16,
    lda: usize,
    bp: *const u16,
    m: usize,
    n: usize,
    kd: usize,
) {
    use std::arch::x86_64::*;
    const MR: usize = 8;
    let hi = _mm512_set1_epi32(0xffff_0000u32 as i32);
    let words = bp as *const u32;
    for j in (0..n).step_by(32) {
        for i in (0..m).step_by(MR) {
            let mut acc = [[_mm512_setzero_ps(); 2]; MR];
            for p in 0..kd / 2 {
                let w = words.add(p * n + j);
                let w0 = _mm512_loadu_si512(w as *const __m512i);
                let w1 = _mm512_loadu_si512(w.add(16) as *const __m512i);
                let b00 = _mm512_castsi512_ps(_mm512_slli_epi32::<16>(w0));
                let b01 = _mm512_castsi512_ps(_mm512_and_si512(w0, hi));
                let b10 = _mm512_castsi512_ps(_mm512_slli_epi32::<16>(w1));
                let b11 = _mm512_castsi512_ps(_mm512_and_si512(w1, hi));
                for (r, acc) in acc.iter_mut().enumerate() {
                    let aw = (a.add((i + r) * lda + 2 * p) as *const u32).read_unaligned();
                    let a0 = _mm512_set1_ps(f32::from_bits(aw << 16));
                    let a1 = _mm512_set1_ps(f32::from_bits(aw & 0xffff_0000));
                    acc[0] = _mm512_fmadd_ps(a0, b00, _mm512_fmadd_ps(a1, b01, acc[0]));
                    acc[1] = _mm512_fmadd_ps(a0, b10, _mm512_fmadd_ps(a1, b11, acc[1]));
                }
            }
            for (r, acc) in acc.iter().enumerate() {
                let out = c.add((i + r) * n + j);
                _mm512_storeu_ps(out, acc[0]);
                _mm512_storeu_ps(out.add(16), acc[1]);
            }
        }
    }
}

/// The AVX512-BF16 kernel: the blocks of [`gemm_fma_avx512`], each pair of `kd` one
/// `VDPBF16PS` per 16 columns on the words of `B` as they are (no widening), `A`'s pair
/// broadcast as one word.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bf16")]
unsafe fn gemm_dot_bf16(
    c: *mut f32,
    a: *const u16,
    lda: usize,
    bp: *const u16,
    m: usize,
    n: usize,
    kd: usize,
) {
    use std::arch::x86_64::*;
    const MR: usize = 8;
    let words = bp as *const u32;
    for j in (0..n).step_by(32) {
        for i in (0..m).step_by(MR) {
            let mut acc = [[_mm512_setzero_ps(); 2]; MR];
            for p in 0..kd / 2 {
                let w = words.add(p * n + j);
                // 64 bytes of bfloat16 pairs each, reinterpreted as what they are
                let b0: __m512bh = std::mem::transmute(_mm512_loadu_si512(w as *const __m512i));
                let b1: __m512bh =
                    std::mem::transmute(_mm512_loadu_si512(w.add(16) as *const __m512i));
                for (r, acc) in acc.iter_mut().enumerate() {
                    let aw = (a.add((i + r) * lda + 2 * p) as *const u32).read_unaligned();
                    let av: __m512bh = std::mem::transmute(_mm512_set1_epi32(aw as i32));
                    acc[0] = _mm512_dpbf16_ps(acc[0], av, b0);
                    acc[1] = _mm512_dpbf16_ps(acc[1], av, b1);
                }
            }
            for (r, acc) in acc.iter().enumerate() {
                let out = c.add((i + r) * n + j);
                _mm512_storeu_ps(out, acc[0]);
                _mm512_storeu_ps(out.add(16), acc[1]);
            }
        }
    }
}

/// The AVX2 FMA kernel: blocks of 6 rows x 16 columns of `C` in 12 of the 16 registers (the
/// rows beyond a multiple of 6 in a block of 4 or 2). The operands are widened to float32
/// first, into scratch of the calling thread's: `A`'s rows as they are, `B` in panels of 16
/// columns (each panel `kd` rows of 16 contiguous floats), so that the inner loop is nothing
/// but loads, broadcasts from memory and fused multiply-adds. Widening inside the loop (a mask
/// or a shift per operand) took the FMA units' ports on Zen 3: the kernel ran at 53 % of the
/// 256-bit peak there. Per pair of `kd`, every entry's odd product is added before its even
/// one, as in [`gemm_fma_avx512`], so the accumulation order of every entry, hence its bits,
/// is that of the other FMA kernels.
///
/// # Safety
/// The CPU has AVX2 and FMA; `c`, `a` and `bp` hold what [`gemm`] checks.
#[cfg(target_arch = "x86_64")]
unsafe fn gemm_fma_avx2(
    c: *mut f32,
    a: *const u16,
    lda: usize,
    bp: *const u16,
    m: usize,
    n: usize,
    kd: usize,
) {
    use std::cell::RefCell;
    thread_local! {
        /// `A` and `B` widened, grown to the largest product this thread has run
        static WIDENED: RefCell<(Vec<f32>, Vec<f32>)> = const { RefCell::new((Vec::new(), Vec::new())) };
    }
    WIDENED.with_borrow_mut(|(aw, bw)| {
        if aw.len() < m * kd {
            aw.resize(m * kd, 0.0);
        }
        if bw.len() < kd * n {
            bw.resize(kd * n, 0.0);
        }
        // SAFETY: the caller's contract; the scratch holds m x kd and kd x n floats
        unsafe {
            widen_avx2(aw.as_mut_ptr(), bw.as_mut_ptr(), a, lda, bp, m, n, kd);
            blocks_avx2(c, aw.as_ptr(), kd, bw.as_ptr(), m, n, kd);
        }
    })
}

/// `aw (m x kd)` = `A` widened, row-major; `bw` = `B` widened in panels of 16 columns:
/// `bw[(j / 16 * kd + k) * 16 + j % 16] = B[k][j]`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn widen_avx2(
    aw: *mut f32,
    bw: *mut f32,
    a: *const u16,
    lda: usize,
    bp: *const u16,
    m: usize,
    n: usize,
    kd: usize,
) {
    use std::arch::x86_64::*;
    // `kd` is a multiple of the granule, 16: A's rows go 8 words at a time
    for i in 0..m {
        for k in (0..kd).step_by(8) {
            let x = _mm_loadu_si128(a.add(i * lda + k) as *const __m128i);
            let wide = _mm256_slli_epi32::<16>(_mm256_cvtepu16_epi32(x));
            _mm256_storeu_ps(aw.add(i * kd + k), _mm256_castsi256_ps(wide));
        }
    }
    // B's words hold a pair of rows each: the even row below, the odd one above
    let hi = _mm256_set1_epi32(0xffff_0000u32 as i32);
    let words = bp as *const u32;
    for jb in (0..n).step_by(16) {
        let panel = bw.add(jb * kd);
        for p in 0..kd / 2 {
            for half in [0, 8] {
                let w = _mm256_loadu_si256(words.add(p * n + jb + half) as *const __m256i);
                let even = _mm256_castsi256_ps(_mm256_slli_epi32::<16>(w));
                let odd = _mm256_castsi256_ps(_mm256_and_si256(w, hi));
                _mm256_storeu_ps(panel.add(2 * p * 16 + half), even);
                _mm256_storeu_ps(panel.add((2 * p + 1) * 16 + half), odd);
            }
        }
    }
}

/// The blocks of [`gemm_fma_avx2`] and [`gemm_f32_avx2`] on float32 rows `aw` (leading
/// dimension `lda`) and `B` in panels of 16 columns.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn blocks_avx2(
    c: *mut f32,
    aw: *const f32,
    lda: usize,
    bw: *const f32,
    m: usize,
    n: usize,
    kd: usize,
) {
    const MR: usize = 6;
    for j in (0..n).step_by(16) {
        let panel = bw.add(j * kd);
        let mut i = 0;
        while i + MR <= m {
            block_avx2::<MR>(c, aw, lda, panel, n, kd, i, j);
            i += MR;
        }
        if i + 4 <= m {
            block_avx2::<4>(c, aw, lda, panel, n, kd, i, j);
            i += 4;
        }
        if i + 2 <= m {
            block_avx2::<2>(c, aw, lda, panel, n, kd, i, j);
        }
    }
}

/// `R` rows from row `i` x the 16 columns from column `j` of [`gemm_fma_avx2`]'s `C`, from the
/// float32 rows `aw` (leading dimension `lda`) and the panel of `B` holding those columns.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
#[allow(clippy::too_many_arguments)]
unsafe fn block_avx2<const R: usize>(
    c: *mut f32,
    aw: *const f32,
    lda: usize,
    panel: *const f32,
    n: usize,
    kd: usize,
    i: usize,
    j: usize,
) {
    use std::arch::x86_64::*;
    let mut acc = [[_mm256_setzero_ps(); 2]; R];
    for p in 0..kd / 2 {
        // the odd element of the pair first, then the even one
        for k in [2 * p + 1, 2 * p] {
            let b = panel.add(k * 16);
            let b0 = _mm256_loadu_ps(b);
            let b1 = _mm256_loadu_ps(b.add(8));
            for (r, acc) in acc.iter_mut().enumerate() {
                let av = _mm256_broadcast_ss(&*aw.add((i + r) * lda + k));
                acc[0] = _mm256_fmadd_ps(av, b0, acc[0]);
                acc[1] = _mm256_fmadd_ps(av, b1, acc[1]);
            }
        }
    }
    for (r, acc) in acc.iter().enumerate() {
        let out = c.add((i + r) * n + j);
        _mm256_storeu_ps(out, acc[0]);
        _mm256_storeu_ps(out.add(8), acc[1]);
    }
}

/// The AVX2 kernel for float32 operands: `B` (pair-packed float32) rearranged into the
/// panels of 16 columns of [`gemm_fma_avx2`] in the calling thread's scratch, then the same
/// blocks on `A`'s rows as they are: the same order of fused multiply-adds, so the same bits
/// as [`gemm_portable`] on these operands.
///
/// # Safety
/// The CPU has AVX2 and FMA; `c`, `a` and `bp` hold what [`gemm`] checks.
#[cfg(target_arch = "x86_64")]
unsafe fn gemm_f32_avx2(
    c: *mut f32,
    a: *const f32,
    lda: usize,
    bp: *const f32,
    m: usize,
    n: usize,
    kd: usize,
) {
    use std::cell::RefCell;
    thread_local! {
        /// `B` in panels, grown to the largest product this thread has run
        static PANELS: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
    }
    PANELS.with_borrow_mut(|bw| {
        if bw.len() < kd * n {
            bw.resize(kd * n, 0.0);
        }
        // SAFETY: the caller's contract; the scratch holds kd x n floats
        unsafe {
            panels_f32_avx2(bw.as_mut_ptr(), bp, n, kd);
            blocks_avx2(c, a, lda, bw.as_ptr(), m, n, kd);
        }
    })
}

/// `bw[(j / 16 * kd + k) * 16 + j % 16] = B[k][j]` from the pair-packed float32 `bp`
/// (`bp[(p * n + j) * 2 + r] = B[2p + r][j]`): eight columns' pairs at a time split into the
/// even and the odd row.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn panels_f32_avx2(bw: *mut f32, bp: *const f32, n: usize, kd: usize) {
    use std::arch::x86_64::*;
    for jb in (0..n).step_by(16) {
        let panel = bw.add(jb * kd);
        for p in 0..kd / 2 {
            for half in [0, 8] {
                let src = bp.add((p * n + jb + half) * 2);
                // columns j..j+4 and j+4..j+8 of both rows, interleaved
                let v0 = _mm256_loadu_ps(src);
                let v1 = _mm256_loadu_ps(src.add(8));
                // per 128-bit lane: the even (odd) elements of v0's lane, then of v1's; the
                // 64-bit quarters then come in column order 0-1, 4-5, 2-3, 6-7
                let even = _mm256_shuffle_ps::<0b10_00_10_00>(v0, v1);
                let odd = _mm256_shuffle_ps::<0b11_01_11_01>(v0, v1);
                let order = |v: __m256| {
                    _mm256_castpd_ps(_mm256_permute4x64_pd::<0b11_01_10_00>(_mm256_castps_pd(v)))
                };
                _mm256_storeu_ps(panel.add(2 * p * 16 + half), order(even));
                _mm256_storeu_ps(panel.add((2 * p + 1) * 16 + half), order(odd));
            }
        }
    }
}

/// The tile configuration `LDTILECFG` reads: palette 1, every tile 16 rows of 64 bytes.
#[cfg(target_arch = "x86_64")]
#[repr(C, align(64))]
struct TileConfig {
    palette: u8,
    start_row: u8,
    _reserved: [u8; 14],
    colsb: [u16; 8],
    _reserved2: [u8; 16],
    rows: [u8; 8],
    _reserved3: [u8; 8],
}

#[cfg(target_arch = "x86_64")]
unsafe fn gemm_amx(
    c: *mut f32,
    a: *const u16,
    lda: usize,
    bp: *const u16,
    m: usize,
    n: usize,
    kd: usize,
) {
    use std::arch::asm;
    let config = TileConfig {
        palette: 1,
        start_row: 0,
        _reserved: [0; 14],
        colsb: [64; 8],
        _reserved2: [0; 16],
        rows: [16; 8],
        _reserved3: [0; 8],
    };
    let (sa, sb, sc) = (lda * 2, n * 4, n * 4); // strides in bytes
    asm!("ldtilecfg [{}]", in(reg) &config as *const TileConfig, options(nostack, readonly));
    for i in (0..m).step_by(32) {
        for j in (0..n).step_by(32) {
            asm!(
                "tilezero tmm0",
                "tilezero tmm1",
                "tilezero tmm2",
                "tilezero tmm3",
                options(nostack, nomem)
            );
            for k in (0..kd).step_by(32) {
                let a0 = a.add(i * lda + k);
                let a1 = a.add((i + 16) * lda + k);
                let b0 = bp.add((k / 2) * n * 2 + j * 2);
                let b1 = b0.add(32);
                asm!(
                    "tileloadd tmm4, [{a0} + {sa}*1]",
                    "tileloadd tmm6, [{b0} + {sb}*1]",
                    "tdpbf16ps tmm0, tmm4, tmm6",
                    "tileloadd tmm7, [{b1} + {sb}*1]",
                    "tdpbf16ps tmm1, tmm4, tmm7",
                    "tileloadd tmm5, [{a1} + {sa}*1]",
                    "tdpbf16ps tmm2, tmm5, tmm6",
                    "tdpbf16ps tmm3, tmm5, tmm7",
                    a0 = in(reg) a0, a1 = in(reg) a1, b0 = in(reg) b0, b1 = in(reg) b1,
                    sa = in(reg) sa, sb = in(reg) sb,
                    options(nostack, readonly),
                );
            }
            let c00 = c.add(i * n + j);
            let c01 = c00.add(16);
            let c10 = c.add((i + 16) * n + j);
            let c11 = c10.add(16);
            asm!(
                "tilestored [{c00} + {sc}*1], tmm0",
                "tilestored [{c01} + {sc}*1], tmm1",
                "tilestored [{c10} + {sc}*1], tmm2",
                "tilestored [{c11} + {sc}*1], tmm3",
                c00 = in(reg) c00, c01 = in(reg) c01, c10 = in(reg) c10, c11 = in(reg) c11,
                sc = in(reg) sc,
                options(nostack),
            );
        }
    }
    asm!("tilerelease", options(nostack, nomem));
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bf16;

    fn product(kernel: Kernel, m: usize, n: usize, kd: usize, a: &[u16], b: &[u16]) -> Vec<f32> {
        let mut words = vec![0u32; kd / 2 * n];
        crate::layout::pair_rows(&mut words, b, n, kd, n);
        let bp = crate::layout::as_u16(&words);
        let mut c = vec![f32::NAN; m * n];
        gemm(kernel, &mut c, a, kd, bp, m, n, kd);
        c
    }

    fn product_check(kernel: Kernel, m: usize, n: usize, kd: usize) {
        let a: Vec<u16> = (0..m * kd)
            .map(|i| bf16::from_f32(((i * 7 % 23) as f32 - 11.0) / 8.0))
            .collect();
        let b: Vec<u16> = (0..kd * n)
            .map(|i| bf16::from_f32(((i * 5 % 17) as f32 - 8.0) / 4.0))
            .collect();
        let c = product(kernel, m, n, kd, &a, &b);
        for i in 0..m {
            for j in 0..n {
                let exact: f64 = (0..kd)
                    .map(|l| bf16::to_f32(a[i * kd + l]) as f64 * bf16::to_f32(b[l * n + j]) as f64)
                    .sum();
                // the operands are multiples of 1/32 with small sums: float32 holds them exactly
                assert_eq!(c[i * n + j] as f64, exact, "{kernel:?} at ({i}, {j})");
            }
        }
    }

    /// The kernels named, those this CPU cannot run reported as skipped.
    fn runnable(names: &[&str]) -> Vec<Kernel> {
        names
            .iter()
            .filter_map(|name| match Kernel::by_name(name) {
                Ok(k) => Some(k),
                Err(e) => {
                    eprintln!("skipped the {name} kernel: {e}");
                    None
                }
            })
            .collect()
    }

    #[test]
    fn every_kernel_is_exact_on_representable_sums() {
        for kernel in runnable(&["amx", "avx512-bf16", "avx512", "avx2", "portable"]) {
            product_check(kernel, 64, 96, 128);
            product_check(kernel, 32, 32, 32);
        }
    }

    #[test]
    fn the_finer_granule_of_avx2_and_portable_products_is_exact() {
        // dimensions of 16 and 48, not multiples of 32: the 6-row blocks, their 4- and 2-row
        // tails and one panel of 16 columns
        for kernel in runnable(&["avx2", "portable"]) {
            assert_eq!(kernel.granule(), 16);
            product_check(kernel, 48, 16, 48);
            product_check(kernel, 16, 48, 16);
            product_check(kernel, 80, 32, 112);
        }
        // SAFETY: the tokens are only asked for their granule, never run
        let coarse = unsafe {
            [
                Kernel::new_unchecked(Product::AmxTiles, Simd::Avx512),
                Kernel::new_unchecked(Product::DotBf16, Simd::Avx512),
                Kernel::new_unchecked(Product::Fma, Simd::Avx512),
            ]
        };
        assert!(coarse.iter().all(|k| k.granule() == TILE));
    }

    #[test]
    #[should_panic(expected = "multiples of 16 for bf16 operands on the portable kernel")]
    fn a_product_off_the_granule_is_refused() {
        let (m, n, kd) = (8, 16, 16);
        let mut c = vec![0.0; m * n];
        gemm(Kernel::PORTABLE, &mut c, &[0; 128], kd, &[0; 256], m, n, kd);
    }

    #[test]
    fn fma_kernels_give_the_same_bits_at_every_width() {
        // inexact sums (random operands): the one chain of fused multiply-adds per entry
        let (m, n, kd) = (64, 96, 160);
        let mut s = 12345u32;
        let mut rnd = || {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            bf16::from_f32((s >> 8) as f32 / (1u32 << 24) as f32 - 0.5)
        };
        let a: Vec<u16> = (0..m * kd).map(|_| rnd()).collect();
        let b: Vec<u16> = (0..kd * n).map(|_| rnd()).collect();
        let want = product(Kernel::PORTABLE, m, n, kd, &a, &b);
        let mut exact_bits = 0;
        for kernel in runnable(&["avx512-bf16", "avx512", "avx2"]) {
            let got = product(kernel, m, n, kd, &a, &b);
            assert!(
                got.iter()
                    .zip(&want)
                    .all(|(x, y)| x.to_bits() == y.to_bits()),
                "{kernel:?} differs from the portable loops"
            );
            exact_bits += 1;
        }
        if exact_bits == 0 {
            eprintln!("skipped: no FMA kernel but the portable one runs here");
        }
    }

    /// `A (m x kd) · B (kd x n)` with float32 operands on `kernel` (B pair-packed first).
    fn product_f32(
        kernel: Kernel,
        m: usize,
        n: usize,
        kd: usize,
        a: &[f32],
        b: &[f32],
    ) -> Vec<f32> {
        let mut pairs = vec![[0f32; 2]; kd / 2 * n];
        crate::layout::pair_rows(&mut pairs, b, n, kd, n);
        let mut c = vec![f32::NAN; m * n];
        gemm(kernel, &mut c, a, kd, f32::unpair(&pairs), m, n, kd);
        c
    }

    #[test]
    fn float32_operands_are_summed_as_one_fma_chain_per_entry_on_every_kernel() {
        // random float32 operands (no bfloat16 rounding): every kernel gives the bits of the
        // chain `c = fma(a[2p], b[2p], fma(a[2p+1], b[2p+1], c))` written out here, at shapes
        // with 6-, 4- and 2-row blocks and one or several panels
        let mut s = 987u32;
        let mut rnd = || {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            (s >> 8) as f32 / (1u32 << 24) as f32 - 0.5
        };
        for (m, n, kd) in [(64, 96, 160), (48, 16, 48), (80, 32, 112), (16, 48, 16)] {
            let a: Vec<f32> = (0..m * kd).map(|_| rnd()).collect();
            let b: Vec<f32> = (0..kd * n).map(|_| rnd()).collect();
            let want: Vec<f32> = (0..m * n)
                .map(|e| {
                    let (i, j) = (e / n, e % n);
                    (0..kd / 2).fold(0f32, |c, p| {
                        let odd = a[i * kd + 2 * p + 1].mul_add(b[(2 * p + 1) * n + j], c);
                        a[i * kd + 2 * p].mul_add(b[2 * p * n + j], odd)
                    })
                })
                .collect();
            for kernel in Kernel::available() {
                let got = product_f32(kernel, m, n, kd, &a, &b);
                assert!(
                    got.iter()
                        .zip(&want)
                        .all(|(x, y)| x.to_bits() == y.to_bits()),
                    "float32 on {} ({m}x{n}x{kd}) differs from the FMA chain",
                    kernel.name()
                );
            }
        }
    }

    #[test]
    fn float32_products_keep_what_bfloat16_would_round_away() {
        // 1 + 2^-10 is no bfloat16: float32 operands multiply it as it is
        let (m, n, kd) = (16, 16, 16);
        let a = vec![1.0 + 1.0 / 1024.0; m * kd];
        let b = vec![1.0f32; kd * n];
        for kernel in Kernel::available() {
            let c = product_f32(kernel, m, n, kd, &a, &b);
            assert!(
                c.iter().all(|&v| v == 16.0 + 16.0 / 1024.0),
                "{}",
                kernel.name()
            );
        }
    }

    #[test]
    fn detection_lists_the_portable_kernel_last_and_names_round_trip() {
        let all = Kernel::available();
        assert_eq!(*all.last().unwrap(), Kernel::PORTABLE);
        assert_eq!(Kernel::detect(), all[0]);
        for k in &all {
            assert_eq!(Kernel::by_name(k.name()), Ok(*k));
            if k.product() == Product::AmxTiles {
                assert_eq!(k.simd(), Simd::Avx512);
            }
        }
        assert!(matches!(
            Kernel::by_name("gpu"),
            Err(KernelError::Unknown(_))
        ));
        if Kernel::amx_unavailable_reason().is_some() {
            let err = Kernel::by_name("amx").unwrap_err();
            assert!(
                err.to_string().starts_with("'amx' asked for, but "),
                "{err}"
            );
        }
    }
}
