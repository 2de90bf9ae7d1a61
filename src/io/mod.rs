//! Layer 4 (io): files and formats. Calibration files now; truth files and reports as they come.

pub mod calib;
pub mod corners;
pub mod hand_eye;
pub mod poses;
pub mod truth;
