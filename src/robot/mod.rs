//! The robot: its description as data, and its kinematics. Pure maths, no Bevy.

pub mod description;
pub mod kinematics;
pub mod query;
pub mod reach;
pub mod trig;

pub use description::{DescriptionError, RobotDescription};
pub use kinematics::{ArmPose, IkOptions, IkSolution, Kinematics, LinkPoint};
pub use reach::{REACH_TOLERANCE_M, Reach, is_reachable};
