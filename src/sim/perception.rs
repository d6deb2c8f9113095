//! The Segment and Estimate stages: blobs from each frame pair, then joint angles from the blobs.
//! Thin glue around [`crate::vision::segment`] and [`crate::estimate`]; nothing here reads the
//! physics state.

use bevy::prelude::*;

use super::capture::{CameraRig, CurrentFrames};
use super::record::RunRecord;
use super::{ActiveScenario, RobotModel};
use crate::PipelineStage;
use crate::estimate::{EstimatorConfig, JointEstimate, JointEstimator};
use crate::vision::segment::marker_palette;
use crate::vision::{Blob, SegmentOptions, Segmenter};

/// Weight of the estimator's pull towards its previous estimate (px^2 per rad^2).
pub const PRIOR_WEIGHT: f64 = 1.0;

/// The segmenter and the estimator of this run.
#[derive(Resource, Debug)]
pub struct Perception {
    /// Finds the marker colours in a frame.
    pub segmenter: Segmenter,
    /// Fits joint angles to the blobs.
    pub estimator: JointEstimator,
}

/// The blobs of the frame pairs segmented this step: (sim time, per camera per marker blob).
#[derive(Resource, Debug, Default)]
pub struct SegmentedFrames {
    /// Oldest first.
    pub pairs: Vec<(f64, Vec<Vec<Blob>>)>,
}

/// The newest joint estimate and the sim time of the frames it came from.
#[derive(Resource, Debug, Default, Clone)]
pub struct LatestEstimate {
    /// (sim time, estimate), once the first frame pair has been processed.
    pub estimate: Option<(f64, JointEstimate)>,
    /// Frame pairs whose buffers could not be segmented (should stay 0).
    pub failed: u64,
}

/// Adds the Segment and Estimate stages. Needs the [`super::capture::CapturePlugin`].
pub struct PerceptionPlugin;

impl Plugin for PerceptionPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<SegmentedFrames>()
            .init_resource::<LatestEstimate>()
            .add_systems(PostStartup, setup_perception)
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
    let names = &scenario.scenario.estimate;
    EstimatorConfig {
        estimated: model
            .description
            .joints
            .iter()
            .map(|j| names.is_empty() || names.contains(&j.name))
            .collect(),
        held: vec![0.0; model.description.joints.len()],
        prior_weight: PRIOR_WEIGHT,
    }
}

fn setup_perception(
    mut commands: Commands,
    model: Res<RobotModel>,
    scenario: Res<ActiveScenario>,
    rig: Res<CameraRig>,
) {
    commands.insert_resource(Perception {
        segmenter: Segmenter::new(
            &marker_palette(&model.description),
            SegmentOptions::default(),
        ),
        estimator: JointEstimator::new(
            &model.description,
            rig.calibrations.clone(),
            estimator_config(&model, &scenario),
        ),
    });
}

/// The Segment stage: the marker blobs of every frame pair that arrived.
pub fn segment_frames(
    frames: Res<CurrentFrames>,
    perception: Option<Res<Perception>>,
    mut segmented: ResMut<SegmentedFrames>,
    mut latest: ResMut<LatestEstimate>,
) {
    segmented.pairs.clear();
    let Some(perception) = perception else {
        return;
    };
    for pair in &frames.pairs {
        let blobs: Result<Vec<Vec<Blob>>, _> = pair
            .iter()
            .map(|f| perception.segmenter.segment(&f.rgba, f.width, f.height))
            .collect();
        match blobs {
            Ok(blobs) => segmented.pairs.push((pair[0].time, blobs)),
            Err(e) => {
                warn!("frame {}: {e}", pair[0].frame);
                latest.failed += 1;
            }
        }
    }
}

/// The Estimate stage: joint angles from each segmented pair, in time order; each estimate is
/// filed with the record row of its frames' time.
pub fn estimate_joints(
    segmented: Res<SegmentedFrames>,
    perception: Option<ResMut<Perception>>,
    mut latest: ResMut<LatestEstimate>,
    mut record: ResMut<RunRecord>,
) {
    let Some(mut perception) = perception else {
        return;
    };
    for (time, blobs) in &segmented.pairs {
        let estimate = perception.estimator.estimate(blobs);
        record.attach_estimate(*time, &estimate);
        latest.estimate = Some((*time, estimate));
    }
}
