//! A recording of an app's run, started from its world: the window's and the stepper's.

use bevy::prelude::World;

use super::{Recorder, RecordingError, RecordingOptions, RecordingSetup};
use crate::sim::capture::CameraRig;
use crate::sim::model::{ActiveScenario, RobotModel};
use crate::sim::record::RunRecord;

impl Recorder {
    /// Starts recording the run of `world` from its current step: its robot, scenario and
    /// cameras; the rows recorded before now are not the recording's.
    pub fn start_in(world: &World, options: &RecordingOptions) -> Result<Self, RecordingError> {
        let rig = world.get_resource::<CameraRig>();
        let setup = RecordingSetup {
            robot: world.resource::<RobotModel>().description.clone(),
            scenario: world.resource::<ActiveScenario>().scenario.clone(),
            cameras: rig.map_or_else(Vec::new, |rig| {
                rig.specs
                    .iter()
                    .map(|s| s.name.clone())
                    .zip(rig.calibrations.iter().cloned())
                    .collect()
            }),
        };
        let mut recorder = Self::start(options, setup)?;
        if let Some(last) = world.resource::<RunRecord>().rows.last() {
            recorder.last_row_time = last.time;
        }
        Ok(recorder)
    }
}
