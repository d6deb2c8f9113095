//! One row made ready for every profile: the link poses true and estimated, the marker centres,
//! the end effector's path.

use std::collections::VecDeque;

use nalgebra::{Isometry3, Point3};

use crate::estimate::{JointEstimate, MarkerDetection};
use crate::report::RecordRow;
use crate::robot::RobotDescription;
use crate::robot::kinematics::Kinematics;

/// End-effector positions the path keeps (5 s at 30 Hz).
const PATH_POINTS: usize = 150;

/// A row with the poses and points the channels draw, world frame.
pub struct Snapshot<'a> {
    /// The row.
    pub row: &'a RecordRow,
    /// Per joint: its child link's pose relative to its parent link, at the true angles.
    pub links: Vec<Isometry3<f64>>,
    /// The same at the estimated angles, when there is an estimate.
    pub estimated_links: Option<Vec<Isometry3<f64>>>,
    /// The root link's pose in the world.
    pub root: Isometry3<f64>,
    /// Joint origins and the end effector, true (the arm's polyline).
    pub arm: Vec<Point3<f64>>,
    /// The same, estimated.
    pub estimated_arm: Option<Vec<Point3<f64>>>,
    /// Marker centres at the true angles.
    pub markers: Vec<Point3<f64>>,
    /// The true end effector's recent path, oldest first.
    pub path: &'a VecDeque<Point3<f64>>,
}

impl Snapshot<'_> {
    /// The estimate, when the row has one.
    pub fn estimate(&self) -> Option<&JointEstimate> {
        self.row.estimate.as_ref()
    }

    /// Per camera, per marker, what was seen (empty without an estimate).
    pub fn detections(&self) -> &[Vec<MarkerDetection>] {
        self.estimate().map_or(&[], |e| e.detections.as_slice())
    }

    /// Marker centres as triangulated from the images, where both cameras saw enough (empty
    /// without an estimate).
    pub fn located_markers(&self) -> &[Option<Point3<f64>>] {
        self.estimate().map_or(&[], |e| e.triangulated.as_slice())
    }

    /// The end effector at the estimated angles: the estimated polyline's end.
    pub fn estimated_end_effector(&self) -> Option<Point3<f64>> {
        self.estimated_arm.as_ref()?.last().copied()
    }

    /// Joint `i`'s estimated angle, where the estimate has one (a joint without a sigma was not
    /// estimated: it holds its configured value).
    pub fn estimated_angle(&self, i: usize) -> Option<f64> {
        let e = self.estimate()?;
        e.sigma.get(i).copied().flatten().map(|_| e.q[i])
    }
}

/// The arm at one set of angles (see [`Snapshots::pose`]).
struct ArmAt {
    links: Vec<Isometry3<f64>>,
    root: Isometry3<f64>,
    arm: Vec<Point3<f64>>,
    markers: Vec<Point3<f64>>,
}

/// Makes snapshots of rows in turn, keeping the end effector's path.
pub struct Snapshots {
    kinematics: Kinematics,
    /// Per joint: (parent link, child link) indices.
    joint_links: Vec<(usize, usize)>,
    root: usize,
    path: VecDeque<Point3<f64>>,
}

impl Snapshots {
    /// For a robot.
    pub fn new(robot: &RobotDescription) -> Self {
        let link = |name: &str| robot.link_index(name).unwrap_or(0);
        Self {
            kinematics: Kinematics::new(robot),
            joint_links: robot
                .joints
                .iter()
                .map(|j| (link(&j.parent), link(&j.child)))
                .collect(),
            root: link(&robot.root),
            path: VecDeque::with_capacity(PATH_POINTS + 1),
        }
    }

    /// At `q`, from one forward kinematics: the poses of each joint's child relative to its
    /// parent, the world pose of the root, the arm's polyline (joint origins, then the end
    /// effector) and the marker centres.
    fn pose(&self, q: &[f64]) -> ArmAt {
        let pose = self.kinematics.forward(q);
        let k = &self.kinematics;
        let mut arm = pose.joint_origins.clone();
        arm.push(k.point(&pose, k.end_effector_point()));
        ArmAt {
            links: self
                .joint_links
                .iter()
                .map(|&(parent, child)| pose.links[parent].inverse() * pose.links[child])
                .collect(),
            root: pose.links[self.root],
            arm,
            markers: k
                .marker_points()
                .iter()
                .map(|&m| k.point(&pose, m))
                .collect(),
        }
    }

    /// The snapshot of the next row.
    pub fn next<'a>(&'a mut self, row: &'a RecordRow) -> Snapshot<'a> {
        self.path.push_back(Point3::from(row.end_effector));
        if self.path.len() > PATH_POINTS {
            self.path.pop_front();
        }
        let truth = self.pose(&row.truth);
        let estimated = row.estimate.as_ref().map(|e| self.pose(&e.q));
        let (estimated_links, estimated_arm) = estimated.map(|e| (e.links, e.arm)).unzip();
        Snapshot {
            row,
            links: truth.links,
            estimated_links,
            root: truth.root,
            arm: truth.arm,
            estimated_arm,
            markers: truth.markers,
            path: &self.path,
        }
    }
}
