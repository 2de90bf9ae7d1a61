//! Stereo feature matching against ground truth: precision and count of correct matches, before
//! and after sub-pixel refinement, on rendered scenes (true correspondences from the renderer's
//! depth) and on a rectified pair with a ground-truth disparity map (Middlebury Aloe).
//!
//! A match is correct when its right point lies within 1 px of the true correspondence of its
//! left point. Left points without a trustworthy truth are left out of the counts: no depth,
//! a depth discontinuity in the 3x3 neighbourhood (more than 1 %), or (rendered) the point is
//! occluded in the right view.

use nalgebra::{Point2, Point3};
use serde::Serialize;

use crate::geometry::rectify::Rectification;
use crate::geometry::{Distortion, ImageSize, PinholeCamera, RigError, StereoRig};
use crate::perception::features::pipeline::{
    guided_match, guided_starts, refine_again, rival_match, stereo_features, StereoFeatureConfig,
    StereoFeatures, StereoMatch,
};
use crate::perception::features::refine::RefineConfig;
use crate::perception::image::{DisparityMap, GrayImage};
use crate::sim::render::RenderedScene;

/// Counts of one evaluation (summed over scenes).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct MatchCounts {
    pub keypoints_left: usize,
    pub keypoints_right: usize,
    pub descriptor_matches: usize,
    /// Descriptor matches whose left point has a ground truth.
    pub with_truth: usize,
    /// Of those, the right keypoint within 1 px of the truth.
    pub correct_raw: usize,
    /// Refined matches whose left point has a ground truth.
    pub refined_with_truth: usize,
    /// Of those, the refined right point within 1 px of the truth.
    pub correct_refined: usize,
    pub refined_errors_px: Vec<f64>,
    pub raw_errors_px: Vec<f64>,
    /// The wide patch's matches ([`evaluate_rendered_wide`]) whose left point has a ground
    /// truth, and of those the refined right point within 1 px of it.
    pub wide_with_truth: usize,
    pub correct_wide: usize,
    pub wide_errors_px: Vec<f64>,
    pub match_ms: f64,
    pub detect_ms: f64,
    pub refine_ms: f64,
}

/// Summary figures of [`MatchCounts`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MatchSummary {
    pub keypoints_left: usize,
    pub keypoints_right: usize,
    pub descriptor_matches: usize,
    pub precision_raw: f64,
    pub correct_raw: usize,
    pub refined_matches: usize,
    pub precision_refined: f64,
    pub correct_refined: usize,
    pub median_error_raw_px: f64,
    pub median_error_refined_px: f64,
    pub p90_error_refined_px: f64,
    pub wide_matches: usize,
    pub precision_wide: f64,
    pub median_error_wide_px: f64,
    pub detect_ms: f64,
    pub match_ms: f64,
    pub refine_ms: f64,
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

impl MatchCounts {
    pub fn add(&mut self, other: &MatchCounts) {
        self.keypoints_left += other.keypoints_left;
        self.keypoints_right += other.keypoints_right;
        self.descriptor_matches += other.descriptor_matches;
        self.with_truth += other.with_truth;
        self.correct_raw += other.correct_raw;
        self.refined_with_truth += other.refined_with_truth;
        self.correct_refined += other.correct_refined;
        self.refined_errors_px.extend(&other.refined_errors_px);
        self.raw_errors_px.extend(&other.raw_errors_px);
        self.wide_with_truth += other.wide_with_truth;
        self.correct_wide += other.correct_wide;
        self.wide_errors_px.extend(&other.wide_errors_px);
        self.match_ms += other.match_ms;
        self.detect_ms += other.detect_ms;
        self.refine_ms += other.refine_ms;
    }

    /// Counts a second pass's match (`wide_*`) that is `error_px` from its truth: correct within
    /// 1 px.
    fn add_second(&mut self, error_px: f64) {
        self.wide_with_truth += 1;
        self.wide_errors_px.push(error_px);
        if error_px < 1.0 {
            self.correct_wide += 1;
        }
    }

    pub fn summary(&self) -> MatchSummary {
        let mut refined = self.refined_errors_px.clone();
        refined.sort_by(f64::total_cmp);
        let mut raw = self.raw_errors_px.clone();
        raw.sort_by(f64::total_cmp);
        let mut wide = self.wide_errors_px.clone();
        wide.sort_by(f64::total_cmp);
        let ratio = |a: usize, b: usize| {
            if b == 0 {
                f64::NAN
            } else {
                a as f64 / b as f64
            }
        };
        MatchSummary {
            keypoints_left: self.keypoints_left,
            keypoints_right: self.keypoints_right,
            descriptor_matches: self.descriptor_matches,
            precision_raw: ratio(self.correct_raw, self.with_truth),
            correct_raw: self.correct_raw,
            refined_matches: self.refined_with_truth,
            precision_refined: ratio(self.correct_refined, self.refined_with_truth),
            correct_refined: self.correct_refined,
            median_error_raw_px: quantile(&raw, 0.5),
            median_error_refined_px: quantile(&refined, 0.5),
            p90_error_refined_px: quantile(&refined, 0.9),
            wide_matches: self.wide_with_truth,
            precision_wide: ratio(self.correct_wide, self.wide_with_truth),
            median_error_wide_px: quantile(&wide, 0.5),
            detect_ms: self.detect_ms,
            match_ms: self.match_ms,
            refine_ms: self.refine_ms,
        }
    }
}

/// Counts a pipeline result against a truth function (left pixel -> true right pixel).
pub fn count(
    result: &StereoFeatures,
    truth: impl Fn(&Point2<f64>) -> Option<Point2<f64>>,
) -> MatchCounts {
    let mut c = MatchCounts {
        keypoints_left: result.keypoints_left.len(),
        keypoints_right: result.keypoints_right.len(),
        descriptor_matches: result.descriptor_matches.len(),
        match_ms: result.match_ms,
        detect_ms: result.detect_ms,
        refine_ms: result.refine_ms,
        ..Default::default()
    };
    for m in &result.descriptor_matches {
        let l = &result.keypoints_left[m.left];
        let r = &result.keypoints_right[m.right];
        if let Some(t) = truth(&Point2::new(l.x_px, l.y_px)) {
            c.with_truth += 1;
            let e = (Point2::new(r.x_px, r.y_px) - t).norm();
            c.raw_errors_px.push(e);
            if e < 1.0 {
                c.correct_raw += 1;
            }
        }
    }
    for e in result.matches.iter().filter_map(|m| match_error(m, &truth)) {
        c.refined_with_truth += 1;
        c.refined_errors_px.push(e);
        if e < 1.0 {
            c.correct_refined += 1;
        }
    }
    c
}

/// A refined match's distance from the true right pixel of its left point, pixels (`None`: no
/// truth there).
fn match_error(
    m: &StereoMatch,
    truth: &impl Fn(&Point2<f64>) -> Option<Point2<f64>>,
) -> Option<f64> {
    let t = truth(&Point2::new(m.left_px[0], m.left_px[1]))?;
    Some((Point2::new(m.right_px[0], m.right_px[1]) - t).norm())
}

/// The true right pixel of a left pixel in a rendered scene (see the module doc).
pub fn rendered_truth(scene: &RenderedScene, left_px: &Point2<f64>) -> Option<Point2<f64>> {
    let (x, y) = (left_px.x.round() as i64, left_px.y.round() as i64);
    let (w, h) = (scene.left.width_px() as i64, scene.left.height_px() as i64);
    if x < 1 || y < 1 || x >= w - 1 || y >= h - 1 {
        return None;
    }
    let (mut lo, mut hi) = (f32::MAX, 0f32);
    for dy in -1..=1 {
        for dx in -1..=1 {
            let d = scene.left.depth_at((x + dx) as u32, (y + dy) as u32)?;
            lo = lo.min(d);
            hi = hi.max(d);
        }
    }
    if hi > 1.01 * lo {
        return None;
    }
    // The depth at the sub-pixel position, from the plane through the pixel and its neighbours.
    let z0 = scene.left.depth_at(x as u32, y as u32)? as f64;
    let zx = (scene.left.depth_at((x + 1) as u32, y as u32)?
        - scene.left.depth_at((x - 1) as u32, y as u32)?) as f64
        / 2.0;
    let zy = (scene.left.depth_at(x as u32, (y + 1) as u32)?
        - scene.left.depth_at(x as u32, (y - 1) as u32)?) as f64
        / 2.0;
    let z = z0 + zx * (left_px.x - x as f64) + zy * (left_px.y - y as f64);
    let xn = scene.rig.left.normalized_from_pixel(left_px)?;
    let p_in_left = Point3::new(xn.x * z, xn.y * z, z);
    let p_in_right = scene.rig.right_from_left * p_in_left;
    let ur = scene.rig.right.project(&p_in_right)?;
    let dr = scene
        .right
        .depth_at(ur.x.round().max(0.0) as u32, ur.y.round().max(0.0) as u32)? as f64;
    ((dr - p_in_right.z).abs() <= 0.01 * p_in_right.z).then_some(ur)
}

/// Runs the pipeline on a rendered scene and counts against its truth.
pub fn evaluate_rendered(
    scene: &RenderedScene,
    config: &StereoFeatureConfig,
) -> Result<MatchCounts, crate::geometry::rectify::RectifyError> {
    let left = GrayImage::from_dynamic(&image::DynamicImage::ImageRgb8(scene.left.image.clone()));
    let right = GrayImage::from_dynamic(&image::DynamicImage::ImageRgb8(scene.right.image.clone()));
    let result = stereo_features(&left, &right, &scene.rig, &[], &[], config)?;
    Ok(count(&result, |p| rendered_truth(scene, p)))
}

/// As [`evaluate_rendered`], and the matches refused for want of texture refined again with a
/// patch of half-size `wide_half_window_px`
/// ([`refine_wide`](crate::perception::features::pipeline::refine_wide)), counted apart
/// (`wide_*`).
pub fn evaluate_rendered_wide(
    scene: &RenderedScene,
    config: &StereoFeatureConfig,
    wide_half_window_px: usize,
) -> Result<MatchCounts, crate::geometry::rectify::RectifyError> {
    let refine = RefineConfig {
        half_window_px: wide_half_window_px,
        ..config.refine
    };
    evaluate_rendered_again(scene, config, Refused::Texture, &refine)
}

/// The pipeline's first pass over a rendered scene's whole images, which the second passes
/// below ([`evaluate_rendered_again`], [`evaluate_rendered_guided`]) start from: the grey
/// images, the result and the rig's rectification.
fn first_pass(
    scene: &RenderedScene,
    config: &StereoFeatureConfig,
) -> Result<
    (GrayImage, GrayImage, StereoFeatures, Rectification),
    crate::geometry::rectify::RectifyError,
> {
    let left = GrayImage::from_dynamic(&image::DynamicImage::ImageRgb8(scene.left.image.clone()));
    let right = GrayImage::from_dynamic(&image::DynamicImage::ImageRgb8(scene.right.image.clone()));
    let result = stereo_features(&left, &right, &scene.rig, &[], &[], config)?;
    let rect = Rectification::new(&scene.rig)?;
    Ok((left, right, result, rect))
}

/// Which of the refinement's refusals [`evaluate_rendered_again`] refines again.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refused {
    /// For want of texture ([`StereoFeatures::texture_refused`]).
    Texture,
    /// The correlation peak at the search's edge ([`StereoFeatures::search_refused`]).
    Search,
}

/// As [`evaluate_rendered`], and the matches `refused` refined again with `refine`'s settings
/// ([`refine_again`]), counted apart (`wide_*`).
pub fn evaluate_rendered_again(
    scene: &RenderedScene,
    config: &StereoFeatureConfig,
    refused: Refused,
    refine: &RefineConfig,
) -> Result<MatchCounts, crate::geometry::rectify::RectifyError> {
    let (left, right, result, rect) = first_pass(scene, config)?;
    let truth = |p: &Point2<f64>| rendered_truth(scene, p);
    let mut c = count(&result, truth);
    let which = match refused {
        Refused::Texture => &result.texture_refused,
        Refused::Search => &result.search_refused,
    };
    let wide = refine_again(&left, &right, &rect, &result, which, config, refine);
    for e in wide.iter().filter_map(|m| match_error(m, &truth)) {
        c.add_second(e);
    }
    Ok(c)
}

/// As [`evaluate_rendered`], and the left keypoints inside the objects' truth boxes that no
/// match holds matched by their patch alone ([`guided_match`]) along the stretch of their
/// epipolar line from the truth table plane up to `max_height_m` above it, as the
/// localisation's guided attempt does (`LocateConfig::guided_max_height_m`); counted apart
/// (`wide_*`).
pub fn evaluate_rendered_guided(
    scene: &RenderedScene,
    config: &StereoFeatureConfig,
    max_height_m: f64,
    min_object_height_m: f64,
    max_disparity_sigma_px: f64,
) -> Result<MatchCounts, crate::geometry::rectify::RectifyError> {
    let (left, right, result, rect) = first_pass(scene, config)?;
    let truth = |p: &Point2<f64>| rendered_truth(scene, p);
    let mut c = count(&result, truth);
    let matched: std::collections::HashSet<usize> = result.matches.iter().map(|m| m.left).collect();
    for (k, kp) in result.keypoints_left.iter().enumerate() {
        let lp = Point2::new(kp.x_px, kp.y_px);
        if matched.contains(&k) || !in_an_object_box(scene, &lp) {
            continue;
        }
        let starts = truth_plane_starts(scene, &lp, config, max_height_m, min_object_height_m);
        let Some(r) = guided_match(
            &rect,
            &left,
            &right,
            &lp,
            &starts,
            config,
            max_disparity_sigma_px,
        ) else {
            continue;
        };
        let Some(t) = truth(&lp) else {
            continue;
        };
        c.add_second((r.right_px - t).norm());
    }
    Ok(c)
}

/// Whether a left pixel lies in some object's truth box.
fn in_an_object_box(scene: &RenderedScene, p: &Point2<f64>) -> bool {
    scene.truth.objects.iter().any(|o| {
        o.box_left_px
            .is_some_and(|b| p.x >= b[0] && p.x <= b[2] && p.y >= b[1] && p.y <= b[3])
    })
}

/// The localisation's guided starts for a left pixel ([`guided_starts`]) on the truth table
/// plane: from three times `min_object_height_m` below it to `max_height_m` above it.
fn truth_plane_starts(
    scene: &RenderedScene,
    left_px: &Point2<f64>,
    config: &StereoFeatureConfig,
    max_height_m: f64,
    min_object_height_m: f64,
) -> Vec<Point2<f64>> {
    let plane = &scene.truth.table_plane_in_left;
    guided_starts(
        &scene.rig,
        left_px,
        &nalgebra::Vector3::from(plane.normal),
        plane.offset_m,
        [-3.0 * min_object_height_m, max_height_m],
        [config.min_depth_m, config.max_depth_m],
    )
}

/// The refined matches in the objects' boxes of [`evaluate_rendered_rivals`], by whether their
/// patch also refines elsewhere on their line ([`rival_match`]) and whether they are wrong
/// (the refined right point more than 1 px from the truth).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct RivalCounts {
    pub with_rival: usize,
    pub with_rival_wrong: usize,
    pub without_rival: usize,
    pub without_rival_wrong: usize,
}

impl RivalCounts {
    pub fn add(&mut self, other: &RivalCounts) {
        self.with_rival += other.with_rival;
        self.with_rival_wrong += other.with_rival_wrong;
        self.without_rival += other.without_rival;
        self.without_rival_wrong += other.without_rival_wrong;
    }
}

/// The localisation's ambiguity attempt (`ambiguity_attempt`) leaves out the matches whose
/// patch also refines elsewhere on the stretch of their epipolar line between the support
/// plane and `max_height_m` above it. Here: the refined matches whose left point lies in an
/// object's truth box and has a ground truth, the truth table plane, counted by rival and by
/// truth.
pub fn evaluate_rendered_rivals(
    scene: &RenderedScene,
    config: &StereoFeatureConfig,
    max_height_m: f64,
    min_object_height_m: f64,
) -> Result<RivalCounts, crate::geometry::rectify::RectifyError> {
    let (left, right, result, rect) = first_pass(scene, config)?;
    let mut c = RivalCounts::default();
    for m in &result.matches {
        let lp = Point2::from(m.left_px);
        if !in_an_object_box(scene, &lp) {
            continue;
        }
        let Some(t) = rendered_truth(scene, &lp) else {
            continue;
        };
        let rp = Point2::from(m.right_px);
        let wrong = usize::from((rp - t).norm() > 1.0);
        let starts = truth_plane_starts(scene, &lp, config, max_height_m, min_object_height_m);
        if rival_match(&rect, &left, &right, &lp, &rp, &starts, config).is_some() {
            c.with_rival += 1;
            c.with_rival_wrong += wrong;
        } else {
            c.without_rival += 1;
            c.without_rival_wrong += wrong;
        }
    }
    Ok(c)
}

/// An ideal rectified rig for a pair known only by its disparity (Middlebury 2006 gives no
/// calibration): identical distortion-free cameras, right at `+x`. Only the row alignment
/// matters to the matcher; `f b` sets the depth-to-disparity scale.
pub fn ideal_rectified_rig(
    size: ImageSize,
    focal_px: f64,
    baseline_m: f64,
) -> Result<StereoRig, RigError> {
    let cx = (size.width_px as f64 - 1.0) / 2.0;
    let cy = (size.height_px as f64 - 1.0) / 2.0;
    let cam = PinholeCamera::new(focal_px, focal_px, cx, cy, Distortion::NONE, size)
        .map_err(|_| RigError::NoBaseline { baseline_m })?;
    StereoRig::new(
        cam,
        cam,
        nalgebra::Isometry3::translation(-baseline_m, 0.0, 0.0),
    )
}

/// The true right pixel of a left pixel on a rectified pair with a ground-truth disparity map:
/// `x_right = x_left - d(x_left)`, bilinear in `d` between the four neighbours when they agree
/// within 1 px.
pub fn disparity_truth(disparity: &DisparityMap, left_px: &Point2<f64>) -> Option<Point2<f64>> {
    let (x0, y0) = (left_px.x.floor(), left_px.y.floor());
    if x0 < 0.0 || y0 < 0.0 {
        return None;
    }
    let (xi, yi) = (x0 as usize, y0 as usize);
    let d00 = disparity.get(xi, yi)? as f64;
    let d10 = disparity.get(xi + 1, yi)? as f64;
    let d01 = disparity.get(xi, yi + 1)? as f64;
    let d11 = disparity.get(xi + 1, yi + 1)? as f64;
    let lo = d00.min(d10).min(d01).min(d11);
    let hi = d00.max(d10).max(d01).max(d11);
    if hi - lo > 1.0 {
        return None;
    }
    let (fx, fy) = (left_px.x - x0, left_px.y - y0);
    let d = d00 * (1.0 - fx) * (1.0 - fy)
        + d10 * fx * (1.0 - fy)
        + d01 * (1.0 - fx) * fy
        + d11 * fx * fy;
    Some(Point2::new(left_px.x - d, left_px.y))
}
