//! The stereo feature pipeline: SURF inside paired regions of interest, matching (epipolar or
//! brute force) and sub-pixel refinement, with counts of what was rejected and why.

use std::collections::{BTreeMap, HashSet};
use std::time::Instant;

use nalgebra::{Point2, Point3, Vector3};
use rayon::prelude::*;

use super::integral::PixelRect;
use super::matching::{
    match_brute_force, BruteForceConfig, DescriptorMatch, EpipolarConfig, EpipolarMatcher,
};
use super::refine::{
    refine_match, refine_match_cross_checked, RefineConfig, RefineFailure, Refined,
};
use super::surf::{detect_and_describe, Keypoint, SurfConfig};
use crate::geometry::epipolar::sampson_distance_px;
use crate::geometry::rectify::{Rectification, RectifyError, Side};
use crate::geometry::StereoRig;
use crate::perception::image::GrayImage;

/// Which matcher to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum MatcherKind {
    Epipolar,
    BruteForce,
}

/// Settings of the whole pipeline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StereoFeatureConfig {
    pub surf: SurfConfig,
    pub matcher: MatcherKind,
    pub epipolar: EpipolarConfig,
    pub brute_force: BruteForceConfig,
    pub refine: RefineConfig,
    /// Refine a second time with this patch half-size and refuse matches whose two refined
    /// disparities differ by more than `max_cross_check_px`: a patch straddling an occlusion
    /// boundary is pulled differently by two windows. `None` disables it.
    pub cross_check_half_window_px: Option<usize>,
    pub max_cross_check_px: f64,
    /// Depth range of the scene, in metres: sets the disparity range of the epipolar matcher and
    /// the right-image search regions.
    pub min_depth_m: f64,
    pub max_depth_m: f64,
    /// Keep at most this many left keypoints per left region, the strongest (largest Hessian
    /// response); `None` keeps all. Bounds the refinement's cost on large, textured regions.
    pub max_left_keypoints_per_roi: Option<usize>,
}

impl Default for StereoFeatureConfig {
    fn default() -> Self {
        Self {
            surf: SurfConfig::stereo(),
            matcher: MatcherKind::Epipolar,
            epipolar: EpipolarConfig::default(),
            brute_force: BruteForceConfig::default(),
            refine: RefineConfig::default(),
            // Chosen on rendered seeds 1-6 (the benchmark measures on seeds 101-110).
            cross_check_half_window_px: Some(6),
            max_cross_check_px: 0.3,
            min_depth_m: 0.15,
            max_depth_m: 10.0,
            max_left_keypoints_per_roi: None,
        }
    }
}

/// A refined stereo correspondence.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct StereoMatch {
    /// Indices into the keypoint lists.
    pub left: usize,
    pub right: usize,
    /// The left keypoint, image pixels.
    pub left_px: [f64; 2],
    /// The refined right point (on the left point's epipolar line), image pixels.
    pub right_px: [f64; 2],
    /// The right keypoint before refinement.
    pub right_keypoint_px: [f64; 2],
    pub distance: f32,
    pub ratio: f32,
    /// Sampson distance of the keypoint pair before refinement, undistorted pixels.
    pub epipolar_px: f64,
    /// Sampson distance of the refined pair (zero up to rounding: refinement stays on the line).
    pub refined_epipolar_px: f64,
    /// Rectified disparity after refinement, pixels.
    pub disparity_px: f64,
    pub disparity_sigma_px: f64,
    pub zncc: f32,
    /// How far refinement moved the right point along the line, pixels.
    pub refinement_shift_px: f64,
    /// Half-size of the patch that refined it: `refine`'s, or a wider one ([`refine_wide`]).
    pub half_window_px: usize,
}

/// Everything the pipeline found.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StereoFeatures {
    pub matcher: MatcherKind,
    pub rois_left: Vec<PixelRect>,
    pub rois_right: Vec<PixelRect>,
    pub keypoints_left: Vec<Keypoint>,
    pub keypoints_right: Vec<Keypoint>,
    /// Descriptor matches before refinement.
    pub descriptor_matches: Vec<DescriptorMatch>,
    pub matches: Vec<StereoMatch>,
    /// Descriptor matches refused by the refinement, by reason.
    pub refinement_rejected: BTreeMap<String, usize>,
    /// The descriptor matches (indices into `descriptor_matches`) that the refinement refused
    /// for want of texture: the patches' ZNCC below the minimum, or the disparity too uncertain.
    /// [`refine_wide`] can try them again with a larger patch.
    pub texture_refused: Vec<usize>,
    /// The descriptor matches whose correlation peak lay at the edge of the refinement's search
    /// range (the descriptor match that far off the patches' best agreement).
    /// [`refine_again`] can try them again with a wider search.
    pub search_refused: Vec<usize>,
    pub detect_ms: f64,
    pub match_ms: f64,
    pub refine_ms: f64,
}

/// Detects keypoints in several regions, without duplicates where regions overlap.
pub fn detect_in_rois(image: &GrayImage, rois: &[PixelRect], config: &SurfConfig) -> Vec<Keypoint> {
    let regions: Vec<(PixelRect, Option<usize>)> = rois.iter().map(|r| (*r, None)).collect();
    detect_in_regions(image, &regions, config)
}

/// As [`detect_in_rois`], with a cap of its own for each region: at most that many keypoints of
/// the region, the strongest or, with `config.grid_cells`, the strongest of each cell in turn
/// (`None`: all).
pub fn detect_in_regions(
    image: &GrayImage,
    regions: &[(PixelRect, Option<usize>)],
    config: &SurfConfig,
) -> Vec<Keypoint> {
    // The regions in parallel, merged in their order; a keypoint that two overlapping regions
    // both found is kept once.
    let found: Vec<Vec<Keypoint>> = regions
        .par_iter()
        .map(|(roi, cap)| {
            // Only the keypoints kept are described: detect_and_describe describes the
            // strongest first and stops at its `max_keypoints`.
            let capped = SurfConfig {
                max_keypoints: cap.map_or(config.max_keypoints, |c| c.min(config.max_keypoints)),
                ..*config
            };
            let mut found = detect_and_describe(image, roi, &capped);
            if let Some(cap) = cap {
                found.sort_by(|a, b| b.response.total_cmp(&a.response));
                found.truncate(*cap);
            }
            found
        })
        .collect();
    let mut seen = HashSet::new();
    let mut all: Vec<Keypoint> = Vec::new();
    for kp in found.into_iter().flatten() {
        if seen.insert([kp.x_px.to_bits(), kp.y_px.to_bits(), kp.scale_px.to_bits()]) {
            all.push(kp);
        }
    }
    all
}

/// The right-image region where the scene seen in `left_roi` can appear, for a disparity range:
/// the left region's corners moved along their epipolar lines by the disparity range, in the
/// rectified frame, and back into the right image, plus `margin_px`.
pub fn right_search_roi(
    matcher: &EpipolarMatcher,
    left_roi: &PixelRect,
    min_disparity_px: f64,
    max_disparity_px: f64,
    margin_px: f64,
) -> Option<PixelRect> {
    let rect = &matcher.rectification;
    let t = rect.rectified.right_from_left.translation.vector;
    let sign = if (if rect.vertical { t.y } else { t.x }) < 0.0 {
        -1.0
    } else {
        1.0
    };
    let (x0, y0) = (left_roi.x as f64 - 0.5, left_roi.y as f64 - 0.5);
    let (x1, y1) = (x0 + left_roi.width as f64, y0 + left_roi.height as f64);
    let mut lo = Point2::new(f64::INFINITY, f64::INFINITY);
    let mut hi = Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
    let n = 8;
    for k in 0..=n {
        let f = k as f64 / n as f64;
        for corner in [
            Point2::new(x0 + f * (x1 - x0), y0),
            Point2::new(x0 + f * (x1 - x0), y1),
            Point2::new(x0, y0 + f * (y1 - y0)),
            Point2::new(x1, y0 + f * (y1 - y0)),
        ] {
            let r = rect.rectify_pixel(Side::Left, &corner)?;
            for d in [min_disparity_px, max_disparity_px] {
                let shifted = if rect.vertical {
                    Point2::new(r.x, r.y + sign * d)
                } else {
                    Point2::new(r.x + sign * d, r.y)
                };
                if let Some(p) = rect.source_pixel(Side::Right, &shifted) {
                    lo = Point2::new(lo.x.min(p.x), lo.y.min(p.y));
                    hi = Point2::new(hi.x.max(p.x), hi.y.max(p.y));
                }
            }
        }
    }
    if !(lo.x.is_finite() && hi.x.is_finite()) {
        return None;
    }
    let x = (lo.x - margin_px).floor() as i64;
    let y = (lo.y - margin_px).floor() as i64;
    Some(PixelRect::new(
        x,
        y,
        (hi.x + margin_px).ceil() as i64 - x + 1,
        (hi.y + margin_px).ceil() as i64 - y + 1,
    ))
}

/// Runs the pipeline. `rois_left` empty means the whole image; `rois_right` empty means the
/// search region of each left region ([`right_search_roi`]). Each left region keeps at most
/// `config.max_left_keypoints_per_roi` keypoints.
pub fn stereo_features(
    left: &GrayImage,
    right: &GrayImage,
    rig: &StereoRig,
    rois_left: &[PixelRect],
    rois_right: &[PixelRect],
    config: &StereoFeatureConfig,
) -> Result<StereoFeatures, RectifyError> {
    let caps = vec![config.max_left_keypoints_per_roi; rois_left.len()];
    stereo_features_capped(left, right, rig, rois_left, &caps, rois_right, config)
}

/// As [`stereo_features`], with a keypoint cap for each left region (`left_caps[k]` for
/// `rois_left[k]`; a region without an entry keeps `config.max_left_keypoints_per_roi`).
pub fn stereo_features_capped(
    left: &GrayImage,
    right: &GrayImage,
    rig: &StereoRig,
    rois_left: &[PixelRect],
    left_caps: &[Option<usize>],
    rois_right: &[PixelRect],
    config: &StereoFeatureConfig,
) -> Result<StereoFeatures, RectifyError> {
    let matcher = EpipolarMatcher::new(rig)?;
    let epipolar = config.epipolar.with_depth_range(
        &matcher.rectification,
        config.min_depth_m,
        config.max_depth_m,
    );
    let rois_left: Vec<PixelRect> = if rois_left.is_empty() {
        vec![PixelRect::full(left.width, left.height)]
    } else {
        rois_left.to_vec()
    };
    let rois_right: Vec<PixelRect> = if !rois_right.is_empty() {
        rois_right.to_vec()
    } else if rois_left.len() == 1 && rois_left[0] == PixelRect::full(left.width, left.height) {
        vec![PixelRect::full(right.width, right.height)]
    } else {
        rois_left
            .iter()
            .filter_map(|r| {
                right_search_roi(
                    &matcher,
                    r,
                    epipolar.min_disparity_px,
                    epipolar.max_disparity_px,
                    2.0 * epipolar.band_px,
                )
            })
            .filter_map(|r| r.clip(right.width, right.height))
            .collect()
    };
    let regions_left: Vec<(PixelRect, Option<usize>)> = rois_left
        .iter()
        .enumerate()
        .map(|(k, r)| {
            (
                *r,
                left_caps
                    .get(k)
                    .copied()
                    .unwrap_or(config.max_left_keypoints_per_roi),
            )
        })
        .collect();
    let t0 = Instant::now();
    let (keypoints_left, keypoints_right) = rayon::join(
        || detect_in_regions(left, &regions_left, &config.surf),
        || detect_in_rois(right, &rois_right, &config.surf),
    );
    let detect_ms = t0.elapsed().as_secs_f64() * 1e3;
    let t1 = Instant::now();
    let descriptor_matches: Vec<DescriptorMatch> = match config.matcher {
        MatcherKind::Epipolar => {
            matcher.match_keypoints(&keypoints_left, &keypoints_right, &epipolar)
        }
        MatcherKind::BruteForce => {
            match_brute_force(&keypoints_left, &keypoints_right, &config.brute_force)
        }
    };
    let match_ms = t1.elapsed().as_secs_f64() * 1e3;
    let t2 = Instant::now();
    let f = rig.fundamental();
    let rect = &matcher.rectification;
    // Each match is refined on its own: in parallel, collected in the matches' order.
    let refined: Vec<Result<Refined, RefineFailure>> = descriptor_matches
        .par_iter()
        .map(|m| {
            let (lp, rp) = keypoint_pair(&keypoints_left, &keypoints_right, m);
            refine_checked(
                rect,
                left,
                right,
                &lp,
                &rp,
                &config.refine,
                config.cross_check_half_window_px,
                config.max_cross_check_px,
            )
        })
        .collect();
    let mut matches = Vec::new();
    let mut texture_refused = Vec::new();
    let mut search_refused = Vec::new();
    let mut refinement_rejected = BTreeMap::new();
    for (k, (m, refined)) in descriptor_matches.iter().zip(refined).enumerate() {
        match refined {
            Ok(refined) => matches.push(stereo_match(
                rig,
                &f,
                (&keypoints_left, &keypoints_right),
                m,
                &refined,
                config.refine.half_window_px,
            )),
            Err(reason) => {
                if matches!(
                    reason,
                    RefineFailure::LowCorrelation | RefineFailure::Aperture
                ) {
                    texture_refused.push(k);
                }
                if reason == RefineFailure::PeakAtEdge {
                    search_refused.push(k);
                }
                *refinement_rejected.entry(reason.to_string()).or_insert(0) += 1
            }
        }
    }
    let refine_ms = t2.elapsed().as_secs_f64() * 1e3;
    Ok(StereoFeatures {
        matcher: config.matcher,
        rois_left,
        rois_right,
        keypoints_left,
        keypoints_right,
        descriptor_matches,
        matches,
        refinement_rejected,
        texture_refused,
        search_refused,
        detect_ms,
        match_ms,
        refine_ms,
    })
}

/// A descriptor match's left and right keypoints, image pixels.
fn keypoint_pair(
    left: &[Keypoint],
    right: &[Keypoint],
    m: &DescriptorMatch,
) -> (Point2<f64>, Point2<f64>) {
    let (l, r) = (&left[m.left], &right[m.right]);
    (Point2::new(l.x_px, l.y_px), Point2::new(r.x_px, r.y_px))
}

/// One refinement with `refine`'s settings and, with `cross_half`, its cross-check: a second
/// patch of that half-size must give a disparity within `max_cross_check_px` (a patch
/// straddling an occlusion boundary is pulled differently by two windows).
#[allow(clippy::too_many_arguments)]
fn refine_checked(
    rect: &Rectification,
    left: &GrayImage,
    right: &GrayImage,
    lp: &Point2<f64>,
    rp: &Point2<f64>,
    refine: &RefineConfig,
    cross_half: Option<usize>,
    max_cross_check_px: f64,
) -> Result<Refined, RefineFailure> {
    match cross_half {
        None => refine_match(rect, left, right, lp, rp, refine),
        Some(h) => {
            // A tenth of the threshold: the comparison moves by at most that.
            let tolerance = 0.1 * max_cross_check_px;
            refine_match_cross_checked(rect, left, right, lp, rp, refine, h, tolerance).and_then(
                |(refined, second_disparity_px)| {
                    if (second_disparity_px - refined.disparity_px).abs() > max_cross_check_px {
                        Err(RefineFailure::WindowsDisagree)
                    } else {
                        Ok(refined)
                    }
                },
            )
        }
    }
}

/// Two refined disparities closer than this, rectified pixels, are one peak ([`guided_match`]);
/// as two refined right points, right-image pixels ([`rival_match`]).
const GUIDED_SAME_PEAK_PX: f64 = 1.0;

/// The integer search of each of [`guided_match`]'s starts spans this many pixels either side
/// (the descriptor matches' refinement: 2): fewer starts along the line, each a little dearer.
/// Its starts are `2 GUIDED_SEARCH_PX - 1` apart ([`guided_starts`]).
const GUIDED_SEARCH_PX: i32 = 5;

/// A stretch of line that needs more starts than this is not searched ([`guided_starts`]):
/// more than 2000 pixels of disparity, beyond any rig this project renders (the wrist
/// camera's 0.2 m above a table 0.3 m away spans about 40 starts); a calibration that puts
/// the projected stretch that far apart would otherwise cost without bound.
const MAX_GUIDED_STARTS: usize = 256;

/// Matches a left point by its patch alone, without a right keypoint: for a left keypoint that
/// no descriptor match holds (the right detector did not fire at its partner, or the ratio
/// test found two alike). The refinement (`config.refine`, but with an integer search of
/// `GUIDED_SEARCH_PX` either side) is started from each of `starts`, right-image points along
/// the left point's epipolar line ([`guided_starts`]: consecutive ones `2 GUIDED_SEARCH_PX - 1`
/// pixels apart, so that every disparity between the first and the last lies inside some
/// start's search rather than at its edge, up to the small difference between raw and
/// rectified pixels). The match is kept only when every start that refines finds the same
/// disparity (within `GUIDED_SAME_PEAK_PX`): a patch that refines at two disparities (a stripe,
/// a repeated pattern) is ambiguous. The kept match is refined once more from where it
/// converged with `config.refine` itself, cross-checked as every match of the pipeline is
/// ([`refine_checked`]), so it passes the same tests as a descriptor match, and kept where its
/// disparity's standard deviation is at most `max_disparity_sigma_px` (a start that refines at
/// a wrong disparity where the true one fails for want of texture is no rival: the patch must
/// be textured enough to refine well). `None` where no disparity, or more than one, refines.
pub fn guided_match(
    rect: &Rectification,
    left: &GrayImage,
    right: &GrayImage,
    left_px: &Point2<f64>,
    starts: &[Point2<f64>],
    config: &StereoFeatureConfig,
    max_disparity_sigma_px: f64,
) -> Option<Refined> {
    let mut peak: Option<Refined> = None;
    for r in scan_along(rect, left, right, left_px, starts, config) {
        match &peak {
            None => peak = Some(r),
            Some(p) if (p.disparity_px - r.disparity_px).abs() <= GUIDED_SAME_PEAK_PX => {
                if r.zncc > p.zncc {
                    peak = Some(r);
                }
            }
            Some(_) => return None,
        }
    }
    let p = peak?;
    refine_checked(
        rect,
        left,
        right,
        left_px,
        &p.right_px,
        &config.refine,
        config.cross_check_half_window_px,
        config.max_cross_check_px,
    )
    .ok()
    .filter(|r| r.disparity_sigma_px <= max_disparity_sigma_px)
}

/// The refinements of `left_px`'s patch from each of `starts` that converge ([`guided_match`]'s
/// scan: `config.refine` with an integer search of `GUIDED_SEARCH_PX` either side), lazily.
fn scan_along<'a>(
    rect: &'a Rectification,
    left: &'a GrayImage,
    right: &'a GrayImage,
    left_px: &'a Point2<f64>,
    starts: &'a [Point2<f64>],
    config: &StereoFeatureConfig,
) -> impl Iterator<Item = Refined> + 'a {
    let scan = RefineConfig {
        search_px: GUIDED_SEARCH_PX,
        ..config.refine
    };
    starts
        .iter()
        .filter_map(move |start| refine_match(rect, left, right, left_px, start, &scan).ok())
}

/// A right-image point other than `right_px` at which `left_px`'s patch also refines, scanned
/// from `starts` as [`guided_match`] scans them (farther than `GUIDED_SAME_PEAK_PX` from
/// `right_px`); `None` when the patch refines there alone, or nowhere. A match whose patch
/// refines at two places along its line (a stripe, a spiral, a repeated print) may be either:
/// its descriptor's choice between them is not evidence enough.
pub fn rival_match(
    rect: &Rectification,
    left: &GrayImage,
    right: &GrayImage,
    left_px: &Point2<f64>,
    right_px: &Point2<f64>,
    starts: &[Point2<f64>],
    config: &StereoFeatureConfig,
) -> Option<Point2<f64>> {
    scan_along(rect, left, right, left_px, starts, config)
        .map(|r| r.right_px)
        .find(|p| (p - right_px).norm() > GUIDED_SAME_PEAK_PX)
}

/// The starts of [`guided_match`] for `left_px`: the right-image projections of the points on
/// its ray whose heights above the plane `normal . p = offset_m` (left frame, unit normal
/// pointing up, to the camera) lie in `heights_m` (`[low, high]`, metres), and whose distances
/// along the ray lie in `range_m`; uniform in inverse distance (in disparity), consecutive ones
/// at most `2 GUIDED_SEARCH_PX - 1` pixels apart in the right image. Empty where the ray does
/// not descend to the plane, the stretch is empty, or it needs more than `MAX_GUIDED_STARTS`
/// starts.
pub fn guided_starts(
    rig: &StereoRig,
    left_px: &Point2<f64>,
    normal_in_left: &Vector3<f64>,
    offset_m: f64,
    heights_m: [f64; 2],
    range_m: [f64; 2],
) -> Vec<Point2<f64>> {
    let spacing_px = f64::from(2 * GUIDED_SEARCH_PX - 1);
    let Some(ray) = rig.left.pixel_ray(left_px) else {
        return Vec::new();
    };
    let down = normal_in_left.dot(&ray);
    if !(down < -1e-6) {
        return Vec::new();
    }
    // Height above the plane at distance l along the ray: l down - offset.
    let at = |h: f64| (h + offset_m) / down;
    let far = at(heights_m[0]).min(range_m[1]);
    let near = at(heights_m[1]).max(range_m[0]);
    if !(far > near && near > 0.0) {
        return Vec::new();
    }
    let project = |l: f64| {
        rig.right
            .project(&(rig.right_from_left * Point3::from(ray.into_inner() * l)))
    };
    let (Some(a), Some(b)) = (project(far), project(near)) else {
        return Vec::new();
    };
    let steps = ((b - a).norm() / spacing_px).ceil().max(1.0);
    if !(steps < MAX_GUIDED_STARTS as f64) {
        return Vec::new();
    }
    let n = steps as usize;
    (0..=n)
        .filter_map(|i| {
            let w = i as f64 / n as f64;
            project(1.0 / ((1.0 - w) / far + w / near))
        })
        .collect()
}

/// A refined descriptor match as a [`StereoMatch`].
fn stereo_match(
    rig: &StereoRig,
    f: &nalgebra::Matrix3<f64>,
    (left, right): (&[Keypoint], &[Keypoint]),
    m: &DescriptorMatch,
    refined: &Refined,
    half_window_px: usize,
) -> StereoMatch {
    let (lp, rp) = keypoint_pair(left, right, m);
    let epi = |a: &Point2<f64>, b: &Point2<f64>| match (
        rig.left.undistort_pixel(a),
        rig.right.undistort_pixel(b),
    ) {
        (Some(ua), Some(ub)) => sampson_distance_px(f, &ua, &ub),
        _ => f64::NAN,
    };
    StereoMatch {
        left: m.left,
        right: m.right,
        left_px: [lp.x, lp.y],
        right_px: [refined.right_px.x, refined.right_px.y],
        right_keypoint_px: [rp.x, rp.y],
        distance: m.distance,
        ratio: m.ratio,
        epipolar_px: m.epipolar_px.unwrap_or_else(|| epi(&lp, &rp)),
        refined_epipolar_px: epi(&lp, &refined.right_px),
        disparity_px: refined.disparity_px,
        disparity_sigma_px: refined.disparity_sigma_px,
        zncc: refined.zncc,
        refinement_shift_px: refined.shift_px,
        half_window_px,
    }
}

/// Refines the descriptor matches `which` (indices into `features.descriptor_matches`, of
/// [`StereoFeatures::texture_refused`]) again with a patch of half-size `half_window_px`, larger
/// than `config.refine`'s, cross-checked with a second patch as much larger than it as
/// `config`'s cross-check patch is than `config.refine`'s. Dark and low-contrast surfaces give
/// small patches in which the image noise rivals the texture; a larger patch holds more of it,
/// but is less local (more of it straddles depth edges) and less precise, so its matches are
/// returned apart, for a caller to use where the small patch's matches do not suffice.
/// `left` and `right` are the images `features` came from, `rect` their rig's rectification.
/// The matches it refines, in the order of `which`.
pub fn refine_wide(
    left: &GrayImage,
    right: &GrayImage,
    rect: &Rectification,
    features: &StereoFeatures,
    which: &[usize],
    config: &StereoFeatureConfig,
    half_window_px: usize,
) -> Vec<StereoMatch> {
    let refine = RefineConfig {
        half_window_px,
        ..config.refine
    };
    refine_again(left, right, rect, features, which, config, &refine)
}

/// Refines the descriptor matches `which` (indices into `features.descriptor_matches`) again
/// with `refine`'s settings instead of `config.refine`'s: a larger patch ([`refine_wide`]) or a
/// wider search (the matches of [`StereoFeatures::search_refused`]). The cross-check patch is
/// as much larger than `refine`'s as `config`'s is than `config.refine`'s. The matches it
/// refines, in the order of `which`.
pub fn refine_again(
    left: &GrayImage,
    right: &GrayImage,
    rect: &Rectification,
    features: &StereoFeatures,
    which: &[usize],
    config: &StereoFeatureConfig,
    refine: &RefineConfig,
) -> Vec<StereoMatch> {
    let rig = &rect.rig;
    let f = rig.fundamental();
    let small = config.refine.half_window_px;
    let half_window_px = refine.half_window_px;
    let cross = config
        .cross_check_half_window_px
        .map(|h| half_window_px + h.saturating_sub(small));
    let keypoints = (
        features.keypoints_left.as_slice(),
        features.keypoints_right.as_slice(),
    );
    which
        .par_iter()
        .filter_map(|&k| {
            let m = features.descriptor_matches.get(k)?;
            let (lp, rp) = keypoint_pair(keypoints.0, keypoints.1, m);
            let refined = refine_checked(
                rect,
                left,
                right,
                &lp,
                &rp,
                refine,
                cross,
                config.max_cross_check_px,
            )
            .ok()?;
            Some(stereo_match(
                rig,
                &f,
                keypoints,
                m,
                &refined,
                half_window_px,
            ))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::test_rigs::imperfect_converging_rig;

    /// A table 0.6 m below the left camera, seen straight down its optical axis: the starts run
    /// from the table's disparity to that of 0.2 m above it, consecutive ones at most
    /// `2 GUIDED_SEARCH_PX - 1` pixels apart; a ray that does not descend to the plane gets none.
    #[test]
    fn guided_starts_span_the_stretch_from_the_table_up() {
        let rig = imperfect_converging_rig(0.0);
        let up = Vector3::new(0.0, 0.0, -1.0);
        // n . p = offset on the table: z = 0.6 m, so offset = -0.6.
        let p = Point2::new(rig.left.cx_px, rig.left.cy_px);
        let starts = guided_starts(&rig, &p, &up, -0.6, [0.0, 0.2], [0.1, 2.0]);
        assert!(starts.len() >= 2, "{starts:?}");
        let at = |z: f64| {
            let ray = rig.left.pixel_ray(&p).unwrap().into_inner();
            rig.right
                .project(&(rig.right_from_left * Point3::from(ray * (z / ray.z))))
                .unwrap()
        };
        assert!((starts[0] - at(0.6)).norm() < 1e-6, "{:?}", starts[0]);
        assert!((starts[starts.len() - 1] - at(0.4)).norm() < 1e-6);
        let spacing = f64::from(2 * GUIDED_SEARCH_PX - 1);
        for w in starts.windows(2) {
            assert!((w[1] - w[0]).norm() <= spacing + 1e-9, "{w:?}");
        }
        // The same plane with its normal pointing away from the camera (the camera below it):
        // the ray does not descend to it.
        assert!(guided_starts(&rig, &p, &(-up), 0.6, [0.0, 0.2], [0.1, 2.0]).is_empty());
    }
}
