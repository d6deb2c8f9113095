//! The page around the canvas (browser build only). The page's controls write what they ask for
//! into attributes of `<body>` (`data-paused`, `data-step`, `data-speed`, `data-scenario`,
//! `data-manual`, `data-overlays`) and the app follows them; the app writes into the page: the
//! joints' limits (`data-joints`, for the page's sliders) and commands (`data-commanded`), the
//! readout (`#readout`), both camera images as vision received them with what vision made of them
//! drawn over (`#camera1`, `#camera2`), a live plot of each joint's error (`#plot`), and its
//! progress (`#status`, and `data-frames`) so that people and the browser check can see it run.

use bevy::prelude::*;
use wasm_bindgen::{Clamped, JsCast};

use super::pace::{Pace, Step};
use super::seen::{
    History, Overlays, PLOT_SPAN_S, Seen, SeenPlugin, Shape, class_colours, forget_seen,
    overlay_shapes, pane_pixels,
};
use crate::report::RecordRow;
use crate::scenario::Scenario;
use crate::sim::capture::CameraRig;
use crate::sim::drive::{JointOverride, MANUAL_RATE};
use crate::sim::perception::{LatestEstimate, Perception};
use crate::sim::record::RunRecord;
use crate::sim::restart::restart;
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
            .add_plugins(SeenPlugin)
            .add_systems(First, follow_scenario)
            .add_systems(
                Update,
                (
                    follow_controls,
                    write_status,
                    write_readout,
                    draw_camera_images,
                    draw_plot,
                ),
            );
    }
}

/// What the page last asked for and was told.
#[derive(Resource, Debug, Default)]
struct PageState {
    /// Frame pairs processed when the status was last written.
    reported: Option<u64>,
    /// The step counter when last read.
    steps: Option<String>,
    /// The other controls' attributes when last read.
    controls: Vec<Option<String>>,
    /// What the camera canvases show: (pair version, overlays).
    drawn: Option<(u64, Overlays)>,
    /// The overlays asked for.
    overlays: Overlays,
    /// The pair version the plot was drawn for.
    plotted: Option<u64>,
}

fn document() -> Option<web_sys::Document> {
    web_sys::window()?.document()
}

fn body() -> Option<web_sys::HtmlElement> {
    document()?.body()
}

fn attribute(name: &str) -> Option<String> {
    body()?.get_attribute(name)
}

/// Starts the scenario the page's picker names (`data-scenario`), on the same capture size.
fn follow_scenario(world: &mut World) {
    let Some(name) = attribute("data-scenario") else {
        return;
    };
    if name.is_empty() || world.resource::<ActiveScenario>().scenario.name == name {
        return;
    }
    let robot = world.resource::<RobotModel>().description.clone();
    let current = world.resource::<ActiveScenario>().scenario.clone();
    match Scenario::resolve(&name, &robot) {
        Ok(mut scenario) => {
            scenario.capture_width = current.capture_width;
            scenario.capture_height = current.capture_height;
            restart(world, scenario);
            forget_seen(world);
        }
        Err(e) => {
            error!("{e}");
            if let Some(body) = body() {
                let _ = body.set_attribute("data-scenario", &current.name);
            }
        }
    }
}

/// Follows the page's controls: pause, step (a counter), speed, the joints by hand, overlays.
fn follow_controls(
    mut state: ResMut<PageState>,
    mut pace: ResMut<Pace>,
    mut commands: Commands,
    (model, record): (Res<RobotModel>, Res<RunRecord>),
) {
    let Some(body) = body() else { return };
    // The joints' limits, for the page's sliders, once.
    if body.get_attribute("data-joints").is_none() {
        let joints: Vec<String> = model
            .description
            .joints
            .iter()
            .map(|j| format!("{} {} {}", j.name, j.limits.0, j.limits.1))
            .collect();
        let _ = body.set_attribute("data-joints", &joints.join(";"));
    }
    if let Some(row) = record.rows.last() {
        let q: Vec<String> = row.commanded.iter().map(|q| format!("{q:.4}")).collect();
        let _ = body.set_attribute("data-commanded", &q.join(","));
    }
    let steps = body.get_attribute("data-step");
    if state.steps.is_some() && steps != state.steps {
        pace.paused = true;
        pace.step = Some(Step::Capture);
    }
    state.steps = steps;
    let controls: Vec<Option<String>> =
        ["data-paused", "data-speed", "data-manual", "data-overlays"]
            .iter()
            .map(|name| body.get_attribute(name))
            .collect();
    if controls == state.controls {
        return;
    }
    let [paused, speed, manual, overlays] = [0, 1, 2, 3].map(|i| controls[i].clone());
    if paused != state.controls.first().cloned().flatten() {
        pace.paused = paused.as_deref() == Some("true");
    }
    pace.speed = match speed.as_deref() {
        Some("max") => None,
        Some(s) => s
            .parse::<f64>()
            .ok()
            .filter(|s| *s > 0.0 && *s <= 16.0)
            .or(Some(1.0)),
        None => Some(1.0),
    };
    match manual.as_deref().map(|m| {
        m.split(',')
            .map(|v| v.trim().parse::<f64>())
            .collect::<Result<Vec<f64>, _>>()
    }) {
        Some(Ok(angles)) if angles.len() == model.description.joints.len() => {
            let angles = angles
                .iter()
                .zip(&model.description.joints)
                .map(|(q, j)| q.clamp(j.limits.0, j.limits.1))
                .collect();
            commands.insert_resource(JointOverride {
                angles,
                rate: Some(MANUAL_RATE),
            });
        }
        _ => commands.remove_resource::<JointOverride>(),
    }
    let list = overlays.unwrap_or_default();
    let has = |name: &str| list.split_whitespace().any(|w| w == name);
    state.overlays = Overlays {
        classes: has("classes"),
        detections: has("detections"),
        estimate: has("estimate"),
        target: has("target"),
    };
    state.controls = controls;
}

/// Writes the number of frame pairs processed and the newest estimate into the page.
fn write_status(
    mut state: ResMut<PageState>,
    (clock, pace): (Res<SimClock>, Res<Pace>),
    stats: Res<super::pace::PaceStats>,
    latest: Option<Res<LatestEstimate>>,
) {
    let Some(latest) = latest else { return };
    if state.reported == Some(latest.processed) && !pace.paused {
        return;
    }
    let Some(body) = body() else { return };
    let factor = stats
        .realtime_factor()
        .map_or("-".to_string(), |f| format!("{f:.2}x"));
    let text = format!(
        "t = {:.2} s, {factor} real time, {} frame pairs processed{}",
        clock.time(),
        latest.processed,
        if pace.paused { " (paused)" } else { "" }
    );
    if latest.processed > 0 && state.reported.is_none_or(|r| r == 0) {
        info!(
            "armsight: first frame pair processed at sim t = {:.2} s",
            clock.time()
        );
    }
    let _ = body.set_attribute("data-frames", &latest.processed.to_string());
    if let Some(status) = document().and_then(|d| d.get_element_by_id("status")) {
        status.set_text_content(Some(&text));
    }
    state.reported = Some(latest.processed);
}

fn context_2d(
    id: &str,
) -> Option<(
    web_sys::HtmlCanvasElement,
    web_sys::CanvasRenderingContext2d,
)> {
    let canvas = document()?
        .get_element_by_id(id)?
        .dyn_into::<web_sys::HtmlCanvasElement>()
        .ok()?;
    let context = canvas
        .get_context("2d")
        .ok()
        .flatten()?
        .dyn_into::<web_sys::CanvasRenderingContext2d>()
        .ok()?;
    Some((canvas, context))
}

fn css(c: [u8; 3]) -> String {
    format!("rgb({},{},{})", c[0], c[1], c[2])
}

/// Draws each camera's newest processed frame into its canvas (`#camera1`, `#camera2`), with
/// the overlays asked for.
#[allow(clippy::too_many_arguments)]
fn draw_camera_images(
    mut state: ResMut<PageState>,
    seen: Res<Seen>,
    (rig, perception): (Option<Res<CameraRig>>, Option<Res<Perception>>),
    (model, scenario): (Res<RobotModel>, Res<ActiveScenario>),
) {
    let now = (seen.version, state.overlays.clone());
    if state.drawn.as_ref() == Some(&now) || seen.frames.is_empty() {
        return;
    }
    let Some(rig) = rig else { return };
    let colours = perception.as_ref().map_or(Vec::new(), |p| {
        class_colours(&model.description, &p.segmenter)
    });
    let classes = perception
        .as_ref()
        .filter(|_| state.overlays.classes)
        .map(|p| (&p.segmenter, colours.as_slice()));
    let target_radius = scenario.scenario.target.as_ref().map_or(0.25, |t| t.radius);
    for frame in &seen.frames {
        let Some((canvas, context)) = context_2d(&format!("camera{}", frame.camera + 1)) else {
            continue;
        };
        if canvas.width() != frame.width || canvas.height() != frame.height {
            canvas.set_width(frame.width);
            canvas.set_height(frame.height);
        }
        let pixels = pane_pixels(frame, 1, classes);
        if let Ok(image) = web_sys::ImageData::new_with_u8_clamped_array_and_sh(
            Clamped(&pixels),
            frame.width,
            frame.height,
        ) {
            let _ = context.put_image_data(&image, 0.0, 0.0);
        }
        let shapes = overlay_shapes(
            frame.camera,
            &seen,
            &state.overlays,
            &colours,
            &rig,
            &model,
            target_radius,
        );
        // Lines a screen pixel or two wide on a canvas shown smaller than its image.
        let scale = (frame.width as f64 / 320.0).max(1.0);
        for shape in shapes {
            match shape {
                Shape::Dot { at, colour } => {
                    context.set_fill_style_str(&css(colour));
                    context.fill_rect(at[0] - 0.5, at[1] - 0.5, 1.0, 1.0);
                }
                Shape::Circle {
                    at,
                    radius,
                    width,
                    colour,
                } => {
                    context.set_stroke_style_str(&css(colour));
                    context.set_line_width(width as f64 * scale);
                    context.begin_path();
                    let _ = context.arc(at[0], at[1], radius, 0.0, std::f64::consts::TAU);
                    context.stroke();
                }
                Shape::Cross { at, label, colour } => {
                    let s = 4.0 * scale;
                    context.set_stroke_style_str("black");
                    context.set_line_width(1.5 * scale);
                    context.begin_path();
                    context.move_to(at[0] - s, at[1]);
                    context.line_to(at[0] + s, at[1]);
                    context.move_to(at[0], at[1] - s);
                    context.line_to(at[0], at[1] + s);
                    context.stroke();
                    context.set_fill_style_str(&css(colour));
                    context.set_font(&format!("{}px sans-serif", (10.0 * scale).round()));
                    let _ = context.fill_text(label, at[0] + s + 1.0, at[1] - s);
                }
            }
        }
    }
    state.drawn = Some(now);
}

/// Draws each estimated joint's error over the last [`PLOT_SPAN_S`] into `#plot`.
fn draw_plot(
    mut state: ResMut<PageState>,
    (seen, history): (Res<Seen>, Res<History>),
    (model, scenario): (Res<RobotModel>, Res<ActiveScenario>),
) {
    if state.plotted == Some(seen.version) {
        return;
    }
    state.plotted = Some(seen.version);
    let Some((canvas, g)) = context_2d("plot") else {
        return;
    };
    let (w, h) = (canvas.width() as f64, canvas.height() as f64);
    g.set_fill_style_str("#10151d");
    g.fill_rect(0.0, 0.0, w, h);
    let joints = &model.description.joints;
    let estimated: Vec<usize> = (0..joints.len())
        .filter(|&i| scenario.scenario.estimates(&joints[i].name))
        .collect();
    let (Some(first), Some(last)) = (history.samples.front(), history.samples.back()) else {
        return;
    };
    // The last PLOT_SPAN_S, or what there is of it (at least 5 s).
    let t0 = first.time.max(last.time - PLOT_SPAN_S);
    let t1 = last.time.max(t0 + 5.0);
    // A symmetric range that holds every error shown, at least +-1 mrad.
    let top = history
        .samples
        .iter()
        .flat_map(|s| {
            estimated
                .iter()
                .map(|&i| (s.joints[i].0 - s.joints[i].1).abs())
        })
        .fold(1e-3, f64::max)
        * 1.1;
    let (left, right, pad) = (52.0, 8.0, 14.0);
    let x = |t: f64| left + (t - t0) / (t1 - t0) * (w - left - right);
    let y = |e: f64| h / 2.0 - e / top * (h / 2.0 - pad);
    g.set_stroke_style_str("#5a6474");
    g.set_line_width(1.0);
    g.begin_path();
    g.move_to(left, y(0.0));
    g.line_to(w - right, y(0.0));
    g.stroke();
    g.set_fill_style_str("#b9c3d3");
    g.set_font("11px sans-serif");
    let _ = g.fill_text(&format!("{:+.4}", top), 2.0, y(top) + 10.0);
    let _ = g.fill_text("0", 2.0, y(0.0) + 4.0);
    let _ = g.fill_text(&format!("{:+.4}", -top), 2.0, y(-top));
    let _ = g.fill_text(
        &format!(
            "error (rad), estimate - truth, the last {PLOT_SPAN_S:.0} s to t = {:.1} s",
            last.time
        ),
        left,
        11.0,
    );
    const COLOURS: [&str; 6] = [
        "#ff6b5a", "#5ad06b", "#6ba8ff", "#ffd25a", "#d07bff", "#5ae0e0",
    ];
    for (k, &i) in estimated.iter().enumerate() {
        let colour = COLOURS[k % COLOURS.len()];
        g.set_stroke_style_str(colour);
        g.set_line_width(1.5);
        g.begin_path();
        for (n, s) in history.samples.iter().filter(|s| s.time >= t0).enumerate() {
            let (px, py) = (x(s.time), y(s.joints[i].0 - s.joints[i].1));
            if n == 0 {
                g.move_to(px, py);
            } else {
                g.line_to(px, py);
            }
        }
        g.stroke();
        g.set_fill_style_str(colour);
        let _ = g.fill_text(
            &joints[i].name,
            w - right - 30.0 * (estimated.len() - k) as f64,
            h - 3.0,
        );
    }
}

/// Writes the readout (joints: command, truth, estimate, sigma, error; the target) into
/// `#readout`.
fn write_readout(
    (clock, scenario, model): (Res<SimClock>, Res<ActiveScenario>, Res<RobotModel>),
    (record, latest, pace): (Res<RunRecord>, Option<Res<LatestEstimate>>, Res<Pace>),
) {
    let row = record.rows.iter().rev().find(|r| r.estimate.is_some());
    let text = readout_text(
        clock.time(),
        &scenario,
        &model,
        row,
        latest.map_or(0, |l| l.processed),
        pace.paused,
    );
    if let Some(readout) = document().and_then(|d| d.get_element_by_id("readout")) {
        readout.set_text_content(Some(&text));
    }
}

/// The readout's text: the scenario, the time, and per joint the command, the truth and vision's
/// estimate with its error, all of the newest frame pair processed (`row`, one instant); then what
/// vision made of the target.
fn readout_text(
    time: f64,
    scenario: &ActiveScenario,
    model: &RobotModel,
    row: Option<&RecordRow>,
    processed: u64,
    paused: bool,
) -> String {
    let mut text = format!(
        "{}  t = {time:.2} s{}\n{}\n\n",
        scenario.scenario.name,
        if paused { "  (paused)" } else { "" },
        scenario.scenario.description
    );
    let Some((row, e)) = row.and_then(|r| r.estimate.as_ref().map(|e| (r, e))) else {
        text.push_str("no frame pair processed yet");
        return text;
    };
    text.push_str(&format!(
        "at t = {:.3} s (the newest frame pair processed)\njoint    command     true  estimate   sigma    error\n",
        row.time
    ));
    for (i, joint) in model.description.joints.iter().enumerate() {
        text.push_str(&format!(
            "{:<8} {:>+8.3} {:>+8.3} {:>+9.3} {:>7} {:>+8.4}\n",
            joint.name,
            row.commanded[i],
            row.truth[i],
            e.q[i],
            e.sigma[i].map_or("-".into(), |s| format!("{s:.4}")),
            e.q[i] - row.truth[i]
        ));
    }
    text.push_str(&format!(
        "\n{processed} frame pairs processed, fit residual {:.2} px",
        e.residual_px
    ));
    if let Some(p) = row.target_seen.as_ref().and_then(|t| t.position) {
        let ee = model.kinematics.end_effector(&e.q);
        text.push_str(&format!(
            "\ntarget seen at ({:.2}, {:.2}, {:.2}), end effector {:.3} m from it (vision)",
            p.x,
            p.y,
            p.z,
            (ee - p).norm()
        ));
    }
    text
}
