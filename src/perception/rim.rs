//! The rim of a flat top face, found by a plane sweep: points of the plane `z = top` (support
//! frame) are projected into both images along rays from a centre estimate; while the ray is on
//! the top face the two images agree there (high ZNCC of small patches: the face lies in the
//! plane), past the rim they show other surfaces at other depths and disagree. The rim on each
//! ray is where the agreement ends. The rim is a real 3-D edge (unlike a silhouette), so its
//! points lie on the circle of the object's radius.
//!
//! The top face's height, where its points do not give it (a striped top, each stripe like the
//! next), comes from a sweep of planes parallel to the table ([`sweep_top`]): the face's patches
//! agree on its own plane, and its outline on no other.

use nalgebra::{Isometry3, Point2, Point3, Vector2, Vector3};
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

/// The `(2 h + 1)^2` patch of `image` centred at `uv`, sampled bilinearly into `out`.
pub(crate) fn patch(image: &GrayImage, uv: &Point2<f64>, h: i32, out: &mut Vec<f32>) -> Option<()> {
    image.sample_patch_bilinear(uv.x, uv.y, usize::try_from(h).ok()?, out)
}

/// Two grey levels of standard deviation at least: a flat patch says nothing.
pub(crate) fn zncc(a: &[f32], b: &[f32]) -> Option<f32> {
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

/// Settings of [`sweep_top`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TopSweepConfig {
    /// Spacing of the left-image grid of compared patches in the box, pixels...
    pub stride_px: usize,
    /// ... widened where the grid would hold more patches than this (a box seen close).
    pub max_patches: usize,
    /// Step between swept planes: their right-image points move this far, pixels.
    pub step_px: f64,
    /// Half size of the compared patches, pixels.
    pub half_patch_px: i32,
    /// A patch agrees with its plane's right-image patch above this ZNCC.
    pub agree_zncc: f32,
    /// The top face's plane holds at least this many agreeing patches.
    pub min_agreeing: usize,
    /// The best other peak (a plane agreeing with at least as many patches as its neighbours)
    /// farther than `peak_half_width_px` from the top's (in the right image) holds at most
    /// this share of its agreeing patches: else the sweep is ambiguous.
    pub max_rival_share: f64,
    /// Planes within this many pixels of the peak's (in the right image) are the peak's own.
    pub peak_half_width_px: f64,
}

impl Default for TopSweepConfig {
    fn default() -> Self {
        Self {
            stride_px: 3,
            max_patches: 2500,
            step_px: 0.5,
            half_patch_px: 3,
            agree_zncc: 0.8,
            min_agreeing: 30,
            max_rival_share: 0.9,
            peak_half_width_px: 2.0,
        }
    }
}

/// More planes than this (a step too fine for the stretch swept): [`sweep_top`] gives none.
pub const MAX_SWEEP_PLANES: usize = 4000;

/// The plane of a flat top face found by [`sweep_top`].
#[derive(Debug, Clone, PartialEq)]
pub struct TopSweep {
    /// Height of the plane above the support plane, metres.
    pub height_m: f64,
    /// Heights of the planes within `peak_half_width_px` of it: the stretch its matches are
    /// searched in.
    pub stretch_m: [f64; 2],
    /// The left-image grid points whose patches agree on that plane, with their patches'
    /// standard deviations (grey levels), the most textured first.
    pub agreeing: Vec<(Point2<f64>, f32)>,
    /// The agreeing patches of the best plane outside the peak.
    pub rival_agreeing: usize,
}

/// The height of a flat top face in a box, by a plane sweep: planes parallel to the support
/// plane (`normal_in_left . p = offset_m`, normal up) at heights from `heights_m[0]` to
/// `heights_m[1]`, each step moving the right-image point of the box centre's ray by
/// `step_px`; on each, every textured patch of a grid in the left box is compared with the
/// right-image patch where its ray meets the plane. The top face's plane is the one where most
/// agree (its pixels all lie on it; the side's and the table's agree each at their own height).
/// A print that looks alike when shifted along the epipolar lines (stripes, a repeated
/// pattern) agrees at other planes too, but for the face's outline: a rival peak holding more
/// than `max_rival_share` of the best's agreeing patches makes the sweep ambiguous (`None`), as
/// do fewer than `min_agreeing` patches, or more than [`MAX_SWEEP_PLANES`] planes.
#[allow(clippy::too_many_arguments)]
pub fn sweep_top(
    left: &GrayImage,
    right: &GrayImage,
    rig: &StereoRig,
    normal_in_left: &Vector3<f64>,
    offset_m: f64,
    box_px: &[f64; 4],
    heights_m: [f64; 2],
    config: &TopSweepConfig,
) -> Option<TopSweep> {
    // Distance along a ray to the plane at height h (`down` = normal . ray < 0).
    let along = |ray: &Vector3<f64>, h: f64| {
        let down = normal_in_left.dot(ray);
        (down < -1e-6).then(|| (h + offset_m) / down)
    };
    let project_right =
        |p: &Vector3<f64>| rig.right.project(&(rig.right_from_left * Point3::from(*p)));
    // The planes: uniform in inverse distance along the centre's ray.
    let centre = Point2::new(0.5 * (box_px[0] + box_px[2]), 0.5 * (box_px[1] + box_px[3]));
    let ray = rig.left.pixel_ray(&centre)?.into_inner();
    let (far, near) = (along(&ray, heights_m[0])?, along(&ray, heights_m[1])?);
    if !(far > near && near > 0.0) {
        return None;
    }
    let (a, b) = (project_right(&(ray * far))?, project_right(&(ray * near))?);
    let steps = ((a - b).norm() / config.step_px).ceil().max(1.0);
    if !(steps <= MAX_SWEEP_PLANES as f64) {
        return None;
    }
    let steps = steps as usize;
    let heights: Vec<f64> = (0..=steps)
        .map(|i| {
            let w = i as f64 / steps as f64;
            let l = 1.0 / ((1.0 - w) / far + w / near);
            l * normal_in_left.dot(&ray) - offset_m
        })
        .collect();
    // The grid, inside the box by the patch's half size.
    let h = config.half_patch_px;
    let area = (box_px[2] - box_px[0]).max(0.0) * (box_px[3] - box_px[1]).max(0.0);
    let stride = config
        .stride_px
        .max((area / config.max_patches.max(1) as f64).sqrt().ceil() as usize)
        .max(1);
    let (x0, y0) = (
        box_px[0].ceil() as i64 + h as i64,
        box_px[1].ceil() as i64 + h as i64,
    );
    let (x1, y1) = (
        box_px[2].floor() as i64 - h as i64,
        box_px[3].floor() as i64 - h as i64,
    );
    let grid: Vec<Point2<f64>> = (y0..=y1)
        .step_by(stride)
        .flat_map(|y| {
            (x0..=x1)
                .step_by(stride)
                .map(move |x| Point2::new(x as f64, y as f64))
        })
        .collect();
    // Per grid point: its patch's standard deviation and, per plane, whether it agrees there.
    let per_point: Vec<(Point2<f64>, f32, Vec<bool>)> = grid
        .par_iter()
        .filter_map(|p| {
            let (mut pl, mut pr) = (Vec::new(), Vec::new());
            patch(left, p, h, &mut pl)?;
            let n = pl.len() as f32;
            let m = pl.iter().sum::<f32>() / n;
            let sd = (pl.iter().map(|v| (v - m) * (v - m)).sum::<f32>() / n).sqrt() * 255.0;
            if sd < 2.0 {
                return None;
            }
            let ray = rig.left.pixel_ray(p)?.into_inner();
            let agree = heights
                .iter()
                .map(|&hm| {
                    let Some(l) = along(&ray, hm).filter(|l| *l > 0.0) else {
                        return false;
                    };
                    project_right(&(ray * l))
                        .and_then(|uv| patch(right, &uv, h, &mut pr))
                        .and_then(|()| zncc(&pl, &pr))
                        .is_some_and(|z| z >= config.agree_zncc)
                })
                .collect();
            Some((*p, sd, agree))
        })
        .collect();
    let counts: Vec<usize> = (0..heights.len())
        .map(|k| per_point.iter().filter(|(_, _, a)| a[k]).count())
        .collect();
    let best = (0..counts.len()).max_by_key(|&k| (counts[k], std::cmp::Reverse(k)))?;
    let half = (config.peak_half_width_px / config.step_px).round() as usize;
    // The rival: the best other peak (a plane agreeing at least as well as its neighbours),
    // not the peak's own flanks.
    let peak_at = |k: usize| {
        (k == 0 || counts[k] >= counts[k - 1])
            && (k + 1 == counts.len() || counts[k] >= counts[k + 1])
    };
    let rival = (0..counts.len())
        .filter(|&k| k.abs_diff(best) > half && peak_at(k))
        .map(|k| counts[k])
        .max()
        .unwrap_or(0);
    if counts[best] < config.min_agreeing
        || rival as f64 > config.max_rival_share * counts[best] as f64
    {
        return None;
    }
    let mut agreeing: Vec<(Point2<f64>, f32)> = per_point
        .iter()
        .filter(|(_, _, a)| a[best])
        .map(|(p, sd, _)| (*p, *sd))
        .collect();
    agreeing.sort_by(|a, b| b.1.total_cmp(&a.1));
    let lo = heights[best.saturating_sub(half)];
    let hi = heights[(best + half).min(heights.len() - 1)];
    Some(TopSweep {
        height_m: heights[best],
        stretch_m: [lo.min(hi), lo.max(hi)],
        agreeing,
        rival_agreeing: rival,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::test_rigs::imperfect_converging_rig;

    /// The table: the plane z = `TABLE_Z_M` of the left camera's frame (facing it), its normal
    /// up towards the camera: `normal . p = -TABLE_Z_M` on it.
    const TABLE_Z_M: f64 = 0.5;

    /// A disc floating `height_m` above the table, centred on the left camera's axis, with
    /// `disc` painting it (x, y in metres) and a smooth print on the table; rendered in both
    /// cameras of the rig by casting each pixel's ray.
    fn disc_scene(
        rig: &StereoRig,
        height_m: f64,
        radius_m: f64,
        disc: impl Fn(f64, f64) -> f32,
    ) -> (GrayImage, GrayImage) {
        let table = |x: f64, y: f64| {
            (0.5 + 0.2 * (x * 700.0).sin() * (y * 530.0).sin()
                + 0.1 * (x * 1900.0 + y * 1300.0).sin()) as f32
        };
        let shade = |origin: Point3<f64>, dir: Vector3<f64>| {
            let z_disc = TABLE_Z_M - height_m;
            let at = |z: f64| origin + dir * ((z - origin.z) / dir.z);
            let p = at(z_disc);
            if p.x.hypot(p.y) <= radius_m {
                disc(p.x, p.y)
            } else {
                let q = at(TABLE_Z_M);
                table(q.x, q.y)
            }
        };
        let left_from_right = rig.right_from_left.inverse();
        let render = |right: bool| {
            let camera = if right { &rig.right } else { &rig.left };
            let (w, h) = (1280usize, 720usize);
            let mut image = GrayImage::new(w, h, 0.0);
            for y in 0..h {
                for x in 0..w {
                    let ray = camera
                        .pixel_ray(&Point2::new(x as f64, y as f64))
                        .unwrap()
                        .into_inner();
                    let (origin, dir) = if right {
                        (left_from_right * Point3::origin(), left_from_right * ray)
                    } else {
                        (Point3::origin(), ray)
                    };
                    image.data[y * w + x] = shade(origin, dir);
                }
            }
            image
        };
        (render(false), render(true))
    }

    /// The left box of the disc, `height_m` above the table: its rim's projection.
    fn disc_box(rig: &StereoRig, height_m: f64, radius_m: f64) -> [f64; 4] {
        let mut b = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        for k in 0..360 {
            let a = f64::from(k).to_radians();
            let p = Point3::new(radius_m * a.cos(), radius_m * a.sin(), TABLE_Z_M - height_m);
            let uv = rig.left.project(&p).unwrap();
            b = [
                b[0].min(uv.x),
                b[1].min(uv.y),
                b[2].max(uv.x),
                b[3].max(uv.y),
            ];
        }
        b
    }

    /// Stripes across the epipolar lines, 4 mm wide, two tones: every stripe looks like the
    /// next, so each patch also agrees on the planes one stripe pair nearer or farther.
    fn stripes(x: f64, _y: f64) -> f32 {
        if (x / 0.004).floor().rem_euclid(2.0) == 0.0 {
            0.25
        } else {
            0.75
        }
    }

    fn sweep(rig: &StereoRig, images: &(GrayImage, GrayImage), b: &[f64; 4]) -> Option<TopSweep> {
        sweep_top(
            &images.0,
            &images.1,
            rig,
            &Vector3::new(0.0, 0.0, -1.0),
            -TABLE_Z_M,
            b,
            [0.012, 0.2],
            &TopSweepConfig::default(),
        )
    }

    /// A striped disc 80 mm above the table: its patches agree on many planes, one stripe pair
    /// apart, but only on the true one does the disc's outline agree too. The sweep's planes
    /// are about 1 mm apart there (0.5 px of the right image), so its height is within 1.5 mm
    /// (half a step, and a step for the peak's discreteness), and every agreeing patch lies on
    /// the disc.
    #[test]
    fn a_striped_top_face_is_found_by_the_plane_its_outline_agrees_on() {
        let rig = imperfect_converging_rig(0.0);
        let (h, r) = (0.08, 0.03);
        let images = disc_scene(&rig, h, r, stripes);
        let b = disc_box(&rig, h, r);
        let top = sweep(&rig, &images, &b).expect("the disc's plane");
        assert!(
            (top.height_m - h).abs() < 1.5e-3,
            "height {:.4} m, true {h}",
            top.height_m
        );
        assert!(
            top.stretch_m[0] < h && top.stretch_m[1] > h,
            "{:?}",
            top.stretch_m
        );
        assert!(top.agreeing.len() >= TopSweepConfig::default().min_agreeing);
        // A patch whose centre lies just off the disc may still lie on it mostly: within the
        // patch's half size (and a pixel) of the rim, in metres on the disc's plane.
        let near_rim_m = f64::from(TopSweepConfig::default().half_patch_px + 1) * (TABLE_Z_M - h)
            / rig.left.fx_px;
        for (p, _) in &top.agreeing {
            let ray = rig.left.pixel_ray(p).unwrap().into_inner();
            let q = ray * ((TABLE_Z_M - h) / ray.z);
            let off_m = q.x.hypot(q.y) - r;
            assert!(
                off_m <= near_rim_m,
                "agreeing patch at {p:?} {:.2} mm off the disc",
                off_m * 1e3
            );
        }
        assert!(
            (top.rival_agreeing as f64) < 0.9 * top.agreeing.len() as f64,
            "{} rivals {}",
            top.rival_agreeing,
            top.agreeing.len()
        );
    }

    /// The same stripes with no outline in the box (the disc larger than the box): each plane
    /// one stripe pair apart agrees as well as the true one, so the sweep cannot tell them
    /// apart and says so; and a disc without any texture gives no agreeing patches at all.
    #[test]
    fn a_top_face_the_sweep_cannot_decide_is_no_plane() {
        let rig = imperfect_converging_rig(0.0);
        let h = 0.08;
        let wide = disc_scene(&rig, h, 0.2, stripes);
        let b = disc_box(&rig, h, 0.03);
        assert_eq!(sweep(&rig, &wide, &b), None);
        let flat = disc_scene(&rig, h, 0.03, |_, _| 0.5);
        assert_eq!(sweep(&rig, &flat, &b), None);
    }
}
