//! Sub-pixel refinement of a stereo match along its epipolar line.
//!
//! Both patches are sampled in the rig's rectified frame, where the epipolar line of the left
//! point is the row `v_rect(left)`: the left patch around the left point, the right patch on the
//! same rectified row, shifted by `delta` along it. An integer search over `delta` maximises the
//! zero-mean normalised cross-correlation (ZNCC); a parabola through the peak and its neighbours
//! gives a first sub-pixel shift; Gauss-Newton on the affine photometric model
//! `L(x) = a R(x + delta) + b` (least squares over the patch, bilinear interpolation) then refines
//! `delta` to convergence. The refined right point lies exactly on the left point's epipolar line.

use nalgebra::{Matrix3, Point2, Vector3};

use crate::geometry::rectify::{Rectification, Side};
use crate::perception::image::GrayImage;

/// Settings of the refinement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefineConfig {
    /// The patch is `(2 h + 1)^2` pixels.
    pub half_window_px: usize,
    /// Integer search range around the matched position along the line, in pixels.
    pub search_px: i32,
    /// Gauss-Newton iterations at most.
    pub max_iterations: usize,
    /// Matches whose refined ZNCC is below this are refused (the patches do not agree).
    pub min_zncc: f32,
    /// Matches whose disparity standard deviation exceeds this are refused (no texture along the
    /// epipolar line: the aperture problem).
    pub max_disparity_sigma_px: f64,
    /// Image noise floor used in the disparity standard deviation, in grey levels (0-255).
    pub noise_floor_grey: f64,
}

impl Default for RefineConfig {
    fn default() -> Self {
        Self {
            half_window_px: 4,
            search_px: 2,
            max_iterations: 10,
            min_zncc: 0.8,
            max_disparity_sigma_px: 0.1,
            noise_floor_grey: 1.0,
        }
    }
}

/// A refined correspondence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Refined {
    pub left_px: Point2<f64>,
    pub right_px: Point2<f64>,
    /// Rectified disparity `along_left - along_right`, in rectified pixels.
    pub disparity_px: f64,
    /// How far refinement moved the right point along the line from the keypoint's projection
    /// onto it, in rectified pixels.
    pub shift_px: f64,
    /// ZNCC of the patches at the refined shift.
    pub zncc: f32,
    /// RMS of `L - (a R + b)` over the patch, in grey levels (0-255).
    pub residual_grey: f32,
    /// Standard deviation of the refined disparity, in rectified pixels: `sigma_I / sqrt(sum (a
    /// dR/d delta)^2)` from the final Gauss-Newton step, with `sigma_I` the larger of the residual
    /// RMS and the noise floor. Large when the patch has little texture along the epipolar line.
    pub disparity_sigma_px: f64,
}

/// Why a match could not be refined.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error, serde::Serialize)]
pub enum RefineFailure {
    #[error("the patch leaves the image")]
    OutsideImage,
    #[error("the patch is textureless")]
    Textureless,
    #[error("the correlation peak is at the edge of the search range")]
    PeakAtEdge,
    #[error("the refined patches do not agree (ZNCC below the minimum)")]
    LowCorrelation,
    #[error("the refinement did not converge")]
    NoConvergence,
    #[error("too little texture along the epipolar line (disparity uncertain)")]
    Aperture,
    #[error("two patch sizes give different disparities (the patch straddles a depth edge)")]
    WindowsDisagree,
}

struct Sampler<'a> {
    rect: &'a Rectification,
    vertical: bool,
}

impl Sampler<'_> {
    fn rect_point(&self, along: f64, across: f64) -> Point2<f64> {
        if self.vertical {
            Point2::new(across, along)
        } else {
            Point2::new(along, across)
        }
    }

    /// Samples `image` (of `side`) at the rectified positions `(along + i, across + j)` for the
    /// patch offsets, or `None` when any sample falls outside.
    fn patch(
        &self,
        image: &GrayImage,
        side: Side,
        along: f64,
        across: f64,
        h: i64,
        out: &mut Vec<f32>,
    ) -> Option<()> {
        out.clear();
        for j in -h..=h {
            for i in -h..=h {
                let src = self
                    .rect
                    .source_pixel(side, &self.rect_point(along + i as f64, across + j as f64))?;
                out.push(image.sample_bilinear(src.x, src.y)?);
            }
        }
        Some(())
    }
}

fn zncc(a: &[f32], b: &[f32]) -> Option<f32> {
    let n = a.len() as f32;
    let ma = a.iter().sum::<f32>() / n;
    let mb = b.iter().sum::<f32>() / n;
    let (mut sab, mut saa, mut sbb) = (0.0f32, 0.0f32, 0.0f32);
    for (x, y) in a.iter().zip(b) {
        let (dx, dy) = (x - ma, y - mb);
        sab += dx * dy;
        saa += dx * dx;
        sbb += dy * dy;
    }
    // Below about 0.5 grey levels of standard deviation there is nothing to correlate.
    let floor = n * (0.5 / 255.0f32).powi(2);
    (saa > floor && sbb > floor).then(|| sab / (saa * sbb).sqrt())
}

/// Refines the match `left_px` <-> `right_px` (see the module doc).
pub fn refine_match(
    rect: &Rectification,
    left_image: &GrayImage,
    right_image: &GrayImage,
    left_px: &Point2<f64>,
    right_px: &Point2<f64>,
    config: &RefineConfig,
) -> Result<Refined, RefineFailure> {
    let sampler = Sampler {
        rect,
        vertical: rect.vertical,
    };
    let split = |p: Point2<f64>| {
        if rect.vertical {
            (p.y, p.x)
        } else {
            (p.x, p.y)
        }
    };
    let (al, cl) = split(
        rect.rectify_pixel(Side::Left, left_px)
            .ok_or(RefineFailure::OutsideImage)?,
    );
    let (ar, _) = split(
        rect.rectify_pixel(Side::Right, right_px)
            .ok_or(RefineFailure::OutsideImage)?,
    );
    let h = config.half_window_px as i64;
    let mut left_patch = Vec::new();
    sampler
        .patch(left_image, Side::Left, al, cl, h, &mut left_patch)
        .ok_or(RefineFailure::OutsideImage)?;
    let mut right_patch = Vec::new();
    // Integer search along the line.
    let mut scores = Vec::new();
    for k in -config.search_px..=config.search_px {
        let ok = sampler.patch(
            right_image,
            Side::Right,
            ar + k as f64,
            cl,
            h,
            &mut right_patch,
        );
        let score = ok.and_then(|_| zncc(&left_patch, &right_patch));
        scores.push(score);
    }
    if scores.iter().all(Option::is_none) {
        return Err(if scores.is_empty() {
            RefineFailure::OutsideImage
        } else {
            RefineFailure::Textureless
        });
    }
    let (best_k, best) = scores
        .iter()
        .enumerate()
        .filter_map(|(k, s)| s.map(|s| (k, s)))
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .ok_or(RefineFailure::Textureless)?;
    if best_k == 0 || best_k + 1 == scores.len() {
        return Err(RefineFailure::PeakAtEdge);
    }
    let (Some(sm), Some(sp)) = (scores[best_k - 1], scores[best_k + 1]) else {
        return Err(RefineFailure::PeakAtEdge);
    };
    let curvature = sm - 2.0 * best + sp;
    let parabola = if curvature < 0.0 {
        0.5 * (sm - sp) / curvature
    } else {
        0.0
    };
    let mut delta = (best_k as i32 - config.search_px) as f64 + parabola.clamp(-0.5, 0.5) as f64;
    // Gauss-Newton on L = a R(delta) + b.
    let (mut a, mut b) = (1.0f64, 0.0f64);
    let mut plus = Vec::new();
    let mut minus = Vec::new();
    let mut converged = false;
    let mut gradient_energy = 0.0;
    for _ in 0..config.max_iterations {
        let e = 0.25;
        sampler
            .patch(
                right_image,
                Side::Right,
                ar + delta,
                cl,
                h,
                &mut right_patch,
            )
            .ok_or(RefineFailure::OutsideImage)?;
        sampler
            .patch(right_image, Side::Right, ar + delta + e, cl, h, &mut plus)
            .ok_or(RefineFailure::OutsideImage)?;
        sampler
            .patch(right_image, Side::Right, ar + delta - e, cl, h, &mut minus)
            .ok_or(RefineFailure::OutsideImage)?;
        let mut jtj = Matrix3::zeros();
        let mut jtr = Vector3::zeros();
        gradient_energy = 0.0;
        for i in 0..left_patch.len() {
            let r_val = right_patch[i] as f64;
            let grad = (plus[i] - minus[i]) as f64 / (2.0 * e);
            let residual = left_patch[i] as f64 - (a * r_val + b);
            let j = Vector3::new(a * grad, r_val, 1.0);
            gradient_energy += (a * grad) * (a * grad);
            jtj += j * j.transpose();
            jtr += j * residual;
        }
        let Some(step) = jtj.lu().solve(&jtr) else {
            return Err(RefineFailure::Textureless);
        };
        let step_delta = step.x.clamp(-0.5, 0.5);
        delta += step_delta;
        a += step.y;
        b += step.z;
        if delta.abs() > config.search_px as f64 + 1.0 {
            return Err(RefineFailure::NoConvergence);
        }
        if step_delta.abs() < 1e-3 {
            converged = true;
            break;
        }
    }
    if !converged {
        return Err(RefineFailure::NoConvergence);
    }
    sampler
        .patch(
            right_image,
            Side::Right,
            ar + delta,
            cl,
            h,
            &mut right_patch,
        )
        .ok_or(RefineFailure::OutsideImage)?;
    let score = zncc(&left_patch, &right_patch).ok_or(RefineFailure::Textureless)?;
    if score < config.min_zncc {
        return Err(RefineFailure::LowCorrelation);
    }
    let n = left_patch.len() as f64;
    let residual = (left_patch
        .iter()
        .zip(&right_patch)
        .map(|(l, r)| (*l as f64 - (a * *r as f64 + b)).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    let sigma_i = residual.max(config.noise_floor_grey / 255.0);
    let disparity_sigma_px = if gradient_energy > 0.0 {
        sigma_i / gradient_energy.sqrt()
    } else {
        f64::INFINITY
    };
    if disparity_sigma_px > config.max_disparity_sigma_px {
        return Err(RefineFailure::Aperture);
    }
    let right_rect = sampler.rect_point(ar + delta, cl);
    let right_refined = rect
        .source_pixel(Side::Right, &right_rect)
        .ok_or(RefineFailure::OutsideImage)?;
    Ok(Refined {
        left_px: *left_px,
        right_px: right_refined,
        disparity_px: al - (ar + delta),
        shift_px: delta,
        zncc: score,
        residual_grey: (residual * 255.0) as f32,
        disparity_sigma_px,
    })
}
