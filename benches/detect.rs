//! Detection benchmark, one JSON line per row, all in one process: `cargo bench --bench detect`.
//! Without `--bench` (as `cargo test --all-targets` runs it) it does one quick pass.
//!
//! Rows:
//! * `latency`: the shipped model (models/shapes_yolov8n.onnx) and its int8 quantisation
//!   (models/shapes_yolov8n_int8.onnx, the localisation chain's) on a rendered 1280x720 tabletop
//!   view at its input size, with 1 and 2 intra-op threads: letterbox + inference + decoding +
//!   NMS, median of repeated runs, and the preprocessing alone; with and without the mirror pass
//!   (`flip_test`, merge-NMS on). `DETECT_BENCH_MODELS` (paths separated as in `PATH`) adds the
//!   same rows for other models, in the same process, to compare a candidate with the shipped one;
//! * `stereo_pair`: both images of a rendered pair, one after the other with two intra-op
//!   threads (spinning, and not), and at once with one detector per view on one thread each
//!   (`detect_stereo`, as the localisation chain does);
//! * `whole_to_part`: a 4096x3072 frame (the USV camera's size) holding a rendered scene shrunk
//!   to a corner, detected on the whole frame and then in 640-px tiles;
//! * `pairing`: left-right pairing of the detections of a rendered pair.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use image::RgbImage;
use serde_json::json;
use stereograsp::perception::detect::onnx::{OnnxConfig, YoloDetector};
use stereograsp::perception::detect::{
    detect_stereo, detect_whole_to_part, pair_stereo_detections, tiling, Detector, DetectorConfig,
    Letterbox, PairingConfig, TilingConfig,
};
use stereograsp::sim::config::SceneConfig;
use stereograsp::sim::render::render_scene;

mod common;
use common::{median_ms, root};

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let reps = if full { 31 } else { 1 };
    let model = root().join("models/shapes_yolov8n.onnx");
    // The shipped model and its int8 quantisation (the localisation chain's).
    let mut models = vec![
        model.clone(),
        root().join("models/shapes_yolov8n_int8.onnx"),
    ];
    if let Some(extra) = std::env::var_os("DETECT_BENCH_MODELS") {
        models.extend(std::env::split_paths(&extra).filter(|p| !p.as_os_str().is_empty()));
    }
    let config = SceneConfig::read(&root().join("config/scenes/tabletop.toml")).unwrap();
    let scene = render_scene(&config, 424_242).unwrap();

    // --- latency at 1 and 2 threads -----------------------------------------------------
    // Each setting runs every model before the next setting, so that a candidate and the
    // shipped model are timed close together (this machine's speed drifts between minutes).
    for ((threads, flip_test), latency_model) in [(1usize, false), (2, false), (1, true), (2, true)]
        .into_iter()
        .flat_map(|t| models.iter().map(move |m| (t, m)))
    {
        let mut detector = YoloDetector::load(
            latency_model,
            DetectorConfig {
                intra_threads: threads,
                flip_test,
                merge_iou: 0.6,
                ..DetectorConfig::default()
            },
            &OnnxConfig::default(),
        )
        .unwrap();
        let (iw, ih) = detector.input_size();
        detector.detect(&scene.left.image).unwrap(); // warm-up
        let mut n = 0;
        let total = median_ms(reps, || {
            n = detector.detect(&scene.left.image).unwrap().len();
        });
        let letterbox = Letterbox::new(1280, 720, iw, ih).unwrap();
        let model_name = latency_model.strip_prefix(root()).unwrap_or(latency_model);
        let model_name = model_name.display().to_string();
        let pre = median_ms(reps, || {
            std::hint::black_box(letterbox.tensor(&scene.left.image));
        });
        println!(
            "{}",
            json!({
                "row": "latency",
                "model": model_name,
                "input_px": [iw, ih],
                "image_px": [1280, 720],
                "intra_threads": threads,
                "flip_test": flip_test,
                "median_ms": total,
                "preprocess_ms": pre,
                "detections": n,
                "reps": reps,
            })
        );
    }

    // --- a stereo pair: both views one after the other, or at once -------------------------
    // One detector on both threads for left then right, against one detector per view on one
    // thread each, running at the same time (`detect_stereo`, the localisation chain's way
    // with `parallel_views`); interleaved, so that both see the same machine.
    // Two threads without spinning as well: the chain turns spinning off (the localisation
    // after detection shares the cores), which one thread per view does not need.
    for pair_model in &models {
        let shipped = |threads: usize, spinning: bool| {
            YoloDetector::load(
                pair_model,
                DetectorConfig {
                    intra_threads: threads,
                    merge_iou: 0.6,
                    spinning,
                    ..DetectorConfig::default()
                },
                &OnnxConfig::default(),
            )
            .unwrap()
        };
        let (mut spinning, mut still) = (shipped(2, true), shipped(2, false));
        let (mut left_view, mut right_view) = (shipped(1, false), shipped(1, false));
        let (l, r) = (&scene.left.image, &scene.right.image);
        // Warm-up.
        detect_stereo(&mut spinning, None, l, r).unwrap();
        detect_stereo(&mut still, None, l, r).unwrap();
        detect_stereo(&mut left_view, Some(&mut right_view), l, r).unwrap();
        let (mut sequential, mut sequential_still, mut parallel) =
            (Vec::new(), Vec::new(), Vec::new());
        let mut same = true;
        for _ in 0..reps {
            let mut one = (Vec::new(), Vec::new());
            sequential.push(median_ms(1, || {
                one = detect_stereo(&mut spinning, None, l, r).unwrap();
            }));
            sequential_still.push(median_ms(1, || {
                detect_stereo(&mut still, None, l, r).unwrap();
            }));
            let mut two = (Vec::new(), Vec::new());
            parallel.push(median_ms(1, || {
                two = detect_stereo(&mut left_view, Some(&mut right_view), l, r).unwrap();
            }));
            same &= one == two;
        }
        let median = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        println!(
            "{}",
            json!({
                "row": "stereo_pair",
                "model": pair_model.strip_prefix(root()).unwrap_or(pair_model).display().to_string(),
                "image_px": [1280, 720],
                "sequential_two_threads_ms": median(sequential),
                "sequential_two_threads_not_spinning_ms": median(sequential_still),
                "parallel_one_thread_each_ms": median(parallel),
                "same_detections": same,
                "reps": reps,
            })
        );
    }

    // --- whole-to-part on 4096x3072 ------------------------------------------------------
    let mut detector =
        YoloDetector::load(&model, DetectorConfig::default(), &OnnxConfig::default()).unwrap();
    let mut frame = RgbImage::from_pixel(4096, 3072, image::Rgb([110, 118, 124]));
    let small = image::imageops::resize(
        &scene.left.image,
        640,
        360,
        image::imageops::FilterType::Triangle,
    );
    image::imageops::overlay(&mut frame, &small, 2900, 2200);
    let tiling_config = TilingConfig {
        tile_px: 640,
        ..TilingConfig::default()
    };
    let tiles = tiling::tiles(4096, 3072, &tiling_config).len();
    let mut whole_n = 0;
    let whole_ms = median_ms(reps.min(11), || {
        whole_n = detector.detect(&frame).unwrap().len();
    });
    let mut tiled_n = 0;
    let always = TilingConfig {
        always: true,
        ..tiling_config.clone()
    };
    let tiled_ms = median_ms(reps.min(5), || {
        tiled_n = detect_whole_to_part(&mut detector, &frame, &always, 100)
            .unwrap()
            .len();
    });
    println!(
        "{}",
        json!({
            "row": "whole_to_part",
            "image_px": [4096, 3072],
            "tile_px": 640,
            "overlap": tiling_config.overlap,
            "tiles": tiles,
            "whole_image_ms": whole_ms,
            "whole_image_detections": whole_n,
            "whole_then_tiles_ms": tiled_ms,
            "whole_then_tiles_detections": tiled_n,
            "objects_in_frame": scene.truth.objects.iter().filter(|o| o.box_left_px.is_some()).count(),
        })
    );

    // --- pairing -------------------------------------------------------------------------
    let left = detector.detect(&scene.left.image).unwrap();
    let right = detector.detect(&scene.right.image).unwrap();
    let pairing_config = PairingConfig::default();
    let mut pairs = 0;
    let pair_ms = median_ms(reps, || {
        pairs = pair_stereo_detections(&scene.rig, &left, &right, &pairing_config)
            .pairs
            .len();
    });
    println!(
        "{}",
        json!({
            "row": "pairing",
            "left_boxes": left.len(),
            "right_boxes": right.len(),
            "pairs": pairs,
            "median_us": pair_ms * 1e3,
        })
    );
}
