#![allow(clippy::unwrap_used, clippy::expect_used)]
// Literals are copied digit for digit from the files they check (17 significant digits, as OpenCV
// prints them), so the test reads like the file.
#![allow(clippy::excessive_precision)]
//! Calibration formats: round trips, conversions across formats, real OpenCV files, hand-made
//! samples in each format, bad input, and the `calib show`/`calib convert` commands.
//!
//! Data: `tests/data/opencv_stereo_chessboard/` (OpenCV's shipped calibration files) and
//! `tests/data/calib_samples/` (hand-made by `make_samples.py` there); see their READMEs.
//!
//! Tolerances: the writers print every number in a form that parses back to the same `f64`, so
//! direct round trips are exact up to the conversions between quaternion and matrix (about 1e-16;
//! asserted at 1e-12). The ROS pair goes through the rectification (`R = R2^T R1`,
//! `T = R2^T (R2 T)`), again exact up to rounding; asserted at 1e-9 as the brief of the format
//! asks. The samples were computed in Python from the same decimal inputs, so they agree with each
//! other to rounding (1e-12).

use std::path::{Path, PathBuf};
use std::process::Command;

use nalgebra::{Isometry3, Matrix3, Translation3};
use stereograsp::geometry::transform::{rotation_from_rpy, skew};
use stereograsp::geometry::{Distortion, ImageSize, PinholeCamera, Rectification, StereoRig};
use stereograsp::io::calib::opencv_yaml::format_number;
use stereograsp::io::calib::{
    middlebury, opencv_yaml, read_rig, write_rig, CalibError, CalibFormat, ReadOptions,
};

fn data(relative: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(relative)
}

fn sample(relative: &str) -> PathBuf {
    data(&format!("calib_samples/{relative}"))
}

/// A converging (toe-in 5 degrees), distorted rig with imperfect mounting; the right lens is
/// rational.
fn converging_rig() -> StereoRig {
    let size = ImageSize::new(1280, 720);
    let left = PinholeCamera::new(
        910.3,
        905.7,
        652.25,
        355.1,
        Distortion::from_opencv(&[-0.121, 0.052, 0.0008, -0.0004, 0.011]).unwrap(),
        size,
    )
    .unwrap();
    let right = PinholeCamera::new(
        915.0,
        912.4,
        630.8,
        366.2,
        Distortion::from_opencv(&[0.1, -0.02, 0.0003, -0.0001, 0.0, 0.3, 0.01, -0.002]).unwrap(),
        size,
    )
    .unwrap();
    let left_from_right = Isometry3::from_parts(
        Translation3::new(0.12, 0.003, -0.002),
        rotation_from_rpy(0.004, -10f64.to_radians(), 0.002),
    );
    StereoRig::new(left, right, left_from_right.inverse()).unwrap()
}

fn transform_distance(a: &StereoRig, b: &StereoRig) -> f64 {
    (a.right_from_left.to_homogeneous() - b.right_from_left.to_homogeneous()).norm()
}

fn camera_distance(a: &PinholeCamera, b: &PinholeCamera) -> f64 {
    assert_eq!(a.image_size, b.image_size);
    let da = a.distortion.to_array();
    let db = b.distortion.to_array();
    let d: f64 = da
        .iter()
        .zip(db)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    [
        a.fx_px - b.fx_px,
        a.fy_px - b.fy_px,
        a.cx_px - b.cx_px,
        a.cy_px - b.cy_px,
    ]
    .iter()
    .map(|v| v.abs())
    .fold(d, f64::max)
}

fn assert_same_rig(a: &StereoRig, b: &StereoRig, tolerance: f64, what: &str) {
    let dl = camera_distance(&a.left, &b.left);
    let dr = camera_distance(&a.right, &b.right);
    let dt = transform_distance(a, b);
    assert!(
        dl <= tolerance && dr <= tolerance && dt <= tolerance,
        "{what}: left {dl:.3e}, right {dr:.3e}, right_from_left {dt:.3e} (tolerance {tolerance:.0e})"
    );
}

fn no_options() -> ReadOptions {
    ReadOptions::default()
}

fn vga() -> ReadOptions {
    ReadOptions {
        image_size: Some(ImageSize::new(640, 480)),
    }
}

// ---------------------------------------------------------------------------------------------
// Round trips through files.

#[test]
fn round_trip_per_format_through_files() {
    let dir = tempfile::tempdir().unwrap();
    let rig = converging_rig();
    for (out, format, tolerance) in [
        (vec![dir.path().join("rig.toml")], CalibFormat::Toml, 1e-12),
        (
            vec![dir.path().join("rig.yml")],
            CalibFormat::OpenCvYaml,
            1e-12,
        ),
        (
            vec![dir.path().join("ros_out/")],
            CalibFormat::RosCameraInfo,
            1e-9,
        ),
        (
            vec![dir.path().join("l.yaml"), dir.path().join("r.yaml")],
            CalibFormat::RosCameraInfo,
            1e-9,
        ),
    ] {
        let written = write_rig(&rig, &out, None).unwrap();
        // Read back from what was written, detecting the format again.
        let read_from = if written.len() == 2 && out.len() == 1 {
            out.clone()
        } else {
            written.clone()
        };
        assert_eq!(CalibFormat::detect_paths(&read_from).unwrap(), format);
        let back = read_rig(&read_from, &no_options()).unwrap();
        assert_same_rig(&rig, &back, tolerance, format.name());
    }
    // Middlebury holds rectified rigs only.
    let rectified = Rectification::new(&rig).unwrap().rectified;
    let out = vec![dir.path().join("calib.txt")];
    write_rig(&rectified, &out, None).unwrap();
    let back = read_rig(&out, &no_options()).unwrap();
    assert_same_rig(&rectified, &back, 1e-12, "middlebury");
}

#[test]
fn conversion_chain_toml_opencv_ros_toml() {
    let dir = tempfile::tempdir().unwrap();
    let rig = converging_rig();
    assert!(rig.axes_converge() && rig.convergence_deg() > 9.0);
    let toml = vec![dir.path().join("a.toml")];
    write_rig(&rig, &toml, None).unwrap();
    let from_toml = read_rig(&toml, &no_options()).unwrap();
    let yml = vec![dir.path().join("b.yml")];
    write_rig(&from_toml, &yml, None).unwrap();
    let from_opencv = read_rig(&yml, &no_options()).unwrap();
    let ros = vec![dir.path().join("c")];
    write_rig(&from_opencv, &ros, Some(CalibFormat::RosCameraInfo)).unwrap();
    let from_ros = read_rig(&ros, &no_options()).unwrap();
    let toml2 = vec![dir.path().join("d.toml")];
    write_rig(&from_ros, &toml2, None).unwrap();
    let back = read_rig(&toml2, &no_options()).unwrap();
    assert_same_rig(&rig, &back, 1e-9, "TOML -> OpenCV -> ROS -> TOML");
}

// ---------------------------------------------------------------------------------------------
// OpenCV's own files.

#[test]
fn opencv_left_intrinsics_reads_as_one_camera() {
    let path = data("opencv_stereo_chessboard/left_intrinsics.yml");
    let camera = opencv_yaml::read_camera(&path, &no_options()).unwrap();
    // The exact values printed in the file.
    assert_eq!(camera.fx_px, 5.3591573396163199e+02);
    assert_eq!(camera.fy_px, 5.3591573396163199e+02);
    assert_eq!(camera.fx_px, 535.9157339616320);
    assert_eq!(camera.cx_px, 3.4228315473308373e+02);
    assert_eq!(camera.cy_px, 2.3557082909788173e+02);
    assert_eq!(
        camera.distortion.to_opencv(),
        vec![
            -2.6637260909660682e-01,
            -3.8588898922304653e-02,
            1.7831947042852964e-03,
            -2.8122100441115472e-04,
            2.3839153080878486e-01
        ]
    );
    assert_eq!(camera.image_size, ImageSize::new(640, 480));
    // Where a rig is needed, it says the file holds one camera.
    let e = read_rig(&[path], &no_options()).unwrap_err().to_string();
    assert!(
        e.contains("left_intrinsics.yml") && e.contains("one camera"),
        "{e}"
    );
}

#[test]
fn opencv_intrinsics_without_extrinsics() {
    let path = data("opencv_stereo_chessboard/intrinsics.yml");
    let e = read_rig(std::slice::from_ref(&path), &vga())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("intrinsics.yml") && e.contains("field `R`") && e.contains("missing"),
        "{e}"
    );
    // Even without an image size, the missing extrinsics are what is reported.
    let e = read_rig(std::slice::from_ref(&path), &no_options())
        .unwrap_err()
        .to_string();
    assert!(e.contains("field `R`"), "{e}");
    // Its cameras can be read, given the image size the file lacks.
    let e = opencv_yaml::read_cameras(&path, &no_options())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("intrinsics.yml") && e.contains("image size") && e.contains("--image-size"),
        "{e}"
    );
    let (left, right) = opencv_yaml::read_cameras(&path, &vga()).unwrap();
    assert_eq!(left.fx_px, 5.3480326845051309e+02);
    assert_eq!(left.cx_px, 3.3568643204394891e+02);
    assert_eq!(right.cy_px, 2.4205324573376600e+02);
    assert_eq!(right.distortion.k2, -1.1214173641213163e-01);
    assert_eq!(left.image_size, ImageSize::new(640, 480));
}

#[test]
fn opencv_intrinsics_and_extrinsics_as_two_files() {
    let paths = vec![
        data("opencv_stereo_chessboard/intrinsics.yml"),
        sample("opencv_extrinsics.yml"),
    ];
    let e = read_rig(&paths, &no_options()).unwrap_err().to_string();
    assert!(e.contains("image size"), "{e}");
    let rig = read_rig(&paths, &vga()).unwrap();
    let (left, _) =
        opencv_yaml::read_cameras(&data("opencv_stereo_chessboard/intrinsics.yml"), &vga())
            .unwrap();
    assert_eq!(rig.left, left);
    let t = rig.right_from_left.translation.vector;
    assert_eq!([t.x, t.y, t.z], [-0.1198, 0.0011, 0.0021]);
    // A size that disagrees with the file's is refused, naming the key it came from.
    let e = read_rig(
        &[sample("opencv_stereo.yml")],
        &ReadOptions {
            image_size: Some(ImageSize::new(1280, 720)),
        },
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("imageSize") && e.contains("640x480") && e.contains("1280x720"),
        "{e}"
    );
}

// ---------------------------------------------------------------------------------------------
// The hand-made samples: one rig in four files, each in its tool's layout.

#[test]
fn samples_of_one_rig_agree_across_formats() {
    let toml = read_rig(&[sample("rig.toml")], &no_options()).unwrap();
    let opencv = read_rig(&[sample("opencv_stereo.yml")], &no_options()).unwrap();
    let ros_folder = read_rig(&[sample("ros_pair")], &no_options()).unwrap();
    let ros_files = read_rig(
        &[sample("ros_pair/left.yaml"), sample("ros_pair/right.yaml")],
        &no_options(),
    )
    .unwrap();
    for (what, rig) in [
        ("opencv", &opencv),
        ("ros folder", &ros_folder),
        ("ros files", &ros_files),
    ] {
        assert_same_rig(&toml, rig, 1e-12, what);
    }
    assert_eq!(toml.left.fx_px, 534.8);
    assert_eq!(toml.image_size(), ImageSize::new(640, 480));
    assert!((toml.baseline_m() - 0.1198234534638357).abs() < 1e-15);
}

#[test]
fn middlebury_and_eth3d_samples() {
    let mb = read_rig(&[sample("middlebury_calib.txt")], &no_options()).unwrap();
    assert_eq!(mb.left.fx_px, 3997.684);
    assert_eq!(mb.right.cx_px - mb.left.cx_px, 1307.839 - 1176.728);
    assert_eq!(mb.right_from_left.translation.vector.x, -0.193001);
    assert_eq!(mb.image_size(), ImageSize::new(2964, 1988));
    let eth = read_rig(&[sample("eth3d_calib.txt")], &no_options()).unwrap();
    assert_eq!(eth.left, eth.right);
    assert!((eth.baseline_m() - 0.0600114).abs() < 1e-15);
    assert_eq!(
        middlebury::parse(
            &std::fs::read_to_string(sample("middlebury_calib.txt")).unwrap(),
            Path::new("x")
        )
        .unwrap()
        .ndisp,
        Some(280.0)
    );
}

// ---------------------------------------------------------------------------------------------
// Bad input: every error names the file and the field.

/// Replaces the `!!opencv-matrix` block of `key` in an OpenCV text.
fn replace_block(text: &str, key: &str, rows: usize, cols: usize, data: &[f64]) -> String {
    let start = text.find(&format!("\n{key}: !!opencv-matrix")).unwrap() + 1;
    let end = start + text[start..].find(" ]\n").unwrap() + 3;
    let values: Vec<String> = data.iter().map(|v| format_number(*v)).collect();
    format!(
        "{}{key}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ {} ]\n{}",
        &text[..start],
        values.join(", "),
        &text[end..]
    )
}

fn write_file(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(&path, text).unwrap();
    path
}

fn error_of(paths: &[PathBuf]) -> String {
    read_rig(paths, &no_options()).unwrap_err().to_string()
}

#[test]
fn bad_opencv_files_name_the_file_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let good = std::fs::read_to_string(sample("opencv_stereo.yml")).unwrap();
    let rig = read_rig(&[sample("opencv_stereo.yml")], &no_options()).unwrap();
    let r = rig
        .right_from_left
        .rotation
        .to_rotation_matrix()
        .into_inner();
    let row_major = |m: &Matrix3<f64>| -> Vec<f64> { m.transpose().iter().copied().collect() };

    let cases: Vec<(&str, String, &str, &str)> = vec![
        (
            "m1 2x3.yml",
            replace_block(&good, "M1", 2, 3, &[534.8, 0.0, 335.7, 0.0, 535.1, 240.6]),
            "M1",
            "2x3",
        ),
        (
            "nan t.yml",
            good.replace(
                "T: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: [ -1.1980000000000000e-01,",
                "T: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: [ .Nan,",
            ),
            "T",
            "NaN",
        ),
        (
            "scaled r.yml",
            replace_block(&good, "R", 3, 3, &row_major(&(r * 1.01))),
            "R",
            "orthonormal",
        ),
        (
            "negative f.yml",
            good.replace(
                "data: [ 5.3479999999999995e+02,",
                "data: [ -5.3479999999999995e+02,",
            ),
            "M1",
            "fx_px",
        ),
        (
            "bad e.yml",
            // E of the rig mirrored in its translation's y: a different calibration.
            {
                let mut t = rig.right_from_left.translation.vector;
                t.y = -t.y;
                replace_block(&good, "E", 3, 3, &row_major(&(skew(&t) * r)))
            },
            "E",
            "disagrees",
        ),
        (
            "bad f.yml",
            replace_block(&good, "F", 3, 3, &row_major(&(skew(&rig.right_from_left.translation.vector) * r))),
            "F",
            "disagrees",
        ),
        (
            "bad d.yml",
            replace_block(&good, "D2", 1, 6, &[0.0; 6]),
            "D2",
            "1x6",
        ),
    ];
    for (name, text, field, detail) in cases {
        assert_ne!(text, good, "{name}: the edit did not apply");
        let path = write_file(dir.path(), name, &text);
        let e = error_of(&[path]);
        assert!(
            e.contains(name) && e.contains(&format!("`{field}`")) && e.contains(detail),
            "{name}: {e}"
        );
    }

    // A syntax error gives the line.
    let broken = good.replace("   cols: 1\n", "   cols one\n");
    let path = write_file(dir.path(), "broken.yml", &broken);
    let e = error_of(&[path]);
    let line = good
        .lines()
        .position(|l| l == "   cols: 1")
        .map(|i| i + 1)
        .unwrap();
    assert!(
        e.contains("broken.yml") && e.contains(&format!("line {line}")) && e.contains("`T`"),
        "{e}"
    );
}

#[test]
fn bad_ros_files_name_the_file_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let left = std::fs::read_to_string(sample("ros_pair/left.yaml")).unwrap();
    let right = std::fs::read_to_string(sample("ros_pair/right.yaml")).unwrap();
    let l = write_file(dir.path(), "left.yaml", &left);
    let cases = [
        (
            "size/right.yaml",
            right.replace("image_width: 640", "image_width: 320"),
            "image_width",
            "320x480",
        ),
        (
            "model/right.yaml",
            right.replace("plumb_bob", "equidistant"),
            "distortion_model",
            "equidistant",
        ),
        (
            "baseline/right.yaml",
            right.replace("-61.109961266556205", "0.0"),
            "projection_matrix",
            "baseline",
        ),
        (
            "missing/right.yaml",
            right.replace("camera_matrix:", "camera_matrix_x:"),
            "camera_matrix",
            "missing",
        ),
    ];
    for (name, text, field, detail) in cases {
        assert_ne!(text, right, "{name}: the edit did not apply");
        let r = write_file(dir.path(), name, &text);
        let e = error_of(&[l.clone(), r]);
        assert!(
            e.contains(name) && e.contains(&format!("`{field}")) && e.contains(detail),
            "{name}: {e}"
        );
    }
    // One camera_info where a rig is needed.
    let e = error_of(&[l]);
    assert!(e.contains("left.yaml") && e.contains("right camera"), "{e}");
    // A folder without the right file.
    let lonely = dir.path().join("lonely");
    write_file(&lonely, "left.yaml", &left);
    let e = error_of(&[lonely]);
    assert!(e.contains("lonely") && e.contains("right.yaml"), "{e}");
}

#[test]
fn missing_garbage_and_mixed_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("no such rig.yml");
    let e = error_of(std::slice::from_ref(&missing));
    assert!(e.contains("no such rig.yml") && e.contains("read"), "{e}");

    let garbage = write_file(dir.path(), "garbage.yml", "\u{1}\u{2} lorem ipsum }{ ::\n");
    let e = error_of(&[garbage]);
    assert!(
        e.contains("garbage.yml") && e.contains("OpenCV") && e.contains("Middlebury"),
        "{e}"
    );
    let garbage_txt = write_file(dir.path(), "garbage.txt", "lorem ipsum\n");
    let e = error_of(&[garbage_txt]);
    assert!(e.contains("garbage.txt") && e.contains("line 1"), "{e}");
    let garbage_cv = write_file(
        dir.path(),
        "garbage cv.yml",
        "%YAML:1.0\nM1 !!opencv-matrix\n",
    );
    let e = error_of(&[garbage_cv]);
    assert!(e.contains("garbage cv.yml") && e.contains("line 2"), "{e}");

    let e = error_of(&[sample("rig.toml"), sample("opencv_stereo.yml")]);
    assert!(
        e.contains("rig.toml") && e.contains("opencv_stereo.yml"),
        "{e}"
    );
    let e = error_of(&[]);
    assert!(e.contains("no calibration file"), "{e}");
    assert!(matches!(
        read_rig(&[missing], &no_options()),
        Err(CalibError::Io { .. })
    ));
}

// ---------------------------------------------------------------------------------------------
// The command line.

fn stereograsp(args: &[&std::ffi::OsStr]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_stereograsp"))
        .args(args)
        .output()
        .unwrap()
}

fn show(files: &[&Path], extra: &[&str]) -> serde_json::Value {
    let mut args: Vec<&std::ffi::OsStr> = vec!["calib".as_ref(), "show".as_ref()];
    args.extend(files.iter().map(|p| p.as_os_str()));
    args.extend(extra.iter().map(|s| std::ffi::OsStr::new(*s)));
    let out = stereograsp(&args);
    assert!(
        out.status.success(),
        "calib show {files:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn number(json: &serde_json::Value, pointer: &str) -> f64 {
    json.pointer(pointer)
        .and_then(serde_json::Value::as_f64)
        .unwrap_or_else(|| panic!("no number at {pointer} in {json}"))
}

/// The values `calib show` must agree on for one rig.
const SHOWN: [&str; 10] = [
    "/baseline_m",
    "/convergence_deg",
    "/left/fx_px",
    "/left/fy_px",
    "/left/cx_px",
    "/right/fx_px",
    "/right/cy_px",
    "/left/distortion/0",
    "/right_from_left/translation_m/0",
    "/fundamental/2/2",
];

fn assert_same_shown(a: &serde_json::Value, b: &serde_json::Value, tolerance: f64) {
    for pointer in SHOWN {
        let (x, y) = (number(a, pointer), number(b, pointer));
        assert!((x - y).abs() <= tolerance, "{pointer}: {x} vs {y}");
    }
}

#[test]
fn cli_show_gives_the_same_rig_for_each_format() {
    let toml = show(&[&sample("rig.toml")], &[]);
    assert_eq!(toml["format"], "toml");
    assert_eq!(toml["image_size_px"], serde_json::json!([640, 480]));
    assert_eq!(number(&toml, "/left/fx_px"), 534.8);
    assert!((number(&toml, "/baseline_m") - 0.1198234534638357).abs() < 1e-15);
    assert_eq!(
        toml["left"]["distortion"].as_array().map(|a| a.len()),
        Some(5)
    );
    for key in ["quaternion_xyzw", "rpy_rad"] {
        assert!(toml["right_from_left"][key].is_array(), "{key}");
    }
    let opencv = show(&[&sample("opencv_stereo.yml")], &[]);
    assert_eq!(opencv["format"], "opencv");
    let ros = show(&[&sample("ros_pair")], &[]);
    assert_eq!(ros["format"], "ros");
    let ros2 = show(
        &[
            &sample("ros_pair/left.yaml"),
            &sample("ros_pair/right.yaml"),
        ],
        &[],
    );
    for other in [&opencv, &ros, &ros2] {
        assert_same_shown(&toml, other, 1e-12);
    }
    let two = show(
        &[
            &data("opencv_stereo_chessboard/intrinsics.yml"),
            &sample("opencv_extrinsics.yml"),
        ],
        &["--image-size", "640x480"],
    );
    assert_eq!(number(&two, "/left/fx_px"), 5.3480326845051309e+02);
    let mb = show(&[&sample("middlebury_calib.txt")], &[]);
    assert_eq!(mb["format"], "middlebury");
    assert_eq!(number(&mb, "/baseline_m"), 0.193001);
}

#[test]
fn cli_convert_then_show_round_trips_with_spaces_in_paths() {
    let dir = tempfile::tempdir().unwrap();
    let spaced = dir.path().join("my calib dir");
    let original = show(&[&sample("rig.toml")], &[]);
    let run = |args: &[&std::ffi::OsStr]| {
        let out = stereograsp(args);
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).to_string()
    };
    let os = |s: &'static str| -> &'static std::ffi::OsStr { std::ffi::OsStr::new(s) };
    let input = sample("rig.toml");
    let yml = spaced.join("stereo rig.yml");
    let printed = run(&[
        os("calib"),
        os("convert"),
        os("--in"),
        input.as_os_str(),
        os("--out"),
        yml.as_os_str(),
    ]);
    assert!(printed.contains("stereo rig.yml"), "{printed}");
    assert_same_shown(&original, &show(&[&yml], &[]), 1e-12);

    let ros_dir = spaced.join("ros pair");
    let printed = run(&[
        os("calib"),
        os("convert"),
        os("--in"),
        yml.as_os_str(),
        os("--out"),
        ros_dir.as_os_str(),
        os("--format"),
        os("ros"),
    ]);
    assert!(
        printed.contains("left.yaml") && printed.contains("right.yaml"),
        "{printed}"
    );
    assert_same_shown(&original, &show(&[&ros_dir], &[]), 1e-9);

    let (l, r) = (spaced.join("l cam.yaml"), spaced.join("r cam.yaml"));
    run(&[
        os("calib"),
        os("convert"),
        os("--in"),
        ros_dir.join("left.yaml").as_os_str(),
        os("--in"),
        ros_dir.join("right.yaml").as_os_str(),
        os("--out"),
        l.as_os_str(),
        os("--out"),
        r.as_os_str(),
    ]);
    let toml = spaced.join("back.toml");
    run(&[
        os("calib"),
        os("convert"),
        os("--in"),
        l.as_os_str(),
        os("--in"),
        r.as_os_str(),
        os("--out"),
        toml.as_os_str(),
    ]);
    assert_same_shown(&original, &show(&[&toml], &[]), 1e-9);

    // Middlebury needs a rectified rig: refused with the reason, then written with --rectify.
    let txt = spaced.join("calib.txt");
    let out = stereograsp(&[
        os("calib"),
        os("convert"),
        os("--in"),
        input.as_os_str(),
        os("--out"),
        txt.as_os_str(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("calib.txt") && stderr.contains("rectify first"),
        "{stderr}"
    );
    run(&[
        os("calib"),
        os("convert"),
        os("--in"),
        input.as_os_str(),
        os("--out"),
        txt.as_os_str(),
        os("--rectify"),
    ]);
    let mb = show(&[&txt], &[]);
    assert_eq!(number(&mb, "/convergence_deg"), 0.0);
    assert!((number(&mb, "/baseline_m") - number(&original, "/baseline_m")).abs() < 1e-12);
}

#[test]
fn cli_bad_file_fails_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let bad = write_file(
        dir.path(),
        "bad stereo.yml",
        "%YAML:1.0\nM1: !!opencv-matrix\n   rows: 3\n",
    );
    let out = stereograsp(&["calib".as_ref(), "show".as_ref(), bad.as_os_str()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("bad stereo.yml") && stderr.contains("M1"),
        "{stderr}"
    );
    let out = stereograsp(&[
        "calib".as_ref(),
        "show".as_ref(),
        sample("rig.toml").as_os_str(),
        "--image-size".as_ref(),
        "640by480".as_ref(),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("640by480"));
    for sub in ["show", "convert"] {
        let out = stereograsp(&["calib".as_ref(), sub.as_ref(), "--help".as_ref()]);
        assert!(out.status.success());
        assert!(String::from_utf8_lossy(&out.stdout).contains("--image-size"));
    }
}

// ---------------------------------------------------------------------------------------------
// The examples shipped in calib/.

/// `calib/` holds one rig in each format, written by this crate's writers; they must still read
/// back as the same rig (regenerate them with `calib convert` if a writer changes).
#[test]
fn shipped_examples_agree() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("calib");
    let rig = read_rig(&[root.join("example_rig.toml")], &no_options()).unwrap();
    let opencv = read_rig(&[root.join("example_opencv.yml")], &no_options()).unwrap();
    assert_same_rig(&rig, &opencv, 1e-12, "example_opencv.yml");
    let ros = read_rig(&[root.join("example_ros")], &no_options()).unwrap();
    assert_same_rig(&rig, &ros, 1e-9, "example_ros");
    let mb = read_rig(&[root.join("example_middlebury_calib.txt")], &no_options()).unwrap();
    let rectified = Rectification::new(&rig).unwrap().rectified;
    assert_same_rig(&rectified, &mb, 1e-9, "example_middlebury_calib.txt");
}

// ---------------------------------------------------------------------------------------------
// No input panics a parser.

mod no_panics {
    use super::*;
    use proptest::prelude::*;
    use stereograsp::io::calib::ros;

    fn parse_all(text: &str) {
        let p = Path::new("fuzz");
        let _ = opencv_yaml::parse_rig(&[(p, text)], &vga());
        let _ = opencv_yaml::parse_camera(text, p, &vga());
        let _ = ros::parse_camera_info(text, p, &vga());
        let _ = middlebury::parse(text, p).map(|c| c.to_rig(p, &no_options()));
        let _ = CalibFormat::detect(p, text);
    }

    proptest! {
        #[test]
        fn arbitrary_text(text in "\\PC{0,400}") {
            parse_all(&text);
        }

        /// The samples with a few characters replaced somewhere: near-valid files reach deeper
        /// into the parsers than random text.
        #[test]
        fn damaged_samples(at in 0usize..100_000, replacement in "[ \\[\\];:,.eE+0-9a-z!#\\n-]{0,4}", len in 0usize..4) {
            for name in ["opencv_stereo.yml", "ros_pair/right.yaml", "middlebury_calib.txt"] {
                let text = std::fs::read_to_string(sample(name)).unwrap();
                let start = at % text.len();
                let end = (start + len).min(text.len());
                parse_all(&format!("{}{}{}", &text[..start], replacement, &text[end..]));
            }
        }
    }
}
