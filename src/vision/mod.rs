//! Vision maths on camera images and camera models. Pure: no Bevy.

pub mod camera;
pub mod segment;
pub mod sphere;

pub use camera::{CameraCalibration, CameraSpec, SphereImage};
pub use segment::{Blob, PaletteColour, Region, SegmentOptions, Segmenter};
