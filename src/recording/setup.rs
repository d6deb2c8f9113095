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
    /// Writes one frame pair's images (`scratch`: a buffer to reuse).
    fn images(&mut self, pair: &[CpuFrame], scratch: &mut Vec<u8>);
    /// Writes a row's channels.
    fn row(&mut self, snapshot: &Snapshot);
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
