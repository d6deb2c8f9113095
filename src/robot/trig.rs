//! Sine and cosine together, for joint angles: the inner loop of the IK solver turns every joint
//! once per iteration, and the C library's `sin` and `cos` were most of its time.
//!
//! The angle is reduced to `r` in [-pi/4, pi/4] by the nearest multiple of pi/2 (pi/2 taken in
//! three parts, so the reduction is exact to about 1e-16 rad for the angles of a joint), then
//! Cephes' minimax polynomials give `sin r` and `cos r` to within an ulp or two. Angles past
//! 1e5 rad or not finite go to the standard library.

use std::f64::consts::FRAC_2_PI;

/// pi/2 in three parts whose sum is pi/2 to about 1e-31 (Cephes' DP1..DP3, doubled).
const PIO2_1: f64 = 1.570_796_251_296_997_070_312_5;
const PIO2_2: f64 = 7.549_789_415_861_596_353_35e-8;
const PIO2_3: f64 = 5.390_302_858_158_119_052_90e-15;

/// Coefficients of sin x = x + x^3 P(x^2) on [-pi/4, pi/4], highest first (Cephes).
const SIN: [f64; 6] = [
    1.589_623_015_765_465_680_60e-10,
    -2.505_074_776_285_780_728_66e-8,
    2.755_731_362_138_572_452_13e-6,
    -1.984_126_982_958_953_859_96e-4,
    8.333_333_333_322_118_588_78e-3,
    -1.666_666_666_666_663_072_95e-1,
];
/// Coefficients of cos x = 1 - x^2 / 2 + x^4 Q(x^2) on [-pi/4, pi/4], highest first (Cephes).
const COS: [f64; 6] = [
    -1.135_853_652_138_768_173_00e-11,
    2.087_570_084_197_473_167_78e-9,
    -2.755_731_417_929_673_881_12e-7,
    2.480_158_728_885_170_453_48e-5,
    -1.388_888_888_887_305_641_16e-3,
    4.166_666_666_666_659_292_18e-2,
];

fn poly(z: f64, c: &[f64; 6]) -> f64 {
    c.iter().fold(0.0, |acc, &k| acc * z + k)
}

/// `(sin x, cos x)`, as `x.sin_cos()` to within about 2e-16.
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    if !(x.abs() <= 1e5) {
        return x.sin_cos();
    }
    // Nearest integer by the 1.5 * 2^52 trick (ties to even), inline where `round` is a call.
    const SHIFT: f64 = 6_755_399_441_055_744.0;
    let n = (x * FRAC_2_PI + SHIFT) - SHIFT;
    let r = ((x - n * PIO2_1) - n * PIO2_2) - n * PIO2_3;
    let z = r * r;
    let s = r + r * z * poly(z, &SIN);
    let c = 1.0 - 0.5 * z + z * z * poly(z, &COS);
    match (n as i64).rem_euclid(4) {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_standard_library() {
        let mut worst: f64 = 0.0;
        for k in -200_000..=200_000 {
            // Every 1e-4 rad over +-20 rad, and the quadrant edges themselves.
            let x = k as f64 * 1e-4;
            for x in [x, x + 1e-17, std::f64::consts::FRAC_PI_4 * (k % 80) as f64] {
                let (s, c) = sin_cos(x);
                let (s0, c0) = x.sin_cos();
                worst = worst.max((s - s0).abs()).max((c - c0).abs());
            }
        }
        assert!(worst < 4e-16, "worst difference {worst:e}");
        for x in [f64::NAN, f64::INFINITY, 1e9, -3e7] {
            let (s, c) = sin_cos(x);
            let (s0, c0) = x.sin_cos();
            assert!(s.to_bits() == s0.to_bits() && c.to_bits() == c0.to_bits());
        }
    }
}
