//! stereograsp: a stereo grasping controller for mobile manipulators, whose perception core also
//! ranges boats from an unmanned surface vehicle.
//!
//! The modules are layers; a lower layer never imports a higher one (see `ARCHITECTURE.md`):
//! 1. [`geometry`]: cameras, rigs, epipolar geometry, triangulation, transforms;
//! 2. [`perception`]: images, SURF-style features and stereo matching, YOLO detection and box
//!    pairing (later localisation);
//! 3. [`robot`]: URDF models, kinematics (through `k`), IK, collision checks, grasp plans, trajectories;
//! 4. [`io`] (calibration and truth files), [`sim`] (the ground-truth scene renderer) and
//!    [`experiment`] (repeatable experiments);
//! 5. the binary (`src/main.rs`, `src/cli/`).
//!
//! Conventions, written once: camera optical frames are x right, y down, z forward; pixel
//! coordinates are x right, y down with the centre of the top-left pixel at (0, 0); transforms are
//! named `to_from_from`; stereo extrinsics are `right_from_left` (OpenCV's R, T).

pub mod experiment;
pub mod geometry;
pub mod io;
pub mod perception;
pub mod robot;
pub mod sim;
