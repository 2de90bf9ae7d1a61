//! Descriptor matching: brute force (the baseline) and under the epipolar constraint.
//!
//! Both use the L2 distance between unit descriptors, Lowe's ratio test (best over second-best
//! distance among the candidates) and, optionally, a mutual check (the right keypoint's best left
//! candidate must be the same left keypoint).
//!
//! The epipolar matcher works for any rig, parallel or not: keypoints are mapped into the
//! Bouguet-rectified frame of the rig ([`Rectification`]) where every epipolar line is a row, so
//! right keypoints are bucketed by rectified row and sorted by rectified column; a left keypoint
//! then only visits the right keypoints of the rows within the band of its epipolar line and within
//! the disparity range, with the same Laplacian sign, and each candidate is checked with its exact
//! Sampson distance in undistorted pixels. The search is linear in the number of candidates, not
//! quadratic in the number of keypoints.

use nalgebra::{Matrix3, Point2};
use rayon::prelude::*;

use super::surf::Keypoint;
use crate::geometry::epipolar::sampson_distance_px;
use crate::geometry::rectify::{Rectification, RectifyError, Side};
use crate::geometry::StereoRig;

/// A descriptor match between keypoint `left` of the left list and `right` of the right list.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct DescriptorMatch {
    pub left: usize,
    pub right: usize,
    /// L2 distance between the descriptors.
    pub distance: f32,
    /// Best over second-best distance among the candidates; 0 when there was one candidate.
    pub ratio: f32,
    /// Sampson distance of the keypoint pair from the epipolar constraint, in undistorted pixels
    /// (`None` for brute-force matches, which do not look at geometry).
    pub epipolar_px: Option<f64>,
}

/// Settings of the brute-force matcher.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BruteForceConfig {
    /// Lowe's ratio: keep a match when best < ratio * second best.
    pub ratio: f32,
    pub mutual: bool,
    /// Largest accepted descriptor distance (unit descriptors: 0 to 2).
    pub max_distance: f32,
}

impl Default for BruteForceConfig {
    fn default() -> Self {
        Self {
            ratio: 0.8,
            mutual: true,
            max_distance: 0.6,
        }
    }
}

/// Settings of the epipolar matcher.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpipolarConfig {
    /// Largest Sampson distance from the epipolar constraint, in undistorted pixels.
    pub band_px: f64,
    /// Disparity range in rectified pixels (`u_left - u_right`); `f b / z` converts depths.
    pub min_disparity_px: f64,
    pub max_disparity_px: f64,
    pub ratio: f32,
    pub mutual: bool,
    pub max_distance: f32,
    /// Only compare keypoints whose Laplacians have the same sign.
    pub same_laplacian: bool,
}

impl Default for EpipolarConfig {
    fn default() -> Self {
        Self {
            band_px: 2.0,
            min_disparity_px: 0.0,
            max_disparity_px: 1000.0,
            ratio: 0.8,
            mutual: true,
            max_distance: 0.6,
            same_laplacian: true,
        }
    }
}

impl EpipolarConfig {
    /// The disparity range for a depth range on a rig (rectified focal length times baseline
    /// over depth), with one pixel of slack on each side.
    pub fn with_depth_range(
        self,
        rect: &Rectification,
        min_depth_m: f64,
        max_depth_m: f64,
    ) -> Self {
        let fb = rect.camera().fx_px * rect.rectified.baseline_m();
        Self {
            min_disparity_px: (fb / max_depth_m.max(1e-9) - 1.0).max(0.0),
            max_disparity_px: fb / min_depth_m.max(1e-9) + 1.0,
            ..self
        }
    }
}

#[inline]
fn distance2(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// Best and second-best squared distances and the best index over `candidates`.
fn best_two<'a>(
    query: &[f32],
    candidates: impl Iterator<Item = (usize, &'a [f32])>,
) -> Option<(usize, f32, f32)> {
    let mut best = (usize::MAX, f32::INFINITY);
    let mut second = f32::INFINITY;
    for (i, d) in candidates {
        let e = distance2(query, d);
        if e < best.1 {
            second = best.1;
            best = (i, e);
        } else if e < second {
            second = e;
        }
    }
    (best.0 != usize::MAX).then_some((best.0, best.1, second))
}

fn accept(best2: f32, second2: f32, ratio: f32, max_distance: f32) -> Option<(f32, f32)> {
    let best = best2.sqrt();
    let second = second2.sqrt();
    if best > max_distance {
        return None;
    }
    let r = if second.is_finite() && second > 0.0 {
        best / second
    } else {
        0.0
    };
    (r < ratio).then_some((best, r))
}

/// Brute force: every left descriptor against every right one.
pub fn match_brute_force(
    left: &[Keypoint],
    right: &[Keypoint],
    config: &BruteForceConfig,
) -> Vec<DescriptorMatch> {
    let back: Vec<Option<usize>> = if config.mutual {
        right
            .iter()
            .map(|r| {
                best_two(
                    &r.descriptor,
                    left.iter()
                        .enumerate()
                        .map(|(i, k)| (i, k.descriptor.as_slice())),
                )
                .map(|b| b.0)
            })
            .collect()
    } else {
        Vec::new()
    };
    let mut out = Vec::new();
    for (li, l) in left.iter().enumerate() {
        let Some((ri, b, s)) = best_two(
            &l.descriptor,
            right
                .iter()
                .enumerate()
                .map(|(i, k)| (i, k.descriptor.as_slice())),
        ) else {
            continue;
        };
        let Some((distance, ratio)) = accept(b, s, config.ratio, config.max_distance) else {
            continue;
        };
        if config.mutual && back.get(ri).copied().flatten() != Some(li) {
            continue;
        }
        out.push(DescriptorMatch {
            left: li,
            right: ri,
            distance,
            ratio,
            epipolar_px: None,
        });
    }
    out
}

/// A keypoint placed in the rectified frame.
#[derive(Debug, Clone, Copy)]
struct Placed {
    index: usize,
    /// Along the epipolar direction (rectified x, or y for a vertical rig).
    along: f64,
    /// Across it (the rectified row).
    across: f64,
    undistorted: Point2<f64>,
}

/// Keypoints of one side bucketed by rectified row, each bucket sorted by `along`.
struct Buckets {
    bucket_px: f64,
    first_row: i64,
    rows: Vec<Vec<Placed>>,
}

impl Buckets {
    fn new(placed: &[Placed], bucket_px: f64) -> Self {
        let bucket_px = bucket_px.max(0.5);
        let key = |p: &Placed| (p.across / bucket_px).floor() as i64;
        let first_row = placed.iter().map(key).min().unwrap_or(0);
        let last_row = placed.iter().map(key).max().unwrap_or(-1);
        let n = (last_row - first_row + 1).max(0) as usize;
        let mut rows = vec![Vec::new(); n];
        for p in placed {
            rows[(key(p) - first_row) as usize].push(*p);
        }
        for r in &mut rows {
            r.sort_by(|a, b| a.along.total_cmp(&b.along));
        }
        Self {
            bucket_px,
            first_row,
            rows,
        }
    }

    /// Keypoints with `|across - row| <= band` and `along` in `[lo, hi]`.
    fn query(&self, across: f64, band: f64, lo: f64, hi: f64) -> impl Iterator<Item = &Placed> {
        let r0 = ((across - band) / self.bucket_px).floor() as i64 - self.first_row;
        let r1 = ((across + band) / self.bucket_px).floor() as i64 - self.first_row;
        let n = self.rows.len() as i64;
        let range = r0.clamp(0, n)..(r1 + 1).clamp(0, n);
        self.rows[range.start as usize..range.end as usize]
            .iter()
            .flat_map(move |row| {
                let start = row.partition_point(|p| p.along < lo);
                row[start..]
                    .iter()
                    .take_while(move |p| p.along <= hi)
                    .filter(move |p| (p.across - across).abs() <= band)
            })
    }
}

/// The epipolar-constrained matcher of one rig.
#[derive(Debug, Clone)]
pub struct EpipolarMatcher {
    pub rectification: Rectification,
    fundamental: Matrix3<f64>,
}

impl EpipolarMatcher {
    pub fn new(rig: &StereoRig) -> Result<Self, RectifyError> {
        Ok(Self {
            rectification: Rectification::new(rig)?,
            fundamental: rig.fundamental(),
        })
    }

    fn place(&self, side: Side, keypoints: &[Keypoint]) -> Vec<Placed> {
        let cam = match side {
            Side::Left => &self.rectification.rig.left,
            Side::Right => &self.rectification.rig.right,
        };
        // Each keypoint on its own (one undistortion each, shared by its rectified and its ideal
        // pixel): in parallel, in the keypoints' order.
        keypoints
            .par_iter()
            .enumerate()
            .filter_map(|(index, k)| {
                let xn = cam.normalized_from_pixel(&Point2::new(k.x_px, k.y_px))?;
                let r = self.rectification.rectify_normalized(side, &xn)?;
                let undistorted = cam.ideal_pixel_from_normalized(&xn);
                let (along, across) = if self.rectification.vertical {
                    (r.y, r.x)
                } else {
                    (r.x, r.y)
                };
                Some(Placed {
                    index,
                    along,
                    across,
                    undistorted,
                })
            })
            .collect()
    }

    /// Matches left and right keypoints under the epipolar constraint (see the module doc).
    pub fn match_keypoints(
        &self,
        left: &[Keypoint],
        right: &[Keypoint],
        config: &EpipolarConfig,
    ) -> Vec<DescriptorMatch> {
        let placed_left = self.place(Side::Left, left);
        let placed_right = self.place(Side::Right, right);
        // Rows are searched with a band a little wider than the Sampson band (rectification
        // changes the pixel scale slightly); the exact Sampson test follows.
        let row_band = 1.5 * config.band_px + 0.5;
        let right_buckets = Buckets::new(&placed_right, row_band);
        let left_buckets = Buckets::new(&placed_left, row_band);
        let f = &self.fundamental;
        // Disparity is u_left - u_right along the epipolar direction, so a right point at
        // `along_r` pairs with left points at `along_r + [dmin, dmax]`.
        let (dmin, dmax) = (config.min_disparity_px, config.max_disparity_px);
        let sign = if self
            .rectification
            .rectified
            .right_from_left
            .translation
            .vector[if self.rectification.vertical { 1 } else { 0 }]
            < 0.0
        {
            1.0
        } else {
            -1.0
        };
        let (lo_off, hi_off) = if sign > 0.0 {
            (-dmax, -dmin)
        } else {
            (dmin, dmax)
        };
        let compatible = |l: &Keypoint, r: &Keypoint| {
            !config.same_laplacian || l.laplacian_positive == r.laplacian_positive
        };
        let best_right_of = |pl: &Placed| {
            let l = &left[pl.index];
            let cands = right_buckets
                .query(pl.across, row_band, pl.along + lo_off, pl.along + hi_off)
                .filter(|pr| compatible(l, &right[pr.index]))
                .filter(|pr| {
                    sampson_distance_px(f, &pl.undistorted, &pr.undistorted) <= config.band_px
                })
                .map(|pr| (pr.index, right[pr.index].descriptor.as_slice()));
            best_two(&l.descriptor, cands)
        };
        let best_left_of = |pr: &Placed| {
            let r = &right[pr.index];
            let cands = left_buckets
                .query(pr.across, row_band, pr.along - hi_off, pr.along - lo_off)
                .filter(|pl| compatible(&left[pl.index], r))
                .filter(|pl| {
                    sampson_distance_px(f, &pl.undistorted, &pr.undistorted) <= config.band_px
                })
                .map(|pl| (pl.index, left[pl.index].descriptor.as_slice()));
            best_two(&r.descriptor, cands).map(|b| b.0)
        };
        let right_by_index: std::collections::HashMap<usize, &Placed> =
            placed_right.iter().map(|p| (p.index, p)).collect();
        // Each left keypoint's match depends on no other's: in parallel, in the left order.
        placed_left
            .par_iter()
            .filter_map(|pl| {
                let (ri, b, s) = best_right_of(pl)?;
                let (distance, ratio) = accept(b, s, config.ratio, config.max_distance)?;
                let pr = right_by_index.get(&ri)?;
                if config.mutual && best_left_of(pr) != Some(pl.index) {
                    return None;
                }
                Some(DescriptorMatch {
                    left: pl.index,
                    right: ri,
                    distance,
                    ratio,
                    epipolar_px: Some(sampson_distance_px(f, &pl.undistorted, &pr.undistorted)),
                })
            })
            .collect()
    }
}
