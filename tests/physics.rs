//! Headless ECS tests: MinimalPlugins, the arm, physics and the drive, stepped by hand in sim time.

use armsight::headless::{run_steps, simulation_app};
use armsight::robot::{Kinematics, RobotDescription};
use armsight::scenario::Scenario;
use armsight::sim::arm::{JointCommand, JointState, Marker, RobotJoint};
use armsight::sim::frame::bevy_to_robot_point;
use bevy::prelude::*;

/// Tracking bound after the first second of settling, physics vs the commanded sinusoid.
const RMS_BOUND_RAD: f64 = 0.02;
/// Geometry bound: marker entities vs forward kinematics of the true angles.
const MARKER_BOUND_M: f64 = 1e-3;

struct Stats {
    rms: Vec<f64>,
    max: Vec<f64>,
    worst_marker_m: f64,
    outside_limits: usize,
}

fn joint_rows(app: &mut App) -> Vec<(usize, JointCommand, JointState)> {
    let mut q = app
        .world_mut()
        .query::<(&RobotJoint, &JointCommand, &JointState)>();
    let mut rows: Vec<_> = q
        .iter(app.world())
        .map(|(j, c, s)| (j.index, *c, *s))
        .collect();
    rows.sort_by_key(|r| r.0);
    rows
}

fn simulate(name: &str, seconds: f64) -> Stats {
    let robot = RobotDescription::default_robot();
    let scenario = Scenario::resolve(name, &robot).unwrap();
    simulate_scenario(&robot, scenario, seconds, 1.0)
}

/// Runs `scenario` for `seconds`; the tracking figures count after `settle_s`.
fn simulate_scenario(
    robot: &RobotDescription,
    scenario: Scenario,
    seconds: f64,
    settle_s: f64,
) -> Stats {
    let kinematics = Kinematics::new(robot);
    let settle_steps = (settle_s * scenario.physics_hz).round() as u64;
    let total = scenario.steps_for(seconds);
    let mut app = simulation_app(robot.clone(), scenario);
    let n = robot.joints.len();
    let (mut sum, mut max, mut count) = (vec![0.0; n], vec![0.0f64; n], 0usize);
    let mut worst_marker_m: f64 = 0.0;
    let mut outside_limits = 0;
    for step in 1..=total {
        run_steps(&mut app, step, |_, _| {});
        let rows = joint_rows(&mut app);
        assert_eq!(rows.len(), n);
        let truth: Vec<f64> = rows.iter().map(|r| r.2.angle).collect();
        for (i, (_, _, s)) in rows.iter().enumerate() {
            let (lo, hi) = robot.joints[i].limits;
            if s.angle < lo - 1e-3 || s.angle > hi + 1e-3 || !s.angle.is_finite() {
                outside_limits += 1;
            }
        }
        if step > settle_steps {
            for (i, (_, c, s)) in rows.iter().enumerate() {
                let e = s.angle - c.angle;
                sum[i] += e * e;
                max[i] = max[i].max(e.abs());
            }
            count += 1;
        }
        // Every 10th step, compare the rendered geometry with the maths.
        if step % 10 == 0 {
            let expected = kinematics.marker_centres(&truth);
            let mut markers = app.world_mut().query::<(&Marker, &GlobalTransform)>();
            let mut seen = 0;
            for (marker, global) in markers.iter(app.world()) {
                let p = bevy_to_robot_point(global.translation());
                worst_marker_m = worst_marker_m.max((p - expected[marker.index]).norm());
                seen += 1;
            }
            assert_eq!(seen, robot.markers.len());
        }
    }
    Stats {
        rms: sum.iter().map(|s| (s / count as f64).sqrt()).collect(),
        max,
        worst_marker_m,
        outside_limits,
    }
}

fn check(name: &str) {
    let stats = simulate(name, 120.0);
    eprintln!(
        "{name}: rms {:?} max {:?} worst marker {:.2e} m",
        stats.rms, stats.max, stats.worst_marker_m
    );
    for (i, rms) in stats.rms.iter().enumerate() {
        assert!(
            *rms <= RMS_BOUND_RAD,
            "{name}: joint{} rms {rms} > {RMS_BOUND_RAD}",
            i + 1
        );
    }
    assert_eq!(stats.outside_limits, 0, "{name}: a joint left its limits");
    assert!(
        stats.worst_marker_m <= MARKER_BOUND_M,
        "{name}: markers {} m from FK",
        stats.worst_marker_m
    );
}

#[test]
fn physics_tracks_vision1() {
    check("vision1");
}

#[test]
fn physics_tracks_vision2() {
    check("vision2");
}

#[test]
fn a_joint_holds_its_command_while_another_moves_with_the_arm_reaching_out() {
    // Leaning out (joint2 at 1 rad), joints 1 and 3 turn nearly the same mass. Motors scaled each
    // by its own joint's inertia alone let the pair ring: a 0.05 rad wobble of joint3's command
    // swung the held joint1 0.11 rad with the gains of before (docs/design.md, "The motors").
    let robot = RobotDescription::default_robot();
    let text = r#"(
        name: "reaching-out",
        duration: 12.0,
        joints: Signals({
            "joint1": Constant(-0.1),
            "joint2": Constant(1.0),
            "joint3": Sine(amplitude: 0.05, period: 1.0, offset: -0.8),
        }),
    )"#;
    let scenario = Scenario::parse(text, std::path::Path::new("reaching-out.ron"), &robot).unwrap();
    let stats = simulate_scenario(&robot, scenario, 12.0, 3.0);
    eprintln!("reaching out: rms {:?} max {:?}", stats.rms, stats.max);
    assert!(stats.max[0] <= 0.02, "joint1 swung {} rad", stats.max[0]);
}

#[test]
fn runs_are_deterministic() {
    let a = simulate("all4", 3.0);
    let b = simulate("all4", 3.0);
    assert_eq!(a.rms, b.rms);
    assert_eq!(a.max, b.max);
}
