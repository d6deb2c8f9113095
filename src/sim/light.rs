//! The light: a sun (spawned with the scene) and an ambient light whose level ramps as a triangle
//! wave between 0.1 and 0.7, by 0.001 per rendered frame (SPEC's deliberate disturbance).

use bevy::prelude::*;

use super::ActiveScenario;
use super::capture::{CaptureQueue, request_capture};
use super::visuals::{SceneLight, apply_scene_light};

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
        app.add_systems(
            PostUpdate,
            ramp_ambient
                .after(request_capture)
                .before(apply_scene_light),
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
