//! The page around the canvas (browser build only): the page's address chooses the scenario and
//! the capture size, its pause button pauses the sim, and the app writes into the page: the
//! readout (`#readout`), the two camera images as the vision code received them (`#camera1`,
//! `#camera2`), and its progress (`#status`, and `data-frames` on the body) so that people and the
//! browser check can see it run.

use bevy::prelude::*;
use wasm_bindgen::{Clamped, JsCast};

use crate::PipelineStage;
use crate::sim::arm::{JointCommand, JointState, RobotJoint};
use crate::sim::capture::{CpuFrame, CurrentFrames};
use crate::sim::perception::LatestEstimate;
use crate::sim::{ActiveScenario, RobotModel, SimClock};

/// A parameter of the page's address (`?scenario=vision2&capture=320`), if present.
pub fn query_parameter(name: &str) -> Option<String> {
    let url = web_sys::window()?.document()?.url().ok()?;
    let query = url.split_once('?')?.1.split('#').next()?.to_string();
    query.split('&').find_map(|pair| {
        let (key, value) = pair.split_once('=')?;
        (key == name).then(|| value.to_string())
    })
}

/// Connects the app to its page.
pub struct PagePlugin;

impl Plugin for PagePlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<PageState>()
            .init_resource::<LatestPair>()
            .add_systems(FixedUpdate, keep_latest_pair.in_set(PipelineStage::Record))
            .add_systems(
                Update,
                (
                    follow_pause_button,
                    write_status,
                    write_readout,
                    draw_camera_images,
                ),
            );
    }
}

/// What the page last said and was told.
#[derive(Resource, Debug, Default)]
struct PageState {
    /// The pause button's state when last read.
    paused: Option<bool>,
    /// Frame pairs processed when the status was last written.
    reported: Option<u64>,
}

fn body() -> Option<web_sys::HtmlElement> {
    web_sys::window()?.document()?.body()
}

/// Pauses or resumes the sim when the page's pause button changes state.
fn follow_pause_button(mut state: ResMut<PageState>, mut time: ResMut<Time<Virtual>>) {
    let Some(paused) = body()
        .and_then(|b| b.get_attribute("data-paused"))
        .map(|v| v == "true")
    else {
        return;
    };
    if state.paused != Some(paused) {
        if paused {
            time.pause();
        } else {
            time.unpause();
        }
        state.paused = Some(paused);
    }
}

/// Writes the number of frame pairs processed and the newest estimate into the page.
fn write_status(
    mut state: ResMut<PageState>,
    clock: Res<SimClock>,
    latest: Option<Res<LatestEstimate>>,
) {
    let Some(latest) = latest else { return };
    if state.reported == Some(latest.processed) {
        return;
    }
    let Some(body) = body() else { return };
    let mut text = format!(
        "t = {:.2} s, {} frame pairs processed",
        clock.time(),
        latest.processed
    );
    if let Some((t, e)) = &latest.estimate {
        let q: Vec<String> = e.q.iter().map(|q| format!("{q:+.3}")).collect();
        text.push_str(&format!(
            "; estimate at {t:.2} s: q = [{}], fit residual {:.2} px",
            q.join(", "),
            e.residual_px
        ));
    }
    if latest.processed > 0 && state.reported.is_none_or(|r| r == 0) {
        info!(
            "armsight: first frame pair processed at sim t = {:.2} s",
            clock.time()
        );
    }
    let _ = body.set_attribute("data-frames", &latest.processed.to_string());
    if let Some(status) = web_sys::window()
        .and_then(|w| w.document())
        .and_then(|d| d.get_element_by_id("status"))
    {
        status.set_text_content(Some(&text));
    }
    state.reported = Some(latest.processed);
}

/// The newest frame pair the vision code received, kept for the page's camera canvases.
#[derive(Resource, Debug, Default)]
struct LatestPair {
    pair: Option<Vec<CpuFrame>>,
    drawn: bool,
}

fn keep_latest_pair(frames: Res<CurrentFrames>, mut latest: ResMut<LatestPair>) {
    if let Some(pair) = frames.pairs.last() {
        latest.pair = Some(pair.clone());
        latest.drawn = false;
    }
}

/// Draws each camera's newest frame into its canvas (`#camera1`, `#camera2`).
fn draw_camera_images(mut latest: ResMut<LatestPair>) {
    if latest.drawn {
        return;
    }
    let Some(pair) = &latest.pair else { return };
    let Some(document) = web_sys::window().and_then(|w| w.document()) else {
        return;
    };
    for frame in pair {
        let Some(canvas) = document
            .get_element_by_id(&format!("camera{}", frame.camera + 1))
            .and_then(|e| e.dyn_into::<web_sys::HtmlCanvasElement>().ok())
        else {
            continue;
        };
        if canvas.width() != frame.width || canvas.height() != frame.height {
            canvas.set_width(frame.width);
            canvas.set_height(frame.height);
        }
        let Some(context) = canvas
            .get_context("2d")
            .ok()
            .flatten()
            .and_then(|c| c.dyn_into::<web_sys::CanvasRenderingContext2d>().ok())
        else {
            continue;
        };
        if let Ok(image) = web_sys::ImageData::new_with_u8_clamped_array_and_sh(
            Clamped(&frame.rgba),
            frame.width,
            frame.height,
        ) {
            let _ = context.put_image_data(&image, 0.0, 0.0);
        }
    }
    latest.drawn = true;
}

/// Writes the readout (joints: command, truth, estimate, error; the target) into `#readout`.
fn write_readout(
    (clock, scenario, model): (Res<SimClock>, Res<ActiveScenario>, Res<RobotModel>),
    joints: Query<(&RobotJoint, &JointCommand, &JointState)>,
    (latest, truth): (Option<Res<LatestEstimate>>, Res<super::TruthHistory>),
    time: Res<Time<Virtual>>,
) {
    let text = super::readout_text(
        &clock,
        &scenario,
        &model,
        &super::joint_rows(&joints),
        latest.as_deref(),
        &truth,
        time.is_paused(),
    );
    if let Some(readout) = web_sys::window()
        .and_then(|w| w.document())
        .and_then(|d| d.get_element_by_id("readout"))
    {
        readout.set_text_content(Some(&text));
    }
}
