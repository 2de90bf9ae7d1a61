//! `stereograsp calibrate hand-eye` end to end: a pose file made from the UR5e model's forward
//! kinematics (joint angles) and the camera's view of a fixed target, with the noise on
//! the camera poses; the written calibration must hold the true transform within its own
//! reported standard deviations. Also the refusals: too few poses, rotations about one axis.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::process::Command;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde_json::json;
use stereograsp::robot::urdf;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn flange_from_camera() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.04, -0.06, 0.05),
        UnitQuaternion::from_euler_angles(0.05, -0.1, 1.57),
    )
}

fn base_from_target() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.5, 0.2, 0.0),
        UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3),
    )
}

fn pose_json(t: &Isometry3<f64>) -> serde_json::Value {
    let v = t.translation.vector;
    let q = t.rotation.coords;
    json!({"translation": [v.x, v.y, v.z], "quaternion_xyzw": [q.x, q.y, q.z, q.w]})
}

/// Joint configurations around a pose looking down at the table, and the camera's target pose
/// at each (with noise).
fn pose_file(n: usize, seed: u64, one_axis: bool) -> serde_json::Value {
    pose_file_spread(n, seed, one_axis, 0.35)
}

/// [`pose_file`] with the joints drawn within `+- spread_rad` of the observing posture.
fn pose_file_spread(n: usize, seed: u64, one_axis: bool, spread_rad: f64) -> serde_json::Value {
    let chain = urdf::read(&root().join("robot/ur5e/ur5e.urdf"))
        .unwrap()
        .chain("base_link", "tool0")
        .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let rot = Normal::new(0.0, 2e-3).unwrap();
    let trans = Normal::new(0.0, 2e-3).unwrap();
    let mut poses = Vec::new();
    for k in 0..n {
        let mut q = vec![0.3, -1.6, 1.8, -1.8, -1.57, 0.0];
        if one_axis {
            q[5] = 0.4 * k as f64; // only the last wrist joint turns
        } else {
            for v in q.iter_mut() {
                *v += rng.gen_range(-spread_rad..spread_rad);
            }
        }
        let base_from_flange = chain.fk(&q).unwrap();
        let camera_from_target =
            flange_from_camera().inverse() * base_from_flange.inverse() * base_from_target();
        let noisy = camera_from_target
            * Isometry3::from_parts(
                Translation3::new(
                    trans.sample(&mut rng),
                    trans.sample(&mut rng),
                    trans.sample(&mut rng),
                ),
                UnitQuaternion::from_scaled_axis(Vector3::new(
                    rot.sample(&mut rng),
                    rot.sample(&mut rng),
                    rot.sample(&mut rng),
                )),
            );
        poses.push(json!({"robot": {"joints": q}, "camera_from_target": pose_json(&noisy)}));
    }
    json!({"units": "m", "setup": "eye_in_hand", "robot_poses_are": "base_from_flange", "poses": poses})
}

fn run(dir: &std::path::Path, file: &serde_json::Value) -> (std::process::Output, PathBuf) {
    let poses = dir.join("robot poses.json");
    std::fs::write(&poses, serde_json::to_string_pretty(file).unwrap()).unwrap();
    let out = dir.join("hand eye.toml");
    let output = Command::new(env!("CARGO_BIN_EXE_stereograsp"))
        .args([
            "calibrate",
            "hand-eye",
            "--base",
            "base_link",
            "--tip",
            "tool0",
        ])
        .arg("--urdf")
        .arg(root().join("robot/ur5e/ur5e.urdf"))
        .arg("--poses")
        .arg(&poses)
        .arg("--out")
        .arg(&out)
        .arg("--report")
        .arg(dir.join("report.json"))
        .output()
        .unwrap();
    (output, out)
}

#[test]
fn hand_eye_from_joint_angles_recovers_the_camera_within_its_sigmas() {
    let dir = tempfile::tempdir().unwrap();
    let (output, out) = run(dir.path(), &pose_file(15, 5, false));
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let text = std::fs::read_to_string(&out).unwrap();
    let value: toml::Value = toml::from_str(&text).unwrap();
    assert_eq!(value["x_is"].as_str(), Some("flange_from_camera"));
    let get = |v: &toml::Value| -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_float().unwrap())
            .collect()
    };
    let t = get(&value["x"]["translation_m"]);
    let q = get(&value["x"]["quaternion_xyzw"]);
    let x = Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2])),
    );
    let truth = flange_from_camera();
    let rot_err = (truth.inverse() * x).rotation.angle();
    let trans_err = (x.translation.vector - truth.translation.vector).norm();
    let quality = &value["quality"];
    let norm = |v: Vec<f64>| v.iter().map(|a| a * a).sum::<f64>().sqrt();
    let sigma_rot = norm(get(&quality["sigma_rotation_mrad"])) * 1e-3;
    let sigma_trans = norm(get(&quality["sigma_translation_mm"])) * 1e-3;
    // The error is one draw from about the reported distribution: within 3 sigma (norms).
    assert!(
        rot_err < 3.0 * sigma_rot,
        "{rot_err} rad vs sigma {sigma_rot}\n{text}"
    );
    assert!(
        trans_err < 3.0 * sigma_trans,
        "{trans_err} m vs sigma {sigma_trans}\n{text}"
    );
    assert!(quality["leave_one_out_translation_mm"].as_float().is_some());
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("report.json")).unwrap()).unwrap();
    assert_eq!(report["residuals"].as_array().unwrap().len(), 15);
    assert_eq!(report["closed_form"].as_array().unwrap().len(), 3);
}

#[test]
fn degenerate_pose_sets_are_refused_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let (output, out) = run(dir.path(), &pose_file(6, 1, true));
    assert!(!output.status.success());
    let err = String::from_utf8_lossy(&output.stderr);
    assert!(
        err.contains("rotation axes") && err.contains("span only"),
        "{err}"
    );
    assert!(
        !out.exists(),
        "nothing is written for a refused calibration"
    );

    let (output, _) = run(dir.path(), &pose_file(2, 1, false));
    let err = String::from_utf8_lossy(&output.stderr);
    assert!(err.contains("2 poses given; at least 3"), "{err}");
}

/// `calibrate verify` on new poses: the target origin mapped into the base frame spreads as the
/// camera-pose noise predicts with the calibration just made, and by as much more as the poses'
/// turns make of an error, with one whose translation is 15 mm off (which `--max-spread-mm`
/// then refuses). The check poses turn the wrist more than the calibration's, as a user checking
/// a calibration should.
#[test]
fn verify_spreads_as_the_noise_predicts_and_catches_a_wrong_calibration() {
    let dir = tempfile::tempdir().unwrap();
    let (output, calibration) = run(dir.path(), &pose_file(15, 5, false));
    assert!(output.status.success());
    // New poses (another seed), the same noise: 2 mrad and 2 mm per axis on the camera poses.
    let file = pose_file_spread(10, 77, false, 0.8);
    let check_poses = dir.path().join("check poses.json");
    std::fs::write(&check_poses, serde_json::to_string(&file).unwrap()).unwrap();
    let verify = |hand_eye: &std::path::Path, extra: &[&str]| {
        let report = dir.path().join("verify.json");
        let out = Command::new(env!("CARGO_BIN_EXE_stereograsp"))
            .args(["calibrate", "verify"])
            .arg("--urdf")
            .arg(root().join("robot/ur5e/ur5e.urdf"))
            .arg("--poses")
            .arg(&check_poses)
            .arg("--hand-eye")
            .arg(hand_eye)
            .arg("--report")
            .arg(&report)
            .args(extra)
            .output()
            .unwrap();
        let value: Option<serde_json::Value> = std::fs::read_to_string(&report)
            .ok()
            .map(|t| serde_json::from_str(&t).unwrap());
        let _ = std::fs::remove_file(&report);
        (out, value)
    };
    let (out, report) = verify(&calibration, &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report = report.unwrap();
    assert_eq!(report["frame"], "base");
    let rms = report["rms_mm"].as_f64().unwrap();
    // Prediction: the noise multiplies camera_from_target on the right (target-frame
    // perturbation), so the target origin moves by the translation noise alone:
    // E|error|^2 = 3 s_t^2 per pose; about the mean, times (n - 1) / n.
    let poses = file["poses"].as_array().unwrap();
    let n = poses.len() as f64;
    let mean_sq = 3.0 * 2e-3f64.powi(2);
    let predicted_mm = (mean_sq * (n - 1.0) / n).sqrt() * 1e3;
    // 10 poses x 3 axes, 27 degrees of freedom about the mean: the sample RMS is within about
    // +-14 % (1 sigma) of its expectation, so +-40 % is 3 sigma; the calibration's own error
    // (a fraction of a millimetre) adds a little on top.
    assert!(
        rms > 0.6 * predicted_mm && rms < 1.45 * predicted_mm,
        "spread {rms:.2} mm against {predicted_mm:.2} mm predicted"
    );

    // The calibration with its translation 15 mm off along the flange's x axis.
    let text = std::fs::read_to_string(&calibration).unwrap();
    let mut value: toml::Value = toml::from_str(&text).unwrap();
    let tx = value["x"]["translation_m"][0].as_float().unwrap();
    value["x"]["translation_m"][0] = toml::Value::Float(tx + 0.015);
    let wrong = dir.path().join("wrong hand eye.toml");
    std::fs::write(&wrong, toml::to_string(&value).unwrap()).unwrap();
    let (out, wrong_report) = verify(&wrong, &[]);
    assert!(out.status.success());
    let wrong_rms = wrong_report.unwrap()["rms_mm"].as_f64().unwrap();
    // The error moves the mapped point by R_i d (R_i: base_from_flange's rotation, d the 15 mm):
    // its spread over the poses adds (in quadrature, independent of the noise) to the spread.
    let chain = urdf::read(&root().join("robot/ur5e/ur5e.urdf"))
        .unwrap()
        .chain("base_link", "tool0")
        .unwrap();
    let shifts: Vec<Vector3<f64>> = poses
        .iter()
        .map(|p| {
            let q: Vec<f64> = p["robot"]["joints"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            chain.fk(&q).unwrap().rotation * Vector3::new(0.015, 0.0, 0.0)
        })
        .collect();
    let mean_shift = shifts.iter().sum::<Vector3<f64>>() / n;
    let shift_spread_mm = (shifts
        .iter()
        .map(|v| (v - mean_shift).norm_squared())
        .sum::<f64>()
        / n)
        .sqrt()
        * 1e3;
    assert!(
        shift_spread_mm > 2.0 * predicted_mm,
        "the check poses turn too little to test anything: {shift_spread_mm:.2} mm"
    );
    let expected_wrong = (rms * rms + shift_spread_mm * shift_spread_mm).sqrt();
    println!(
        "spread {rms:.2} mm (predicted {predicted_mm:.2}); 15 mm off: {wrong_rms:.2} mm (expected {expected_wrong:.2})"
    );
    assert!(
        (wrong_rms / expected_wrong - 1.0).abs() < 0.25,
        "a 15 mm error spreads {wrong_rms:.2} mm, expected about {expected_wrong:.2} mm (calibration {rms:.2} mm)"
    );
    // A user's gate at three times the predicted spread: the calibration passes, the wrong one
    // is refused.
    let gate = format!("{:.2}", 3.0 * predicted_mm);
    let (out, _) = verify(&calibration, &["--max-spread-mm", &gate]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (out, _) = verify(&wrong, &["--max-spread-mm", &gate]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("exceeds --max-spread-mm"));
}
