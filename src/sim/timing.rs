//! Where a run's wall time goes, stage by stage, for `summary.json`'s `timing_ms`: a clock read
//! between every two stages of the fixed step, and the Segment stage's region pass on its own.

use bevy::platform::time::Instant;
use bevy::prelude::*;

use super::restart::{Restart, RestartSet};
use crate::PipelineStage;

/// The stages, in order, as the timings name them.
pub const STAGES: [(PipelineStage, &str); 7] = [
    (PipelineStage::Drive, "drive"),
    (PipelineStage::Physics, "physics"),
    (PipelineStage::Capture, "capture"),
    (PipelineStage::Segment, "segment"),
    (PipelineStage::Estimate, "estimate"),
    (PipelineStage::Control, "control"),
    (PipelineStage::Record, "record"),
];

/// Wall seconds spent in each stage of the fixed step so far.
#[derive(Resource, Clone, Debug, Default)]
pub struct StageTimes {
    /// Per stage of [`STAGES`], seconds.
    pub stages: [f64; 7],
    /// Of the Segment stage, seconds spent on the colours' regions and rims.
    pub regions: f64,
    /// When the stage now running began.
    started: Option<Instant>,
}

impl StageTimes {
    /// Seconds of the stage named `name` (see [`STAGES`]).
    pub fn of(&self, name: &str) -> f64 {
        STAGES
            .iter()
            .position(|(_, n)| *n == name)
            .map_or(0.0, |i| self.stages[i])
    }

    /// All the stages' seconds.
    pub fn total(&self) -> f64 {
        self.stages.iter().sum()
    }
}

/// Times every stage of the fixed step.
pub struct TimingPlugin;

impl Plugin for TimingPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<StageTimes>()
            .add_systems(
                Restart,
                (|mut commands: Commands| {
                    commands.insert_resource(StageTimes::default());
                    commands.insert_resource(UpdateTimes::default());
                })
                .in_set(RestartSet::Clear),
            )
            .add_systems(FixedUpdate, start_clock.before(PipelineStage::Drive));
        // One clock reading after each stage, attributing the time since the last to it.
        for (i, (stage, _)) in STAGES.iter().enumerate() {
            let after = move |mut times: ResMut<StageTimes>| {
                let now = Instant::now();
                if let Some(started) = times.started {
                    times.stages[i] += (now - started).as_secs_f64();
                }
                times.started = Some(now);
            };
            let system = after.after(*stage);
            match STAGES.get(i + 1) {
                Some((next, _)) => app.add_systems(FixedUpdate, system.before(*next)),
                None => app.add_systems(FixedUpdate, system),
            };
        }
    }
}

/// Wall seconds of the headless stepper's updates (see [`crate::headless::step`]).
#[derive(Resource, Clone, Copy, Debug, Default)]
pub struct UpdateTimes {
    /// Updates of the main world alone, and their seconds.
    pub main_only: (u64, f64),
    /// Full updates (main world and render world), and their seconds.
    pub full: (u64, f64),
    /// Seconds spent rendering without advancing sim time, for a frame pair not yet back.
    pub waiting: f64,
}

fn start_clock(mut times: ResMut<StageTimes>) {
    times.started = Some(Instant::now());
}
