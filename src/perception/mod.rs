//! Layer 2: perception. Images now; features, matching, detection and object localisation in
//! later issues. Uses only the geometry layer.

pub mod color;
pub mod detect;
pub mod features;
pub mod image;
