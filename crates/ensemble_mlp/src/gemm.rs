//! The one matrix product of the fused passes: `C = A · B` with bfloat16 operands and float32
//! accumulation, on Intel AMX tiles where the CPU and the OS provide them, portable code
//! elsewhere.
//!
//! Layouts (all dimensions multiples of [`TILE`] = 32, the callers pad with zeros):
//! - `A` is `m x kd` bfloat16, row-major with leading dimension `lda`;
//! - `B` (`kd x n`) is *pair-packed*: `bp[(p * n + j) * 2 + r] = B[2p + r][j]`, the layout AMX's
//!   `TDPBF16PS` reads (two consecutive rows of `B` interleaved), which any row-major matrix
//!   reaches with [`crate::layout::pair_rows`];
//! - `C` is `m x n` float32, row-major, overwritten.
//!
//! The AMX kernel works on blocks of 32 x 32 of `C` held in four accumulator tiles, loading two
//! tiles of `A` (16 x 32) and two of `B` (16 pair-rows x 16 columns) per step of 32 along `kd`.

use crate::bf16;

/// The granularity of every dimension of [`gemm`].
pub const TILE: usize = 32;

/// How [`gemm`] computes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// Intel AMX tiles (`TDPBF16PS`): Sapphire Rapids and later, Linux 5.16 or later.
    Amx,
    /// Plain loops (any CPU): the same products, summed in another order.
    Portable,
}

impl Kernel {
    /// The fastest kernel this process may use: AMX when the CPU has AMX-BF16 and the kernel
    /// granted this process the tile state, else the portable loops.
    pub fn detect() -> Kernel {
        static DETECTED: std::sync::OnceLock<Kernel> = std::sync::OnceLock::new();
        *DETECTED.get_or_init(|| {
            if amx_usable() {
                Kernel::Amx
            } else {
                Kernel::Portable
            }
        })
    }

    /// `"amx"` or `"portable"`.
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Amx => "amx",
            Kernel::Portable => "portable",
        }
    }
}

#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
fn amx_usable() -> bool {
    use std::arch::x86_64::__cpuid_count;
    // CPUID leaf 7: EDX bit 22 AMX-BF16, bit 24 AMX-TILE
    let leaf7 = __cpuid_count(7, 0);
    let has_amx = leaf7.edx & (1 << 22) != 0 && leaf7.edx & (1 << 24) != 0;
    if !has_amx || !std::is_x86_feature_detected!("avx512f") {
        return false;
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
    granted == 0
}

#[cfg(not(all(target_arch = "x86_64", target_os = "linux")))]
fn amx_usable() -> bool {
    false
}

/// `c (m x n) = a (m x kd, leading dimension lda) · B (pair-packed in bp)`; see the module's
/// documentation for the layouts. Panics if a dimension is not a multiple of [`TILE`] or a
/// slice is too short (the callers size them).
#[allow(clippy::too_many_arguments)]
pub fn gemm(
    kernel: Kernel,
    c: &mut [f32],
    a: &[u16],
    lda: usize,
    bp: &[u16],
    m: usize,
    n: usize,
    kd: usize,
) {
    assert!(
        m.is_multiple_of(TILE) && n.is_multiple_of(TILE) && kd.is_multiple_of(TILE),
        "gemm: dimensions must be multiples of {TILE}"
    );
    assert!(lda >= kd && a.len() >= (m - 1) * lda + kd && bp.len() >= kd * n && c.len() >= m * n);
    match kernel {
        #[cfg(target_arch = "x86_64")]
        Kernel::Amx => {
            assert_eq!(
                Kernel::detect(),
                Kernel::Amx,
                "gemm: AMX asked for where it is not usable"
            );
            // SAFETY: AMX is usable in this process (checked above) and every tile access stays
            // inside the slices (their lengths are checked above)
            unsafe { gemm_amx(c.as_mut_ptr(), a.as_ptr(), lda, bp.as_ptr(), m, n, kd) }
        }
        _ => gemm_portable(c, a, lda, bp, m, n, kd),
    }
}

fn gemm_portable(c: &mut [f32], a: &[u16], lda: usize, bp: &[u16], m: usize, n: usize, kd: usize) {
    for i in 0..m {
        let row = &mut c[i * n..(i + 1) * n];
        row.fill(0.0);
        for p in 0..kd / 2 {
            let a0 = bf16::to_f32(a[i * lda + 2 * p]);
            let a1 = bf16::to_f32(a[i * lda + 2 * p + 1]);
            if a0 == 0.0 && a1 == 0.0 {
                continue;
            }
            let b = &bp[p * n * 2..(p + 1) * n * 2];
            for (j, cj) in row.iter_mut().enumerate() {
                *cj += a0 * bf16::to_f32(b[2 * j]) + a1 * bf16::to_f32(b[2 * j + 1]);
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

    fn product_check(kernel: Kernel, m: usize, n: usize, kd: usize) {
        let a: Vec<u16> = (0..m * kd)
            .map(|i| bf16::from_f32(((i * 7 % 23) as f32 - 11.0) / 8.0))
            .collect();
        let b: Vec<u16> = (0..kd * n)
            .map(|i| bf16::from_f32(((i * 5 % 17) as f32 - 8.0) / 4.0))
            .collect();
        let mut words = vec![0u32; kd / 2 * n];
        crate::layout::pair_rows(&mut words, &b, n, kd, n);
        let bp = crate::layout::as_u16(&words);
        let mut c = vec![f32::NAN; m * n];
        gemm(kernel, &mut c, &a, kd, bp, m, n, kd);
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

    #[test]
    fn portable_product_is_exact_on_representable_sums() {
        product_check(Kernel::Portable, 64, 32, 96);
    }

    #[test]
    fn amx_product_matches_the_exact_one_where_amx_is_usable() {
        if Kernel::detect() == Kernel::Amx {
            product_check(Kernel::Amx, 64, 96, 128);
            product_check(Kernel::Amx, 32, 32, 32);
        } else {
            // no AMX here: the portable kernel is the one in use, and is checked above
            assert_eq!(Kernel::detect(), Kernel::Portable);
        }
    }
}
