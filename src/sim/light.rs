//! The light: a sun (spawned with the scene) and an ambient light whose level ramps as a triangle
//! wave between 0.1 and 0.7, by 0.001 per rendered frame (the assignment's deliberate disturbance).

use bevy::prelude::*;

use super::capture::{CaptureQueue, request_capture};
use super::model::ActiveScenario;

/// The light on the scene: a sun and an ambient level (the ambient ramp moves the latter).
#[derive(Resource, Clone, Copy, Debug, PartialEq)]
pub struct SceneLight {
    /// Direction the sunlight travels, robot frame (unit).
    pub sun_direction: [f64; 3],
    /// Strength of the sun on a surface facing it.
    pub sun: f64,
    /// Ambient level (the ramp: 0.1 to 0.7).
    pub ambient: f64,
}

impl Default for SceneLight {
    fn default() -> Self {
        // From high up and to one side, so that both cameras see shaded spheres.
        let from = nalgebra::Vector3::new(20.0, 10.0, 40.0).normalize();
        Self {
            sun_direction: (-from).into(),
            sun: 0.6,
            ambient: steady_ambient_level(),
        }
    }
}

/// The system set in which the light changes for the frame about to render (`PostUpdate`):
/// whatever relights the scene runs after it.
#[derive(SystemSet, Debug, Clone, PartialEq, Eq, Hash)]
pub struct LightChange;

/// Lowest ambient level of the ramp.
pub const AMBIENT_MIN: f64 = 0.1;
/// Highest ambient level of the ramp.
pub const AMBIENT_MAX: f64 = 0.7;
/// Change of the ambient level per rendered frame.
pub const AMBIENT_STEP: f64 = 0.001;

/// The ambient level at rendered frame `frame`: a triangle wave from [`AMBIENT_MIN`] up to
/// [`AMBIENT_MAX`] and back, one full period every 1200 frames.
pub fn ambient_level(frame: u64) -> f64 {
    let half = ((AMBIENT_MAX - AMBIENT_MIN) / AMBIENT_STEP).round() as u64;
    let k = frame % (2 * half);
    let up = if k <= half { k } else { 2 * half - k };
    AMBIENT_MIN + up as f64 * AMBIENT_STEP
}

/// Ambient level when the ramp is off: the middle of the ramp.
pub fn steady_ambient_level() -> f64 {
    (AMBIENT_MIN + AMBIENT_MAX) / 2.0
}

/// Sets the ambient light for each rendered frame.
pub struct LightPlugin;

impl Plugin for LightPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<SceneLight>().add_systems(
            PostUpdate,
            ramp_ambient.after(request_capture).in_set(LightChange),
        );
    }
}

fn ramp_ambient(
    scenario: Res<ActiveScenario>,
    queue: Option<Res<CaptureQueue>>,
    mut light: ResMut<SceneLight>,
) {
    let level = match (&queue, scenario.scenario.lighting_ramp) {
        (Some(q), true) => ambient_level(q.frames_requested()),
        _ => steady_ambient_level(),
    };
    if light.ambient != level {
        light.ambient = level;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramp_is_a_triangle_wave_of_period_1200() {
        assert!((ambient_level(0) - 0.1).abs() < 1e-12);
        assert!((ambient_level(1) - 0.101).abs() < 1e-12);
        assert!((ambient_level(600) - 0.7).abs() < 1e-12);
        assert!((ambient_level(900) - 0.4).abs() < 1e-12);
        assert!((ambient_level(1200) - 0.1).abs() < 1e-12);
        for f in 0..2400 {
            let d = (ambient_level(f + 1) - ambient_level(f)).abs();
            assert!((d - 0.001).abs() < 1e-9, "frame {f}");
        }
    }
}
