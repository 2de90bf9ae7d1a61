//! `stereograsp calib show|convert`: print a calibration, convert it between formats.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand, ValueEnum};
use serde::Serialize;

use stereograsp::geometry::transform::{quaternion_xyzw, rpy_from_rotation};
use stereograsp::geometry::{ImageSize, PinholeCamera, Rectification, StereoRig};
use stereograsp::io::calib::{read_rig_as, write_rig, CalibFormat, ReadOptions};

#[derive(Debug, Subcommand)]
pub enum CalibCommand {
    /// Print a stereo calibration as JSON (intrinsics, extrinsics, baseline, fundamental matrix).
    Show(ShowArgs),
    /// Convert a stereo calibration from one format to another.
    Convert(ConvertArgs),
}

/// A calibration file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FormatArg {
    /// The project's rig TOML.
    Toml,
    /// OpenCV FileStorage YAML (M1 D1 M2 D2 R T ...).
    Opencv,
    /// ROS camera_info YAML, a left and a right file (or a folder with left.yaml, right.yaml).
    Ros,
    /// Middlebury / ETH3D calib.txt (rectified rigs only).
    Middlebury,
}

impl From<FormatArg> for CalibFormat {
    fn from(f: FormatArg) -> Self {
        match f {
            FormatArg::Toml => CalibFormat::Toml,
            FormatArg::Opencv => CalibFormat::OpenCvYaml,
            FormatArg::Ros => CalibFormat::RosCameraInfo,
            FormatArg::Middlebury => CalibFormat::Middlebury,
        }
    }
}

#[derive(Debug, Args)]
pub struct ShowArgs {
    /// The calibration: one file or ROS folder, or two files (ROS left then right camera_info,
    /// or OpenCV intrinsics then extrinsics).
    #[arg(required = true, num_args = 1..=2, value_name = "FILE")]
    pub files: Vec<PathBuf>,
    /// Image size WIDTHxHEIGHT in pixels, for files that do not record it (OpenCV stereo files).
    #[arg(long, value_name = "WxH", value_parser = parse_image_size)]
    pub image_size: Option<ImageSize>,
    /// The format of the files, when it cannot be told from their names and contents.
    #[arg(long, value_enum)]
    pub format: Option<FormatArg>,
}

#[derive(Debug, Args)]
pub struct ConvertArgs {
    /// The calibration to read (give twice for a ROS left/right pair or OpenCV
    /// intrinsics + extrinsics).
    #[arg(long = "in", required = true, num_args = 1, value_name = "FILE")]
    pub input: Vec<PathBuf>,
    /// Where to write: one file (.toml, .yml for OpenCV, .txt for Middlebury), a folder or two
    /// files (ROS left, right).
    #[arg(long = "out", required = true, num_args = 1, value_name = "FILE")]
    pub output: Vec<PathBuf>,
    /// The output format (default: from the output names).
    #[arg(long, value_enum)]
    pub format: Option<FormatArg>,
    /// The input format (default: from the input names and contents).
    #[arg(long, value_enum)]
    pub in_format: Option<FormatArg>,
    /// Image size WIDTHxHEIGHT in pixels, for input files that do not record it.
    #[arg(long, value_name = "WxH", value_parser = parse_image_size)]
    pub image_size: Option<ImageSize>,
    /// Write the Bouguet-rectified rig (distortion-free, row-aligned) instead of the raw one:
    /// what a Middlebury calib.txt needs.
    #[arg(long)]
    pub rectify: bool,
}

/// `WxH` (`640x480`) as an image size.
pub fn parse_image_size(text: &str) -> Result<ImageSize, String> {
    let bad = || format!("expected WIDTHxHEIGHT in pixels, like 640x480, found `{text}`");
    let (w, h) = text.split_once(['x', 'X']).ok_or_else(bad)?;
    let w: u32 = w.trim().parse().map_err(|_| bad())?;
    let h: u32 = h.trim().parse().map_err(|_| bad())?;
    if w == 0 || h == 0 {
        return Err(bad());
    }
    Ok(ImageSize::new(w, h))
}

#[derive(Debug, Serialize)]
struct CameraReport {
    fx_px: f64,
    fy_px: f64,
    cx_px: f64,
    cy_px: f64,
    /// OpenCV order: k1 k2 p1 p2 k3 [k4 k5 k6].
    distortion: Vec<f64>,
}

impl From<&PinholeCamera> for CameraReport {
    fn from(c: &PinholeCamera) -> Self {
        Self {
            fx_px: c.fx_px,
            fy_px: c.fy_px,
            cx_px: c.cx_px,
            cy_px: c.cy_px,
            distortion: c.distortion.to_opencv(),
        }
    }
}

#[derive(Debug, Serialize)]
struct TransformReport {
    translation_m: [f64; 3],
    quaternion_xyzw: [f64; 4],
    rpy_rad: [f64; 3],
}

/// What `calib show` prints.
#[derive(Debug, Serialize)]
struct RigReport {
    files: Vec<PathBuf>,
    format: &'static str,
    image_size_px: [u32; 2],
    baseline_m: f64,
    convergence_deg: f64,
    left: CameraReport,
    right: CameraReport,
    /// `p_in_right = right_from_left * p_in_left` (OpenCV's R, T).
    right_from_left: TransformReport,
    /// `u_right^T F u_left = 0` on undistorted pixels, unit Frobenius norm, rows.
    fundamental: [[f64; 3]; 3],
}

impl RigReport {
    fn new(rig: &StereoRig, files: &[PathBuf], format: CalibFormat) -> Self {
        let t = rig.right_from_left.translation.vector;
        let f = rig.fundamental();
        Self {
            files: files.to_vec(),
            format: format.name(),
            image_size_px: [rig.image_size().width_px, rig.image_size().height_px],
            baseline_m: rig.baseline_m(),
            convergence_deg: rig.convergence_deg(),
            left: (&rig.left).into(),
            right: (&rig.right).into(),
            right_from_left: TransformReport {
                translation_m: [t.x, t.y, t.z],
                quaternion_xyzw: quaternion_xyzw(&rig.right_from_left.rotation),
                rpy_rad: rpy_from_rotation(&rig.right_from_left.rotation),
            },
            fundamental: [0, 1, 2].map(|r| [0, 1, 2].map(|c| f[(r, c)])),
        }
    }
}

fn read(
    files: &[PathBuf],
    format: Option<FormatArg>,
    image_size: Option<ImageSize>,
) -> anyhow::Result<(StereoRig, CalibFormat)> {
    let format = match format {
        Some(f) => f.into(),
        None => CalibFormat::detect_paths(files)?,
    };
    let rig = read_rig_as(files, format, &ReadOptions { image_size })?;
    Ok((rig, format))
}

fn show(args: ShowArgs) -> anyhow::Result<()> {
    let (rig, format) = read(&args.files, args.format, args.image_size)?;
    let report = RigReport::new(&rig, &args.files, format);
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}

fn convert(args: ConvertArgs) -> anyhow::Result<()> {
    let (mut rig, _) = read(&args.input, args.in_format, args.image_size)?;
    if args.rectify {
        rig = Rectification::new(&rig)
            .context("cannot rectify the rig")?
            .rectified;
    }
    let written = write_rig(&rig, &args.output, args.format.map(Into::into))?;
    for path in written {
        println!("wrote {}", path.display());
    }
    Ok(())
}

pub fn run(command: CalibCommand) -> anyhow::Result<()> {
    match command {
        CalibCommand::Show(args) => show(args),
        CalibCommand::Convert(args) => convert(args),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn image_size_argument() {
        assert_eq!(parse_image_size("640x480"), Ok(ImageSize::new(640, 480)));
        assert!(parse_image_size("640").is_err());
        assert!(parse_image_size("0x480").is_err());
        assert!(parse_image_size("-1x480").is_err());
    }
}
