//! Layer 2: perception. Images, colour spaces, SURF-style features and stereo matching
//! ([`features`]), object detection and left-right box pairing ([`detect`]); object
//! localisation in a later issue. Uses only the geometry layer.

#[cfg(feature = "opencv")]
pub mod chessboard;
pub mod color;
pub mod cone_surface;
pub mod detect;
pub mod features;
pub mod image;
pub mod locate;
pub mod rim;
pub mod segment;
