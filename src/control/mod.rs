//! Closed-loop Jacobian control: steer the end effector onto the target from what vision sees.
//!
//! Pure maths, no Bevy, no ground truth. Once per control period (a new frame pair's estimate) the
//! controller takes the vision estimate of the joint angles and of the target, and plans the
//! joint reference for the next period as a ramp:
//!
//! - **Latency.** Frames reach the controller some time after they were taken. The estimate at the
//!   frame's time is carried to now by adding what the controller itself commanded since then
//!   (`q_now = q_est(t_f) + r(now) - r(t_f)`), and the target is predicted to now by its track
//!   ([`track`]: every sighting weighted by the directions it measures, a periodic motion where
//!   the sightings show one, a local fit of the recent ones).
//! - **Step.** The goal is the target's predicted position at the end of the period. Damped least
//!   squares with the analytic Jacobian, iterated from the current pose (the Levenberg-Marquardt
//!   solver of [`crate::robot::Kinematics::solve_ik`], every step clamped into the joint limits),
//!   gives the nearest joint angles on the arm's current branch that reach it, or the closest pose
//!   the arm can reach from there: a target out of reach leaves the arm holding that pose. When the
//!   current branch is stuck against a limit, a search from spread starts may move the arm to
//!   another branch, only when that gets clearly closer (no hopping between branches).
//! - **Integral action.** The step is added to the reference, not to the estimate, and the arm's
//!   steady offset from the reference as the estimate sees it (the motors sag under gravity) is
//!   learnt and added to the reference, so a steady lag of the motors is corrected rather than
//!   kept.
//! - **Redundancy.** With more free joints than the three position coordinates, the null space of
//!   the step pulls each joint towards the middle of its range, and, given where the cameras are,
//!   moves the arm out of their lines of sight to the target's outline ([`view`]), so that the
//!   arm does not hide the target it follows.

use std::collections::VecDeque;

use nalgebra::{Matrix3, Point3, Vector3};

use crate::robot::{IkOptions, Kinematics, RobotDescription};
use crate::vision::sphere::SphereMeasurement;

pub mod track;
pub mod view;
use track::TargetTrack;
pub use view::{ArmBodies, Viewpoints};

/// Settings of the controller.
#[derive(Clone, Debug, PartialEq)]
pub struct ControllerConfig {
    /// Per joint: held at 0 (true) or moved by the controller.
    pub frozen: Vec<bool>,
    /// Fraction of the way from the current pose to the solution moved per control period, on top
    /// of the target's own motion (0 to 1): below 1, so that the motors' lag and the frames'
    /// latency do not make the loop ring.
    pub gain: f64,
    /// Fraction of the arm's lag behind its reference, as the estimate sees it, that is fed back
    /// (0 to 1): 1 corrects the lag at the full `gain`, which rang on a slow arm (all four joints
    /// free, reaching out, the motors at their torque limit); lower corrects steady offsets
    /// while the reference leads.
    pub estimate_gain: f64,
    /// Time constant (s) over which the arm's steady offset from its reference, as the estimate
    /// sees it (the motors sag under gravity, most with the arm reaching out), is learnt and
    /// added to the reference, so that the arm ends on the solution rather than below it
    /// (integral action); 0 turns it off.
    pub offset_time_s: f64,
    /// Damping `l` of the least-squares step (m): keeps steps finite at singular poses.
    pub damping: f64,
    /// Per control period, the largest move of a joint away from its limits through the null space,
    /// as a fraction of its half range (redundant chains only).
    pub null_space_gain: f64,
    /// The cameras watching the target, for a redundant arm to keep out of their lines of sight
    /// to it; `None`: no such pull.
    pub viewpoints: Option<Viewpoints>,
    /// Per joint, the speed the controller commands at most (rad/s): the joint's own limit, or
    /// [`MAX_CONTROL_RATE`] if lower, so that the cameras (30 frames/s) can follow the arm.
    pub velocity_limits: Vec<f64>,
}

impl ControllerConfig {
    /// The defaults for a robot, with the given joints frozen (one flag per joint, as
    /// [`crate::scenario::JointMotion::frozen`] gives them).
    pub fn new(robot: &RobotDescription, frozen: Vec<bool>) -> Self {
        Self {
            frozen,
            gain: 0.35,
            estimate_gain: 0.3,
            offset_time_s: 3.0,
            damping: 0.05,
            null_space_gain: 0.02,
            viewpoints: None,
            velocity_limits: robot
                .joints
                .iter()
                .map(|j| j.velocity.min(MAX_CONTROL_RATE))
                .collect(),
        }
    }
}

/// One ramp of the joint reference: from `from` at `start` to `to` at `start + period`.
#[derive(Clone, Debug, PartialEq)]
struct Ramp {
    start: f64,
    period: f64,
    from: Vec<f64>,
    to: Vec<f64>,
}

impl Ramp {
    fn at(&self, t: f64) -> Vec<f64> {
        let s = ((t - self.start) / self.period).clamp(0.0, 1.0);
        self.from
            .iter()
            .zip(&self.to)
            .map(|(a, b)| a + (b - a) * s)
            .collect()
    }

    fn rate(&self, t: f64) -> Vec<f64> {
        let moving = t >= self.start && t < self.start + self.period;
        self.from
            .iter()
            .zip(&self.to)
            .map(|(a, b)| if moving { (b - a) / self.period } else { 0.0 })
            .collect()
    }
}

/// What the controller planned in one period, for the record.
#[derive(Clone, Debug, PartialEq)]
pub struct ControlStep {
    /// Sim time of the plan (s).
    pub time: f64,
    /// The end effector's position now, as vision has it (m, robot frame).
    pub end_effector: Point3<f64>,
    /// Where the target is now, as vision has it (m), if it has been seen.
    pub target: Option<Point3<f64>>,
    /// The joint reference at the end of the period (rad).
    pub reference: Vec<f64>,
}

/// The Jacobian controller: plans the joint reference from the vision estimates.
#[derive(Clone, Debug)]
pub struct JacobianController {
    kinematics: Kinematics,
    /// The arm's solids, for what it hides from the cameras.
    bodies: ArmBodies,
    limits: Vec<(f64, f64)>,
    config: ControllerConfig,
    /// The recent ramps, newest last, to look the reference up at a frame's time.
    ramps: VecDeque<Ramp>,
    target: TargetTrack,
    /// The joint solution for the target, followed from period to period.
    solution: Option<Vec<f64>>,
    /// Whether that solution reaches the target (else it is the closest pose, held).
    reached: bool,
    /// Per joint, the arm's steady offset from its reference as the estimate sees it (rad),
    /// learnt over [`ControllerConfig::offset_time_s`].
    offset: Vec<f64>,
}

/// The learnt steady offset of a joint is at most this (rad): a sag, not a lost joint.
const MAX_OFFSET: f64 = 0.1;
/// The arm moves towards a better view of the target by at most this fraction of
/// [`ControllerConfig::null_space_gain`] per period: the self-motion still moves the real arm's
/// end effector while the motors lag behind it.
const VISIBILITY_STEP: f64 = 0.3;
/// Steps along the self-motion (rad) at which poses are tried for a better view of the target.
const VISIBILITY_PROBES: [f64; 3] = [0.05, 0.15, 0.3];
/// A pose must hide this much less of the target (see [`view::ArmBodies::occlusion`]) for the arm
/// to move towards it, and the arm moves only when it hides more than this.
const VISIBILITY_TIE: f64 = 0.02;
/// The steady offset is learnt only with the end effector (as seen) this near the target (m).
const OFFSET_NEAR_M: f64 = 0.1;

/// The damped task projection at one pose (see [`JacobianController::task_projection`]).
struct TaskProjector<'a> {
    /// The end effector's Jacobian, one column per joint.
    columns: Vec<Vector3<f64>>,
    /// `(J J^T + l^2 I)^-1` over the free joints; `None` if singular.
    inverse: Option<Matrix3<f64>>,
    /// Per joint: held out of the projection.
    frozen: &'a [bool],
}

impl TaskProjector<'_> {
    /// `J^T (J J^T + l^2 I)^-1 J dq`, 0 for the frozen joints, as computed, finite or not; `None`
    /// if `J J^T + l^2 I` is singular.
    fn project(&self, dq: &[f64]) -> Option<Vec<f64>> {
        let free = |i: usize| !self.frozen[i];
        let mut moved = Vector3::zeros();
        for i in (0..dq.len()).filter(|&i| free(i)) {
            moved += self.columns[i] * dq[i];
        }
        let y = self.inverse? * moved;
        Some(
            (0..dq.len())
                .map(|i| {
                    if free(i) {
                        self.columns[i].dot(&y)
                    } else {
                        0.0
                    }
                })
                .collect(),
        )
    }
}

/// The fastest the controller moves a joint (rad/s): several times what following SPEC's target
/// needs (about 0.2 rad/s), and slow enough that no joint turns more than 0.05 rad between frames.
pub const MAX_CONTROL_RATE: f64 = 1.5;

/// Ramps kept to look the reference up in the past (more than the frames' latency).
const RAMPS_KEPT: usize = 32;
/// A solution on another branch of the arm is taken only when it gets this much closer (m).
const BRANCH_SWITCH_M: f64 = 0.25;
/// Starts spread over the joint ranges tried for a target out of reach.
const SPREAD_STARTS: usize = 8;
/// A target at least this far (m) out of reach lets the arm move to the roomiest of the equally
/// close poses; nearer, the arm stays on its branch, the target being about to come back in reach.
const WAIT_M: f64 = 0.5;
/// Closest poses for a target out of reach within this distance (m) of each other count as
/// equally close.
const HOLD_TIE_M: f64 = 0.02;
/// Among equally close poses for a target out of reach, the arm moves to another only when its
/// [`JacobianController::limit_index`] is lower by this much: for the first joint alone, from
/// about 0.58 of its half range off the middle to the mirrored pose (about 0.42).
const HOLD_SWITCH_INDEX: f64 = 0.15;

impl JacobianController {
    /// A controller for this robot, starting with the reference at `start`.
    pub fn new(robot: &RobotDescription, config: ControllerConfig, start: &[f64]) -> Self {
        let kinematics = Kinematics::new(robot);
        let limits = kinematics.limits();
        let n = limits.len();
        let start: Vec<f64> = start
            .iter()
            .zip(&limits)
            .zip(&config.frozen)
            .map(|((&q, &(lo, hi)), &frozen)| if frozen { 0.0 } else { q }.clamp(lo, hi))
            .collect();
        let mut ramps = VecDeque::new();
        ramps.push_back(Ramp {
            start: f64::NEG_INFINITY,
            period: 1.0,
            from: start.clone(),
            to: start,
        });
        Self {
            bodies: ArmBodies::new(robot, &kinematics),
            kinematics,
            limits,
            config,
            ramps,
            target: TargetTrack::default(),
            solution: None,
            reached: false,
            offset: vec![0.0; n],
        }
    }

    /// The joint reference at time `t` (rad): what the motors should hold now.
    pub fn reference(&self, t: f64) -> Vec<f64> {
        self.ramp_at(t).at(t)
    }

    /// The joint reference's rate at time `t` (rad/s), fed forward to the motors.
    pub fn reference_rate(&self, t: f64) -> Vec<f64> {
        self.ramp_at(t).rate(t)
    }

    fn ramp_at(&self, t: f64) -> &Ramp {
        self.ramps
            .iter()
            .rev()
            .find(|r| r.start <= t)
            .unwrap_or_else(|| self.ramps.front().expect("never empty"))
    }

    /// Takes a target position seen whole in the frames of time `t` (every direction measured
    /// alike).
    pub fn observe_target(&mut self, t: f64, position: Point3<f64>) {
        self.observe_target_measurement(
            t,
            SphereMeasurement {
                centre: position,
                information: Matrix3::identity(),
            },
        );
    }

    /// Takes what vision measured of the target in the frames of time `t`: some directions may be
    /// measured much better than others (one camera alone hardly measures depth).
    pub fn observe_target_measurement(&mut self, t: f64, measurement: SphereMeasurement) {
        let finite = measurement.centre.coords.iter().all(|c| c.is_finite())
            && measurement.information.iter().all(|c| c.is_finite());
        if finite {
            self.target.observe(t, measurement);
        }
    }

    /// Where the target's track puts it at time `t`, once it has been seen.
    pub fn predicted_target(&self, t: f64) -> Option<Point3<f64>> {
        self.target.predict(t)
    }

    /// Plans the next `period` seconds from `now`, given the joint estimate `q_est` of the frames
    /// taken at `frame_time`.
    pub fn plan(&mut self, now: f64, period: f64, frame_time: f64, q_est: &[f64]) -> ControlStep {
        let n = self.limits.len();
        let r_now = self.reference(now);
        let r_frame = self.reference(frame_time);
        // The estimate carried from the frame's time to now by the reference's own motion.
        let q_now: Vec<f64> = (0..n)
            .map(|i| {
                let q = if q_est[i].is_finite() {
                    q_est[i]
                } else {
                    r_frame[i]
                };
                (q + r_now[i] - r_frame[i]).clamp(self.limits[i].0, self.limits[i].1)
            })
            .collect();
        let end_effector = self.kinematics.end_effector(&q_now);
        let target_now = self.target.predict(now);
        let dq = match (target_now, self.target.predict(now + period)) {
            (Some(here), Some(next)) => {
                // The solution is followed from period to period, not re-solved from the pose the
                // arm happens to be in, so that the branch it is on changes only by decision.
                let mut start = self.solution.clone().unwrap_or_else(|| q_now.clone());
                // With joints to spare, the solution also slides along the self-motion, away from
                // the limits, before it is refined for the target. Not while it holds the closest
                // pose to a target out of reach: there the pull away from a limit the pose needs
                // (joint4 fully bent) and the solve's return to it would shake the held arm.
                if self.redundant() && self.reached {
                    let pull = self.null_space_pull(&start, &here);
                    let inside = (0..n).all(|i| {
                        let (lo, hi) = self.limits[i];
                        (lo..=hi).contains(&(start[i] + pull[i]))
                    });
                    if inside {
                        start.iter_mut().zip(pull).for_each(|(q, p)| *q += p);
                    }
                }
                let solution_now = self.solve(&here, &start);
                self.reached = (self.kinematics.end_effector(&solution_now) - here).norm() <= 1e-3;
                let solution_next = self.solve(&next, &solution_now);
                let lag = self.lag(&q_now, &r_now);
                // Learnt only while the arm is on a target it reaches: on the way there, at
                // the speed limits, the lag is the motors' dynamic lag, not a steady offset.
                if self.reached && (end_effector - here).norm() <= OFFSET_NEAR_M {
                    self.learn_offset(&lag, period);
                }
                let dq = self.step(&lag, &r_now, &solution_now, &solution_next, period);
                self.solution = Some(solution_now);
                dq
            }
            _ => vec![0.0; n],
        };
        let to: Vec<f64> = (0..n)
            .map(|i| {
                if self.config.frozen[i] {
                    0.0
                } else {
                    (r_now[i] + dq[i]).clamp(self.limits[i].0, self.limits[i].1)
                }
            })
            .collect();
        self.ramps.push_back(Ramp {
            start: now,
            period,
            from: r_now,
            to: to.clone(),
        });
        while self.ramps.len() > RAMPS_KEPT {
            self.ramps.pop_front();
        }
        ControlStep {
            time: now,
            end_effector,
            target: target_now,
            reference: to,
        }
    }

    /// Joint angles that put the end effector on `goal`, nearest `q` on its branch; when that
    /// branch is stuck against a limit, a clearly closer pose on another branch.
    fn solve(&self, goal: &Point3<f64>, q: &[f64]) -> Vec<f64> {
        // Damped least squares iterated from the current pose (Levenberg-Marquardt within the
        // limits): the nearest solution on the arm's current branch, or the closest pose it can
        // reach from there.
        let local = self.local_ik();
        let best = self.kinematics.solve_ik(goal, q, &local);
        if best.converged {
            return best.q;
        }
        // Stuck on this branch (against a limit). Look nearby first: starts a little away from
        // the current solution, one joint at a time, keeping the one that reaches the goal with
        // the least joint motion; then anywhere. Move only for a clearly better pose, so that the
        // arm does not hop between branches of similar reach.
        let mut candidates = Vec::new();
        for i in (0..q.len()).filter(|&i| !self.config.frozen[i]) {
            for delta in [-0.6, 0.6, -1.2, 1.2] {
                let mut start = q.to_vec();
                start[i] += delta;
                candidates.push(self.kinematics.solve_ik(goal, &start, &local));
            }
        }
        let distance = |a: &[f64]| -> f64 { a.iter().zip(q).map(|(x, y)| (x - y).abs()).sum() };
        let near = candidates
            .into_iter()
            .filter(|c| c.converged)
            .min_by(|a, b| distance(&a.q).total_cmp(&distance(&b.q)));
        if let Some(near) = near {
            return if near.residual < best.residual - BRANCH_SWITCH_M {
                near.q
            } else {
                best.q
            };
        }
        // Out of reach from every nearby start: the closest poses from starts spread over the
        // ranges too. A clearly closer one is taken; else, among the poses as close as this
        // one (for an arm whose first joint turns a full circle, the same point is reached with
        // the first joint half a turn away and the others mirrored), the one farthest from the
        // limits, so that the arm waits for the target where it has the most room to follow it
        // once it comes back in reach, rather than against a limit that forces a swing then.
        let free: Vec<bool> = self.config.frozen.iter().map(|f| !f).collect();
        let mut start = q.to_vec();
        let mut spread = Vec::with_capacity(SPREAD_STARTS);
        for k in 1..=SPREAD_STARTS {
            self.kinematics.spread_start(k, q, &free, &mut start);
            spread.push(self.kinematics.solve_ik(goal, &start, &local));
        }
        let closest = spread
            .iter()
            .min_by(|a, b| a.residual.total_cmp(&b.residual))
            .expect("several starts");
        if closest.residual < best.residual - BRANCH_SWITCH_M {
            return closest.q.clone();
        }
        if best.residual < WAIT_M {
            // Just out of reach: it will be back in reach near here; stay on this branch.
            return best.q;
        }
        let roomiest = spread
            .iter()
            .filter(|c| c.residual <= best.residual + HOLD_TIE_M)
            .min_by(|a, b| self.limit_index(&a.q).total_cmp(&self.limit_index(&b.q)));
        match roomiest {
            Some(c) if self.limit_index(&c.q) < self.limit_index(&best.q) - HOLD_SWITCH_INDEX => {
                c.q.clone()
            }
            _ => best.q,
        }
    }

    /// The IK settings of the controller's solves: from the given pose, no restarts, the frozen
    /// joints held.
    fn local_ik(&self) -> IkOptions {
        IkOptions {
            tolerance: 1e-5,
            max_iterations: 30,
            restarts: 0,
            frozen: (0..self.limits.len())
                .filter(|&i| self.config.frozen[i])
                .collect(),
        }
    }

    /// Half the range of joint `i` (rad), at least 1e-6.
    fn half_range(&self, i: usize) -> f64 {
        let (lo, hi) = self.limits[i];
        (0.5 * (hi - lo)).max(1e-6)
    }

    /// How near the free joints are to their limits: the sum of ((q - mid) / half range)^2,
    /// 0 with every joint mid-range, 1 per joint at a limit.
    fn limit_index(&self, q: &[f64]) -> f64 {
        (0..q.len())
            .filter(|&i| !self.config.frozen[i])
            .map(|i| {
                let (lo, hi) = self.limits[i];
                ((q[i] - 0.5 * (lo + hi)) / self.half_range(i)).powi(2)
            })
            .sum()
    }

    /// How far the arm, as seen, is behind the reference `r_now` (rad): the motors' lag and
    /// any steady offset, which the estimate corrects. With joints to spare, only its part that
    /// moves the end effector: along the self-motion the arm has no task, and feeding back the
    /// estimate's noise there (the direction the images see least well) set the arm swinging.
    fn lag(&self, q_now: &[f64], r_now: &[f64]) -> Vec<f64> {
        let n = q_now.len();
        let lag: Vec<f64> = (0..n)
            .map(|i| match self.config.frozen[i] {
                true => 0.0,
                false => r_now[i] - q_now[i],
            })
            .collect();
        match self.redundant() {
            true => self.task_part(q_now, &lag),
            false => lag,
        }
    }

    /// Moves the learnt steady offset towards this period's `lag` (a first-order filter of time
    /// constant [`ControllerConfig::offset_time_s`]), within [`MAX_OFFSET`].
    fn learn_offset(&mut self, lag: &[f64], period: f64) {
        let tau = self.config.offset_time_s;
        if tau.is_nan() || tau <= 0.0 {
            return;
        }
        let rate = 1.0 - (-period.max(0.0) / tau).exp();
        for (offset, &l) in self.offset.iter_mut().zip(lag) {
            if l.is_finite() {
                *offset = (*offset + rate * (l - *offset)).clamp(-MAX_OFFSET, MAX_OFFSET);
            }
        }
    }

    /// Joint motion for one period: the change of the solution from the target now to the target
    /// at the period's end (feed-forward), plus a fraction of the way from the reference to the
    /// solution shifted by the learnt steady offset, and a part of the `lag` beyond that offset
    /// (feedback); within limits and speed limits.
    fn step(
        &self,
        lag: &[f64],
        r_now: &[f64],
        solution_now: &[f64],
        solution_next: &[f64],
        period: f64,
    ) -> Vec<f64> {
        let n = r_now.len();
        let gain = self.config.gain;
        let estimate_gain = self.config.estimate_gain;
        let error: Vec<f64> = (0..n)
            .map(|i| match self.config.frozen[i] {
                true => 0.0,
                false => {
                    let offset = self.offset[i];
                    solution_now[i] + offset - r_now[i] + estimate_gain * (lag[i] - offset)
                }
            })
            .collect();
        let mut dq: Vec<f64> = (0..n)
            .map(|i| {
                if self.config.frozen[i] {
                    0.0
                } else {
                    (solution_next[i] - solution_now[i]) + gain * error[i]
                }
            })
            .collect();
        // Limits on the reference, then the speed limits, scaling the whole step.
        for i in 0..n {
            let (lo, hi) = self.limits[i];
            dq[i] = (r_now[i] + dq[i]).clamp(lo, hi) - r_now[i];
        }
        let scale = (0..n)
            .map(|i| {
                let max = self.config.velocity_limits[i] * period;
                if dq[i].abs() > max && max > 0.0 {
                    max / dq[i].abs()
                } else {
                    1.0
                }
            })
            .fold(1.0, f64::min);
        dq.iter().map(|d| d * scale).collect()
    }

    /// The projection of a joint motion `dq` at `q` onto the motions that move the end effector
    /// (the row space of the damped Jacobian of the free joints): `J^T (J J^T + l^2 I)^-1 J dq`,
    /// 0 for the frozen joints and wherever it is not finite; `dq` itself if `J J^T + l^2 I` is
    /// singular.
    fn task_part(&self, q: &[f64], dq: &[f64]) -> Vec<f64> {
        match self.task_projection(q, dq) {
            Some(t) => t
                .into_iter()
                .map(|v| if v.is_finite() { v } else { 0.0 })
                .collect(),
            None => dq.to_vec(),
        }
    }

    /// `J^T (J J^T + l^2 I)^-1 J dq` over the free joints at `q` (0 for the frozen ones), as
    /// computed, finite or not; `None` if `J J^T + l^2 I` is singular.
    fn task_projection(&self, q: &[f64], dq: &[f64]) -> Option<Vec<f64>> {
        self.task_projector(q).project(dq)
    }

    /// The damped Jacobian of the free joints at `q`, inverted once for any number of
    /// [`TaskProjector::project`]s at that pose.
    fn task_projector(&self, q: &[f64]) -> TaskProjector<'_> {
        let mut columns = vec![Vector3::zeros(); q.len()];
        self.kinematics
            .point_and_jacobian(q, self.kinematics.end_effector_point(), &mut columns);
        let frozen = &self.config.frozen;
        let mut a: Matrix3<f64> = Matrix3::identity() * self.config.damping.powi(2);
        for (c, _) in columns.iter().zip(frozen).filter(|(_, f)| !**f) {
            a += c * c.transpose();
        }
        TaskProjector {
            inverse: a.try_inverse(),
            columns,
            frozen,
        }
    }

    /// Whether more joints are free than the three position coordinates, and the null space pulls.
    fn redundant(&self) -> bool {
        self.config.frozen.iter().filter(|f| !**f).count() > 3 && self.config.null_space_gain > 0.0
    }

    /// A joint motion that leaves the end effector where it is (to first order) and pulls each
    /// free joint towards the middle of its range, and the arm out of the cameras' lines of sight
    /// to a target at `target`: the null space of the damped Jacobian at `q`.
    fn null_space_pull(&self, q: &[f64], target: &Point3<f64>) -> Vec<f64> {
        let n = q.len();
        let projector = self.task_projector(q);
        // Keeping the target in view comes first; else away from the limits.
        let pull = self
            .visibility_pull(q, target, &projector)
            .unwrap_or_else(|| self.limit_pull(q));
        // What is left of the pull once its part that moves the end effector is taken away.
        let Some(task) = projector.project(&pull) else {
            return vec![0.0; n];
        };
        (0..n)
            .map(|i| {
                let v = pull[i] - task[i];
                if v.is_finite() { v } else { 0.0 }
            })
            .collect()
    }

    /// Down the gradient of sum(1 / (1 - u^2)), u = (q - mid) / half range: 1 at mid-range,
    /// without bound at a limit, so the joints nearest their limits pull hardest. The whole pull
    /// is scaled so that no joint moves by more than `null_space_gain` of its half range. Not yet
    /// projected into the null space.
    fn limit_pull(&self, q: &[f64]) -> Vec<f64> {
        let free: Vec<usize> = (0..q.len()).filter(|&i| !self.config.frozen[i]).collect();
        let mut pull = vec![0.0; q.len()];
        for &i in &free {
            let (lo, hi) = self.limits[i];
            let half = self.half_range(i);
            let u = ((q[i] - 0.5 * (lo + hi)) / half).clamp(-0.999, 0.999);
            // The gradient itself (d/dq, not d/du): projected, it is then a descent direction.
            pull[i] = -2.0 * u / (1.0 - u * u).powi(2) / half;
        }
        let largest = free
            .iter()
            .map(|&i| pull[i].abs() / self.half_range(i))
            .fold(0.0, f64::max);
        if largest > 0.0 {
            let scale = self.config.null_space_gain / largest.max(1.0);
            pull.iter_mut().for_each(|p| *p *= scale);
        }
        pull
    }

    /// A joint motion along the self-motion that uncovers the target's outline in the cameras
    /// (see [`view`]), or `None`. Poses a little and well away along the self-motion, either way,
    /// are tried (each solved again for the target); if one hides clearly less of the target than
    /// `q`, the arm moves towards it, by at most `null_space_gain` of a joint's half range per
    /// period. A look around rather than a gradient: how much a link hides of the outline changes
    /// in steps as the outline's points pass behind it. `projector` is the task projection at `q`.
    fn visibility_pull(
        &self,
        q: &[f64],
        target: &Point3<f64>,
        projector: &TaskProjector,
    ) -> Option<Vec<f64>> {
        let n = q.len();
        let view = self.config.viewpoints.as_ref()?;
        let cost = |q: &[f64]| self.bodies.occlusion(&self.kinematics, q, target, view);
        let here = cost(q);
        if here.is_nan() || here <= VISIBILITY_TIE {
            return None;
        }
        // A unit self-motion: the largest of the coordinate axes' parts outside the task (the
        // others are mostly what the damping leaves of the task).
        let along = (0..n)
            .filter(|&i| !self.config.frozen[i])
            .filter_map(|i| {
                let mut e = vec![0.0; n];
                e[i] = 1.0;
                let task = projector.project(&e)?;
                let v: Vec<f64> = e.iter().zip(&task).map(|(a, b)| a - b).collect();
                let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
                norm.is_finite().then_some((v, norm))
            })
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .filter(|(_, norm)| *norm > 1e-6)
            .map(|(v, norm)| v.into_iter().map(|x| x / norm).collect::<Vec<f64>>())?;
        let local = self.local_ik();
        let best = VISIBILITY_PROBES
            .iter()
            .flat_map(|&s| [s, -s])
            .filter_map(|s| {
                let start: Vec<f64> = q.iter().zip(&along).map(|(q, a)| q + s * a).collect();
                let solved = self.kinematics.solve_ik(target, &start, &local);
                solved.converged.then(|| (s, cost(&solved.q)))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))?;
        if best.1 > here - VISIBILITY_TIE {
            return None;
        }
        // Towards it, at most the null-space step of the joint that moves most for its range.
        let largest = (0..n)
            .map(|i| along[i].abs() / self.half_range(i))
            .fold(0.0, f64::max);
        let step = best
            .0
            .abs()
            .min(VISIBILITY_STEP * self.config.null_space_gain / largest.max(1e-9));
        let pull: Vec<f64> = along.iter().map(|a| a * step * best.0.signum()).collect();
        pull.iter().all(|p| p.is_finite()).then_some(pull)
    }
}

/// Whether an end-effector position (robot frame) can be reached with the frozen joints held at
/// 0: an IK solve from several starts gets within 1 mm. For reports, which judge tracking on the
/// reachable part of a target's path.
pub fn is_reachable(kinematics: &Kinematics, target: &Point3<f64>, frozen: &[bool]) -> bool {
    let options = IkOptions {
        tolerance: 1e-4,
        frozen: (0..frozen.len()).filter(|&i| frozen[i]).collect(),
        ..IkOptions::default()
    };
    let start = vec![0.1; kinematics.joint_count()];
    let start: Vec<f64> = start
        .iter()
        .zip(frozen)
        .map(|(&q, &f)| if f { 0.0 } else { q })
        .collect();
    kinematics.solve_ik(target, &start, &options).residual <= 1e-3
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn robot() -> RobotDescription {
        RobotDescription::default_robot()
    }

    /// Runs the controller against a perfect, instant plant (the joints are at the reference)
    /// and a perfect view of a target, for `seconds`; returns the end-effector errors (m).
    fn run(
        frozen: &[&str],
        target: impl Fn(f64) -> Point3<f64>,
        seconds: f64,
        latency: f64,
    ) -> (Vec<f64>, JacobianController) {
        run_from(&[0.0; 4], frozen, target, seconds, latency)
    }

    /// As [`run`], from the pose `start`.
    fn run_from(
        start: &[f64],
        frozen: &[&str],
        target: impl Fn(f64) -> Point3<f64>,
        seconds: f64,
        latency: f64,
    ) -> (Vec<f64>, JacobianController) {
        let robot = robot();
        let flags = robot
            .joints
            .iter()
            .map(|j| frozen.contains(&j.name.as_str()))
            .collect();
        let mut c = JacobianController::new(&robot, ControllerConfig::new(&robot, flags), start);
        let k = Kinematics::new(&robot);
        let period = 1.0 / 30.0;
        let mut errors = Vec::new();
        let mut t = 0.0;
        while t < seconds {
            t += period;
            let frame_time = t - latency;
            let q_seen = c.reference(frame_time);
            c.observe_target(frame_time, target(frame_time));
            let step = c.plan(t, period, frame_time, &q_seen);
            assert!(step.reference.iter().all(|q| q.is_finite()));
            for (q, (lo, hi)) in step.reference.iter().zip(k.limits()) {
                assert!(*q >= lo - 1e-12 && *q <= hi + 1e-12);
            }
            errors.push((k.end_effector(&c.reference(t)) - target(t)).norm());
        }
        (errors, c)
    }

    /// The largest joint motion of the reference between 7 s and 10 s (rad).
    fn moved_while_holding(c: &JacobianController) -> f64 {
        c.reference(7.0)
            .iter()
            .zip(&c.reference(10.0))
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    }

    /// The closest the end effector gets to `target` with joint2 frozen (m), by IK from `start`.
    fn closest_with_joint2_frozen(target: &Point3<f64>, start: &[f64]) -> f64 {
        Kinematics::new(&robot())
            .solve_ik(
                target,
                start,
                &IkOptions {
                    frozen: vec![1],
                    ..IkOptions::default()
                },
            )
            .residual
    }

    fn spec_target(t: f64) -> Point3<f64> {
        use std::f64::consts::PI;
        // SPEC's path, in the frame of joint1 (world z = 0.5).
        Point3::new(
            3.0 * (PI * t / 20.0).cos(),
            4.0 * (PI * t / 14.0).sin() + 0.5,
            (PI * t / 18.0).sin() + 4.5 + 0.5,
        )
    }

    #[test]
    fn follows_a_reachable_target_from_the_singular_home_pose() {
        // A smooth path the arm can follow with joint2 frozen, well inside the joint limits.
        let k = Kinematics::new(&robot());
        let target = |t: f64| {
            k.end_effector(&[
                0.5 + 0.6 * (0.3 * t).sin(),
                0.0,
                0.4 + 0.3 * (0.25 * t).cos(),
                0.6 + 0.3 * (0.2 * t).sin(),
            ])
        };
        let (errors, _) = run(&["joint2"], target, 20.0, 2.0 / 30.0);
        let late = &errors[errors.len() / 2..];
        let worst = late.iter().cloned().fold(0.0, f64::max);
        assert!(worst < 0.01, "worst late error {worst} m");
    }

    /// Holds a fixed target with all four joints free, from `q0`, for `seconds`, against a perfect
    /// plant; returns the controller.
    fn hold_with_all_four(
        q0: &[f64],
        goal: Point3<f64>,
        viewpoints: Option<Viewpoints>,
        seconds: f64,
    ) -> JacobianController {
        let robot = robot();
        let mut config = ControllerConfig::new(&robot, vec![false; 4]);
        config.viewpoints = viewpoints;
        let mut c = JacobianController::new(&robot, config, q0);
        let period = 1.0 / 30.0;
        for i in 1..=(seconds / period).round() as usize {
            let t = i as f64 * period;
            let seen = t - 2.0 * period;
            let q = c.reference(seen);
            c.observe_target(seen, goal);
            c.plan(t, period, seen, &q);
        }
        c
    }

    #[test]
    fn all_four_joints_keep_the_arm_out_of_the_cameras_view_of_the_target() {
        // A pose (seen in ik-follow-all4) where link1 hides much of the target from camera2:
        // without the cameras' places the pull towards mid-range takes the arm to where camera2
        // sees under an eighth of the target's outline; with them the arm keeps at least the view
        // it has, the end effector staying on the target.
        let robot = robot();
        let k = Kinematics::new(&robot);
        let goal = Point3::new(0.93, 4.4, 5.98);
        let q0 = k
            .solve_ik(&goal, &[-1.03, -0.29, -0.92, -1.32], &IkOptions::default())
            .q;
        let view = Viewpoints {
            cameras: vec![Point3::new(18.0, 0.0, 6.0), Point3::new(0.0, -18.0, 6.0)],
            target_radius: 0.25,
        };
        let bodies = ArmBodies::new(&robot, &k);
        let seen = |q: &[f64]| bodies.outline_in_view(&k, q, &goal, &view);
        let with = hold_with_all_four(&q0, goal, Some(view.clone()), 5.0);
        let without = hold_with_all_four(&q0, goal, None, 5.0);
        let (q_with, q_without) = (with.reference(5.0), without.reference(5.0));
        let least = |q: &[f64]| seen(q).into_iter().fold(f64::INFINITY, f64::min);
        assert!(least(&q0) < 0.2, "{:?}", seen(&q0));
        assert!((k.end_effector(&q_with) - goal).norm() < 1e-3);
        assert!(least(&q_with) >= least(&q0), "{:?}", seen(&q_with));
        assert!(least(&q_without) < 0.125, "{:?}", seen(&q_without));
    }

    #[test]
    fn all_four_joints_use_the_null_space_to_move_towards_mid_range() {
        // Start at a pose that reaches a fixed target with joints near their limits: the null space
        // must move them away while the end effector stays on the target.
        let robot = robot();
        let k = Kinematics::new(&robot);
        let q0 = [2.8, 1.3, -1.3, 0.5];
        let goal = k.end_effector(&q0);
        let q = hold_with_all_four(&q0, goal, None, 20.0).reference(20.0);
        let error = (k.end_effector(&q) - goal).norm();
        assert!(error < 1e-3, "end effector {error} m off the target");
        // The joint-limit index the pull descends: 1 per joint at mid-range, growing without bound
        // at a limit. This arm's self-motion (a turn about the line from joint2 to the end
        // effector) can lower it only a little here (to its minimum along that motion, 12.07).
        let index = |q: &[f64]| -> f64 {
            q.iter()
                .zip(k.limits())
                .map(|(q, (lo, hi))| {
                    let u = (q - 0.5 * (lo + hi)) / (0.5 * (hi - lo));
                    1.0 / (1.0 - u * u)
                })
                .sum()
        };
        assert!(
            index(&q) < index(&q0) - 0.2,
            "joint-limit index {} from {}: {q:?}",
            index(&q),
            index(&q0)
        );
        // SPEC's target path, mostly out of reach (closer than 4.25 m to joint2): finite, in limits.
        let (errors, _) = run(&[], spec_target, 30.0, 2.0 / 30.0);
        assert!(errors.iter().all(|e| e.is_finite()));
    }

    #[test]
    fn an_unreachable_target_is_held_at_the_closest_pose_without_jitter() {
        // Below joint1's frame: out of reach with joint2 frozen (z >= 4 above joint1).
        let target = |_t: f64| Point3::new(3.0, 1.0, 3.0);
        let (errors, c) = run(&["joint2"], target, 10.0, 2.0 / 30.0);
        let best = closest_with_joint2_frozen(&target(0.0), &[0.3, 0.0, 0.3, 0.3]);
        let last = *errors.last().expect("ran");
        assert!(last - best < 0.01, "held at {last} m, closest is {best} m");
        // Over the last 3 s the reference stays still.
        let moved = moved_while_holding(&c);
        assert!(moved < 1e-3, "moved {moved} rad while holding");
        assert_eq!(c.reference(10.0)[1], 0.0, "joint2 stays frozen");
    }

    #[test]
    fn with_all_four_joints_an_unreachable_target_is_held_still() {
        // Too close to joint2 (the arm cannot fold shorter than 4.25 m): with a joint to spare,
        // the closest pose is one of many, and the held arm must still not move.
        let target = |_t: f64| Point3::new(1.0, 1.0, 5.5);
        let (errors, c) = run(&[], target, 10.0, 2.0 / 30.0);
        let moved = moved_while_holding(&c);
        assert!(moved < 1e-3, "moved {moved} rad while holding");
        let last = *errors.last().expect("ran");
        // The closest the arm gets: 4.25 m from joint2 (at z = 4.5), the target 2.06 m from it.
        let closest = 4.25 - (target(0.0) - Point3::new(0.0, 0.0, 4.5)).norm();
        assert!(
            (last - closest).abs() < 0.02,
            "held {last} m away, closest {closest} m"
        );
    }

    #[test]
    fn out_of_reach_the_arm_waits_on_the_branch_with_room_to_follow() {
        // Joint1 near its limit, the target out of reach (too close to joint2): the mirrored
        // pose (joint1 half a turn away, joints 3 and 4 negated) is as close, and leaves joint1
        // room to follow the target round once it is back in reach.
        let start = [2.8, 0.0, 0.8, 0.8];
        // Halfway from joint2 to where the end effector starts: too close to reach.
        let joint2 = Point3::new(0.0, 0.0, 4.5);
        let far = Kinematics::new(&robot()).end_effector(&start);
        let goal = joint2 + 0.5 * (far - joint2);
        let target = move |_t: f64| goal;
        let (errors, c) = run_from(&start, &["joint2"], target, 10.0, 2.0 / 30.0);
        let q = c.reference(10.0);
        assert!(q[0].abs() < FRAC_PI_2 + 0.3, "waits at joint1 {}", q[0]);
        let best = closest_with_joint2_frozen(&target(0.0), &start);
        let last = *errors.last().expect("ran");
        assert!(last - best < 0.01, "held at {last} m, closest is {best} m");
        let moved = moved_while_holding(&c);
        assert!(moved < 1e-3, "moved {moved} rad while holding");
    }

    #[test]
    fn no_target_yet_and_garbage_estimates_give_finite_commands() {
        let robot = robot();
        let mut c = JacobianController::new(
            &robot,
            ControllerConfig::new(&robot, vec![false; 4]),
            &[0.0; 4],
        );
        let step = c.plan(0.1, 0.1, 0.0, &[f64::NAN, 0.0, f64::INFINITY, 0.0]);
        assert!(step.reference.iter().all(|q| q.is_finite()));
        c.observe_target(0.2, Point3::new(f64::NAN, 0.0, 0.0));
        c.observe_target(0.2, Point3::new(1.0, 1.0, 6.0));
        let step = c.plan(0.3, 0.1, 0.2, &[0.0; 4]);
        assert!(step.reference.iter().all(|q| q.is_finite()));
    }
}
