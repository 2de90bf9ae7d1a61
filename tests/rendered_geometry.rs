//! The geometry core against rendered ground truth: the renderer casts exact rays through each
//! camera's model, so every pixel with a depth gives an exact correspondence. On these:
//! * the fundamental matrix from the calibration holds to 1e-6 px (noise-free);
//! * Bouguet rectification puts corresponding points on the same row to < 0.01 px;
//! * triangulating the exact correspondence gives back the rendered 3D point.
//!
//! The scenes are the shipped `converging_rig` (toed-in, with mounting errors and distortion)
//! and `tabletop` configs at their shipped 1280x720; pixels are sampled on a grid to keep the
//! test short.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use nalgebra::{Point2, Point3};
use stereograsp::geometry::epipolar::sampson_distance_px;
use stereograsp::geometry::{
    triangulate_in_left, Method, Rectification, Side, TriangulationConfig,
};
use stereograsp::sim::config::SceneConfig;
use stereograsp::sim::render::{render_scene, RenderedScene};

fn scene(name: &str, seed: u64) -> RenderedScene {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("config/scenes")
        .join(format!("{name}.toml"));
    let config = SceneConfig::read(&path).unwrap();
    render_scene(&config, seed).unwrap()
}

/// Exact correspondences: left pixel centres with a depth, their 3D points, and the right pixel
/// where the right camera sees the same point unoccluded (checked against the right render's
/// own depth map).
fn correspondences(
    scene: &RenderedScene,
    stride: u32,
) -> Vec<(Point2<f64>, Point2<f64>, Point3<f64>)> {
    let (w, h) = (scene.left.width_px(), scene.left.height_px());
    let mut out = Vec::new();
    for y in (0..h).step_by(stride as usize) {
        for x in (0..w).step_by(stride as usize) {
            let Some(z) = scene.left.depth_at(x, y) else {
                continue;
            };
            let ul = Point2::new(x as f64, y as f64);
            let xn = scene.rig.left.normalized_from_pixel(&ul).unwrap();
            let p = Point3::new(xn.x * z as f64, xn.y * z as f64, z as f64);
            let p_in_right = scene.rig.right_from_left * p;
            let Some(ur) = scene.rig.right.project(&p_in_right) else {
                continue;
            };
            if !scene.rig.image_size().contains(&ur) {
                continue;
            }
            // The right render must see this very point there (not an occluder): its own ray
            // cast at the nearest pixel gives the same depth, to the 1 % a pixel of slant allows.
            let (xr, yr) = (ur.x.round() as u32, ur.y.round() as u32);
            match scene.right.depth_at(xr, yr) {
                Some(zr) if (zr as f64 - p_in_right.z).abs() <= 0.01 * p_in_right.z => {}
                _ => continue,
            }
            out.push((ul, ur, p));
        }
    }
    out
}

#[test]
fn fundamental_matrix_holds_on_rendered_correspondences() {
    for name in ["converging_rig", "tabletop"] {
        let s = scene(name, 4);
        let f = s.rig.fundamental();
        let pairs = correspondences(&s, 7);
        assert!(
            pairs.len() > 1000,
            "{name}: {} correspondences",
            pairs.len()
        );
        let worst = pairs
            .iter()
            .map(|(ul, ur, _)| {
                let il = s.rig.left.undistort_pixel(ul).unwrap();
                let ir = s.rig.right.undistort_pixel(ur).unwrap();
                sampson_distance_px(&f, &il, &ir)
            })
            .fold(0.0, f64::max);
        println!(
            "{name}: worst Sampson distance {worst:e} px over {} correspondences",
            pairs.len()
        );
        assert!(worst < 1e-6, "{name}: worst Sampson distance {worst:e} px");
    }
}

#[test]
fn rectification_keeps_epipolar_lines_horizontal() {
    for name in ["converging_rig", "tabletop"] {
        let s = scene(name, 5);
        assert!(
            s.rig.convergence_deg() > 0.1,
            "{name} should not be an ideal parallel rig"
        );
        let rect = Rectification::new(&s.rig).unwrap();
        let pairs = correspondences(&s, 5);
        let mut worst = 0.0f64;
        for (ul, ur, _) in &pairs {
            let rl = rect.rectify_pixel(Side::Left, ul).unwrap();
            let rr = rect.rectify_pixel(Side::Right, ur).unwrap();
            worst = worst.max((rl.y - rr.y).abs());
        }
        println!(
            "{name}: worst rectified row difference {worst:e} px over {} points",
            pairs.len()
        );
        assert!(
            worst < 0.01,
            "{name}: worst row difference {worst} px over {} points",
            pairs.len()
        );
    }
}

#[test]
fn triangulating_exact_correspondences_returns_the_rendered_points() {
    let s = scene("converging_rig", 6);
    let pairs = correspondences(&s, 11);
    let config = TriangulationConfig::default();
    for (ul, ur, p) in pairs.iter().step_by(3) {
        let t = triangulate_in_left(&s.rig, ul, ur, Method::Optimal, &config).unwrap();
        // Depths are stored as f32: relative precision 6e-8.
        assert!(
            (t.p_in_left - p).norm() < 1e-6 * p.z.max(1.0),
            "{} vs {p}",
            t.p_in_left
        );
    }
}
