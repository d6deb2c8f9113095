//! The stepping API ([`Stepper`]): a reset is whole (another scenario's timestep too), steps to
//! the next processed pair, commands by hand, and errors instead of panics.

use std::time::Duration;

use armsight::headless::{RunError, SimOptions, Stepper};
use armsight::robot::RobotDescription;
use armsight::scenario::Scenario;
use armsight::sim::clock::SimClock;
use armsight::sim::timing::StageTimes;
use bevy::prelude::*;
use bevy_rapier3d::prelude::TimestepMode;

fn physics_only(scenario: &str) -> Stepper {
    Stepper::new(&SimOptions {
        capture: false,
        ..SimOptions::new(scenario)
    })
    .unwrap()
}

/// vision1's joints, at another physics rate.
fn scenario_at(hz: f64) -> Scenario {
    let robot = RobotDescription::default_robot();
    let mut scenario = Scenario::resolve("vision1", &robot).unwrap();
    scenario.physics_hz = hz;
    scenario
}

#[test]
fn a_restart_onto_another_physics_rate_runs_at_that_rate_as_a_fresh_app_does() {
    let options = SimOptions {
        capture: false,
        ..SimOptions::new("vision1")
    };
    let robot = RobotDescription::default_robot();
    let mut restarted = Stepper::with(robot.clone(), scenario_at(120.0), &options).unwrap();
    restarted.step_n(100).unwrap();
    // The window's scenario picker: another scenario, of 240 Hz physics, in the running app.
    let fast = scenario_at(240.0);
    restarted.restart(fast.clone());
    let world = restarted.app().world();
    assert_eq!(*world.resource::<SimClock>(), SimClock::new(1.0 / 240.0, 8));
    assert_eq!(
        world.resource::<Time<Fixed>>().timestep(),
        Duration::from_secs_f64(1.0 / 240.0)
    );
    assert!(
        matches!(world.resource::<TimestepMode>(), TimestepMode::Fixed { dt, .. } if *dt == 1.0 / 240.0),
        "rapier steps on the new timestep"
    );
    let mut fresh = Stepper::with(robot, fast, &options).unwrap();
    for _ in 0..240 {
        restarted.step();
        fresh.step();
    }
    assert!(
        (restarted.time() - 1.0).abs() < 1e-12,
        "{}",
        restarted.time()
    );
    let (a, b) = (restarted.joints(), fresh.joints());
    assert_eq!(a, b, "a restarted app steps as a fresh one");
    assert!(a.angles[1].abs() > 0.1, "joint2 moved: {:?}", a.angles);
}

#[test]
fn a_reset_repeats_the_run_and_forgets_its_timings() {
    let mut sim = physics_only("vision2");
    sim.step_n(60).unwrap();
    let first = sim.joints();
    assert!(sim.app().world().resource::<StageTimes>().total() > 0.0);
    sim.reset();
    assert_eq!(sim.clock().step, 0);
    assert_eq!(sim.app().world().resource::<StageTimes>().total(), 0.0);
    sim.step_n(60).unwrap();
    assert_eq!(sim.joints(), first);
}

#[test]
fn joints_commanded_by_hand_go_at_their_speed_limit_and_bad_commands_are_errors() {
    let mut sim = physics_only("vision1");
    let goal = [1.0, -0.5, 0.4, 0.2];
    sim.command(Some(&goal)).unwrap();
    // 5 rad/s: a whole radian in 0.2 s, held after.
    sim.step_n(60).unwrap();
    let commanded = sim.joints().commanded;
    for (c, g) in commanded.iter().zip(goal) {
        assert!(
            (c - g).abs() < 1e-12,
            "commanded {commanded:?}, asked {goal:?}"
        );
    }
    assert!(
        matches!(sim.command(Some(&[0.0; 3])), Err(RunError::Input(m)) if m.contains("4 joints"))
    );
    let wide = [0.0, 2.0, 0.0, 0.0];
    assert!(matches!(sim.command(Some(&wide)), Err(RunError::Input(m)) if m.contains("joint2")));
    assert!(matches!(
        sim.command(Some(&[f64::NAN; 4])),
        Err(RunError::Input(_))
    ));
    // Handed back: the scenario drives joint1 at 0 again.
    sim.command(None).unwrap();
    sim.step_n(120).unwrap();
    assert_eq!(sim.joints().commanded[0], 0.0);
    assert!(matches!(
        sim.set_target(Some([0.0, 0.0, f64::INFINITY])),
        Err(RunError::Input(_))
    ));
}

#[test]
fn a_stop_flag_ends_stepping_after_the_step_in_progress() {
    let mut sim = physics_only("vision1");
    sim.stop_flag()
        .store(true, std::sync::atomic::Ordering::SeqCst);
    assert!(matches!(sim.step_n(1000), Err(RunError::Stopped)));
    assert_eq!(sim.clock().step, 0);
    sim.step_n(3).unwrap();
    assert_eq!(sim.clock().step, 3);
    assert_eq!(
        sim.step_frame().unwrap(),
        1,
        "to the capture instant of step 4"
    );
}

#[test]
fn a_follow_scenario_without_cameras_is_refused() {
    let refused = Stepper::new(&SimOptions {
        capture: false,
        ..SimOptions::new("ik-follow")
    });
    assert!(matches!(refused, Err(RunError::NeedsCapture(_))));
    let unknown = Stepper::new(&SimOptions::new("no-such-scenario"));
    assert!(matches!(unknown, Err(RunError::Scenario(_))));
}

#[test]
fn stepping_frame_by_frame_processes_one_pair_each_and_a_reset_renders_the_same_images() {
    let mut sim = Stepper::new(&SimOptions::new("vision1")).unwrap();
    let run = |sim: &mut Stepper| {
        let mut seen = Vec::new();
        for n in 1..=6 {
            sim.step_frame().unwrap();
            assert_eq!(sim.frames_processed(), n);
            let frames = sim.newest_frames().unwrap();
            let (time, estimate) = sim.estimate().unwrap();
            assert_eq!(time, frames[0].time, "the estimate is of the newest pair");
            seen.push((
                frames[0].frame,
                frames.iter().map(|f| f.rgba.clone()).collect::<Vec<_>>(),
                estimate.q.clone(),
                sim.joints(),
            ));
        }
        seen
    };
    let first = run(&mut sim);
    assert_eq!(first[0].0, 0, "frame pairs count from 0");
    sim.reset();
    assert!(sim.newest_frames().is_none());
    let again = run(&mut sim);
    for (a, b) in first.iter().zip(&again) {
        assert_eq!(a.0, b.0);
        assert!(a.1 == b.1, "frame {}: the images differ after a reset", a.0);
        assert_eq!(
            a.2, b.2,
            "frame {}: the estimate differs after a reset",
            a.0
        );
        assert_eq!(a.3, b.3, "frame {}: the truth differs after a reset", a.0);
    }
}
