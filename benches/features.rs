//! Feature benchmark: speed and matching quality side by side in one process, one JSON line per
//! row. `cargo bench --bench features` (add `--features opencv` for the OpenCV SIFT/ORB/AKAZE
//! rows on the same images). Without `--bench` (as `cargo test` runs it) it does one quick pass.
//!
//! Rows:
//! * `detect_describe`: one thread, median of repeated runs: our U-SURF / SURF /
//!   rotation-invariant SURF / fast presets on a 640x480 real image (OpenCV's Leuven view,
//!   resized) and on a rendered 1280x720 tabletop scene inside three 200x200 regions around
//!   objects; OpenCV's detectors on the same images.
//! * `repeatability_turn_30deg`: the share of keypoints found again after a 30 degree turn of a
//!   rendered texture (the pair of `tests/features.rs`): our box-filter and Gaussian-derivative
//!   presets, OpenCV's detectors beside them.
//! * `match_1000x1000`: brute force against the epipolar matcher on 1000 x 1000 keypoints.
//! * `precision`: epipolar vs brute force on rendered scenes (tabletop, converging rig) and on
//!   Middlebury Aloe, before and after sub-pixel refinement.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use serde_json::json;
use stereograsp::experiment::features::{
    count, disparity_truth, evaluate_rendered, ideal_rectified_rig, MatchCounts,
};
use stereograsp::experiment::repeatability::{left_view_square, repeatability, Turn};
use stereograsp::perception::features::matching::{
    match_brute_force, BruteForceConfig, EpipolarConfig, EpipolarMatcher,
};
use stereograsp::perception::features::pipeline::{
    stereo_features, MatcherKind, StereoFeatureConfig,
};
use stereograsp::perception::features::{detect_and_describe, Keypoint, PixelRect, SurfConfig};
use stereograsp::perception::image::{load_gray, DisparityMap, GrayImage};
use stereograsp::sim::config::SceneConfig;
use stereograsp::sim::render::{render_scene, RenderedScene};

mod common;
use common::{median_ms, root};

fn gray_of(scene: &RenderedScene, right: bool) -> GrayImage {
    let img = if right {
        &scene.right.image
    } else {
        &scene.left.image
    };
    GrayImage::from_dynamic(&image::DynamicImage::ImageRgb8(img.clone()))
}

fn scene(name: &str, seed: u64) -> RenderedScene {
    let config =
        SceneConfig::read(&root().join("config/scenes").join(format!("{name}.toml"))).unwrap();
    render_scene(&config, seed).unwrap()
}

/// Three 200x200 regions centred on the three largest target objects of the scene.
fn object_rois(scene: &RenderedScene) -> Vec<PixelRect> {
    let mut boxes: Vec<[f64; 4]> = scene
        .truth
        .objects
        .iter()
        .filter_map(|o| o.box_left_px)
        .collect();
    boxes.sort_by(|a, b| {
        ((b[2] - b[0]) * (b[3] - b[1])).total_cmp(&((a[2] - a[0]) * (a[3] - a[1])))
    });
    boxes
        .iter()
        .take(3)
        .map(|b| {
            let (cx, cy) = ((b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0);
            PixelRect::new(cx as i64 - 100, cy as i64 - 100, 200, 200)
        })
        .collect()
}

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let reps = if full { 21 } else { 1 };
    // Held out: the refinement settings were chosen on seeds 1-6.
    let seeds: Vec<u64> = if full {
        (101..=110).collect()
    } else {
        vec![101]
    };
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build_global()
        .ok();

    // --- detect + describe -------------------------------------------------------------
    let leuven = load_gray(&root().join("tests/data/opencv_essential_leuven/leuvenA.jpg")).unwrap();
    let leuven_640 = resize(&leuven, 640, 480);
    let tabletop = scene("tabletop", 1);
    let table_left = gray_of(&tabletop, false);
    let rois = object_rois(&tabletop);
    let images: Vec<(&str, &GrayImage, Vec<PixelRect>)> = vec![
        (
            "leuven_640x480",
            &leuven_640,
            vec![PixelRect::full(640, 480)],
        ),
        ("tabletop_1280x720_3rois_200", &table_left, rois.clone()),
        (
            "tabletop_1280x720_full",
            &table_left,
            vec![PixelRect::full(1280, 720)],
        ),
    ];
    for (image_name, image, rois) in &images {
        for (preset, config) in [
            (
                "usurf_stereo",
                SurfConfig {
                    max_keypoints: usize::MAX,
                    ..SurfConfig::stereo()
                },
            ),
            (
                "surf_oriented",
                SurfConfig {
                    max_keypoints: usize::MAX,
                    ..SurfConfig::oriented()
                },
            ),
            (
                "surf_rotation_invariant",
                SurfConfig {
                    max_keypoints: usize::MAX,
                    ..SurfConfig::rotation_invariant()
                },
            ),
            (
                "usurf_fast",
                SurfConfig {
                    max_keypoints: usize::MAX,
                    ..SurfConfig::fast()
                },
            ),
            (
                "usurf_stereo_strongest_1000",
                SurfConfig {
                    max_keypoints: 1000,
                    ..SurfConfig::stereo()
                },
            ),
        ] {
            let mut n = 0;
            let ms = median_ms(reps, || {
                n = rois
                    .iter()
                    .map(|r| detect_and_describe(image, r, &config).len())
                    .sum();
            });
            println!(
                "{}",
                json!({"row": "detect_describe", "impl": format!("stereograsp_{preset}"), "image": image_name,
                       "threads": 1, "keypoints": n, "median_ms": ms, "hessian_threshold": config.hessian_threshold})
            );
        }
        #[cfg(feature = "opencv")]
        opencv_rows::detect(image_name, image, rois, reps);
    }

    // --- repeatability under a 30 degree turn ---------------------------------------------
    // The pair of tests/features.rs: a 400x400 square of a rendered tabletop view, turned about
    // its centre; the reference keypoints within 130 px of the centre, found again within 1.5 px.
    let texture = left_view_square(&tabletop, 440, 160, 400).unwrap();
    let turn = Turn {
        centre: 199.5,
        angle_rad: 30f64.to_radians(),
    };
    let turned = turn.apply(&texture);
    let inside =
        |x: f64, y: f64| (x - 199.5f64).powi(2) + (y - 199.5f64).powi(2) < 130.0f64.powi(2);
    for (preset, config) in [
        ("surf_oriented", SurfConfig::oriented()),
        ("surf_rotation_invariant", SurfConfig::rotation_invariant()),
    ] {
        let config = SurfConfig {
            max_keypoints: usize::MAX,
            ..config
        };
        let full = PixelRect::full(400, 400);
        let (a, b) = (
            detect_and_describe(&texture, &full, &config),
            detect_and_describe(&turned, &full, &config),
        );
        let forward = |x, y| turn.forward(x, y);
        let (with_scale, n) = repeatability(&a, &b, forward, 1.0, 1.5, Some(0.3), inside);
        let (position, _) = repeatability(&a, &b, forward, 1.0, 1.5, None, inside);
        println!(
            "{}",
            json!({"row": "repeatability_turn_30deg", "impl": format!("stereograsp_{preset}"),
                   "reference_keypoints": n, "repeatability_position": position,
                   "repeatability_position_and_scale": with_scale})
        );
    }
    #[cfg(feature = "opencv")]
    opencv_rows::repeatability(&texture, &turned, &turn, inside);

    // --- matching 1000 x 1000 ------------------------------------------------------------
    let table_right = gray_of(&tabletop, true);
    let strongest = |img: &GrayImage| -> Vec<Keypoint> {
        let config = SurfConfig {
            max_keypoints: 1000,
            hessian_threshold: 20.0,
            ..SurfConfig::stereo()
        };
        detect_and_describe(img, &PixelRect::full(img.width, img.height), &config)
    };
    let (kl, kr) = (strongest(&table_left), strongest(&table_right));
    let matcher = EpipolarMatcher::new(&tabletop.rig).unwrap();
    let epi_config = EpipolarConfig::default().with_depth_range(&matcher.rectification, 0.15, 10.0);
    let mut n_bf = 0;
    let bf_ms = median_ms(reps, || {
        n_bf = match_brute_force(&kl, &kr, &BruteForceConfig::default()).len()
    });
    let mut n_epi = 0;
    let epi_ms = median_ms(reps, || {
        n_epi = matcher.match_keypoints(&kl, &kr, &epi_config).len()
    });
    println!(
        "{}",
        json!({"row": "match_1000x1000", "left": kl.len(), "right": kr.len(),
               "brute_force_ms": bf_ms, "brute_force_matches": n_bf,
               "epipolar_ms": epi_ms, "epipolar_matches": n_epi, "speedup": bf_ms / epi_ms})
    );

    // --- precision on rendered scenes ----------------------------------------------------------
    for name in ["tabletop", "converging_rig"] {
        let mut totals = [MatchCounts::default(), MatchCounts::default()];
        for &seed in &seeds {
            let s = scene(name, seed);
            for (i, kind) in [MatcherKind::Epipolar, MatcherKind::BruteForce]
                .into_iter()
                .enumerate()
            {
                let config = StereoFeatureConfig {
                    matcher: kind,
                    ..Default::default()
                };
                totals[i].add(&evaluate_rendered(&s, &config).unwrap());
            }
        }
        for (i, kind) in ["epipolar", "brute_force"].iter().enumerate() {
            println!(
                "{}",
                json!({"row": "precision", "dataset": format!("rendered_{name}"), "scenes": seeds.len(),
                       "matcher": kind, "summary": totals[i].summary()})
            );
        }
    }

    // --- precision on Middlebury Aloe ---------------------------------------------------------
    let aloe = root().join("tests/data/middlebury2006_aloe_opencv");
    let (al, ar) = (
        load_gray(&aloe.join("aloeL.jpg")).unwrap(),
        load_gray(&aloe.join("aloeR.jpg")).unwrap(),
    );
    let disparity = DisparityMap::from_png(&aloe.join("aloeGT.png"), 1.0).unwrap();
    // f b = 1000 px * 0.1 m: depths 0.38 m .. 1e4 m cover disparities 0 .. 263 px (GT: 0 .. 211).
    let rig = ideal_rectified_rig(al.size(), 1000.0, 0.1).unwrap();
    for (kind, name) in [
        (MatcherKind::Epipolar, "epipolar"),
        (MatcherKind::BruteForce, "brute_force"),
    ] {
        let config = StereoFeatureConfig {
            matcher: kind,
            min_depth_m: 0.38,
            max_depth_m: 1e4,
            ..Default::default()
        };
        let result = stereo_features(&al, &ar, &rig, &[], &[], &config).unwrap();
        let c = count(&result, |p| disparity_truth(&disparity, p));
        println!(
            "{}",
            json!({"row": "precision", "dataset": "middlebury_aloe", "matcher": name, "summary": c.summary()})
        );
    }
}

/// Area-averaging resize (for the 640x480 test image).
fn resize(img: &GrayImage, w: usize, h: usize) -> GrayImage {
    let src = image::ImageBuffer::<image::Luma<f32>, Vec<f32>>::from_raw(
        img.width as u32,
        img.height as u32,
        img.data.clone(),
    )
    .unwrap();
    let out = image::imageops::resize(
        &src,
        w as u32,
        h as u32,
        image::imageops::FilterType::Triangle,
    );
    GrayImage {
        width: w,
        height: h,
        data: out.into_raw(),
    }
}

#[cfg(feature = "opencv")]
mod opencv_rows {
    use super::*;
    use opencv::core::{Mat, Ptr, Rect, Vector, CV_8UC1};
    use opencv::features2d::{Feature2DTrait, AKAZE, ORB, SIFT};
    use opencv::prelude::*;

    fn to_mat(img: &GrayImage) -> Mat {
        let bytes: Vec<u8> = img
            .data
            .iter()
            .map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8)
            .collect();
        let mut m =
            Mat::new_rows_cols_with_default(img.height as i32, img.width as i32, CV_8UC1, 0.into())
                .unwrap();
        m.data_bytes_mut().unwrap().copy_from_slice(&bytes);
        m
    }

    /// OpenCV's detectors on the turned pair (position only: their sizes are not SURF scales).
    pub fn repeatability(
        texture: &GrayImage,
        turned: &GrayImage,
        turn: &Turn,
        inside: impl Fn(f64, f64) -> bool + Copy,
    ) {
        let mut detectors: Vec<(&str, Ptr<opencv::features2d::Feature2D>)> = vec![
            ("opencv_sift", SIFT::create_def().unwrap().into()),
            ("opencv_orb", ORB::create_def().unwrap().into()),
            ("opencv_akaze", AKAZE::create_def().unwrap().into()),
        ];
        for (name, det) in detectors.iter_mut() {
            let mut find = |img: &GrayImage| -> Vec<Keypoint> {
                let mut kps = Vector::new();
                det.detect(&to_mat(img), &mut kps, &Mat::default()).unwrap();
                kps.iter()
                    .map(|k| Keypoint {
                        x_px: k.pt().x as f64,
                        y_px: k.pt().y as f64,
                        scale_px: k.size() as f64,
                        angle_rad: 0.0,
                        response: k.response(),
                        laplacian_positive: true,
                        descriptor: Vec::new(),
                    })
                    .collect()
            };
            let (a, b) = (find(texture), find(turned));
            let forward = |x, y| turn.forward(x, y);
            let (position, n) = super::repeatability(&a, &b, forward, 1.0, 1.5, None, inside);
            println!(
                "{}",
                json!({"row": "repeatability_turn_30deg", "impl": name, "reference_keypoints": n,
                       "repeatability_position": position})
            );
        }
    }

    pub fn detect(image_name: &str, image: &GrayImage, rois: &[PixelRect], reps: usize) {
        opencv::core::set_num_threads(1).unwrap();
        let mat = to_mat(image);
        let mut detectors: Vec<(&str, Ptr<opencv::features2d::Feature2D>)> = vec![
            ("opencv_sift", SIFT::create_def().unwrap().into()),
            (
                "opencv_orb_1000",
                ORB::create(
                    1000,
                    1.2,
                    8,
                    31,
                    0,
                    2,
                    opencv::features2d::ORB_ScoreType::HARRIS_SCORE,
                    31,
                    20,
                )
                .unwrap()
                .into(),
            ),
            ("opencv_akaze", AKAZE::create_def().unwrap().into()),
        ];
        for (name, det) in detectors.iter_mut() {
            let mut n = 0;
            let ms = median_ms(reps, || {
                n = 0;
                for r in rois {
                    let Some(c) = r.clip(image.width, image.height) else {
                        continue;
                    };
                    let sub = Mat::roi(
                        &mat,
                        Rect::new(c.x as i32, c.y as i32, c.width as i32, c.height as i32),
                    )
                    .unwrap();
                    let mut kps = Vector::new();
                    let mut desc = Mat::default();
                    det.detect_and_compute(&sub, &Mat::default(), &mut kps, &mut desc, false)
                        .unwrap();
                    n += kps.len();
                }
            });
            println!(
                "{}",
                json!({"row": "detect_describe", "impl": name, "image": image_name, "threads": 1, "keypoints": n, "median_ms": ms})
            );
        }
    }
}
