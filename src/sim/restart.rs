//! Starting a scenario again, or another one, in a running app (the window's restart and
//! scenario picker): the scene respawned, every stage's state built anew, frames in flight dropped.

use bevy::ecs::system::RunSystemOnce;
use bevy::prelude::*;

use super::arm::{SceneEntity, spawn_arm};
use super::capture::{CaptureQueue, CurrentFrames};
use super::clock::SimClock;
use super::control::{Control, setup_control};
use super::drive::{JointOverride, TargetOverride};
use super::model::{ActiveScenario, RobotModel};
use super::perception::{
    EstimatedPairs, LatestEstimate, Perception, SegmentedFrames, TargetTracking, setup_perception,
};
use super::record::RunRecord;
use super::visuals::dress_scene;
use crate::scenario::Scenario;

/// Starts `scenario` from its beginning on the running app's robot (the cameras and the capture
/// size stay as they are): the arm and the target respawned at the start pose, the sim clock at
/// 0, perception, control and the record built anew, joints and target back to the scenario's.
pub fn restart(world: &mut World, scenario: Scenario) {
    let robot = world.resource::<RobotModel>().description.clone();
    let scene: Vec<Entity> = world
        .query_filtered::<Entity, With<SceneEntity>>()
        .iter(world)
        .collect();
    for entity in scene {
        world.despawn(entity);
    }
    let clock = *world.resource::<SimClock>();
    world.insert_resource(SimClock::new(clock.dt, scenario.steps_per_capture()));
    world.insert_resource(ActiveScenario::new(scenario, &robot));
    let limit = world.get_resource::<RunRecord>().and_then(|r| r.limit);
    world.insert_resource(RunRecord { limit, ..default() });
    world.remove_resource::<JointOverride>();
    world.remove_resource::<TargetOverride>();
    world.remove_resource::<Control>();
    world.remove_resource::<TargetTracking>();
    if let Some(mut queue) = world.get_resource_mut::<CaptureQueue>() {
        queue.forget();
    }
    world.insert_resource(CurrentFrames::default());
    world.insert_resource(SegmentedFrames::default());
    world.insert_resource(EstimatedPairs::default());
    world.insert_resource(LatestEstimate::default());
    let perceives = world.remove_resource::<Perception>().is_some();
    let drawn = world.contains_resource::<CaptureQueue>();
    // What the startup schedules did at the app's start, once more.
    let _ = world.run_system_once(spawn_arm);
    if drawn {
        let _ = world.run_system_once(dress_scene);
    }
    if perceives {
        let _ = world.run_system_once(setup_perception);
    }
    let _ = world.run_system_once(setup_control);
}
