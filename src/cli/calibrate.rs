//! `stereograsp calibrate ...`: calibration that reports how good it is. Hand-eye so far.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand, ValueEnum};
use nalgebra::Isometry3;
use serde::Serialize;

use stereograsp::geometry::transform::quaternion_xyzw;
use stereograsp::io::poses::{self, Setup};
use stereograsp::robot::hand_eye::{
    calibrate, motions, solve_ax_xb, HandEyeConfig, Method, PosePair,
};
use stereograsp::robot::urdf;

#[derive(Debug, Subcommand)]
pub enum CalibrateCommand {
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
    /// The robot's URDF, for poses given as joint angles.
    #[arg(long, value_name = "FILE")]
    pub urdf: Option<PathBuf>,
    /// Base and flange links of the chain (with --urdf).
    #[arg(long, default_value = "base_link")]
    pub base: String,
    #[arg(long, default_value = "tool0")]
    pub tip: String,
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

pub fn run(command: CalibrateCommand) -> anyhow::Result<()> {
    match command {
        CalibrateCommand::HandEye(args) => run_hand_eye(args),
    }
}

#[derive(Debug, Serialize)]
struct PoseOut {
    translation_m: [f64; 3],
    quaternion_xyzw: [f64; 4],
}

impl From<&Isometry3<f64>> for PoseOut {
    fn from(t: &Isometry3<f64>) -> Self {
        let v = t.translation.vector;
        Self {
            translation_m: [v.x, v.y, v.z],
            quaternion_xyzw: quaternion_xyzw(&t.rotation),
        }
    }
}

#[derive(Debug, Serialize)]
struct Quality {
    poses: usize,
    rms_rotation_mrad: f64,
    rms_translation_mm: f64,
    sigma_rotation_mrad: [f64; 3],
    sigma_translation_mm: [f64; 3],
    leave_one_out_rotation_mrad: Option<f64>,
    leave_one_out_translation_mm: Option<f64>,
    axis_spread_deg: f64,
    largest_rotation_deg: f64,
    refinement_iterations: usize,
}

#[derive(Debug, Serialize)]
struct HandEyeFile {
    format: &'static str,
    setup: &'static str,
    /// What `x` is: `flange_from_camera` or `base_from_camera`.
    x_is: &'static str,
    x: PoseOut,
    constant_is: &'static str,
    constant: PoseOut,
    quality: Quality,
    warnings: Vec<String>,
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

fn run_hand_eye(args: HandEyeArgs) -> anyhow::Result<()> {
    let chain = match &args.urdf {
        Some(path) => Some(urdf::read(path)?.chain(&args.base, &args.tip)?),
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
    let file = poses::read(&args.poses, &fk)?;
    for w in &file.warnings {
        eprintln!("warning: {}: {w}", args.poses.display());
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
    let (x_is, constant_is, setup) = match file.setup {
        Setup::EyeInHand => ("flange_from_camera", "base_from_target", "eye_in_hand"),
        Setup::EyeToHand => ("base_from_camera", "flange_from_target", "eye_to_hand"),
    };
    let mut warnings = file.warnings.clone();
    warnings.extend(result.warnings.iter().cloned());
    let out = HandEyeFile {
        format: "stereograsp-hand-eye",
        setup,
        x_is,
        x: (&result.x).into(),
        constant_is,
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
