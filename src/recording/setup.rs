//! What every profile shares: the run's setup, the writer each profile implements, the frames'
//! names and the time base.

use nalgebra::Isometry3;

use crate::robot::RobotDescription;
use crate::scenario::Scenario;
use crate::sim::capture::CpuFrame;
use crate::vision::CameraCalibration;

use super::snapshot::Snapshot;

/// The frame every position is in.
pub const WORLD: &str = "world";
/// The prefix of the estimated tree's frames.
pub const ESTIMATE_PREFIX: &str = "estimate/";

/// What a recording knows of the run before it starts: the robot, the scenario, the cameras.
#[derive(Clone, Debug)]
pub struct RecordingSetup {
    /// The robot.
    pub robot: RobotDescription,
    /// The scenario as loaded.
    pub scenario: Scenario,
    /// The cameras' names and calibrations, in rig order.
    pub cameras: Vec<(String, CameraCalibration)>,
}

/// Channels of one profile, written by the worker.
pub trait Writer: Send {
    /// Writes one frame pair's images.
    fn images(&mut self, pair: &[CpuFrame]);
    /// Writes a row's channels.
    fn row(&mut self, snapshot: &Snapshot);
}

/// The transforms every row sends: world -> root -> each link, the same prefixed for the
/// estimated tree, and world -> each camera's optical frame.
pub struct FrameTree {
    /// Per joint: its parent and child link.
    links: Vec<(String, String)>,
    root: String,
    cameras: Vec<(String, Isometry3<f64>)>,
}

impl FrameTree {
    /// The tree of a run's robot and cameras.
    pub fn new(setup: &RecordingSetup) -> Self {
        Self {
            links: setup
                .robot
                .joints
                .iter()
                .map(|j| (j.parent.clone(), j.child.clone()))
                .collect(),
            root: setup.robot.root.clone(),
            cameras: setup
                .cameras
                .iter()
                .map(|(name, c)| (name.clone(), camera_pose(c)))
                .collect(),
        }
    }

    /// (parent, child, child's pose in the parent) for a row: the true tree, the estimated one
    /// when the row has an estimate, the cameras.
    pub fn edges(&self, s: &Snapshot) -> Vec<(String, String, Isometry3<f64>)> {
        let mut edges = vec![(WORLD.to_string(), self.root.clone(), s.root)];
        for ((parent, child), pose) in self.links.iter().zip(&s.links) {
            edges.push((parent.clone(), child.clone(), *pose));
        }
        if let Some(links) = &s.estimated_links {
            let estimated = |name: &str| format!("{ESTIMATE_PREFIX}{name}");
            edges.push((WORLD.to_string(), estimated(&self.root), s.root));
            for ((parent, child), pose) in self.links.iter().zip(links) {
                edges.push((estimated(parent), estimated(child), *pose));
            }
        }
        for (name, pose) in &self.cameras {
            edges.push((WORLD.to_string(), name.clone(), *pose));
        }
        edges
    }
}

/// The joints' names, in joint order.
pub fn joint_names(robot: &RobotDescription) -> Vec<String> {
    robot.joints.iter().map(|j| j.name.clone()).collect()
}

/// The camera's pose in the world: its optical frame (x right, y down, z forward).
pub fn camera_pose(calibration: &CameraCalibration) -> Isometry3<f64> {
    let rotation =
        nalgebra::UnitQuaternion::from_rotation_matrix(&calibration.world_to_camera).inverse();
    Isometry3::from_parts(calibration.position.coords.into(), rotation)
}

/// Sim time (s) as a log time (ns).
pub fn nanos(time: f64) -> u64 {
    (time.max(0.0) * 1e9).round() as u64
}

/// Sim time (s) as a message stamp: whole seconds and nanoseconds, the log time split.
pub fn sec_nsec(time: f64) -> (u32, u32) {
    let ns = nanos(time);
    ((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}
