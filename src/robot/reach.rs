//! How close the end effector can get to a point: the one reachability test of the reports, the
//! controller and the command line. Pure maths, no Bevy.
//!
//! Global, not local: a local IK solve from one start misses targets whose only solutions lie on
//! another branch or have a joint at its limit. [`Reach`] solves from a start given by the caller
//! and from a grid of starts over the free joints' ranges (three a joint), and keeps the closest.
//! For the `ivr2021` arm with joint2 frozen a closed form exists (the distance from joint2 fixes
//! joint4, and the rest is a circle against the limits); the tests check the grid against it.

use nalgebra::Point3;

use super::kinematics::{IkOptions, IkSolution, Kinematics};

/// A point is within reach when some pose within the limits puts the end effector this close (m).
pub const REACH_TOLERANCE_M: f64 = 1e-3;

/// Starts per free joint in the grid of [`Reach`]: at the middle of each third of its range.
const STARTS_PER_JOINT: usize = 3;

/// The end effector's reach with some joints frozen at 0: the closest any pose within the limits
/// gets to a point, searched from a grid of starts.
#[derive(Clone, Debug)]
pub struct Reach {
    kinematics: Kinematics,
    frozen: Vec<bool>,
    starts: Vec<Vec<f64>>,
    options: IkOptions,
}

impl Reach {
    /// The reach of `kinematics` with the `frozen` joints (one flag per joint) held at 0.
    pub fn new(kinematics: &Kinematics, frozen: &[bool]) -> Self {
        let limits = kinematics.limits();
        let n = limits.len();
        let frozen: Vec<bool> = (0..n)
            .map(|i| frozen.get(i).copied().unwrap_or(false))
            .collect();
        // Every combination of the free joints' grid values; the frozen ones at 0.
        let mut starts = vec![vec![0.0; n]];
        for (i, &(lo, hi)) in limits.iter().enumerate() {
            if frozen[i] {
                for s in &mut starts {
                    s[i] = 0.0f64.clamp(lo, hi);
                }
                continue;
            }
            let values: Vec<f64> = (0..STARTS_PER_JOINT)
                .map(|k| lo + (hi - lo) * (k as f64 + 0.5) / STARTS_PER_JOINT as f64)
                .collect();
            starts = starts
                .into_iter()
                .flat_map(|s| {
                    values.iter().map(move |&v| {
                        let mut s = s.clone();
                        s[i] = v;
                        s
                    })
                })
                .collect();
        }
        Self {
            kinematics: kinematics.clone(),
            options: IkOptions {
                tolerance: 1e-9,
                max_iterations: 100,
                restarts: 0,
                frozen: (0..n).filter(|&i| frozen[i]).collect(),
            },
            frozen,
            starts,
        }
    }

    /// The joints held at 0, one flag per joint.
    pub fn frozen(&self) -> &[bool] {
        &self.frozen
    }

    /// The solve from `hint` (if given), then one from each start of the grid, in that order:
    /// each the closest pose its descent found (see [`Kinematics::solve_ik`]).
    pub fn solutions(&self, target: &Point3<f64>, hint: Option<&[f64]>) -> Vec<IkSolution> {
        let hint = hint.map(|h| self.held(h));
        hint.iter()
            .chain(&self.starts)
            .map(|start| self.kinematics.solve_ik(target, start, &self.options))
            .collect()
    }

    /// The closest pose to `target` within the limits, from `hint` and the grid (stopping at the
    /// first that reaches it).
    pub fn closest(&self, target: &Point3<f64>, hint: Option<&[f64]>) -> IkSolution {
        let hint = hint.map(|h| self.held(h));
        let mut best: Option<IkSolution> = None;
        for start in hint.iter().chain(&self.starts) {
            let solution = self.kinematics.solve_ik(target, start, &self.options);
            if best.as_ref().is_none_or(|b| solution.residual < b.residual) {
                best = Some(solution);
            }
            if best.as_ref().is_some_and(|b| b.converged) {
                break;
            }
        }
        best.expect("the grid has at least one start")
    }

    /// The smallest distance (m) between `target` and the end effector of any pose within the
    /// limits: 0 (to the solver's tolerance) when it is within reach; infinite when not finite.
    pub fn distance(&self, target: &Point3<f64>) -> f64 {
        if !target.coords.iter().all(|c| c.is_finite()) {
            return f64::INFINITY;
        }
        self.closest(target, None).residual
    }

    /// Whether some pose within the limits puts the end effector within [`REACH_TOLERANCE_M`]
    /// of `target`; stops at the first start that does.
    pub fn is_reachable(&self, target: &Point3<f64>) -> bool {
        target.coords.iter().all(|c| c.is_finite())
            && self.starts.iter().any(|start| {
                self.kinematics
                    .solve_ik(target, start, &self.options)
                    .residual
                    <= REACH_TOLERANCE_M
            })
    }

    /// `q` with the frozen joints at 0.
    fn held(&self, q: &[f64]) -> Vec<f64> {
        (0..self.frozen.len())
            .map(|i| match self.frozen[i] {
                true => 0.0,
                false => q.get(i).copied().unwrap_or(0.0),
            })
            .collect()
    }
}

/// Whether an end-effector position (robot frame) can be reached with the frozen joints held at
/// 0 (see [`Reach::is_reachable`]). Builds the grid each call: hold a [`Reach`] for many points.
pub fn is_reachable(kinematics: &Kinematics, target: &Point3<f64>, frozen: &[bool]) -> bool {
    Reach::new(kinematics, frozen).is_reachable(target)
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;

    use super::*;
    use crate::rng::Xorshift;
    use crate::robot::RobotDescription;

    /// The closed form for `ivr2021` with joint2 frozen, relative to joint2: the end effector is
    /// `Rz(q1) (a, -c sin q3, c cos q3)` with `a = 2.8 sin q4`, `c = 3.2 + 2.8 cos q4`. In the
    /// half plane of (horizontal distance, height) the reachable set is the annulus between
    /// 4.25 m (joint4 at a limit) and 6 m (straight) above the horizontal (joint3 at a limit),
    /// outside the circle of radius 2.8 about (0, 3.2) (joint3 at 0, joint4 anywhere). Returns
    /// the distance from the point (horizontal `rho`, height `z`) to that set.
    fn closed_form_distance(rho: f64, z: f64) -> f64 {
        let (l1, l2) = (3.2f64, 2.8f64);
        let (inner, outer) = ((l1 * l1 + l2 * l2).sqrt(), l1 + l2);
        let d = rho.hypot(z);
        if (inner..=outer).contains(&d) && z >= 0.0 && rho * rho + (z - l1).powi(2) >= l2 * l2 {
            return 0.0;
        }
        let arc = |centre: f64, radius: f64, from: f64, to: f64| {
            let a = (z - centre).atan2(rho).clamp(from, to);
            (rho - radius * a.cos()).hypot(z - centre - radius * a.sin())
        };
        let floor = (rho - rho.clamp(inner, outer)).hypot(z);
        [
            floor,
            arc(0.0, outer, 0.0, std::f64::consts::FRAC_PI_2),
            arc(0.0, inner, 0.0, l1.atan2(l2)),
            arc(l1, l2, 0.0, std::f64::consts::FRAC_PI_2),
        ]
        .into_iter()
        .fold(f64::INFINITY, f64::min)
    }

    fn robot() -> (Kinematics, Point3<f64>) {
        let k = Kinematics::new(&RobotDescription::default_robot());
        let joint2 = Point3::from(k.reference_origin() + Vector3::new(0.0, 0.0, 4.0));
        (k, joint2)
    }

    /// The closed form's distance of a world point.
    fn oracle(joint2: &Point3<f64>, p: &Point3<f64>) -> f64 {
        let r = p - joint2;
        closed_form_distance(r.x.hypot(r.y), r.z)
    }

    #[test]
    fn the_grid_agrees_with_the_closed_form_over_the_workspace() {
        let (k, joint2) = robot();
        let reach = Reach::new(&k, &[false, true, false, false]);
        let mut rng = Xorshift::new(7);
        let mut reachable = 0;
        for _ in 0..3000 {
            let p = joint2
                + Vector3::new(
                    rng.range(-7.0, 7.0),
                    rng.range(-7.0, 7.0),
                    rng.range(-4.0, 7.0),
                );
            let expected = oracle(&joint2, &p);
            let found = reach.distance(&p);
            assert!(
                (found - expected).abs() < 1e-4,
                "{p}: grid {found}, closed form {expected}"
            );
            assert_eq!(reach.is_reachable(&p), expected <= REACH_TOLERANCE_M, "{p}");
            reachable += usize::from(expected == 0.0);
        }
        assert!(reachable > 300, "{reachable} of 3000 in reach");
    }

    #[test]
    fn targets_whose_only_solutions_have_a_joint_at_its_limit_are_in_reach() {
        let (k, joint2) = robot();
        let reach = Reach::new(&k, &[false, true, false, false]);
        let half_pi = std::f64::consts::FRAC_PI_2;
        // Joint3 at a limit: level with joint2 (the link horizontal); joint4 at a limit: 4.25 m
        // from joint2; both at once: the corner of the two.
        for q in [
            [0.4, 0.0, -half_pi, -1.0],
            [-2.5, 0.0, half_pi, 0.3],
            [1.2, 0.0, 0.7, half_pi],
            [3.0, 0.0, -0.2, -half_pi],
            [0.0, 0.0, half_pi, half_pi],
        ] {
            let p = k.end_effector(&q);
            assert!(
                oracle(&joint2, &p) < 1e-9,
                "{q:?} is on the closed form's edge"
            );
            let closest = reach.closest(&p, None);
            assert!(closest.residual < 1e-6, "{q:?}: {}", closest.residual);
            assert!(reach.is_reachable(&p));
            // A hair beyond the edge is out of reach by that hair.
            let out = joint2 + (p - joint2) * 0.999;
            let expected = oracle(&joint2, &out);
            if expected > 0.0 {
                assert!((reach.distance(&out) - expected).abs() < 1e-6, "{q:?}");
            }
        }
        // Below joint2 by 0.5 m (ik-follow at 63 s): out of reach by exactly 0.5 m.
        let below = joint2 + Vector3::new(-2.673, 4.5, -0.5);
        assert!((reach.distance(&below) - 0.5).abs() < 1e-6);
        assert!(!reach.is_reachable(&below));
    }

    #[test]
    fn all_four_joints_reach_further_and_nothing_finite_is_lost() {
        let (k, joint2) = robot();
        let free = Reach::new(&k, &[false; 4]);
        let frozen = Reach::new(&k, &[false, true, false, false]);
        // Below joint2 and out: only joint2's tilt reaches it.
        let p = joint2 + Vector3::new(4.0, 1.0, -1.5);
        assert!(!frozen.is_reachable(&p));
        assert!(free.is_reachable(&p));
        assert!(
            free.distance(&Point3::new(f64::NAN, 0.0, 0.0))
                .is_infinite()
        );
        assert!(!free.is_reachable(&Point3::new(1e308, 1e308, 1e308)));
    }
}
