//! What the window's and the page's camera panes and live plots show: the newest processed frame
//! pair with what vision made of it, the last [`PLOT_SPAN_S`] of estimates against truth, and the
//! overlays drawn over a camera's image (as plain shapes, drawn by egui or by the page's canvas).

use std::collections::VecDeque;

use bevy::prelude::*;

use crate::PipelineStage;
use crate::estimate::Visibility;
use crate::estimate::target::TargetSeen;
use crate::robot::RobotDescription;
use crate::sim::capture::{CameraRig, CpuFrame, CurrentFrames};
use crate::sim::model::RobotModel;
use crate::sim::perception::{EstimatedPairs, PairEstimate, SegmentedFrames, SegmentedPair};
use crate::sim::record::RunRecord;
use crate::vision::Segmenter;

/// Seconds of history the live plots show.
pub const PLOT_SPAN_S: f64 = 30.0;

/// The newest frame pair the pipeline processed, with what vision made of it: the camera panes
/// show these, so that the image, the overlay and the numbers are of one instant.
#[derive(Resource, Debug, Default)]
pub struct Seen {
    /// The pair's images.
    pub frames: Vec<CpuFrame>,
    /// Its segmentation.
    pub segmented: Option<SegmentedPair>,
    /// Its estimate.
    pub estimate: Option<PairEstimate>,
    /// Counts the pairs taken, so that images are redrawn once per pair.
    pub version: u64,
}

/// One processed frame pair's numbers, for the live plots.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    /// Sim time of the frames (s).
    pub time: f64,
    /// Per joint: estimate, truth (rad).
    pub joints: Vec<(f64, f64)>,
    /// The fit's RMS residual (px).
    pub residual_px: f64,
    /// The true end effector's distance to the true target (m), in follow scenarios.
    pub distance: Option<f64>,
}

/// The last [`PLOT_SPAN_S`] of samples.
#[derive(Resource, Debug, Default)]
pub struct History {
    /// Oldest first.
    pub samples: VecDeque<Sample>,
}

/// Keeps [`Seen`] and [`History`] (after the Estimate stage, in the Record stage).
pub struct SeenPlugin;

impl Plugin for SeenPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<Seen>()
            .init_resource::<History>()
            .add_systems(
                FixedUpdate,
                (keep_seen, keep_history)
                    .chain()
                    .after(PipelineStage::Estimate)
                    .in_set(PipelineStage::Record),
            );
    }
}

/// Keeps the newest processed pair (images, segmentation, estimate).
pub fn keep_seen(
    frames: Res<CurrentFrames>,
    segmented: Res<SegmentedFrames>,
    estimated: Res<EstimatedPairs>,
    mut seen: ResMut<Seen>,
) {
    let (Some(pair), Some(segmented), Some(estimate)) = (
        frames.pairs.last(),
        segmented.pairs.last(),
        estimated.pairs.last(),
    ) else {
        return;
    };
    seen.frames = pair.clone();
    seen.segmented = Some(segmented.clone());
    seen.estimate = Some(estimate.clone());
    seen.version += 1;
}

/// Adds this step's estimates, with the truth of their frames' instant, to the plots' history.
pub fn keep_history(
    estimated: Res<EstimatedPairs>,
    record: Res<RunRecord>,
    mut history: ResMut<History>,
) {
    for pair in &estimated.pairs {
        let Some(row) = record
            .rows
            .iter()
            .rev()
            .find(|r| (r.time - pair.time).abs() < 1e-9)
        else {
            continue;
        };
        let distance = row.target.filter(|_| row.control.is_some()).map(|t| {
            (nalgebra::Vector3::from(t) - nalgebra::Vector3::from(row.end_effector)).norm()
        });
        history.samples.push_back(Sample {
            time: pair.time,
            joints: pair
                .estimate
                .q
                .iter()
                .copied()
                .zip(row.truth.iter().copied())
                .collect(),
            residual_px: pair.estimate.residual_px,
            distance,
        });
    }
    let newest = history.samples.back().map_or(0.0, |s| s.time);
    while history
        .samples
        .front()
        .is_some_and(|s| s.time < newest - PLOT_SPAN_S)
    {
        history.samples.pop_front();
    }
}

/// Clears what was seen (on a restart).
pub fn forget_seen(world: &mut World) {
    if let Some(mut history) = world.get_resource_mut::<History>() {
        history.samples.clear();
    }
    if let Some(mut seen) = world.get_resource_mut::<Seen>() {
        *seen = Seen {
            version: seen.version + 1,
            ..Seen::default()
        };
    }
}

/// What the camera panes draw over the images.
#[derive(Clone, Debug, PartialEq)]
pub struct Overlays {
    /// Each pixel's class, tinted by its marker colour.
    pub classes: bool,
    /// Each marker's blob centroid and state, and the free rims.
    pub detections: bool,
    /// The markers' spheres where the estimate puts them.
    pub estimate: bool,
    /// The target's located outline.
    pub target: bool,
}

impl Default for Overlays {
    fn default() -> Self {
        Self {
            classes: false,
            detections: true,
            estimate: true,
            target: true,
        }
    }
}

/// An RGB colour of a drawing.
pub type Rgb8 = [u8; 3];

/// One thing drawn over a camera's image, in image pixels.
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// A filled dot (a free-rim pixel).
    Dot {
        /// Centre (px).
        at: [f64; 2],
        /// Colour.
        colour: Rgb8,
    },
    /// A circle's outline (an estimated sphere, the located target).
    Circle {
        /// Centre (px).
        at: [f64; 2],
        /// Radius (px).
        radius: f64,
        /// Line width (screen px).
        width: f32,
        /// Colour.
        colour: Rgb8,
    },
    /// A black cross (a blob's centroid), labelled with the marker's state unless it was seen
    /// whole; a hidden marker's label sits where the estimate puts it.
    Cross {
        /// Centre (px).
        at: [f64; 2],
        /// The marker's state: "" (whole), "partial" or "hidden".
        label: &'static str,
        /// The label's colour.
        colour: Rgb8,
    },
}

/// The colour of each palette class's drawings: the markers' own colours made bright, then the
/// target's orange.
pub fn class_colours(robot: &RobotDescription, segmenter: &Segmenter) -> Vec<Rgb8> {
    segmenter
        .names()
        .iter()
        .map(|name| {
            robot
                .markers
                .iter()
                .find(|m| &m.name == name)
                .map_or([255, 128, 0], |m| {
                    let rgb = m.colour.to_array();
                    let top = rgb.iter().copied().fold(1e-6, f64::max);
                    rgb.map(|v| ((v / top) * 255.0).round() as u8)
                })
        })
        .collect()
}

/// The shapes drawn over camera `c`'s image: what segmentation found (rims, centroids and each
/// marker's state), the estimate's spheres projected, and the located target (of radius
/// `target_radius`, m).
pub fn overlay_shapes(
    c: usize,
    seen: &Seen,
    overlays: &Overlays,
    colours: &[Rgb8],
    rig: &CameraRig,
    model: &RobotModel,
    target_radius: f64,
) -> Vec<Shape> {
    let colour = |i: usize| colours.get(i).copied().unwrap_or([255, 255, 255]);
    let mut shapes = Vec::new();
    if overlays.detections {
        if let Some(segmented) = &seen.segmented {
            for (class, regions) in segmented.regions.get(c).into_iter().flatten().enumerate() {
                for region in regions {
                    shapes.extend(region.rim.iter().map(|p| Shape::Dot {
                        at: [p.x, p.y],
                        colour: colour(class),
                    }));
                }
            }
        }
        if let Some(estimate) = &seen.estimate {
            let centres = model.kinematics.marker_centres(&estimate.estimate.q);
            let detections = estimate.estimate.detections.get(c).into_iter().flatten();
            for (m, d) in detections.enumerate() {
                let label = match d.visibility {
                    Visibility::Whole => "",
                    Visibility::Partial => "partial",
                    Visibility::Hidden => "hidden",
                };
                let at = d.centroid.map(|p| [p.x, p.y]).or_else(|| {
                    let image = rig.calibrations.get(c)?.project(centres.get(m)?)?;
                    Some([image.x, image.y])
                });
                if let Some(at) = at {
                    shapes.push(Shape::Cross {
                        at,
                        label,
                        colour: colour(m),
                    });
                }
            }
        }
    }
    if overlays.estimate
        && let Some(estimate) = &seen.estimate
        && let Some(calibration) = rig.calibrations.get(c)
    {
        let centres = model.kinematics.marker_centres(&estimate.estimate.q);
        for (m, (centre, marker)) in centres.iter().zip(&model.description.markers).enumerate() {
            if let Some(image) = calibration.project_sphere(centre, marker.radius) {
                shapes.push(Shape::Circle {
                    at: [image.centre.x, image.centre.y],
                    radius: image.radius(),
                    width: 1.5,
                    colour: colour(m),
                });
            }
        }
    }
    if overlays.target
        && let Some(target) = seen.estimate.as_ref().and_then(|e| e.target.as_ref())
        && let Some(sighting) = target.sightings.get(c)
        && let (Some(centre), Some(position)) = (sighting.centre, target.position)
        && sighting.seen == TargetSeen::Located
        && let Some(calibration) = rig.calibrations.get(c)
    {
        let radius = calibration
            .project_sphere(&position, target_radius)
            .map_or(5.0, |i| i.radius());
        shapes.push(Shape::Circle {
            at: [centre.x, centre.y],
            radius,
            width: 2.0,
            colour: [255, 140, 0],
        });
    }
    shapes
}

/// An RGBA frame downsampled by `k`, each pixel tinted by its class where `classes` is given
/// (the palette's colours; pixels of no class greyed): RGBA bytes, `width / k` by `height / k`.
pub fn pane_pixels(frame: &CpuFrame, k: usize, classes: Option<(&Segmenter, &[Rgb8])>) -> Vec<u8> {
    let k = k.max(1);
    let (w, h) = (frame.width as usize / k, frame.height as usize / k);
    let mut pixels = Vec::with_capacity(w * h * 4);
    for y in 0..h {
        for x in 0..w {
            let i = ((y * k) * frame.width as usize + x * k) * 4;
            let p = &frame.rgba[i..i + 3];
            let rgb = match classes {
                Some((segmenter, colours)) => match segmenter.classify(p[0], p[1], p[2]) {
                    Some(class) => colours.get(class).copied().unwrap_or([p[0], p[1], p[2]]),
                    None => [((p[0] as u32 + p[1] as u32 + p[2] as u32) / 6) as u8; 3],
                },
                None => [p[0], p[1], p[2]],
            };
            pixels.extend_from_slice(&[rgb[0], rgb[1], rgb[2], 255]);
        }
    }
    pixels
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tinted_panes_colour_each_class_and_grey_the_rest() {
        let red = crate::vision::PaletteColour {
            name: "red".into(),
            rgb: [0.8, 0.0, 0.0],
        };
        let segmenter = Segmenter::new(&[red], crate::vision::SegmentOptions::default());
        let mut rgba = vec![0u8; 4 * 4 * 4];
        // A red pixel at (0, 0), a grey-blue one at (1, 0).
        rgba[..4].copy_from_slice(&[200, 0, 0, 255]);
        rgba[4..8].copy_from_slice(&[60, 60, 120, 255]);
        let frame = CpuFrame {
            camera: 0,
            frame: 0,
            time: 0.0,
            step: 0,
            width: 4,
            height: 4,
            rgba: rgba.into(),
        };
        let tinted = pane_pixels(&frame, 1, Some((&segmenter, &[[255, 10, 10]])));
        assert_eq!(&tinted[..4], &[255, 10, 10, 255]);
        assert_eq!(&tinted[4..8], &[40, 40, 40, 255]);
        // Halved: 2 x 2 pixels, the first of each 2 x 2 block.
        let half = pane_pixels(&frame, 2, None);
        assert_eq!(half.len(), 2 * 2 * 4);
        assert_eq!(&half[..4], &[200, 0, 0, 255]);
    }
}
