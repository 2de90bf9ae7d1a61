//! Regression tests for calibration input that used to be accepted silently (found in review):
//! each must now be refused with the file and the field named.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

use stereograsp::io::calib::{read_rig, ReadOptions};

fn example(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("calib")
        .join(name)
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn error_of(paths: &[PathBuf]) -> String {
    read_rig(paths, &ReadOptions::default())
        .unwrap_err()
        .to_string()
}

#[test]
fn non_unit_quaternion_in_rig_toml_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(example("example_rig.toml")).unwrap();
    let start = text.find("quaternion_xyzw = [").unwrap();
    let end = start + text[start..].find(']').unwrap() + 1;
    let bad = format!(
        "{}quaternion_xyzw = [0.1, 0.2, 0.3, 0.4]{}",
        &text[..start],
        &text[end..]
    );
    let p = write(dir.path(), "rig.toml", &bad);
    let e = error_of(&[p]);
    assert!(
        e.contains("rig.toml") && e.contains("right_from_left") && e.contains("unit quaternion"),
        "{e}"
    );
}

fn ros_pair_with_right_projection(dir: &Path, edit: impl Fn(&str) -> String) -> Vec<PathBuf> {
    let left = std::fs::read_to_string(example("example_ros/left.yaml")).unwrap();
    let right = std::fs::read_to_string(example("example_ros/right.yaml")).unwrap();
    vec![
        write(dir, "left.yaml", &left),
        write(dir, "right.yaml", &edit(&right)),
    ]
}

#[test]
fn ros_projection_with_negative_focal_length_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let paths = ros_pair_with_right_projection(dir.path(), |t| {
        t.replace(
            "data: [842.019785040579, 0.0, 672.41",
            "data: [-842.019785040579, 0.0, 672.41",
        )
    });
    let e = error_of(&paths);
    assert!(
        e.contains("right.yaml") && e.contains("projection_matrix") && e.contains("positive"),
        "{e}"
    );
}

#[test]
fn ros_pair_with_different_rectified_cameras_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let paths = ros_pair_with_right_projection(dir.path(), |t| {
        t.replace(
            "data: [842.019785040579, 0.0, 672.41",
            "data: [900.0, 0.0, 672.41",
        )
    });
    let e = error_of(&paths);
    assert!(
        e.contains("right.yaml")
            && e.contains("projection_matrix")
            && e.contains("shares one camera matrix"),
        "{e}"
    );
}

#[test]
fn middlebury_cameras_with_different_focal_lengths_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(example("example_middlebury_calib.txt")).unwrap();
    let bad = text.replacen("cam1=[842.019785040579 0", "cam1=[850 0", 1);
    assert_ne!(bad, text);
    let p = write(dir.path(), "calib.txt", &bad);
    let e = error_of(&[p]);
    assert!(
        e.contains("calib.txt") && e.contains("cam1") && e.contains("fx"),
        "{e}"
    );
}

#[test]
fn reflection_is_called_a_reflection() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(example("example_opencv.yml")).unwrap();
    // Negate the whole R: orthonormal, det -1.
    let start = text.find("R: !!opencv-matrix").unwrap();
    let data = start + text[start..].find("data: [").unwrap() + "data: [".len();
    let end = data + text[data..].find(']').unwrap();
    let negated: Vec<String> = text[data..end]
        .split(',')
        .map(|v| format!("{:e}", -v.trim().parse::<f64>().unwrap()))
        .collect();
    let bad = format!("{}{}{}", &text[..data], negated.join(", "), &text[end..]);
    let p = write(dir.path(), "stereo.yml", &bad);
    let e = error_of(&[p]);
    assert!(
        e.contains("stereo.yml") && e.contains("`R`") && e.contains("reflection"),
        "{e}"
    );
}

#[test]
fn a_missing_file_is_reported_once() {
    let out = Command::new(env!("CARGO_BIN_EXE_stereograsp"))
        .args(["calib", "show", "/nonexistent/dir/rig.toml"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let msg = String::from_utf8_lossy(&out.stderr);
    assert!(msg.contains("/nonexistent/dir/rig.toml"), "{msg}");
    assert_eq!(msg.matches("No such file").count(), 1, "{msg}");
}
