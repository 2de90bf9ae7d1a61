#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Localisation (issue 7) on freshly rendered scenes: the chain from boxes to grasp points
//! against the renderer's ground truth, the reasons given for objects it cannot locate, and the
//! `locate` and `experiment locate` commands.

use std::path::{Path, PathBuf};
use std::process::Command;

use nalgebra::{Matrix3, Point3, Vector3};
use stereograsp::experiment::locate::{graspable_objects, truth_pairs};
use stereograsp::perception::detect::iou;
use stereograsp::perception::detect::pairing::StereoPair;
use stereograsp::perception::image::GrayImage;
use stereograsp::perception::locate::{
    locate_objects, FailureReason, LocateConfig, Status, StereoImages, SupportPrior,
};
use stereograsp::sim::{RenderedScene, Renderer, SceneConfig};

/// What `stereograsp experiment locate --truth-boxes --scenes 300` measured with the shipped
/// settings (README.md, "Locating objects"): the median 3-D grasp-point error and the share of
/// objects located.
const MEDIAN_MM_300: f64 = 0.566;
const LOCATED_SHARE_300: f64 = 0.975;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn renderer(name: &str) -> Renderer {
    let config = SceneConfig::read(&root().join("config/scenes").join(name)).unwrap();
    Renderer::new(&config).unwrap()
}

fn grey(image: &image::RgbImage) -> GrayImage {
    GrayImage::from_dynamic(&image::DynamicImage::ImageRgb8(image.clone()))
}

fn locate(
    scene: &RenderedScene,
    pairs: &[StereoPair],
    config: &LocateConfig,
) -> Vec<stereograsp::perception::locate::LocatedObject> {
    let (left, right) = (grey(&scene.left.image), grey(&scene.right.image));
    let images = StereoImages {
        left: &left,
        right: &right,
        left_rgb: Some(&scene.left.image),
        right_rgb: Some(&scene.right.image),
    };
    locate_objects(&images, &scene.rig, pairs, &[], &SupportPrior::None, config)
        .unwrap()
        .objects
}

/// The chi-square distribution's 99.9 % point for 3 degrees of freedom.
const CHI2_3_999: f64 = 16.27;

/// Two grasp points of one object from two boxes: the same when both boxes were located from
/// the same points (the same counts of every later attempt's matches: the fits are the same);
/// when one needed a later attempt (more points, refined by a less precise patch, guided or by
/// a wider search, or fewer, without the ambiguous ones) the two must agree within the
/// covariance of `reference`: their normalised difference below [`CHI2_3_999`].
fn assert_same_grasp(
    located: &stereograsp::perception::locate::LocatedObject,
    reference: &stereograsp::perception::locate::LocatedObject,
    context: &str,
) {
    let attempts = |o: &stereograsp::perception::locate::LocatedObject| {
        (
            o.wide_patch_matches,
            o.guided_matches,
            o.wide_search_matches,
            o.ambiguous_matches,
        )
    };
    if attempts(located) == attempts(reference) {
        assert_eq!(
            located.grasp_point_in_left_m, reference.grasp_point_in_left_m,
            "{context}"
        );
        return;
    }
    let (Some(a), Some(b), Some(c)) = (
        located.grasp_point_in_left_m,
        reference.grasp_point_in_left_m,
        reference.covariance_m2,
    ) else {
        panic!("{context}: {located:?} against {reference:?}");
    };
    let e = Point3::from(a) - Point3::from(b);
    let c = Matrix3::from_fn(|i, j| c[i][j]);
    let q = (e.transpose() * c.try_inverse().unwrap() * e)[(0, 0)];
    assert!(
        q <= CHI2_3_999,
        "{context}: {:.2} mm apart, normalised {q:.1}",
        e.norm() * 1e3
    );
}

/// Fresh scenes (seeds no experiment or calibration used), truth boxes: the median error and
/// the located share must be no worse than the 300-scene figures by more than three standard
/// errors of this sample (median: `1.2533 * 1.4826 * MAD / sqrt(n)`; share: `sqrt(p (1 - p) / n)`), and no
/// located grasp point may be farther than 20 mm from its object's (a wrong object).
#[test]
fn fresh_scenes_are_located_within_the_error_bounds() {
    let renderer = renderer("tabletop_visible.toml");
    let config = LocateConfig::default();
    let mut errors_mm = Vec::new();
    let (mut objects, mut located) = (0usize, 0usize);
    for seed in 8_600_000..8_600_010u64 {
        let scene = renderer.render(seed).unwrap();
        let truth = graspable_objects(&scene.truth);
        let out = locate(&scene, &truth_pairs(&truth), &config);
        assert_eq!(out.len(), truth.len());
        for (o, t) in out.iter().zip(&truth) {
            objects += 1;
            if o.status != Status::Located {
                assert!(
                    o.reason.is_some() && o.grasp_point_in_left_m.is_none(),
                    "{o:?}"
                );
                continue;
            }
            located += 1;
            let g = Point3::from(o.grasp_point_in_left_m.unwrap());
            let e = (g - Point3::from(t.grasp_point_in_left_m)).norm();
            assert!(
                e < 0.02,
                "seed {seed}: a {} located {:.1} mm from its truth",
                t.class.name(),
                e * 1e3
            );
            // A located object has all it promises.
            assert!(o.covariance_m2.is_some() && o.axis_in_left.is_some() && o.inliers > 0);
            assert_eq!(o.yaw_rad.is_some(), o.shape == Some("cube"), "{o:?}");
            errors_mm.push(e * 1e3);
        }
    }
    let n = errors_mm.len() as f64;
    errors_mm.sort_by(|a, b| a.total_cmp(b));
    let median = errors_mm[errors_mm.len() / 2];
    let mut deviations: Vec<f64> = errors_mm.iter().map(|e| (e - median).abs()).collect();
    deviations.sort_by(|a, b| a.total_cmp(b));
    let mad = deviations[deviations.len() / 2];
    let bound = MEDIAN_MM_300 + 3.0 * 1.2533 * 1.4826 * mad / n.sqrt();
    assert!(
        median <= bound,
        "median error {median:.2} mm over {bound:.2} mm ({n} objects)"
    );
    let share = located as f64 / objects as f64;
    let p = LOCATED_SHARE_300;
    let low = p - 3.0 * (p * (1.0 - p) / objects as f64).sqrt();
    assert!(
        share >= low,
        "located {located} of {objects} ({share:.3}), under {low:.3}"
    );
}

/// The covariance of located grasp points, against the truth (the test): the mean of
/// `e^T C^-1 e` is within 50 % of 3, that of a chi-square with 3 degrees of freedom. Forty
/// fresh scenes, about 170 located objects: the errors' tails are heavier than a normal
/// distribution's, and the mean of a sample is set by its few tail objects. In the 300-scene
/// run (truth boxes, mean 2.73) the means of 40-scene blocks ranged over 1.8-3.3; in the build
/// before the cube faces' corner trim, those of 20-scene blocks ranged over 1.5-4.6, too wide
/// for the band.
#[test]
fn the_grasp_covariance_is_honest_on_average() {
    let renderer = renderer("tabletop_visible.toml");
    let config = LocateConfig::default();
    let mut nees = Vec::new();
    for seed in 8_700_000..8_700_040u64 {
        let scene = renderer.render(seed).unwrap();
        let truth = graspable_objects(&scene.truth);
        for (o, t) in locate(&scene, &truth_pairs(&truth), &config)
            .iter()
            .zip(&truth)
        {
            if let (Some(g), Some(c)) = (o.grasp_point_in_left_m, o.covariance_m2) {
                let e = Point3::from(g) - Point3::from(t.grasp_point_in_left_m);
                let c = Matrix3::from_fn(|a, b| c[a][b]);
                nees.push((e.transpose() * c.try_inverse().unwrap() * e)[(0, 0)]);
            }
        }
    }
    let n = nees.len();
    assert!(n >= 120, "only {n} objects located on 40 scenes");
    let mean = nees.iter().sum::<f64>() / n as f64;
    nees.sort_by(|a, b| a.total_cmp(b));
    eprintln!(
        "{n} objects: mean normalised error {mean:.2}, median {:.2}",
        nees[n / 2]
    );
    assert!(
        (1.5..=4.5).contains(&mean),
        "mean normalised error {mean:.2} over {n} objects, outside 3 +- 50 % (median {:.2}, largest {:.1})",
        nees[n / 2],
        nees[n - 1]
    );
}

/// Objects cut by the image border are refused with that reason, not located: those whose
/// truth box (pixel edges) reaches the image's edge.
#[test]
fn an_object_cut_by_the_border_is_refused_with_the_reason() {
    let renderer = renderer("tabletop.toml");
    let config = LocateConfig::default();
    for seed in 0..60u64 {
        let scene = renderer.render(seed).unwrap();
        let truth = graspable_objects(&scene.truth);
        let (w, h) = (
            scene.truth.image_size_px[0] as f64,
            scene.truth.image_size_px[1] as f64,
        );
        let cut: Vec<usize> = truth
            .iter()
            .enumerate()
            .filter(|(_, o)| {
                let b = o.box_left_px.unwrap();
                b[0] <= -0.5 || b[1] <= -0.5 || b[2] >= w - 0.5 || b[3] >= h - 0.5
            })
            .map(|(k, _)| k)
            .collect();
        if cut.is_empty() {
            continue;
        }
        let out = locate(&scene, &truth_pairs(&truth), &config);
        for k in cut {
            assert_eq!(out[k].status, Status::Failed, "{:?}", out[k]);
            assert!(
                matches!(out[k].failure, Some(FailureReason::CutByBorder { .. })),
                "{:?}",
                out[k].failure
            );
            assert!(out[k].reason.as_deref().unwrap().contains("image border"));
        }
        return;
    }
    panic!("no object cut by the border in 60 tabletop scenes");
}

/// An object whose pixels end one short of the image border is fully seen, not cut: the scene
/// generator places the objects of the fully visible scenes up to there, and their truth boxes
/// end one pixel from the image's edge. The 300 scenes of seeds 9 500 000 held five such
/// cubes, at these seeds: none of them is refused as cut by the border (with
/// `border_margin_px` 1.0 all five were), and four were located when this test was written (the
/// fifth has too few matches): the test fails if fewer than three are.
#[test]
fn an_object_one_pixel_from_the_border_is_not_cut() {
    let renderer = renderer("tabletop_visible.toml");
    let config = LocateConfig::default();
    let (mut tried, mut located) = (0, 0);
    for seed in [9_500_065u64, 9_500_075, 9_500_130, 9_500_261, 9_500_288] {
        let scene = renderer.render(seed).unwrap();
        let truth = graspable_objects(&scene.truth);
        let (w, h) = (
            scene.truth.image_size_px[0] as f64,
            scene.truth.image_size_px[1] as f64,
        );
        // One pixel from the edge, not reaching it: the outermost pixels are free.
        let near = |b: &[f64; 4]| {
            b[0].max(b[1]) > -0.5
                && b[2] < w - 0.5
                && b[3] < h - 0.5
                && (b[0] <= 0.5 || b[1] <= 0.5 || b[2] >= w - 1.5 || b[3] >= h - 1.5)
        };
        let edge: Vec<usize> = truth
            .iter()
            .enumerate()
            .filter(|(_, o)| {
                let (l, r) = (o.box_left_px.unwrap(), o.box_right_px.unwrap());
                (near(&l) || near(&r)) && l[0].min(l[1]).min(r[0]).min(r[1]) > -0.5
            })
            .map(|(k, _)| k)
            .collect();
        let out = locate(&scene, &truth_pairs(&truth), &config);
        for k in edge {
            tried += 1;
            located += usize::from(out[k].status == Status::Located);
            assert!(
                !matches!(out[k].failure, Some(FailureReason::CutByBorder { .. })),
                "seed {seed}: {:?}",
                out[k].reason
            );
        }
    }
    assert_eq!(tried, 5, "the five cubes one pixel from the border");
    assert!(located >= 3, "{located} of {tried} located");
}

/// A box on a surface without texture has no matches: it says so, and nothing is located.
#[test]
fn a_textureless_box_says_so() {
    let scene = renderer("tabletop_visible.toml").render(8_800_000).unwrap();
    let flat = image::RgbImage::from_pixel(1280, 720, image::Rgb([128, 128, 128]));
    let (left, right) = (grey(&flat), grey(&flat));
    let images = StereoImages {
        left: &left,
        right: &right,
        left_rgb: Some(&flat),
        right_rgb: Some(&flat),
    };
    let pair = StereoPair {
        class_name: "cylinder".to_string(),
        class_id: 0,
        left_index: 0,
        right_index: 0,
        box_left_px: [600.0, 300.0, 700.0, 400.0],
        box_right_px: [540.0, 300.0, 640.0, 400.0],
        confidence_left: 0.9,
        confidence_right: 0.9,
        epipolar_px: 0.0,
        centre_depth_m: 0.9,
    };
    let out = locate_objects(
        &images,
        &scene.rig,
        &[pair],
        &[],
        &SupportPrior::None,
        &LocateConfig::default(),
    )
    .unwrap();
    assert_eq!(out.objects.len(), 1);
    let o = &out.objects[0];
    assert_eq!(o.status, Status::Failed);
    assert!(
        matches!(
            o.failure,
            Some(FailureReason::Textureless { keypoints: 0, .. })
        ),
        "{:?}",
        o.failure
    );
    assert!(o.grasp_point_in_left_m.is_none());
}

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_stereograsp"))
}

fn render(dir: &Path, seed: u64) {
    let out = bin()
        .current_dir(root())
        .args([
            "render",
            "--scene",
            "config/scenes/tabletop_visible.toml",
            "--seed",
        ])
        .arg(seed.to_string())
        .arg("--out")
        .arg(dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `stereograsp locate` with the shipped detector on a rendered pair in a folder with spaces:
/// the JSON has the fields, the overlay is written, and with the camera pose the
/// support plane's normal comes from it.
#[test]
fn locate_command_writes_objects_and_an_overlay() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("a scene");
    render(&scene, 8_900_000);
    let truth = stereograsp::io::truth::read(&scene.join("truth.json")).unwrap();
    let pose = truth.world_from_left;
    let pose_arg: Vec<String> = pose
        .translation_m
        .iter()
        .chain(pose.quaternion_xyzw.iter())
        .map(|v| format!("{v}"))
        .collect();
    let json = scene.join("located objects.json");
    let overlay = scene.join("overlay.png");
    let out = bin()
        .current_dir(root())
        .arg("locate")
        .arg("--left")
        .arg(scene.join("left.png"))
        .arg("--right")
        .arg(scene.join("right.png"))
        .arg("--calib")
        .arg(scene.join("rig.toml"))
        .arg(format!("--camera-pose={}", pose_arg.join(",")))
        .arg("--json")
        .arg(&json)
        .arg("--overlay")
        .arg(&overlay)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(v["support"]["source"], "camera_pose");
    let objects = v["objects"].as_array().unwrap();
    assert!(!objects.is_empty());
    let mut located = 0;
    for o in objects {
        for key in [
            "class",
            "box_left_px",
            "box_right_px",
            "status",
            "reason",
            "grasp_point_in_left_m",
            "covariance_m2",
            "axis_in_left",
            "yaw_rad",
            "radius_m",
            "size_m",
            "inliers",
            "rms_m",
        ] {
            assert!(o.get(key).is_some(), "no `{key}` in {o}");
        }
        match o["status"].as_str().unwrap() {
            "located" => {
                located += 1;
                assert!(o["reason"].is_null());
                let g: Vec<f64> =
                    serde_json::from_value(o["grasp_point_in_left_m"].clone()).unwrap();
                let best = graspable_objects(&truth)
                    .iter()
                    .map(|t| {
                        (Point3::from(t.grasp_point_in_left_m) - Point3::new(g[0], g[1], g[2]))
                            .norm()
                    })
                    .fold(f64::INFINITY, f64::min);
                assert!(
                    best < 0.02,
                    "a located grasp point {:.1} mm from every object",
                    best * 1e3
                );
            }
            "failed" => assert!(o["reason"].is_string()),
            other => panic!("status {other}"),
        }
    }
    assert!(located > 0, "{v}");
    let img = image::open(&overlay).unwrap();
    assert_eq!((img.width(), img.height()), (1280, 720));
}

/// `stereograsp locate` on the rendered pair in `scene` with `config` and `extra` arguments,
/// writing `json`.
fn locate_pair(scene: &Path, config: &Path, extra: &[&str], json: &Path) -> std::process::Output {
    bin()
        .current_dir(root())
        .arg("locate")
        .arg("--left")
        .arg(scene.join("left.png"))
        .arg("--right")
        .arg(scene.join("right.png"))
        .arg("--calib")
        .arg(scene.join("rig.toml"))
        .arg("--config")
        .arg(config)
        .args(extra)
        .arg("--json")
        .arg(json)
        .output()
        .unwrap()
}

/// A config with an unknown key, and a camera pose with too few numbers, are refused with the
/// file, the field and what was expected; nothing is written.
#[test]
fn bad_locate_input_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("scene");
    render(&scene, 8_900_001);
    let config = dir.path().join("bad locate.toml");
    std::fs::write(&config, "[locate]\npixel_sigma = 0.1\n").unwrap();
    let json = dir.path().join("out.json");
    let run = |extra: &[&str], config: &Path| locate_pair(&scene, config, extra, &json);
    let out = run(&[], &config);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad locate.toml") && err.contains("pixel_sigma"),
        "{err}"
    );
    let out = run(
        &["--camera-pose", "0,0,1,0,0,0"],
        &root().join("config/locate.toml"),
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("camera-pose") || err.contains("camera_pose"),
        "{err}"
    );
    let out = run(
        &["--camera-pose=0,0,1,0,0,0,0"],
        &root().join("config/locate.toml"),
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--camera-pose"), "{err}");
    // A model error with a negative part, one in the older metric form, and negative
    // height-to-radius shares.
    for (text, expected) in [
        (
            "[locate.model_sigma_px]\ncone = [0.8, -1.0]\n",
            "model_sigma_px.cone",
        ),
        ("[locate.model_sigma_m]\ncone = 0.0003\n", "model_sigma_m"),
        (
            "[locate]\nmin_cylinder_height_to_radius = -1.0\n",
            "min_cylinder_height_to_radius",
        ),
        (
            "[locate]\nmin_cone_height_to_radius = -0.5\n",
            "min_cone_height_to_radius",
        ),
        (
            "[locate]\nkeypoint_grid_cells = 1000\n",
            "keypoint_grid_cells",
        ),
        (
            "detector_confidence_threshold = 1.5\n",
            "detector_confidence_threshold",
        ),
        (
            "faint_partner_threshold = -0.1\n",
            "faint_partner_threshold",
        ),
        // A wide patch no wider than the refinement's own, and a wide patch without noise.
        (
            "[locate]\nwide_refine_half_window_px = 4\n",
            "wide_refine_half_window_px",
        ),
        (
            "[locate]\nwide_refine_pixel_sigma_px = 0.0\n",
            "wide_refine_pixel_sigma_px",
        ),
        // A wider search no wider than the refinement's own, one reaching too far, and one
        // without noise.
        ("[locate]\nwide_search_px = 2\n", "wide_search_px"),
        ("[locate]\nwide_search_px = 20\n", "wide_search_px"),
        (
            "[locate]\nwide_search_pixel_sigma_px = -0.1\n",
            "wide_search_pixel_sigma_px",
        ),
        // A top sweep whose planes would be too fine to bound, and one whose rival test
        // could never refuse.
        ("[locate.top_sweep]\nstep_px = 0.0\n", "top_sweep"),
        ("[locate.top_sweep]\nmax_rival_share = 1.5\n", "top_sweep"),
        // A band that would narrow the box check, one that would keep an edge nothing shows,
        // and one that the table could never refute.
        ("[locate]\nband_excess_factor = 0.5\n", "band_excess_factor"),
        ("[locate]\nband_min_votes = 0\n", "band_min_votes"),
        (
            "[locate]\nband_max_table_share = 2.0\n",
            "band_max_table_share",
        ),
        // Colour votes where a colour nearer the table's could vote for the solid, and a gap
        // that no colour could pass.
        ("[locate]\nband_colour_ratio = 0.5\n", "band_colour_ratio"),
        ("[locate]\nband_colour_gap = -0.1\n", "band_colour_gap"),
        ("[locate]\nband_colour_gap = inf\n", "band_colour_gap"),
        // A surface fit whose flank band is empty, one that a handful of pixels could pass,
        // a covariance scaled to nothing, and an incidence gate no ray passes.
        (
            "[locate.cone_surface]\nradial_band = [0.8, 0.2]\n",
            "cone_surface",
        ),
        ("[locate.cone_surface]\nmin_samples = 2\n", "cone_surface"),
        (
            "[locate.cone_surface]\ncorrelation_factor = 0.0\n",
            "cone_surface",
        ),
        (
            "[locate.cone_surface]\nmin_incidence_cosine = 1.0\n",
            "cone_surface",
        ),
        (
            "[locate.model_sigma_px]\ncone_surface = [-1.0, 0.0]\n",
            "model_sigma_px.cone_surface",
        ),
    ] {
        std::fs::write(&config, text).unwrap();
        let out = run(&[], &config);
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("bad locate.toml") && err.contains(expected),
            "{err}"
        );
    }
    assert!(!json.exists());
}

/// The chain's own detector threshold (`detector_confidence_threshold` in the localisation
/// config) replaces the detector config's: at 1 no box is kept on a pair where the shipped
/// config finds objects.
#[test]
fn the_chains_detector_threshold_replaces_the_detector_configs() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("scene");
    render(&scene, 8_900_001);
    let strict = dir.path().join("strict locate.toml");
    std::fs::write(
        &strict,
        format!(
            "detect_config = {:?}\ndetector_model = {:?}\ndetector_confidence_threshold = 1.0\n",
            root().join("config/detect.toml"),
            root().join("models/shapes_yolov8n_int8.onnx")
        ),
    )
    .unwrap();
    for (config, finds) in [(root().join("config/locate.toml"), true), (strict, false)] {
        let json = dir.path().join("out.json");
        let out = locate_pair(&scene, &config, &[], &json);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
        let objects = v["objects"].as_array().unwrap();
        assert_eq!(!objects.is_empty(), finds, "{}: {v}", config.display());
    }
}

/// A pairing gate out of range in the detector config the localisation config names is refused
/// with that file, its section and the key; nothing is written.
#[test]
fn a_bad_pairing_gate_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("scene");
    render(&scene, 8_900_001);
    let shipped = std::fs::read_to_string(root().join("config/detect.toml")).unwrap();
    for (line, key) in [
        ("max_epipolar_px = -12.0", "max_epipolar_px"),
        ("depth_range_m = [5.0, 0.1]", "depth_range_m"),
        ("faint_below = 1.5", "faint_below"),
    ] {
        let detect = dir.path().join("bad detect.toml");
        let text = shipped
            .replace(
                "../models/",
                &format!("{}/", root().join("models").display()),
            )
            .replace("max_epipolar_px = 12.0", "")
            .replace("depth_range_m = [0.1, 5.0]", "")
            .replace("faint_below = 0.0", "")
            .replace("[pairing]", &format!("[pairing]\n{line}"));
        std::fs::write(&detect, text).unwrap();
        let config = dir.path().join("locate.toml");
        std::fs::write(
            &config,
            format!(
                "detect_config = {:?}\ndetector_model = {:?}\n",
                detect,
                root().join("models/shapes_yolov8n_int8.onnx")
            ),
        )
        .unwrap();
        let json = dir.path().join("out.json");
        let out = locate_pair(&scene, &config, &[], &json);
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("bad detect.toml") && err.contains("[pairing]") && err.contains(key),
            "{err}"
        );
        assert!(!json.exists());
    }
}

/// A cone that the shipped chain's detector finds at 0.22 in the left image and only at 0.105
/// in the right, below the chain's 0.15 (tuning seed 9 500 127), pairs with that faint box
/// (`faint_partner_threshold`) and is located, its grasp point within the covariance's 99.9 %
/// ellipsoid of the truth; without faint partners its left box stays alone. Every object
/// located without them is located with them.
#[test]
fn an_object_found_faintly_in_one_view_takes_that_box_as_its_partner() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("scene");
    render(&scene, 9_500_127);
    let truth: serde_json::Value =
        serde_json::from_slice(&std::fs::read(scene.join("truth.json")).unwrap()).unwrap();
    let boxed = |v: &serde_json::Value| -> Option<[f64; 4]> {
        let b: Vec<f64> = v.as_array()?.iter().filter_map(|x| x.as_f64()).collect();
        (b.len() == 4).then(|| [b[0], b[1], b[2], b[3]])
    };
    let vector = |v: &serde_json::Value| Vector3::from_fn(|i, _| v[i].as_f64().unwrap());
    let graspable: Vec<&serde_json::Value> = truth["objects"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|o| o["class"] != "distractor" && boxed(&o["box_left_px"]).is_some())
        .collect();
    let shipped = root().join("config/locate.toml");
    let text = std::fs::read_to_string(&shipped).unwrap();
    assert!(text.contains("\nfaint_partner_threshold = "), "{text}");
    let without = dir.path().join("no faint partners.toml");
    let absolute = |l: &str| {
        l.replace(
            "\"detect.toml\"",
            &format!("{:?}", root().join("config/detect.toml")),
        )
        .replace(
            "\"../models/shapes_yolov8n_int8.onnx\"",
            &format!("{:?}", root().join("models/shapes_yolov8n_int8.onnx")),
        )
    };
    let lines: Vec<String> = text
        .lines()
        .filter(|l| !l.starts_with("faint_partner_threshold"))
        .map(absolute)
        .collect();
    std::fs::write(&without, lines.join("\n")).unwrap();
    // Per truth object, the located output on it (left box IoU >= 0.5), if any, and the
    // outputs' reasons.
    let mut runs = Vec::new();
    for config in [&shipped, &without] {
        let json = dir.path().join("out.json");
        let out = locate_pair(&scene, config, &[], &json);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
        let objects = v["objects"].as_array().unwrap().clone();
        let on = |t: &serde_json::Value, o: &serde_json::Value| {
            let (Some(a), Some(b)) = (boxed(&o["box_left_px"]), boxed(&t["box_left_px"])) else {
                return false;
            };
            iou(&a, &b) >= 0.5
        };
        let located: Vec<Option<serde_json::Value>> = graspable
            .iter()
            .map(|t| {
                objects
                    .iter()
                    .find(|o| o["status"] == "located" && on(t, o))
                    .cloned()
            })
            .collect();
        let reasons: Vec<Vec<String>> = graspable
            .iter()
            .map(|t| {
                objects
                    .iter()
                    .filter(|o| on(t, o))
                    .filter_map(|o| o["reason"].as_str().map(String::from))
                    .collect()
            })
            .collect();
        runs.push((located, reasons));
    }
    let (with, _) = &runs[0];
    let (alone, alone_reasons) = &runs[1];
    let mut rescued = 0;
    for (k, t) in graspable.iter().enumerate() {
        match (&with[k], &alone[k]) {
            (None, Some(_)) => panic!("object {k} ({}) lost with faint partners", t["class"]),
            (Some(o), None) => {
                rescued += 1;
                assert_eq!(t["class"], "cone");
                assert_eq!(o["class"], "cone");
                assert!(
                    alone_reasons[k]
                        .iter()
                        .any(|r| r.starts_with("box unpaired")),
                    "{:?}",
                    alone_reasons[k]
                );
                let e = vector(&o["grasp_point_in_left_m"]) - vector(&t["grasp_point_in_left_m"]);
                let c = Matrix3::from_fn(|i, j| o["covariance_m2"][i][j].as_f64().unwrap());
                let nees = (e.transpose() * c.try_inverse().unwrap() * e)[(0, 0)];
                // The 99.9 % point of the chi-square distribution with 3 degrees of freedom.
                assert!(
                    nees < 16.27,
                    "normalised error {nees:.1}, error {:.2} mm",
                    e.norm() * 1e3
                );
            }
            _ => {}
        }
    }
    assert_eq!(rescued, 1);
}

/// `stereograsp experiment locate`: the shipped chain and the four ablations on the same
/// scenes, JSON and a report folder.
#[test]
fn experiment_locate_writes_the_report_with_every_ablation() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("locate report.json");
    let report = dir.path().join("report dir");
    let out = bin()
        .current_dir(root())
        .args([
            "experiment",
            "locate",
            "--scenes",
            "2",
            "--seed",
            "8950000",
            "--json",
        ])
        .arg(&json)
        .arg("--report")
        .arg(&report)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(v["boxes"], "detector");
    let names: Vec<&str> = v["variants"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "shipped",
            "brute_force_matching",
            "parallel_rig_model",
            "plain_least_squares",
            "circle_model_on_cones"
        ]
    );
    for x in v["variants"].as_array().unwrap() {
        assert!(x["objects"].as_u64().unwrap() > 0);
    }
    // The per-object outcomes (of the shipped chain) add up to its counts.
    let shipped = &v["variants"][0];
    let outcomes = v["objects"].as_array().unwrap();
    assert_eq!(outcomes.len() as u64, shipped["objects"].as_u64().unwrap());
    for kind in ["located", "missed"] {
        let n = outcomes.iter().filter(|o| o["outcome"] == kind).count() as u64;
        assert_eq!(n, shipped[kind].as_u64().unwrap(), "{kind}");
    }
    for o in outcomes {
        match o["outcome"].as_str().unwrap() {
            "located" => assert!(o["error_mm"].as_f64().unwrap() < 20.0),
            "wrong" => assert!(o["error_mm"].as_f64().unwrap() >= 20.0),
            "missed" => assert!(o["reason"].is_string() && o["error_mm"].is_null()),
            other => panic!("outcome {other}"),
        }
    }
    assert!(report.join("locate.md").exists() && report.join("objects.csv").exists());
    // The plots: the histogram counts every located object of the shipped chain, and the
    // scatter has a point per located object.
    let located = shipped["located"].as_u64().unwrap();
    let histogram = std::fs::read_to_string(report.join("error_histogram.svg")).unwrap();
    assert!(
        histogram.starts_with("<svg"),
        "{}",
        &histogram[..60.min(histogram.len())]
    );
    assert!(
        histogram.contains(&format!("(n = {located};")),
        "histogram of {located}"
    );
    let scatter = std::fs::read_to_string(report.join("error_vs_distance.svg")).unwrap();
    assert!(scatter.starts_with("<svg"));
    let classes: std::collections::BTreeSet<&str> = outcomes
        .iter()
        .filter(|o| o["outcome"] == "located")
        .map(|o| o["class"].as_str().unwrap())
        .collect();
    // One circle per located object and one per class in the legend.
    assert_eq!(
        scatter.matches("<circle").count() as u64,
        located + classes.len() as u64
    );
}

/// A second box on one object (the detector's two classes on it): one object is located, the
/// less confident box is refused as a duplicate, and the located one is as without the twin.
#[test]
fn a_second_box_on_one_object_is_a_duplicate_not_a_second_object() {
    let scene = renderer("tabletop_visible.toml").render(8_820_000).unwrap();
    let truth = graspable_objects(&scene.truth);
    let pairs = truth_pairs(&truth);
    let alone = locate(&scene, &pairs, &LocateConfig::default());
    let k = alone
        .iter()
        .position(|o| o.status == Status::Located)
        .expect("a located object in the scene");
    let mut twin = pairs[k].clone();
    twin.class_name = if twin.class_name == "cone" {
        "cylinder".to_string()
    } else {
        "cone".to_string()
    };
    twin.confidence_left = 0.5;
    twin.confidence_right = 0.5;
    for b in [&mut twin.box_left_px, &mut twin.box_right_px] {
        b[0] += 2.0;
        b[3] -= 2.0;
    }
    let mut with_twin = pairs.clone();
    with_twin.push(twin);
    let out = locate(&scene, &with_twin, &LocateConfig::default());
    assert_eq!(out[k].status, Status::Located);
    assert_eq!(out[k].grasp_point_in_left_m, alone[k].grasp_point_in_left_m);
    let twin_out = &out[pairs.len()];
    assert_eq!(twin_out.status, Status::Failed);
    assert!(
        matches!(twin_out.failure, Some(FailureReason::Duplicate { iou_left, .. }) if iou_left > 0.9),
        "{:?}",
        twin_out.failure
    );
}

/// The scene's distractors of `shape` (balls, flat boxes) that both images see.
fn distractors_seen_by_both(
    scene: &RenderedScene,
    shape: stereograsp::io::truth::Shape,
) -> Vec<&stereograsp::io::truth::TruthObject> {
    let graspable = graspable_objects(&scene.truth);
    scene
        .truth
        .objects
        .iter()
        .filter(|o| {
            o.shape == shape
                && !graspable.iter().any(|g| g.id == o.id)
                && o.box_left_px.is_some()
                && o.box_right_px.is_some()
        })
        .collect()
}

/// The truth pairs of the scene's graspable objects, then those of `distractors` labelled
/// The balls, capsules and flat boxes of `scene` that both cameras see.
fn distractors_of_every_kind(scene: &RenderedScene) -> Vec<&stereograsp::io::truth::TruthObject> {
    use stereograsp::io::truth::Shape;
    [Shape::Sphere, Shape::Capsule, Shape::Box]
        .into_iter()
        .flat_map(|shape| distractors_seen_by_both(scene, shape))
        .collect()
}

/// `class` (as the detector mislabels them), and where the distractors' pairs begin.
fn with_distractors_as(
    scene: &RenderedScene,
    distractors: &[&stereograsp::io::truth::TruthObject],
    class: &str,
) -> (usize, Vec<StereoPair>) {
    let mut pairs = truth_pairs(&graspable_objects(&scene.truth));
    let first = pairs.len();
    for mut pair in truth_pairs(distractors) {
        pair.class_name = class.to_string();
        pairs.push(pair);
    }
    (first, pairs)
}

/// The scene's balls (distractors) that both images see.
fn balls_seen_by_both(scene: &RenderedScene) -> Vec<&stereograsp::io::truth::TruthObject> {
    distractors_seen_by_both(scene, stereograsp::io::truth::Shape::Sphere)
}

/// Boxes on balls labelled cone, as the detector labels them (all 7 balls it boxed and the chain
/// located in the 300-scene run were boxed as cones). The fitted cone's base is wider than the
/// ball and does not fit in the box, so most are refused. Not all: a ball can pass as a
/// cylinder (on these seeds 3 of the 27 balls were located when this test was written; 0 in
/// the later builds, also once a box of class cone whose points show no cone was fitted as a
/// cylinder with the cylinder's checks, the rival ball among them: `cylinder_in_cone_box`);
/// the test fails if more than a quarter are (the binomial 95 % upper limit of 3 in 27 is
/// 0.29).
#[test]
fn most_balls_boxed_as_cones_are_not_located() {
    let renderer = renderer("tabletop_visible.toml");
    let (mut tried, mut located) = (0, 0);
    for seed in 8_830_000..8_830_040u64 {
        let scene = renderer.render(seed).unwrap();
        let balls = balls_seen_by_both(&scene);
        if balls.is_empty() {
            continue;
        }
        let (first_ball, pairs) = with_distractors_as(&scene, &balls, "cone");
        let out = locate(&scene, &pairs, &LocateConfig::default());
        for o in &out[first_ball..] {
            tried += 1;
            if o.status == Status::Located {
                located += 1;
            } else {
                assert!(
                    o.reason.is_some(),
                    "seed {seed}: a failure without a reason"
                );
            }
        }
    }
    assert!(tried >= 20, "only {tried} balls in 40 scenes");
    assert!(
        4 * located <= tried,
        "{located} of {tried} balls boxed as cones were located"
    );
}

/// Balls boxed twice, as a cone (0.9) and as a cylinder (0.4): where the geometry refutes the
/// cone, the cylinder box is tried, and a ball's cap passes for a top face with a rim. The
/// ball check refuses those (their points lie on a ball resting on the table better than on
/// the cylinder): on these seeds 1 of 43 balls was located when this test was written, 6
/// without the check; the test fails if more than 3 are.
#[test]
fn balls_boxed_as_cones_and_cylinders_are_not_located_as_cylinders() {
    let renderer = renderer("tabletop_visible.toml");
    let (mut tried, mut located, mut as_ball) = (0, 0, 0);
    for seed in 8_830_000..8_830_060u64 {
        let scene = renderer.render(seed).unwrap();
        let balls = balls_seen_by_both(&scene);
        if balls.is_empty() {
            continue;
        }
        let mut pairs = truth_pairs(&graspable_objects(&scene.truth));
        let first_ball = pairs.len();
        for pair in truth_pairs(&balls) {
            for (class, confidence) in [("cone", 0.9), ("cylinder", 0.4)] {
                let mut p = pair.clone();
                p.class_name = class.to_string();
                p.confidence_left = confidence;
                p.confidence_right = confidence;
                pairs.push(p);
            }
        }
        let out = locate(&scene, &pairs, &LocateConfig::default());
        for both in out[first_ball..].chunks(2) {
            tried += 1;
            located += usize::from(both.iter().any(|o| o.status == Status::Located));
            as_ball += usize::from(both.iter().any(|o| {
                o.reason
                    .as_deref()
                    .is_some_and(|r| r.contains("the points lie on a ball"))
            }));
        }
    }
    assert!(tried >= 40, "only {tried} balls in 60 scenes");
    assert!(as_ball > 0, "no ball refused as a ball");
    assert!(located <= 3, "{located} of {tried} balls were located");
}

/// Balls boxed as cubes (the detector boxes some balls' caps as cubes). A ball's cap passes for
/// a top face, and where no side face gives the footprint, the top face's rim does;
/// near the square's corners a round rim lies on the circle through its edges, not on the
/// corners, and the square is refused. Where two faces do give it, the points lie on a ball
/// resting on the table better than on the square column, and the cube is refused as a ball.
/// On these seeds 1 of 50 balls was located with the rim's check alone (7 refused as round when
/// that check was written), 3 without it; with the ball check none was (9 refused as round, 7
/// as balls). The test fails if any is, or if none is refused as round or as a ball.
#[test]
fn balls_boxed_as_cubes_are_not_located() {
    let renderer = renderer("tabletop_visible.toml");
    let (mut tried, mut located, mut as_round, mut as_ball) = (0, 0, 0, 0);
    for seed in 8_870_000..8_870_080u64 {
        let scene = renderer.render(seed).unwrap();
        let balls = balls_seen_by_both(&scene);
        if balls.is_empty() {
            continue;
        }
        let (first_ball, pairs) = with_distractors_as(&scene, &balls, "cube");
        let out = locate(&scene, &pairs, &LocateConfig::default());
        for o in &out[first_ball..] {
            tried += 1;
            located += usize::from(o.status == Status::Located);
            let reason = o.reason.as_deref().unwrap_or_default();
            as_round += usize::from(reason.contains("the top face's rim is round"));
            as_ball += usize::from(reason.contains("the points lie on a ball"));
        }
    }
    assert!(tried >= 40, "only {tried} balls in 80 scenes");
    assert!(as_round > 0, "no ball's rim refused as round");
    assert!(as_ball > 0, "no ball refused as a ball");
    assert_eq!(
        located, 0,
        "{located} of {tried} balls boxed as cubes were located"
    );
}

/// Boxes on cylinders labelled cone, as the detector labels some cylinders (24 of 417 in a
/// 300-scene run). A box of class cone whose points show no cone is fitted as a cylinder: a
/// cylinder located with its own class is located at the same grasp point when boxed as a
/// cone (within its covariance where the cone box needed a later attempt:
/// [`assert_same_grasp`]), or as a cone (a third of the points on a cone suffices in a box of
/// class cone), or refused with a reason. With `cylinder_in_cone_box` off, such boxes are refused ("boxed as a
/// cone"), never located as cylinders: it is the option that locates them.
#[test]
fn a_cylinder_boxed_as_a_cone_is_located_as_a_cylinder() {
    let renderer = renderer("tabletop_visible.toml");
    let refusing = LocateConfig {
        cylinder_in_cone_box: false,
        ..LocateConfig::default()
    };
    let (mut tried, mut as_cylinder, mut refused_as_no_cone) = (0, 0, 0);
    for seed in 8_840_000..8_840_020u64 {
        let scene = renderer.render(seed).unwrap();
        let truth = graspable_objects(&scene.truth);
        let pairs = truth_pairs(&truth);
        let own = locate(&scene, &pairs, &LocateConfig::default());
        let mut relabelled = pairs.clone();
        for p in relabelled.iter_mut().filter(|p| p.class_name == "cylinder") {
            p.class_name = "cone".to_string();
        }
        let out = locate(&scene, &relabelled, &LocateConfig::default());
        let off = locate(&scene, &relabelled, &refusing);
        for (k, o) in out.iter().enumerate() {
            assert_ne!(off[k].shape, Some("cylinder"), "seed {seed}: {:?}", off[k]);
            if pairs[k].class_name != "cylinder" || own[k].shape != Some("cylinder") {
                continue;
            }
            tried += 1;
            if let Some(reason) = off[k].reason.as_deref() {
                refused_as_no_cone += usize::from(reason.contains("boxed as a cone"));
            }
            match o.shape {
                Some("cylinder") => {
                    assert_eq!(o.status, Status::Located);
                    assert_same_grasp(o, &own[k], &format!("seed {seed}"));
                    as_cylinder += 1;
                }
                Some(_) => assert_eq!(o.shape, Some("cone"), "seed {seed}: {o:?}"),
                None => assert!(o.reason.is_some(), "seed {seed}: {o:?}"),
            }
        }
    }
    assert!(tried >= 20, "only {tried} located cylinders in 20 scenes");
    assert!(
        refused_as_no_cone > 0,
        "with the option off, none of {tried} cylinders was refused as no cone"
    );
    // 25 of 26 when this test was written (the other's points fitted a cone, a third of
    // them, that projects beyond its box: refused); the fits are the cylinder box's own, so
    // a change here is a change in how a cone box is fitted.
    assert!(
        10 * as_cylinder >= 9 * tried,
        "{as_cylinder} of {tried} cylinders boxed as cones were located as cylinders"
    );
}

/// The detector's other hypothesis decides where the geometry refutes the first: a cylinder
/// boxed as a cone (confidence 0.9) that also has a cylinder box on it (0.4, the same boxes) is
/// refused as a cone ("boxed as a cone"), and the cylinder box then locates it exactly as it
/// locates alone; the cone box fails as refuted, naming the cylinder box. One located as a cone
/// (its points showing a cone) keeps the cylinder box as a duplicate. With
/// `cylinder_in_cone_box` on (the default) the cone box is fitted as a cylinder itself (the
/// test above), so it is off for these checks, where every such cone box is refuted and the
/// twin is tried; with it on, at most one of the two boxes is located, a cylinder at its own
/// box's grasp point ([`assert_same_grasp`]).
#[test]
fn a_cone_box_refuted_by_the_geometry_gives_way_to_its_cylinder_twin() {
    let renderer = renderer("tabletop_visible.toml");
    let refusing = LocateConfig {
        cylinder_in_cone_box: false,
        ..LocateConfig::default()
    };
    let (mut refuted, mut located_on) = (0, 0);
    for seed in 8_840_000..8_840_020u64 {
        let scene = renderer.render(seed).unwrap();
        let pairs = truth_pairs(&graspable_objects(&scene.truth));
        let own = locate(&scene, &pairs, &LocateConfig::default());
        let mut hypotheses = pairs.clone();
        let mut twin_of = Vec::new();
        for (k, p) in pairs.iter().enumerate() {
            if p.class_name == "cylinder" && own[k].shape == Some("cylinder") {
                hypotheses[k].class_name = "cone".to_string();
                hypotheses[k].confidence_left = 0.9;
                hypotheses[k].confidence_right = 0.9;
                let mut twin = p.clone();
                twin.confidence_left = 0.4;
                twin.confidence_right = 0.4;
                twin_of.push((k, hypotheses.len()));
                hypotheses.push(twin);
            }
        }
        let out = locate(&scene, &hypotheses, &refusing);
        // With the option on, either box gives the cylinder its own box's grasp point (the
        // cone box itself, the twin then a duplicate, or the twin after the cone box).
        let on = locate(&scene, &hypotheses, &LocateConfig::default());
        for &(k, t) in &twin_of {
            let located: Vec<_> = [&on[k], &on[t]]
                .into_iter()
                .filter(|o| o.status == Status::Located)
                .collect();
            assert!(located.len() <= 1, "seed {seed}: both boxes located");
            if let [o] = located[..] {
                if o.shape == Some("cylinder") {
                    assert_same_grasp(o, &own[k], &format!("seed {seed}"));
                    located_on += 1;
                }
            }
        }
        for (k, t) in twin_of {
            let (first, twin) = (&out[k], &out[t]);
            match &first.failure {
                Some(FailureReason::Refuted {
                    class, own: why, ..
                }) => {
                    assert_eq!(class, "cylinder");
                    assert!(why.starts_with("fit rejected (cone)"), "seed {seed}: {why}");
                    assert_eq!(twin.status, Status::Located, "seed {seed}: {twin:?}");
                    assert_eq!(twin.shape, Some("cylinder"));
                    assert_eq!(twin.grasp_point_in_left_m, own[k].grasp_point_in_left_m);
                    refuted += usize::from(why.contains("boxed as a cone"));
                }
                // Located as a cone (its points show one): the twin stays a duplicate.
                None => {
                    assert_eq!(first.shape, Some("cone"), "seed {seed}: {first:?}");
                    assert!(matches!(
                        twin.failure,
                        Some(FailureReason::Duplicate { .. })
                    ));
                }
                other => panic!("seed {seed}: the cone box failed without its twin: {other:?}"),
            }
        }
    }
    // 26 when this test was written: the scenes are seeded, so fewer means a change.
    assert!(
        refuted >= 20,
        "only {refuted} cone boxes refuted in favour of their twins"
    );
    // With the option on, 26 located as cylinders at their own boxes' grasp points when this
    // test was written.
    assert!(
        located_on >= 20,
        "only {located_on} cylinders boxed twice located with the option on"
    );
}

/// A cube or square column stands at least as tall as its side. The detector boxes flat boxes
/// (the distractors, 8-20 mm tall) as cubes, and their two faces and top fit a cube's model:
/// a box of class cube on an object much lower than its side is refused with the heights,
/// never located. With the check off (`min_cube_height_to_side = 0`) the same boxes are
/// located, so it is the check that refuses them.
#[test]
fn a_box_of_class_cube_on_a_flat_box_is_refused() {
    let mut config =
        SceneConfig::read(&root().join("config/scenes/tabletop_visible.toml")).unwrap();
    config.objects.cube.side_m = stereograsp::sim::config::Range::new(0.04, 0.06);
    config.objects.cube.height_m = Some(stereograsp::sim::config::Range::new(0.01, 0.02));
    let renderer = Renderer::new(&config).unwrap();
    let unchecked = LocateConfig {
        min_cube_height_to_side: 0.0,
        ..LocateConfig::default()
    };
    let (mut flat, mut refused, mut located_unchecked) = (0, 0, 0);
    for seed in 8_850_000..8_850_012u64 {
        let scene = renderer.render(seed).unwrap();
        let truth = graspable_objects(&scene.truth);
        let pairs = truth_pairs(&truth);
        let out = locate(&scene, &pairs, &LocateConfig::default());
        let without = locate(&scene, &pairs, &unchecked);
        for (k, o) in out.iter().enumerate() {
            if pairs[k].class_name != "cube" {
                continue;
            }
            flat += 1;
            assert_ne!(o.status, Status::Located, "seed {seed}: {o:?}");
            let reason = o.reason.as_deref().unwrap();
            refused += usize::from(reason.contains("min_cube_height_to_side"));
            located_unchecked += usize::from(without[k].status == Status::Located);
        }
    }
    assert!(flat >= 12, "only {flat} flat boxes in 12 scenes");
    assert!(
        located_unchecked > 0 && refused >= located_unchecked,
        "{flat} flat boxes: {refused} refused for their height, {located_unchecked} located without the check"
    );
}

/// A cylinder stands at least as tall as its radius (`min_cylinder_height_to_radius`). The
/// detector boxed a flat box (a distractor, 8-20 mm tall) as a cylinder in a run of fresh seeds
/// (9 400 007), and its top's rim and points fitted a cylinder 17 mm tall with a radius of 30
/// mm. Boxes of class cylinder on flat boxes are refused, never located; with the check off
/// some of the same boxes are located (6 of 15 when this test was written), so it is the check
/// that refuses them.
#[test]
fn a_box_of_class_cylinder_on_a_flat_box_is_refused() {
    let renderer = renderer("tabletop_visible.toml");
    let unchecked = LocateConfig {
        min_cylinder_height_to_radius: 0.0,
        ..LocateConfig::default()
    };
    let (mut flat, mut refused, mut located_unchecked) = (0, 0, 0);
    for seed in 8_880_000..8_880_030u64 {
        let scene = renderer.render(seed).unwrap();
        let boxes = distractors_seen_by_both(&scene, stereograsp::io::truth::Shape::Box);
        if boxes.is_empty() {
            continue;
        }
        let (first, pairs) = with_distractors_as(&scene, &boxes, "cylinder");
        let out = locate(&scene, &pairs, &LocateConfig::default());
        let without = locate(&scene, &pairs, &unchecked);
        for (o, w) in out[first..].iter().zip(&without[first..]) {
            flat += 1;
            assert_ne!(o.status, Status::Located, "seed {seed}: {o:?}");
            refused += usize::from(
                o.reason
                    .as_deref()
                    .is_some_and(|r| r.contains("min_cylinder_height_to_radius")),
            );
            located_unchecked += usize::from(w.status == Status::Located);
        }
    }
    assert!(flat >= 12, "only {flat} flat boxes in 30 scenes");
    assert!(
        located_unchecked > 0 && refused >= located_unchecked,
        "{flat} flat boxes: {refused} refused for their height, {located_unchecked} located without the check"
    );
}

/// A cone stands at least 0.9 times as tall as its base radius (`min_cone_height_to_radius`).
/// A flat box (a distractor, 8-20 mm tall) boxed as a cone can show a slope that makes a squat
/// cone, its apex above the box's top. On scenes of flat boxes only (three each), boxed as cones:
/// every box that is located without the check as a cone squatter than that is refused with it,
/// for that reason, and the check refuses nothing else (every other box and every graspable
/// object gets the same outcome and grasp point both ways). 3 such cones in these 30 scenes when
/// this test was written.
#[test]
fn a_box_of_class_cone_on_a_flat_box_is_no_squat_cone() {
    let mut config =
        SceneConfig::read(&root().join("config/scenes/tabletop_visible.toml")).unwrap();
    config.objects.distractor.kinds = vec![stereograsp::sim::config::DistractorKind::FlatBox];
    config.objects.distractor.count = stereograsp::sim::config::CountRange::new(3, 3);
    let renderer = Renderer::new(&config).unwrap();
    // The points' check alone: the cone's surface fit, which also uses the ratio (its sweep's
    // lowest cone), off in both.
    let checked = LocateConfig {
        cone_surface_attempt: false,
        ..LocateConfig::default()
    };
    let unchecked = LocateConfig {
        min_cone_height_to_radius: 0.0,
        ..checked.clone()
    };
    let ratio = checked.min_cone_height_to_radius;
    let squat = |o: &stereograsp::perception::locate::LocatedObject| {
        o.status == Status::Located
            && o.shape == Some("cone")
            && o.height_m.unwrap() < ratio * o.radius_m.unwrap()
    };
    let (mut flat, mut squat_unchecked) = (0, 0);
    for seed in 8_890_000..8_890_030u64 {
        let scene = renderer.render(seed).unwrap();
        let boxes = distractors_seen_by_both(&scene, stereograsp::io::truth::Shape::Box);
        let (first, pairs) = with_distractors_as(&scene, &boxes, "cone");
        let out = locate(&scene, &pairs, &checked);
        let without = locate(&scene, &pairs, &unchecked);
        for (k, (o, w)) in out.iter().zip(&without).enumerate() {
            flat += usize::from(k >= first);
            assert!(!squat(o), "seed {seed}: {o:?}");
            if k >= first && squat(w) {
                squat_unchecked += 1;
                assert_ne!(o.status, Status::Located, "seed {seed}: {o:?}");
                let reason = o.reason.as_deref().unwrap();
                assert!(
                    reason.contains("min_cone_height_to_radius"),
                    "seed {seed}: {reason}"
                );
            } else {
                assert_eq!(o.status, w.status, "seed {seed}, box {k}: {o:?}");
                assert_eq!(
                    o.grasp_point_in_left_m, w.grasp_point_in_left_m,
                    "seed {seed}, box {k}"
                );
            }
        }
    }
    assert!(flat >= 60, "only {flat} flat boxes in 30 scenes");
    assert!(
        squat_unchecked > 0,
        "no flat box of {flat} located as a squat cone without the check: the test tests nothing"
    );
}

/// A box wider than its object on one side, in both images, by more than the excess and
/// shortfall tolerances together: the fitted solid, which reached at most the excess
/// tolerance beyond the old edge, falls short of the new one by more than
/// `max_box_shortfall_px`, so the fit is refused as only part of the object; with the check
/// off the same object is located. Boxes grown on the right, where no cone apex decides
/// anything (cones are left out: their apex may define the top edge). A cube located by its
/// outline (`from_outline`) is refused for its outline's shortfall.
#[test]
fn a_fit_that_falls_short_of_its_box_is_refused() {
    let renderer = renderer("tabletop_visible.toml");
    let config = LocateConfig::default();
    let unchecked = LocateConfig {
        max_box_shortfall_px: f64::INFINITY,
        ..LocateConfig::default()
    };
    let mut tried = 0;
    for seed in 8_840_000..8_840_010u64 {
        let scene = renderer.render(seed).unwrap();
        let truth = graspable_objects(&scene.truth);
        let pairs = truth_pairs(&truth);
        let alone = locate(&scene, &pairs, &config);
        for (k, o) in alone.iter().enumerate() {
            if o.status != Status::Located || o.shape == Some("cone") {
                continue;
            }
            let mut wide = pairs.clone();
            let pair = &mut wide[k];
            for b in [&mut pair.box_left_px, &mut pair.box_right_px] {
                let grow = config.max_box_excess_px
                    + config.max_box_excess_fraction * (b[2] - b[0])
                    + config.max_box_shortfall_px
                    + 2.0;
                b[2] += grow;
            }
            let w = scene.truth.image_size_px[0] as f64;
            if wide[k].box_left_px[2] > w - 2.0 || wide[k].box_right_px[2] > w - 2.0 {
                continue;
            }
            tried += 1;
            let out = locate(&scene, &wide, &config);
            match &out[k].failure {
                Some(FailureReason::FitRejected { detail, .. }) if !o.from_outline => {
                    assert!(detail.contains("inside the right edge"), "{detail}")
                }
                // A cube located by its outline: the points fail in the wide box as well (the
                // reason they give comes first), and then its outline's solid falls short.
                Some(
                    FailureReason::FitRejected { detail, .. }
                    | FailureReason::Degenerate { detail, .. },
                ) if o.from_outline => {
                    let outline = detail.split("; its outline: ").nth(1).unwrap_or_default();
                    assert!(outline.contains("inside the right edge"), "{detail}")
                }
                other => panic!("seed {seed}: a box too wide gave {other:?}"),
            }
            let off = locate(&scene, &wide, &unchecked);
            assert_eq!(off[k].status, Status::Located, "{:?}", off[k].reason);
        }
    }
    eprintln!("{tried} objects in boxes too wide refused");
    assert!(tried >= 10, "only {tried} objects tried");
}

/// The shipped settings, and the same with the band past a box's edge off
/// (`band_excess_factor` 1).
fn band_on_and_off() -> (LocateConfig, LocateConfig) {
    let off = LocateConfig {
        band_excess_factor: 1.0,
        ..LocateConfig::default()
    };
    (LocateConfig::default(), off)
}

/// A box short of its object on one side, as the detector's boxes are where an edge has
/// little contrast (README: a pale cone of the held-out scenes, its boxes 12-14 px short of its
/// right side in both images). Each object's boxes (truth boxes) are cut short on the right in
/// both images by 1.4 times the excess tolerance (`max_box_excess_px` plus
/// `max_box_excess_fraction` of the width), so that a solid fitted to the points left in them
/// reaches past the new edge by more than the tolerance. With the band off
/// (`band_excess_factor` 1) such fits are refused; with it on, an edge whose image shows the
/// solid is kept. The band only adds: no edge is kept with it off, and an object located with
/// it off is located with it on, at the same grasp point (within the covariance where the band
/// let an earlier attempt decide: [`assert_same_grasp`]). Each object it keeps lies within
/// 20 mm of its truth (not a wrong object), and over these scenes it keeps at least half of
/// those refused as beyond that edge (74 of 81 when this test was written, 78 since the band's
/// colour votes).
#[test]
fn a_box_short_of_its_object_is_kept_where_the_image_shows_the_solid() {
    let (on, off) = band_on_and_off();
    let (refused, kept_mm) = kept_past_cut_boxes(8_860_000..8_860_020, "right", &on, &off);
    assert!(refused >= 10, "only {refused} fits beyond their cut boxes");
    assert!(
        2 * kept_mm.len() >= refused,
        "{} of {refused} kept",
        kept_mm.len()
    );
}

/// A box short of its object at the bottom, as the detector's boxes are on a pale base against
/// a grey table (README: labelled cones of the tuning scenes, their boxes 10-12 px short of the
/// white paper at the bottom). There the solid meets the table, its projection and the table's
/// lie within a pixel of each other and stereo cannot tell them apart: the band's pixels vote
/// by colour (`band_colour_ratio`). Each object's truth boxes are cut short at the bottom in both
/// images by 1.4 times the excess tolerance. With colour votes off such fits are refused; with
/// them on, the colour votes only add: an object located with them off is located with them on
/// at the same grasp point (within the covariance where they let an earlier attempt decide:
/// [`assert_same_grasp`]). Each object they keep lies within 20 mm of its truth, and over these
/// scenes they keep at least half of those refused as beyond that edge with them off.
#[test]
fn a_box_short_of_its_base_is_kept_where_the_colour_past_it_is_the_solid_s() {
    let on = LocateConfig::default();
    let off = LocateConfig {
        band_colour_ratio: 0.0,
        ..LocateConfig::default()
    };
    let (refused, kept_mm) = kept_past_cut_boxes(8_897_000..8_897_020, "bottom", &on, &off);
    assert!(refused >= 10, "only {refused} fits beyond their cut boxes");
    assert!(
        2 * kept_mm.len() >= refused,
        "{} of {refused} kept",
        kept_mm.len()
    );
}

/// Locates the graspable objects of each scene of `seeds` with their truth boxes cut short at
/// `edge` (`"right"` or `"bottom"`) in both images by 1.4 times the excess tolerance, with `on`
/// and with `off`, which differ in what the band past a box's edge may keep, `on` keeping
/// more. Checks that `on` only adds: `off` keeps no edge where its band is off; an object
/// `off` locates, `on` locates at the same grasp point where both kept as many edges (within
/// the covariance where `on` kept more, which let an earlier attempt decide:
/// [`assert_same_grasp`]); an object only `on` locates had an edge kept and lies within 20 mm
/// of its truth (not a wrong object). Returns how many fits `off` refused as beyond that edge
/// and the errors of those `on` kept, in mm, sorted.
fn kept_past_cut_boxes(
    seeds: std::ops::Range<u64>,
    edge: &str,
    on: &LocateConfig,
    off: &LocateConfig,
) -> (usize, Vec<f64>) {
    let renderer = renderer("tabletop_visible.toml");
    let mut refused = 0;
    let mut errors_mm = Vec::new();
    for seed in seeds {
        let scene = renderer.render(seed).unwrap();
        let truth = graspable_objects(&scene.truth);
        let mut pairs = truth_pairs(&truth);
        for pair in &mut pairs {
            for b in [&mut pair.box_left_px, &mut pair.box_right_px] {
                let (side, from) = if edge == "right" { (2, 0) } else { (3, 1) };
                b[side] -=
                    1.4 * (on.max_box_excess_px + on.max_box_excess_fraction * (b[side] - b[from]));
            }
        }
        let with = locate(&scene, &pairs, on);
        let without = locate(&scene, &pairs, off);
        for (k, (a, b)) in with.iter().zip(&without).enumerate() {
            if off.band_excess_factor == 1.0 {
                assert_eq!(b.edges_shown_past_box, 0, "seed {seed}: {b:?}");
            }
            if b.status == Status::Located {
                assert_eq!(a.status, Status::Located, "seed {seed}: {a:?}");
                if a.edges_shown_past_box == b.edges_shown_past_box {
                    assert_eq!(
                        a.grasp_point_in_left_m, b.grasp_point_in_left_m,
                        "seed {seed}"
                    );
                } else {
                    assert_same_grasp(a, b, &format!("seed {seed}"));
                }
                continue;
            }
            let reason = b.reason.as_deref().unwrap_or_default();
            refused += usize::from(reason.contains(&format!("beyond the {edge} edge")));
            if a.status == Status::Located {
                assert!(a.edges_shown_past_box > 0, "seed {seed}: {a:?}");
                let g = Point3::from(a.grasp_point_in_left_m.unwrap());
                let t = Point3::from(truth[k].grasp_point_in_left_m);
                let off_mm = (g - t).norm() * 1e3;
                assert!(off_mm < 20.0, "seed {seed}: kept {off_mm:.1} mm off");
                errors_mm.push(off_mm);
            }
        }
    }
    errors_mm.sort_by(f64::total_cmp);
    let kept = errors_mm.len();
    let median = errors_mm.get(kept / 2).copied().unwrap_or(f64::NAN);
    eprintln!(
        "{kept} of {refused} kept past the {edge} edge, median {median:.2} mm off, {errors_mm:.2?}"
    );
    (refused, errors_mm)
}

/// The band must not let a distractor through: balls, capsules and flat boxes boxed as each
/// class (as the detector mislabels them), located with the band on and off. No distractor may
/// be located with an edge kept by the band: where the fitted solid reaches past a
/// distractor's box, the image there shows the table, or nothing either way (a flared base near
/// the table). The test fails as well if the band never had to decide.
#[test]
fn the_band_keeps_no_distractor_beyond_its_box() {
    let renderer = renderer("tabletop_visible.toml");
    let (on, off) = band_on_and_off();
    let (mut tried, mut decided) = (0, 0);
    for seed in 8_830_000..8_830_020u64 {
        let scene = renderer.render(seed).unwrap();
        let distractors = distractors_of_every_kind(&scene);
        if distractors.is_empty() {
            continue;
        }
        for class in ["cone", "cylinder", "cube"] {
            let (first, pairs) = with_distractors_as(&scene, &distractors, class);
            let with = locate(&scene, &pairs, &on);
            let without = locate(&scene, &pairs, &off);
            for (a, b) in with[first..].iter().zip(&without[first..]) {
                tried += 1;
                assert_eq!(
                    (a.edges_shown_past_box, a.status == Status::Located),
                    (0, b.status == Status::Located),
                    "seed {seed}, a distractor boxed as a {class}: {a:?}"
                );
                let reason = a.reason.as_deref().unwrap_or_default();
                decided += usize::from(reason.contains("pixels past the edge"));
            }
        }
    }
    eprintln!("{decided} of {tried} distractor boxes refused by the band");
    assert!(tried >= 60, "only {tried} distractor boxes");
    assert!(
        decided > 0,
        "the band decided no distractor's edge: the test tests nothing"
    );
}

/// Locates the graspable objects of each scene of `seeds` with `on` and with `off`, which differ
/// in one later attempt whose added matches `added` counts, and checks that the attempt only
/// ever adds: `off` never uses it; an object `off` locates, `on` locates exactly so (the same
/// grasp point, the same matches of every attempt, none of this one's); and an object only `on`
/// locates used it and lies within 20 mm of its truth (not a wrong object). Returns how many
/// objects only `on` located.
fn rescued_by(
    seeds: impl Iterator<Item = u64>,
    on: &LocateConfig,
    off: &LocateConfig,
    added: fn(&stereograsp::perception::locate::LocatedObject) -> usize,
) -> usize {
    // Without the cone's surface fit, which comes after every attempt these compare and would
    // locate from its flank, in `off`, a cone that the attempt locates in `on`.
    let without_surface = |c: &LocateConfig| LocateConfig {
        cone_surface_attempt: false,
        ..c.clone()
    };
    let (on, off) = (&without_surface(on), &without_surface(off));
    let renderer = renderer("tabletop_visible.toml");
    let mut rescued = 0;
    for seed in seeds {
        let scene = renderer.render(seed).unwrap();
        let truth = graspable_objects(&scene.truth);
        let pairs = truth_pairs(&truth);
        let with = locate(&scene, &pairs, on);
        let without = locate(&scene, &pairs, off);
        for (k, (a, b)) in with.iter().zip(&without).enumerate() {
            assert_eq!(added(b), 0, "seed {seed}: {b:?}");
            if b.status == Status::Located {
                assert_eq!(added(a), 0, "seed {seed}: {a:?}");
                assert_eq!(
                    (
                        a.wide_patch_matches,
                        a.guided_matches,
                        a.wide_search_matches
                    ),
                    (
                        b.wide_patch_matches,
                        b.guided_matches,
                        b.wide_search_matches
                    ),
                    "seed {seed}"
                );
                assert_eq!(
                    a.grasp_point_in_left_m, b.grasp_point_in_left_m,
                    "seed {seed}"
                );
            } else if a.status == Status::Located {
                assert!(added(a) > 0, "seed {seed}: {a:?}");
                let g = Point3::from(a.grasp_point_in_left_m.unwrap());
                let t = Point3::from(truth[k].grasp_point_in_left_m);
                assert!(
                    (g - t).norm() < 0.02,
                    "seed {seed}: rescued {:.1} mm off",
                    (g - t).norm() * 1e3
                );
                rescued += 1;
            }
        }
    }
    rescued
}

/// The wide patch's second attempt (`wide_refine_half_window_px`) only ever adds
/// ([`rescued_by`]): an object that the small patch's points locate is located exactly as with
/// the wide patch off, without wide-patch matches, and an object located with them was refused
/// with it off. Over 30 fresh
/// scenes it rescues at least one object (2 when this test was written; 13 of 1311 on the 300
/// held-out scenes, README), each within 20 mm of its truth (not a wrong object). The later
/// attempts (the guided matches, the wider search, the cube's outline and column refit) are
/// off for both, so that the patch's own effect shows (the next tests check theirs).
#[test]
fn the_wide_patch_only_tries_boxes_the_small_one_cannot_locate() {
    let on = LocateConfig {
        wide_search_px: 0,
        guided_max_height_m: 0.0,
        cube_outline_attempt: false,
        column_refit: false,
        ..LocateConfig::default()
    };
    let off = LocateConfig {
        wide_refine_half_window_px: 0,
        ..on.clone()
    };
    let rescued = rescued_by(8_890_000..8_890_030u64, &on, &off, |o| o.wide_patch_matches);
    assert!(
        rescued >= 1,
        "the wide patch rescued no object in 30 scenes"
    );
}

/// The guided attempt (`guided_max_height_m`), after the wide patch's, only ever adds, as the
/// wide patch does ([`rescued_by`]), each object it rescues within 20 mm of its truth. On the
/// development and validation seeds (truth boxes) it located 4 more objects, in the scenes
/// SEEDS_RESCUED, which are added to 20 fresh ones; when this test was written it rescued
/// those 4 (1.8-7.7 mm off) and one in the fresh scenes.
#[test]
fn guided_matches_only_try_boxes_the_earlier_attempts_cannot_locate() {
    const SEEDS_RESCUED: [u64; 4] = [9_100_007, 9_100_102, 9_100_118, 9_200_060];
    // The top sweep, the outline attempt and the column refit after it are off for both
    // (their own tests below), so that the guided matches' effect shows.
    let on = LocateConfig {
        top_sweep_attempt: false,
        cube_outline_attempt: false,
        column_refit: false,
        ..LocateConfig::default()
    };
    assert!(
        on.guided_max_height_m > 0.0,
        "the guided attempt is on by default"
    );
    let off = LocateConfig {
        guided_max_height_m: 0.0,
        ..on.clone()
    };
    let rescued = rescued_by(
        (8_892_000..8_892_020u64).chain(SEEDS_RESCUED),
        &on,
        &off,
        |o| o.guided_matches,
    );
    assert!(
        rescued >= SEEDS_RESCUED.len(),
        "the guided attempt rescued {rescued} objects, fewer than the {} scenes it rescued one in",
        SEEDS_RESCUED.len()
    );
}

/// The wider search's last attempt (`wide_search_px`: off by default, tried here at 4 px) only
/// ever adds, as the wide patch's second does ([`rescued_by`]), each object it rescues within
/// 20 mm of its truth. It rescues few (12 of 1311 on the 300 held-out scenes, README), so
/// the tuning scenes in which it rescued one (SEEDS_RESCUED) are added to 20 fresh ones; when
/// this test was written it rescued those 4 and 2 in the fresh scenes (0.34-7.40 mm off). The
/// guided attempt before it is off for both (it rescues two of those objects itself), and so
/// are the cube's outline attempt and column refit after it, so that the search's own effect
/// shows.
#[test]
fn the_wider_search_only_tries_boxes_the_earlier_attempts_cannot_locate() {
    const SEEDS_RESCUED: [u64; 4] = [9_100_007, 9_200_034, 9_200_094, 9_200_097];
    let off = LocateConfig {
        guided_max_height_m: 0.0,
        cube_outline_attempt: false,
        column_refit: false,
        ..LocateConfig::default()
    };
    assert_eq!(off.wide_search_px, 0, "the wider search is off by default");
    let on = LocateConfig {
        wide_search_px: 4,
        ..off.clone()
    };
    let rescued = rescued_by(
        (8_891_000..8_891_020u64).chain(SEEDS_RESCUED),
        &on,
        &off,
        |o| o.wide_search_matches,
    );
    assert!(
        rescued >= SEEDS_RESCUED.len(),
        "the wider search rescued {rescued} objects, fewer than the {} scenes it rescued one in",
        SEEDS_RESCUED.len()
    );
}

/// The ambiguity attempt (`ambiguity_attempt`) only ever adds ([`rescued_by`]): a box whose
/// points still contradict its shape after every other attempt is tried once more without the
/// matches whose patch also refines elsewhere on its line, and each object it rescues lies
/// within 20 mm of its truth. It rescues few (6 of 4151 objects with truth boxes on the tuning
/// and fresh seeds, README), so five scenes in which it rescued one (SEEDS_RESCUED; 0.09-2.07
/// mm off when this test was written) are added to 20 fresh ones (none rescued there).
#[test]
fn the_ambiguity_attempt_only_tries_boxes_whose_points_contradict_their_shape() {
    const SEEDS_RESCUED: [u64; 5] = [9_200_097, 9_300_063, 9_300_151, 9_400_051, 9_400_154];
    // The top sweep is off for both (it may rescue some of these before this attempt, and
    // follows it for others), and so are the cube's outline attempt after it (it locates a cube
    // of 9 300 151 that this attempt locates) and the column refit, so that the attempt's own
    // effect shows.
    let on = LocateConfig {
        top_sweep_attempt: false,
        cube_outline_attempt: false,
        column_refit: false,
        ..LocateConfig::default()
    };
    assert!(
        on.ambiguity_attempt,
        "the ambiguity attempt is on by default"
    );
    let off = LocateConfig {
        ambiguity_attempt: false,
        ..on.clone()
    };
    let rescued = rescued_by(
        (8_893_000..8_893_020u64).chain(SEEDS_RESCUED),
        &on,
        &off,
        |o| o.ambiguous_matches,
    );
    assert!(
        rescued >= SEEDS_RESCUED.len(),
        "the ambiguity attempt rescued {rescued} objects, fewer than the {} scenes it rescued one in",
        SEEDS_RESCUED.len()
    );
}

/// The top face's plane sweep (`top_sweep_attempt`) only ever adds ([`rescued_by`]): it tries
/// a cylinder's or cube's box that the guided matches left short of points, matching its top
/// face's patches near the one plane the sweep found unrivalled, and each object it rescues
/// lies within 20 mm of its truth. Striped top faces are what it is for (the descriptors and
/// the guided search take one stripe for the next); the tuning scenes in which it rescued one
/// (SEEDS_RESCUED: four striped cylinders, 0.24-1.04 mm off when this test was written) are
/// added to 20 fresh ones.
#[test]
fn the_top_sweep_only_tries_boxes_the_guided_matches_leave_short_of_points() {
    const SEEDS_RESCUED: [u64; 4] = [9_100_073, 9_100_101, 9_200_092, 9_500_040];
    // The cube's outline attempt and column refit after it are off for both, so that the
    // sweep's own effect shows.
    let on = LocateConfig {
        cube_outline_attempt: false,
        column_refit: false,
        ..LocateConfig::default()
    };
    assert!(on.top_sweep_attempt, "the top sweep is on by default");
    let off = LocateConfig {
        top_sweep_attempt: false,
        ..on.clone()
    };
    let rescued = rescued_by(
        (8_894_000..8_894_020u64).chain(SEEDS_RESCUED),
        &on,
        &off,
        |o| o.top_sweep_matches,
    );
    assert!(
        rescued >= SEEDS_RESCUED.len(),
        "the top sweep rescued {rescued} objects, fewer than the {} scenes it rescued one in",
        SEEDS_RESCUED.len()
    );
}

/// The column refit (`column_refit`): a cube whose points lie on a ball resting on the table
/// better than on its face-pair fit's square column (a checker or striped face matched in
/// pieces gives that fit a few side points' faces) is fitted again, to its points in 3-D and
/// its silhouette's corners. On the tuning scenes with truth boxes it located the cubes of
/// SEEDS_RESCUED (9 100 105 checkered, 0.8 mm off; 9 200 045 striped, 0.4 mm off, when this
/// test was written), and here each must be, within its covariance (the normalised error
/// below the 99.9 % point of chi-square, [`CHI2_3_999`]), with 10 fresh scenes added. It only
/// adds (it runs the attempts again only for a cube that all of them, the outline's included,
/// refused as a ball): with it off no object uses it, and an object located with it off is
/// located with it on at the same grasp point, without it. Balls boxed as cubes stay refused
/// (`balls_boxed_as_cubes_are_not_located` runs with it on).
#[test]
fn a_cube_whose_points_lie_on_a_ball_is_fitted_again_to_its_points_and_corners() {
    const SEEDS_RESCUED: [u64; 2] = [9_100_105, 9_200_045];
    let on = LocateConfig::default();
    assert!(on.column_refit, "the column refit is on by default");
    let off = LocateConfig {
        column_refit: false,
        ..on.clone()
    };
    let renderer = renderer("tabletop_visible.toml");
    let mut rescued = Vec::new();
    for seed in (8_896_000..8_896_010u64).chain(SEEDS_RESCUED) {
        let scene = renderer.render(seed).unwrap();
        let truth = graspable_objects(&scene.truth);
        let pairs = truth_pairs(&truth);
        let with = locate(&scene, &pairs, &on);
        let without = locate(&scene, &pairs, &off);
        for (k, (a, b)) in with.iter().zip(&without).enumerate() {
            assert!(!b.column_refit, "seed {seed}: {b:?}");
            if b.status == Status::Located {
                assert!(
                    a.status == Status::Located && !a.column_refit,
                    "seed {seed}: {a:?}"
                );
                assert_eq!(
                    a.grasp_point_in_left_m, b.grasp_point_in_left_m,
                    "seed {seed}"
                );
            } else if a.status == Status::Located {
                assert!(a.column_refit, "seed {seed}: {a:?}");
                assert_eq!(a.shape, Some("cube"), "seed {seed}");
                let e = Point3::from(a.grasp_point_in_left_m.unwrap())
                    - Point3::from(truth[k].grasp_point_in_left_m);
                let c = Matrix3::from(a.covariance_m2.unwrap()).transpose();
                let q = (e.transpose() * c.try_inverse().unwrap() * e)[(0, 0)];
                assert!(
                    q < CHI2_3_999,
                    "seed {seed}: {:.2} mm off, normalised error {q:.1}",
                    e.norm() * 1e3
                );
                rescued.push(seed);
            }
        }
    }
    eprintln!("rescued: {rescued:?}");
    for seed in SEEDS_RESCUED {
        assert!(
            rescued.contains(&seed),
            "seed {seed} not rescued: {rescued:?}"
        );
    }
}

/// The outline attempt (`cube_outline_attempt`) only ever adds ([`rescued_by`]): a cube whose
/// points, after every other attempt, give no square or contradict it is fitted to its outline
/// in both images. On the tuning scenes 9 500 000 (300, truth boxes) it located 6 more cubes,
/// in SEEDS_RESCUED (five striped, one speckled; 0.07-0.68 mm off when this test was written),
/// and changed nothing else; here each of them must be rescued, and within its covariance (the
/// normalised error below the 99.9 % point of chi-square, [`CHI2_3_999`]), with 10 fresh
/// scenes added. The column refit (`column_refit`), the attempt after it, is off.
#[test]
fn the_outline_only_tries_cubes_the_points_cannot_locate() {
    const SEEDS_RESCUED: [u64; 6] = [
        9_500_024, 9_500_063, 9_500_091, 9_500_136, 9_500_246, 9_500_289,
    ];
    assert!(
        LocateConfig::default().cube_outline_attempt,
        "the outline attempt is on by default"
    );
    // The column refit, which runs after the outline, off in both: with the outline off it
    // takes some of the cubes the outline would have located.
    let on = LocateConfig {
        column_refit: false,
        ..LocateConfig::default()
    };
    let off = LocateConfig {
        cube_outline_attempt: false,
        ..on.clone()
    };
    let rescued = rescued_by(
        (8_895_000..8_895_010u64).chain(SEEDS_RESCUED),
        &on,
        &off,
        |o| usize::from(o.from_outline),
    );
    assert!(
        rescued >= SEEDS_RESCUED.len(),
        "the outline rescued {rescued} cubes, fewer than the {} scenes it rescued one in",
        SEEDS_RESCUED.len()
    );
    let renderer = renderer("tabletop_visible.toml");
    for seed in SEEDS_RESCUED {
        let scene = renderer.render(seed).unwrap();
        let truth = graspable_objects(&scene.truth);
        let out = locate(&scene, &truth_pairs(&truth), &on);
        for (o, t) in out.iter().zip(&truth).filter(|(o, _)| o.from_outline) {
            assert_eq!(o.status, Status::Located, "seed {seed}");
            assert_eq!(o.shape, Some("cube"), "seed {seed}");
            let e = Point3::from(o.grasp_point_in_left_m.unwrap())
                - Point3::from(t.grasp_point_in_left_m);
            let c = Matrix3::from(o.covariance_m2.unwrap()).transpose();
            let q = (e.transpose() * c.try_inverse().unwrap() * e)[(0, 0)];
            assert!(
                q < CHI2_3_999,
                "seed {seed}: {:.2} mm off, normalised error {q:.1}",
                e.norm() * 1e3
            );
        }
    }
}

/// The shipped settings and the same without the cone's surface fit.
fn surface_on_and_off() -> (LocateConfig, LocateConfig) {
    let off = LocateConfig {
        cone_surface_attempt: false,
        ..LocateConfig::default()
    };
    (LocateConfig::default(), off)
}

/// Tall cones seen from nearly straight above at 0.3-0.5 m (`config/scenes/steep_cones.toml`,
/// fresh seeds 8 898 000-039, truth boxes): their flanks recede too steeply for keypoint
/// matching, and the boxes left short of points are located by their flank's pixels
/// (`LocateConfig::cone_surface_attempt`). Nothing located without the surface fit moves; each
/// cone only it locates is within the 99.9 % point of its covariance (3 degrees of freedom:
/// [`CHI2_3_999`]) and 2 mm of its truth; and it locates at least half of the cones that are
/// short of points without it (too few matches, or a degenerate fit). On 40 scenes of seed 7 700 000, 7 of 57 cones were
/// located only so, 0.01-0.37 mm off (README.md).
#[test]
fn a_tall_cone_seen_from_above_is_located_by_its_flank() {
    let renderer = renderer("steep_cones.toml");
    let (on, off) = surface_on_and_off();
    let (mut cones, mut short, mut rescued) = (0, 0, 0);
    for seed in 8_898_000..8_898_040u64 {
        let scene = renderer.render(seed).unwrap();
        let truth = graspable_objects(&scene.truth);
        let pairs = truth_pairs(&truth);
        let with = locate(&scene, &pairs, &on);
        let without = locate(&scene, &pairs, &off);
        for (k, (a, b)) in with.iter().zip(&without).enumerate() {
            cones += usize::from(truth[k].class.name() == "cone");
            assert!(!b.from_surface, "seed {seed}: {b:?}");
            short += usize::from(
                truth[k].class.name() == "cone"
                    && matches!(
                        b.failure,
                        Some(
                            FailureReason::TooFewMatches { .. } | FailureReason::Degenerate { .. }
                        )
                    ),
            );
            if b.status == Status::Located {
                assert!(!a.from_surface, "seed {seed}: {a:?}");
                assert_eq!(
                    a.grasp_point_in_left_m, b.grasp_point_in_left_m,
                    "seed {seed}"
                );
            } else if a.status == Status::Located {
                assert!(a.from_surface, "seed {seed}: {a:?}");
                assert_eq!(truth[k].class.name(), "cone", "seed {seed}");
                let e = Point3::from(a.grasp_point_in_left_m.unwrap())
                    - Point3::from(truth[k].grasp_point_in_left_m);
                let c = Matrix3::from_fn(|i, j| a.covariance_m2.unwrap()[i][j]);
                let nees = (e.transpose() * c.try_inverse().unwrap() * e)[(0, 0)];
                assert!(
                    nees < CHI2_3_999 && e.norm() < 0.002,
                    "seed {seed}: {:.2} mm off, normalised error {nees:.1}",
                    e.norm() * 1e3
                );
                rescued += 1;
            }
        }
    }
    eprintln!("{rescued} of {cones} cones located by their flank alone, {short} short of points without it");
    assert!(
        short >= 3,
        "only {short} cones short of points: the test tests nothing"
    );
    assert!(
        2 * rescued >= short,
        "{rescued} of {short} cones short of points located by their flank"
    );
}

/// Distractors (balls, capsules, flat boxes of 8 830 090-159, truth boxes) boxed as cones: the
/// surface fit locates none of them. Before its `min_samples` of 600 and its
/// `min_flank_gradient`, it located 4 of these (and 7 of 8 830 000-299): small, far boxes of
/// 200-310 samples, fitted by cones 0.9-3.1 times as tall as their radius (README.md).
#[test]
fn the_surface_fit_locates_no_distractor_boxed_as_a_cone() {
    let renderer = renderer("tabletop_visible.toml");
    let (on, off) = surface_on_and_off();
    let (mut tried, mut fitted) = (0, 0);
    for seed in 8_830_090..8_830_160u64 {
        let scene = renderer.render(seed).unwrap();
        let distractors = distractors_of_every_kind(&scene);
        if distractors.is_empty() {
            continue;
        }
        let (first, pairs) = with_distractors_as(&scene, &distractors, "cone");
        let with = locate(&scene, &pairs, &on);
        let without = locate(&scene, &pairs, &off);
        for (a, b) in with[first..].iter().zip(&without[first..]) {
            tried += 1;
            assert_eq!(
                a.status == Status::Located,
                b.status == Status::Located,
                "seed {seed}, a distractor boxed as a cone: {a:?}"
            );
            assert!(!a.from_surface, "seed {seed}: {a:?}");
            fitted += usize::from(
                a.reason
                    .as_deref()
                    .unwrap_or_default()
                    .contains("its surface"),
            );
        }
    }
    eprintln!("{fitted} of {tried} distractor boxes refused by the surface fit");
    assert!(tried >= 60, "only {tried} distractor boxes");
    assert!(
        fitted > 0,
        "the surface fit tried no distractor: the test tests nothing"
    );
}

/// A striped cylinder boxed as a cone (tuning seed 9 500 035: the detector's box on it was the
/// more confident of two, the cone's), short of points: the build without the cylinder rival
/// located it as a cone 135 mm tall, 30 mm off, its top's stripes agreeing with the cone a
/// period off. Its pixels fit a cylinder better, and it is refused so (truth boxes here).
#[test]
fn a_striped_cylinder_boxed_as_a_cone_is_refused_by_the_cylinder_rival() {
    let scene = renderer("tabletop_visible.toml").render(9_500_035).unwrap();
    let mut pairs = truth_pairs(&graspable_objects(&scene.truth));
    let k = pairs
        .iter()
        .position(|p| p.class_name == "cylinder" && (p.box_left_px[0] - 545.5).abs() < 1.0)
        .expect("the striped cylinder of 9 500 035");
    pairs[k].class_name = "cone".to_string();
    let out = locate(&scene, &pairs, &LocateConfig::default());
    let reason = out[k].reason.as_deref().unwrap_or_default();
    assert_eq!(out[k].status, Status::Failed, "{:?}", out[k]);
    assert!(reason.contains("fit a cylinder"), "{reason}");
}
