//! The Segment and Estimate stages: blobs from each frame pair, then joint angles from the blobs,
//! and the target located and tracked. Thin glue around [`crate::vision::segment`] and
//! [`crate::estimate`]; nothing here reads the physics state.

use bevy::prelude::*;

use super::capture::{CameraRig, CurrentFrames};
use super::model::{ActiveScenario, RobotModel};
use super::restart::{Restart, RestartSet};
use super::timing::StageTimes;
use crate::PipelineStage;
use crate::estimate::target::{MarkerScene, TargetLocator, TargetObservation};
use crate::estimate::track::TargetTrack;
use crate::estimate::{EstimatorConfig, JointEstimate, JointEstimator};
use crate::scenario::TARGET_COLOUR;
use crate::vision::segment::marker_palette;
use crate::vision::{Blob, PaletteColour, Region, SegmentOptions, Segmenter};

/// Weight of the estimator's pull towards its prediction from the previous estimates (px^2 per
/// rad^2, where a whole marker's centre coordinate weighs 1 for its 0.1 px): 0.03 rad off the
/// prediction costs as much as a tenth of a pixel. Near the singular home pose joint1 hardly moves
/// the markers' images (the fit's sigma for it 0.5 - 0.85 rad in vision2's first frames), and with
/// a pull of 1 the rims' few hundredths of a pixel of bias took it 0.068 rad off in the second
/// frame (0.044 at 10).
pub const PRIOR_WEIGHT: f64 = 10.0;

/// The segmenter and the estimator of this run.
#[derive(Resource, Debug)]
pub struct Perception {
    /// Finds the marker colours in a frame.
    pub segmenter: Segmenter,
    /// Fits joint angles to the blobs.
    pub estimator: JointEstimator,
    /// Finds the target sphere, when the scenario has one: its palette index and the locator.
    pub target: Option<(usize, TargetLocator)>,
}

/// The target's track, in scenarios with a target: fed by every sighting in the Estimate stage,
/// which looks for pieces of a hidden target where it predicts it; the Control stage steers by
/// its predictions.
#[derive(Resource, Clone, Debug, Default)]
pub struct TargetTracking {
    /// The track.
    pub track: TargetTrack,
}

/// What the Estimate stage made of one frame pair.
#[derive(Clone, Debug)]
pub struct PairEstimate {
    /// Sim time of the frames.
    pub time: f64,
    /// The joints.
    pub estimate: JointEstimate,
    /// The target, in scenarios with one.
    pub target: Option<TargetObservation>,
}

/// The frame pairs estimated in this step, oldest first (the Record stage files them).
#[derive(Resource, Debug, Default)]
pub struct EstimatedPairs {
    /// Oldest first.
    pub pairs: Vec<PairEstimate>,
}

/// One frame pair after segmentation.
#[derive(Clone, Debug)]
pub struct SegmentedPair {
    /// Sim time of the frames.
    pub time: f64,
    /// Per camera, one blob per palette colour (markers, then the target's colour).
    pub blobs: Vec<Vec<Blob>>,
    /// Per camera, per palette colour: its regions, with their free rims.
    pub regions: Vec<Vec<Vec<Region>>>,
}

/// The frame pairs segmented this step.
#[derive(Resource, Debug, Default)]
pub struct SegmentedFrames {
    /// Oldest first.
    pub pairs: Vec<SegmentedPair>,
}

/// The newest joint estimate and the sim time of the frames it came from.
#[derive(Resource, Debug, Default, Clone)]
pub struct LatestEstimate {
    /// (sim time, estimate), once the first frame pair has been processed.
    pub estimate: Option<(f64, JointEstimate)>,
    /// (sim time, what vision made of the target), once a frame pair with a target was processed.
    pub target: Option<(f64, TargetObservation)>,
    /// Frame pairs whose buffers could not be segmented (should stay 0).
    pub failed: u64,
    /// Frame pairs estimated so far.
    pub processed: u64,
}

/// Adds the Segment and Estimate stages. Needs the [`super::capture::CapturePlugin`].
pub struct PerceptionPlugin;

impl Plugin for PerceptionPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<SegmentedFrames>()
            .init_resource::<LatestEstimate>()
            .init_resource::<EstimatedPairs>()
            .add_systems(PostStartup, setup_perception)
            .add_systems(
                Restart,
                (
                    forget_perception.in_set(RestartSet::Clear),
                    setup_perception.in_set(RestartSet::Setup),
                ),
            )
            .add_systems(
                FixedUpdate,
                (
                    segment_frames.in_set(PipelineStage::Segment),
                    estimate_joints.in_set(PipelineStage::Estimate),
                ),
            );
    }
}

/// Which joints a scenario estimates: the named ones, or all when it names none.
pub fn estimator_config(model: &RobotModel, scenario: &ActiveScenario) -> EstimatorConfig {
    EstimatorConfig {
        estimated: model
            .description
            .joints
            .iter()
            .map(|j| scenario.scenario.estimates(&j.name))
            .collect(),
        held: vec![0.0; model.description.joints.len()],
        prior_weight: PRIOR_WEIGHT,
    }
}

/// Drops what perception made of the run before a restart (its setup builds it anew).
fn forget_perception(mut commands: Commands) {
    commands.insert_resource(SegmentedFrames::default());
    commands.insert_resource(EstimatedPairs::default());
    commands.insert_resource(LatestEstimate::default());
    commands.remove_resource::<TargetTracking>();
    commands.remove_resource::<Perception>();
}

/// Builds the segmenter, the estimator and the target's locator and track for the scenario.
pub fn setup_perception(
    mut commands: Commands,
    model: Res<RobotModel>,
    scenario: Res<ActiveScenario>,
    rig: Res<CameraRig>,
) {
    let mut palette = marker_palette(&model.description);
    let target = scenario.scenario.target.as_ref().map(|motion| {
        palette.push(PaletteColour {
            name: "target".into(),
            rgb: TARGET_COLOUR.to_array(),
        });
        (
            palette.len() - 1,
            TargetLocator::new(rig.calibrations.clone(), motion.radius),
        )
    });
    if target.is_some() {
        commands.insert_resource(TargetTracking::default());
    }
    commands.insert_resource(Perception {
        segmenter: Segmenter::new(&palette, SegmentOptions::default()),
        estimator: JointEstimator::new(
            &model.description,
            rig.calibrations.clone(),
            estimator_config(&model, &scenario),
        ),
        target,
    });
}

/// The Segment stage: the blobs of every frame pair that arrived, and the target colour's regions.
pub fn segment_frames(
    frames: Res<CurrentFrames>,
    perception: Option<Res<Perception>>,
    mut segmented: ResMut<SegmentedFrames>,
    mut latest: ResMut<LatestEstimate>,
    times: Option<ResMut<StageTimes>>,
) {
    let mut regions_s = 0.0;
    segmented.pairs.clear();
    let Some(perception) = perception else {
        return;
    };
    let segmenter = &perception.segmenter;
    for pair in &frames.pairs {
        let segmented_pair: Result<SegmentedPair, _> = (|| {
            let mut blobs = Vec::with_capacity(pair.len());
            let mut regions = Vec::with_capacity(pair.len());
            for f in pair {
                let b = segmenter.segment(&f.rgba, f.width, f.height)?;
                let started = bevy::platform::time::Instant::now();
                regions.push(
                    b.iter()
                        .enumerate()
                        .map(|(colour, blob)| {
                            segmenter.regions(&f.rgba, f.width, f.height, colour, blob)
                        })
                        .collect::<Result<Vec<_>, _>>()?,
                );
                regions_s += started.elapsed().as_secs_f64();
                blobs.push(b);
            }
            Ok::<_, crate::vision::segment::SegmentError>(SegmentedPair {
                time: pair[0].time,
                blobs,
                regions,
            })
        })();
        match segmented_pair {
            Ok(p) => segmented.pairs.push(p),
            Err(e) => {
                warn!("frame {}: {e}", pair[0].frame);
                latest.failed += 1;
            }
        }
    }
    if let Some(mut times) = times {
        times.regions += regions_s;
    }
}

/// The Estimate stage: joint angles (and the target) from each segmented pair, in time order; the
/// target's track takes each sighting.
pub fn estimate_joints(
    segmented: Res<SegmentedFrames>,
    perception: Option<ResMut<Perception>>,
    tracking: Option<ResMut<TargetTracking>>,
    mut latest: ResMut<LatestEstimate>,
    mut estimated: ResMut<EstimatedPairs>,
) {
    estimated.pairs.clear();
    let Some(mut perception) = perception else {
        return;
    };
    let Perception {
        estimator, target, ..
    } = &mut *perception;
    let mut tracking = tracking;
    for pair in &segmented.pairs {
        let estimate = estimator.estimate(&pair.blobs, &pair.regions);
        let target =
            target
                .as_ref()
                .zip(tracking.as_deref_mut())
                .map(|((colour, locator), tracking)| {
                    let regions: Vec<Vec<Region>> = pair
                        .regions
                        .iter()
                        .map(|camera| camera.get(*colour).cloned().unwrap_or_default())
                        .collect();
                    // The markers as estimated: the target hides behind the end effector's when the
                    // end effector is on it. Where the track predicts it, pieces of it count.
                    let markers = MarkerScene::of(estimator, &estimate);
                    let seen = locator.locate(&regions, &tracking.track, pair.time, &markers);
                    tracking
                        .track
                        .observe_sighting(pair.time, seen.position, seen.measurement);
                    seen
                });
        latest.estimate = Some((pair.time, estimate.clone()));
        latest.processed += 1;
        if let Some(target) = &target {
            latest.target = Some((pair.time, target.clone()));
        }
        estimated.pairs.push(PairEstimate {
            time: pair.time,
            estimate,
            target,
        });
    }
}
