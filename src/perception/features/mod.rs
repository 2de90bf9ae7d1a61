//! SURF-style features, found inside regions of interest, and their stereo matching.

pub mod gaussian;
pub mod integral;
pub mod matching;
pub mod pipeline;
pub mod refine;
pub mod surf;

pub use integral::{IntegralImage, PixelRect};
pub use surf::{detect_and_describe, Keypoint, SecondDerivatives, SurfConfig};
