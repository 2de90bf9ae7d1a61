//! The rim of a flat top face, found by a plane sweep: points of the plane `z = top` (support
//! frame) are projected into both images along rays from a centre estimate; while the ray is on
//! the top face the two images agree there (high ZNCC of small patches: the face lies in the
//! plane), past the rim they show other surfaces at other depths and disagree. The rim on each
//! ray is where the agreement ends. The rim is a real 3-D edge (unlike a silhouette), so its
//! points lie on the circle of the object's radius.

use nalgebra::{Isometry3, Point2, Point3, Vector2};
use rayon::prelude::*;

use super::features::refine::zncc_above;
use super::image::GrayImage;
use crate::geometry::StereoRig;

/// Settings of [`sweep_rim`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RimConfig {
    /// Rays from the centre estimate.
    pub rays: usize,
    /// Step along each ray, metres.
    pub step_m: f64,
    /// Half size of the compared patches, pixels.
    pub half_patch_px: i32,
    /// The top face agrees above this ZNCC, and disagrees below `low_zncc`.
    pub high_zncc: f32,
    pub low_zncc: f32,
    /// The rim must come after at least this many agreeing steps (not necessarily in a row) and
    /// not be followed, within this many measured steps, by agreement again.
    pub min_inside_steps: usize,
    pub min_outside_steps: usize,
}

impl Default for RimConfig {
    fn default() -> Self {
        Self {
            rays: 72,
            step_m: 2.5e-4,
            half_patch_px: 3,
            high_zncc: 0.8,
            low_zncc: 0.4,
            min_inside_steps: 4,
            min_outside_steps: 3,
        }
    }
}

fn patch(image: &GrayImage, uv: &Point2<f64>, h: i32, out: &mut Vec<f32>) -> Option<()> {
    image.sample_patch_bilinear(uv.x, uv.y, usize::try_from(h).ok()?, out)
}

/// Two grey levels of standard deviation at least: a flat patch says nothing.
fn zncc(a: &[f32], b: &[f32]) -> Option<f32> {
    zncc_above(a, b, 2.0)
}

/// Rim points in the support plane (x, y), one per ray where the sweep finds the end of the
/// top face between `rho_range_m[0]` and `rho_range_m[1]` from `centre`.
#[allow(clippy::too_many_arguments)]
pub fn sweep_rim(
    left: &GrayImage,
    right: &GrayImage,
    rig: &StereoRig,
    left_from_support: &Isometry3<f64>,
    top_m: f64,
    centre: &Point2<f64>,
    rho_range_m: [f64; 2],
    config: &RimConfig,
) -> Vec<Point2<f64>> {
    let steps = ((rho_range_m[1] - rho_range_m[0]) / config.step_m)
        .ceil()
        .max(0.0) as usize;
    // Each ray on its own: in parallel, collected in the rays' order.
    let ray = |k: usize| -> Option<Point2<f64>> {
        let (mut pl, mut pr) = (Vec::new(), Vec::new());
        let a = k as f64 / config.rays as f64 * std::f64::consts::TAU;
        let dir = Vector2::new(a.cos(), a.sin());
        let score = |s: usize, pl: &mut Vec<f32>, pr: &mut Vec<f32>| {
            let rho = rho_range_m[0] + s as f64 * config.step_m;
            let q = centre + dir * rho;
            let p_in_left = left_from_support * Point3::new(q.x, q.y, top_m);
            let uv_l = rig.left.project(&p_in_left)?;
            let uv_r = rig.right.project(&(rig.right_from_left * p_in_left))?;
            patch(left, &uv_l, config.half_patch_px, pl)?;
            patch(right, &uv_r, config.half_patch_px, pr)?;
            zncc(pl, pr)
        };
        // The measured steps (flat patches say nothing and are skipped), scored outward only as
        // far as the test below reads: beyond the rim nothing more is needed.
        let mut measured: Vec<(usize, f32)> = Vec::new();
        let mut next_step = 0usize;
        let mut measure_next = |measured: &mut Vec<(usize, f32)>| {
            while next_step <= steps {
                let s = next_step;
                next_step += 1;
                if let Some(z) = score(s, &mut pl, &mut pr) {
                    measured.push((s, z));
                    return true;
                }
            }
            false
        };
        // Outward, the first fall below the middle of the two levels after `min_inside_steps`
        // agreeing ones, and not recovering to agreement in the next `min_outside_steps`
        // measured steps.
        let mid = 0.5 * (config.high_zncc + config.low_zncc);
        let mut found = None;
        let mut agreeing = 0;
        let mut m = 0;
        while m < measured.len() || measure_next(&mut measured) {
            let (i, z) = measured[m];
            if z >= config.high_zncc {
                agreeing += 1;
                m += 1;
                continue;
            }
            if z < mid && agreeing >= config.min_inside_steps {
                while measured.len() < m + 1 + config.min_outside_steps
                    && measure_next(&mut measured)
                {}
                let after =
                    &measured[m + 1..(m + 1 + config.min_outside_steps).min(measured.len())];
                if after.len() == config.min_outside_steps
                    && after.iter().all(|&(_, z)| z < config.high_zncc)
                {
                    found = Some((i, z, measured[m.saturating_sub(1)]));
                }
                break;
            }
            m += 1;
        }
        if let Some((i, z, (i_prev, z_prev))) = found {
            // Linear interpolation of the crossing between the last measured step before it and it.
            let f = if z_prev > z {
                ((z_prev - mid) / (z_prev - z)) as f64
            } else {
                1.0
            };
            let t = i_prev as f64 + f.clamp(0.0, 1.0) * (i - i_prev) as f64;
            let rho = rho_range_m[0] + t * config.step_m;
            return Some(centre + dir * rho);
        }
        None
    };
    (0..config.rays).into_par_iter().filter_map(ray).collect()
}
