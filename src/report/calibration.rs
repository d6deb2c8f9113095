//! What a calibrated sigma would score on one run: how many independent errors a joint's shares
//! within one and two sigma rest on, and the 95 % range of those shares a calibrated, Gaussian
//! sigma gives on that many (the method of `scripts/sigma-judge`, see docs/design.md).

use serde::Serialize;

use crate::rng::Xorshift;

/// A held stretch: at least this many frames in a row whose error in sigmas stays within
/// [`HELD_SPREAD`] of the first (a held pose renders the same image, so the same error).
pub const HELD_FRAMES: usize = 10;
/// See [`HELD_FRAMES`].
pub const HELD_SPREAD: f64 = 0.05;
/// Draws of a calibrated sigma's errors per joint and run.
pub const DRAWS: usize = 1000;
/// The autocorrelation is summed over at most this many lags (frames).
pub const MAX_LAG: usize = 4096;

/// A calibrated sigma's shares on the independent errors of one run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CalibratedRange {
    /// How many independent errors the run's shares rest on: one per held stretch, and the other
    /// frames over their integrated autocorrelation time.
    pub independent_errors: u64,
    /// The 95 % range of a calibrated sigma's share within one sigma on this run.
    pub within_1_sigma: [f64; 2],
    /// The same within two sigma.
    pub within_2_sigma: [f64; 2],
}

impl CalibratedRange {
    /// Where a run's shares within one and two sigma fall outside this range, in words
    /// ("within 1 sigma above", ...); empty where both lie inside it, as a calibrated sigma's could.
    pub fn outside(&self, within_1_sigma: f64, within_2_sigma: f64) -> Vec<String> {
        [
            (1, within_1_sigma, self.within_1_sigma),
            (2, within_2_sigma, self.within_2_sigma),
        ]
        .into_iter()
        .filter_map(|(k, share, [lo, hi])| {
            (share < lo)
                .then_some("below")
                .or((share > hi).then_some("above"))
                .map(|side| format!("within {k} sigma {side}"))
        })
        .collect()
    }

    /// "N: lo - hi / lo - hi" (the independent errors, the ranges within one and two sigma),
    /// then which of the run's shares fall outside them, if any.
    pub fn describe(&self, within_1_sigma: f64, within_2_sigma: f64) -> String {
        let outside = self.outside(within_1_sigma, within_2_sigma);
        format!(
            "{}: {:.2} - {:.2} / {:.2} - {:.2}{}",
            self.independent_errors,
            self.within_1_sigma[0],
            self.within_1_sigma[1],
            self.within_2_sigma[0],
            self.within_2_sigma[1],
            match outside.is_empty() {
                true => String::new(),
                false => format!("; {} it", outside.join(", ")),
            }
        )
    }
}

/// The held stretches of `z` as (start, end) frame ranges.
fn held_stretches(z: &[f64]) -> Vec<(usize, usize)> {
    let mut stretches = Vec::new();
    let mut i = 0;
    while i < z.len() {
        let end = (i + 1..z.len())
            .find(|&k| (z[k] - z[i]).abs() > HELD_SPREAD)
            .unwrap_or(z.len());
        if end - i >= HELD_FRAMES {
            stretches.push((i, end));
            i = end;
        } else {
            i += 1;
        }
    }
    stretches
}

/// How many independent errors `z` holds: its length over its integrated autocorrelation time,
/// taken about zero (a run-long bias is one error) and summed until it first falls to zero.
fn independent_errors(z: &[f64]) -> usize {
    let n = z.len();
    let energy: f64 = z.iter().map(|x| x * x).sum();
    if n < 2 || energy <= 0.0 {
        return n.min(1);
    }
    let mut tau = 1.0;
    for lag in 1..n.min(MAX_LAG) {
        let rho = z.iter().zip(&z[lag..]).map(|(a, b)| a * b).sum::<f64>() / energy;
        if rho <= 0.0 {
            break;
        }
        tau += 2.0 * rho * (1.0 - lag as f64 / n as f64);
    }
    ((n as f64 / tau).round() as usize).clamp(1, n)
}

/// The `q` quantile of sorted `x` (linear between neighbours).
fn quantile(x: &[f64], q: f64) -> f64 {
    let at = q * (x.len() - 1) as f64;
    let (lo, hi) = (at.floor() as usize, at.ceil() as usize);
    x[lo] + (x[hi] - x[lo]) * (at - lo as f64)
}

/// What a calibrated sigma would score on a run whose errors in sigmas, frame by frame and
/// signed, are `z`; `None` without frames. Deterministic: the draws are seeded.
pub fn calibrated_range(z: &[f64]) -> Option<CalibratedRange> {
    let n = z.len();
    if n == 0 {
        return None;
    }
    let stretches = held_stretches(z);
    let mut moving = vec![true; n];
    for &(a, b) in &stretches {
        moving[a..b].iter_mut().for_each(|m| *m = false);
    }
    let rest: Vec<f64> = z
        .iter()
        .zip(&moving)
        .filter(|(_, m)| **m)
        .map(|(z, _)| *z)
        .collect();
    let m = if rest.is_empty() {
        0
    } else {
        independent_errors(&rest)
    };
    // Each held stretch one error at its frames' weight; the moving frames m errors sharing theirs.
    let mut weights: Vec<f64> = stretches
        .iter()
        .map(|(a, b)| (b - a) as f64 / n as f64)
        .collect();
    weights.extend(std::iter::repeat_n(
        rest.len() as f64 / n as f64 / m.max(1) as f64,
        m,
    ));
    // A standard normal error lies within one sigma with P 0.6827, within two with P 0.9545.
    let (p1, p2) = (0.682_689_492_137_086, 0.954_499_736_103_642);
    let mut rng = Xorshift::new(0x5157_a5e1);
    let (mut w1, mut w2) = (Vec::with_capacity(DRAWS), Vec::with_capacity(DRAWS));
    for _ in 0..DRAWS {
        let (mut s1, mut s2) = (0.0, 0.0);
        for w in &weights {
            let u = rng.uniform();
            if u < p1 {
                s1 += w;
            }
            if u < p2 {
                s2 += w;
            }
        }
        w1.push(s1);
        w2.push(s2);
    }
    w1.sort_by(f64::total_cmp);
    w2.sort_by(f64::total_cmp);
    let range = |w: &[f64]| [quantile(w, 0.025), quantile(w, 0.975)];
    Some(CalibratedRange {
        independent_errors: weights.len() as u64,
        within_1_sigma: range(&w1),
        within_2_sigma: range(&w2),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Standard normal draws (Box-Muller) from `rng`.
    fn normals(rng: &mut Xorshift, n: usize) -> Vec<f64> {
        (0..n)
            .map(|_| {
                let (u, v) = (rng.uniform().max(1e-300), rng.uniform());
                (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
            })
            .collect()
    }

    #[test]
    fn independent_errors_give_a_narrow_range_about_the_gaussian_shares() {
        let z = normals(&mut Xorshift::new(3), 3000);
        let r = calibrated_range(&z).unwrap();
        assert!((2500..=3500).contains(&r.independent_errors), "{r:?}");
        let [lo, hi] = r.within_1_sigma;
        assert!(
            0.65 < lo && lo < 0.6827 && 0.6827 < hi && hi < 0.72,
            "{r:?}"
        );
        let [lo, hi] = r.within_2_sigma;
        assert!(
            0.94 < lo && lo < 0.9545 && 0.9545 < hi && hi < 0.97,
            "{r:?}"
        );
    }

    #[test]
    fn held_poses_count_once_each_whatever_their_length() {
        // Ten poses of 150 frames, one error each: the binomial of ten, 95 % range 0.4 - 0.9.
        let poses = normals(&mut Xorshift::new(5), 10);
        let z: Vec<f64> = poses
            .iter()
            .flat_map(|p| std::iter::repeat_n(*p, 150))
            .collect();
        let r = calibrated_range(&z).unwrap();
        assert_eq!(r.independent_errors, 10, "{r:?}");
        let [lo, hi] = r.within_1_sigma;
        assert!(
            (0.3..=0.5).contains(&lo) && (0.8..=1.0).contains(&hi),
            "{r:?}"
        );
        // Unequal stretches weigh by their frames: 900 frames of one pose, 100 of another.
        let z: Vec<f64> = [0.3; 900].into_iter().chain([2.5; 100]).collect();
        let r = calibrated_range(&z).unwrap();
        assert_eq!(r.independent_errors, 2, "{r:?}");
        let [lo, hi] = r.within_1_sigma;
        assert!(lo.abs() < 1e-9 && (hi - 1.0).abs() < 1e-9, "{r:?}");
    }

    #[test]
    fn a_slow_drift_holds_fewer_errors_than_frames() {
        // An error that wanders: each new error shared by about 40 frames.
        let steps = normals(&mut Xorshift::new(9), 4000);
        let mut z = vec![0.0; 4000];
        for i in 1..4000 {
            z[i] = 0.95 * z[i - 1] + 0.31 * steps[i];
        }
        let r = calibrated_range(&z).unwrap();
        assert!((40..=400).contains(&r.independent_errors), "{r:?}");
        assert!(r.within_1_sigma[1] - r.within_1_sigma[0] > 0.1, "{r:?}");
    }

    #[test]
    fn shares_outside_the_range_are_named() {
        let r = CalibratedRange {
            independent_errors: 7,
            within_1_sigma: [0.2, 1.0],
            within_2_sigma: [0.65, 1.0],
        };
        assert!(r.outside(0.48, 0.65).is_empty());
        assert_eq!(
            r.outside(0.1, 0.6),
            ["within 1 sigma below", "within 2 sigma below"]
        );
        let r = CalibratedRange {
            within_1_sigma: [0.65, 0.72],
            ..r
        };
        assert_eq!(r.outside(0.753, 0.97), ["within 1 sigma above"]);
        assert_eq!(
            r.describe(0.753, 0.97),
            "7: 0.65 - 0.72 / 0.65 - 1.00; within 1 sigma above it"
        );
    }

    #[test]
    fn no_frames_no_range_and_zero_errors_one() {
        assert_eq!(calibrated_range(&[]), None);
        let r = calibrated_range(&[0.0; 5]).unwrap();
        assert_eq!(r.independent_errors, 1);
        assert!(
            r.within_1_sigma
                .iter()
                .chain(&r.within_2_sigma)
                .all(|s| s.is_finite())
        );
    }
}
