//! The one composition of the app: every stage and the scene, as one plugin that the headless
//! runner, the window and the web page add on top of Bevy's own plugins.

use std::time::Duration;

use bevy::prelude::*;

use crate::PipelinePlugin;
use crate::robot::RobotDescription;
use crate::scenario::Scenario;
use crate::sim::arm::ArmPlugin;
use crate::sim::capture::CapturePlugin;
use crate::sim::clock::SimClock;
use crate::sim::control::ControlPlugin;
use crate::sim::drive::DrivePlugin;
use crate::sim::light::LightPlugin;
use crate::sim::model::{ActiveScenario, RobotModel};
use crate::sim::perception::PerceptionPlugin;
use crate::sim::physics::PhysicsPlugin;
use crate::sim::record::RecordPlugin;
use crate::sim::restart::RestartPlugin;
use crate::sim::timing::TimingPlugin;
use crate::sim::visuals::SceneVisualsPlugin;
use crate::vision::CameraSpec;

/// Which stages run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stages {
    /// Drive, physics, control and record; no scene, no cameras (no renderer needed).
    Physics,
    /// As [`Stages::Physics`], with the scene drawn and both cameras captured, nothing seen.
    Capture,
    /// Every stage: capture, segmentation and estimation too.
    All,
}

/// The pipeline of a scenario on a robot: the stage order, the arm and its physics, the drive,
/// control and record, and (with rendering) the scene and its sky, the light, the cameras and
/// perception. The front end adds Bevy's own plugins (a renderer for [`Stages::Capture`] and up)
/// and its user interface.
pub struct ArmsightPlugin {
    /// The robot to simulate.
    pub robot: RobotDescription,
    /// The scenario to run.
    pub scenario: Scenario,
    /// Which stages run.
    pub stages: Stages,
}

impl ArmsightPlugin {
    /// Every stage of `scenario` on `robot`.
    pub fn new(robot: RobotDescription, scenario: Scenario) -> Self {
        Self {
            robot,
            scenario,
            stages: Stages::All,
        }
    }
}

impl Plugin for ArmsightPlugin {
    fn build(&self, app: &mut App) {
        let dt = self.scenario.timestep();
        app.insert_resource(RobotModel::new(self.robot.clone()))
            .insert_resource(ActiveScenario::new(self.scenario.clone(), &self.robot))
            .insert_resource(SimClock::new(dt, self.scenario.steps_per_capture()))
            .insert_resource(Time::<Fixed>::from_duration(Duration::from_secs_f64(dt)))
            .add_plugins((
                PipelinePlugin,
                RestartPlugin,
                ArmPlugin,
                DrivePlugin,
                PhysicsPlugin { timestep: dt },
                ControlPlugin,
                RecordPlugin,
                TimingPlugin,
            ));
        if self.stages == Stages::Physics {
            return;
        }
        let (width, height) = (self.scenario.capture_width, self.scenario.capture_height);
        app.add_plugins((
            SceneVisualsPlugin,
            CapturePlugin {
                specs: CameraSpec::spec_pair(width, height).to_vec(),
            },
            LightPlugin,
        ));
        if self.stages == Stages::All {
            app.add_plugins(PerceptionPlugin);
        }
    }
}

/// The renderer every native front end asks for: a device with what WebGL2 offers (no compute
/// shaders, no storage buffers) at window and image sizes up to 8192 px, whatever
/// `WGPU_SETTINGS_PRIO` says. Bevy then builds the meshes' uniforms and clusters the lights on the
/// CPU, the path the page takes; on a software renderer its compute passes cost more than the
/// scene (see `docs/performance.md`). The page keeps Bevy's own WebGL2 settings.
#[cfg(not(target_arch = "wasm32"))]
pub fn render_settings() -> bevy::render::settings::WgpuSettings {
    use bevy::render::settings::{WgpuLimits, WgpuSettings, WgpuSettingsPriority};
    WgpuSettings {
        priority: WgpuSettingsPriority::WebGL2,
        limits: WgpuLimits::downlevel_webgl2_defaults().using_resolution(WgpuLimits::default()),
        ..default()
    }
}

/// Log filter for the warnings of Bevy plugins that such a device leaves out and armsight does
/// not use (order-independent transparency, SSAO, atmosphere).
#[cfg(not(target_arch = "wasm32"))]
pub const UNUSED_PLUGIN_LOG: &str =
    "bevy_core_pipeline::oit=error,bevy_pbr::ssao=error,bevy_pbr::atmosphere=error";
