//! Sine and cosine together, for joint angles: the inner loop of the IK solver turns every joint
//! once per iteration, and the C library's `sin` and `cos` were most of its time.
//!
//! The angle is reduced to `r` in [-pi/4, pi/4] by the nearest multiple of pi/2 (pi/2 taken in
//! three parts, so the reduction is exact to about 1e-16 rad for the angles of a joint), then
//! Cephes' minimax polynomials give `sin r` and `cos r` to within an ulp or two. Angles past
//! 1e5 rad or not finite go to the standard library.

use std::f64::consts::FRAC_2_PI;

/// pi/2 in three parts whose sum is pi/2 to about 1e-31 (Cephes' DP1..DP3, doubled).
const PIO2_1: f64 = 1.570796251296997;
const PIO2_2: f64 = 7.549789415861596e-08;
const PIO2_3: f64 = 5.390302858158119e-15;

/// Coefficients of sin x = x + x^3 P(x^2) on [-pi/4, pi/4], highest first (Cephes).
const SIN: [f64; 6] = [
    1.5896230157654656e-10,
    -2.5050747762857807e-08,
    2.7557313621385722e-06,
    -0.0001984126982958954,
    0.008333333333322118,
    -0.1666666666666663,
];
/// Coefficients of cos x = 1 - x^2 / 2 + x^4 Q(x^2) on [-pi/4, pi/4], highest first (Cephes).
const COS: [f64; 6] = [
    -1.1358536521387682e-11,
    2.087570084197473e-09,
    -2.755731417929674e-07,
    2.4801587288851704e-05,
    -0.0013888888888873056,
    0.041666666666666595,
];

fn poly(z: f64, c: &[f64; 6]) -> f64 {
    c.iter().fold(0.0, |acc, &k| acc * z + k)
}

/// `(sin x, cos x)`, as `x.sin_cos()` to within about 2e-16.
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    if x.is_nan() || x.abs() > 1e5 {
        return x.sin_cos();
    }
    // Nearest integer by the 1.5 * 2^52 trick (ties to even), inline where `round` is a call.
    const SHIFT: f64 = 6755399441055744.0;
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
