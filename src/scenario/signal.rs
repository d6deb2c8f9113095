//! Scalar functions of sim time for the joints and the target's coordinates: constants, sines,
//! sums of sines, triangle waves and smooth paths through waypoints, each with its rate. Pure
//! maths: no Bevy.

use std::f64::consts::TAU;

use serde::{Deserialize, Serialize};

/// A scalar function of sim time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Signal {
    /// Always this value.
    Constant(f64),
    /// `offset + amplitude * sin(2 pi t / period + phase)`.
    Sine {
        /// Peak deviation from `offset`.
        amplitude: f64,
        /// Period (s), positive.
        period: f64,
        /// Phase (rad) at t = 0.
        #[serde(default)]
        phase: f64,
        /// Centre value.
        #[serde(default)]
        offset: f64,
    },
    /// A sum of sines about `offset`: `offset + sum of amplitude * sin(2 pi t / period + phase)`.
    Sines {
        /// The sines.
        terms: Vec<SineTerm>,
        /// Centre value.
        #[serde(default)]
        offset: f64,
    },
    /// A triangle wave shaped like the sine of the same parameters: from `offset` up to
    /// `offset + amplitude` in a quarter period, down to `offset - amplitude`, and back, at the
    /// constant speed `4 amplitude / period`.
    Triangle {
        /// Peak deviation from `offset`.
        amplitude: f64,
        /// Period (s), positive.
        period: f64,
        /// Phase (rad) at t = 0, as the sine's.
        #[serde(default)]
        phase: f64,
        /// Centre value.
        #[serde(default)]
        offset: f64,
    },
    /// Waypoints `(time, value)` joined smoothly: a piecewise cubic that passes through each,
    /// never overshoots between two (monotone, as SciPy's PCHIP), starts and ends at zero speed,
    /// and holds the first value before the first time and the last after the last.
    Waypoints(Vec<(f64, f64)>),
}

/// One term of [`Signal::Sines`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SineTerm {
    /// Peak deviation.
    pub amplitude: f64,
    /// Period (s), positive.
    pub period: f64,
    /// Phase (rad) at t = 0.
    #[serde(default)]
    pub phase: f64,
}

/// The triangle wave of unit amplitude with the sine's phase: `(2 / pi) asin(sin x)`, and its
/// slope in x.
fn triangle(x: f64) -> (f64, f64) {
    let value = std::f64::consts::FRAC_2_PI * x.sin().asin();
    let slope =
        std::f64::consts::FRAC_2_PI * x.cos().signum() * f64::from(u8::from(x.cos() != 0.0));
    (value, slope)
}

/// The slopes at the waypoints of a monotone piecewise cubic through them (zero at both ends):
/// a weighted harmonic mean of the neighbouring secants, zero where the data turn (Fritsch and
/// Butland's rule).
fn waypoint_slopes(points: &[(f64, f64)]) -> Vec<f64> {
    let n = points.len();
    let mut slopes = vec![0.0; n];
    for k in 1..n.saturating_sub(1) {
        let (h0, h1) = (points[k].0 - points[k - 1].0, points[k + 1].0 - points[k].0);
        let d0 = (points[k].1 - points[k - 1].1) / h0;
        let d1 = (points[k + 1].1 - points[k].1) / h1;
        if d0 * d1 > 0.0 {
            let (w1, w2) = (2.0 * h1 + h0, h1 + 2.0 * h0);
            slopes[k] = (w1 + w2) / (w1 / d0 + w2 / d1);
        }
    }
    slopes
}

/// The value and rate at `t` of the cubic through `points` with `slopes` (see
/// [`Signal::Waypoints`]).
fn waypoints_at(points: &[(f64, f64)], slopes: &[f64], t: f64) -> (f64, f64) {
    let (Some(first), Some(last)) = (points.first(), points.last()) else {
        return (0.0, 0.0);
    };
    if t <= first.0 {
        return (first.1, 0.0);
    }
    if t >= last.0 {
        return (last.1, 0.0);
    }
    let k = points
        .partition_point(|p| p.0 <= t)
        .clamp(1, points.len() - 1)
        - 1;
    let ((t0, y0), (t1, y1)) = (points[k], points[k + 1]);
    let h = t1 - t0;
    let s = (t - t0) / h;
    let (m0, m1) = (slopes[k] * h, slopes[k + 1] * h);
    // Cubic Hermite basis in s, and its derivative.
    let (s2, s3) = (s * s, s * s * s);
    let value = (2.0 * s3 - 3.0 * s2 + 1.0) * y0
        + (s3 - 2.0 * s2 + s) * m0
        + (-2.0 * s3 + 3.0 * s2) * y1
        + (s3 - s2) * m1;
    let rate = ((6.0 * s2 - 6.0 * s) * y0
        + (3.0 * s2 - 4.0 * s + 1.0) * m0
        + (-6.0 * s2 + 6.0 * s) * y1
        + (3.0 * s2 - 2.0 * s) * m1)
        / h;
    (value, rate)
}

impl Signal {
    /// The value at time `t` (s).
    pub fn value(&self, t: f64) -> f64 {
        self.value_and_rate(t).0
    }

    /// The time derivative at `t`.
    pub fn rate(&self, t: f64) -> f64 {
        self.value_and_rate(t).1
    }

    /// The value and the time derivative at `t`.
    pub fn value_and_rate(&self, t: f64) -> (f64, f64) {
        match self {
            Signal::Constant(v) => (*v, 0.0),
            &Signal::Sine {
                amplitude,
                period,
                phase,
                offset,
            } => {
                let x = TAU * t / period + phase;
                (
                    offset + amplitude * x.sin(),
                    amplitude * TAU / period * x.cos(),
                )
            }
            Signal::Sines { terms, offset } => terms.iter().fold((*offset, 0.0), |(v, r), term| {
                let x = TAU * t / term.period + term.phase;
                (
                    v + term.amplitude * x.sin(),
                    r + term.amplitude * TAU / term.period * x.cos(),
                )
            }),
            &Signal::Triangle {
                amplitude,
                period,
                phase,
                offset,
            } => {
                let (value, slope) = triangle(TAU * t / period + phase);
                (offset + amplitude * value, amplitude * slope * TAU / period)
            }
            Signal::Waypoints(points) => waypoints_at(points, &waypoint_slopes(points), t),
        }
    }

    /// The smallest and largest value the signal can take (for a sum of sines, its offset give
    /// or take the sum of the amplitudes).
    pub fn range(&self) -> (f64, f64) {
        match self {
            Signal::Constant(v) => (*v, *v),
            &Signal::Sine {
                amplitude, offset, ..
            }
            | &Signal::Triangle {
                amplitude, offset, ..
            } => (offset - amplitude.abs(), offset + amplitude.abs()),
            Signal::Sines { terms, offset } => {
                let spread: f64 = terms.iter().map(|t| t.amplitude.abs()).sum();
                (offset - spread, offset + spread)
            }
            Signal::Waypoints(points) => points
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (_, v)| {
                    (lo.min(*v), hi.max(*v))
                }),
        }
    }

    pub(super) fn check(&self, field: &str) -> Result<(), (String, String)> {
        let finite = |values: &[f64]| values.iter().all(|v| v.is_finite());
        let period = |period: f64, field: String| {
            if period.is_finite() && period > 0.0 {
                Ok(())
            } else {
                Err((field, format!("must be positive, got {period}")))
            }
        };
        let ok = match self {
            Signal::Constant(v) => finite(&[*v]),
            &Signal::Sine {
                amplitude,
                period: p,
                phase,
                offset,
            }
            | &Signal::Triangle {
                amplitude,
                period: p,
                phase,
                offset,
            } => {
                period(p, format!("{field}.period"))?;
                finite(&[amplitude, phase, offset])
            }
            Signal::Sines { terms, offset } => {
                if terms.is_empty() {
                    return Err((format!("{field}.terms"), "needs at least one sine".into()));
                }
                for (i, term) in terms.iter().enumerate() {
                    period(term.period, format!("{field}.terms[{i}].period"))?;
                    if !finite(&[term.amplitude, term.phase]) {
                        return Err((
                            format!("{field}.terms[{i}]"),
                            "every number must be finite".into(),
                        ));
                    }
                }
                finite(&[*offset])
            }
            Signal::Waypoints(points) => {
                if points.is_empty() {
                    return Err((field.into(), "needs at least one waypoint".into()));
                }
                for (i, pair) in points.windows(2).enumerate() {
                    if pair[1].0.partial_cmp(&pair[0].0) != Some(std::cmp::Ordering::Greater) {
                        return Err((
                            format!("{field}[{}]", i + 1),
                            format!("times must increase: {} after {}", pair[1].0, pair[0].0),
                        ));
                    }
                }
                points.iter().all(|(t, v)| finite(&[*t, *v]))
            }
        };
        if ok {
            Ok(())
        } else {
            Err((field.into(), "every number must be finite".into()))
        }
    }
}
