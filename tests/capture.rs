//! Real rendered frames (Mesa's software Vulkan here): calibration against the images, and the
//! pairing of each frame with the arm state it shows.

use std::path::Path;

use armsight::headless::{drain_frames, rendering_app, run_steps, take_current_frames};
use armsight::robot::{Kinematics, RobotDescription};
use armsight::scenario::{JointSchedule, Scenario};
use armsight::sim::capture::{CameraRig, CpuFrame};
use armsight::sim::record::RunRecord;
use armsight::vision::segment::marker_palette;
use armsight::vision::{SegmentOptions, Segmenter};
use bevy::prelude::*;

fn marker_segmenter(robot: &RobotDescription) -> Segmenter {
    Segmenter::new(&marker_palette(robot), SegmentOptions::default())
}

/// Runs `scenario` for `seconds` with rendering; returns every frame pair and the run record.
fn render(
    robot: &RobotDescription,
    text: &str,
    seconds: f64,
) -> (Vec<Vec<CpuFrame>>, RunRecord, CameraRig) {
    let scenario = Scenario::parse(text, Path::new("test.ron"), robot).unwrap();
    let steps = scenario.steps_for(seconds);
    let mut app = rendering_app(robot.clone(), scenario);
    let mut pairs = Vec::new();
    run_steps(&mut app, steps, |app, _| {
        pairs.extend(take_current_frames(app))
    });
    pairs.extend(drain_frames(&mut app, 100));
    let record = app.world().resource::<RunRecord>().clone();
    let rig = app.world().resource::<CameraRig>().clone();
    (pairs, record, rig)
}

/// Visible area against the calibration's expected area at or above which a marker counts as
/// seen whole (not hidden in part by a link, the base or another sphere).
const WHOLE: f64 = 0.95;

/// For each frame of `pairs` and each marker seen whole: the distance (px) between the colour
/// region's centroid and the calibration's exact image centre of the sphere at the true angles of
/// the frame's own time, and at the time of the capture before it (`None` for the first).
fn centroid_errors(
    robot: &RobotDescription,
    pairs: &[Vec<CpuFrame>],
    record: &RunRecord,
    rig: &CameraRig,
    keep: impl Fn(f64) -> bool,
) -> Vec<(f64, Option<f64>)> {
    let kinematics = Kinematics::new(robot);
    let segmenter = marker_segmenter(robot);
    let mut errors = Vec::new();
    for pair in pairs {
        let time = pair[0].time;
        assert!(
            pair.iter()
                .all(|f| f.time == time && f.frame == pair[0].frame)
        );
        if !keep(time) {
            continue;
        }
        let row = record
            .rows
            .iter()
            .position(|r| (r.time - time).abs() < 1e-9)
            .unwrap_or_else(|| panic!("no record at the frame's time {time}"));
        let centres = kinematics.marker_centres(&record.rows[row].truth);
        let before = row
            .checked_sub(1)
            .map(|r| kinematics.marker_centres(&record.rows[r].truth));
        for frame in pair {
            let calibration = &rig.calibrations[frame.camera];
            let blobs = segmenter
                .segment(&frame.rgba, frame.width, frame.height)
                .unwrap();
            for (i, marker) in robot.markers.iter().enumerate() {
                let image = calibration
                    .project_sphere(&centres[i], marker.radius)
                    .unwrap();
                assert!(
                    blobs[i].area > 0,
                    "frame {} camera {}: no {} pixels",
                    frame.frame,
                    frame.camera,
                    marker.name
                );
                let ratio = blobs[i].area as f64 / image.area;
                let error = (blobs[i].centroid - image.centre).norm();
                if std::env::var_os("ARMSIGHT_TEST_VERBOSE").is_some() {
                    eprintln!(
                        "frame {} cam {} {}: area ratio {ratio:.3} error {error:.2}",
                        frame.frame, frame.camera, marker.name
                    );
                }
                if ratio < WHOLE {
                    continue;
                }
                let error_before = before.as_ref().map(|b| {
                    let image = calibration.project_sphere(&b[i], marker.radius).unwrap();
                    (blobs[i].centroid - image.centre).norm()
                });
                errors.push((error, error_before));
            }
        }
    }
    errors
}

const POSES: &str = r#"(
    name: "calibration",
    duration: 12.0,
    capture_hz: 2.0,
    lighting_ramp: false,
    joints: Poses([
        (q: {}, move_time: 0.5, hold: 1.5),
        (q: {"joint1": 0.7, "joint2": 0.5, "joint3": -0.6, "joint4": 0.9}, move_time: 1.0, hold: 1.5),
        (q: {"joint1": -1.9, "joint2": -0.8, "joint3": 0.4, "joint4": -1.1}, move_time: 1.0, hold: 1.5),
        (q: {"joint1": 2.6, "joint2": 0.3, "joint3": 1.2, "joint4": 0.5}, move_time: 1.0, hold: 1.5),
        (q: {"joint1": -0.4, "joint2": 1.1, "joint3": -1.0, "joint4": -0.7}, move_time: 1.0, hold: 1.5),
    ]),
)"#;

const SPIN: &str = r#"(
    name: "spin",
    duration: 2.0,
    capture_hz: 30.0,
    lighting_ramp: true,
    joints: Signals({
        "joint1": Sine(amplitude: 3.0, period: 4.0),
        "joint3": Constant(0.5),
        "joint4": Constant(1.2),
    }),
)"#;

/// One test for both, so that only one renderer runs at a time.
#[test]
fn rendered_frames_match_calibration_and_are_paired_with_their_state() {
    let robot = RobotDescription::default_robot();

    // Calibration: held poses, captured after they settle.
    let scenario = Scenario::parse(POSES, Path::new("poses.ron"), &robot).unwrap();
    let schedule = JointSchedule::new(&scenario, &robot);
    let (pairs, record, rig) = render(&robot, POSES, 12.0);
    assert!(!pairs.is_empty());
    let settled = |t: f64| schedule.settled_pose(t, 0.4).is_some();
    let errors: Vec<f64> = centroid_errors(&robot, &pairs, &record, &rig, settled)
        .into_iter()
        .map(|e| e.0)
        .collect();
    let worst = errors.iter().cloned().fold(0.0, f64::max);
    eprintln!(
        "calibration: {} marker images, worst {worst:.3} px, errors {errors:.2?}",
        errors.len()
    );
    assert!(
        errors.len() >= 30,
        "too few markers seen whole: {}",
        errors.len()
    );
    assert!(
        worst <= 1.0,
        "a centroid is {worst} px from its calibrated image centre"
    );

    // Pairing: the arm spins fast; each frame must show the state of its own time, not the one
    // captured before it (about 11 px away for the red marker at full speed).
    let (pairs, record, rig) = render(&robot, SPIN, 2.0);
    assert_eq!(pairs.len(), 60, "one pair per capture, none lost");
    for (i, pair) in pairs.iter().enumerate() {
        assert_eq!(pair[0].frame, i as u64, "pairs in order");
    }
    let errors = centroid_errors(&robot, &pairs, &record, &rig, |_| true);
    let now: Vec<f64> = errors.iter().map(|e| e.0).collect();
    let before: Vec<f64> = errors.iter().filter_map(|e| e.1).collect();
    assert!(now.len() >= 60, "too few markers seen whole: {}", now.len());
    let worst_now = now.iter().cloned().fold(0.0, f64::max);
    let mean_before = before.iter().sum::<f64>() / before.len() as f64;
    eprintln!(
        "pairing: worst {worst_now:.3} px against its own time, mean {mean_before:.3} px against the previous capture"
    );
    assert!(
        worst_now <= 1.0,
        "a frame is {worst_now} px from the state of its own time"
    );
    assert!(
        mean_before > 3.0 * worst_now.max(0.3),
        "the test cannot tell a lag of one frame"
    );
}
