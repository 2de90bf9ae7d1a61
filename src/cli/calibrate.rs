//! `stereograsp calibrate ...`: calibration that reports how good it is: the stereo rig from
//! chessboard corners, and hand-eye.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand, ValueEnum};
use nalgebra::Isometry3;
use serde::Serialize;

use stereograsp::geometry::calibration::{calibrate_stereo_checked, CalibrationConfig};
use stereograsp::geometry::ImageSize;
use stereograsp::io::calib::write_rig;
use stereograsp::io::corners::read_stereo_corners;
use stereograsp::io::hand_eye::{self as hand_eye_file, HandEyeFile, PoseOut, Quality};
use stereograsp::io::poses::{self, Setup};
use stereograsp::robot::hand_eye::{
    calibrate, check_point, motions, solve_ax_xb, HandEyeConfig, Method, PosePair,
};
use stereograsp::robot::urdf;

#[derive(Debug, Subcommand)]
pub enum CalibrateCommand {
    /// The stereo rig (both cameras' intrinsics and distortion, and right_from_left) from
    /// chessboard corners seen by both cameras, with a report of how good it is.
    Stereo(StereoArgs),
    /// The check to run on the robot: a point on the target, seen at every pose, mapped through
    /// the robot poses and the hand-eye calibration; its spread (mm) is what the calibration is
    /// worth there.
    Verify(VerifyArgs),
    /// Hand-eye calibration (eye-in-hand or eye-to-hand) from robot and camera-target poses.
    HandEye(HandEyeArgs),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MethodArg {
    TsaiLenz,
    ParkMartin,
    Daniilidis,
}

/// Hand-eye calibration. The pose file (JSON; format in src/io/poses.rs) gives, per pose, the
/// robot's pose (4x4, translation + quaternion, or joint angles with --urdf) and the camera's
/// pose of the target. The result is the camera's pose on the flange (eye-in-hand) or in the
/// base (eye-to-hand), refined over all poses, with its standard deviations, residuals per pose,
/// a degeneracy check and a leave-one-out figure.
#[derive(Debug, Args)]
pub struct HandEyeArgs {
    /// The pose file (JSON).
    #[arg(long, value_name = "FILE")]
    pub poses: PathBuf,
    #[command(flatten)]
    pub robot: RobotModelArgs,
    #[command(flatten)]
    pub board: BoardImageArgs,
    /// The closed-form solver that starts the refinement.
    #[arg(long, value_enum, default_value = "park-martin")]
    pub method: MethodArg,
    /// Expected noise of the camera's target pose: rotation (mrad) and translation (mm).
    #[arg(long, default_value_t = 2.0)]
    pub rotation_sigma_mrad: f64,
    #[arg(long, default_value_t = 3.0)]
    pub translation_sigma_mm: f64,
    /// Where to write the result (project TOML).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Also write a JSON report (per-pose residuals, all closed-form solutions).
    #[arg(long, value_name = "FILE")]
    pub report: Option<PathBuf>,
}

/// Stereo calibration from chessboard corners: each camera alone (Zhang), then one bundle
/// adjustment of both cameras' intrinsics and distortion, `right_from_left` and the board poses,
/// so that a converging or imperfectly mounted rig is estimated as it is. Views whose RMS is
/// more than three times the median view's and above 2 px are left out, and said so; views above
/// three times the median but under 2 px are kept with a warning.
#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("input").required(true).args(["images", "corners"])))]
pub struct StereoArgs {
    /// A folder of stereo pairs, left*.png|jpg and right*.png|jpg with the same name after the
    /// prefix; the boards are found with OpenCV (builds with the `opencv` feature).
    #[arg(long, value_name = "DIR")]
    pub images: Option<PathBuf>,
    /// Corners found elsewhere (CSV: pair_id,camera,col,row,x_px,y_px; src/io/corners.rs).
    #[arg(long, value_name = "FILE")]
    pub corners: Option<PathBuf>,
    /// Inner corners of the board, COLSxROWS (needed with --images; with --corners, checked
    /// against the corner indices).
    #[arg(long, value_name = "COLSxROWS", value_parser = super::parse_size)]
    pub pattern: Option<[u32; 2]>,
    /// Side of a board square, in metres.
    #[arg(long)]
    pub square_m: f64,
    /// Image size WIDTHxHEIGHT in pixels (both cameras; with --corners: the images' size is not
    /// in the corner file).
    #[arg(long, value_name = "WxH", value_parser = super::calib::parse_image_size)]
    pub image_size: Option<ImageSize>,
    /// With --images: also write the corners found (CSV, the --corners format).
    #[arg(
        long,
        value_name = "FILE",
        requires = "images",
        conflicts_with = "corners"
    )]
    pub save_corners: Option<PathBuf>,
    /// Keep every view, even those the outlier test would leave out.
    #[arg(long)]
    pub keep_all_views: bool,
    /// Where to write the rig: one file (.toml, .yml for OpenCV), or a folder or two files for
    /// ROS camera_info (left, right).
    #[arg(long = "out", required = true, num_args = 1, value_name = "FILE")]
    pub out: Vec<PathBuf>,
    /// The output format (default: from the output names).
    #[arg(long, value_enum)]
    pub format: Option<super::calib::FormatArg>,
    /// Also write a JSON report (per-view errors, standard deviations, warnings).
    #[arg(long, value_name = "FILE")]
    pub report: Option<PathBuf>,
}

pub fn run(command: CalibrateCommand) -> anyhow::Result<()> {
    match command {
        CalibrateCommand::Stereo(args) => run_stereo(args),
        CalibrateCommand::HandEye(args) => run_hand_eye(args),
        CalibrateCommand::Verify(args) => run_verify(args),
    }
}

/// Verification of a hand-eye calibration on the robot. The pose file is a hand-eye pose file
/// (src/io/poses.rs) of new poses: the robot's pose and the camera's pose of the target at each.
/// A point on the target (default its origin, the first inner corner of a chessboard) is mapped
/// at every pose into the frame where it stays still (the base eye-in-hand, the flange
/// eye-to-hand); the spread of those positions is the figure.
#[derive(Debug, Args)]
pub struct VerifyArgs {
    /// The pose file (JSON), poses not used for the calibration.
    #[arg(long, value_name = "FILE")]
    pub poses: PathBuf,
    /// The hand-eye calibration (written by `calibrate hand-eye`).
    #[arg(long, value_name = "FILE")]
    pub hand_eye: PathBuf,
    #[command(flatten)]
    pub robot: RobotModelArgs,
    #[command(flatten)]
    pub board: BoardImageArgs,
    /// The point on the target, X,Y,Z in the target's frame (m).
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_point, default_value = "0,0,0")]
    pub point_m: [f64; 3],
    /// Refuse (exit status 1) when the largest deviation exceeds this (mm).
    #[arg(long, value_name = "MM")]
    pub max_spread_mm: Option<f64>,
    /// Also write a JSON report (per-pose deviations).
    #[arg(long, value_name = "FILE")]
    pub report: Option<PathBuf>,
}

fn parse_point(text: &str) -> Result<[f64; 3], String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("`{text}`: {e}; expected X,Y,Z in metres"))?;
    match v.as_slice() {
        [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok([*x, *y, *z]),
        _ => Err(format!("`{text}`: expected three numbers X,Y,Z in metres")),
    }
}

#[derive(Debug, Serialize)]
struct VerifyReport {
    poses_file: String,
    hand_eye_file: String,
    setup: String,
    /// The frame the point stays still in: `base` or `flange`.
    frame: &'static str,
    point_in_target_m: [f64; 3],
    mean_m: [f64; 3],
    rms_mm: f64,
    max_mm: f64,
    deviations_mm: Vec<f64>,
    /// Largest rotation between two of the robot poses: the check sees an error of the
    /// calibration in proportion to these turns.
    largest_turn_deg: f64,
}

fn run_verify(args: VerifyArgs) -> anyhow::Result<()> {
    let calibration = hand_eye_file::read(&args.hand_eye)?;
    let (file, pairs) = read_pose_pairs(&args.poses, &args.robot, Some(&args.board))?;
    if file.setup != calibration.setup {
        anyhow::bail!(
            "{} is {} but {} is {}: verify with poses of the calibrated setup",
            args.poses.display(),
            hand_eye_file::names(file.setup).0,
            args.hand_eye.display(),
            calibration.file.setup
        );
    }
    if pairs.len() < 2 {
        anyhow::bail!(
            "{}: {} poses; the spread needs at least 2 (5 or more, well apart, say something)",
            args.poses.display(),
            pairs.len()
        );
    }
    let [x, y, z] = args.point_m;
    let check =
        check_point(&pairs, &calibration.x, &nalgebra::Point3::new(x, y, z)).context("no poses")?;
    let frame = match file.setup {
        Setup::EyeInHand => "base",
        Setup::EyeToHand => "flange",
    };
    println!(
        "point ({x}, {y}, {z}) m of the target, in the {frame} frame over {} poses: mean [{:.4}, {:.4}, {:.4}] m",
        pairs.len(),
        check.mean_m[0],
        check.mean_m[1],
        check.mean_m[2]
    );
    println!(
        "spread: RMS {:.2} mm, largest {:.2} mm (pose {})",
        check.rms_m * 1e3,
        check.max_m * 1e3,
        check
            .deviations_m
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map_or(0, |(k, _)| k)
    );
    let largest_turn_deg = pairs
        .iter()
        .flat_map(|a| {
            pairs
                .iter()
                .map(move |b| (a.robot.rotation.inverse() * b.robot.rotation).angle())
        })
        .fold(0.0, f64::max)
        .to_degrees();
    println!(
        "the poses turn by up to {largest_turn_deg:.0} deg: an error of the calibration shows in the spread in proportion to these turns (an offset common to all poses does not show)"
    );
    if let Some(path) = &args.report {
        let report = VerifyReport {
            poses_file: args.poses.display().to_string(),
            hand_eye_file: args.hand_eye.display().to_string(),
            setup: calibration.file.setup.clone(),
            frame,
            point_in_target_m: args.point_m,
            mean_m: check.mean_m,
            rms_mm: check.rms_m * 1e3,
            max_mm: check.max_m * 1e3,
            deviations_mm: check.deviations_m.iter().map(|d| d * 1e3).collect(),
            largest_turn_deg,
        };
        super::write_file(path, &serde_json::to_string_pretty(&report)?)?;
        println!("wrote {}", path.display());
    }
    if let Some(limit) = args.max_spread_mm {
        if check.max_m * 1e3 > limit {
            anyhow::bail!(
                "the largest deviation {:.2} mm exceeds --max-spread-mm {limit} mm",
                check.max_m * 1e3
            );
        }
    }
    Ok(())
}

/// The corners of the stereo pairs in `dir`, found with OpenCV; warnings for boards not found.
#[cfg(feature = "opencv")]
fn corners_from_images(
    dir: &std::path::Path,
    pattern: Option<(usize, usize)>,
    square_m: f64,
) -> anyhow::Result<(stereograsp::io::corners::StereoCorners, ImageSize)> {
    let pattern = pattern.context("--images needs --pattern COLSxROWS (inner corners)")?;
    let (corners, size, warnings) = stereograsp::io::corners::from_images(dir, pattern, square_m)?;
    for w in &warnings {
        eprintln!("warning: {w}");
    }
    println!(
        "found the board in both images of {} pairs in {}",
        corners.pair_ids.len(),
        dir.display()
    );
    Ok((corners, size))
}

#[cfg(not(feature = "opencv"))]
fn corners_from_images(
    dir: &std::path::Path,
    _pattern: Option<(usize, usize)>,
    _square_m: f64,
) -> anyhow::Result<(stereograsp::io::corners::StereoCorners, ImageSize)> {
    anyhow::bail!(
        "{}: finding chessboards in images needs OpenCV, and this build has no `opencv` feature: build with `cargo build --release --features opencv` (needs libopencv-dev clang libclang-dev; `make build` does it), or give the corners with --corners",
        dir.display()
    )
}

/// Standard deviations of one camera's parameters, named.
#[derive(Debug, Serialize)]
struct IntrinsicSigmas {
    fx_px: f64,
    fy_px: f64,
    cx_px: f64,
    cy_px: f64,
    /// OpenCV order: k1, k2, p1, p2, k3.
    distortion: [f64; 5],
}

impl From<&[f64; 9]> for IntrinsicSigmas {
    fn from(s: &[f64; 9]) -> Self {
        Self {
            fx_px: s[0],
            fy_px: s[1],
            cx_px: s[2],
            cy_px: s[3],
            distortion: [s[4], s[5], s[6], s[7], s[8]],
        }
    }
}

#[derive(Debug, Serialize)]
struct ViewError {
    pair_id: String,
    used: bool,
    left_rms_px: f64,
    right_rms_px: f64,
}

#[derive(Debug, Serialize)]
struct SuspiciousView {
    pair_id: String,
    /// The worse camera's RMS in the first solution.
    rms_px: f64,
}

#[derive(Debug, Serialize)]
struct RejectedView {
    pair_id: String,
    reason: String,
}

#[derive(Debug, Serialize)]
struct StereoReport {
    /// The corner file or the image folder.
    corners_from: String,
    rms_px: f64,
    rms_left_px: f64,
    rms_right_px: f64,
    /// RMS symmetric epipolar distance of the corner pairs under the calibrated rig (px).
    epipolar_px: f64,
    baseline_m: f64,
    /// Angle between the two optical axes.
    convergence_deg: f64,
    views_given: usize,
    views_used: usize,
    /// Views kept although above three times the median view's RMS.
    views_suspicious: Vec<SuspiciousView>,
    views_rejected: Vec<RejectedView>,
    per_view: Vec<ViewError>,
    sigma_left: IntrinsicSigmas,
    sigma_right: IntrinsicSigmas,
    /// right_from_left: rotation vector (mrad) and translation (mm).
    sigma_rotation_mrad: [f64; 3],
    sigma_translation_mm: [f64; 3],
    /// Share of an 8 x 6 grid of image cells holding a corner, left and right.
    coverage: [f64; 2],
    board_orientation_spread_deg: f64,
    iterations: usize,
    warnings: Vec<String>,
}

fn run_stereo(args: StereoArgs) -> anyhow::Result<()> {
    let pattern = args.pattern.map(|[c, r]| (c as usize, r as usize));
    let (source, corners, image_size) = match (&args.images, &args.corners) {
        (Some(dir), _) => {
            let (corners, size) = corners_from_images(dir, pattern, args.square_m)?;
            if let Some(given) = args.image_size {
                if given != size {
                    anyhow::bail!(
                        "--image-size {}x{} but the images in {} are {}x{}",
                        given.width_px,
                        given.height_px,
                        dir.display(),
                        size.width_px,
                        size.height_px
                    );
                }
            }
            if let (Some(path), Some((cols, _))) = (&args.save_corners, pattern) {
                super::write_file(path, &stereograsp::io::corners::to_csv(&corners, cols))?;
                println!("wrote {}", path.display());
            }
            (dir.clone(), corners, size)
        }
        (None, Some(file)) => {
            let size = args.image_size.with_context(|| {
                format!(
                    "{}: give --image-size WxH (a corner file does not record the image size)",
                    file.display()
                )
            })?;
            (
                file.clone(),
                read_stereo_corners(file, args.square_m, pattern)?,
                size,
            )
        }
        (None, None) => anyhow::bail!("give --images DIR or --corners FILE"),
    };
    let config = CalibrationConfig {
        reject_outlier_views: !args.keep_all_views,
        ..CalibrationConfig::default()
    };
    let cal = calibrate_stereo_checked(&corners.left, &corners.right, image_size, &config)
        .with_context(|| format!("calibrating from {}", source.display()))?;
    let written = write_rig(&cal.rig, &args.out, args.format.map(Into::into))?;
    let convergence_deg = cal.rig.convergence_deg();
    let baseline_m = cal.rig.baseline_m();
    let rejected: Vec<usize> = cal.rejected_views.iter().map(|(v, _)| *v).collect();
    let views_used = corners.pair_ids.len() - rejected.len();
    println!(
        "stereo calibration from {} ({} of {} views used)",
        source.display(),
        views_used,
        corners.pair_ids.len()
    );
    println!(
        "RMS reprojection {:.3} px (left {:.3}, right {:.3}), epipolar {:.3} px",
        cal.rms_px, cal.rms_left_px, cal.rms_right_px, cal.epipolar_rms_px
    );
    println!(
        "baseline {:.2} mm, convergence {:.3} deg; left fx {:.2} +- {:.2} px, right fx {:.2} +- {:.2} px",
        baseline_m * 1e3,
        convergence_deg,
        cal.rig.left.fx_px,
        cal.sigmas_left[0],
        cal.rig.right.fx_px,
        cal.sigmas_right[0]
    );
    for (view, why) in &cal.rejected_views {
        println!(
            "left out: pair {}: {why}",
            corners.pair_ids.get(*view).map_or("?", String::as_str)
        );
    }
    for w in &cal.warnings {
        println!("warning: {w}");
    }
    let suspicious: Vec<SuspiciousView> = cal
        .suspicious_views
        .iter()
        .map(|&(k, rms_px)| SuspiciousView {
            pair_id: corners.pair_ids.get(k).cloned().unwrap_or_default(),
            rms_px,
        })
        .collect();
    for v in &suspicious {
        println!(
            "check pair {}: RMS {:.2} px, more than 3x the median view's (kept)",
            v.pair_id, v.rms_px
        );
    }
    for path in &written {
        println!("wrote {}", path.display());
    }
    if let Some(path) = &args.report {
        // The per-view errors of the final solution cover the views it used; the left-out
        // views keep the figures that had them rejected (the first solution's).
        let mut used_errors = cal.per_view_rms_px.iter();
        let per_view = corners
            .pair_ids
            .iter()
            .enumerate()
            .map(|(k, pair_id)| {
                let used = !rejected.contains(&k);
                let [l, r] = if used {
                    used_errors.next().copied()
                } else {
                    cal.first_pass_view_rms_px.get(k).copied()
                }
                .unwrap_or([f64::NAN; 2]);
                ViewError {
                    pair_id: pair_id.clone(),
                    used,
                    left_rms_px: l,
                    right_rms_px: r,
                }
            })
            .collect();
        let e = &cal.sigmas_extrinsics;
        let report = StereoReport {
            corners_from: source.display().to_string(),
            rms_px: cal.rms_px,
            rms_left_px: cal.rms_left_px,
            rms_right_px: cal.rms_right_px,
            epipolar_px: cal.epipolar_rms_px,
            baseline_m,
            convergence_deg,
            views_given: corners.pair_ids.len(),
            views_used,
            views_suspicious: suspicious,
            views_rejected: cal
                .rejected_views
                .iter()
                .map(|(v, reason)| RejectedView {
                    pair_id: corners.pair_ids.get(*v).cloned().unwrap_or_default(),
                    reason: reason.clone(),
                })
                .collect(),
            per_view,
            sigma_left: (&cal.sigmas_left).into(),
            sigma_right: (&cal.sigmas_right).into(),
            sigma_rotation_mrad: [e[0] * 1e3, e[1] * 1e3, e[2] * 1e3],
            sigma_translation_mm: [e[3] * 1e3, e[4] * 1e3, e[5] * 1e3],
            coverage: cal.coverage,
            board_orientation_spread_deg: cal.board_orientation_spread_deg,
            iterations: cal.iterations,
            warnings: cal.warnings.clone(),
        };
        super::write_file(path, &serde_json::to_string_pretty(&report)?)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

#[derive(Debug, Serialize)]
struct ResidualOut {
    pose: usize,
    rotation_mrad: f64,
    translation_mm: f64,
    weight: f64,
}

#[derive(Debug, Serialize)]
struct Report<'a> {
    result: &'a HandEyeFile,
    residuals: Vec<ResidualOut>,
    closed_form: Vec<(Method, Option<PoseOut>)>,
}

/// The robot model (for joint-angle poses), as a chain from `base` to `tip`.
#[derive(Debug, Args)]
pub struct RobotModelArgs {
    /// The robot's URDF, for poses given as joint angles.
    #[arg(long, value_name = "FILE")]
    pub urdf: Option<PathBuf>,
    /// Base and flange links of the chain (with --urdf).
    #[arg(long, default_value = "base_link")]
    pub base: String,
    #[arg(long, default_value = "tool0")]
    pub tip: String,
}

/// For pose-file entries given as board images (`"image": FILE`): the calibrated camera and the
/// board, for PnP.
#[derive(Debug, Args)]
pub struct BoardImageArgs {
    /// A folder of board pictures: `"image"` names in the pose file are relative to it, and the
    /// poses that give neither `camera_from_target` nor `image` take its pictures (PNG/JPEG) in
    /// name order (numbers in numeric order), one per pose.
    #[arg(long, value_name = "DIR")]
    pub images: Option<PathBuf>,
    /// The calibrated rig (any format `calib show` reads), for entries given as images.
    #[arg(long, value_name = "FILE")]
    pub calib: Option<PathBuf>,
    /// Which camera of the rig took the images.
    #[arg(long, value_enum, default_value = "left")]
    pub camera: CameraArg,
    /// Inner corners of the board, COLSxROWS, and its square size (m).
    #[arg(long, value_name = "COLSxROWS", value_parser = super::parse_size)]
    pub pattern: Option<[u32; 2]>,
    #[arg(long)]
    pub square_m: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CameraArg {
    Left,
    Right,
}

/// The camera's pose of the board in one image (PnP with the calibrated camera).
#[cfg(feature = "opencv")]
fn target_from_image(
    image: &std::path::Path,
    camera: &stereograsp::geometry::PinholeCamera,
    (cols, rows): (usize, usize),
    square_m: f64,
) -> Result<Isometry3<f64>, String> {
    use stereograsp::perception::chessboard;
    let gray = stereograsp::perception::image::load_gray(image).map_err(|e| e.to_string())?;
    if (gray.width as u32, gray.height as u32)
        != (camera.image_size.width_px, camera.image_size.height_px)
    {
        return Err(format!(
            "{}: {}x{} pixels, but the calibrated camera is {}x{}",
            image.display(),
            gray.width,
            gray.height,
            camera.image_size.width_px,
            camera.image_size.height_px
        ));
    }
    let corners = chessboard::find_corners(&gray, cols, rows)
        .map_err(|e| format!("{}: {e}", image.display()))?
        .ok_or_else(|| format!("{}: no {cols}x{rows} chessboard found", image.display()))?;
    let board = stereograsp::io::corners::board_points(cols, rows, square_m);
    chessboard::board_pose(&corners, &board, camera)
        .map_err(|e| format!("{}: {e}", image.display()))
}

#[cfg(not(feature = "opencv"))]
fn target_from_image(
    image: &std::path::Path,
    _camera: &stereograsp::geometry::PinholeCamera,
    _pattern: (usize, usize),
    _square_m: f64,
) -> Result<Isometry3<f64>, String> {
    Err(format!(
        "{}: finding the board in an image needs OpenCV; this build has no `opencv` feature (`make build` has it)",
        image.display()
    ))
}

/// The PNG/JPEG files of a folder in name order, numbers in numeric order (pose2 before pose10).
fn pictures_in(dir: &std::path::Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("listing {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_file()
                && p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                    ["png", "jpg", "jpeg"].contains(&e.to_ascii_lowercase().as_str())
                })
        })
        .collect();
    // Natural order: runs of digits compare as numbers.
    let key = |p: &PathBuf| -> Vec<(String, u64)> {
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        let mut out = Vec::new();
        let (mut text, mut digits) = (String::new(), String::new());
        for c in name.chars() {
            if c.is_ascii_digit() {
                digits.push(c);
            } else {
                if !digits.is_empty() {
                    out.push((
                        std::mem::take(&mut text),
                        digits.parse().unwrap_or(u64::MAX),
                    ));
                    digits.clear();
                }
                text.push(c);
            }
        }
        out.push((text, digits.parse().unwrap_or(0)));
        out
    };
    files.sort_by_key(key);
    if files.is_empty() {
        anyhow::bail!("{}: no PNG or JPEG pictures", dir.display());
    }
    Ok(files)
}

/// Reads a hand-eye pose file as the solver's pairs (`robot` as the module doc of
/// `robot::hand_eye` says: `base_from_flange` eye-in-hand, `flange_from_base` eye-to-hand).
fn read_pose_pairs(
    poses_path: &std::path::Path,
    robot: &RobotModelArgs,
    board: Option<&BoardImageArgs>,
) -> anyhow::Result<(poses::HandEyePoses, Vec<PosePair>)> {
    let chain = match &robot.urdf {
        Some(path) => Some(urdf::read(path)?.chain(&robot.base, &robot.tip)?),
        None => None,
    };
    let fk = |q: &[f64]| -> Result<Isometry3<f64>, String> {
        match &chain {
            Some(c) => c.fk(q).map_err(|e| e.to_string()),
            None => Err(
                "joint angles need the robot model: give --urdf (and --base, --tip)".to_string(),
            ),
        }
    };
    let camera = match board.and_then(|b| b.calib.as_ref().map(|c| (b, c))) {
        Some((b, path)) => {
            let rig = stereograsp::io::calib::read_rig(
                std::slice::from_ref(path),
                &stereograsp::io::calib::ReadOptions::default(),
            )?;
            Some(match b.camera {
                CameraArg::Left => rig.left,
                CameraArg::Right => rig.right,
            })
        }
        None => None,
    };
    let target_from = |image: &std::path::Path| -> Result<Isometry3<f64>, String> {
        let (Some(camera), Some(b)) = (&camera, board) else {
            return Err(format!(
                "{}: poses given as images need --calib (the calibrated camera), --pattern and --square-m",
                image.display()
            ));
        };
        let (Some([cols, rows]), Some(square_m)) = (b.pattern, b.square_m) else {
            return Err(format!(
                "{}: poses given as images need --pattern COLSxROWS and --square-m",
                image.display()
            ));
        };
        target_from_image(image, camera, (cols as usize, rows as usize), square_m)
    };
    let images_dir = board.and_then(|b| b.images.as_deref());
    let pictures = match images_dir {
        Some(dir) => Some(pictures_in(dir)?),
        None => None,
    };
    let file = poses::read_with_images(
        poses_path,
        &fk,
        &target_from,
        poses::PoseImages {
            dir: images_dir,
            in_order: pictures.as_deref(),
        },
    )?;
    for w in &file.warnings {
        eprintln!("warning: {}: {w}", poses_path.display());
    }
    let pairs: Vec<PosePair> = file
        .poses
        .iter()
        .map(|(base_from_flange, camera_from_target)| PosePair {
            robot: match file.setup {
                Setup::EyeInHand => *base_from_flange,
                Setup::EyeToHand => base_from_flange.inverse(),
            },
            camera_from_target: *camera_from_target,
        })
        .collect();
    Ok((file, pairs))
}

fn run_hand_eye(args: HandEyeArgs) -> anyhow::Result<()> {
    let (file, pairs) = read_pose_pairs(&args.poses, &args.robot, Some(&args.board))?;
    let method = match args.method {
        MethodArg::TsaiLenz => Method::TsaiLenz,
        MethodArg::ParkMartin => Method::ParkMartin,
        MethodArg::Daniilidis => Method::Daniilidis,
    };
    if !(args.rotation_sigma_mrad > 0.0 && args.translation_sigma_mm > 0.0) {
        anyhow::bail!("--rotation-sigma-mrad and --translation-sigma-mm must be positive");
    }
    let config = HandEyeConfig {
        initial: method,
        rotation_sigma_rad: args.rotation_sigma_mrad * 1e-3,
        translation_sigma_m: args.translation_sigma_mm * 1e-3,
        ..HandEyeConfig::default()
    };
    let result = calibrate(&pairs, &config)
        .with_context(|| format!("{}: hand-eye calibration refused", args.poses.display()))?;
    let (sr, st) = result.sigmas();
    let (setup, x_is, constant_is) = hand_eye_file::names(file.setup);
    let mut warnings = file.warnings.clone();
    warnings.extend(result.warnings.iter().cloned());
    let out = HandEyeFile {
        format: hand_eye_file::FORMAT.to_string(),
        setup: setup.to_string(),
        x_is: x_is.to_string(),
        x: (&result.x).into(),
        constant_is: constant_is.to_string(),
        constant: (&result.constant).into(),
        quality: Quality {
            poses: pairs.len(),
            rms_rotation_mrad: result.rms_rotation_rad * 1e3,
            rms_translation_mm: result.rms_translation_m * 1e3,
            sigma_rotation_mrad: sr.map(|v| v * 1e3),
            sigma_translation_mm: st.map(|v| v * 1e3),
            leave_one_out_rotation_mrad: result.leave_one_out.map(|l| l.0 * 1e3),
            leave_one_out_translation_mm: result.leave_one_out.map(|l| l.1 * 1e3),
            axis_spread_deg: result.axis_spread_deg,
            largest_rotation_deg: result.largest_rotation_deg,
            refinement_iterations: result.iterations,
        },
        warnings,
    };
    let text = format!(
        "# stereograsp hand-eye calibration from {}\n{}",
        args.poses.display(),
        toml::to_string(&out)?
    );
    super::write_file(&args.out, &text)?;
    let q = &out.quality;
    println!(
        "{x_is}: t = [{:.4}, {:.4}, {:.4}] m, q_xyzw = [{:.5}, {:.5}, {:.5}, {:.5}]",
        out.x.translation_m[0],
        out.x.translation_m[1],
        out.x.translation_m[2],
        out.x.quaternion_xyzw[0],
        out.x.quaternion_xyzw[1],
        out.x.quaternion_xyzw[2],
        out.x.quaternion_xyzw[3]
    );
    println!(
        "{} poses: residual RMS {:.2} mrad, {:.2} mm; sigma rotation {:.2}/{:.2}/{:.2} mrad, translation {:.2}/{:.2}/{:.2} mm; axis spread {:.1} deg",
        q.poses,
        q.rms_rotation_mrad,
        q.rms_translation_mm,
        q.sigma_rotation_mrad[0],
        q.sigma_rotation_mrad[1],
        q.sigma_rotation_mrad[2],
        q.sigma_translation_mm[0],
        q.sigma_translation_mm[1],
        q.sigma_translation_mm[2],
        q.axis_spread_deg
    );
    if let (Some(r), Some(t)) = (
        q.leave_one_out_rotation_mrad,
        q.leave_one_out_translation_mm,
    ) {
        println!("leave one out: X moves by at most {r:.2} mrad, {t:.2} mm");
    }
    for w in &result.warnings {
        println!("warning: {w}");
    }
    println!("wrote {}", args.out.display());
    if let Some(path) = &args.report {
        let all_motions = motions(&pairs);
        let report = Report {
            result: &out,
            residuals: result
                .residuals
                .iter()
                .enumerate()
                .map(|(pose, r)| ResidualOut {
                    pose,
                    rotation_mrad: r.rotation_rad * 1e3,
                    translation_mm: r.translation_m * 1e3,
                    weight: r.weight,
                })
                .collect(),
            closed_form: Method::ALL
                .iter()
                .map(|&m| (m, solve_ax_xb(&all_motions, m).as_ref().map(PoseOut::from)))
                .collect(),
        };
        super::write_file(path, &serde_json::to_string_pretty(&report)?)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
