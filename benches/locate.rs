//! Localisation benchmark, one JSON line per row, all in one process: `cargo bench --bench
//! locate`. Without `--bench` (as `cargo test --all-targets` runs it) it does one quick pass.
//!
//! Rows:
//! * `locate`: `locate_objects` with the shipped settings (`config/locate.toml`) on rendered
//!   1280x720 pairs of the `tabletop_visible` scene (seeds 8 100 000-8 100 002, not the
//!   experiment's), from the truth boxes, so that detection is not in it: median wall time per
//!   pair with 1 and 2 threads, and the stage times of the median run; and the fastest run's
//!   time and stages (`min_ms`, `min_stages_ms`): on a shared or virtual machine the median
//!   moves by several per cent from one run to the next. On one thread the fastest run moves
//!   by a few per cent, so compare two builds by it, in alternating runs. On the 2-core virtual
//!   machine of README.md's timings, even the fastest 2-thread run of one pair ranged from 29
//!   to 42 ms. The objects located and the matches refined are printed beside it, so that a
//!   faster row that locates less shows.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use serde_json::json;
use stereograsp::experiment::locate::{graspable_objects, truth_pairs};
use stereograsp::perception::image::GrayImage;
use stereograsp::perception::locate::{
    locate_objects, Localisation, LocateConfig, Status, StereoImages, SupportPrior,
};
use stereograsp::sim::config::SceneConfig;
use stereograsp::sim::render::render_scene;

mod common;
use common::root;

fn shipped_config() -> LocateConfig {
    let text = std::fs::read_to_string(root().join("config/locate.toml")).unwrap();
    let file: toml::Table = toml::from_str(&text).unwrap();
    file.get("locate")
        .cloned()
        .map(|v| v.try_into().unwrap())
        .unwrap_or_default()
}

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let reps = if full { 15 } else { 1 };
    let config = shipped_config();
    let scene_config =
        SceneConfig::read(&root().join("config/scenes/tabletop_visible.toml")).unwrap();
    for seed in 8_100_000u64..8_100_003 {
        let scene = render_scene(&scene_config, seed).unwrap();
        let gray = |img: &image::RgbImage| {
            GrayImage::from_dynamic(&image::DynamicImage::ImageRgb8(img.clone()))
        };
        let (left, right) = (gray(&scene.left.image), gray(&scene.right.image));
        let images = StereoImages {
            left: &left,
            right: &right,
            left_rgb: Some(&scene.left.image),
            right_rgb: Some(&scene.right.image),
        };
        let pairs = truth_pairs(&graspable_objects(&scene.truth));
        for threads in [1usize, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut runs: Vec<(f64, Localisation)> = pool.install(|| {
                (0..reps)
                    .map(|_| {
                        let t = std::time::Instant::now();
                        let loc = locate_objects(
                            &images,
                            &scene.rig,
                            &pairs,
                            &[],
                            &SupportPrior::None,
                            &config,
                        )
                        .unwrap();
                        (t.elapsed().as_secs_f64() * 1e3, loc)
                    })
                    .collect()
            });
            runs.sort_by(|a, b| a.0.total_cmp(&b.0));
            let (ms, loc) = &runs[runs.len() / 2];
            let (fastest_ms, fastest) = &runs[0];
            let located = loc
                .objects
                .iter()
                .filter(|o| o.status == Status::Located)
                .count();
            let points: usize = loc.objects.iter().map(|o| o.points).sum();
            println!(
                "{}",
                json!({
                    "row": "locate",
                    "seed": seed,
                    "threads": threads,
                    "reps": reps,
                    "objects": pairs.len(),
                    "located": located,
                    "object_points": points,
                    "table_points": loc.support.as_ref().map(|s| s.points),
                    "median_ms": ms,
                    "stages_ms": loc.times,
                    "min_ms": fastest_ms,
                    "min_stages_ms": fastest.times,
                })
            );
        }
    }
}
