//! Closed-loop Jacobian control: steer the end effector onto the target from what vision sees.
//!
//! Pure maths, no Bevy, no ground truth. Once per control period (a new frame pair's estimate) the
//! controller takes the vision estimate of the joint angles and of the target, and plans the
//! joint reference for the next period as a ramp:
//!
//! - **Latency.** Frames reach the controller some time after they were taken. The estimate at the
//!   frame's time is carried to now by adding what the controller itself commanded since then
//!   (`q_now = q_est(t_f) + r(now) - r(t_f)`); the target, as predicted to now and to the end of
//!   the period by perception's track of it ([`crate::estimate::track`]), comes as an input
//!   ([`TargetAhead`]).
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
//! - **Branch changes planned ahead.** Where the track foresees the target's motion (a periodic
//!   one) and no joint is to spare, the branch changes out of reach are planned over its path up
//!   to a minute ahead (or to the scenario's end), by dynamic programming over the closest poses
//!   (`branches`): a change costs how far the end effector strays while it swings, so the cheap
//!   ones are taken seconds early, and a joint may be held at its limit while the target draws
//!   away rather than flip the arm.
//! - **Redundancy.** With more free joints than the three position coordinates, the null space of
//!   the step pulls each joint towards the middle of its range, and, given where the cameras are,
//!   moves the arm out of their lines of sight to the target's outline ([`view`]), so that the
//!   arm does not hide the target it follows.

mod branches;
mod config;
mod null_space;
mod plan;
pub mod view;

pub use config::{ControllerConfig, MAX_CONTROL_RATE};
pub use plan::{ControlStep, JacobianController, TargetAhead};
pub use view::{ArmBodies, Viewpoints};

#[cfg(test)]
mod tests {
    use nalgebra::Point3;

    use super::*;
    use crate::estimate::track::TargetTrack;
    use crate::robot::{IkOptions, Kinematics, RobotDescription};

    /// What `track` predicts for a control period from `now`, as the Control stage hands it to
    /// `c`, for a run with no end.
    fn ahead(track: &TargetTrack, c: &JacobianController, now: f64, period: f64) -> TargetAhead {
        ahead_until(track, c, now, period, f64::INFINITY)
    }

    /// As [`ahead`], for a run that ends at `end`.
    fn ahead_until(
        track: &TargetTrack,
        c: &JacobianController,
        now: f64,
        period: f64,
        end: f64,
    ) -> TargetAhead {
        let target = TargetAhead::predicted(now, period, |t| track.predict(t));
        match track.foresees(now) {
            true => target.foreseen(now, c.path_due(now), end, |times| track.foresee(times)),
            false => target,
        }
    }
    use std::f64::consts::{FRAC_PI_2, PI};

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
        let mut track = TargetTrack::default();
        let mut t = 0.0;
        while t < seconds {
            t += period;
            let frame_time = t - latency;
            let q_seen = c.reference(frame_time);
            track.observe_position(frame_time, target(frame_time));
            let view = ahead_until(&track, &c, t, period, seconds);
            let step = c.plan(t, period, frame_time, &q_seen, view);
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
        // the assignment's path, in the frame of joint1 (world z = 0.5).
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
        let mut track = TargetTrack::default();
        let period = 1.0 / 30.0;
        for i in 1..=(seconds / period).round() as usize {
            let t = i as f64 * period;
            let seen = t - 2.0 * period;
            let q = c.reference(seen);
            track.observe_position(seen, goal);
            c.plan(t, period, seen, &q, ahead(&track, &c, t, period));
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
        // the assignment's target path, mostly out of reach (closer than 4.25 m to joint2): finite, in limits.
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
    fn out_of_reach_a_redundant_arm_waits_on_the_branch_with_room_to_follow() {
        // Joint1 near its limit, the target well out of reach (too close to joint2). With all four
        // joints free the mirrored pose (joint1 half a turn away, joints 3 and 4 negated) is as
        // close, and leaves joint1 room to follow the target round once it is back in reach: the
        // arm moves there. With joint2 frozen it holds the closest pose of its own branch: a swing
        // would take the end effector far from the target, and every swing counts against it.
        let start = [2.8, 0.0, 0.8, 0.8];
        // Halfway from joint2 to where the end effector starts: too close to reach.
        let joint2 = Point3::new(0.0, 0.0, 4.5);
        let far = Kinematics::new(&robot()).end_effector(&start);
        let goal = joint2 + 0.5 * (far - joint2);
        let target = move |_t: f64| goal;
        let (errors, c) = run_from(&start, &[], target, 10.0, 2.0 / 30.0);
        let q = c.reference(10.0);
        assert!(PI - q[0].abs() >= 0.59, "waits at joint1 {}", q[0]);
        let closest = 4.25 - (goal - joint2).norm();
        let last = *errors.last().expect("ran");
        assert!(
            (last - closest).abs() < 0.02,
            "held {last} m away, closest {closest} m"
        );
        assert!(moved_while_holding(&c) < 1e-3);

        let (errors, c) = run_from(&start, &["joint2"], target, 10.0, 2.0 / 30.0);
        let q = c.reference(10.0);
        assert!(q[0] > FRAC_PI_2, "stays on its branch, joint1 {}", q[0]);
        let best = closest_with_joint2_frozen(&target(0.0), &start);
        let last = *errors.last().expect("ran");
        assert!(last - best < 0.01, "held at {last} m, closest is {best} m");
        let moved = moved_while_holding(&c);
        assert!(moved < 1e-3, "moved {moved} rad while holding");
    }

    #[test]
    fn a_branch_the_limits_force_is_left_for_the_cheapest_swing() {
        // Joint1 at its limit, joint2 frozen, the target moving round past it: the arm cannot
        // follow on its branch and changes to another at the joints' own speed limit (half a turn
        // of joint1 takes 2.1 s at the controller's usual 1.5 rad/s), and is then as close as any
        // pose gets again.
        let robot = robot();
        let k = Kinematics::new(&robot);
        let reach = crate::robot::Reach::new(&k, &[false, true, false, false]);
        let start = [3.0, 0.0, -0.9, 1.2];
        let p0 = k.end_effector(&start);
        // Round joint1's axis at 0.15 rad/s, past the limit at pi.
        let target = move |t: f64| {
            let a = 0.15 * t;
            Point3::new(
                p0.x * a.cos() - p0.y * a.sin(),
                p0.x * a.sin() + p0.y * a.cos(),
                p0.z,
            )
        };
        let (errors, c) = run_from(&start, &["joint2"], target, 8.0, 2.0 / 30.0);
        let period = 1.0 / 30.0;
        let excess: Vec<f64> = errors
            .iter()
            .enumerate()
            .map(|(i, e)| e - reach.distance(&target((i + 1) as f64 * period)))
            .collect();
        // After the first half second (the start from rest), one swing, its frames contiguous.
        let beyond: Vec<usize> = (15..excess.len()).filter(|&i| excess[i] > 0.05).collect();
        let swing = beyond.len() as f64 * period;
        assert!(swing > 0.0 && swing < 1.5, "{swing} s beyond the closest");
        assert_eq!(
            beyond.last().unwrap() - beyond[0] + 1,
            beyond.len(),
            "{excess:?}"
        );
        assert!(
            excess[excess.len() - 30..].iter().all(|e| *e < 0.03),
            "{excess:?}"
        );
        assert!(
            c.reference(8.0)[0] < 2.9,
            "left the limit: {:?}",
            c.reference(8.0)
        );
    }

    #[test]
    fn no_target_yet_and_garbage_estimates_give_finite_commands() {
        let robot = robot();
        let mut c = JacobianController::new(
            &robot,
            ControllerConfig::new(&robot, vec![false; 4]),
            &[0.0; 4],
        );
        let mut track = TargetTrack::default();
        let step = c.plan(
            0.1,
            0.1,
            0.0,
            &[f64::NAN, 0.0, f64::INFINITY, 0.0],
            ahead(&track, &c, 0.1, 0.1),
        );
        assert!(step.reference.iter().all(|q| q.is_finite()));
        track.observe_position(0.2, Point3::new(f64::NAN, 0.0, 0.0));
        track.observe_position(0.2, Point3::new(1.0, 1.0, 6.0));
        let step = c.plan(0.3, 0.1, 0.2, &[0.0; 4], ahead(&track, &c, 0.3, 0.1));
        assert!(step.reference.iter().all(|q| q.is_finite()));
    }

    #[test]
    fn on_the_assignments_path_the_arm_is_on_the_target_or_as_close_as_it_can_be() {
        // Joint2 frozen, a perfect plant and view, the assignment's 120 s: in reach the end
        // effector is on the target; out of reach, it holds the closest pose but for the branch
        // changes that joint1's limits force, planned over the foreseen path (without the plan,
        // 0.169 m RMS beyond the closest; perfect foresight of any motion, 0.13 - 0.14 m).
        let robot = robot();
        let k = Kinematics::new(&robot);
        let reach = crate::robot::Reach::new(&k, &[false, true, false, false]);
        let period = 1.0 / 30.0;
        let (errors, _) = run(&["joint2"], spec_target, 120.0, 2.0 / 30.0);
        let (mut in_reach, mut excess) = (Vec::new(), Vec::new());
        for (i, e) in errors.iter().enumerate() {
            let t = (i + 1) as f64 * period;
            if t < 5.0 {
                continue;
            }
            let closest = reach.distance(&spec_target(t));
            if closest <= crate::robot::REACH_TOLERANCE_M {
                in_reach.push(*e);
            }
            excess.push((e - closest).max(0.0));
        }
        let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        assert!(in_reach.len() > 700, "{} frames in reach", in_reach.len());
        assert!(rms(&in_reach) < 0.002, "in reach {} m RMS", rms(&in_reach));
        assert!(rms(&excess) < 0.15, "excess {} m RMS", rms(&excess));
    }
}
