//! Starting a scenario again, or another one, in a running app (the window's restart and scenario
//! picker, the page's, and the stepper's reset): the clock on the new scenario's timestep, then the
//! [`Restart`] schedule, in which every stage builds its own state anew.

use std::time::Duration;

use bevy::ecs::schedule::ScheduleLabel;
use bevy::prelude::*;

use super::clock::SimClock;
use super::model::{ActiveScenario, RobotModel};
use crate::scenario::Scenario;

/// Run once by [`restart`], after the clock and the scenario are the new ones: each plugin adds
/// the systems that put its own state back to a run's start, in the [`RestartSet`]s.
#[derive(ScheduleLabel, Clone, Debug, PartialEq, Eq, Hash)]
pub struct Restart;

/// The order of a restart's work, one after the other.
#[derive(SystemSet, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RestartSet {
    /// Each stage drops what the old run left: frames, estimates, overrides, the record.
    Clear,
    /// The arm and the target respawned at the start pose.
    Spawn,
    /// The spawned scene dressed (meshes, materials).
    Dress,
    /// Each stage's state built for the new scenario (perception, control).
    Setup,
}

/// Adds the [`Restart`] schedule with its sets in order.
pub struct RestartPlugin;

impl Plugin for RestartPlugin {
    fn build(&self, app: &mut App) {
        app.init_schedule(Restart);
        app.configure_sets(
            Restart,
            (
                RestartSet::Clear,
                RestartSet::Spawn,
                RestartSet::Dress,
                RestartSet::Setup,
            )
                .chain(),
        );
    }
}

/// Starts `scenario` from its beginning on the running app's robot (the cameras and the capture
/// size stay as they are): the sim clock at 0 on the scenario's own timestep and capture rate, the
/// fixed schedule on that timestep, then the [`Restart`] schedule.
pub fn restart(world: &mut World, scenario: Scenario) {
    let robot = world.resource::<RobotModel>().description.clone();
    let dt = scenario.timestep();
    world.insert_resource(SimClock::new(dt, scenario.steps_per_capture()));
    world.insert_resource(ActiveScenario::new(scenario, &robot));
    if let Some(mut fixed) = world.get_resource_mut::<Time<Fixed>>() {
        fixed.set_timestep(Duration::from_secs_f64(dt));
        let overstep = fixed.overstep();
        fixed.discard_overstep(overstep);
    }
    world.run_schedule(Restart);
}
