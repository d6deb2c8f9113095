//! The window's logic without a window: joints and target by hand, stepping and speed.

mod common;

use armsight::app::{ArmsightPlugin, Stages};
use armsight::robot::RobotDescription;
use armsight::scenario::Scenario;
use armsight::sim::arm::{JointCommand, JointState, RobotJoint, TargetSphere};
use armsight::sim::clock::SimClock;
use armsight::sim::drive::{JointOverride, MANUAL_RATE, TargetOverride};
use armsight::sim::frame::bevy_to_robot_point;
use armsight::ui::pace::{Pace, PacePlugin, Step, WallDelta};
use bevy::prelude::*;

/// A physics-only app of `name`, paced by the window's pacing with a wall clock of our own.
fn paced(name: &str) -> App {
    let robot = RobotDescription::default_robot();
    let scenario = Scenario::resolve(name, &robot).unwrap();
    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        TransformPlugin,
        ArmsightPlugin {
            robot,
            scenario,
            stages: Stages::Physics,
        },
        PacePlugin { wall_clock: false },
    ));
    app.finish();
    app.cleanup();
    app
}

fn step_count(app: &App) -> u64 {
    app.world().resource::<SimClock>().step
}

/// Runs `updates` updates of `wall` wall seconds each.
fn run(app: &mut App, updates: usize, wall: f64) {
    for _ in 0..updates {
        app.insert_resource(WallDelta(wall));
        app.update();
    }
}

#[test]
fn joints_set_by_hand_are_commanded_and_reached() {
    let mut app = paced("vision1");
    let goal = vec![0.8, -0.4, 0.3, 0.0];
    app.insert_resource(JointOverride {
        angles: goal.clone(),
        rate: Some(MANUAL_RATE),
    });
    app.world_mut().resource_mut::<Pace>().speed = None;
    // Commands move towards the angles at the manual rate: 0.8 rad takes 0.8 s.
    run(&mut app, 20, 0.0);
    let mut commands: Vec<(usize, f64)> = app
        .world_mut()
        .query::<(&RobotJoint, &JointCommand)>()
        .iter(app.world())
        .map(|(j, c)| (j.index, c.angle))
        .collect();
    commands.sort_by_key(|(i, _)| *i);
    let t = app.world().resource::<SimClock>().time();
    assert!(t > 0.1 && t < 0.8, "{t} s");
    assert!(
        (commands[0].1 - MANUAL_RATE * t).abs() < 0.02,
        "{commands:?} at {t} s"
    );
    // After 2 s, there: the scenario's own commands (vision1 moves joint2) no longer count.
    run(&mut app, 60, 0.0);
    let states: Vec<(usize, f64)> = app
        .world_mut()
        .query::<(&RobotJoint, &JointState)>()
        .iter(app.world())
        .map(|(j, s)| (j.index, s.angle))
        .collect();
    for (i, angle) in states {
        assert!(
            (angle - goal[i]).abs() < 0.03,
            "joint {} at {angle}, set {}",
            i + 1,
            goal[i]
        );
    }
}

#[test]
fn a_target_moved_by_hand_stays_where_it_is_put() {
    let mut app = paced("ik-follow");
    app.insert_resource(TargetOverride {
        position: [1.0, 2.0, 5.0],
    });
    app.world_mut().resource_mut::<Pace>().speed = None;
    run(&mut app, 3, 0.0);
    let at = app
        .world_mut()
        .query_filtered::<&Transform, With<TargetSphere>>()
        .single(app.world())
        .unwrap()
        .translation;
    // The frame of joint1 is 0.5 m above the world's.
    let p = bevy_to_robot_point(at);
    assert!(
        (p.x - 1.0).abs() < 1e-5 && (p.y - 2.0).abs() < 1e-5 && (p.z - 5.5).abs() < 1e-5,
        "{p}"
    );
}

#[test]
fn a_step_is_one_capture_period_or_one_physics_step() {
    let mut app = paced("vision1");
    app.world_mut().resource_mut::<Pace>().paused = true;
    run(&mut app, 5, 0.1);
    assert_eq!(step_count(&app), 0, "paused");
    app.world_mut().resource_mut::<Pace>().step = Some(Step::Capture);
    run(&mut app, 3, 0.1);
    // 120 Hz physics, 30 Hz capture: a capture period is 4 steps.
    assert_eq!(step_count(&app), 4);
    app.world_mut().resource_mut::<Pace>().step = Some(Step::Physics);
    run(&mut app, 3, 0.1);
    assert_eq!(step_count(&app), 5);
    app.world_mut().resource_mut::<Pace>().step = Some(Step::Capture);
    run(&mut app, 3, 0.1);
    assert_eq!(step_count(&app), 8, "to the next capture instant");
}

#[test]
fn speed_scales_sim_time() {
    // Each update a 30th of a wall second: a quarter speed gets one step an update, full speed a
    // capture period (4 steps), 4x in real time 16.
    for (speed, real_time, per_update) in [(0.25, false, 1), (1.0, false, 4), (4.0, true, 16)] {
        let mut app = paced("vision1");
        {
            let mut pace = app.world_mut().resource_mut::<Pace>();
            pace.speed = Some(speed);
            pace.real_time = real_time;
        }
        run(&mut app, 1, 1.0 / 30.0);
        let before = step_count(&app);
        run(&mut app, 30, 1.0 / 30.0);
        let steps = step_count(&app) - before;
        assert!(
            (steps as i64 - 30 * per_update).abs() <= per_update,
            "speed {speed}: {steps} steps in 30 updates"
        );
    }
}

/// Runs `armsight view` for a few seconds on a display (Xvfb's, if none is set), with a
/// screenshot; returns its stdout and the screenshot.
fn view_for(scenario: &str, seconds: &str) -> (String, image::RgbaImage) {
    let dir =
        std::env::temp_dir().join(format!("armsight-window-{}-{scenario}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let shot = dir.join("window.png");
    let args = [
        "view",
        scenario,
        "--exit-after",
        seconds,
        "--screenshot",
        shot.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
    ];
    let stdout = common::on_display(&args);
    let image = image::open(&shot)
        .unwrap_or_else(|e| panic!("{}: {e}", shot.display()))
        .to_rgba8();
    let _ = std::fs::remove_dir_all(&dir);
    (stdout, image)
}

#[test]
fn the_window_shows_its_panels_and_the_markers_and_says_how_fast_it_ran() {
    let (stdout, image) = view_for("ik-follow-box", "12");
    // `window: N frame pairs in W s (R per second)`.
    let line = stdout
        .lines()
        .find(|l| l.starts_with("window: "))
        .unwrap_or_else(|| panic!("no window line in: {stdout}"));
    let pairs: u64 = line["window: ".len()..]
        .split(' ')
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{line}"));
    assert!(pairs >= 30, "{line}");
    // The first frame pair shows the scene, as a headless run's does (no pair is drawn before
    // the render pipelines are ready).
    let first = stdout
        .lines()
        .find_map(|l| l.strip_prefix("window: the first frame pair (t = 0.033 s) gave the fit "))
        .unwrap_or_else(|| {
            panic!("the first pair gave no estimate or came after t = 0.033 s: {stdout}")
        });
    let markers: usize = first
        .split(' ')
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap();
    assert!(markers >= 4, "{first}");
    // The panels (egui's dark frames) along the top and the left, and every marker's colour and
    // the target's orange somewhere (the 3D view and the camera panes).
    let (w, h) = image.dimensions();
    let dark = |x: u32, y: u32| common::is_dark(&image, x, y);
    let left_dark = (h / 4..h * 3 / 4).filter(|&y| dark(5, y)).count() as u32;
    assert!(
        left_dark > h / 4,
        "no left panel: {left_dark} dark pixels of {}",
        h / 2
    );
    let top_dark = (w / 4..w * 3 / 4).filter(|&x| dark(x, 5)).count() as u32;
    assert!(top_dark > w / 4, "no top panel: {top_dark} of {}", w / 2);
    let orange = ("orange", [255, 140, 0]);
    for (name, rgb) in common::MARKER_COLOURS.into_iter().chain([orange]) {
        assert!(
            common::pixels_near(&image, rgb) > 20,
            "{name} not on screen"
        );
    }
}
