//! Rendering speed of the ground-truth scene renderer: a full 1280x720 stereo pair of the shipped
//! scenes, with and without building the renderer (pixel-ray tables), and its phases.
//!
//! `cargo bench --bench render` (release). Rayon uses every core; set `RAYON_NUM_THREADS` to
//! pin the count (the project's target figure is for 2 cores).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{criterion_group, criterion_main, Criterion};
use stereograsp::sim::{Renderer, SceneConfig};

fn scene(name: &str) -> SceneConfig {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("config/scenes")
        .join(format!("{name}.toml"));
    SceneConfig::read(&path).unwrap()
}

fn bench_render(c: &mut Criterion) {
    let mut group = c.benchmark_group("render_1280x720_pair");
    group.sample_size(10);
    for name in ["tabletop", "converging_rig", "parallel_rig"] {
        let config = scene(name);
        let r = Renderer::new(&config).unwrap();
        // Several seeds per iteration: scenes differ in how much of the image objects cover.
        group.bench_function(format!("{name}/render_seeds_0-3"), |b| {
            b.iter(|| {
                for seed in 0..4u64 {
                    black_box(r.render(seed).ok());
                }
            })
        });
    }
    let config = scene("tabletop");
    group.bench_function("tabletop/new_renderer_pixel_rays", |b| {
        b.iter(|| black_box(Renderer::new(&config).ok()))
    });
    group.finish();
}

criterion_group!(benches, bench_render);
criterion_main!(benches);
