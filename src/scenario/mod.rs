//! Scenarios as data: what drives the joints, where the target goes, how long, how often to capture.
//!
//! A scenario is a RON file (`assets/scenarios/*.ron`); the built-in ones are embedded so the
//! browser build needs no file system. Pure data and maths: no Bevy.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::data_file::{DataFileError, invalid, parse_ron, read_text};
use crate::robot::RobotDescription;
use crate::robot::description::Rgb;

mod signal;
pub use signal::{Signal, SineTerm};

/// The scenarios shipped with the project: (name, RON text).
pub const BUILT_IN: &[(&str, &str)] = &[
    (
        "vision1",
        include_str!("../../assets/scenarios/vision1.ron"),
    ),
    (
        "vision2",
        include_str!("../../assets/scenarios/vision2.ron"),
    ),
    ("all4", include_str!("../../assets/scenarios/all4.ron")),
    (
        "fk-check",
        include_str!("../../assets/scenarios/fk-check.ron"),
    ),
    (
        "ik-follow",
        include_str!("../../assets/scenarios/ik-follow.ron"),
    ),
    (
        "ik-follow-all4",
        include_str!("../../assets/scenarios/ik-follow-all4.ron"),
    ),
    (
        "ik-follow-box",
        include_str!("../../assets/scenarios/ik-follow-box.ron"),
    ),
    (
        "occlusion",
        include_str!("../../assets/scenarios/occlusion.ron"),
    ),
];

/// The longest scenario (sim s): about four months of sim time.
pub const MAX_DURATION_S: f64 = 1e7;
/// The fastest physics (steps per sim second).
pub const MAX_PHYSICS_HZ: f64 = 10_000.0;
/// How far the target may go from joint1, and its largest radius (m): far beyond the cameras.
pub const MAX_TARGET_M: f64 = 1000.0;

/// The scenario the window opens with.
pub const DEFAULT_SCENARIO: &str = "all4";

/// One pose of a pose sequence: joint angles by name (others 0), reached and then held.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeldPose {
    /// Joint angles by joint name (rad); joints not named are held at 0.
    pub q: BTreeMap<String, f64>,
    /// Seconds spent moving from the previous pose to this one (smoothly, zero speed at both ends).
    #[serde(default = "default_move_time")]
    pub move_time: f64,
    /// Seconds the pose is then held.
    pub hold: f64,
}

fn default_move_time() -> f64 {
    2.0
}

/// What commands the joints.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum JointMotion {
    /// A signal per joint, by joint name; joints not named are held at 0.
    Signals(BTreeMap<String, Signal>),
    /// A sequence of poses, each reached smoothly and held; after the last, it stays.
    Poses(Vec<HeldPose>),
    /// The control stage commands the joints from the vision estimates, steering the end effector
    /// onto the target; the named joints are frozen at 0.
    Follow {
        /// Joints held at 0 (task 3.2 freezes `joint2`).
        #[serde(default)]
        frozen: Vec<String>,
    },
}

impl JointMotion {
    /// Per joint of `robot`: whether the control stage holds it at 0 (false for motions the
    /// scenario drives itself).
    pub fn frozen(&self, robot: &RobotDescription) -> Vec<bool> {
        match self {
            JointMotion::Follow { frozen } => robot
                .joints
                .iter()
                .map(|j| frozen.contains(&j.name))
                .collect(),
            _ => vec![false; robot.joints.len()],
        }
    }
}

/// The orange target sphere's path.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetMotion {
    /// Sphere radius (m).
    pub radius: f64,
    /// Position in the frame of the first joint (the assignment's frame of `K(q)`), per axis.
    pub x: Signal,
    /// See `x`.
    pub y: Signal,
    /// See `x`.
    pub z: Signal,
    /// Adds an orange box beside the sphere, the 2020 edition's distractor.
    #[serde(default)]
    pub distractor_box: bool,
}

/// The target's colour (orange), linear RGB.
pub const TARGET_COLOUR: Rgb = Rgb(1.0, 0.5, 0.0);
/// Where the distractor box sits relative to the sphere (m, frame of the first joint): beside it in
/// both cameras' views, never in front of it.
pub const DISTRACTOR_OFFSET: [f64; 3] = [1.0, 1.0, 0.0];
/// Edge length of the distractor box (m): its face has about the area of the sphere's disc, so only
/// its shape tells it apart.
pub const DISTRACTOR_SIDE: f64 = 0.45;

impl TargetMotion {
    /// Position at time `t`, in the frame of the first joint.
    pub fn position(&self, t: f64) -> [f64; 3] {
        [self.x.value(t), self.y.value(t), self.z.value(t)]
    }

    /// The distractor box's centre at time `t`, in the frame of the first joint.
    pub fn distractor_position(&self, t: f64) -> [f64; 3] {
        let p = self.position(t);
        [0, 1, 2].map(|i| p[i] + DISTRACTOR_OFFSET[i])
    }
}

/// A whole scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name, used in reports.
    pub name: String,
    /// One line on what it shows.
    #[serde(default)]
    pub description: String,
    /// Sim seconds a headless run lasts.
    pub duration: f64,
    /// Physics steps per sim second (the fixed timestep is its inverse).
    #[serde(default = "default_physics_hz")]
    pub physics_hz: f64,
    /// Camera frame pairs per sim second.
    #[serde(default = "default_capture_hz")]
    pub capture_hz: f64,
    /// Width of each camera image (px).
    #[serde(default = "default_image_size")]
    pub capture_width: u32,
    /// Height of each camera image (px).
    #[serde(default = "default_image_size")]
    pub capture_height: u32,
    /// Whether the ambient light ramps as a triangle wave (the assignment's deliberate disturbance).
    #[serde(default = "default_true")]
    pub lighting_ramp: bool,
    /// What drives the joints.
    pub joints: JointMotion,
    /// The target sphere, if any.
    #[serde(default)]
    pub target: Option<TargetMotion>,
    /// The joints that vision must estimate, by name.
    #[serde(default)]
    pub estimate: Vec<String>,
}

fn default_physics_hz() -> f64 {
    120.0
}
fn default_capture_hz() -> f64 {
    30.0
}
fn default_image_size() -> u32 {
    800
}
fn default_true() -> bool {
    true
}

/// Why a scenario could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// Neither a built-in name nor a readable file.
    #[error("no scenario `{0}`: give a file path or one of the built-in names: {names}", names = built_in_names())]
    Unknown(String),
    /// The file could not be read or is not a valid scenario.
    #[error(transparent)]
    File(#[from] DataFileError),
}

fn built_in_names() -> String {
    BUILT_IN
        .iter()
        .map(|(n, _)| *n)
        .collect::<Vec<_>>()
        .join(", ")
}

impl Scenario {
    /// A built-in scenario by name, or else a scenario file by path; validated against `robot`.
    pub fn resolve(name_or_path: &str, robot: &RobotDescription) -> Result<Self, ScenarioError> {
        if let Some((name, text)) = BUILT_IN.iter().find(|(n, _)| *n == name_or_path) {
            let file = PathBuf::from(format!("assets/scenarios/{name}.ron"));
            return Self::parse(text, &file, robot);
        }
        let path = Path::new(name_or_path);
        if !path.exists() {
            return Err(ScenarioError::Unknown(name_or_path.into()));
        }
        Self::parse(&read_text(path)?, path, robot)
    }

    /// Parses and validates scenario text; `file` names it in errors.
    pub fn parse(text: &str, file: &Path, robot: &RobotDescription) -> Result<Self, ScenarioError> {
        let scenario: Self = parse_ron(text, file)?;
        scenario.validate(robot).map_err(|e| invalid(file, e))?;
        Ok(scenario)
    }

    /// Checks numbers, and that every joint named exists in `robot` and every commanded angle is
    /// within its limits.
    pub fn validate(&self, robot: &RobotDescription) -> Result<(), (String, String)> {
        let positive = |v: f64, field: &str| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err((field.to_string(), format!("must be positive, got {v}")))
            }
        };
        positive(self.duration, "duration")?;
        positive(self.physics_hz, "physics_hz")?;
        positive(self.capture_hz, "capture_hz")?;
        for (value, most, field) in [
            (self.duration, MAX_DURATION_S, "duration"),
            (self.physics_hz, MAX_PHYSICS_HZ, "physics_hz"),
        ] {
            if value > most {
                return Err((field.into(), format!("must be at most {most}, got {value}")));
            }
        }
        for (size, field) in [
            (self.capture_width, "capture_width"),
            (self.capture_height, "capture_height"),
        ] {
            if !(16..=4096).contains(&size) {
                return Err((
                    field.into(),
                    format!("must be 16 to 4096 pixels, got {size}"),
                ));
            }
        }
        if self.capture_hz > self.physics_hz {
            return Err((
                "capture_hz".into(),
                format!(
                    "{} is faster than physics_hz {}; a frame must show a new physics state",
                    self.capture_hz, self.physics_hz
                ),
            ));
        }
        let joint = |name: &str, field: String| {
            robot.joints.iter().find(|j| j.name == name).ok_or_else(|| {
                (
                    field,
                    format!(
                        "robot `{}` has no joint `{name}` (it has {})",
                        robot.name,
                        robot.joint_names().join(", ")
                    ),
                )
            })
        };
        let within = |value: (f64, f64), limits: (f64, f64), field: String| {
            // A hair of slack: limits written as decimals of pi.
            if value.0 < limits.0 - 1e-9 || value.1 > limits.1 + 1e-9 {
                Err((
                    field,
                    format!(
                        "commands [{}, {}] leave the joint limits [{}, {}]",
                        value.0, value.1, limits.0, limits.1
                    ),
                ))
            } else {
                Ok(())
            }
        };
        match &self.joints {
            JointMotion::Signals(signals) => {
                for (name, signal) in signals {
                    let field = format!("joints.{name}");
                    let j = joint(name, field.clone())?;
                    signal.check(&field)?;
                    within(signal.range(), j.limits, field)?;
                }
            }
            JointMotion::Poses(poses) => {
                if poses.is_empty() {
                    return Err((
                        "joints".into(),
                        "a pose list needs at least one pose".into(),
                    ));
                }
                for (i, pose) in poses.iter().enumerate() {
                    for (name, &angle) in &pose.q {
                        let field = format!("joints[{i}].q.{name}");
                        let j = joint(name, field.clone())?;
                        if !angle.is_finite() {
                            return Err((field, "must be finite".into()));
                        }
                        within((angle, angle), j.limits, field)?;
                    }
                    if !(pose.hold.is_finite() && pose.hold >= 0.0) {
                        return Err((
                            format!("joints[{i}].hold"),
                            "must be zero or positive".into(),
                        ));
                    }
                    if !(pose.move_time.is_finite() && pose.move_time >= 0.0) {
                        return Err((
                            format!("joints[{i}].move_time"),
                            "must be zero or positive".into(),
                        ));
                    }
                }
            }
            JointMotion::Follow { frozen } => {
                for (i, name) in frozen.iter().enumerate() {
                    joint(name, format!("joints.frozen[{i}]"))?;
                }
                if self.target.is_none() {
                    return Err(("target".into(), "a Follow scenario needs a target".into()));
                }
                if self.joints.frozen(robot).iter().all(|&f| f) {
                    return Err((
                        "joints.frozen".into(),
                        format!(
                            "freezes every joint ({}): nothing is left to steer with",
                            robot.joint_names().join(", ")
                        ),
                    ));
                }
            }
        }
        if let Some(target) = &self.target {
            positive(target.radius, "target.radius")?;
            if target.radius > MAX_TARGET_M {
                return Err((
                    "target.radius".into(),
                    format!("must be at most {MAX_TARGET_M} m, got {}", target.radius),
                ));
            }
            for (signal, field) in [
                (&target.x, "target.x"),
                (&target.y, "target.y"),
                (&target.z, "target.z"),
            ] {
                signal.check(field)?;
                let (lo, hi) = signal.range();
                if lo < -MAX_TARGET_M || hi > MAX_TARGET_M {
                    return Err((
                        field.into(),
                        format!(
                            "the target must stay within {MAX_TARGET_M} m of joint1, goes to [{lo}, {hi}]"
                        ),
                    ));
                }
            }
        }
        for (i, name) in self.estimate.iter().enumerate() {
            joint(name, format!("estimate[{i}]"))?;
        }
        Ok(())
    }

    /// The fixed physics timestep (s).
    pub fn timestep(&self) -> f64 {
        1.0 / self.physics_hz
    }

    /// Number of physics steps in `duration` sim seconds.
    pub fn steps_for(&self, duration: f64) -> u64 {
        (duration * self.physics_hz).round().max(0.0) as u64
    }

    /// Physics steps between two captured frame pairs (at least 1).
    pub fn steps_per_capture(&self) -> u64 {
        (self.physics_hz / self.capture_hz).round().max(1.0) as u64
    }

    /// Whether vision estimates the joint named `joint`: the named ones, or all when it names none.
    pub fn estimates(&self, joint: &str) -> bool {
        self.estimate.is_empty() || self.estimate.iter().any(|n| n == joint)
    }

    /// Whether the joints are commanded by the control stage rather than by the scenario.
    pub fn is_controlled(&self) -> bool {
        matches!(self.joints, JointMotion::Follow { .. })
    }
}

/// Scenario joint motion resolved against a robot's joint order, ready to evaluate every step.
#[derive(Clone, Debug)]
pub struct JointSchedule {
    kind: ScheduleKind,
    joint_count: usize,
}

#[derive(Clone, Debug)]
enum ScheduleKind {
    Signals(Vec<Option<Signal>>),
    Poses(Vec<(Vec<f64>, f64, f64)>),
    Follow,
}

impl JointSchedule {
    /// Resolves joint names to indices of `robot`'s joints. The scenario must have been validated
    /// against the same robot.
    pub fn new(scenario: &Scenario, robot: &RobotDescription) -> Self {
        let n = robot.joints.len();
        let kind = match &scenario.joints {
            JointMotion::Signals(map) => ScheduleKind::Signals(
                robot
                    .joints
                    .iter()
                    .map(|j| map.get(&j.name).cloned())
                    .collect(),
            ),
            JointMotion::Poses(poses) => ScheduleKind::Poses(
                poses
                    .iter()
                    .map(|p| {
                        let q = robot
                            .joints
                            .iter()
                            .map(|j| p.q.get(&j.name).copied().unwrap_or(0.0))
                            .collect();
                        (q, p.move_time, p.hold)
                    })
                    .collect(),
            ),
            JointMotion::Follow { .. } => ScheduleKind::Follow,
        };
        Self {
            kind,
            joint_count: n,
        }
    }

    /// The commanded angles and rates at time `t`, or `None` when the control stage commands.
    pub fn command(&self, t: f64) -> Option<(Vec<f64>, Vec<f64>)> {
        match &self.kind {
            ScheduleKind::Signals(signals) => Some(
                signals
                    .iter()
                    .map(|s| s.as_ref().map_or((0.0, 0.0), |s| (s.value(t), s.rate(t))))
                    .unzip(),
            ),
            ScheduleKind::Poses(poses) => {
                let mut previous = vec![0.0; self.joint_count];
                let mut start = 0.0;
                for (q, move_time, hold) in poses {
                    let moved = start + move_time;
                    if t < moved {
                        let s = (t - start) / move_time;
                        // Smoothstep: zero speed at both ends.
                        let w = s * s * (3.0 - 2.0 * s);
                        let dw = 6.0 * s * (1.0 - s) / move_time;
                        return Some(
                            previous
                                .iter()
                                .zip(q)
                                .map(|(a, b)| (a + (b - a) * w, (b - a) * dw))
                                .unzip(),
                        );
                    }
                    previous.clone_from(q);
                    start = moved + hold;
                    if t < start {
                        break;
                    }
                }
                Some((previous, vec![0.0; self.joint_count]))
            }
            ScheduleKind::Follow => None,
        }
    }

    /// For a pose sequence: the index of the pose being held at `t`, once it has been reached and
    /// held for at least `settle` seconds; `None` while moving, settling, or for other motions.
    pub fn settled_pose(&self, t: f64, settle: f64) -> Option<usize> {
        let ScheduleKind::Poses(poses) = &self.kind else {
            return None;
        };
        let mut start = 0.0;
        for (i, (_, move_time, hold)) in poses.iter().enumerate() {
            let reached = start + move_time;
            let end = reached + hold;
            if t >= reached + settle && t < end {
                return Some(i);
            }
            start = end;
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI, TAU};

    fn robot() -> RobotDescription {
        RobotDescription::default_robot()
    }

    #[test]
    fn every_built_in_scenario_is_valid() {
        for (name, _) in BUILT_IN {
            let s = Scenario::resolve(name, &robot()).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(&s.name, name);
        }
    }

    #[test]
    fn vision1_signals_are_spec() {
        let s = Scenario::resolve("vision1", &robot()).unwrap();
        let schedule = JointSchedule::new(&s, &robot());
        let t = 3.7;
        let (q, _) = schedule.command(t).unwrap();
        let expected = [
            0.0,
            FRAC_PI_2 * (PI * t / 15.0).sin(),
            FRAC_PI_2 * (PI * t / 20.0).sin(),
            FRAC_PI_2 * (PI * t / 18.0).sin(),
        ];
        for (a, b) in q.iter().zip(expected) {
            approx::assert_abs_diff_eq!(*a, b, epsilon = 1e-12);
        }
    }

    #[test]
    fn target_is_spec() {
        let s = Scenario::resolve("ik-follow", &robot()).unwrap();
        let target = s.target.unwrap();
        let t = 5.3;
        let p = target.position(t);
        approx::assert_abs_diff_eq!(p[0], 3.0 * (PI * t / 20.0).cos(), epsilon = 1e-12);
        approx::assert_abs_diff_eq!(p[1], 4.0 * (PI * t / 14.0).sin() + 0.5, epsilon = 1e-12);
        approx::assert_abs_diff_eq!(p[2], (PI * t / 18.0).sin() + 4.5, epsilon = 1e-12);
    }

    #[test]
    fn signal_rate_is_the_derivative() {
        let s = Signal::Sine {
            amplitude: 1.3,
            period: 7.0,
            phase: 0.4,
            offset: 0.2,
        };
        let h = 1e-6;
        let numeric = (s.value(2.0 + h) - s.value(2.0 - h)) / (2.0 * h);
        approx::assert_abs_diff_eq!(s.rate(2.0), numeric, epsilon = 1e-8);
    }

    /// The numeric derivative of `s` at `t`.
    fn numeric_rate(s: &Signal, t: f64) -> f64 {
        let h = 1e-6;
        (s.value(t + h) - s.value(t - h)) / (2.0 * h)
    }

    #[test]
    fn a_sum_of_sines_is_the_sum_and_its_rate_the_derivative() {
        let s = Signal::Sines {
            terms: vec![
                SineTerm {
                    amplitude: 0.5,
                    period: 7.0,
                    phase: 0.3,
                },
                SineTerm {
                    amplitude: -0.2,
                    period: 2.5,
                    phase: 0.0,
                },
            ],
            offset: 0.1,
        };
        for t in [0.0, 1.3, 4.7, 11.0] {
            let expected = 0.1 + 0.5 * (TAU * t / 7.0 + 0.3).sin() - 0.2 * (TAU * t / 2.5).sin();
            approx::assert_abs_diff_eq!(s.value(t), expected, epsilon = 1e-12);
            approx::assert_abs_diff_eq!(s.rate(t), numeric_rate(&s, t), epsilon = 1e-7);
        }
        assert_eq!(s.range(), (0.1 - 0.7, 0.1 + 0.7));
    }

    #[test]
    fn a_triangle_wave_climbs_and_falls_at_a_constant_speed() {
        let s = Signal::Triangle {
            amplitude: 2.0,
            period: 8.0,
            phase: 0.0,
            offset: 1.0,
        };
        // Like the sine: offset at 0, peak at a quarter period, trough at three quarters.
        for (t, v) in [
            (0.0, 1.0),
            (2.0, 3.0),
            (4.0, 1.0),
            (6.0, -1.0),
            (8.0, 1.0),
            (1.0, 2.0),
        ] {
            approx::assert_abs_diff_eq!(s.value(t), v, epsilon = 1e-12);
        }
        // 4 amplitude / period, up then down.
        approx::assert_abs_diff_eq!(s.rate(0.5), 1.0, epsilon = 1e-12);
        approx::assert_abs_diff_eq!(s.rate(3.0), -1.0, epsilon = 1e-12);
        approx::assert_abs_diff_eq!(s.rate(7.5), 1.0, epsilon = 1e-12);
        for t in [0.3, 2.9, 5.1, 6.6] {
            approx::assert_abs_diff_eq!(s.rate(t), numeric_rate(&s, t), epsilon = 1e-6);
        }
        assert_eq!(s.range(), (-1.0, 3.0));
    }

    #[test]
    fn waypoints_are_joined_smoothly_without_overshoot() {
        let points = vec![(1.0, 0.0), (2.0, 1.0), (4.0, 1.5), (5.0, -0.5), (7.0, -0.5)];
        let s = Signal::Waypoints(points.clone());
        for &(t, v) in &points {
            approx::assert_abs_diff_eq!(s.value(t), v, epsilon = 1e-12);
        }
        // Held before and after, at zero speed; zero speed at a turn and on a flat stretch.
        assert_eq!((s.value(0.0), s.rate(0.0)), (0.0, 0.0));
        assert_eq!((s.value(9.0), s.rate(9.0)), (-0.5, 0.0));
        approx::assert_abs_diff_eq!(s.rate(4.0), 0.0, epsilon = 1e-12);
        approx::assert_abs_diff_eq!(s.rate(1.0 + 1e-9), 0.0, epsilon = 1e-6);
        for k in 0..600 {
            let t = 1.0 + k as f64 * 0.01;
            // The rate is the derivative, continuous across the waypoints.
            approx::assert_abs_diff_eq!(s.rate(t), numeric_rate(&s, t), epsilon = 1e-5);
            // Never outside the two waypoints it lies between (monotone pieces).
            let i = points
                .partition_point(|p| p.0 <= t)
                .clamp(1, points.len() - 1);
            let (a, b) = (points[i - 1].1, points[i].1);
            let v = s.value(t);
            assert!(v >= a.min(b) - 1e-12 && v <= a.max(b) + 1e-12, "{t}: {v}");
        }
        assert_eq!(s.range(), (-0.5, 1.5));
    }

    #[test]
    fn new_signal_kinds_parse_and_bad_ones_give_clear_errors() {
        let r = robot();
        let ok = r#"(name: "x", duration: 1.0, joints: Signals({
            "joint1": Sines(terms: [(amplitude: 0.5, period: 3.0), (amplitude: 0.2, period: 1.0, phase: 1.0)]),
            "joint3": Triangle(amplitude: 0.7, period: 4.0),
            "joint4": Waypoints([(0.0, 0.0), (1.0, 0.5), (3.0, -0.2)]),
        }))"#;
        Scenario::parse(ok, Path::new("x.ron"), &r).unwrap();
        for (text, field) in [
            (r#"Waypoints([(1.0, 0.0), (1.0, 0.5)])"#, "joints.joint3[1]"),
            (r#"Waypoints([])"#, "joints.joint3"),
            (r#"Sines(terms: [])"#, "joints.joint3.terms"),
            (
                r#"Sines(terms: [(amplitude: 0.1, period: -2.0)])"#,
                "joints.joint3.terms[0].period",
            ),
            (
                r#"Triangle(amplitude: 0.5, period: 0.0)"#,
                "joints.joint3.period",
            ),
            (r#"Triangle(amplitude: 2.0, period: 3.0)"#, "joints.joint3"),
            (
                r#"Sines(terms: [(amplitude: 1.0, period: 2.0), (amplitude: 1.0, period: 3.0)])"#,
                "joints.joint3",
            ),
            (r#"Waypoints([(0.0, 0.0), (1.0, 2.0)])"#, "joints.joint3"),
        ] {
            let scenario =
                format!(r#"(name: "x", duration: 1.0, joints: Signals({{"joint3": {text}}}))"#);
            let err = Scenario::parse(&scenario, Path::new("x.ron"), &r)
                .unwrap_err()
                .to_string();
            assert!(err.contains(&format!("`{field}`")), "{text}: {err}");
        }
    }

    #[test]
    fn poses_are_reached_held_and_reported_settled() {
        let text = r#"(name: "p", duration: 20.0, joints: Poses([
            (q: {"joint1": 1.0}, move_time: 2.0, hold: 3.0),
            (q: {"joint3": -0.5}, move_time: 1.0, hold: 4.0),
        ]))"#;
        let s = Scenario::parse(text, Path::new("p.ron"), &robot()).unwrap();
        let schedule = JointSchedule::new(&s, &robot());
        assert_eq!(schedule.command(0.0).unwrap().0, vec![0.0; 4]);
        assert_eq!(schedule.command(1.0).unwrap().0[0], 0.5);
        assert_eq!(schedule.command(3.0).unwrap().0, vec![1.0, 0.0, 0.0, 0.0]);
        assert_eq!(schedule.command(9.0).unwrap().0, vec![0.0, 0.0, -0.5, 0.0]);
        assert_eq!(schedule.command(50.0).unwrap().0, vec![0.0, 0.0, -0.5, 0.0]);
        assert_eq!(schedule.settled_pose(2.5, 1.0), None);
        assert_eq!(schedule.settled_pose(3.5, 1.0), Some(0));
        assert_eq!(schedule.settled_pose(7.5, 1.0), Some(1));
        assert_eq!(schedule.settled_pose(10.5, 1.0), None);
    }

    #[test]
    fn bad_scenarios_give_clear_errors() {
        let r = robot();
        let err = Scenario::resolve("no-such-scenario", &r)
            .unwrap_err()
            .to_string();
        assert!(err.contains("vision1"), "{err}");

        let unknown_field = r#"(name: "x", duration: 1.0, joints: Signals({}), speed: 2.0)"#;
        let err = Scenario::parse(unknown_field, Path::new("x.ron"), &r)
            .unwrap_err()
            .to_string();
        assert!(err.starts_with("x.ron:1:"), "{err}");
        assert!(err.contains("speed"), "{err}");

        let bad_joint = r#"(name: "x", duration: 1.0, joints: Signals({"joint9": Constant(0.0)}))"#;
        let err = Scenario::parse(bad_joint, Path::new("x.ron"), &r)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("joints.joint9") && err.contains("no joint"),
            "{err}"
        );

        let beyond = r#"(name: "x", duration: 1.0, joints: Signals({"joint2": Sine(amplitude: 2.0, period: 3.0)}))"#;
        let err = Scenario::parse(beyond, Path::new("x.ron"), &r)
            .unwrap_err()
            .to_string();
        assert!(err.contains("limits"), "{err}");

        let zero_period = r#"(name: "x", duration: 1.0, joints: Signals({"joint2": Sine(amplitude: 1.0, period: 0.0)}))"#;
        let err = Scenario::parse(zero_period, Path::new("x.ron"), &r)
            .unwrap_err()
            .to_string();
        assert!(err.contains("joints.joint2.period"), "{err}");

        let negative = r#"(name: "x", duration: -1.0, joints: Signals({}))"#;
        let err = Scenario::parse(negative, Path::new("x.ron"), &r)
            .unwrap_err()
            .to_string();
        assert!(err.contains("`duration`"), "{err}");
    }
}
