//! bfloat16 as raw `u16` bits: the upper half of an IEEE float32.
//!
//! Conversion rounds to nearest, ties to even (what torch and the hardware do), and keeps a NaN
//! a NaN; widening back is exact.

/// The bfloat16 nearest to `x` (ties to even); NaN stays NaN.
#[inline(always)]
pub fn from_f32(x: f32) -> u16 {
    let bits = x.to_bits();
    let rounded = (bits.wrapping_add(0x7fff + ((bits >> 16) & 1)) >> 16) as u16;
    // a NaN's payload could round into the infinity pattern: keep it a quiet NaN
    if x.is_nan() {
        0x7fc0
    } else {
        rounded
    }
}

/// The float32 with the same value as bfloat16 `h`.
#[inline(always)]
pub fn to_f32(h: u16) -> f32 {
    f32::from_bits((h as u32) << 16)
}

/// `x` rounded to bfloat16 and back: the value a bfloat16 product sees.
#[inline(always)]
pub fn round(x: f32) -> f32 {
    to_f32(from_f32(x))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conversion_rounds_to_nearest_even_and_keeps_nan() {
        assert_eq!(from_f32(1.0), 0x3f80);
        assert_eq!(to_f32(from_f32(-2.5)), -2.5);
        // 1 + 2^-8 lies halfway between 1 and 1 + 2^-7: ties go to the even mantissa (1.0)
        assert_eq!(round(1.0 + 1.0 / 256.0), 1.0);
        // 1 + 3 * 2^-8 lies halfway between 1 + 2^-7 and 1 + 2^-6: ties go up to the even one
        assert_eq!(round(1.0 + 3.0 / 256.0), 1.0 + 1.0 / 64.0);
        assert!(to_f32(from_f32(f32::NAN)).is_nan());
        assert_eq!(to_f32(from_f32(f32::INFINITY)), f32::INFINITY);
        assert!((round(0.1) - 0.1).abs() < 0.1 / 256.0);
    }
}
