//! SURF-style features and stereo matching: invariance, matching on rendered scenes, the CLI.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::process::Command;

use nalgebra::Point2;
use stereograsp::experiment::features::{
    evaluate_rendered, evaluate_rendered_again, evaluate_rendered_guided, evaluate_rendered_rivals,
    evaluate_rendered_wide, ideal_rectified_rig, MatchCounts, MatchSummary, Refused, RivalCounts,
};
use stereograsp::experiment::repeatability::{
    left_view_square, repeatability as repeatability_share, warp, Turn,
};
use stereograsp::geometry::rectify::Rectification;
use stereograsp::geometry::ImageSize;
use stereograsp::perception::features::pipeline::{rival_match, MatcherKind, StereoFeatureConfig};
use stereograsp::perception::features::{detect_and_describe, Keypoint, PixelRect, SurfConfig};
use stereograsp::perception::image::GrayImage;
use stereograsp::sim::config::SceneConfig;
use stereograsp::sim::output::{write_scene, WriteOptions};
use stereograsp::sim::render::{render_scene, RenderedScene};

fn scene(name: &str, seed: u64) -> RenderedScene {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("config/scenes")
        .join(format!("{name}.toml"));
    render_scene(&SceneConfig::read(&path).unwrap(), seed).unwrap()
}

/// A 400x400 crop of a rendered tabletop scene (table grain, objects, shadows).
fn rendered_texture() -> GrayImage {
    left_view_square(&scene("tabletop", 1), 440, 160, 400).unwrap()
}

/// Repeatability at 1.5 px and a scale within 30 % (the criterion, with the scale), over
/// more than 50 reference keypoints.
fn repeatability(
    reference: &[Keypoint],
    transformed: &[Keypoint],
    forward: impl Fn(f64, f64) -> (f64, f64),
    scale_factor: f64,
    keep: impl Fn(f64, f64) -> bool,
) -> f64 {
    let (r, counted) = repeatability_share(
        reference,
        transformed,
        forward,
        scale_factor,
        1.5,
        Some(0.3),
        keep,
    );
    assert!(counted > 50, "only {counted} reference keypoints");
    r
}

fn all(config: &SurfConfig, img: &GrayImage) -> Vec<Keypoint> {
    detect_and_describe(
        img,
        &PixelRect::full(img.width, img.height),
        &SurfConfig {
            max_keypoints: usize::MAX,
            ..*config
        },
    )
}

#[test]
fn keypoints_repeat_under_scaling_by_two() {
    let img = rendered_texture();
    // Pixel centres: x' = 2 x + 0.5 maps the centre convention exactly.
    let big = warp(&img, 800, 800, |x, y| ((x - 0.5) / 2.0, (y - 0.5) / 2.0));
    for (name, config) in [
        ("U-SURF", SurfConfig::stereo()),
        ("SURF", SurfConfig::oriented()),
        (
            "SURF, Gaussian derivatives",
            SurfConfig::rotation_invariant(),
        ),
    ] {
        let reference = all(
            &SurfConfig {
                octaves: 3,
                ..config
            },
            &img,
        );
        let scaled = all(
            &SurfConfig {
                octaves: 4,
                ..config
            },
            &big,
        );
        // Reference scales up to octave 2; keep points whose doubled descriptor fits the image.
        let r = repeatability(
            &reference,
            &scaled,
            |x, y| (2.0 * x + 0.5, 2.0 * y + 0.5),
            2.0,
            |x, y| x > 60.0 && y > 60.0 && x < 340.0 && y < 340.0,
        );
        assert!(r >= 0.6, "{name}: repeatability under x2 scaling {r:.3}");
    }
}

/// Issue 3 asks for 60 % under a 30 degree turn. Bay et al.'s box filters reach 51 % on this
/// texture (the box preset, printed for comparison): under an exact 90 degree turn the first
/// octave repeats 100 %, so what loses the keypoints at 30 degrees is the box filters'
/// anisotropy (a structure's response depends on its angle to the pixel grid), at every scale.
/// The rotation-invariant preset takes Gaussian second derivatives on the same scales
/// (`SecondDerivatives::Gaussian`), which are isotropic up to sampling; it must hold the 60 %.
#[test]
fn oriented_keypoints_repeat_under_rotation_by_30_degrees() {
    let inside =
        |c: f64| move |x: f64, y: f64| (x - c).powi(2) + (y - c).powi(2) < 130.0f64.powi(2);
    let (reference, turned, forward, c, _) = rotation_case(&SurfConfig::oriented());
    let box_filters = repeatability(&reference, &turned, forward, 1.0, inside(c));
    let (reference, turned, forward, c, _) = rotation_case(&SurfConfig::rotation_invariant());
    let gaussian = repeatability(&reference, &turned, forward, 1.0, inside(c));
    println!(
        "repeatability under a 30 degree turn: box filters {box_filters:.3}, Gaussian derivatives {gaussian:.3}"
    );
    assert!(
        gaussian >= 0.6,
        "SURF (Gaussian derivatives) repeatability under 30 degree rotation {gaussian:.3}"
    );
}

/// The texture, and its oriented keypoints before and after a 30 degree turn about the centre.
#[allow(clippy::type_complexity)]
fn rotation_case(
    config: &SurfConfig,
) -> (
    Vec<Keypoint>,
    Vec<Keypoint>,
    impl Fn(f64, f64) -> (f64, f64),
    f64,
    f64,
) {
    let img = rendered_texture();
    let turn = Turn {
        centre: 199.5,
        angle_rad: 30f64.to_radians(),
    };
    let reference = all(config, &img);
    let turned = all(config, &turn.apply(&img));
    (
        reference,
        turned,
        move |x, y| turn.forward(x, y),
        turn.centre,
        turn.angle_rad,
    )
}

#[test]
fn orientation_follows_a_30_degree_rotation() {
    for config in [SurfConfig::oriented(), SurfConfig::rotation_invariant()] {
        let (reference, turned, forward, c, a) = rotation_case(&config);
        // The orientation follows the rotation: repeated keypoints turn by about 30 degrees.
        let mut turns = Vec::new();
        for k in reference
            .iter()
            .filter(|k| (k.x_px - c).powi(2) + (k.y_px - c).powi(2) < 130.0f64.powi(2))
        {
            let (x, y) = forward(k.x_px, k.y_px);
            if let Some(t) = turned
                .iter()
                .find(|t| ((t.x_px - x).powi(2) + (t.y_px - y).powi(2)).sqrt() <= 1.0)
            {
                let mut d = (t.angle_rad - k.angle_rad - a).to_degrees();
                d = (d + 540.0).rem_euclid(360.0) - 180.0;
                turns.push(d.abs());
            }
        }
        turns.sort_by(f64::total_cmp);
        let median = turns[turns.len() / 2];
        assert!(
            median < 10.0,
            "{:?}: median orientation error {median:.1} deg over {} keypoints",
            config.derivatives,
            turns.len()
        );
    }
}

/// A regression floor, not the published figure (that one is measured by `benches/features.rs`):
/// on one rendered tabletop scene the epipolar matcher must find hundreds of correct refined
/// matches, at least as many as brute force, with refined precision above 95 %.
#[test]
fn epipolar_matching_finds_correct_matches_on_a_rendered_scene() {
    let s = scene("tabletop", 2);
    let epi = evaluate_rendered(&s, &StereoFeatureConfig::default())
        .unwrap()
        .summary();
    let bf = evaluate_rendered(
        &s,
        &StereoFeatureConfig {
            matcher: MatcherKind::BruteForce,
            ..Default::default()
        },
    )
    .unwrap()
    .summary();
    assert!(epi.correct_refined >= 300, "{epi:?}");
    assert!(
        epi.correct_refined >= bf.correct_refined,
        "epipolar {epi:?} vs brute {bf:?}"
    );
    assert!(epi.precision_refined > 0.95, "{epi:?}");
    assert!(epi.median_error_refined_px < 0.2, "{epi:?}");
}

/// On a converging rig (0.12 m baseline, 11 deg toe-in) surfaces slanted to the baseline change
/// disparity across a 9x9 patch by a good fraction of a pixel; a constant-shift patch model fits
/// them with a bias. Estimating the disparity gradient with the shift removes it: the median
/// refined error must drop, and stay near the 0.1 px the benchmark measures on held-out seeds
/// (0.12 px: the median of about 600 matches varies by a few hundredths between scenes).
#[test]
fn disparity_gradient_refinement_removes_the_slant_bias_of_a_converging_rig() {
    let s = scene("converging_rig", 7);
    let with = evaluate_rendered(&s, &StereoFeatureConfig::default())
        .unwrap()
        .summary();
    let mut constant = StereoFeatureConfig::default();
    constant.refine.disparity_gradient = false;
    let without = evaluate_rendered(&s, &constant).unwrap().summary();
    assert!(
        with.median_error_refined_px < 0.85 * without.median_error_refined_px,
        "with gradient {with:?}\nconstant shift {without:?}"
    );
    assert!(with.median_error_refined_px < 0.12, "{with:?}");
    assert!(
        with.precision_refined >= without.precision_refined - 0.005,
        "{with:?}"
    );
}

#[test]
fn features_command_writes_matches_and_overlay() {
    let dir = tempfile::tempdir().unwrap();
    let scene_dir = dir.path().join("scene with spaces");
    let s = scene("tabletop", 3);
    write_scene(&s, &scene_dir, &WriteOptions::default()).unwrap();
    let obj = s
        .truth
        .objects
        .iter()
        .find(|o| {
            o.box_left_px.is_some() && o.class != stereograsp::io::truth::ObjectClass::Distractor
        })
        .unwrap();
    let b = obj.box_left_px.unwrap();
    let roi = format!(
        "{},{},{},{}",
        b[0].floor(),
        b[1].floor(),
        (b[2] - b[0]).ceil(),
        (b[3] - b[1]).ceil()
    );
    let json = dir.path().join("out dir/features.json");
    let overlay = dir.path().join("out dir/overlay.png");
    let out = Command::new(env!("CARGO_BIN_EXE_stereograsp"))
        .args(["features", "--left"])
        .arg(scene_dir.join("left.png"))
        .arg("--right")
        .arg(scene_dir.join("right.png"))
        .arg("--calib")
        .arg(scene_dir.join("rig.toml"))
        .args([
            "--roi",
            &roi,
            "--min-depth-m",
            "0.2",
            "--max-depth-m",
            "2.0",
            "--json",
        ])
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
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let matches = v["matches"].as_array().unwrap();
    assert!(!matches.is_empty());
    for m in matches {
        let l = m["left_px"].as_array().unwrap();
        assert!(
            l[0].as_f64().unwrap() >= b[0] && l[0].as_f64().unwrap() <= b[2],
            "left point outside the roi"
        );
        assert!(m["right_px"].as_array().unwrap().len() == 2);
        assert!(m["distance"].as_f64().is_some() && m["epipolar_px"].as_f64().unwrap() <= 2.0);
    }
    let ov = image::open(&overlay).unwrap();
    assert_eq!((ov.width(), ov.height()), (2560, 720));

    // Bad input: a malformed region and a calibration for another image size.
    let bad = Command::new(env!("CARGO_BIN_EXE_stereograsp"))
        .args(["features", "--left"])
        .arg(scene_dir.join("left.png"))
        .arg("--right")
        .arg(scene_dir.join("right.png"))
        .arg("--calib")
        .arg(scene_dir.join("rig.toml"))
        .args(["--roi", "1,2,3", "--json"])
        .arg(&json)
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("x,y,w,h"));
    let small = dir.path().join("small.png");
    image::RgbImage::new(64, 48).save(&small).unwrap();
    let bad = Command::new(env!("CARGO_BIN_EXE_stereograsp"))
        .args(["features", "--left"])
        .arg(&small)
        .arg("--right")
        .arg(&small)
        .arg("--calib")
        .arg(scene_dir.join("rig.toml"))
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let msg = String::from_utf8_lossy(&bad.stderr);
    assert!(
        msg.contains("small.png") && msg.contains("64x48") && msg.contains("1280x720"),
        "{msg}"
    );
}

/// The `[locate]` table of the shipped `config/locate.toml`.
fn shipped_locate_config() -> toml::Value {
    let text = std::fs::read_to_string(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/locate.toml"),
    )
    .unwrap();
    toml::from_str::<toml::Value>(&text).unwrap()["locate"].clone()
}

/// The shipped config's noise model for a second refinement's matches (`sigma_key` over
/// `pixel_sigma_px`) must be the measured ratio of their median error to the first
/// refinement's, within 30 % (three times the median's sampling error for about 150 matches).
fn assert_noise_ratio(w: &MatchSummary, sigma_key: &str) {
    let shipped = shipped_locate_config();
    let sigma = |k: &str| shipped[k].as_float().unwrap();
    let modelled = sigma(sigma_key) / sigma("pixel_sigma_px");
    let measured = w.median_error_wide_px / w.median_error_refined_px;
    assert!(
        (measured / modelled - 1.0).abs() <= 0.3,
        "{sigma_key}: measured ratio {measured:.2}, modelled {modelled:.2}: {w:?}"
    );
}

/// Dark and low-contrast surfaces give 9x9 patches in which the sensor noise rivals the
/// texture, and the refinement refuses their matches (ZNCC below its minimum, or a disparity too
/// uncertain). The localisation refines those of a box it cannot locate again with the shipped
/// config's wide patch (`wide_refine_half_window_px`). The matches that patch keeps must be right
/// about as often as the 9x9 patch's, and the config's noise model for them
/// (`wide_refine_pixel_sigma_px` over `pixel_sigma_px`) must be the measured ratio of the two
/// patches' median errors, within the median's own sampling error (about 10 % for 150 matches;
/// three times that allowed).
#[test]
fn the_wide_patch_refines_as_its_noise_model_says() {
    let half_window = shipped_locate_config()["wide_refine_half_window_px"]
        .as_integer()
        .unwrap();
    let half_window = usize::try_from(half_window).unwrap();
    let mut with = MatchCounts::default();
    for seed in 1..9 {
        let s = scene("tabletop_visible", seed);
        with.add(
            &evaluate_rendered_wide(&s, &StereoFeatureConfig::default(), half_window).unwrap(),
        );
    }
    let w = with.summary();
    assert!(w.wide_matches >= 150, "{w:?}");
    assert!(w.precision_wide >= 0.9, "{w:?}");
    assert_noise_ratio(&w, "wide_refine_pixel_sigma_px");
}

/// The localisation's third attempt (`wide_search_px`, off in the shipped config; 4 px is the
/// setting the README measures) refines a box's matches whose correlation peak the 2 px search
/// left at its edge again, searching 4 px. On the wide patch's scenes the matches that search keeps must be right about as often as the
/// others (357 of them, 97.8 % within 1 px, when this test was written: at least 300, and 95 %,
/// three standard errors of that share below it), and the config's noise model for them
/// (`wide_search_pixel_sigma_px` over `pixel_sigma_px`) the measured ratio of the median errors
/// within 30 %, as the wide patch's.
#[test]
fn the_wider_search_refines_as_its_noise_model_says() {
    let config = StereoFeatureConfig::default();
    let refine = stereograsp::perception::features::refine::RefineConfig {
        search_px: 4,
        ..config.refine
    };
    let mut with = MatchCounts::default();
    for seed in 1..9 {
        let s = scene("tabletop_visible", seed);
        with.add(&evaluate_rendered_again(&s, &config, Refused::Search, &refine).unwrap());
    }
    let w = with.summary();
    assert!(w.wide_matches >= 300, "{w:?}");
    assert!(w.precision_wide >= 0.95, "{w:?}");
    assert_noise_ratio(&w, "wide_search_pixel_sigma_px");
}

/// The localisation's guided attempt (`guided_max_height_m`) matches a box's left keypoints
/// that no descriptor match holds by their patch alone, along the stretch of the epipolar line
/// between the support plane and that height, keeping those that refine at one disparity only
/// and precisely (`guided_max_disparity_sigma_px`). Here: the keypoints in the objects' truth
/// boxes, the truth table plane. When this test was written 677 such matches on the wide
/// patch's scenes, 98.8 % of them within 1 px of the truth (at least 500, and 97.5 %, three
/// standard errors of that share below it), 0.094 px off at the median against 0.055 px for
/// the descriptor matches: 1.7 times as far, the config's noise model for them
/// (`guided_pixel_sigma_px` over `pixel_sigma_px`) within 30 %, as the other refinements'.
#[test]
fn guided_matches_refine_as_their_noise_model_says() {
    let shipped = shipped_locate_config();
    let height = shipped["guided_max_height_m"].as_float().unwrap();
    let low = shipped["min_object_height_m"].as_float().unwrap();
    let max_sigma = shipped["guided_max_disparity_sigma_px"].as_float().unwrap();
    let config = StereoFeatureConfig::default();
    let mut with = MatchCounts::default();
    for seed in 1..9 {
        let s = scene("tabletop_visible", seed);
        with.add(&evaluate_rendered_guided(&s, &config, height, low, max_sigma).unwrap());
    }
    let w = with.summary();
    assert!(w.wide_matches >= 500, "{w:?}");
    assert!(w.precision_wide >= 0.975, "{w:?}");
    assert_noise_ratio(&w, "guided_pixel_sigma_px");
}

/// The localisation's ambiguity attempt (`ambiguity_attempt`) leaves out the matches whose
/// patch also refines elsewhere on the stretch of their line that the guided matches search.
/// Here, on the guided test's scenes: the refined matches in the objects' truth boxes, the
/// truth table plane. Wrong matches are rare there, and those with a rival are wrong more often:
/// when this test was written 183 of 1694 matches had a rival, 7 of them wrong (more than 1 px
/// from the truth: 3.8 %), against 18 of the 1511 without (1.2 %). Seven wrong is few: the
/// one-sided 95 % lower limit of a Poisson count of 7 is 3.3, 1.8 % of 183, still above 1.2 %,
/// so the test holds only that the share is higher with a rival.
#[test]
fn matches_with_a_rival_along_their_line_are_wrong_more_often() {
    let shipped = shipped_locate_config();
    let height = shipped["guided_max_height_m"].as_float().unwrap();
    let low = shipped["min_object_height_m"].as_float().unwrap();
    let config = StereoFeatureConfig::default();
    let mut c = RivalCounts::default();
    for seed in 1..9 {
        let s = scene("tabletop_visible", seed);
        c.add(&evaluate_rendered_rivals(&s, &config, height, low).unwrap());
    }
    assert!(c.with_rival >= 100 && c.without_rival >= 1000, "{c:?}");
    assert!(
        c.with_rival_wrong * c.without_rival > c.without_rival_wrong * c.with_rival,
        "{c:?}"
    );
}

/// [`rival_match`] on an ideal rectified pair whose right image is the left one shifted by
/// 40 px, scanned from starts 9 px apart over 27 px either side of the match: on stripes across
/// the line, 12 px apart, the patch also refines a whole number of periods away; on an
/// aperiodic texture (value noise) it refines at the match alone.
#[test]
fn a_patch_on_stripes_has_a_rival_whole_periods_away_and_one_on_noise_none() {
    const W: usize = 240;
    const H: usize = 80;
    const SHIFT: f64 = 40.0;
    const PERIOD: f64 = 12.0;
    let rig = ideal_rectified_rig(
        ImageSize {
            width_px: W as u32,
            height_px: H as u32,
        },
        500.0,
        0.1,
    )
    .unwrap();
    let rect = Rectification::new(&rig).unwrap();
    let image = |f: &dyn Fn(f64, f64) -> f64, dx: f64| GrayImage {
        width: W,
        height: H,
        data: (0..W * H)
            .map(|k| f((k % W) as f64 + dx, (k / W) as f64) as f32)
            .collect(),
    };
    let stripes = |x: f64, _y: f64| 0.5 + 0.3 * (std::f64::consts::TAU * x / PERIOD).sin();
    // Value noise: a hash per 3 px lattice cell, interpolated bilinearly.
    let hash = |i: i64, j: i64| {
        let h = (i.wrapping_mul(73_856_093) ^ j.wrapping_mul(19_349_663)) as u64;
        let h = h.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 40;
        (h % 1000) as f64 / 1000.0
    };
    let noise = |x: f64, y: f64| {
        let (u, v) = (x / 3.0, y / 3.0);
        let (i, j) = (u.floor() as i64, v.floor() as i64);
        let (fu, fv) = (u - u.floor(), v - v.floor());
        let a = hash(i, j) * (1.0 - fu) + hash(i + 1, j) * fu;
        let b = hash(i, j + 1) * (1.0 - fu) + hash(i + 1, j + 1) * fu;
        0.2 + 0.6 * (a * (1.0 - fv) + b * fv)
    };
    let left_px = Point2::new(150.0, 40.0);
    let right_px = Point2::new(150.0 - SHIFT, 40.0);
    let starts: Vec<Point2<f64>> = (-3..=3)
        .map(|k| Point2::new(right_px.x + 9.0 * f64::from(k), right_px.y))
        .collect();
    let config = StereoFeatureConfig::default();
    let rival = |f: &dyn Fn(f64, f64) -> f64| {
        let (left, right) = (image(f, 0.0), image(f, SHIFT));
        rival_match(&rect, &left, &right, &left_px, &right_px, &starts, &config)
    };
    let on_stripes = rival(&stripes).expect("stripes: a rival");
    let periods = (on_stripes.x - right_px.x) / PERIOD;
    assert!(
        periods.abs() >= 0.5 && (periods - periods.round()).abs() < 0.05,
        "stripes: the rival lies {periods:.3} periods from the match"
    );
    assert!((on_stripes.y - right_px.y).abs() < 1e-6, "{on_stripes:?}");
    assert_eq!(rival(&noise), None, "noise");
}
