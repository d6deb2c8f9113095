//! A stage of your own: a system in `PipelineStage::Estimate`, after the built-in estimator, that
//! reads the segmented frames and prints its own estimate of joints 2 and 3 beside the built-in
//! one, five sim seconds of `vision1`, headless.
//!
//! ```sh
//! cargo run --release --example custom_stage
//! ```
//!
//! Its estimate is the assignment's: triangulate the yellow and blue blob centroids, and read the
//! joints off the direction of the line between them (with joint1 at 0, link1 points along
//! `(cos q3 sin q2, -sin q3, cos q3 cos q2)`). It ignores that blue sits 0.2 m along link2 and that
//! a blob's centroid is not its sphere's centre; the built-in fit models both.

use armsight::PipelineStage;
use armsight::headless::{rendering_app, run_steps};
use armsight::robot::RobotDescription;
use armsight::scenario::Scenario;
use armsight::sim::capture::CameraRig;
use armsight::sim::perception::{EstimatedPairs, SegmentedFrames, estimate_joints};
use armsight::vision::camera::triangulate;
use bevy::prelude::*;
use nalgebra::Point3;

/// The marker centres this stage triangulates (indices in the robot's marker list).
#[derive(Resource)]
struct Markers {
    yellow: usize,
    blue: usize,
}

fn main() {
    let robot = RobotDescription::default_robot();
    let scenario = Scenario::resolve("vision1", &robot).expect("a built-in scenario");
    let marker = |name: &str| {
        robot
            .markers
            .iter()
            .position(|m| m.name == name)
            .expect("the built-in robot's markers")
    };
    let markers = Markers {
        yellow: marker("yellow"),
        blue: marker("blue"),
    };
    let steps = scenario.steps_for(5.0);
    let mut app = rendering_app(robot, scenario);
    app.insert_resource(markers).add_systems(
        FixedUpdate,
        geometric_estimate
            .in_set(PipelineStage::Estimate)
            .after(estimate_joints),
    );
    println!("time   j2 ours  j2 built-in   j3 ours  j3 built-in   (rad)");
    run_steps(&mut app, steps, |_, _| {});
}

/// This stage: for each frame pair segmented in this step, joints 2 and 3 from the line between
/// the yellow and blue blob centroids, triangulated; printed beside the built-in estimate.
fn geometric_estimate(
    segmented: Res<SegmentedFrames>,
    estimated: Res<EstimatedPairs>,
    rig: Res<CameraRig>,
    markers: Res<Markers>,
) {
    for (pair, built_in) in segmented.pairs.iter().zip(&estimated.pairs) {
        // One ray per camera through the marker's blob centroid, where the camera sees it.
        let locate = |marker: usize| -> Option<Point3<f64>> {
            let rays: Vec<_> = pair
                .blobs
                .iter()
                .zip(&rig.calibrations)
                .filter(|(blobs, _)| blobs[marker].area > 0)
                .map(|(blobs, camera)| camera.back_project(&blobs[marker].centroid))
                .collect();
            (rays.len() == 2).then(|| triangulate(&rays)).flatten()
        };
        let (Some(yellow), Some(blue)) = (locate(markers.yellow), locate(markers.blue)) else {
            continue;
        };
        let d = (blue - yellow).normalize();
        let (q2, q3) = (d.x.atan2(d.z), (-d.y).asin());
        // Print twice a second of sim time.
        if (pair.time * 2.0).fract() < 1e-6 || (pair.time * 2.0).fract() > 1.0 - 1e-6 {
            let q = &built_in.estimate.q;
            println!(
                "{:5.2}   {q2:+7.3}   {:+9.3}   {q3:+7.3}   {:+9.3}",
                pair.time, q[1], q[2]
            );
        }
    }
}
