//! The robot description: links, joints, markers and the end effector, as data.
//!
//! Loaded from a RON file (`assets/robots/*.ron`) with serde and validated, so that every robot number
//! lives in that file and nowhere else. Every error names the file, the field and the reason.

use std::collections::HashSet;
use std::fmt;
use std::path::Path;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::data_file::{DataFileError, parse_ron, read_text};

/// The robot description shipped with the project (the assignment's `ivr2021`), embedded so that the core path
/// needs no file system (the browser build has none).
pub const DEFAULT_ROBOT_RON: &str = include_str!("../../assets/robots/ivr2021.ron");

/// The name under which [`DEFAULT_ROBOT_RON`] is reported in errors.
pub const DEFAULT_ROBOT_NAME: &str = "assets/robots/ivr2021.ron";

/// An RGB colour, each channel in `0..=1`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Rgb(pub f64, pub f64, pub f64);

impl Rgb {
    /// The channels as an array.
    pub fn to_array(self) -> [f64; 3] {
        [self.0, self.1, self.2]
    }
}

/// A rigid link: a frame, a solid cylinder along its z axis (which may have zero length) and a mass.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkDescription {
    /// Unique name; joints and markers refer to it.
    pub name: String,
    /// Length of the cylinder along the frame's +z, from the frame origin (m). Zero: no visible body.
    pub length: f64,
    /// Radius of the cylinder (m).
    pub radius: f64,
    /// Mass (kg).
    pub mass: f64,
    /// Visual colour.
    pub colour: Rgb,
}

impl LinkDescription {
    /// Centre of mass in the link frame: the middle of the cylinder.
    pub fn centre_of_mass(&self) -> Vector3<f64> {
        Vector3::new(0.0, 0.0, self.length / 2.0)
    }

    /// Principal moments of inertia about the centre of mass (kg m^2), of a solid cylinder along z.
    pub fn principal_inertia(&self) -> Vector3<f64> {
        let r2 = self.radius * self.radius;
        let side = self.mass * (3.0 * r2 + self.length * self.length) / 12.0;
        Vector3::new(side, side, self.mass * r2 / 2.0)
    }
}

/// A revolute joint between two links.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointDescription {
    /// Unique name, e.g. `joint1`.
    pub name: String,
    /// The link the joint is mounted on.
    pub parent: String,
    /// The link the joint turns; its frame sits at the joint.
    pub child: String,
    /// Unit rotation axis, in the parent frame (and the child frame, which coincide at angle 0).
    pub axis: (f64, f64, f64),
    /// Position of the joint in the parent frame (m).
    pub origin: (f64, f64, f64),
    /// Lower and upper angle limits (rad).
    pub limits: (f64, f64),
    /// Largest torque the joint's motor applies (N m).
    pub effort: f64,
    /// Largest joint speed (rad/s).
    pub velocity: f64,
}

impl JointDescription {
    /// The axis as a vector.
    pub fn axis_vector(&self) -> Vector3<f64> {
        Vector3::new(self.axis.0, self.axis.1, self.axis.2)
    }

    /// The origin as a vector.
    pub fn origin_vector(&self) -> Vector3<f64> {
        Vector3::new(self.origin.0, self.origin.1, self.origin.2)
    }

    /// Clamps an angle into this joint's limits.
    pub fn clamp(&self, angle: f64) -> f64 {
        angle.clamp(self.limits.0, self.limits.1)
    }
}

/// A coloured marker sphere riding on a link.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MarkerDescription {
    /// Unique name, also its colour's name (`green`, `yellow`, `blue`, `red`).
    pub name: String,
    /// The link the marker rides on.
    pub frame: String,
    /// Sphere radius (m).
    pub radius: f64,
    /// Sphere colour.
    pub colour: Rgb,
    /// Position of the sphere's centre in the link frame (m), including any raise above the joint.
    pub offset: (f64, f64, f64),
}

impl MarkerDescription {
    /// The offset as a vector.
    pub fn offset_vector(&self) -> Vector3<f64> {
        Vector3::new(self.offset.0, self.offset.1, self.offset.2)
    }
}

/// The point of the arm that control steers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EndEffectorDescription {
    /// The link it rides on.
    pub frame: String,
    /// Its position in that link's frame (m).
    pub offset: (f64, f64, f64),
}

impl EndEffectorDescription {
    /// The offset as a vector.
    pub fn offset_vector(&self) -> Vector3<f64> {
        Vector3::new(self.offset.0, self.offset.1, self.offset.2)
    }
}

/// Gains of the joint position motors (the role Gazebo's joint controllers played).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorGains {
    /// Stiffness of the position spring (1/s^2: the motors are acceleration based).
    pub stiffness: f64,
    /// Damping of the velocity error (1/s).
    pub damping: f64,
}

/// A whole robot: links joined by revolute joints into a tree rooted at `root`, plus markers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotDescription {
    /// The robot's name, e.g. `ivr2021`.
    pub name: String,
    /// The link fixed to the world.
    pub root: String,
    /// Where the root link's frame sits in the world (m).
    pub root_origin: (f64, f64, f64),
    /// All links, the root included.
    pub links: Vec<LinkDescription>,
    /// The joints; each joint's parent link must be the root or the child of an earlier joint.
    pub joints: Vec<JointDescription>,
    /// The marker spheres the cameras look for.
    pub markers: Vec<MarkerDescription>,
    /// The steered point.
    pub end_effector: EndEffectorDescription,
    /// Gains of every joint's position motor.
    pub motor: MotorGains,
}

/// Why a robot description could not be used.
pub type DescriptionError = DataFileError;

impl RobotDescription {
    /// Loads and validates a description file.
    pub fn load(path: &Path) -> Result<Self, DescriptionError> {
        Self::parse(&read_text(path)?, path)
    }

    /// The robot shipped with the project (the assignment's `ivr2021`).
    pub fn default_robot() -> Self {
        Self::parse(DEFAULT_ROBOT_RON, Path::new(DEFAULT_ROBOT_NAME))
            .expect("the embedded default robot description is valid (checked by tests)")
    }

    /// Parses and validates description text; `file` names it in errors.
    pub fn parse(text: &str, file: &Path) -> Result<Self, DescriptionError> {
        let description: Self = parse_ron(text, file)?;
        description.validate(file)?;
        Ok(description)
    }

    /// Checks every number and every reference; the first problem found is returned.
    pub fn validate(&self, file: &Path) -> Result<(), DescriptionError> {
        let invalid = |field: String, reason: String| DescriptionError::Invalid {
            file: file.to_path_buf(),
            field,
            reason,
        };
        if self.name.trim().is_empty() {
            return Err(invalid("name".into(), "must not be empty".into()));
        }
        check_finite3(self.root_origin, "root_origin").map_err(|(f, r)| invalid(f, r))?;

        let mut link_names = HashSet::new();
        for (i, link) in self.links.iter().enumerate() {
            let at = |f: &str| format!("links[{i}].{f}");
            if link.name.trim().is_empty() {
                return Err(invalid(at("name"), "must not be empty".into()));
            }
            if !link_names.insert(link.name.as_str()) {
                return Err(invalid(
                    at("name"),
                    format!("duplicate link name `{}`", link.name),
                ));
            }
            check_non_negative(link.length, &at("length")).map_err(|(f, r)| invalid(f, r))?;
            check_non_negative(link.radius, &at("radius")).map_err(|(f, r)| invalid(f, r))?;
            if !(link.mass.is_finite() && link.mass > 0.0) {
                return Err(invalid(
                    at("mass"),
                    format!("must be positive, got {}", link.mass),
                ));
            }
            if link.radius == 0.0 && link.length == 0.0 {
                return Err(invalid(
                    at("radius"),
                    "a link needs a radius or a length, to have an inertia".into(),
                ));
            }
            check_colour(link.colour, &at("colour")).map_err(|(f, r)| invalid(f, r))?;
        }
        if !link_names.contains(self.root.as_str()) {
            return Err(invalid(
                "root".into(),
                format!("no link named `{}`", self.root),
            ));
        }

        // Links reachable so far from the root, in joint order.
        let mut attached: HashSet<&str> = HashSet::from([self.root.as_str()]);
        let mut joint_names = HashSet::new();
        for (i, joint) in self.joints.iter().enumerate() {
            let at = |f: &str| format!("joints[{i}].{f}");
            if joint.name.trim().is_empty() {
                return Err(invalid(at("name"), "must not be empty".into()));
            }
            if !joint_names.insert(joint.name.as_str()) {
                return Err(invalid(
                    at("name"),
                    format!("duplicate joint name `{}`", joint.name),
                ));
            }
            if !link_names.contains(joint.parent.as_str()) {
                return Err(invalid(
                    at("parent"),
                    format!("no link named `{}`", joint.parent),
                ));
            }
            if !attached.contains(joint.parent.as_str()) {
                return Err(invalid(
                    at("parent"),
                    format!(
                        "link `{}` is not attached to the root by an earlier joint",
                        joint.parent
                    ),
                ));
            }
            if !link_names.contains(joint.child.as_str()) {
                return Err(invalid(
                    at("child"),
                    format!("no link named `{}`", joint.child),
                ));
            }
            if attached.contains(joint.child.as_str()) {
                return Err(invalid(
                    at("child"),
                    format!(
                        "link `{}` already has a parent (or is the root)",
                        joint.child
                    ),
                ));
            }
            attached.insert(joint.child.as_str());
            check_finite3(joint.axis, &at("axis")).map_err(|(f, r)| invalid(f, r))?;
            let norm = joint.axis_vector().norm();
            if (norm - 1.0).abs() > 1e-9 {
                return Err(invalid(
                    at("axis"),
                    format!("must be a unit vector, its length is {norm}"),
                ));
            }
            check_finite3(joint.origin, &at("origin")).map_err(|(f, r)| invalid(f, r))?;
            let (lo, hi) = joint.limits;
            if !(lo.is_finite() && hi.is_finite()) {
                return Err(invalid(at("limits"), "must be finite".into()));
            }
            if lo > hi {
                return Err(invalid(
                    at("limits"),
                    format!("min {lo} is greater than max {hi}"),
                ));
            }
            if !(joint.effort.is_finite() && joint.effort > 0.0) {
                return Err(invalid(
                    at("effort"),
                    format!("must be positive, got {}", joint.effort),
                ));
            }
            if !(joint.velocity.is_finite() && joint.velocity > 0.0) {
                return Err(invalid(
                    at("velocity"),
                    format!("must be positive, got {}", joint.velocity),
                ));
            }
        }
        if let Some(loose) = self
            .links
            .iter()
            .find(|l| !attached.contains(l.name.as_str()))
        {
            return Err(invalid(
                "links".into(),
                format!(
                    "link `{}` is not attached to the root by any joint",
                    loose.name
                ),
            ));
        }

        let mut marker_names = HashSet::new();
        for (i, marker) in self.markers.iter().enumerate() {
            let at = |f: &str| format!("markers[{i}].{f}");
            if !marker_names.insert(marker.name.as_str()) {
                return Err(invalid(
                    at("name"),
                    format!("duplicate marker name `{}`", marker.name),
                ));
            }
            if !link_names.contains(marker.frame.as_str()) {
                return Err(invalid(
                    at("frame"),
                    format!("no link named `{}`", marker.frame),
                ));
            }
            if !(marker.radius.is_finite() && marker.radius > 0.0) {
                return Err(invalid(
                    at("radius"),
                    format!("must be positive, got {}", marker.radius),
                ));
            }
            check_colour(marker.colour, &at("colour")).map_err(|(f, r)| invalid(f, r))?;
            check_finite3(marker.offset, &at("offset")).map_err(|(f, r)| invalid(f, r))?;
        }
        if !link_names.contains(self.end_effector.frame.as_str()) {
            return Err(invalid(
                "end_effector.frame".into(),
                format!("no link named `{}`", self.end_effector.frame),
            ));
        }
        check_finite3(self.end_effector.offset, "end_effector.offset")
            .map_err(|(f, r)| invalid(f, r))?;
        for (value, field) in [
            (self.motor.stiffness, "motor.stiffness"),
            (self.motor.damping, "motor.damping"),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(invalid(
                    field.into(),
                    format!("must be zero or positive, got {value}"),
                ));
            }
        }
        Ok(())
    }

    /// The index of the link with this name.
    pub fn link_index(&self, name: &str) -> Option<usize> {
        self.links.iter().position(|l| l.name == name)
    }

    /// The index of the joint with this name.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// The joint names, in order.
    pub fn joint_names(&self) -> Vec<&str> {
        self.joints.iter().map(|j| j.name.as_str()).collect()
    }
}

impl fmt::Display for Rgb {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "({}, {}, {})", self.0, self.1, self.2)
    }
}

/// The largest size or distance a robot file may give (m): far beyond the cameras.
pub const MAX_SIZE_M: f64 = 1000.0;

fn check_finite3(v: (f64, f64, f64), field: &str) -> Result<(), (String, String)> {
    if [v.0, v.1, v.2]
        .iter()
        .all(|c| c.is_finite() && c.abs() <= MAX_SIZE_M)
    {
        Ok(())
    } else {
        Err((
            field.to_string(),
            format!("every component must be finite and at most {MAX_SIZE_M} in size"),
        ))
    }
}

fn check_non_negative(v: f64, field: &str) -> Result<(), (String, String)> {
    if v.is_finite() && (0.0..=MAX_SIZE_M).contains(&v) {
        Ok(())
    } else {
        Err((
            field.to_string(),
            format!("must be from 0 to {MAX_SIZE_M}, got {v}"),
        ))
    }
}

fn check_colour(c: Rgb, field: &str) -> Result<(), (String, String)> {
    if c.to_array().iter().all(|x| (0.0..=1.0).contains(x)) {
        Ok(())
    } else {
        Err((
            field.to_string(),
            format!("each channel must lie in 0..=1, got {c}"),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<RobotDescription, DescriptionError> {
        RobotDescription::parse(text, Path::new("robot.ron"))
    }

    fn default_with(from: &str, to: &str) -> String {
        assert!(
            DEFAULT_ROBOT_RON.contains(from),
            "fixture text `{from}` not found"
        );
        DEFAULT_ROBOT_RON.replacen(from, to, 1)
    }

    fn invalid_field(text: &str) -> (String, String) {
        match parse(text) {
            Err(DescriptionError::Invalid { field, reason, .. }) => (field, reason),
            other => panic!("expected an invalid-field error, got {other:?}"),
        }
    }

    #[test]
    fn default_robot_matches_spec() {
        let robot = RobotDescription::default_robot();
        assert_eq!(robot.name, "ivr2021");
        assert_eq!(
            robot.joint_names(),
            ["joint1", "joint2", "joint3", "joint4"]
        );
        assert_eq!(robot.markers.len(), 4);
        let red = &robot.markers[3];
        assert_eq!((red.name.as_str(), red.radius), ("red", 0.3));
    }

    #[test]
    fn unknown_field_is_named_with_file_and_position() {
        let err = parse(&default_with(
            "root: \"base\",",
            "root: \"base\", colour_mode: 3,",
        ))
        .unwrap_err();
        let text = err.to_string();
        assert!(text.starts_with("robot.ron:"), "{text}");
        assert!(text.contains("colour_mode"), "{text}");
    }

    #[test]
    fn negative_radius_is_rejected() {
        let (field, reason) = invalid_field(&default_with("radius: 0.35", "radius: -0.35"));
        assert_eq!(field, "links[1].radius");
        assert!(reason.contains("-0.35"), "{reason}");
    }

    #[test]
    fn min_limit_above_max_is_rejected() {
        let (field, reason) = invalid_field(&default_with(
            "limits: (-1.5707963267948966, 1.5707963267948966)",
            "limits: (1.6, 1.5)",
        ));
        assert_eq!(field, "joints[1].limits");
        assert!(reason.contains("greater"), "{reason}");
    }

    #[test]
    fn marker_on_missing_frame_is_rejected() {
        let (field, reason) = invalid_field(&default_with(
            "frame: \"sphere0\", radius: 0.6",
            "frame: \"sphere9\", radius: 0.6",
        ));
        assert_eq!(field, "markers[1].frame");
        assert!(reason.contains("sphere9"), "{reason}");
    }

    #[test]
    fn non_unit_axis_is_rejected() {
        let (field, reason) = invalid_field(&default_with(
            "axis: (1.0, 0.0, 0.0)",
            "axis: (1.0, 1.0, 0.0)",
        ));
        assert_eq!(field, "joints[2].axis");
        assert!(reason.contains("unit"), "{reason}");
    }

    #[test]
    fn joint_on_unattached_parent_is_rejected() {
        let (field, _) = invalid_field(&default_with("parent: \"link1\"", "parent: \"link2\""));
        assert_eq!(field, "joints[3].parent");
    }

    #[test]
    fn error_display_names_file_field_and_reason() {
        let err = parse(&default_with("mass: 3.0", "mass: 0.0")).unwrap_err();
        assert_eq!(
            err.to_string(),
            "robot.ron: field `links[3].mass`: must be positive, got 0"
        );
    }

    #[test]
    fn cylinder_inertia_is_textbook() {
        let link = LinkDescription {
            name: "l".into(),
            length: 2.0,
            radius: 0.5,
            mass: 3.0,
            colour: Rgb(0.0, 0.0, 0.0),
        };
        let i = link.principal_inertia();
        approx::assert_relative_eq!(i.x, 3.0 * (3.0 * 0.25 + 4.0) / 12.0);
        approx::assert_relative_eq!(i.z, 3.0 * 0.25 / 2.0);
    }
}
