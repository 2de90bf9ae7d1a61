//! Speed of the geometry core: triangulation per method, undistortion, rectification maps.
//! `cargo bench --bench geometry`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use nalgebra::{Point2, Point3};
use stereograsp::experiment::rig_model::builtin_rigs;
use stereograsp::geometry::{
    triangulate_in_left, Method, Rectification, Side, TriangulationConfig,
};

fn bench(c: &mut Criterion) {
    let rigs = builtin_rigs().unwrap();
    let rig = rigs[0].2;
    let p = Point3::new(0.05, -0.03, 0.6);
    let ul = rig.left.project(&p).unwrap();
    let ur = rig.right.project(&(rig.right_from_left * p)).unwrap();
    let config = TriangulationConfig::default();
    for (name, method) in [
        ("dlt", Method::Dlt),
        ("midpoint", Method::Midpoint),
        ("optimal", Method::Optimal),
    ] {
        c.bench_function(&format!("triangulate_{name}"), |b| {
            b.iter(|| triangulate_in_left(&rig, black_box(&ul), black_box(&ur), method, &config))
        });
    }
    c.bench_function("undistort_pixel", |b| {
        b.iter(|| {
            rig.left
                .normalized_from_pixel(black_box(&Point2::new(1100.0, 650.0)))
        })
    });
    let rect = Rectification::new(&rig).unwrap();
    c.bench_function("rectification_map_1280x720", |b| {
        b.iter(|| rect.map(black_box(Side::Left)))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
