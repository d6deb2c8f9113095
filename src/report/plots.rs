//! PNG plots of a run: per estimated joint, the estimate against the truth, and the error.

use std::path::Path;
use std::sync::Once;

use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::FontStyle;

use nalgebra::Vector3;

use super::error::ReportError;
use super::record::RecordRow;
use crate::robot::{Kinematics, RobotDescription};

/// The font the plots are labelled with (Fira Mono, from Bevy's default font; OFL).
static FONT: &[u8] = include_bytes!("../../assets/fonts/FiraMono-subset.ttf");
static REGISTER: Once = Once::new();

fn register_font() {
    REGISTER.call_once(|| {
        // The font is shipped with the program, so this cannot fail at run time.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// One joint's series: times (s), truth and estimate (rad).
pub struct JointSeries<'a> {
    /// Plot title, e.g. `joint2`.
    pub name: &'a str,
    /// Sim time of each sample.
    pub time: &'a [f64],
    /// True angle (physics).
    pub truth: &'a [f64],
    /// Vision's estimate.
    pub estimate: &'a [f64],
    /// The estimate's standard deviation (NaN where it has none).
    pub sigma: &'a [f64],
}

/// One line of a panel: a label for the legend, values (one per time; NaN leaves a gap), colour
/// and width.
pub struct Line<'a> {
    /// Legend text.
    pub label: &'a str,
    /// One value per sample time.
    pub values: &'a [f64],
    /// Stroke colour.
    pub colour: RGBColor,
    /// Stroke width (px).
    pub width: u32,
}

/// One panel of a plot: its y-axis label and its lines, sharing the time axis.
pub struct Panel<'a> {
    /// Y-axis label, with units.
    pub y_desc: &'a str,
    /// The lines.
    pub lines: Vec<Line<'a>>,
    /// Whether the y range is symmetric about zero (error panels).
    pub symmetric: bool,
    /// How many of the lines, from the first, set the y range (all when `None`); the others are
    /// drawn where they lie within it.
    pub range_lines: Option<usize>,
}

fn plot_error(path: &Path, e: impl std::fmt::Display) -> ReportError {
    ReportError::Io {
        file: path.to_path_buf(),
        source: std::io::Error::other(e.to_string()),
    }
}

type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Draws one labelled line (x = time) and its legend entry.
fn line<'a, 'b: 'a>(
    path: &Path,
    chart: &mut Chart<'a, 'b>,
    time: &[f64],
    values: &[f64],
    style: ShapeStyle,
    label: &str,
) -> Result<(), ReportError> {
    // One path per run of finite values, so that missing samples leave gaps.
    let mut runs: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
    for (&t, &v) in time.iter().zip(values) {
        if v.is_finite() {
            runs.last_mut().expect("never empty").push((t, v));
        } else if !runs.last().expect("never empty").is_empty() {
            runs.push(Vec::new());
        }
    }
    let drawn = chart
        .draw_series(runs.into_iter().map(|run| PathElement::new(run, style)))
        .map_err(|e| plot_error(path, e))?;
    // A line without a label (the lower half of a band) has no legend entry.
    if !label.is_empty() {
        drawn
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
    }
    Ok(())
}

/// Draws the legend box in the upper right.
fn legend<'a, 'b: 'a>(path: &Path, chart: &mut Chart<'a, 'b>) -> Result<(), ReportError> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|e| plot_error(path, e))
}

/// Writes a two-panel PNG: estimate and truth against time, and the error against time.
pub fn plot_joint(path: &Path, series: &JointSeries) -> Result<(), ReportError> {
    let errors: Vec<f64> = series
        .estimate
        .iter()
        .zip(series.truth)
        .map(|(e, t)| e - t)
        .collect();
    let band = |k: f64| -> Vec<f64> { series.sigma.iter().map(|s| k * s).collect() };
    let (one, minus_one, two, minus_two) = (band(1.0), band(-1.0), band(2.0), band(-2.0));
    let grey = RGBColor(150, 150, 150);
    let light = RGBColor(205, 205, 205);
    plot_panels(
        path,
        &format!("{}: estimate from the images vs physics truth", series.name),
        series.time,
        &[
            Panel {
                y_desc: "angle (rad)",
                lines: vec![
                    Line {
                        label: "truth (physics)",
                        values: series.truth,
                        colour: BLACK,
                        width: 2,
                    },
                    Line {
                        label: "estimate (vision)",
                        values: series.estimate,
                        colour: RGBColor(220, 60, 30),
                        width: 1,
                    },
                ],
                symmetric: false,
                range_lines: None,
            },
            Panel {
                y_desc: "error (rad)",
                lines: vec![
                    Line {
                        label: "estimate - truth",
                        values: &errors,
                        colour: RGBColor(30, 90, 200),
                        width: 1,
                    },
                    Line {
                        label: "+- 1 sigma (the estimate's own)",
                        values: &one,
                        colour: grey,
                        width: 1,
                    },
                    Line {
                        label: "",
                        values: &minus_one,
                        colour: grey,
                        width: 1,
                    },
                    Line {
                        label: "+- 2 sigma",
                        values: &two,
                        colour: light,
                        width: 1,
                    },
                    Line {
                        label: "",
                        values: &minus_two,
                        colour: light,
                        width: 1,
                    },
                ],
                symmetric: true,
                range_lines: Some(1),
            },
        ],
    )
}

/// Spans of time shaded behind every panel, with a legend label.
pub struct Shade<'a> {
    /// Legend label, e.g. `target in reach`.
    pub label: &'a str,
    /// (start, end) times.
    pub spans: &'a [(f64, f64)],
}

/// Writes a PNG of panels stacked over one time axis, each with labelled axes and a legend.
pub fn plot_panels(
    path: &Path,
    title: &str,
    time: &[f64],
    panels: &[Panel],
) -> Result<(), ReportError> {
    plot_panels_shaded(path, title, time, panels, None)
}

/// As [`plot_panels`], with spans of time shaded behind the lines of every panel.
pub fn plot_panels_shaded(
    path: &Path,
    title: &str,
    time: &[f64],
    panels: &[Panel],
    shade: Option<Shade>,
) -> Result<(), ReportError> {
    register_font();
    let err = |e| plot_error(path, e);
    let height = 120 + 290 * panels.len() as u32;
    let root = BitMapBackend::new(path, (1100, height)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(title, ("sans-serif", 22)).map_err(err)?;
    let areas = root.split_evenly((panels.len().max(1), 1));
    let t0 = time.first().copied().unwrap_or(0.0);
    let t1 = time.last().copied().unwrap_or(1.0).max(t0 + 1e-6);
    for (area, panel) in areas.iter().zip(panels) {
        let finite = panel
            .lines
            .iter()
            .take(panel.range_lines.unwrap_or(usize::MAX))
            .flat_map(|l| l.values.iter().copied())
            .filter(|v| v.is_finite());
        let (lo, hi) = finite.fold((f64::MAX, f64::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)));
        let (lo, hi) = if lo > hi { (-1.0, 1.0) } else { (lo, hi) };
        let (lo, hi) = if panel.symmetric {
            let bound = lo.abs().max(hi.abs()).max(0.01) * 1.1;
            (-bound, bound)
        } else {
            let pad = ((hi - lo) * 0.05).max(0.05);
            (lo - pad, hi + pad)
        };
        let mut chart = ChartBuilder::on(area)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(64)
            .build_cartesian_2d(t0..t1, lo..hi)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("sim time (s)")
            .y_desc(panel.y_desc)
            .draw()
            .map_err(err)?;
        if let Some(shade) = &shade {
            let colour = RGBColor(215, 240, 215);
            chart
                .draw_series(
                    shade
                        .spans
                        .iter()
                        .map(|&(a, b)| Rectangle::new([(a, lo), (b, hi)], colour.filled())),
                )
                .map_err(err)?
                .label(shade.label)
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 20, y + 5)], colour.filled())
                });
        }
        for l in &panel.lines {
            let style = ShapeStyle::from(&l.colour).stroke_width(l.width);
            // Gaps where a line leaves the panel's range.
            let inside: Vec<f64> = l
                .values
                .iter()
                .map(|&v| if (lo..=hi).contains(&v) { v } else { f64::NAN })
                .collect();
            line(path, &mut chart, time, &inside, style, l.label)?;
        }
        legend(path, &mut chart)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

/// Writes `plots/<joint>.png` for every estimated joint: estimate vs truth, and the error.
pub fn write_joint_plots(
    dir: &Path,
    robot: &RobotDescription,
    estimated: &[bool],
    rows: &[RecordRow],
) -> Result<Vec<std::path::PathBuf>, ReportError> {
    std::fs::create_dir_all(dir).map_err(|source| ReportError::Io {
        file: dir.to_path_buf(),
        source,
    })?;
    let with_estimate: Vec<&RecordRow> = rows.iter().filter(|r| r.estimate.is_some()).collect();
    if with_estimate.is_empty() {
        return Ok(Vec::new());
    }
    let time: Vec<f64> = with_estimate.iter().map(|r| r.time).collect();
    let mut written = Vec::new();
    for (i, joint) in robot.joints.iter().enumerate() {
        if !estimated[i] {
            continue;
        }
        let truth: Vec<f64> = with_estimate.iter().map(|r| r.truth[i]).collect();
        let estimate: Vec<f64> = with_estimate
            .iter()
            .map(|r| r.estimate.as_ref().expect("filtered").q[i])
            .collect();
        let sigma: Vec<f64> = with_estimate
            .iter()
            .map(|r| r.estimate.as_ref().expect("filtered").sigma[i].unwrap_or(f64::NAN))
            .collect();
        let path = dir.join(format!("{}.png", joint.name));
        plot_joint(
            &path,
            &JointSeries {
                name: &joint.name,
                time: &time,
                truth: &truth,
                estimate: &estimate,
                sigma: &sigma,
            },
        )?;
        written.push(path);
    }
    Ok(written)
}

/// Writes `plots/tracking.png`: x, y and z of the target and the end effector, true and as vision
/// saw them, and the distance between the true ones; the spans of time the target is in reach
/// (`reachable`, per row) shaded.
pub fn write_tracking_plot(
    dir: &Path,
    robot: &RobotDescription,
    rows: &[RecordRow],
    reachable: &[bool],
) -> Result<Option<std::path::PathBuf>, ReportError> {
    if !rows.iter().any(|r| r.control.is_some()) {
        return Ok(None);
    }
    std::fs::create_dir_all(dir).map_err(|source| ReportError::Io {
        file: dir.to_path_buf(),
        source,
    })?;
    let k = Kinematics::new(robot);
    let origin = k.reference_origin();
    let time: Vec<f64> = rows.iter().map(|r| r.time).collect();
    let axis = |i: usize, f: &dyn Fn(&RecordRow) -> Option<[f64; 3]>| -> Vec<f64> {
        rows.iter()
            .map(|r| f(r).map_or(f64::NAN, |p| p[i] - origin[i]))
            .collect()
    };
    let target_true = |r: &RecordRow| r.target;
    let target_seen = |r: &RecordRow| {
        r.target_seen
            .as_ref()
            .and_then(|t| t.position)
            .map(|p| p.coords.into())
    };
    let ee_true = |r: &RecordRow| Some(r.end_effector);
    let ee_vision = |r: &RecordRow| {
        r.estimate
            .as_ref()
            .map(|e| k.end_effector(&e.q).coords.into())
    };
    let series: Vec<[Vec<f64>; 4]> = (0..3)
        .map(|i| {
            [
                axis(i, &target_true),
                axis(i, &target_seen),
                axis(i, &ee_true),
                axis(i, &ee_vision),
            ]
        })
        .collect();
    let distance: Vec<f64> = rows
        .iter()
        .map(|r| {
            r.target.map_or(f64::NAN, |t| {
                (Vector3::from(t) - Vector3::from(r.end_effector)).norm()
            })
        })
        .collect();
    let names = ["x (m)", "y (m)", "z (m)"];
    let mut panels: Vec<Panel> = series
        .iter()
        .zip(names)
        .map(|(s, y_desc)| Panel {
            y_desc,
            lines: vec![
                Line {
                    label: "target (truth)",
                    values: &s[0],
                    colour: plotters::style::BLACK,
                    width: 2,
                },
                Line {
                    label: "target (vision)",
                    values: &s[1],
                    colour: plotters::style::RGBColor(240, 150, 30),
                    width: 1,
                },
                Line {
                    label: "end effector (truth)",
                    values: &s[2],
                    colour: plotters::style::RGBColor(30, 90, 200),
                    width: 2,
                },
                Line {
                    label: "end effector (vision)",
                    values: &s[3],
                    colour: plotters::style::RGBColor(220, 60, 30),
                    width: 1,
                },
            ],
            symmetric: false,
            range_lines: None,
        })
        .collect();
    panels.push(Panel {
        y_desc: "distance (m)",
        lines: vec![Line {
            label: "|end effector - target| (truth)",
            values: &distance,
            colour: plotters::style::RGBColor(30, 90, 200),
            width: 1,
        }],
        symmetric: false,
        range_lines: None,
    });
    // Spans of rows with the target in reach, as the tracking figures count them.
    let mut spans: Vec<(f64, f64)> = Vec::new();
    let mut open: Option<f64> = None;
    for (r, &reach) in rows.iter().zip(reachable) {
        match (reach, open) {
            (true, None) => open = Some(r.time),
            (false, Some(start)) => {
                spans.push((start, r.time));
                open = None;
            }
            _ => {}
        }
    }
    if let (Some(start), Some(last)) = (open, rows.last()) {
        spans.push((start, last.time));
    }
    let path = dir.join("tracking.png");
    plot_panels_shaded(
        &path,
        "Target vs end effector, frame of joint1 (controller works from vision only)",
        &time,
        &panels,
        Some(Shade {
            label: "target in reach",
            spans: &spans,
        }),
    )?;
    Ok(Some(path))
}
