//! Vision maths on camera images and camera models. Pure: no Bevy.

pub mod camera;

pub use camera::{CameraCalibration, CameraSpec};
