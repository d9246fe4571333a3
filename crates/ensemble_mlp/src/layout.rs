//! The data movements around the products: float32 to operand rows, row pairs interleaved into
//! the layout of AMX's `B` operand, and transposes of pairs.
//!
//! A pair-packed matrix is stored as pairs ([`Operand::Pair`]: a `u32` word of two bfloat16,
//! or two float32), pair `(p, j)` holding `B[2p][j]` first and `B[2p + 1][j]` second:
//! interleaving two rows is then one vectorisable pass, and a transpose moves whole pairs.

use crate::operand::Operand;

/// The bfloat16 bits of a pair-packed `u32` buffer, for the products.
#[inline(always)]
pub fn as_u16(words: &[u32]) -> &[u16] {
    // SAFETY: u16 has a smaller alignment than u32 and the length doubles exactly
    unsafe { std::slice::from_raw_parts(words.as_ptr() as *const u16, words.len() * 2) }
}

/// The bfloat16 bits of a word buffer, to write.
#[inline(always)]
pub fn as_u16_mut(words: &mut [u32]) -> &mut [u16] {
    // SAFETY: as in `as_u16`, and the borrow is exclusive
    unsafe { std::slice::from_raw_parts_mut(words.as_mut_ptr() as *mut u16, words.len() * 2) }
}

/// Interleaves the rows of the operands `src (rows_padded, cols)` (leading dimension `ld`) in
/// pairs: `dst (rows_padded / 2, cols)` pairs; `rows_padded` is even and `src` holds that many
/// rows.
#[inline(always)]
pub fn pair_rows<E: Operand>(
    dst: &mut [E::Pair],
    src: &[E],
    ld: usize,
    rows_padded: usize,
    cols: usize,
) {
    for p in 0..rows_padded / 2 {
        let (r0, r1) = (
            &src[2 * p * ld..2 * p * ld + cols],
            &src[(2 * p + 1) * ld..(2 * p + 1) * ld + cols],
        );
        for ((d, &a), &b) in dst[p * cols..(p + 1) * cols].iter_mut().zip(r0).zip(r1) {
            *d = E::pair(a, b);
        }
    }
}

/// The float32 `w (rows, cols)` rounded to the operands and paired by rows: `dst (rows_padded /
/// 2, cols_padded)` pairs, zero where `w` has no entries.
#[inline(always)]
pub fn pair_rows_f32<E: Operand>(
    dst: &mut [E::Pair],
    w: &[f32],
    rows: usize,
    cols: usize,
    rows_padded: usize,
    cols_padded: usize,
) {
    for p in 0..rows_padded / 2 {
        let out = &mut dst[p * cols_padded..(p + 1) * cols_padded];
        let (i0, i1) = (2 * p, 2 * p + 1);
        if i1 < rows {
            let (r0, r1) = (
                &w[i0 * cols..(i0 + 1) * cols],
                &w[i1 * cols..(i1 + 1) * cols],
            );
            for ((d, &a), &b) in out[..cols].iter_mut().zip(r0).zip(r1) {
                *d = E::pair(E::from_f32(a), E::from_f32(b));
            }
        } else if i0 < rows {
            for (d, &a) in out[..cols].iter_mut().zip(&w[i0 * cols..(i0 + 1) * cols]) {
                *d = E::pair(E::from_f32(a), E::default());
            }
        } else {
            out[..cols].fill(E::Pair::default());
        }
        out[cols..].fill(E::Pair::default());
    }
}

/// `dst (cols, rows) = src (rows, cols)` for 32-bit words, leading dimensions `ld_src` and
/// `ld_dst`; `rows` and `cols` are multiples of 16. `avx512`: the caller runs AVX-512, and the
/// blocks are transposed in its registers (else by [`transpose`]).
#[inline(always)]
pub fn transpose_u32(
    dst: &mut [u32],
    ld_dst: usize,
    src: &[u32],
    ld_src: usize,
    rows: usize,
    cols: usize,
    avx512: bool,
) {
    #[cfg(target_arch = "x86_64")]
    if avx512 {
        check_transpose(dst.len(), ld_dst, src.len(), ld_src, rows, cols);
        for i0 in (0..rows).step_by(16) {
            for j0 in (0..cols).step_by(16) {
                // SAFETY: the caller has AVX-512 (avx512 is only set then) and the block lies
                // inside both slices (checked above)
                unsafe {
                    transpose_block_avx512(
                        src.as_ptr().add(i0 * ld_src + j0),
                        ld_src,
                        dst.as_mut_ptr().add(j0 * ld_dst + i0),
                        ld_dst,
                    )
                };
            }
        }
        return;
    }
    let _ = avx512;
    transpose(dst, ld_dst, src, ld_src, rows, cols)
}

/// `dst (cols, rows) = src (rows, cols)` for any element (32-bit words, float32 pairs), in
/// blocks of 16 x 16 without vector registers; `rows` and `cols` are multiples of 16.
#[inline(always)]
pub fn transpose<T: Copy>(
    dst: &mut [T],
    ld_dst: usize,
    src: &[T],
    ld_src: usize,
    rows: usize,
    cols: usize,
) {
    check_transpose(dst.len(), ld_dst, src.len(), ld_src, rows, cols);
    for i0 in (0..rows).step_by(16) {
        for j0 in (0..cols).step_by(16) {
            for i in 0..16 {
                for j in 0..16 {
                    dst[(j0 + j) * ld_dst + i0 + i] = src[(i0 + i) * ld_src + j0 + j];
                }
            }
        }
    }
}

/// Panics unless `rows` and `cols` are multiples of 16 and both buffers hold the transpose's
/// rows.
#[inline(always)]
fn check_transpose(dst: usize, ld_dst: usize, src: usize, ld_src: usize, rows: usize, cols: usize) {
    assert!(rows.is_multiple_of(16) && cols.is_multiple_of(16));
    assert!(
        rows == 0
            || cols == 0
            || (src >= (rows - 1) * ld_src + cols && dst >= (cols - 1) * ld_dst + rows)
    );
}

/// A 16 x 16 block of words transposed in registers: a 4 x 4 transpose inside every 128-bit
/// lane (unpacks), then a 4 x 4 transpose of the lanes (shuffles).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn transpose_block_avx512(src: *const u32, ld_src: usize, dst: *mut u32, ld_dst: usize) {
    use std::arch::x86_64::*;
    let mut r = [_mm512_setzero_si512(); 16];
    for (i, ri) in r.iter_mut().enumerate() {
        *ri = _mm512_loadu_si512(src.add(i * ld_src) as *const __m512i);
    }
    // u[4g + q]: in lane L, column 4L + q of rows 4g..4g+3
    let mut u = [_mm512_setzero_si512(); 16];
    for g in 0..4 {
        let (r0, r1, r2, r3) = (r[4 * g], r[4 * g + 1], r[4 * g + 2], r[4 * g + 3]);
        let t0 = _mm512_unpacklo_epi32(r0, r1);
        let t1 = _mm512_unpackhi_epi32(r0, r1);
        let t2 = _mm512_unpacklo_epi32(r2, r3);
        let t3 = _mm512_unpackhi_epi32(r2, r3);
        u[4 * g] = _mm512_unpacklo_epi64(t0, t2);
        u[4 * g + 1] = _mm512_unpackhi_epi64(t0, t2);
        u[4 * g + 2] = _mm512_unpacklo_epi64(t1, t3);
        u[4 * g + 3] = _mm512_unpackhi_epi64(t1, t3);
    }
    for q in 0..4 {
        let v0 = _mm512_shuffle_i32x4::<0x44>(u[q], u[4 + q]);
        let v1 = _mm512_shuffle_i32x4::<0xEE>(u[q], u[4 + q]);
        let v2 = _mm512_shuffle_i32x4::<0x44>(u[8 + q], u[12 + q]);
        let v3 = _mm512_shuffle_i32x4::<0xEE>(u[8 + q], u[12 + q]);
        let out = [
            _mm512_shuffle_i32x4::<0x88>(v0, v2),
            _mm512_shuffle_i32x4::<0xDD>(v0, v2),
            _mm512_shuffle_i32x4::<0x88>(v1, v3),
            _mm512_shuffle_i32x4::<0xDD>(v1, v3),
        ];
        for (lane, o) in out.iter().enumerate() {
            _mm512_storeu_si512(dst.add((4 * lane + q) * ld_dst) as *mut __m512i, *o);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bf16;

    #[test]
    fn transposes_agree_with_the_definition_on_both_paths() {
        let (rows, cols, ld_src, ld_dst) = (32, 48, 50, 40);
        let src: Vec<u32> = (0..rows * ld_src as u32 as usize)
            .map(|i| (i as u32).wrapping_mul(2654435761))
            .collect();
        #[cfg_attr(not(target_arch = "x86_64"), allow(unused_mut))]
        let mut paths = vec![false];
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx512f") {
            paths.push(true);
        } else {
            eprintln!("skipped the AVX-512 transpose: this CPU lacks AVX-512F");
        }
        for avx512 in paths {
            let mut dst = vec![0u32; cols * ld_dst];
            #[cfg(target_arch = "x86_64")]
            if avx512 {
                #[target_feature(enable = "avx512f")]
                unsafe fn run(
                    dst: &mut [u32],
                    src: &[u32],
                    ld_dst: usize,
                    ld_src: usize,
                    rows: usize,
                    cols: usize,
                ) {
                    transpose_u32(dst, ld_dst, src, ld_src, rows, cols, true)
                }
                unsafe { run(&mut dst, &src, ld_dst, ld_src, rows, cols) };
            }
            if !avx512 {
                transpose_u32(&mut dst, ld_dst, &src, ld_src, rows, cols, false);
            }
            for i in 0..rows {
                for j in 0..cols {
                    assert_eq!(
                        dst[j * ld_dst + i],
                        src[i * ld_src + j],
                        "avx512 {avx512} at ({i}, {j})"
                    );
                }
            }
        }
    }

    #[test]
    fn pairing_interleaves_rows_and_zero_pads() {
        let w = [1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0]; // 3 x 2
        let mut dst = vec![7u32; 2 * 4];
        pair_rows_f32::<u16>(&mut dst, &w, 3, 2, 4, 4);
        let words: Vec<(f32, f32)> = dst
            .iter()
            .map(|&d| (bf16::to_f32(d as u16), bf16::to_f32((d >> 16) as u16)))
            .collect();
        assert_eq!(
            words,
            vec![
                (1.0, 3.0),
                (2.0, 4.0),
                (0.0, 0.0),
                (0.0, 0.0),
                (5.0, 0.0),
                (6.0, 0.0),
                (0.0, 0.0),
                (0.0, 0.0)
            ]
        );
    }
}
