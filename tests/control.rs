//! Closed loop on real renders: the controller steers the end effector onto the orange target it
//! sees, from the vision estimates only; checked against physics truth.

use armsight::estimate::target::TargetSeen;
use armsight::headless::{rendering_app, run_steps};
use armsight::report::stats::{reach_distances, tracking};
use armsight::robot::RobotDescription;
use armsight::scenario::Scenario;
use armsight::sim::record::RunRecord;
use nalgebra::Point3;

/// A follow scenario whose target circles slowly inside the reach of the arm with joint2 frozen
/// (4.9 m from joint2, above it), optionally with the orange box beside it.
fn circling(distractor: bool) -> Scenario {
    follow_scenario(
        "x: Sine(amplitude: 0.4, period: 16.0, offset: 4.0),
         y: Sine(amplitude: 0.4, period: 16.0, phase: 1.5707963267948966, offset: 2.5),
         z: Constant(5.5)",
        distractor,
    )
}

/// A follow scenario with joint2 frozen and the target's path given by its `x`, `y`, `z` fields.
fn follow_scenario(path: &str, distractor: bool) -> Scenario {
    let text = format!(
        r#"(
            name: "follow-test",
            duration: 12.0,
            joints: Follow(frozen: ["joint2"]),
            target: Some((
                radius: 0.25,
                {path},
                distractor_box: {distractor},
            )),
            estimate: ["joint1", "joint3", "joint4"],
        )"#
    );
    Scenario::parse(
        &text,
        std::path::Path::new("follow-test.ron"),
        &RobotDescription::default_robot(),
    )
    .expect("a valid scenario")
}

/// One rendering app at a time in this test process: with the two tests' apps rendering at once
/// (the test harness runs them on two threads), the first test's arm never left its start pose in
/// 2 of 15 runs (the same record each time); alone, or one after the other, in none of 22. The
/// likeliest cause, since found and mended in `headless::step` (a shader library that finished
/// loading during main-world-only updates was missed, and nothing was ever drawn), gets likelier
/// under load; the lock stays, as the app is meant to be one per process.
static RENDERING: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Runs a follow scenario for `seconds`; returns the record.
fn follow(scenario: Scenario, seconds: f64) -> RunRecord {
    // A test that failed while holding the lock has poisoned it; the others can still run.
    let _one_at_a_time = RENDERING.lock().unwrap_or_else(|e| e.into_inner());
    let robot = RobotDescription::default_robot();
    let steps = scenario.steps_for(seconds);
    let mut app = rendering_app(robot, scenario);
    run_steps(&mut app, steps, |_, _| {});
    app.world().resource::<RunRecord>().clone()
}

#[test]
fn the_end_effector_follows_the_target_it_sees() {
    let robot = RobotDescription::default_robot();
    let record = follow(circling(false), 10.0);
    let frozen = [false, true, false, false];
    let reach = reach_distances(&robot, &frozen, &record.rows);
    let t = tracking(&record.rows, &reach, 4.0).expect("controlled");
    eprintln!("{t:#?}");
    assert_eq!(t.reachable_frames, t.frames, "the whole circle is in reach");
    // The arm starts 4.7 m from the target. Once on it, the end effector's marker hides the
    // target from camera1, so the target's depth along that camera's view comes from the motion
    // model alone: measured 0.10 m RMS here (0.14 m with the box), short of the issue's 0.02 m
    // goal (see the README).
    assert!(t.rms_reachable_m <= 0.15, "RMS {} m", t.rms_reachable_m);
    assert!(t.max_reachable_m <= 0.3, "max {} m", t.max_reachable_m);
    // Joint2 stays frozen, every command is finite and within the limits.
    for row in &record.rows {
        assert_eq!(row.commanded[1], 0.0);
        for (q, j) in row.commanded.iter().zip(&robot.joints) {
            assert!(q.is_finite() && *q >= j.limits.0 && *q <= j.limits.1);
        }
    }
}

#[test]
fn vision_follows_the_sphere_not_the_box_beside_it() {
    let robot = RobotDescription::default_robot();
    let record = follow(circling(true), 10.0);
    // Every position vision gave for the target is the sphere's, and every measurement of pieces of
    // it (one camera, or short arcs) is the sphere's in the directions it measures, never the box's
    // (1.4 m away).
    let mut seen = 0;
    let (mut both, mut orange, mut rows) = (0, 0, 0);
    for row in &record.rows {
        let (Some(truth), Some(target)) = (row.target, &row.target_seen) else {
            continue;
        };
        let truth = Point3::from(truth);
        if let Some(p) = target.position {
            seen += 1;
            let error = (p - truth).norm();
            assert!(
                error < 0.05,
                "at {} s the target was seen {error} m off",
                row.time
            );
        }
        if let (None, Some(m)) = (target.position, target.measurement) {
            seen += 1;
            // Pieces of its outline measure it to a few cm; a camera where it hides behind a
            // marker's disc only bounds it to that disc (the red marker: 0.3 m radius).
            let behind = target
                .sightings
                .iter()
                .any(|s| s.seen == TargetSeen::Behind);
            let bound = if behind { 0.15 } else { 0.05 };
            let off = m.measured_distance(&truth);
            assert!(
                off < bound,
                "at {} s the target was measured {off} m off (behind a marker: {behind})",
                row.time
            );
        }
        // The box is in view (an orange region in at least one camera) but when the arm passes
        // in front of it in both; the sphere too, as a region of its own, except while the end
        // effector hides it from both cameras.
        if target.sightings.iter().any(|s| s.regions >= 1) {
            orange += 1;
        }
        if target.sightings.iter().any(|s| s.regions >= 2) {
            both += 1;
        }
        rows += 1;
    }
    eprintln!("both orange objects in view in {both} of {rows} frames, one in {orange}");
    assert!(
        orange * 50 >= rows * 49,
        "nothing orange in view in {} of {rows} frames",
        rows - orange
    );
    assert!(
        both * 2 > rows,
        "sphere and box were seen apart in only {both} of {rows} frames"
    );
    assert!(seen > 30, "the sphere was located in {seen} frames");
    let frozen = [false, true, false, false];
    let reach = reach_distances(&robot, &frozen, &record.rows);
    let t = tracking(&record.rows, &reach, 4.0).expect("controlled");
    eprintln!("{t:#?}");
    assert!(t.rms_reachable_m <= 0.15, "RMS {} m", t.rms_reachable_m);
}

#[test]
fn a_target_on_a_triangle_wave_is_followed() {
    // Back and forth at a constant 0.2 m/s with sharp turns, in reach throughout: no sinusoid
    // explains it, so the track follows it by its local fit alone. While the end effector's
    // marker hides the target from camera1, the track knows its y only to within the two image
    // radii's difference, until a sliver of it shows beside the marker.
    let robot = RobotDescription::default_robot();
    let scenario = follow_scenario(
        "x: Triangle(amplitude: 0.8, period: 16.0, offset: 4.0),
         y: Constant(2.5),
         z: Constant(5.5)",
        false,
    );
    let record = follow(scenario, 10.0);
    let frozen = [false, true, false, false];
    let reach = reach_distances(&robot, &frozen, &record.rows);
    let t = tracking(&record.rows, &reach, 4.0).expect("controlled");
    eprintln!("{t:#?}");
    assert_eq!(t.reachable_frames, t.frames, "the whole path is in reach");
    // Measured 0.0375 m (0.0476 m before the local fit was a Kalman filter); the issue's goal,
    // 0.03 m, is not met: camera1's `behind` puts the target at the red marker, which moves with
    // the end effector (docs/design.md).
    assert!(t.rms_reachable_m <= 0.04, "RMS {} m", t.rms_reachable_m);
}

#[test]
fn random_follow_scenarios_of_the_tuning_seeds_are_followed_in_reach() {
    // Four follow scenarios of `armsight sweep --seed 1` and `--seed 2` (the seeds the closed loop
    // was tuned on), their first 12 s: two with joint2 frozen, two with all four joints free, each
    // in reach from about 5 s on. Measured: 0.040, 0.109, 0.015 and 0.013 m RMS in reach (before
    // the local fit was a Kalman filter 0.063, 0.262, 0.059 and 0.016 m: in seed 2's scenario 12
    // the track ran off with the arm for 2 s).
    let robot = RobotDescription::default_robot();
    let mut worst = (0.0_f64, String::new());
    for (seed, index) in [(1, 23), (2, 12), (2, 28), (1, 22)] {
        let (scenario, kind) = armsight::sweep::draw(&robot, seed, index, 20.0);
        assert!(kind.starts_with("follow"), "{kind}");
        let frozen = scenario.joints.frozen(&robot);
        let record = follow(scenario, 12.0);
        let reach = reach_distances(&robot, &frozen, &record.rows);
        let t = tracking(&record.rows, &reach, 5.0).expect("controlled");
        eprintln!(
            "seed {seed} scenario {index} ({kind}): {:.4} m RMS over {} frames in reach",
            t.rms_reachable_m, t.reachable_frames
        );
        assert!(
            t.reachable_frames >= 150,
            "{} frames in reach",
            t.reachable_frames
        );
        if t.rms_reachable_m > worst.0 {
            worst = (t.rms_reachable_m, format!("seed {seed} scenario {index}"));
        }
    }
    assert!(worst.0 <= 0.15, "{}: {} m RMS in reach", worst.1, worst.0);
}
