//! What the window's camera panes and plots draw with egui: the overlay shapes over a pane, and
//! the live plots.

use bevy::camera::Viewport;
use bevy::prelude::{Camera, UVec2, Window};
use bevy_egui::egui;
use egui_plot::{Line, Plot, PlotPoints};

use super::seen::{History, Rgb8, Sample, Shape};
use crate::sim::model::ActiveScenario;

/// The whole window as the `Ui` the panels are laid out in, behind every egui window.
pub fn panels_root(ctx: &egui::Context, id: &'static str) -> egui::Ui {
    egui::Ui::new(
        ctx.clone(),
        id.into(),
        egui::UiBuilder::new()
            .layer_id(egui::LayerId::background())
            .max_rect(ctx.viewport_rect()),
    )
}

/// Gives the 3D view the window less its panels (their sizes in logical px: left, top, right,
/// bottom): fewer pixels to draw.
pub fn fit_view(camera: &mut Camera, window: &Window, [left, top, right, bottom]: [f32; 4]) {
    let scale = window.scale_factor();
    let (x, y) = ((left * scale) as u32, (top * scale) as u32);
    let (w, h) = (window.physical_width(), window.physical_height());
    let width = w.saturating_sub(x + (right * scale) as u32).max(1);
    let height = h.saturating_sub(y + (bottom * scale) as u32).max(1);
    camera.viewport = Some(Viewport {
        physical_position: UVec2::new(x.min(w - 1), y.min(h - 1)),
        physical_size: UVec2::new(width, height),
        ..Default::default()
    });
}

/// Draws overlay shapes over a camera pane at `rect` (of an image `width` px wide).
pub fn draw_shapes(painter: &egui::Painter, rect: egui::Rect, width: f32, shapes: &[Shape]) {
    let scale = rect.width() / width;
    let at = |p: [f64; 2]| rect.min + egui::vec2(p[0] as f32 * scale, p[1] as f32 * scale);
    let rgb = |c: Rgb8| egui::Color32::from_rgb(c[0], c[1], c[2]);
    for shape in shapes {
        match *shape {
            Shape::Dot { at: p, colour } => {
                painter.circle_filled(at(p), scale.max(1.0), rgb(colour));
            }
            Shape::Circle {
                at: p,
                radius,
                width,
                colour,
            } => {
                painter.circle_stroke(at(p), radius as f32 * scale, (width, rgb(colour)));
            }
            Shape::Cross {
                at: p,
                label,
                colour,
            } => {
                let (p, s) = (at(p), 5.0);
                let black = (1.5, egui::Color32::BLACK);
                painter.line_segment([p - egui::vec2(s, 0.0), p + egui::vec2(s, 0.0)], black);
                painter.line_segment([p - egui::vec2(0.0, s), p + egui::vec2(0.0, s)], black);
                painter.text(
                    p + egui::vec2(6.0, -6.0),
                    egui::Align2::LEFT_BOTTOM,
                    label,
                    egui::FontId::proportional(11.0),
                    rgb(colour),
                );
            }
        }
    }
}

/// The live plots along the bottom of the window; returns the panel's height.
pub fn plots_panel(
    root: &mut egui::Ui,
    history: &History,
    robot: &crate::robot::RobotDescription,
    scenario: &ActiveScenario,
) -> f32 {
    egui::Panel::bottom("plots")
        .exact_size(240.0)
        .show(root, |ui| live_plots(ui, history, robot, scenario))
        .response
        .rect
        .height()
}

/// Per joint estimate against truth and the error, the fit's residual, and in follow scenarios
/// the end effector's distance to the target, over the last [`super::seen::PLOT_SPAN_S`].
pub fn live_plots(
    ui: &mut egui::Ui,
    history: &History,
    robot: &crate::robot::RobotDescription,
    scenario: &ActiveScenario,
) {
    let estimated: Vec<usize> = (0..robot.joints.len())
        .filter(|&i| scenario.scenario.estimates(&robot.joints[i].name))
        .collect();
    let follow = scenario.scenario.is_controlled();
    let plots = estimated.len() + 1 + usize::from(follow);
    let width = (ui.available_width() / plots as f32 - 8.0).max(120.0);
    let height = (ui.available_height() - 8.0).max(80.0);
    let series = |f: &dyn Fn(&Sample) -> f64| -> PlotPoints<'static> {
        history
            .samples
            .iter()
            .map(|s| [s.time, f(s)])
            .collect::<Vec<_>>()
            .into()
    };
    let (truth, estimate, error) = (
        egui::Color32::from_gray(230),
        egui::Color32::from_rgb(240, 90, 50),
        egui::Color32::from_rgb(90, 160, 255),
    );
    let small = |ui: &mut egui::Ui, text: String| {
        ui.label(egui::RichText::new(text).small());
    };
    ui.horizontal(|ui| {
        for &i in &estimated {
            let name = &robot.joints[i].name;
            ui.vertical(|ui| {
                small(ui, format!("{name}: truth (white), estimate (red), rad"));
                Plot::new(format!("joint{i}"))
                    .width(width)
                    .height(height * 0.55 - 16.0)
                    .allow_scroll(false)
                    .show(ui, |plot| {
                        plot.line(Line::new("truth", series(&|s| s.joints[i].1)).color(truth));
                        plot.line(
                            Line::new("estimate", series(&|s| s.joints[i].0)).color(estimate),
                        );
                    });
                small(ui, format!("{name} error (rad)"));
                Plot::new(format!("error{i}"))
                    .width(width)
                    .height(height * 0.45 - 16.0)
                    .allow_scroll(false)
                    .show(ui, |plot| {
                        plot.line(
                            Line::new("error", series(&|s| s.joints[i].0 - s.joints[i].1))
                                .color(error),
                        );
                    });
            });
        }
        ui.vertical(|ui| {
            small(ui, "fit residual (px)".into());
            Plot::new("residual")
                .width(width)
                .height(height - 16.0)
                .allow_scroll(false)
                .show(ui, |plot| {
                    plot.line(Line::new("residual", series(&|s| s.residual_px)).color(error));
                });
        });
        if follow {
            let distance: Vec<[f64; 2]> = history
                .samples
                .iter()
                .filter_map(|s| s.distance.map(|d| [s.time, d]))
                .collect();
            ui.vertical(|ui| {
                small(ui, "end effector to target, true (m)".into());
                Plot::new("distance")
                    .width(width)
                    .height(height - 16.0)
                    .allow_scroll(false)
                    .show(ui, |plot| {
                        plot.line(
                            Line::new("distance", PlotPoints::from(distance)).color(estimate),
                        );
                    });
            });
        }
    });
}
