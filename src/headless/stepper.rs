//! One stepping API: a headless app that a front end (`armsight run`, the Python package, code of
//! one's own) builds, resets and steps, and reads frames, truth and estimates from.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use bevy::prelude::*;
use bevy::time::TimeUpdateStrategy;

use super::app::{
    drain_frames, headless_app, load_robot, simulation_app, step, take_current_frames,
};
use super::error::RunError;
use crate::app::Stages;
use crate::estimate::target::TargetObservation;
use crate::estimate::{JointEstimate, Visibility, end_effector_from_images};
use crate::recording::{Recorder, RecordingOptions};
use crate::report::RecordRow;
use crate::robot::RobotDescription;
use crate::scenario::Scenario;
use crate::sim::arm::{JointCommand, JointState, RobotJoint, TargetSphere};
use crate::sim::capture::{CameraRig, CpuFrame};
use crate::sim::clock::SimClock;
use crate::sim::drive::{JointOverride, TargetOverride};
use crate::sim::frame::bevy_to_robot_point;
use crate::sim::model::RobotModel;
use crate::sim::perception::LatestEstimate;
use crate::sim::record::RunRecord;
use crate::sim::restart::restart;
use crate::vision::CameraCalibration;

/// What to step: the scenario, the robot, and whether the cameras render.
#[derive(Clone, Debug)]
pub struct SimOptions {
    /// A built-in scenario name or a scenario file path.
    pub scenario: String,
    /// A robot description file instead of the built-in `ivr2021`.
    pub robot: Option<PathBuf>,
    /// Whether to render the cameras (off: physics only, no frames, no estimates).
    pub capture: bool,
    /// Whether to show Bevy's whole log, not just the warnings that matter.
    pub verbose: bool,
    /// Keep only this many of the newest recorded rows (memory flat however long it runs);
    /// `None` keeps them all for the caller to settle (see [`RunRecord::settle`]).
    pub keep_rows: Option<usize>,
}

impl SimOptions {
    /// Every stage of `scenario` on the built-in robot, keeping a few seconds of rows.
    pub fn new(scenario: impl Into<String>) -> Self {
        Self {
            scenario: scenario.into(),
            robot: None,
            capture: true,
            verbose: false,
            keep_rows: Some(KEPT_ROWS),
        }
    }
}

/// Rows an interactive stepper keeps: ten seconds at 30 Hz, far more than the estimates arrive
/// late by (see [`SimClock::handover_step`]).
pub const KEPT_ROWS: usize = 300;

/// Physics steps [`Stepper::step_frame`] runs at most waiting for a new frame pair (each step
/// renders until a late pair is back, so one comes well before).
const MAX_STEPS_TO_FRAME: u64 = 10_000;

/// The joints' true state (ground truth: for metrics and comparison only).
#[derive(Clone, Debug, PartialEq)]
pub struct JointTruth {
    /// Angles (rad), in joint order.
    pub angles: Vec<f64>,
    /// Rates (rad/s).
    pub rates: Vec<f64>,
    /// The angles the motors are commanded to (rad).
    pub commanded: Vec<f64>,
}

/// One marker as one camera saw it in the newest frame pair estimated.
#[derive(Clone, Debug, PartialEq)]
pub struct Detection {
    /// The camera's name.
    pub camera: String,
    /// The marker's name.
    pub marker: String,
    /// How much of it the camera saw.
    pub visibility: Visibility,
    /// Blob centroid (px; pixel (i, j) has its centre at (i + 0.5, j + 0.5)), when any was seen.
    pub centroid: Option<[f64; 2]>,
    /// Blob area (px).
    pub area: u64,
}

/// A headless app of one scenario, stepped in sim time: every physics step the same on every run,
/// every frame pair processed before sim time passes its handover (see [`SimClock::handover_step`]).
pub struct Stepper {
    app: App,
    robot: RobotDescription,
    scenario: Scenario,
    capture: bool,
    camera_names: Vec<String>,
    /// The frame pairs handed on to the pipeline by the last step that handed any, oldest first.
    recent: Vec<Vec<CpuFrame>>,
    /// How many of `recent` the last step handed on (0: none, `recent` is older).
    fresh: usize,
    stop: Arc<AtomicBool>,
    /// The recording in progress (see [`Stepper::record`]).
    recorder: Option<Recorder>,
}

impl Stepper {
    /// Loads the robot and the scenario and builds the app; errors name the file and the field.
    pub fn new(options: &SimOptions) -> Result<Self, RunError> {
        let robot = load_robot(options.robot.as_deref())?;
        let scenario = Scenario::resolve(&options.scenario, &robot)?;
        Self::with(robot, scenario, options)
    }

    /// Builds the app of a loaded robot and scenario (`options.scenario` and `robot` unused).
    pub fn with(
        robot: RobotDescription,
        scenario: Scenario,
        options: &SimOptions,
    ) -> Result<Self, RunError> {
        if scenario.is_controlled() && !options.capture {
            return Err(RunError::NeedsCapture(scenario.name.clone()));
        }
        let mut app = match options.capture {
            true => headless_app(
                robot.clone(),
                scenario.clone(),
                Stages::All,
                options.verbose,
            ),
            false => simulation_app(robot.clone(), scenario.clone()),
        };
        app.world_mut().resource_mut::<RunRecord>().limit = options.keep_rows;
        let camera_names = app
            .world()
            .get_resource::<CameraRig>()
            .map(|rig| rig.specs.iter().map(|s| s.name.clone()).collect())
            .unwrap_or_default();
        Ok(Self {
            app,
            robot,
            scenario,
            capture: options.capture,
            camera_names,
            recent: Vec::new(),
            fresh: 0,
            stop: Arc::new(AtomicBool::new(false)),
            recorder: None,
        })
    }

    /// Starts the scenario again from its beginning: the clock at 0, the arm at its start pose,
    /// every stage's state anew (the window's restart), joints and target back to the scenario's.
    pub fn reset(&mut self) {
        self.restart(self.scenario.clone());
    }

    /// Starts another scenario on the same robot and cameras, as the window's scenario picker
    /// does (its timestep and capture rate too); [`Stepper::reset`] then starts it again.
    pub fn restart(&mut self, scenario: Scenario) {
        // A recording is of one run: it ends here, whole.
        if let Some(recorder) = self.recorder.take() {
            let _ = recorder.finish(None);
        }
        restart(self.app.world_mut(), scenario.clone());
        let step = Duration::from_secs_f64(scenario.timestep());
        self.app
            .insert_resource(TimeUpdateStrategy::ManualDuration(step));
        self.scenario = scenario;
        self.recent.clear();
        self.fresh = 0;
    }

    /// One physics step; returns how many frame pairs it handed on to the pipeline.
    pub fn step(&mut self) -> usize {
        // An app's first update runs no fixed step (its clock starts there): one more then.
        let before = self.clock().step;
        for _ in 0..3 {
            step(&mut self.app);
            if self.clock().step > before {
                break;
            }
        }
        let pairs = take_current_frames(&mut self.app);
        self.fresh = pairs.len();
        if !pairs.is_empty() {
            self.recent = pairs;
        }
        if let Some(recorder) = &mut self.recorder {
            for pair in &self.recent[self.recent.len() - self.fresh..] {
                recorder.images(pair);
            }
        }
        self.record_rows(false);
        self.fresh
    }

    /// Starts recording the run from this step on (see [`RecordingOptions`]): every frame pair's
    /// images as they are handed on, every row once its estimate is filed. A reset or a restart
    /// ends the recording.
    pub fn record(&mut self, options: &RecordingOptions) -> Result<(), RunError> {
        if let Some(recorder) = self.recorder.take() {
            recorder.finish(None)?;
        }
        let recorder = Recorder::start_in(self.app.world(), options)?;
        self.recorder = Some(recorder);
        Ok(())
    }

    /// Whether a recording is in progress.
    pub fn is_recording(&self) -> bool {
        self.recorder.is_some()
    }

    /// The live server's port, while one serves (see [`RecordingOptions::live`]).
    pub fn live_port(&self) -> Option<u16> {
        self.recorder.as_ref().and_then(Recorder::live_port)
    }

    /// Ends the recording: the rows still waiting for estimates are written as they are, then
    /// `summary` (JSON) as an attachment; returns the file's path (`None` if nothing recorded
    /// to a file).
    pub fn stop_recording(&mut self, summary: Option<&str>) -> Result<Option<PathBuf>, RunError> {
        self.record_rows(true);
        match self.recorder.take() {
            Some(recorder) => Ok(recorder.finish(summary)?),
            None => Ok(None),
        }
    }

    /// Hands the recorder the rows whose estimates have been filed (with `all`, every row).
    fn record_rows(&mut self, all: bool) {
        let Some(recorder) = &mut self.recorder else {
            return;
        };
        let clock = self.app.world().resource::<SimClock>();
        let rows = &self.app.world().resource::<RunRecord>().rows;
        recorder.rows_due(rows, clock, self.capture && !all);
    }

    /// A flag that, once set (from any thread), makes [`Stepper::step_n`] and
    /// [`Stepper::step_frame`] stop after the physics step in progress.
    pub fn stop_flag(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.stop)
    }

    /// Whether the stop flag was set; clears it.
    fn stopped(&self) -> bool {
        self.stop.swap(false, Ordering::SeqCst)
    }

    /// `n` physics steps, or fewer when stopped ([`RunError::Stopped`], after the steps done).
    pub fn step_n(&mut self, n: u64) -> Result<(), RunError> {
        for _ in 0..n {
            if self.stopped() {
                return Err(RunError::Stopped);
            }
            self.step();
        }
        Ok(())
    }

    /// Steps to the next frame pair processed: estimated (or, without perception, handed on to
    /// the pipeline); without cameras, to the next capture instant. Returns the steps taken.
    pub fn step_frame(&mut self) -> Result<u64, RunError> {
        let processed = |s: &Self| {
            s.app
                .world()
                .get_resource::<LatestEstimate>()
                .map(|l| l.processed)
        };
        let before = processed(self);
        for taken in 1..=MAX_STEPS_TO_FRAME {
            if self.stopped() {
                return Err(RunError::Stopped);
            }
            let handed = self.step();
            let done = match (self.capture, before) {
                (false, _) => self.clock().is_capture_step(),
                (true, Some(before)) => processed(self).is_some_and(|p| p > before),
                (true, None) => handed > 0,
            };
            if done {
                return Ok(taken);
            }
        }
        Err(RunError::NoFrame(MAX_STEPS_TO_FRAME))
    }

    /// Renders without advancing sim time until the frames in flight are back; returns them.
    pub fn drain(&mut self) -> Vec<Vec<CpuFrame>> {
        let pairs = drain_frames(&mut self.app, 100);
        if let Some(recorder) = &mut self.recorder {
            pairs.iter().for_each(|pair| recorder.images(pair));
        }
        pairs
    }

    /// The sim clock.
    pub fn clock(&self) -> SimClock {
        *self.app.world().resource::<SimClock>()
    }

    /// Sim time (s).
    pub fn time(&self) -> f64 {
        self.clock().time()
    }

    /// Frame pairs estimated since the start (or the last reset).
    pub fn frames_processed(&self) -> u64 {
        self.app
            .world()
            .get_resource::<LatestEstimate>()
            .map_or(0, |l| l.processed)
    }

    /// The newest frame pair handed on to the pipeline (one frame per camera, in rig order).
    pub fn newest_frames(&self) -> Option<&[CpuFrame]> {
        self.recent.last().map(Vec::as_slice)
    }

    /// The newest frame pair's number and the sim time (s) it shows.
    pub fn newest_frame(&self) -> Option<(u64, f64)> {
        let frame = self.newest_frames()?.first()?;
        Some((frame.frame, frame.time))
    }

    /// The frame pairs the last step handed on, oldest first (empty if it handed on none).
    pub fn fresh_frames(&self) -> &[Vec<CpuFrame>] {
        &self.recent[self.recent.len() - self.fresh..]
    }

    /// The cameras' names, in rig order (none without capture).
    pub fn camera_names(&self) -> &[String] {
        &self.camera_names
    }

    /// The cameras' calibrations, in rig order (none without capture).
    pub fn cameras(&self) -> Vec<CameraCalibration> {
        self.app
            .world()
            .get_resource::<CameraRig>()
            .map(|rig| rig.calibrations.clone())
            .unwrap_or_default()
    }

    /// The robot.
    pub fn robot(&self) -> &RobotDescription {
        &self.robot
    }

    /// The scenario as loaded.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// Whether the cameras render.
    pub fn captures(&self) -> bool {
        self.capture
    }

    /// The app, for what this type does not wrap.
    pub fn app(&self) -> &App {
        &self.app
    }

    /// The app, mutably.
    pub fn app_mut(&mut self) -> &mut App {
        &mut self.app
    }

    /// Drives the joints by hand towards `angles` (rad, within the limits), each at its own speed
    /// limit, in place of the scenario or the controller; `None` hands them back.
    pub fn command(&mut self, angles: Option<&[f64]>) -> Result<(), RunError> {
        let Some(angles) = angles else {
            self.app.world_mut().remove_resource::<JointOverride>();
            return Ok(());
        };
        let joints = &self.robot.joints;
        if angles.len() != joints.len() {
            return Err(RunError::Input(format!(
                "robot `{}` has {} joints ({}); got {} angles",
                self.robot.name,
                joints.len(),
                self.robot.joint_names().join(", "),
                angles.len()
            )));
        }
        for (joint, &angle) in joints.iter().zip(angles) {
            let (lo, hi) = joint.limits;
            if !(angle.is_finite() && (lo..=hi).contains(&angle)) {
                return Err(RunError::Input(format!(
                    "{}: {angle} rad is outside its limits [{lo}, {hi}]",
                    joint.name
                )));
            }
        }
        self.app.insert_resource(JointOverride {
            angles: angles.to_vec(),
            rate: None,
        });
        Ok(())
    }

    /// The joints' true state.
    pub fn joints(&mut self) -> JointTruth {
        let n = self.robot.joints.len();
        let mut truth = JointTruth {
            angles: vec![0.0; n],
            rates: vec![0.0; n],
            commanded: vec![0.0; n],
        };
        let world = self.app.world_mut();
        let mut query = world.query::<(&RobotJoint, &JointState, &JointCommand)>();
        for (joint, state, command) in query.iter(world) {
            truth.angles[joint.index] = state.angle;
            truth.rates[joint.index] = state.rate;
            truth.commanded[joint.index] = command.angle;
        }
        truth
    }

    /// The true end effector (world frame, m).
    pub fn true_end_effector(&mut self) -> [f64; 3] {
        let angles = self.joints().angles;
        let model = self.app.world().resource::<RobotModel>();
        model.kinematics.end_effector(&angles).coords.into()
    }

    /// Where the target truly is (world frame, m), in scenarios with one.
    pub fn target(&mut self) -> Option<[f64; 3]> {
        let world = self.app.world_mut();
        let mut query = world.query_filtered::<&Transform, With<TargetSphere>>();
        let found = query.iter(world).next().copied();
        found.map(|t| bevy_to_robot_point(t.translation).coords.into())
    }

    /// Holds the target at `position` (world frame, m) in place of the scenario's path; `None`
    /// gives it back to the path.
    pub fn set_target(&mut self, position: Option<[f64; 3]>) -> Result<(), RunError> {
        if self.scenario.target.is_none() {
            return Err(RunError::Input(format!(
                "scenario {} has no target to move",
                self.scenario.name
            )));
        }
        let Some(p) = position else {
            self.app.world_mut().remove_resource::<TargetOverride>();
            return Ok(());
        };
        if p.iter().any(|c| !(c.is_finite() && c.abs() <= 1e6)) {
            return Err(RunError::Input(format!(
                "the target must be three finite numbers of at most 1e6 m, got {p:?}"
            )));
        }
        let origin = self
            .app
            .world()
            .resource::<RobotModel>()
            .kinematics
            .reference_origin();
        self.app.insert_resource(TargetOverride {
            position: [p[0] - origin.x, p[1] - origin.y, p[2] - origin.z],
        });
        Ok(())
    }

    /// The newest estimate and the sim time of its frames.
    pub fn estimate(&self) -> Option<(f64, &JointEstimate)> {
        let latest = self.app.world().get_resource::<LatestEstimate>()?;
        latest.estimate.as_ref().map(|(t, e)| (*t, e))
    }

    /// What vision made of the target in the newest frame pair with one, and the pair's time.
    pub fn target_seen(&self) -> Option<(f64, &TargetObservation)> {
        let latest = self.app.world().get_resource::<LatestEstimate>()?;
        latest.target.as_ref().map(|(t, o)| (*t, o))
    }

    /// The end effector (world frame, m) of the newest estimate: from its joint angles, and from
    /// the images (the end effector's marker triangulated), when both cameras saw it whole.
    pub fn estimated_end_effector(&self) -> Option<([f64; 3], Option<[f64; 3]>)> {
        let (_, estimate) = self.estimate()?;
        let kinematics = &self.app.world().resource::<RobotModel>().kinematics;
        let from_q = kinematics.end_effector(&estimate.q).coords.into();
        let from_images = end_effector_from_images(kinematics, estimate).map(|p| p.coords.into());
        Some((from_q, from_images))
    }

    /// The row recorded at the capture instant `time` (s), while it is kept (see
    /// [`SimOptions::keep_rows`]).
    pub fn row_at(&self, time: f64) -> Option<&RecordRow> {
        let half_step = self.clock().dt / 2.0;
        self.app
            .world()
            .resource::<RunRecord>()
            .row_at(time, half_step)
    }

    /// Per camera and marker, what the newest estimate saw.
    pub fn detections(&self) -> Vec<Detection> {
        let Some((_, estimate)) = self.estimate() else {
            return Vec::new();
        };
        let mut out = Vec::new();
        for (camera, seen) in self.camera_names.iter().zip(&estimate.detections) {
            for (marker, d) in self.robot.markers.iter().zip(seen) {
                out.push(Detection {
                    camera: camera.clone(),
                    marker: marker.name.clone(),
                    visibility: d.visibility,
                    centroid: d.centroid.map(|c| [c.x, c.y]),
                    area: d.area,
                });
            }
        }
        out
    }
}
