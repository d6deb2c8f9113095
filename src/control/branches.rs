//! Branch changes planned ahead: over the target's predicted path, the sequence of closest poses,
//! and of straight swings between them, that leaves the end effector least far beyond the closest
//! any pose gets, by dynamic programming. Out of reach, where a change happens decides what it
//! costs: the cheap ones are seen seconds ahead, on where the target will go.

use nalgebra::Point3;

use crate::robot::{IkOptions, Kinematics, REACH_TOLERANCE_M, Reach};

/// The path is sampled this often (s).
pub const STEP_S: f64 = 0.2;
/// How far ahead the plan looks (s).
pub const HORIZON_S: f64 = 60.0;
/// Poses kept at a sample while at most this much further (m) from the target than the closest:
/// a joint held at its limit while the target draws away may cost less than a change.
const HOLD_OFF_M: f64 = 0.7;
/// In reach, how much more straying from the target costs than beyond the closest out of reach:
/// the plan changes branch while the target is in reach only where no plan can avoid it.
const IN_REACH_WEIGHT: f64 = 100.0;
/// Two poses this near in every joint (rad) are one.
const SAME_POSE_RAD: f64 = 0.05;
/// Every this many samples the poses are searched for from the grid of starts too (in between,
/// those found are carried on).
const GRID_EVERY: usize = 5;
/// Points along a motion between samples at which its distance from the target is weighed.
const MOTION_SAMPLES: usize = 8;

/// What the plan says the arm should do.
#[derive(Clone, Debug, PartialEq)]
pub enum BranchDecision {
    /// Stay on the branch it is on over the whole horizon, even held at a limit.
    Stay,
    /// Stay until `after_s` from now, then change to the branch of `pose` (a closest pose to the
    /// target a sample later, where the plan's motion ends).
    Change {
        /// When (s from now).
        after_s: f64,
        /// The pose to change to.
        pose: Vec<f64>,
    },
}

/// The arm as the planner models it: its kinematics, reach, limits and swing speeds.
pub struct BranchPlanner<'a> {
    /// The arm's kinematic model.
    pub kinematics: &'a Kinematics,
    /// The closest poses from starts all over the joint ranges.
    pub reach: &'a Reach,
    /// The local solve's settings (frozen joints held).
    pub local: IkOptions,
    /// Per joint, the swing speed (rad/s).
    pub speeds: &'a [f64],
    /// Per joint, the speed of following (rad/s): a faster motion between samples is a change.
    pub follow_speeds: &'a [f64],
}

/// One pose at a sample: its joints and how much further (m) than the closest it leaves the end
/// effector from the target.
#[derive(Clone, Debug)]
struct Pose {
    q: Vec<f64>,
    off: f64,
}

impl BranchPlanner<'_> {
    /// The decision now for an arm at `arm` on the branch of `current`, the target predicted at
    /// `path[k]` at `k` [`STEP_S`] from now; `None` without a path.
    pub fn decide(
        &self,
        arm: &[f64],
        current: &[f64],
        path: &[Point3<f64>],
    ) -> Option<BranchDecision> {
        let first = path.first()?;
        let here = self.kinematics.solve_ik(first, current, &self.local).q;
        let mut layers: Vec<(Vec<Pose>, f64)> = Vec::with_capacity(path.len());
        let mut previous: Vec<Vec<f64>> = vec![here];
        for (k, target) in path.iter().enumerate() {
            let (poses, closest) = self.poses(target, &previous, k == 0, k % GRID_EVERY == 0);
            previous = poses.iter().map(|p| p.q.clone()).collect();
            layers.push((poses, closest));
        }
        // The arm's own branch is the first pose of the first layer (the continuation of `here`).
        let (first_poses, first_closest) = &layers[0];
        let weigh = |p: &Pose, closest: f64| p.off * p.off * STEP_S * reach_weight(closest);
        let closests: Vec<f64> = layers.iter().map(|l| l.1).collect();
        let ahead = Ahead {
            path,
            closests: &closests,
        };
        // The value of each pose of the first layer: reached from where the arm is by a motion now.
        let mut value: Vec<f64> = first_poses
            .iter()
            .map(|p| weigh(p, *first_closest) + self.motion_cost(arm, &p.q, &ahead, 0))
            .collect();
        // Per layer after the first, per pose, the pose of the layer before it came from.
        let mut from: Vec<Vec<usize>> = Vec::with_capacity(layers.len());
        for (k, (poses, closest)) in layers.iter().enumerate().skip(1) {
            let before = &layers[k - 1].0;
            let mut next_value = Vec::with_capacity(poses.len());
            let mut next_from = Vec::with_capacity(poses.len());
            for p in poses {
                let (best, j) = before
                    .iter()
                    .enumerate()
                    .map(|(j, b)| (value[j] + self.motion_cost(&b.q, &p.q, &ahead, k - 1), j))
                    .min_by(|a, b| a.0.total_cmp(&b.0))
                    .unwrap_or((f64::INFINITY, 0));
                next_value.push(best + weigh(p, *closest));
                next_from.push(j);
            }
            value = next_value;
            from.push(next_from);
        }
        let (mut i, _) = value
            .iter()
            .copied()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(&b.1))?;
        let mut chain = vec![i];
        for f in from.iter().rev() {
            i = f[i];
            chain.push(i);
        }
        chain.reverse();
        // The first change along the plan: off the arm's own branch at the first sample, or a
        // motion faster than following allows, started where the plan starts it (a sample before
        // the pose it goes to).
        if chain[0] != 0 {
            return Some(BranchDecision::Change {
                after_s: 0.0,
                pose: first_poses[chain[0]].q.clone(),
            });
        }
        let change = (1..chain.len()).find(|&k| {
            let a = &layers[k - 1].0[chain[k - 1]].q;
            let b = &layers[k].0[chain[k]].q;
            (0..a.len()).any(|i| (b[i] - a[i]).abs() > self.follow_speeds[i] * STEP_S)
        });
        Some(match change {
            None => BranchDecision::Stay,
            Some(k) => BranchDecision::Change {
                after_s: (k - 1) as f64 * STEP_S,
                pose: layers[k].0[chain[k]].q.clone(),
            },
        })
    }

    /// The poses kept at one sample: the continuations of the poses of the sample before (the
    /// first of them first), then (if `grid`) the closest poses from the grid of starts; one of
    /// each near pair, those within [`HOLD_OFF_M`] of the closest (and the first, if
    /// `keep_first`); and the closest distance.
    fn poses(
        &self,
        target: &Point3<f64>,
        previous: &[Vec<f64>],
        keep_first: bool,
        grid: bool,
    ) -> (Vec<Pose>, f64) {
        let continued = previous
            .iter()
            .map(|q| self.kinematics.solve_ik(target, q, &self.local));
        let searched = match grid {
            true => self.reach.solutions(target, None),
            false => Vec::new(),
        };
        let solutions: Vec<_> = continued.chain(searched).collect();
        let closest = solutions
            .iter()
            .map(|s| s.residual)
            .fold(f64::INFINITY, f64::min);
        let mut poses: Vec<Pose> = Vec::new();
        for (i, s) in solutions.into_iter().enumerate() {
            let off = (s.residual - closest).max(0.0);
            if off > HOLD_OFF_M && !(keep_first && i == 0) {
                continue;
            }
            let same = |p: &Pose| {
                p.q.iter()
                    .zip(&s.q)
                    .all(|(a, b)| (a - b).abs() <= SAME_POSE_RAD)
            };
            if !poses.iter().any(same) {
                poses.push(Pose { q: s.q, off });
            }
        }
        (poses, closest)
    }

    /// The cost (s m^2) of moving from `a` to `b` along a straight line in joint space at the swing
    /// speeds, from sample `start` to the next: the square of how far beyond the closest the end
    /// effector strays from the target (as it moves between the two samples), integrated over the
    /// motion's time; by [`IN_REACH_WEIGHT`] where the target is in reach.
    fn motion_cost(&self, a: &[f64], b: &[f64], ahead: &Ahead, start: usize) -> f64 {
        let time = a
            .iter()
            .zip(b)
            .zip(self.speeds)
            .map(|((x, y), v)| (y - x).abs() / v.max(1e-9))
            .fold(0.0, f64::max);
        if time == 0.0 {
            return 0.0;
        }
        let mut sum = 0.0;
        for k in 1..=MOTION_SAMPLES {
            let s = k as f64 / MOTION_SAMPLES as f64;
            let q: Vec<f64> = a.iter().zip(b).map(|(x, y)| x + (y - x) * s).collect();
            let (target, closest) = ahead.at(start as f64 + s);
            let stray = ((self.kinematics.end_effector(&q) - target).norm() - closest).max(0.0);
            sum += reach_weight(closest) * stray * stray;
        }
        time * sum / MOTION_SAMPLES as f64
    }
}

/// How much straying from the target weighs where the closest any pose gets is `closest` (m):
/// [`IN_REACH_WEIGHT`] in reach, else 1.
fn reach_weight(closest: f64) -> f64 {
    match closest <= REACH_TOLERANCE_M {
        true => IN_REACH_WEIGHT,
        false => 1.0,
    }
}

/// The target's path ahead and the closest any pose gets to it, per sample.
struct Ahead<'a> {
    path: &'a [Point3<f64>],
    closests: &'a [f64],
}

impl Ahead<'_> {
    /// The target and the closest distance at `f` samples from now, between samples linearly
    /// (held at the last).
    fn at(&self, f: f64) -> (Point3<f64>, f64) {
        let last = self.path.len() - 1;
        let i = (f.max(0.0).floor() as usize).min(last);
        let j = (i + 1).min(last);
        let s = (f - i as f64).clamp(0.0, 1.0);
        (
            self.path[i] + (self.path[j] - self.path[i]) * s,
            self.closests[i] + (self.closests[j] - self.closests[i]) * s,
        )
    }
}
