//! PNG plots of a run: per estimated joint, the estimate against the truth, and the error.

use std::path::Path;
use std::sync::Once;

use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::FontStyle;

use super::ReportError;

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
    chart
        .draw_series(LineSeries::new(
            time.iter().copied().zip(values.iter().copied()),
            style,
        ))
        .map_err(|e| plot_error(path, e))?
        .label(label)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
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
    register_font();
    let err = |e| plot_error(path, e);
    let root = BitMapBackend::new(path, (1100, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let (top, bottom) = root.split_vertically(440);
    let t0 = series.time.first().copied().unwrap_or(0.0);
    let t1 = series.time.last().copied().unwrap_or(1.0).max(t0 + 1e-6);
    let (lo, hi) = series
        .truth
        .iter()
        .chain(series.estimate)
        .fold((f64::MAX, f64::MIN), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    let pad = ((hi - lo) * 0.05).max(0.05);
    let mut chart = ChartBuilder::on(&top)
        .caption(
            format!("{}: estimate from the images vs physics truth", series.name),
            ("sans-serif", 22),
        )
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(64)
        .build_cartesian_2d(t0..t1, (lo - pad)..(hi + pad))
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("sim time (s)")
        .y_desc("angle (rad)")
        .draw()
        .map_err(err)?;
    let truth_style = ShapeStyle::from(&BLACK).stroke_width(2);
    line(
        path,
        &mut chart,
        series.time,
        series.truth,
        truth_style,
        "truth (physics)",
    )?;
    let estimate_style = ShapeStyle::from(&RGBColor(220, 60, 30)).stroke_width(1);
    line(
        path,
        &mut chart,
        series.time,
        series.estimate,
        estimate_style,
        "estimate (vision)",
    )?;
    legend(path, &mut chart)?;

    let errors: Vec<f64> = series
        .estimate
        .iter()
        .zip(series.truth)
        .map(|(e, t)| e - t)
        .collect();
    let bound = errors.iter().fold(0.01f64, |m, e| m.max(e.abs())) * 1.1;
    let mut chart = ChartBuilder::on(&bottom)
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(64)
        .build_cartesian_2d(t0..t1, -bound..bound)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("sim time (s)")
        .y_desc("error (rad)")
        .draw()
        .map_err(err)?;
    let error_style = ShapeStyle::from(&RGBColor(30, 90, 200)).stroke_width(1);
    line(
        path,
        &mut chart,
        series.time,
        &errors,
        error_style,
        "estimate - truth",
    )?;
    legend(path, &mut chart)?;
    root.present().map_err(err)?;
    Ok(())
}
