//! ECS glue: the arm's entities, the stages' systems and the scene, as plugins around the pure
//! maths. [`crate::app::ArmsightPlugin`] puts them together.

pub mod arm;
pub mod capture;
pub mod clock;
pub mod control;
pub mod drive;
pub mod frame;
pub mod light;
pub mod model;
pub mod perception;
pub mod physics;
pub mod record;
pub mod restart;
pub mod timing;
pub mod visuals;

pub use clock::SimClock;
pub use model::{ActiveScenario, RobotModel};
