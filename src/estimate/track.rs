//! The target's track: where the target is now, from its sightings. Pure maths, no Bevy.
//!
//! Perception owns it: the Estimate stage feeds it every sighting and asks it where to look for
//! pieces of a hidden target; the controller gets its predictions as inputs.

use std::collections::VecDeque;
use std::sync::OnceLock;

use nalgebra::{Matrix3, Point3, SMatrix, SVector, Vector3};

use crate::vision::sphere::SphereMeasurement;

/// The target's recent sightings, for a prediction of where it is now. The arm hides the target
/// whenever the end effector is on it, so whole sightings come in bursts with gaps of up to a
/// second or two, and between them often only pieces of its outline in one camera, which measure
/// the two directions across that camera's line of sight and hardly its depth. The prediction runs
/// a Kalman filter of a constant acceleration driven by white jerk over the last
/// [`TRACK_WINDOW_S`] of sightings, each with the covariance its information gives (scaled so that
/// a sighting that located the target whole measures it to [`LOCATED_SIGMA_M`]; pieces with
/// [`PIECE_BIAS_M`] more), and extrapolates it: sightings of the whole target are followed within
/// a few frames, also round a sharp turn, and pieces more slowly.
///
/// A target that moves periodically (each coordinate a sinusoid about an offset, as the assignment's does)
/// is followed further: per coordinate, a sinusoid of any period is fitted to the sightings of the
/// last [`HISTORY_S`], and where it explains them to [`PERIODIC_MAX_RMS_M`] (over them all, and over
/// the recent window) it predicts that coordinate, through gaps of any length. Where it does not
/// (a target that moves otherwise, or too short a history), the local fit alone predicts.
#[derive(Clone, Debug, Default)]
pub struct TargetTrack {
    /// (time, measurement) of the recent sightings, oldest first.
    seen: VecDeque<(f64, SphereMeasurement, bool)>,
    /// The sightings of the last [`HISTORY_S`], one per [`HISTORY_STEP_S`] at most: time, centre
    /// and per coordinate the weight it is measured with.
    history: VecDeque<(f64, Vector3<f64>, Vector3<f64>)>,
    /// Per coordinate, the periodic motion fitted to the history, where it explains it.
    periodic: [Option<Periodic>; 3],
    /// When the periodic motion was last fitted.
    fitted_at: Option<f64>,
    /// Per coordinate, the best weight it was measured with in the history, at that fit.
    strongest: Vector3<f64>,
    /// Where the target was last located whole, whether or not the track took that sighting.
    last_located: Option<Point3<f64>>,
    /// The largest information of the located sightings, lately: what a sighting's information
    /// is weighed against.
    located_scale: Option<f64>,
    /// Whole sightings the gate left out against a track of pieces, newest last (see
    /// [`REACQUIRE_SIGHTINGS`]).
    challengers: VecDeque<(f64, SphereMeasurement)>,
    /// The window filtered ([`TargetTrack::filtered`]), kept until the window or the scale its
    /// sightings are weighed by changes (cleared wherever `take` changes them).
    filtered: OnceLock<Option<(f64, SVector<f64, 9>)>>,
}

/// One coordinate moving as `offset + a cos(omega t) + b sin(omega t)`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Periodic {
    omega: f64,
    offset: f64,
    a: f64,
    b: f64,
}

impl Periodic {
    fn at(&self, t: f64) -> f64 {
        let (s, c) = (self.omega * t).sin_cos();
        self.offset + self.a * c + self.b * s
    }
}

/// Sightings kept for the periodic fit (s).
pub const HISTORY_S: f64 = 120.0;
/// At most one sighting per this long goes into the periodic fit's history (s).
pub const HISTORY_STEP_S: f64 = 0.1;
/// The periodic motion is fitted again this often (s).
const REFIT_S: f64 = 1.0;
/// The history must span this long for a periodic fit (s).
const PERIODIC_MIN_SPAN_S: f64 = 10.0;
/// Periods tried (s): from this, up to four times the history's span.
const PERIODIC_MIN_PERIOD_S: f64 = 4.0;
/// Periods tried on the first, coarse pass (log-spaced), before the best is refined.
const PERIODIC_GRID: usize = 200;
/// A periodic fit counts only where its weighted RMS residual is below this (m), over the whole
/// history and over the recent window: vision locates the target to about 5 mm.
pub const PERIODIC_MAX_RMS_M: f64 = 0.015;
/// A coordinate's first periodic fit counts only where it puts the target at the last sighting
/// within this (m) of where the local fit does.
pub const PERIODIC_MAX_JUMP_M: f64 = 0.05;
/// A sighting measures a coordinate well, for the periodic fit's check, with at least this fraction
/// of the best weight of that coordinate in the history.
const STRONG_WEIGHT: f64 = 0.1;
/// How long past the last good sighting the curvature of the deviation from the periodic motion is
/// carried (s); see [`TargetTrack::deviation`].
const DEVIATION_CURVATURE_S: f64 = 0.25;
/// How long past the last good sighting the slope of that deviation is carried (s).
const DEVIATION_SLOPE_S: f64 = 0.5;
/// The periodic fit predicts at most this long past the last sighting (s).
const PERIODIC_MAX_EXTRAPOLATION_S: f64 = 20.0;

/// A sighting this far (m, in the directions it measures) from the prediction of a track seen
/// within [`GATE_WINDOW_S`] is left out: the target moves about 1 m/s at most, 3 cm between frames.
const GATE_M: f64 = 0.4;
/// See [`GATE_M`] (s).
const GATE_WINDOW_S: f64 = 1.0;
/// Whole sightings in a row, each within [`GATE_M`] of the next and all within
/// [`REACQUIRE_WINDOW_S`], that replace a track seen only in pieces since its last whole sighting:
/// in ik-follow-box the orange box was taken for the sphere in at most four frames in a row.
const REACQUIRE_SIGHTINGS: usize = 6;
/// See [`REACQUIRE_SIGHTINGS`] (s).
const REACQUIRE_WINDOW_S: f64 = 0.3;
/// Sightings kept for the fit (s before the newest).
pub const TRACK_WINDOW_S: f64 = 1.5;
/// Sightings kept for the fit at least, however old (half a second of sightings at 30 Hz).
const TRACK_MIN_KEPT: usize = 15;
/// Sightings that measure every direction (both cameras) kept at least, with all those after
/// them, up to [`TRACK_MAX_WINDOW_S`]: one camera alone leaves the depth to them.
const TRACK_MIN_WHOLE: usize = 10;
/// No sighting is kept longer than this before the newest (s), unless among the
/// [`TRACK_MIN_KEPT`] newest: older ones held the fit to a motion long gone where the target
/// turns sharply (docs/design.md).
const TRACK_MAX_WINDOW_S: f64 = 2.0;
/// A sighting measures every direction when its weakest direction has at least this fraction of
/// the information of its strongest.
const WHOLE_RATIO: f64 = 0.1;
/// The local fit's process noise: the spectral density of the target's jerk (m^2/s^5), white.
/// Larger follows a sharp turn sooner, and biased pieces and the noise of whole sightings more
/// closely (docs/design.md).
pub const JERK_DENSITY: f64 = 0.3;
/// How well a sighting that located the target whole measures its centre, in its best measured
/// direction (m): the other sightings' information is weighed against such sightings'.
pub const LOCATED_SIGMA_M: f64 = 0.005;
/// A sighting of pieces is biased by up to about this much (m, the marker that hides the rest
/// shifts what shows), taken as noise on top of what its information says.
pub const PIECE_BIAS_M: f64 = 0.03;
/// The local fit's prior on the target's speed along each coordinate (m/s), before sightings.
const VELOCITY_PRIOR_M_S: f64 = 1.0;
/// The local fit's prior on the target's acceleration along each coordinate (m/s^2).
const ACCELERATION_PRIOR_M_S2: f64 = 0.5;
/// The fitted acceleration is carried this long past the last observation (s); after that the
/// target goes on at the velocity it then has (an acceleration fitted over 1.5 s, carried much
/// further, runs away), up to [`MAX_EXTRAPOLATION_S`].
const ACCELERATION_HORIZON_S: f64 = 2.0;
/// The target is not extrapolated further than this past its last observation (s).
const MAX_EXTRAPOLATION_S: f64 = 4.0;

/// Per coordinate, how well a measurement measures it with the others free (1 / its variance).
fn coordinate_weights(m: &SphereMeasurement) -> Option<Vector3<f64>> {
    let covariance = m.information.try_inverse()?;
    Some(Vector3::from_fn(|a, _| 1.0 / covariance[(a, a)].max(1e-12)))
}

/// Whether a measurement measures every direction (see [`WHOLE_RATIO`]).
fn is_whole(m: &SphereMeasurement) -> bool {
    let e = m.information.symmetric_eigenvalues();
    e.min() >= WHOLE_RATIO * e.max()
}

impl TargetTrack {
    /// Takes what vision made of the target in the frames of time `t`: where it was located
    /// whole (kept as [`TargetTrack::last_located`]) and what the images measured of it.
    pub fn observe_sighting(
        &mut self,
        t: f64,
        position: Option<Point3<f64>>,
        measurement: Option<SphereMeasurement>,
    ) {
        if position.is_some() {
            self.last_located = position;
        }
        if let Some(m) = measurement {
            self.take(t, m, position.is_some());
        }
    }

    /// Takes a target position seen whole in the frames of time `t` (every direction measured
    /// alike).
    pub fn observe_position(&mut self, t: f64, position: Point3<f64>) {
        self.observe(
            t,
            SphereMeasurement {
                centre: position,
                information: nalgebra::Matrix3::identity(),
            },
        );
    }

    /// Where the target was last located whole, if ever: the size of its image there is the
    /// best guess when the track has no prediction.
    pub fn last_located(&self) -> Option<Point3<f64>> {
        self.last_located
    }

    /// Takes what vision measured of the target in the frames of time `t`: some directions may be
    /// measured much better than others (one camera alone hardly measures depth). Sightings that
    /// are not finite, not newer than the last, or far from a recent prediction are left out.
    pub fn observe(&mut self, t: f64, m: SphereMeasurement) {
        self.take(t, m, is_whole(&m));
    }

    /// [`TargetTrack::observe`], `located` saying whether vision located the target whole.
    fn take(&mut self, t: f64, m: SphereMeasurement, located: bool) {
        self.filtered = OnceLock::new();
        if located && m.information.iter().all(|c| c.is_finite()) {
            let largest = m.information.symmetric_eigenvalues().max();
            self.located_scale = Some(match self.located_scale {
                Some(s) => s + 0.1 * (largest - s),
                None => largest,
            });
        }
        let finite = m.centre.coords.iter().all(|c| c.is_finite())
            && m.information.iter().all(|c| c.is_finite());
        if !finite || self.seen.back().is_some_and(|(t0, _, _)| t <= *t0) {
            return;
        }
        // A sighting far from where a recent track puts the target is taken for something else
        // (a distractor partly hidden can pass for the sphere in a frame or two) and left out.
        let far = self
            .seen
            .back()
            .is_some_and(|(t0, _, _)| t - t0 < GATE_WINDOW_S)
            && self
                .predict(t)
                .is_some_and(|predicted| m.measured_distance(&predicted) > GATE_M);
        if far {
            // Pieces of a target that the end effector hides move with the arm, and a track of
            // them alone can run off with it: enough whole sightings in a row that agree replace
            // such a track.
            let whole_of_late = self
                .seen
                .iter()
                .rev()
                .find(|(_, s, _)| is_whole(s))
                .is_some_and(|(t0, _, _)| t - t0 < GATE_WINDOW_S);
            if whole_of_late || !is_whole(&m) {
                return;
            }
            let agrees = self.challengers.back().is_some_and(|(t0, c)| {
                t - t0 < REACQUIRE_WINDOW_S && m.measured_distance(&c.centre) <= GATE_M
            });
            if !agrees {
                self.challengers.clear();
            }
            while self
                .challengers
                .front()
                .is_some_and(|(t0, _)| *t0 < t - REACQUIRE_WINDOW_S)
            {
                self.challengers.pop_front();
            }
            // This sighting is the last of them, taken below with the others before it.
            if self.challengers.len() + 1 < REACQUIRE_SIGHTINGS {
                self.challengers.push_back((t, m));
                return;
            }
            self.seen.clear();
            for (ti, c) in std::mem::take(&mut self.challengers) {
                self.keep(ti, c, true);
            }
        } else {
            self.challengers.clear();
        }
        self.keep(t, m, located);
        // The last TRACK_WINDOW_S of sightings, but never fewer than TRACK_MIN_KEPT: a sighting
        // after a long gap must not wipe the motion the track had before it. Nor fewer than
        // TRACK_MIN_WHOLE whole ones, within TRACK_MAX_WINDOW_S.
        let mut whole = self.seen.iter().filter(|(_, m, _)| is_whole(m)).count();
        while self.seen.len() > TRACK_MIN_KEPT {
            let (t0, front, _) = &self.seen[0];
            let front_whole = is_whole(front);
            let old = *t0 < t - TRACK_WINDOW_S;
            let needed = front_whole && whole <= TRACK_MIN_WHOLE;
            if !(old && !needed || *t0 < t - TRACK_MAX_WINDOW_S) {
                break;
            }
            whole -= usize::from(front_whole);
            self.seen.pop_front();
        }
        self.filtered = OnceLock::new();
    }

    /// Adds a sighting to the window (the filtered window cleared) and to the periodic fit's
    /// history.
    fn keep(&mut self, t: f64, m: SphereMeasurement, located: bool) {
        self.seen.push_back((t, m, located));
        self.filtered = OnceLock::new();
        self.remember(t, &m);
    }

    /// Adds a sighting to the periodic fit's history, and fits again when due.
    fn remember(&mut self, t: f64, m: &SphereMeasurement) {
        if self
            .history
            .back()
            .is_some_and(|(t0, _, _)| t < t0 + HISTORY_STEP_S)
        {
            return;
        }
        let Some(weight) = coordinate_weights(m) else {
            return;
        };
        self.history.push_back((t, m.centre.coords, weight));
        while self
            .history
            .front()
            .is_some_and(|(t0, _, _)| *t0 < t - HISTORY_S)
        {
            self.history.pop_front();
        }
        if self.fitted_at.is_none_or(|at| t >= at + REFIT_S) {
            self.fitted_at = Some(t);
            self.strongest = Vector3::from_fn(|a, _| {
                self.history
                    .iter()
                    .map(|(_, _, w)| w[a])
                    .fold(0.0, f64::max)
            });
            let fits = self.fit_periodic();
            self.periodic = self.agreeing(fits);
        }
    }

    /// Per coordinate, the sinusoid that best fits the history, where it explains it.
    fn fit_periodic(&self) -> [Option<Periodic>; 3] {
        let (Some(&(t_first, _, _)), Some(&(t_last, _, _))) =
            (self.history.front(), self.history.back())
        else {
            return [None; 3];
        };
        let span = t_last - t_first;
        if span < PERIODIC_MIN_SPAN_S {
            return [None; 3];
        }
        let recent_from = self
            .seen
            .front()
            .map_or(t_last, |(t0, _, _)| *t0)
            .min(t_last - TRACK_WINDOW_S);
        let longest = 4.0 * span;
        let ratio = (longest / PERIODIC_MIN_PERIOD_S).ln();
        let omega_of = |k: f64| std::f64::consts::TAU / (PERIODIC_MIN_PERIOD_S * (ratio * k).exp());
        [0, 1, 2].map(|axis| {
            let cost = |omega: f64| {
                self.sinusoid(axis, omega, t_last)
                    .map_or(f64::INFINITY, |(_, c)| c)
            };
            let step = 1.0 / (PERIODIC_GRID - 1) as f64;
            let (best, _) = (0..PERIODIC_GRID)
                .map(|k| k as f64 * step)
                .map(|x| (x, cost(omega_of(x))))
                .min_by(|a, b| a.1.total_cmp(&b.1))?;
            // Golden-section refinement between the neighbours of the best period.
            let (mut lo, mut hi) = ((best - step).max(0.0), (best + step).min(1.0));
            let g = (5f64.sqrt() - 1.0) / 2.0;
            for _ in 0..30 {
                let (x1, x2) = (hi - g * (hi - lo), lo + g * (hi - lo));
                if cost(omega_of(x1)) < cost(omega_of(x2)) {
                    hi = x2;
                } else {
                    lo = x1;
                }
            }
            let omega = omega_of(0.5 * (lo + hi));
            let (fit, _) = self.sinusoid(axis, omega, t_last)?;
            // The sightings that measure this coordinate well (not those that only bound it, as a
            // target hidden behind a marker does): none of them recent is no evidence against.
            let strongest = self.strongest[axis];
            let explains = |from: f64| {
                let (mut sum, mut n) = (0.0, 0);
                for (t, z, w) in self.history.iter().filter(|(t, _, _)| *t >= from) {
                    if w[axis] >= STRONG_WEIGHT * strongest {
                        sum += (z[axis] - fit.at(t - t_last)).powi(2);
                        n += 1;
                    }
                }
                n == 0 || (sum / n as f64).sqrt() <= PERIODIC_MAX_RMS_M
            };
            (explains(t_first) && explains(recent_from)).then_some(Periodic {
                // The fit is in time since `t_last`; kept in absolute time.
                offset: fit.offset,
                a: fit.a * (omega * t_last).cos() - fit.b * (omega * t_last).sin(),
                b: fit.a * (omega * t_last).sin() + fit.b * (omega * t_last).cos(),
                omega,
            })
        })
    }

    /// Of `fits`, those of coordinates that already had one, and those that put the target, at
    /// the last sighting, within [`PERIODIC_MAX_JUMP_M`] of where the local fit does: a sinusoid
    /// fitted over part of a period to a path that is not one can explain the history and still
    /// miss where the target is now.
    fn agreeing(&self, fits: [Option<Periodic>; 3]) -> [Option<Periodic>; 3] {
        let first = |axis: usize| fits[axis].is_some() && self.periodic[axis].is_none();
        if !(0..3).any(first) {
            return fits;
        }
        let Some(&(t_last, _, _)) = self.seen.back() else {
            return fits;
        };
        let Some(local) = self.predict_locally(t_last) else {
            return fits;
        };
        let weights: Vec<Option<Vector3<f64>>> = self
            .seen
            .iter()
            .map(|(_, m, _)| coordinate_weights(m))
            .collect();
        [0, 1, 2].map(|axis| {
            fits[axis].filter(|p| {
                let at = p.at(t_last) + self.deviation(axis, p, t_last, &weights);
                !first(axis) || (at - local[axis]).abs() <= PERIODIC_MAX_JUMP_M
            })
        })
    }

    /// The weighted least-squares sinusoid of frequency `omega` (in time since `t_ref`) for one
    /// coordinate of the history, and its weighted sum of squared residuals.
    fn sinusoid(&self, axis: usize, omega: f64, t_ref: f64) -> Option<(Periodic, f64)> {
        let mut ata = nalgebra::Matrix3::<f64>::zeros();
        let mut atb = Vector3::<f64>::zeros();
        let mut ztz = 0.0;
        for (t, z, w) in &self.history {
            let (s, c) = (omega * (t - t_ref)).sin_cos();
            let basis = Vector3::new(1.0, c, s);
            ata += basis * basis.transpose() * w[axis];
            atb += basis * (w[axis] * z[axis]);
            ztz += w[axis] * z[axis] * z[axis];
        }
        let x = ata.cholesky()?.solve(&atb);
        // Sum of w (z - basis . x)^2 = z'Wz - 2 x'A'Wz + x'A'WAx.
        let cost = (ztz - 2.0 * x.dot(&atb) + x.dot(&(ata * x))).max(0.0);
        Some((
            Periodic {
                omega,
                offset: x[0],
                a: x[1],
                b: x[2],
            },
            cost,
        ))
    }

    /// Where the track had the target at its last sighting: what a sighting that measures only
    /// some directions is held to in the others (held to the prediction instead, each such
    /// sighting would confirm the velocity the track had, and a coordinate no camera measures
    /// would run on at it).
    pub fn held(&self) -> Option<Point3<f64>> {
        let &(t_last, _, _) = self.seen.back()?;
        self.predict(t_last)
    }

    /// Whether the track foresees the target at `now` (see [`TargetTrack::foresee`]): every
    /// coordinate moves by a fitted periodic motion, and the target was seen within the
    /// periodic fit's reach ([`TargetTrack::predict`] uses it at `now`).
    pub fn foresees(&self, now: f64) -> bool {
        self.seen
            .back()
            .is_some_and(|&(t_last, _, _)| now - t_last <= PERIODIC_MAX_EXTRAPOLATION_S)
            && self.periodic.iter().all(Option::is_some)
    }

    /// Where the target will be at each of `times` (the first of them now), where the track
    /// foresees it ([`TargetTrack::foresees`]): as [`TargetTrack::predict`] has it, with no limit
    /// on how far ahead (for planning); empty otherwise.
    pub fn foresee(&self, times: &[f64]) -> Vec<Point3<f64>> {
        if !times.first().is_some_and(|&now| self.foresees(now)) {
            return Vec::new();
        }
        let weights = self.window_weights();
        times
            .iter()
            .map(|&t| {
                Point3::from(Vector3::from_fn(|axis, _| {
                    let p = self.periodic[axis].expect("checked above");
                    self.periodic_at(axis, &p, t, &weights)
                }))
            })
            .collect()
    }

    /// Per sighting in the window, the weight of each coordinate ([`coordinate_weights`]).
    fn window_weights(&self) -> Vec<Option<Vector3<f64>>> {
        self.seen
            .iter()
            .map(|(_, m, _)| coordinate_weights(m))
            .collect()
    }

    /// Coordinate `axis` at `t` by its periodic motion `p`, corrected by the recent sightings'
    /// deviation from it; `weights` as [`TargetTrack::window_weights`] gives them.
    fn periodic_at(
        &self,
        axis: usize,
        p: &Periodic,
        t: f64,
        weights: &[Option<Vector3<f64>>],
    ) -> f64 {
        p.at(t) + self.deviation(axis, p, t, weights)
    }

    /// Where the target is at time `t`: per coordinate, the periodic motion where it was fitted,
    /// corrected by the recent sightings' deviation from it; the local fit of the recent
    /// sightings for the others.
    pub fn predict(&self, t: f64) -> Option<Point3<f64>> {
        let &(t_last, _, _) = self.seen.back()?;
        if t - t_last > PERIODIC_MAX_EXTRAPOLATION_S || self.periodic.iter().all(Option::is_none) {
            return self.predict_locally(t);
        }
        // The local fit only for the coordinates without a periodic motion.
        let local = match self.periodic.iter().any(Option::is_none) {
            true => Some(self.predict_locally(t)?),
            false => None,
        };
        // Per sighting in the window, the weight of each coordinate, once for all three.
        let weights = self.window_weights();
        Some(Point3::from(Vector3::from_fn(|axis, _| {
            match self.periodic[axis] {
                Some(p) => self.periodic_at(axis, &p, t, &weights),
                // Made above whenever a coordinate has no periodic motion.
                None => local.map_or(f64::NAN, |l| l[axis]),
            }
        })))
    }

    /// The recent sightings' deviation from the periodic motion `p` of one coordinate, carried to
    /// `t`: a parabola fitted to the deviations of those in the window that measure the coordinate
    /// well (only those: a target hidden behind a marker only bounds it), its curvature carried
    /// [`DEVIATION_CURVATURE_S`] and its slope [`DEVIATION_SLOPE_S`] at most (what the periodic
    /// motion does not explain is followed closely while the target is seen, and a gap does not
    /// blow up the noise of so short a fit: the end slope of a parabola fitted over 1.5 s to
    /// sightings 4 mm apart is off by several mm/s); none without such sightings.
    /// `weights` are [`coordinate_weights`] of each sighting in the window.
    fn deviation(
        &self,
        axis: usize,
        p: &Periodic,
        t: f64,
        weights: &[Option<Vector3<f64>>],
    ) -> f64 {
        let strong: Vec<(f64, f64, f64)> = self
            .seen
            .iter()
            .zip(weights)
            .filter_map(|((ti, m, _), w)| {
                let w = (*w)?[axis];
                (w >= STRONG_WEIGHT * self.strongest[axis])
                    .then(|| (*ti, m.centre[axis] - p.at(*ti), w))
            })
            .collect();
        let (Some(&(t_first, _, _)), Some(&(t_last, _, _))) = (strong.first(), strong.last())
        else {
            return 0.0;
        };
        // Weighted least squares of d(s) = a + b s + c s^2 / 2, s = time - t_last, the order
        // dropping with the sightings' spread in time.
        let span = t_last - t_first;
        // (A slope from a short span is mostly noise, carried through a gap.)
        let k = match (strong.len(), span) {
            (n, span) if n >= 6 && span >= 1.0 => 3,
            (n, span) if n >= 4 && span >= 0.8 => 2,
            _ => 1,
        };
        let mut ata = nalgebra::Matrix3::<f64>::zeros();
        let mut atb = Vector3::<f64>::zeros();
        for &(ti, d, w) in &strong {
            let s = ti - t_last;
            let basis = Vector3::new(1.0, s, 0.5 * s * s);
            for r in 0..k {
                for c in 0..k {
                    ata[(r, c)] += w * basis[r] * basis[c];
                }
                atb[r] += w * basis[r] * d;
            }
        }
        for r in k..3 {
            ata[(r, r)] = 1.0;
        }
        let Some(c) = ata.lu().solve(&atb) else {
            return 0.0;
        };
        let dt = (t - t_last).max(0.0);
        let curved = dt.min(DEVIATION_CURVATURE_S);
        let sloped = dt.min(DEVIATION_SLOPE_S);
        c[0] + c[1] * sloped + c[2] * (0.5 * curved * curved + curved * (sloped - curved))
    }

    /// The prediction of the local fit alone: a Kalman filter of a constant acceleration driven by
    /// white jerk ([`JERK_DENSITY`]) run over the window's sightings, then extrapolated.
    fn predict_locally(&self, t: f64) -> Option<Point3<f64>> {
        let (t_last, x) = self.filtered()?;
        let dt = (t - t_last).clamp(0.0, MAX_EXTRAPOLATION_S);
        let accelerated = dt.min(ACCELERATION_HORIZON_S);
        let along = 0.5 * accelerated * accelerated + accelerated * (dt - accelerated);
        let predicted = Point3::from(
            x.fixed_rows::<3>(0) + x.fixed_rows::<3>(3) * dt + x.fixed_rows::<3>(6) * along,
        );
        predicted
            .coords
            .iter()
            .all(|c| c.is_finite())
            .then_some(predicted)
    }

    /// The window's sightings filtered: the last sighting's time and the state there (position,
    /// velocity, acceleration). Each sighting's covariance is its information's inverse, scaled so
    /// that a located sighting measures its best direction to [`LOCATED_SIGMA_M`], and a piece's
    /// has [`PIECE_BIAS_M`] more in every direction.
    fn filtered(&self) -> Option<(f64, SVector<f64, 9>)> {
        *self.filtered.get_or_init(|| self.filter_window())
    }

    /// [`TargetTrack::filtered`], computed.
    fn filter_window(&self) -> Option<(f64, SVector<f64, 9>)> {
        let (q, sigma_loc, sigma_bias) = (JERK_DENSITY, LOCATED_SIGMA_M, PIECE_BIAS_M);
        let (sigma_v0, sigma_a0) = (VELOCITY_PRIOR_M_S, ACCELERATION_PRIOR_M_S2);
        let largest = |m: &SphereMeasurement| m.information.symmetric_eigenvalues().max();
        let covariance = |m: &SphereMeasurement, located: bool| -> Option<Matrix3<f64>> {
            let reference = match located {
                true => largest(m),
                false => self.located_scale.unwrap_or_else(|| largest(m)),
            };
            let mut r = m.information.try_inverse()? * (sigma_loc * sigma_loc * reference);
            if !located {
                r += Matrix3::identity() * (sigma_bias * sigma_bias);
            }
            Some(r)
        };
        let mut sightings = self.seen.iter();
        let &(t0, ref m0, l0) = sightings.next()?;
        let mut x = SVector::<f64, 9>::zeros();
        x.fixed_rows_mut::<3>(0).copy_from(&m0.centre.coords);
        let mut p = SMatrix::<f64, 9, 9>::zeros();
        p.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&covariance(m0, l0)?);
        p.fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&(Matrix3::identity() * sigma_v0 * sigma_v0));
        p.fixed_view_mut::<3, 3>(6, 6)
            .copy_from(&(Matrix3::identity() * sigma_a0 * sigma_a0));
        let transition = |dt: f64| {
            let mut f = SMatrix::<f64, 9, 9>::identity();
            let mut noise = SMatrix::<f64, 9, 9>::zeros();
            let blocks = [
                [dt.powi(5) / 20.0, dt.powi(4) / 8.0, dt.powi(3) / 6.0],
                [dt.powi(4) / 8.0, dt.powi(3) / 3.0, dt.powi(2) / 2.0],
                [dt.powi(3) / 6.0, dt.powi(2) / 2.0, dt],
            ];
            for a in 0..3 {
                f[(a, 3 + a)] = dt;
                f[(a, 6 + a)] = 0.5 * dt * dt;
                f[(3 + a, 6 + a)] = dt;
                for r in 0..3 {
                    for c in 0..3 {
                        noise[(3 * r + a, 3 * c + a)] = q * blocks[r][c];
                    }
                }
            }
            (f, noise)
        };
        let mut t_prev = t0;
        for &(ti, ref m, located) in sightings {
            let (f, noise) = transition(ti - t_prev);
            x = f * x;
            p = f * p * f.transpose() + noise;
            t_prev = ti;
            let Some(r) = covariance(m, located) else {
                continue;
            };
            let s = p.fixed_view::<3, 3>(0, 0) + r;
            let Some(s_inv) = s.try_inverse() else {
                continue;
            };
            let gain: SMatrix<f64, 9, 3> = p.fixed_view::<9, 3>(0, 0) * s_inv;
            let innovation = m.centre.coords - x.fixed_rows::<3>(0);
            x += gain * innovation;
            p -= gain * s * gain.transpose();
            p = 0.5 * (p + p.transpose());
        }
        Some((t_prev, x))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Xorshift;

    /// A sighting that measures every direction alike.
    fn whole(centre: Point3<f64>) -> SphereMeasurement {
        SphereMeasurement {
            centre,
            information: Matrix3::identity(),
        }
    }

    #[test]
    fn the_track_predicts_through_gaps_and_ignores_a_stray_sighting() {
        let mut track = TargetTrack::default();
        let path = |t: f64| Point3::new(3.0 * (0.16 * t).cos(), 4.0 * (0.22 * t).sin(), 5.0);
        // Seen at 30 Hz for 2 s, then hidden for 1 s.
        for k in 0..60 {
            let t = k as f64 / 30.0;
            track.observe(t, whole(path(t)));
        }
        // A sighting 1.4 m off (the box), right after: left out.
        track.observe(2.0, whole(path(2.0) + Vector3::new(1.0, 1.0, 0.0)));
        // A constant acceleration extrapolated 1 s: off by the path's jerk, about 3 cm here.
        let error = (track.predict(3.0).expect("tracked") - path(3.0)).norm();
        assert!(error < 0.05, "predicted 1 s ahead {error} m off");
        // Hidden 3 s (both cameras can lose it that long: one behind the end effector, the other
        // behind a marker): past the acceleration's horizon the track goes on at its velocity
        // (about 0.8 m/s here, 0.4 m per 0.5 s) rather than stopping.
        let moving =
            (track.predict(5.0).expect("tracked") - track.predict(4.5).expect("tracked")).norm();
        assert!(moving > 0.3, "moved {moving} m in the last 0.5 s");
        let error = (track.predict(5.0).expect("tracked") - path(5.0)).norm();
        assert!(error < 0.5, "predicted 3 s ahead {error} m off");
        // One sighting after a gap longer than the window keeps the motion from before it.
        let mut after_gap = track.clone();
        let seen_at = after_gap.predict(3.8).expect("tracked");
        after_gap.observe(3.8, whole(seen_at));
        let moving = (after_gap.predict(4.3).expect("tracked") - seen_at).norm();
        assert!(moving > 0.3, "after the gap: moved {moving} m in 0.5 s");
        // Had the stray sighting counted, the prediction would be pulled far off.
        let mut fooled = track.clone();
        fooled
            .seen
            .push_back((2.0, whole(path(2.0) + Vector3::new(1.0, 1.0, 0.0)), true));
        fooled.filtered = OnceLock::new();
        assert!((fooled.predict(3.0).expect("tracked") - path(3.0)).norm() > 0.5);
    }

    #[test]
    fn a_sharp_turn_seen_whole_is_followed_within_a_few_frames() {
        // Back and forth along x at 0.5 m/s, turning every 4 s, seen whole at 30 Hz, 4 mm off at
        // random: as a triangle wave of the sweep's, while the end effector is not on it.
        let path = |t: f64| {
            let phase = t % 8.0;
            let x = if phase < 4.0 {
                0.5 * phase
            } else {
                2.0 - 0.5 * (phase - 4.0)
            };
            Point3::new(3.0 + x, 2.0, 5.5)
        };
        let mut track = TargetTrack::default();
        let mut rng = Xorshift::new(0x9e37_79b9_7f4a_7c15);
        let mut noise = || rng.uniform() * 2.0 - 1.0;
        // Where the controller wants it: 0.1 s ahead of the newest sighting (the frames'
        // latency and one control period): measured 0.012 m at most from 0.75 s after a turn,
        // 0.0045 m RMS between turns.
        let (mut after_turn, mut steady) = (0.0_f64, Vec::new());
        for k in 0..360 {
            let t = k as f64 / 30.0;
            let p = path(t) + Vector3::new(noise(), noise(), noise()) * 0.004;
            track.observe(t, whole(p));
            let error = (track.predict(t + 0.1).expect("tracked") - path(t + 0.1)).norm();
            match t % 4.0 {
                // From 0.75 s after a turn (the first at 4 s).
                since if t > 4.0 && (0.75..1.0).contains(&since) => {
                    after_turn = after_turn.max(error)
                }
                since if t > 2.0 && (1.0..3.9).contains(&since) => steady.push(error),
                _ => {}
            }
        }
        let rms = (steady.iter().map(|e| e * e).sum::<f64>() / steady.len() as f64).sqrt();
        eprintln!("after a turn {after_turn} m, between turns {rms} m RMS");
        assert!(after_turn < 0.02, "{after_turn} m off after a turn");
        assert!(rms < 0.006, "{rms} m RMS off between turns");
    }

    #[test]
    fn whole_sightings_in_a_row_replace_a_track_of_pieces_that_ran_off() {
        // Seen whole for 2 s at rest, then only in pieces (one camera, depth unmeasured) that
        // run off at 1 m/s with the arm, while the target stays where it was.
        let target = Point3::new(-3.0, -0.5, 5.0);
        let sight = Vector3::new(0.0, 1.0, 0.0);
        let mut track = TargetTrack::default();
        let mut t = 0.0;
        for _ in 0..60 {
            track.observe(t, whole(target));
            t += 1.0 / 30.0;
        }
        let pieces_from = t;
        for _ in 0..45 {
            let off = Vector3::new(0.0, 0.0, 1.0) * (t - pieces_from);
            track.observe(t, across(target + off, sight));
            t += 1.0 / 30.0;
        }
        let ran_off = (track.predict(t).expect("tracked") - target).norm();
        assert!(ran_off > 1.0, "the pieces took the track {ran_off} m off");
        // Three whole sightings far from it (the orange box taken for the sphere, as it was in up
        // to four frames in a row in ik-follow-box): still left out.
        let elsewhere = Point3::new(-2.0, 0.5, 5.0);
        for _ in 0..3 {
            track.observe(t, whole(elsewhere));
            t += 1.0 / 30.0;
        }
        let after_three = (track.predict(t).expect("tracked") - target).norm();
        assert!(
            after_three > 1.0,
            "three stray sightings moved the track to {after_three} m"
        );
        // The target located again, whole, frame after frame: it replaces the track once
        // REACQUIRE_SIGHTINGS of them agree, not a second later.
        let located_from = t;
        for _ in 0..REACQUIRE_SIGHTINGS {
            track.observe(t, whole(target));
            t += 1.0 / 30.0;
        }
        let error = (track.predict(t).expect("tracked") - target).norm();
        assert!(
            error < 0.05,
            "{error} m off {:.2} s after the target was located again",
            t - located_from
        );
    }

    /// A sighting of one camera looking along `sight`: only the two directions across it.
    fn across(centre: Point3<f64>, sight: Vector3<f64>) -> SphereMeasurement {
        let d = sight.normalize();
        SphereMeasurement {
            centre,
            information: Matrix3::identity() - d * d.transpose() + Matrix3::identity() * 1e-3,
        }
    }

    /// the assignment's target path (frame of the first joint).
    fn spec_path(t: f64) -> Point3<f64> {
        use std::f64::consts::PI;
        Point3::new(
            3.0 * (PI * t / 20.0).cos(),
            4.0 * (PI * t / 14.0).sin() + 0.5,
            (PI * t / 18.0).sin() + 4.5,
        )
    }

    /// A track of `path` seen for `seconds` at 30 Hz, whole for 2 s, then by one camera for 1 s
    /// (its depth unmeasured), then not at all for 1 s, over and over; measured 4 mm off at random.
    fn seen_in_bursts(path: impl Fn(f64) -> Point3<f64>, seconds: f64) -> TargetTrack {
        let mut track = TargetTrack::default();
        let mut rng = Xorshift::new(0x2545_f491_4f6c_dd1d);
        let mut noise = || rng.uniform() * 2.0 - 1.0;
        for k in 0..(seconds * 30.0) as usize {
            let t = k as f64 / 30.0;
            let p = path(t) + Vector3::new(noise(), noise(), noise()) * 0.004;
            match t % 4.0 {
                phase if phase < 2.0 => track.observe(t, whole(p)),
                phase if phase < 3.0 => track.observe(t, across(p, Vector3::x())),
                _ => {}
            }
        }
        track
    }

    #[test]
    fn a_periodic_target_is_predicted_through_long_gaps() {
        // 60 s of sightings, then hidden for 4 s.
        let track = seen_in_bursts(spec_path, 60.0);
        assert!(
            track.periodic.iter().all(Option::is_some),
            "{:?}",
            track.periodic
        );
        let worst = (0..=40)
            .map(|k| 60.0 + k as f64 * 0.1)
            .map(|t| (track.predict(t).expect("tracked") - spec_path(t)).norm())
            .fold(0.0, f64::max);
        assert!(worst < 0.01, "periodic: {worst} m off within 4 s");
        // The local fit alone, over the same gap.
        let worst_locally = (0..=40)
            .map(|k| 60.0 + k as f64 * 0.1)
            .map(|t| (track.predict_locally(t).expect("tracked") - spec_path(t)).norm())
            .fold(0.0, f64::max);
        assert!(worst_locally > 0.05, "local fit: {worst_locally} m off");
        // Foreseen a minute ahead, past the prediction's 20 s, for planning.
        let times: Vec<f64> = (0..=300).map(|k| 60.0 + k as f64 * 0.2).collect();
        let path = track.foresee(&times);
        assert!(track.foresees(60.0));
        assert!(!track.foresees(81.0), "not 20 s past the last sighting");
        assert_eq!(path.len(), times.len());
        let worst_ahead = times
            .iter()
            .zip(&path)
            .map(|(&t, p)| (p - spec_path(t)).norm())
            .fold(0.0, f64::max);
        assert!(
            worst_ahead < 0.02,
            "foreseen: {worst_ahead} m off within 60 s"
        );
    }

    #[test]
    fn a_target_that_is_not_periodic_is_left_to_the_local_fit() {
        // Speeding up (a chirp) in x and y, steady in z: only z is one sinusoid.
        let chirp = |t: f64| Point3::new(3.0 * (0.002 * t * t).cos(), 0.02 * t * t, 5.0);
        let track = seen_in_bursts(chirp, 60.0);
        assert_eq!(track.periodic[0], None);
        assert_eq!(track.periodic[1], None);
        let (t, p) = (61.0, track.predict(61.0).expect("tracked"));
        let local = track.predict_locally(t).expect("tracked");
        assert_eq!((p.x, p.y), (local.x, local.y));
        assert!(!track.foresees(61.0));
        assert!(track.foresee(&[61.0]).is_empty());
        // Too short a history for any periodic fit.
        let track = seen_in_bursts(spec_path, PERIODIC_MIN_SPAN_S - 1.0);
        assert_eq!(track.periodic, [None; 3]);
    }

    #[test]
    fn a_first_periodic_fit_that_misses_the_last_sightings_is_not_taken() {
        // 12 s on a straight line in x, the last 3 s seen only across x (as pieces in a camera
        // looking along x), so that no recent sighting measures x well: a sinusoid 0.1 m off the
        // local fit at the last sighting is refused for a coordinate that had none, kept for one
        // that had (a refit, not a first fit); one 0.01 m off is taken.
        let line = |t: f64| Point3::new(0.2 * t, 1.0, 5.0);
        let mut track = TargetTrack::default();
        for k in 0..360 {
            let t = k as f64 / 30.0;
            match t < 9.0 {
                true => track.observe(t, whole(line(t))),
                false => track.observe(t, across(line(t), Vector3::x())),
            }
        }
        let t_last = 359.0 / 30.0;
        let local = track.predict_locally(t_last).expect("tracked");
        let off = |by: f64| Periodic {
            omega: 0.1,
            offset: local.x + by - 0.1 * (0.1 * t_last).sin(),
            a: 0.0,
            b: 0.1,
        };
        let fits = [Some(off(0.1)), None, None];
        track.periodic = [None; 3];
        assert_eq!(track.agreeing(fits), [None; 3]);
        let near = [Some(off(0.01)), None, None];
        assert_eq!(track.agreeing(near), near);
        track.periodic = [Some(off(0.0)), None, None];
        assert_eq!(track.agreeing(fits), fits);
    }

    #[test]
    fn pieces_held_where_the_track_last_had_the_target_hold_an_unmeasured_coordinate_still() {
        // Seen whole for 1 s moving at 0.5 m/s in y and 0.2 m/s in x, then for 6 s only by
        // camera2 (along y): its pieces measure x and z, and y only by the pull towards where
        // they are held (`measure_sphere`'s start). Through the first 2 s the whole sightings
        // still carry y on at their speed (a hidden target goes on moving); once they are out of
        // the window, nothing measures y.
        let path = |t: f64| Point3::new(4.0 + 0.2 * t, 2.0 + 0.5 * t, 5.5);
        let follow = |held: bool| {
            let mut track = TargetTrack::default();
            let mut y_at = Vec::new();
            for k in 0..210 {
                let t = k as f64 / 30.0;
                if t < 1.0 {
                    track.observe(t, whole(path(t)));
                } else {
                    let start = match held {
                        true => track.held(),
                        false => track.predict(t),
                    };
                    let mut seen = path(t);
                    seen.y = start.expect("tracked").y;
                    track.observe(t, across(seen, Vector3::y()));
                }
                if k % 30 == 29 {
                    y_at.push(track.predict(t).expect("tracked").y);
                }
            }
            let t = 209.0 / 30.0;
            let x_off = (track.predict(t).expect("tracked").x - path(t).x).abs();
            assert!(x_off < 0.005, "x, measured throughout, {x_off} m off");
            y_at
        };
        // Held to the prediction, each piece confirms the velocity the track had: y goes on at
        // 0.5 m/s to the end.
        let predicted = follow(false);
        let moved = predicted[6] - predicted[5];
        assert!(
            moved > 0.4,
            "held to the prediction, y moved {moved} m in the last second"
        );
        let held = follow(true);
        let moved = (held[6] - held[5]).abs();
        assert!(moved < 0.1, "y moved {moved} m in the last second");
        let (lo, hi) = held[3..]
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), y| {
                (lo.min(*y), hi.max(*y))
            });
        assert!(hi - lo < 0.3, "y spread over {} m in the last 3 s", hi - lo);
    }
}
