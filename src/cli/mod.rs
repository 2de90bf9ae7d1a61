//! Subcommands of the `stereograsp` binary. Each lives in its own module with its clap arguments
//! and a `run` function.

pub mod calib;
pub mod calibrate;
pub mod dataset;
pub mod detect;
pub mod experiment;
pub mod features;
pub mod locate;
pub mod render;
pub mod robot;

use std::path::Path;

use anyhow::Context;
use clap::{Parser, Subcommand};

/// Stereo grasping controller for mobile manipulators (and the USV's stereo ranging core).
#[derive(Debug, Parser)]
#[command(name = "stereograsp", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Read, print and convert stereo calibration files (project TOML, OpenCV YAML, ROS
    /// camera_info, Middlebury calib.txt).
    #[command(subcommand)]
    Calib(calib::CalibCommand),
    /// Calibration that reports how good it is: hand-eye (stereo rig from chessboards: later).
    #[command(subcommand)]
    Calibrate(calibrate::CalibrateCommand),
    /// Render a ground-truth stereo scene: left.png, right.png, rig.toml, truth.json.
    Render(render::RenderArgs),
    /// SURF-style features inside regions of interest, matched under the epipolar constraint
    /// (or by brute force) and refined to sub-pixel.
    Features(features::FeaturesArgs),
    /// YOLO detection (ONNX Runtime) in one image, or paired detections in a stereo pair.
    Detect(detect::DetectArgs),
    /// Detector training data: rendered, domain-randomised scenes in YOLO format.
    #[command(subcommand)]
    Dataset(dataset::DatasetCommand),
    /// Repeatable experiments that write tables of figures.
    #[command(subcommand)]
    Experiment(experiment::ExperimentCommand),
    /// Locate objects in a stereo pair: detection, pairing, SURF matching, triangulation and
    /// RANSAC shape fits; grasp points with covariances as JSON.
    Locate(locate::LocateArgs),
    /// Forward kinematics of a URDF: every link's pose as JSON.
    Fk(robot::FkArgs),
    /// Inverse kinematics of a URDF chain: joint values that put a link at a pose, as JSON.
    Ik(robot::IkArgs),
    /// Plan a grasp of a located object: a collision-checked, time-parameterised trajectory.
    Plan(robot::PlanArgs),
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Calib(c) => calib::run(c),
        Command::Calibrate(c) => calibrate::run(c),
        Command::Render(a) => render::run(a),
        Command::Experiment(c) => experiment::run(c),
        Command::Dataset(c) => dataset::run(c),
        Command::Detect(a) => detect::run(a),
        Command::Fk(a) => robot::run_fk(a),
        Command::Ik(a) => robot::run_ik(a),
        Command::Plan(a) => robot::run_plan(a),
        Command::Features(a) => features::run(a),
        Command::Locate(a) => locate::run(a),
    }
}

/// Creates the folder a file will be written into (nothing for a bare file name).
pub fn create_parent(path: &Path) -> anyhow::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating folder {}", dir.display()))?;
    }
    Ok(())
}

/// Writes a text file, creating its folder.
pub fn write_file(path: &Path, text: &str) -> anyhow::Result<()> {
    create_parent(path)?;
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

/// `WIDTHxHEIGHT` as `[width, height]`.
pub fn parse_size(s: &str) -> Result<[u32; 2], String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("`{s}`: expected WIDTHxHEIGHT"))?;
    let w: u32 = w.trim().parse().map_err(|e| format!("`{s}`: {e}"))?;
    let h: u32 = h.trim().parse().map_err(|e| format!("`{s}`: {e}"))?;
    Ok([w, h])
}
