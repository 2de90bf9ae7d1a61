//! `stereograsp calibrate stereo` end to end on OpenCV's stereo chessboard corners (13 pairs,
//! 9x6, 25 mm): the rig written in each format reads back as the same rig, the report carries the
//! figures a user checks, and bad corner files are refused with the file and the pair named.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use stereograsp::geometry::ImageSize;
use stereograsp::io::calib::{read_rig, ReadOptions};

fn corners() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/opencv_stereo_chessboard/opencv5.1_corners_subpix.csv")
}

fn calibrate(corner_file: &Path, out: &[&Path], extra: &[&str]) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_stereograsp"));
    cmd.args(["calibrate", "stereo", "--corners"])
        .arg(corner_file)
        .args(["--pattern", "9x6", "--square-m", "0.025"])
        .args(["--image-size", "640x480"]);
    for o in out {
        cmd.arg("--out").arg(o);
    }
    cmd.args(extra).output().unwrap()
}

#[test]
fn calibrates_the_opencv_sample_and_reports_how_good_it_is() {
    let dir = tempfile::tempdir().unwrap();
    let dir = dir.path().join("stereo calib"); // a path with a space
    let toml = dir.join("rig.toml");
    let report_path = dir.join("report.json");
    let out = calibrate(
        &corners(),
        &[&toml],
        &["--report", report_path.to_str().unwrap()],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report_path).unwrap()).unwrap();
    // All 13 pairs used (pair 2 is the poorest, kept with a warning).
    assert_eq!(report["views_given"], 13);
    assert_eq!(report["views_used"], 13);
    assert_eq!(report["per_view"].as_array().unwrap().len(), 13);
    let suspicious = report["views_suspicious"].as_array().unwrap();
    assert_eq!(suspicious.len(), 1, "{suspicious:?}");
    assert_eq!(suspicious[0]["pair_id"], "2");
    let rms = report["rms_px"].as_f64().unwrap();
    let epipolar = report["epipolar_px"].as_f64().unwrap();
    let baseline = report["baseline_m"].as_f64().unwrap();
    let convergence = report["convergence_deg"].as_f64().unwrap();
    assert!(rms > 0.0 && rms < 0.5, "{rms}");
    assert!(epipolar > 0.0 && epipolar < 0.5, "{epipolar}");
    // The sample rig: about 8 cm between nearly parallel cameras.
    assert!(baseline > 0.07 && baseline < 0.10, "{baseline}");
    assert!(convergence < 3.0, "{convergence}");
    let sigma_fx = report["sigma_left"]["fx_px"].as_f64().unwrap();
    assert!(sigma_fx > 0.0 && sigma_fx < 5.0, "{sigma_fx}");

    // The written rig is the reported one, and the OpenCV and ROS files hold the same rig.
    let options = ReadOptions {
        image_size: Some(ImageSize::new(640, 480)),
    };
    let rig = read_rig(std::slice::from_ref(&toml), &options).unwrap();
    assert!((rig.baseline_m() - baseline).abs() < 1e-9);
    // OpenCV's shipped left_intrinsics.yml: fx = 535.9157; the issue asks for 1 %.
    assert!(
        (rig.left.fx_px / 535.9157 - 1.0).abs() < 0.01,
        "{}",
        rig.left.fx_px
    );
    let yml = dir.join("rig.yml");
    let ros = dir.join("ros");
    for (path, format) in [(&yml, "opencv"), (&ros, "ros")] {
        let out = calibrate(&corners(), &[path], &["--format", format]);
        assert!(
            out.status.success(),
            "{format}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let back = read_rig(std::slice::from_ref(path), &options).unwrap();
        assert!(
            (back.left.fx_px - rig.left.fx_px).abs() < 1e-6,
            "{format}: fx {} vs {}",
            back.left.fx_px,
            rig.left.fx_px
        );
        assert!(
            (back.baseline_m() - rig.baseline_m()).abs() < 1e-9,
            "{format}"
        );
    }
}

#[test]
fn bad_corner_files_are_refused_with_the_file_and_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(corners()).unwrap();
    let case = |name: &str, contents: &str, expect: &[&str]| {
        let path = dir.path().join(name);
        std::fs::write(&path, contents).unwrap();
        let out = calibrate(&path, &[&dir.path().join("rig.toml")], &[]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{name}: accepted");
        assert!(stderr.contains(name), "{name}: {stderr}");
        for e in expect {
            assert!(stderr.contains(e), "{name}: no {e:?} in {stderr}");
        }
    };
    // Pair 7 without its right view.
    let one_sided: String = text
        .lines()
        .filter(|l| !l.starts_with("7,right,"))
        .map(|l| format!("{l}\n"))
        .collect();
    case("one sided.csv", &one_sided, &["pair 7", "no right view"]);
    // Two pairs are too few (Zhang's intrinsics need three views).
    let two: String = text
        .lines()
        .filter(|l| l.starts_with("pair_id") || ["1,", "3,"].iter().any(|p| l.starts_with(p)))
        .map(|l| format!("{l}\n"))
        .collect();
    case("two.csv", &two, &["2 views", "at least 3"]);
    case(
        "garbled.csv",
        &text.replacen("244.405670", "x", 1),
        &["line 2", "x_px"],
    );
    let missing = dir.path().join("missing.csv");
    let out = calibrate(&missing, &[&dir.path().join("rig.toml")], &[]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("missing.csv"));
}
