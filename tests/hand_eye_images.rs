//! `calibrate hand-eye` from board pictures (feature `opencv`): the poses are UR5e joint angles,
//! and the camera's view of the target at each is a picture of a 9x6 chessboard, rendered here
//! from the robot model, the true hand-eye transform and a pinhole camera (4x4 supersampling),
//! so the board poses come from OpenCV's detector and PnP, not from the test. The calibration
//! must recover the camera's pose on the flange, and `calibrate verify` on new pictures must show
//! a spread of a fraction of a millimetre.
#![cfg(feature = "opencv")]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

use nalgebra::{Isometry3, Point2, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;
use stereograsp::geometry::{Distortion, ImageSize, PinholeCamera, StereoRig};
use stereograsp::io::calib::write_rig;
use stereograsp::robot::urdf;

const SQUARE_M: f64 = 0.03;
const W: u32 = 640;
const H: u32 = 480;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn flange_from_camera() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.03, -0.05, 0.04),
        UnitQuaternion::from_euler_angles(0.02, -0.05, 1.57),
    )
}

fn camera() -> PinholeCamera {
    PinholeCamera::new(
        600.0,
        600.0,
        319.5,
        239.5,
        Distortion::NONE,
        ImageSize::new(W, H),
    )
    .unwrap()
}

/// A picture of the board (10 x 7 squares, the first inner corner at the target origin, a white
/// margin of one square) seen from `camera_from_target`; grey beyond the margin.
fn render_board(camera_from_target: &Isometry3<f64>) -> image::GrayImage {
    let target_from_camera = camera_from_target.inverse();
    let origin = target_from_camera * Point3::origin();
    let c = camera();
    image::GrayImage::from_fn(W, H, |u, v| {
        let mut sum = 0.0f64;
        for sy in 0..4 {
            for sx in 0..4 {
                let px = u as f64 - 0.375 + sx as f64 * 0.25;
                let py = v as f64 - 0.375 + sy as f64 * 0.25;
                let ray = Vector3::new((px - c.cx_px) / c.fx_px, (py - c.cy_px) / c.fy_px, 1.0);
                let d = target_from_camera.rotation * ray;
                let s = -origin.z / d.z;
                let value = if s <= 0.0 || !s.is_finite() {
                    0.5
                } else {
                    let (x, y) = (
                        (origin.x + s * d.x) / SQUARE_M,
                        (origin.y + s * d.y) / SQUARE_M,
                    );
                    if !(-2.0..=10.0).contains(&x) || !(-2.0..=7.0).contains(&y) {
                        0.5
                    } else if !(-1.0..=9.0).contains(&x) || !(-1.0..=6.0).contains(&y) {
                        0.95
                    } else if (x.floor() as i64 + y.floor() as i64).rem_euclid(2) == 0 {
                        0.05
                    } else {
                        0.95
                    }
                };
                sum += value;
            }
        }
        image::Luma([(sum / 16.0 * 255.0).round() as u8])
    })
}

/// Joint configurations around a posture looking down at the board, each with its picture
/// (named in the pose file when `named`, else only in the folder, in order).
fn poses(dir: &Path, name: &str, n: usize, seed: u64, named: bool) -> PathBuf {
    let chain = urdf::read(&root().join("robot/ur5e/ur5e.urdf"))
        .unwrap()
        .chain("base_link", "tool0")
        .unwrap();
    let base_from_flange0 = chain.fk(&[0.3, -1.6, 1.8, -1.8, -1.57, 0.0]).unwrap();
    // The board 0.45 m in front of the camera at the observing posture, a little off-centre.
    let camera0 = base_from_flange0 * flange_from_camera();
    let base_from_target = camera0
        * Isometry3::from_parts(
            Translation3::new(-0.12, -0.075, 0.45),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 0.0),
        );
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut entries = Vec::new();
    let mut k = 0;
    for attempt in 0.. {
        if entries.len() == n {
            break;
        }
        assert!(
            attempt < 2000,
            "only {} of {n} poses see the board",
            entries.len()
        );
        let mut q = vec![0.3, -1.6, 1.8, -1.8, -1.57, 0.0];
        for v in q.iter_mut() {
            *v += rng.gen_range(-0.5..0.5);
        }
        let base_from_flange = chain.fk(&q).unwrap();
        let camera_from_target =
            flange_from_camera().inverse() * base_from_flange.inverse() * base_from_target;
        // Keep the poses where the whole board (with its margin) is in view and faces the camera.
        let c = camera();
        let visible = [(-1.0, -1.0), (9.0, -1.0), (-1.0, 6.0), (9.0, 6.0)]
            .iter()
            .all(|&(x, y)| {
                c.project(&(camera_from_target * Point3::new(x * SQUARE_M, y * SQUARE_M, 0.0)))
                    .is_some_and(|p: Point2<f64>| {
                        p.x > 10.0 && p.y > 10.0 && p.x < W as f64 - 10.0 && p.y < H as f64 - 10.0
                    })
            });
        // The board's normal within 60 degrees of the optical axis.
        let facing = (camera_from_target.rotation * Vector3::z()).z.abs() > 0.5;
        if visible && facing {
            let file = format!("{name}_{k:02}.png");
            render_board(&camera_from_target)
                .save(dir.join(&file))
                .unwrap();
            entries.push(if named {
                json!({"robot": {"joints": q}, "image": file})
            } else {
                json!({"robot": {"joints": q}})
            });
            k += 1;
        }
    }
    let path = dir.join(format!("{name}.json"));
    let file = json!({"units": "m", "setup": "eye_in_hand", "robot_poses_are": "base_from_flange", "poses": entries});
    std::fs::write(&path, serde_json::to_string_pretty(&file).unwrap()).unwrap();
    path
}

fn stereograsp(args: &[&std::ffi::OsStr]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_stereograsp"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn hand_eye_from_board_pictures_and_its_verification() {
    let dir = tempfile::tempdir().unwrap();
    let dir = dir.path().join("hand eye pictures");
    std::fs::create_dir_all(&dir).unwrap();
    let rig = StereoRig::new(camera(), camera(), Isometry3::translation(-0.06, 0.0, 0.0)).unwrap();
    let rig_path = dir.join("rig.toml");
    write_rig(&rig, std::slice::from_ref(&rig_path), None).unwrap();
    let calibration_poses = poses(&dir, "calibration", 12, 3, true);
    let out_path = dir.join("hand_eye.toml");
    let urdf_path = root().join("robot/ur5e/ur5e.urdf");
    let board = ["--pattern", "9x6", "--square-m", "0.03"].map(std::ffi::OsStr::new);
    let mut args: Vec<&std::ffi::OsStr> = ["calibrate", "hand-eye", "--poses"]
        .map(std::ffi::OsStr::new)
        .to_vec();
    args.extend([
        calibration_poses.as_os_str(),
        "--urdf".as_ref(),
        urdf_path.as_os_str(),
        "--calib".as_ref(),
        rig_path.as_os_str(),
        "--out".as_ref(),
        out_path.as_os_str(),
    ]);
    args.extend(board);
    // The expected noise of a PnP pose of this board at about 0.45 m (measured on these
    // pictures against the truth: 0.3-2 mrad, 0.01-0.3 mm).
    args.extend(
        [
            "--rotation-sigma-mrad",
            "1",
            "--translation-sigma-mm",
            "0.1",
        ]
        .map(std::ffi::OsStr::new),
    );
    let out = stereograsp(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let value: toml::Value = toml::from_str(&std::fs::read_to_string(&out_path).unwrap()).unwrap();
    let get = |v: &toml::Value| -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_float().unwrap())
            .collect()
    };
    let (t, q) = (
        get(&value["x"]["translation_m"]),
        get(&value["x"]["quaternion_xyzw"]),
    );
    let x = Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2])),
    );
    let truth = flange_from_camera();
    let rot_mrad = (truth.inverse() * x).rotation.angle() * 1e3;
    let trans_mm = (x.translation.vector - truth.translation.vector).norm() * 1e3;
    let norm = |v: Vec<f64>| v.iter().map(|a| a * a).sum::<f64>().sqrt();
    let sigma_rot = norm(get(&value["quality"]["sigma_rotation_mrad"]));
    let sigma_trans = norm(get(&value["quality"]["sigma_translation_mm"]));
    println!(
        "hand-eye from pictures: rotation error {rot_mrad:.3} mrad (sigma {sigma_rot:.3}), translation error {trans_mm:.3} mm (sigma {sigma_trans:.3})"
    );
    // The only noise is the corner detection in rendered pictures (up to 0.2 px): the error is
    // one draw from the reported distribution (within 3 sigma), and small enough to grasp with.
    assert!(
        rot_mrad < 3.0 * sigma_rot,
        "{rot_mrad} mrad against sigma {sigma_rot}"
    );
    assert!(
        trans_mm < 3.0 * sigma_trans,
        "{trans_mm} mm against sigma {sigma_trans}"
    );
    assert!(
        rot_mrad < 3.0 && trans_mm < 1.0,
        "{rot_mrad} mrad, {trans_mm} mm"
    );

    // Verification on new pictures: the board origin stays put in the base frame.
    // The check pictures in a folder of their own, given with --images (the pose file names none).
    let pictures = dir.join("check pictures");
    std::fs::create_dir_all(&pictures).unwrap();
    let check_poses = poses(&pictures, "check", 6, 11, false);
    std::fs::rename(&check_poses, dir.join("check.json")).unwrap();
    let check_poses = dir.join("check.json");
    let report = dir.join("verify.json");
    let mut args: Vec<&std::ffi::OsStr> = ["calibrate", "verify", "--poses"]
        .map(std::ffi::OsStr::new)
        .to_vec();
    args.extend([
        check_poses.as_os_str(),
        "--hand-eye".as_ref(),
        out_path.as_os_str(),
        "--urdf".as_ref(),
        urdf_path.as_os_str(),
        "--calib".as_ref(),
        rig_path.as_os_str(),
        "--images".as_ref(),
        pictures.as_os_str(),
        "--report".as_ref(),
        report.as_os_str(),
    ]);
    args.extend(board);
    let out = stereograsp(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let spread = report["max_mm"].as_f64().unwrap();
    println!("verify: largest deviation {spread:.3} mm");
    assert!(spread < 1.0, "{spread} mm");

    // A picture without a board is named in the error.
    image::GrayImage::from_pixel(W, H, image::Luma([128u8]))
        .save(pictures.join("check_00.png"))
        .unwrap();
    let out = stereograsp(&args);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("check_00.png") && stderr.contains("no 9x6 chessboard"),
        "{stderr}"
    );
}
