//! Layer 4 (sim): the ground-truth stereo scene renderer.
//!
//! A scene is drawn from a [`SceneConfig`] and a seed: a table whose top is the plane z = 0 of a
//! z-up world, a floor at `floor_z_m` and the walls of a room, a left camera placed at a random
//! distance, tilt, azimuth and roll around a look-at point, the right camera placed by the rig
//! (`right_from_left`, non-parallel and imperfect like real rigs), a distant light, and objects
//! (cylinders, cones, cubes and distractors) standing on the table without interpenetrating.
//! Both views are ray cast with parry3d-f64 through each camera's own pixel rays, so the lens
//! distortion of the images is exactly the calibration's; shading is Lambert with shadows over
//! procedural textures evaluated in surface coordinates (both cameras see the same texture).
//!
//! Everything is deterministic: the same config and seed give byte-identical images and truth,
//! whatever the number of rayon threads.
//!
//! Outputs ([`render_scene`], [`write_scene`]): `left.png`, `right.png` (8-bit RGB), `rig.toml`
//! (project rig format), `truth.json` (schema in [`crate::io::truth`]), and optionally
//! `depth_left.pfm` / `depth_right.pfm` (f32 metres along each camera's z axis, NaN where
//! nothing was hit) and `labels_left.png` / `labels_right.png` (8-bit object index + 1,
//! 0 = table, floor, walls, backdrop).
//!
//! Frames: world z up; object frames have their origin at the centre of the base on the table
//! and z along the axis (see [`shapes`]); camera optical frames x right, y down, z forward.

pub mod compose;
pub mod config;
pub mod dataset;
pub mod layout;
pub mod output;
pub mod render;
pub mod shapes;
pub mod texture;

use std::path::PathBuf;

pub use config::{
    CameraConfig, CountRange, CubeClassConfig, DistractorConfig, DistractorKind, LightingConfig,
    MountingError, ObjectsConfig, Range, RigConfig, RoundClassConfig, SceneConfig, SensorConfig,
    TableConfig, TextureConfig,
};
pub use output::{read_pfm, write_pfm, write_scene, WriteOptions};
pub use render::{render_scene, RenderedScene, RenderedView, Renderer};
pub use texture::{TableTextureKind, TextureKind};

use crate::io::calib::CalibError;
use crate::io::truth::TruthError;

/// Name of the rig file written beside `truth.json` (its `rig_file`).
pub const RIG_FILE: &str = "rig.toml";
/// Name of the truth file.
pub const TRUTH_FILE: &str = "truth.json";

/// Why a scene could not be configured, drawn or written.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("{}: cannot {action}: {cause}", path.display())]
    Io {
        path: PathBuf,
        action: &'static str,
        /// Not a `source()`: the message already carries it (printed once either way).
        cause: std::io::Error,
    },
    #[error("{}: not a valid scene config: {message}", path.display())]
    Syntax { path: PathBuf, message: String },
    #[error("{}: field `{field}`: {problem}", path.display())]
    Config {
        path: PathBuf,
        field: String,
        problem: String,
    },
    #[error("{}: seed {seed}: no layout found in {attempts} attempts: {problem}", path.display())]
    Layout {
        path: PathBuf,
        seed: u64,
        attempts: u32,
        problem: String,
    },
    #[error(transparent)]
    Rig(#[from] CalibError),
    #[error(transparent)]
    Truth(#[from] TruthError),
    #[error("{}: cannot write image: {message}", path.display())]
    Image { path: PathBuf, message: String },
    #[error("{}: not a valid PFM file: {message}", path.display())]
    Pfm { path: PathBuf, message: String },
}
