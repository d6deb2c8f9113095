//! Planning one control period: the estimate carried to now, the goal solved for by damped least
//! squares, the step ramped into the joint reference.

use std::collections::VecDeque;
use std::f64::consts::{FRAC_PI_2, TAU};

use nalgebra::Point3;

use super::branches::{self, BranchDecision, BranchPlanner};
use super::config::ControllerConfig;
use super::null_space::SelfMotion;
use super::view::ArmBodies;
use crate::robot::{Kinematics, Reach, RobotDescription};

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

/// Where the target's track puts the target at the start and at the end of a control period
/// (none before it has been seen), and whether and where it foresees the target's path: the
/// controller's view of the target.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TargetAhead {
    /// At the start of the period (now).
    pub now: Option<Point3<f64>>,
    /// At its end.
    pub next: Option<Point3<f64>>,
    /// Whether the track foresees the target's motion (a periodic one): the branch plan then
    /// decides the arm's branch changes.
    pub foreseen: bool,
    /// Where the track puts the target every 0.2 s from now on for a minute (or to the run's
    /// end), when a branch plan is due ([`JacobianController::path_due`]); else empty.
    pub path: Vec<Point3<f64>>,
}

impl TargetAhead {
    /// The view of a period of `period` s from `now`, from a prediction of the target at any time.
    pub fn predicted(now: f64, period: f64, predict: impl Fn(f64) -> Option<Point3<f64>>) -> Self {
        Self {
            now: predict(now),
            next: predict(now + period),
            foreseen: false,
            path: Vec::new(),
        }
    }

    /// This view for a track that foresees the target's motion, with the path ahead from `now`
    /// filled in by `foresee` (where the target will be at each of the times it is handed) if
    /// `due`: a minute ahead, or up to `end` (the run's end: nothing after it counts) if that
    /// comes sooner and is at least a sample ahead; closer to the end, or past it, a minute.
    pub fn foreseen(
        mut self,
        now: f64,
        due: bool,
        end: f64,
        foresee: impl FnOnce(&[f64]) -> Vec<Point3<f64>>,
    ) -> Self {
        self.foreseen = true;
        if due {
            let until = match end - now >= branches::STEP_S {
                true => (end - now).min(branches::HORIZON_S),
                false => branches::HORIZON_S,
            };
            let samples = (until / branches::STEP_S + 1e-9).floor() as usize;
            let times: Vec<f64> = (0..=samples)
                .map(|k| now + k as f64 * branches::STEP_S)
                .collect();
            self.path = foresee(&times);
        }
        self
    }
}

/// The Jacobian controller: plans the joint reference from the vision estimates.
#[derive(Clone, Debug)]
pub struct JacobianController {
    kinematics: Kinematics,
    /// The arm's solids, for what it hides from the cameras.
    bodies: ArmBodies,
    limits: Vec<(f64, f64)>,
    config: ControllerConfig,
    /// The closest poses from starts all over the joint ranges, with the frozen joints held.
    reach: Reach,
    /// The recent ramps, newest last, to look the reference up at a frame's time.
    ramps: VecDeque<Ramp>,
    /// The joint solution for the target, followed from period to period.
    solution: Option<Vec<f64>>,
    /// Whether that solution reaches the target (else it is the closest pose, held).
    reached: bool,
    /// Whether the arm is on its way to a solution on another branch (at the swing speeds).
    swinging: bool,
    /// Per joint, the arm's steady offset from its reference as the estimate sees it (rad),
    /// learnt over [`ControllerConfig::offset_time_s`].
    offset: Vec<f64>,
    /// The branch plan over the target's foreseen path, and when it was made; `None` where none
    /// is made (the rule of [`JacobianController::solve`] decides there).
    decision: Option<(f64, BranchDecision)>,
}

/// The learnt steady offset of a joint is at most this (rad): a sag, not a lost joint.
const MAX_OFFSET: f64 = 0.1;
/// The steady offset is learnt only with the end effector (as seen) this near the target (m).
const OFFSET_NEAR_M: f64 = 0.1;
/// Ramps kept to look the reference up in the past (more than the frames' latency).
const RAMPS_KEPT: usize = 32;
/// A pose on another branch of the arm is taken only when it gets this much closer (m).
const BRANCH_SWITCH_M: f64 = 0.02;
/// A pose the joints reach within this long (s) is on the same branch.
const SAME_BRANCH_S: f64 = 0.02;
/// Points along a branch change at which the end effector's distance to the goal is weighed.
const SWING_SAMPLES: usize = 12;
/// A target at least this far (m) out of reach lets the arm move to the roomiest of the equally
/// close poses; nearer, the arm stays on its branch, the target being about to come back in reach.
const WAIT_M: f64 = 0.5;
/// A joint that turns all the way round this near (rad) a limit, with the target well out of
/// reach, lets the arm move to an equally close pose with room (see [`JacobianController::room`]).
const WAIT_ROOM_RAD: f64 = 0.6;
/// A branch change is over once every joint of the reference is this near the solution (rad).
const SWING_DONE_RAD: f64 = 0.05;
/// The branch plan is made again this often (s).
const REPLAN_S: f64 = 1.0;
/// Poses within this distance (m) of the closest count as equally close.
const HOLD_TIE_M: f64 = 0.02;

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
            reach: Reach::new(&kinematics, &config.frozen),
            kinematics,
            limits,
            config,
            ramps,
            solution: None,
            reached: false,
            swinging: false,
            offset: vec![0.0; n],
            decision: None,
        }
    }

    /// Whether a branch plan is due at `now`, for a view of the target with its path ahead: an
    /// arm with no joint to spare, out of reach, not changing branch, and a second after the last
    /// plan (or with none).
    pub fn path_due(&self, now: f64) -> bool {
        !self.self_motion().redundant()
            && !self.reached
            && !self.swinging
            && self
                .decision
                .as_ref()
                .is_none_or(|(at, _)| now - at >= REPLAN_S - 1e-9)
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

    /// Plans the next `period` seconds from `now`, given the joint estimate `q_est` of the frames
    /// taken at `frame_time`.
    pub fn plan(
        &mut self,
        now: f64,
        period: f64,
        frame_time: f64,
        q_est: &[f64],
        target: TargetAhead,
    ) -> ControlStep {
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
        let target_now = target.now;
        let dq = match (target_now, target.next) {
            (Some(here), Some(next)) => {
                // The solution is followed from period to period, not re-solved from the pose the
                // arm happens to be in, so that the branch it is on changes only by decision.
                let mut start = self.solution.clone().unwrap_or_else(|| q_now.clone());
                // With joints to spare, the solution also slides along the self-motion, away from
                // the limits, before it is refined for the target. Not while it holds the closest
                // pose to a target out of reach: there the pull away from a limit the pose needs
                // (joint4 fully bent) and the solve's return to it would shake the held arm.
                if self.self_motion().redundant() && self.reached {
                    let pull = self.self_motion().null_space_pull(&start, &here);
                    let inside = (0..n).all(|i| {
                        let (lo, hi) = self.limits[i];
                        (lo..=hi).contains(&(start[i] + pull[i]))
                    });
                    if inside {
                        start.iter_mut().zip(pull).for_each(|(q, p)| *q += p);
                    }
                }
                // A redundant arm waits out of reach where it has room instead (see `solve`).
                let planning = target.foreseen && !self.self_motion().redundant();
                let view = (planning, target.path.as_slice());
                let (solution_now, switched) = match self.planned(now, &here, &start, view) {
                    Some(planned) => planned,
                    None => self.solve(&here, &start),
                };
                // A branch change goes at the swing speeds until the reference gets there.
                let left = (0..n)
                    .map(|i| (solution_now[i] - r_now[i]).abs())
                    .fold(0.0, f64::max);
                self.swinging = switched || self.swinging && left > SWING_DONE_RAD;
                self.reached = (self.kinematics.end_effector(&solution_now) - here).norm() <= 1e-3;
                // On the target, no plan made out of reach holds any more.
                if self.reached {
                    self.decision = None;
                }
                // Where the path is foreseen, the branch plan alone changes branch.
                let (solution_next, _) = match planning {
                    true => self.local(&next, &solution_now),
                    false => self.solve(&next, &solution_now),
                };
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

    /// Out of reach on the arm's branch, with the target's path foreseen (`foreseen`, for an arm
    /// with no joint to spare): the pose the branch plan puts the arm in for `goal` (from `q`),
    /// and whether it is on another branch (`None` where the path is not foreseen). The plan is
    /// made whenever the path comes with the view (see [`JacobianController::path_due`]).
    fn planned(
        &mut self,
        now: f64,
        goal: &Point3<f64>,
        q: &[f64],
        (foreseen, path): (bool, &[Point3<f64>]),
    ) -> Option<(Vec<f64>, bool)> {
        if !foreseen {
            self.decision = None;
            return None;
        }
        let (local, reached) = self.local(goal, q);
        // In reach on its branch: what `solve` gives too, without solving again.
        if reached {
            self.decision = None;
            return Some((local, false));
        }
        // A change is seen through before the next plan.
        if self.swinging {
            return Some((local, false));
        }
        if !path.is_empty() {
            let planner = BranchPlanner {
                kinematics: &self.kinematics,
                reach: &self.reach,
                local: self.config.local_ik(),
                speeds: &self.config.swing_velocity_limits,
                follow_speeds: &self.config.velocity_limits,
            };
            self.decision = planner
                .decide(&self.reference(now), q, path)
                .map(|d| (now, d));
        }
        match self.decision.as_ref() {
            Some((at, BranchDecision::Change { after_s, pose })) if now >= at + after_s - 1e-9 => {
                let (q, _) = self.local(goal, pose);
                self.decision = None;
                Some((q, true))
            }
            _ => Some((local, false)),
        }
    }

    /// The local solve for `goal` from `q`: the nearest pose on its branch that reaches it, or
    /// the closest from there; and whether it reaches it.
    fn local(&self, goal: &Point3<f64>, q: &[f64]) -> (Vec<f64>, bool) {
        let local = self.kinematics.solve_ik(goal, q, &self.config.local_ik());
        (local.q, local.converged)
    }

    /// Joint angles that put the end effector on `goal`, nearest `q` on its branch, or the closest
    /// pose to it from there, and whether they are on another branch. When another branch gets
    /// clearly closer (the goal is in reach only there, or out of reach this branch is stuck
    /// against a limit), the arm changes to the closest pose found from starts all over the joint
    /// ranges ([`Reach`]) whose swing costs least: its time by how far the end effector strays on
    /// the way.
    fn solve(&self, goal: &Point3<f64>, q: &[f64]) -> (Vec<f64>, bool) {
        // Damped least squares iterated from the current pose (Levenberg-Marquardt within the
        // limits): the nearest solution on the arm's current branch, or the closest pose it can
        // reach from there.
        let local = self.kinematics.solve_ik(goal, q, &self.config.local_ik());
        if local.converged {
            return (local.q, false);
        }
        let candidates = self.reach.solutions(goal, None);
        let closest = candidates
            .iter()
            .map(|c| c.residual)
            .fold(f64::INFINITY, f64::min);
        if local.residual <= closest + BRANCH_SWITCH_M {
            // As close as any. A target well out of reach lets the arm, when a joint that turns
            // all the way round is near its limit, move to an equally close pose with that joint
            // far from it (half a turn away, the others mirrored), to wait where it can follow the
            // target once it is back in reach rather than swing then.
            if closest < WAIT_M
                || !self.self_motion().redundant()
                || self.room(&local.q) >= WAIT_ROOM_RAD
            {
                return (local.q, false);
            }
            let roomy = candidates
                .iter()
                .filter(|c| c.residual <= closest + HOLD_TIE_M && self.room(&c.q) >= FRAC_PI_2)
                .min_by(|a, b| {
                    self.swing_cost(q, &a.q, goal, closest)
                        .total_cmp(&self.swing_cost(q, &b.q, goal, closest))
                });
            return match roomy {
                Some(c) => (c.q.clone(), true),
                None => (local.q, false),
            };
        }
        candidates
            .into_iter()
            .filter(|c| c.residual <= closest + HOLD_TIE_M)
            .map(|c| (self.swing_cost(q, &c.q, goal, closest), c))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map_or((local.q, false), |(_, c)| {
                let other = self.travel(q, &c.q) > SAME_BRANCH_S;
                (c.q, other)
            })
    }

    /// How long (s) the joints take from `q` to `c` at the swing speeds.
    fn travel(&self, q: &[f64], c: &[f64]) -> f64 {
        (0..q.len())
            .map(|i| (c[i] - q[i]).abs() / self.config.swing_velocity_limits[i].max(1e-9))
            .fold(0.0, f64::max)
    }

    /// The cost (s m) of a swing from `q` to `c` along a straight line in joint space at the swing
    /// speeds: its time by how far beyond `closest` the end effector strays from `goal` on average.
    fn swing_cost(&self, q: &[f64], c: &[f64], goal: &Point3<f64>, closest: f64) -> f64 {
        let stray: f64 = (1..=SWING_SAMPLES)
            .map(|k| {
                let s = k as f64 / SWING_SAMPLES as f64;
                let p: Vec<f64> = q.iter().zip(c).map(|(a, b)| a + (b - a) * s).collect();
                (self.kinematics.end_effector(&p) - goal).norm() - closest
            })
            .sum();
        self.travel(q, c) * stray / SWING_SAMPLES as f64
    }

    /// The least room (rad) a free joint that turns all the way round has to either limit at `q`;
    /// infinite without such a joint.
    fn room(&self, q: &[f64]) -> f64 {
        (0..q.len())
            .filter(|&i| !self.config.frozen[i])
            .filter(|&i| self.limits[i].1 - self.limits[i].0 >= TAU - 1e-6)
            .map(|i| (q[i] - self.limits[i].0).min(self.limits[i].1 - q[i]))
            .fold(f64::INFINITY, f64::min)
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
        match self.self_motion().redundant() {
            true => self.self_motion().task_part(q_now, &lag),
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
                let limit = match self.swinging {
                    true => self.config.swing_velocity_limits[i],
                    false => self.config.velocity_limits[i],
                };
                let max = limit * period;
                if dq[i].abs() > max && max > 0.0 {
                    max / dq[i].abs()
                } else {
                    1.0
                }
            })
            .fold(1.0, f64::min);
        dq.iter().map(|d| d * scale).collect()
    }

    /// The arm's self-motion at this controller's settings.
    fn self_motion(&self) -> SelfMotion<'_> {
        SelfMotion {
            kinematics: &self.kinematics,
            bodies: &self.bodies,
            limits: &self.limits,
            config: &self.config,
        }
    }
}
