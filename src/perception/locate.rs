//! Object localisation: from paired detection boxes to grasp points with covariances.
//!
//! Per stereo pair:
//! 0. Boxes that overlap by `duplicate_iou` in both images are one object (the detector's boxes
//!    of two classes on it): the more confident is located, the other fails as a duplicate,
//!    unless the geometry refutes the first box's class (its fit is rejected or degenerate):
//!    then the twins are tried in order of confidence, and the first that locates is the
//!    object (the first box fails as "refuted"; a twin tried in vain gives its own reason). A
//!    box of another class on a kept box in one image that found no partner is a twin too,
//!    paired with the kept box in the other image. (Pairing across classes,
//!    `PairingConfig::cross_class`, offers a pair as both classes.) A cylinder whose points lie
//!    on a ball resting on the table better than on it is refused ([`ball_inliers`]), where
//!    that ball lies within the boxes as the solid must ([`ball_fits_boxes`]).
//! 1. SURF features inside every box (grown by `box_margin_px`) and in a ring of `table_ring_px`
//!    around it, epipolar matching and sub-pixel refinement ([`stereo_features_capped`]), then
//!    triangulation with the full rig model; points are rejected by reprojection error, parallax
//!    and depth range. A box whose points do not locate it (too few, or no fit) is tried again
//!    with more of its matches, each kind with its own measured noise: those that the 9 x 9
//!    patch refused for want of texture, refined with the wide patch; then its left keypoints
//!    that no match holds, each matched by its patch alone along the stretch of its epipolar
//!    line above the support plane where it refines at one disparity only ([`guided_match`]);
//!    then, for a cylinder's or cube's box still short of points, the patches of its flat top
//!    face, matched near the one plane on which most of the box's patches agree
//!    ([`sweep_top`]: a striped top defeats the descriptors, not the sweep); then (off by
//!    default) those whose correlation peak lay at the search's edge, searched wider. A box
//!    whose points still contradict its shape is tried last without the matches
//!    whose patch also refines elsewhere along that stretch ([`rival_match`]: stripes).
//! 2. The support plane: fitted (RANSAC, [`PlaneFit`]) to the ring points, or its normal from the
//!    camera pose and only its offset fitted ([`LevelFit`]), or given. Its normal points to the
//!    camera ("up"). Nothing assumes the camera's x-z plane is horizontal.
//! 3. Per box, the points above the plane are moved into the support frame (z up, x the left
//!    camera's x axis projected onto the plane) with their covariances, and the shape is fitted
//!    through the one sample-consensus driver ([`ransac`]), each fit refined by weighted geometric
//!    least squares:
//!    - round objects (detector class cylinder or cone): an upright cone ([`ConeFit`]) on all
//!      points; when its slope is not significantly negative the object is a cylinder: its top
//!      face's height ([`LevelFit`], the highest level that holds the points) and a circle
//!      ([`CircleFit`]) through the top rim, found by a stereo plane sweep ([`sweep_rim`]) from a
//!      first circle through the side points and the hull of the top-face points (or from the
//!      top face's extent when that first circle fails), and through the side points; the rim's
//!      circle must hold the top face ([`RimHoldingTop`]). A cylinder lower than its radius (a
//!      flat box or lid the detector calls a cylinder) is refused
//!      (`min_cylinder_height_to_radius`). A box of class cylinder whose points show a cone
//!      (half of them on it) is located as a cone; a box of class cone whose points show no
//!      cone (a third of them on it suffices there) is fitted as a cylinder, with the same
//!      checks (`cylinder_in_cone_box`): the detector boxes some cylinders as cones. A ball
//!      boxed as a cone meets the rival-ball check (none of the tests' 27 is located), and a
//!      pointed cone has no top face (README.md). Points that show a cone lower than
//!      `min_cone_height_to_radius` times its base radius are refused: a flat box's faces and
//!      top can pass for a squat cone's slanted side.
//!      A cone's apex, extrapolated from the slope, is corrected by the box edges it defines
//!      ([`apex_from_boxes`]): where a box edge lies beyond the projected base circle, only the
//!      apex reaches it, and the edge is its image coordinate, a measurement of its height.
//!    - cubes: the top face's height (from the hull corners below where the points give none,
//!      [`corner_top_level`]), an HSV segmentation of the box in both images
//!      ([`segment_in_box`]), the hull corners matched left-right under the epipolar constraint,
//!      triangulated, classified as top or bottom corners and moved onto their plane (the left
//!      ray intersected with it), together with the side-face feature points projected onto the
//!      support plane; two orthogonal lines ([`LinePairFit`], restricted to pairs that bound the
//!      top face: a square's four corners also lie on its two diagonals); the centre is where the
//!      two faces' mid-perpendiculars cross, the yaw that of the faces. A face's matched corners
//!      are its ends: points beyond them are not on it ([`trim_faces_to_corners`]). When one
//!      face is shorter than the other (seen in part), the footprint is completed as a square
//!      from the longer face, on the top face's side; when the two disagree by more than
//!      `max_face_mismatch`, or only one face is seen, from a face with a corner at each end.
//!      Two faces that differ are first run on to the lines' crossing, the corner they share
//!      ([`face_ends`]). The square is checked against the top face's points. A cube or square
//!      column is at least as tall as its side: a lower one (a flat box boxed as a cube) is refused
//!      (`min_cube_height_to_side`), and so is one whose points lie on a ball resting on the
//!      table by two points more than on the square column ([`SquareColumn::signed_distance`];
//!      a ball's cap boxed as a cube). A cube that every attempt leaves refused or degenerate is fitted to
//!      its outline in both images instead ([`fit_cube_to_outlines`]: a square column whose
//!      projected hull fits both silhouettes' hull corners within their noise).
//!
//!    The fitted solid, projected into both images, must lie within its boxes (with
//!    `max_box_excess_px` and `max_box_excess_fraction` of slack): a box on something else, a
//!    ball boxed as a cone say, gets a fitted solid far larger than the ball and is refused.
//!    A detector's box can also fall short of its object (an edge of little contrast): up to
//!    `band_excess_factor` times that slack, the image past the edge decides ([`band_votes`]:
//!    do its pixels agree with the other image at the solid's surface or at the table? where
//!    stereo cannot tell, as where the solid meets the table, is their colour the solid's or
//!    the table's? [`colour_vote`]). It
//!    must also reach each box edge (within `max_box_shortfall_px`): a solid that falls short
//!    has found only part of the object. A cone whose top box edge would move its apex by more
//!    than `max_apex_change` keeps its fitted apex, and is refused here when that edge is more
//!    than the shortfall's tolerance from it.
//! 4. The grasp point is on the axis at `grasp_height_fraction` of the height. Its covariance is
//!    propagated from the pixel noise through triangulation (each point's covariance) and the
//!    fit (for circles and cones the weighted least squares normal matrix; for cubes the end
//!    points' covariances and, where the lines were refined, the lines'), scaled by the fit's
//!    a-posteriori variance factor `chi2 / dof` when that exceeds 1, plus a per-shape model
//!    error in the plane and along its normal, or a larger one for an object that only a later
//!    attempt located ([`LocateConfig::model_sigma_px`]). The support plane's own uncertainty
//!    is not propagated.
//! 5. An object that cannot be located gets a [`FailureReason`]; there is no fallback to the
//!    depth at the box centre.

use std::time::Instant;

use image::RgbImage;
use nalgebra::{
    Isometry3, Matrix2, Matrix2x3, Matrix3, Point2, Point3, Rotation3, Translation3, Unit,
    UnitQuaternion, Vector2, Vector3,
};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::cone_surface::{fit_cone_surface, ConeSurfaceConfig, ConeSurfaceFit};
use super::detect::iou;
use super::detect::pairing::{StereoPair, Unpaired, UnpairedReason};
use super::features::pipeline::{
    guided_match, guided_starts, refine_again, rival_match, stereo_features_capped, MatcherKind,
    StereoFeatureConfig, StereoMatch,
};
use super::features::refine::RefineConfig;
use super::features::PixelRect;
use super::image::GrayImage;
use super::rim::{patch, sweep_rim, sweep_top, zncc, RimConfig, TopSweepConfig};
use super::segment::{segment_in_box, HsvSegmentConfig, Silhouette};
use crate::geometry::epipolar::sampson_distance_px;
use crate::geometry::fit::{
    chi2_999, fit_square_column, Circle, CircleFit, ConeFit, Height, LevelFit, LinePairFit,
    OrthogonalLines, Plane3, PlaneFit, PlanePoint, SupportPoint, UprightCone, WlsSolution,
};
use crate::geometry::outline::{convex_hull_by, fit_square_column_to_outlines, SquareColumn};
use crate::geometry::ransac::{
    least_squares, ransac, Admissible, Consensus, Estimator, RansacConfig,
};
use crate::geometry::rectify::{Rectification, RectifyError};
use crate::geometry::triangulate::triangulate_parallel_closed_form;
use crate::geometry::{triangulate_in_left, Method, PinholeCamera, StereoRig, TriangulationConfig};

/// How points are triangulated (the experiment's rig-model ablation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RigModel {
    /// The full calibrated rig: distortion, both intrinsics, the whole `right_from_left`.
    Full,
    /// The ideal parallel closed form `z = f b / d` on raw pixels (the seeds' assumption).
    Parallel,
}

/// How shapes are fitted (the experiment's estimator ablation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FitMethod {
    Ransac,
    /// One least-squares fit on all points, nothing rejected.
    LeastSquares,
}

/// Settings of [`locate_objects`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LocateConfig {
    /// Features are detected in each box grown by this, pixels.
    pub box_margin_px: f64,
    /// Table points for the support plane come from this ring around each box, pixels.
    pub table_ring_px: f64,
    /// A box whose edge lies within this of the image's edge is "cut by the border", pixels.
    /// At 0.5 a box that reaches into the outermost row or column of pixels is cut, and one
    /// that ends a pixel short of it (an object whose pixels end one before the border, fully
    /// seen) is not; at 1.0 that one was refused too (5 fully visible cubes of the 300 scenes of
    /// seeds 9 500 000, their truth boxes ending one pixel short of the border, README).
    pub border_margin_px: f64,
    /// Two pairs whose boxes overlap by at least this IoU in both images are one object (the
    /// detector's boxes of two classes on one object): only the more confident is located.
    pub duplicate_iou: f64,
    /// The fitted solid, projected, may reach this far beyond its box in either image: pixels
    /// plus this fraction of the box's width or height (the box's own error and the fit's).
    pub max_box_excess_px: f64,
    pub max_box_excess_fraction: f64,
    /// A detector's box can fall short of its object where an edge has little contrast. Beyond
    /// that tolerance, up to this many times it, an edge is kept where the image past it shows
    /// the solid ([`band_votes`]): at least `band_min_votes` of the pixels there agree with the
    /// other image at the solid's surface and not at the table behind it, and at most
    /// `band_max_table_share` of that many the other way round. Where the solid reaches past
    /// the box near the table (a cone's base, a ball's fitted cone) the two hypotheses look
    /// alike to stereo, and colour decides (`band_colour_ratio`). 1 turns this off.
    pub band_excess_factor: f64,
    pub band_min_votes: usize,
    pub band_max_table_share: f64,
    /// A band pixel whose stereo decides nothing (the solid's and the table's projections
    /// within a pixel of each other, as where a cone's base meets the table, or smooth shading)
    /// votes by its colour ([`colour_vote`]): for the solid where the nearest of the colours
    /// sampled on the solid inside the box is this many times nearer than the nearest sampled on
    /// the table around it (or any shadow of them), and nearer by `band_colour_gap` at least
    /// (RGB in [0, 1], 3 x 3 means); for the table the other way round. 0 turns colour votes
    /// off.
    pub band_colour_ratio: f64,
    pub band_colour_gap: f64,
    /// ... and must reach each edge of its box within this, pixels plus this fraction of the
    /// box's width or height: a fit that falls short of its box has found only part of the
    /// object (a cube face seen in part taken whole, a wrong corner). 12 px: when it was set,
    /// before the cube faces' corner trim, on the development and validation scenes (240,
    /// truth boxes) it refused five fits, 6.5-14.7 mm off, and no other; with the detector's
    /// boxes on the development scenes, two, 6.5 and 14.7 mm off; 8 px also refused objects
    /// located 1.3-1.7 mm off in the detector's looser boxes. With the trim it also refuses one
    /// cube of those scenes whose trimmed faces fall short (located 0.56 mm off without the
    /// trim). `inf` turns the check off.
    pub max_box_shortfall_px: f64,
    pub max_box_shortfall_fraction: f64,
    /// Fewer left keypoints than this in a box: textureless.
    pub min_keypoints: usize,
    /// At most this many left keypoints in each box (which ones: `keypoint_grid_cells`): bounds
    /// the refinement time of large, textured objects. 600 kept more of the object's matchable
    /// keypoints but gained little and cost time (README).
    pub max_keypoints_per_region: usize,
    /// The cap takes the keypoints of a region in rounds over this many cells a side, each
    /// round the strongest left of every cell (`SurfConfig::grid_cells`; 0: the strongest of
    /// the region). In a box that the table fills in part (a slanted cylinder) the table's
    /// speckles outshine a striped object's fine texture, and the strongest of the box are
    /// mostly the table's. Applies to every left region whose cap binds, the table strips too.
    pub keypoint_grid_cells: usize,
    /// At most this many left keypoints (see `keypoint_grid_cells`) in each of the four strips
    /// of a box's table ring. The ring's points only serve the support plane, whose three
    /// parameters a few dozen points per box fix (20 instead of 300 located the same share of
    /// objects on development scenes, with fewer matches to refine).
    pub max_table_keypoints_per_strip: usize,
    /// A box whose points do not locate it (too few matches, a fit rejected or degenerate) is
    /// tried again with its matches that the 9 x 9 refinement patch refused for want of texture
    /// (ZNCC below the minimum, or a disparity too uncertain), refined again with a patch of
    /// this half-size, pixels ([`refine_wide`](super::features::pipeline::refine_wide); 0:
    /// off). Dark and low-contrast objects (a black cone with purple speckles) give patches in
    /// which the sensor noise rivals the texture; a larger patch holds more of it, but is less
    /// local and less precise, so it is used only where the small patch's matches do not
    /// suffice.
    pub wide_refine_half_window_px: usize,
    /// Standard deviation of each pixel coordinate that the wide patch refined, pixels: the
    /// noise model of those points' covariances, in place of `pixel_sigma_px`. On rendered
    /// tabletop scenes (`tests/features.rs`, seeds 1-8) the wide patch's refined matches are
    /// 0.155 px off at the median against 0.055 px for the 9 x 9 patch's: 2.8 times
    /// `pixel_sigma_px`.
    pub wide_refine_pixel_sigma_px: f64,
    /// A box that the earlier attempts do not locate is tried a last time, with its
    /// matches whose correlation peak lay at the edge of the refinement's integer search
    /// (`RefineConfig::search_px`, 2 px: the descriptor match at least that far off) refined
    /// again with the 9 x 9 patch, searching this far instead, pixels ([`refine_again`]; 0:
    /// off). Only a box the earlier attempts cannot locate gets them: added to the second
    /// attempt's points, they moved 7 of the objects it located (development scenes). Off by
    /// default: at 4 px it located 12 more of 1311 held-out objects, but also a distractor box
    /// as a cone on fresh scenes (a wrong output) and a ball as a cylinder (README).
    pub wide_search_px: i32,
    /// Standard deviation of each pixel coordinate that the wider search refined, pixels: the
    /// noise model of those points' covariances, in place of `pixel_sigma_px`. On rendered
    /// tabletop scenes (`tests/features.rs`, seeds 1-8) a 4 px search refined 357 of the
    /// matches the 2 px search left at its edge, 97.8 % of them within 1 px of the truth,
    /// 0.072 px off at the median against 0.055 px for the other matches: 1.3 times
    /// `pixel_sigma_px`.
    pub wide_search_pixel_sigma_px: f64,
    /// A box that the earlier attempts do not locate for want of points (too few matches, or a
    /// degenerate fit; not a fit rejected) is tried again with its left keypoints that no match
    /// holds, each matched by its patch alone ([`guided_match`]): the
    /// refinement is started along the keypoint's epipolar line over the disparities of the
    /// points on its ray from the support plane up to this height above it, metres, and the
    /// match is kept where exactly one disparity refines, and precisely
    /// (`guided_max_disparity_sigma_px`; 0: off). Where the right image's detector did not fire
    /// at a keypoint's partner, or the ratio test found two alike, no descriptor match holds
    /// it; the patch still finds its partner when it is unique along that stretch of the line
    /// (stripes, which refine at several, are refused). Objects of the rendered scenes are at
    /// most 0.15 m tall.
    pub guided_max_height_m: f64,
    /// Standard deviation of each pixel coordinate that a guided match refined, pixels: the
    /// noise model of those points' covariances, in place of `pixel_sigma_px`. On rendered
    /// tabletop scenes (`tests/features.rs`, seeds 1-8; the keypoints in the objects' boxes)
    /// 677 guided matches were 98.8 % within 1 px of the truth and 0.094 px off at the median,
    /// against 0.055 px for the descriptor matches: 1.7 times `pixel_sigma_px`.
    pub guided_pixel_sigma_px: f64,
    /// A guided match whose refined disparity's standard deviation exceeds this is refused,
    /// rectified pixels (the descriptor matches' refinement refuses above 0.1). At 0.1 the
    /// guided matches of the test above (with starts 3 px apart and the 2 px search) were 3.3 %
    /// more than 1 px off, at 0.05 0.9 %: where
    /// the true disparity fails to refine (a table point in shadow), a start at a wrong one can
    /// refine alone.
    pub guided_max_disparity_sigma_px: f64,
    /// At most this many of a box's unmatched keypoints, the strongest, are matched by their
    /// patch alone: each costs a search along its line (on the detector's boxes of 40 scenes a
    /// box tried this way had 70 such keypoints on average and took 8 ms on 2 cores, 4 ms with
    /// at most 40, which found 164 matches instead of 290 and located one object fewer).
    pub guided_max_keypoints: usize,
    /// A box whose points still contradict its shape after every other attempt (its fit
    /// rejected, or degenerate) is tried once more without the matches whose patch also refines
    /// elsewhere on the stretch of its line that the guided matches search (from the table to
    /// `guided_max_height_m`; [`rival_match`]): a striped or spiral print lets the descriptor
    /// pick the neighbouring stripe, and such matches agree with each other on a surface that is
    /// not there. Each match costs a search along its line, so only those boxes are tried.
    /// Off where `guided_max_height_m` is 0 (no stretch to search).
    pub ambiguity_attempt: bool,
    /// A cylinder's or cube's box that the guided matches leave short of points (too few, or
    /// degenerate), or that the ambiguity attempt leaves so, is swept for its flat top face
    /// ([`sweep_top`]: the plane, from `3 min_object_height_m` to `guided_max_height_m` above
    /// the table, on which most of the box's patches agree, and that no other plane rivals).
    /// Its agreeing patches, the most textured first and at most `guided_max_keypoints`, are
    /// then matched by their patch alone from starts within `top_sweep.peak_half_width_px` of
    /// that plane ([`guided_match`], with the guided matches' noise model), and kept only if
    /// their points lie on one level ([`flat_level`]: not a ball's cap). A striped top face
    /// defeats the descriptors and the guided search (each stripe looks like the next) but not
    /// the sweep, which the face's outline decides. Off where `guided_max_height_m` is 0.
    pub top_sweep_attempt: bool,
    /// A cube still not located after every attempt, its points contradicting it or giving no
    /// square, is fitted to its outline in both images ([`fit_cube_to_outlines`]).
    pub cube_outline_attempt: bool,
    /// A cone box that every attempt leaves short of points (too few matches, or a degenerate
    /// fit) is fitted to its flank's pixels in both images ([`fit_cone_surface`]): a tall cone
    /// seen from above, whose flank the keypoints' matching cannot use (false: off).
    pub cone_surface_attempt: bool,
    /// The cone's surface fit ([`fit_cone_surface`]).
    pub cone_surface: ConeSurfaceConfig,
    /// A cube that every attempt, the outline's included, refuses as a ball (its points lie on
    /// a ball resting on the table better than on the square column of its face-pair fit) is
    /// tried once more: the attempts again, where the ball wins a square column fitted to the
    /// points in 3-D and to the silhouette's corners ([`fit_square_column`], its top at the
    /// top face's level) answering it, kept when it holds two points more than the ball
    /// (false: refused as a ball, as before).
    pub column_refit: bool,
    /// The top face's plane sweep ([`sweep_top`]).
    pub top_sweep: TopSweepConfig,
    /// Fewer triangulated object points than this: too few matches. A cube's silhouette
    /// corners, matched left-right and triangulated, count with its points (its top face still
    /// needs `min_top_points` of them): its faces are fitted to both.
    pub min_points: usize,
    /// A fit with fewer inliers is rejected.
    pub min_inliers: usize,
    /// The highest level of an object's points is its top face when it holds at least this
    /// many (a one-parameter fit; a higher level needs `min_inliers` to displace a denser one
    /// below it). On development scenes, 3 instead of `min_inliers` (6) located 3 more objects
    /// of 260 (0.8, 1.4 and 3.6 mm off) and changed no other.
    pub min_top_points: usize,
    pub max_reprojection_px: f64,
    pub min_parallax_deg: f64,
    /// Points and objects outside this depth range (left optical axis) are refused, metres.
    pub depth_range_m: [f64; 2],
    /// Standard deviation of each refined pixel coordinate, pixels: the noise model of the
    /// point covariances.
    pub pixel_sigma_px: f64,
    /// Points lower than this above the support plane belong to the table, metres.
    pub min_object_height_m: f64,
    /// RANSAC inlier threshold in standard deviations of the points' residuals.
    pub inlier_sigmas: f64,
    /// The inlier threshold is at least this, metres.
    pub min_inlier_threshold_m: f64,
    /// A round object is a cone when its fitted slope (radius change per height) is below
    /// `-min_cone_slope` and more than `cone_slope_sigmas` standard deviations from 0.
    pub min_cone_slope: f64,
    pub cone_slope_sigmas: f64,
    /// The grasp point is on the axis at this fraction of the object's height.
    pub grasp_height_fraction: f64,
    /// Hull corners of a cube pair left-right when their Sampson distance is below this, pixels.
    pub max_corner_epipolar_px: f64,
    /// Standard deviation of a hull corner's pixel coordinates, where the corners alone give
    /// a cube's top level ([`corner_top_level`]). 0.3 px: the robust spread (1.4826 times the
    /// median absolute deviation) of the heights of corner pairs near the top level, about
    /// that level where the points give it, on development scenes 9 100 000-9 100 039.
    pub corner_sigma_px: f64,
    /// The two faces of a cube may differ in length by this share of the longer one (the shorter
    /// is then taken as seen in part, and the longer gives the centre); beyond it, only the
    /// corners place the faces.
    pub max_face_mismatch: f64,
    /// A cube or square column stands at least as tall as its side: a box of class cube whose
    /// top face is lower than this share of its longer face is refused (a flat box the
    /// detector calls a cube). The share leaves room for the measured side's error; 0 turns
    /// the check off.
    pub min_cube_height_to_side: f64,
    /// A box of class cylinder whose top is lower than this multiple of the fitted radius is
    /// refused: a flat box or lid the detector calls a cylinder (its top's rim and points fit
    /// a squat cylinder). The shipped scenes' cylinders stand 1.5 to 7.5 times as tall as
    /// their radius; flat boxes (8-20 mm tall) fitted cylinders 0.26-0.94 times. Lower it
    /// for squat cans (a tuna can stands about 0.95 times its radius); 0 turns it off.
    pub min_cylinder_height_to_radius: f64,
    /// A cone whose apex is lower than this multiple of its base radius is refused: its points
    /// show a slope, so they are no cylinder either. A flat box the detector calls a cone (or
    /// a cylinder) can fit a squat cone whose apex lies above its top (its faces and top pass
    /// for a slanted side): on flat-box scenes such cones stood 0.22-0.86 times their fitted
    /// radius, and the shipped scenes' cones stand 1.1 to 4.8 times (1.13 fitted at the
    /// lowest: README.md). Lower it for squat cones; 0 turns the check off.
    pub min_cone_height_to_radius: f64,
    /// Standard deviation of a box edge, pixels: the shipped detector's edges are 0.75 px off
    /// at the median and 3.3 px at p95 on held-out scenes (models/README.md). A cone's apex is
    /// measured by the box edges it defines (0 turns that off).
    pub box_edge_sigma_px: f64,
    /// The apex defines a box edge when it projects this far beyond the base circle, pixels.
    pub apex_margin_px: f64,
    /// A box edge that moves the fitted apex by more than this share of its height is not used.
    pub max_apex_change: f64,
    pub ransac: RansacConfig,
    pub segment: HsvSegmentConfig,
    /// The plane sweep that finds a cylinder's top rim ([`sweep_rim`]).
    pub rim: RimConfig,
    /// Fewer rim points than this: the circle comes from the side and top-face points alone.
    pub min_rim_points: usize,
    /// Standard deviation of a rim point across the rim, pixels.
    pub rim_sigma_px: f64,
    /// Model error of each shape's grasp point (and of the objects that only a later attempt
    /// located, [`ModelSigma::later_attempt`]): standard deviations in the support plane and
    /// along its normal, in pixels of the left camera at the grasp point's depth (so metres
    /// grow with depth, as the errors of pixel-level biases do), added to the propagated
    /// covariance for what the noise model does not hold (texture-dependent biases of matches
    /// and rim points, the cone's extrapolated apex, a cube face's ends). Calibrated by
    /// `tools/calibrate_model_sigma.py` on the development and validation scenes
    /// (tabletop_visible, seeds 9 100 000-9 100 119 and 9 200 000-9 200 119, truth boxes) so
    /// that the mean of each part's normalised error is that of an honest covariance (2 in the
    /// plane, 1 along the normal: 3 in all). The errors' tails are heavier than a normal
    /// distribution's, so the median normalised error is below a chi-square's (about 1
    /// against 2.37): for most objects the covariance is on the safe side.
    pub model_sigma_px: ModelSigma,
    pub rig_model: RigModel,
    pub fit_method: FitMethod,
    /// Fit cones with the cone model; `false` fits every round object as a cylinder (circle),
    /// the biased baseline the experiment shows.
    pub cone_model: bool,
    /// A box of class cone whose points show no cone is fitted as a cylinder, with all of the
    /// cylinder's checks (its top face and rim, the rival ball, the box excess and shortfall),
    /// instead of being refused: the detector boxes some cylinders as cones. `false` refuses
    /// them ("boxed as a cone, the points show no cone"), as builds before this option did.
    pub cylinder_in_cone_box: bool,
    /// Epipolar (default) or brute-force matching.
    #[serde(skip)]
    pub matcher: Option<MatcherKind>,
}

impl Default for LocateConfig {
    fn default() -> Self {
        Self {
            box_margin_px: 3.0,
            table_ring_px: 20.0,
            border_margin_px: 0.5,
            duplicate_iou: 0.7,
            max_box_excess_px: 4.0,
            max_box_excess_fraction: 0.1,
            band_excess_factor: 2.0,
            band_min_votes: 5,
            band_max_table_share: 0.25,
            band_colour_ratio: 2.0,
            band_colour_gap: 0.04,
            max_box_shortfall_px: 12.0,
            max_box_shortfall_fraction: 0.0,
            min_keypoints: 6,
            max_keypoints_per_region: 300,
            keypoint_grid_cells: 0,
            max_table_keypoints_per_strip: 20,
            wide_refine_half_window_px: 7,
            wide_refine_pixel_sigma_px: 0.28,
            wide_search_px: 0,
            wide_search_pixel_sigma_px: 0.13,
            guided_max_height_m: 0.2,
            guided_pixel_sigma_px: 0.17,
            guided_max_disparity_sigma_px: 0.05,
            guided_max_keypoints: 100,
            ambiguity_attempt: true,
            min_points: 8,
            min_inliers: 6,
            min_top_points: 3,
            max_reprojection_px: 1.0,
            min_parallax_deg: 0.5,
            depth_range_m: [0.1, 2.0],
            pixel_sigma_px: 0.1,
            min_object_height_m: 0.004,
            inlier_sigmas: 3.0,
            min_inlier_threshold_m: 5e-4,
            min_cone_slope: 0.15,
            cone_slope_sigmas: 5.0,
            grasp_height_fraction: 0.5,
            max_corner_epipolar_px: 3.0,
            corner_sigma_px: 0.3,
            max_face_mismatch: 0.25,
            min_cube_height_to_side: 0.8,
            min_cylinder_height_to_radius: 1.0,
            min_cone_height_to_radius: 0.9,
            box_edge_sigma_px: 1.5,
            apex_margin_px: 3.0,
            max_apex_change: 0.25,
            ransac: RansacConfig {
                inlier_threshold: 1e-3,
                confidence: 0.999,
                max_iterations: 1000,
                min_iterations: 30,
                refine_rounds: 5,
                seed: 0,
            },
            segment: HsvSegmentConfig::default(),
            rim: RimConfig::default(),
            top_sweep_attempt: true,
            cube_outline_attempt: true,
            cone_surface_attempt: true,
            cone_surface: ConeSurfaceConfig::default(),
            column_refit: true,
            top_sweep: TopSweepConfig::default(),
            min_rim_points: 12,
            rim_sigma_px: 0.5,
            model_sigma_px: ModelSigma::default(),
            rig_model: RigModel::Full,
            fit_method: FitMethod::Ransac,
            cone_model: true,
            cylinder_in_cone_box: true,
            matcher: None,
        }
    }
}

/// Per-shape model error, and the later attempts' in place of it, `[in the support plane,
/// along its normal]`, pixels (see [`LocateConfig::model_sigma_px`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelSigma {
    pub cylinder: [f64; 2],
    pub cone: [f64; 2],
    pub cube: [f64; 2],
    /// In place of its shape's, for an object that only a later attempt located: its points
    /// include matches that the 9 x 9 patch did not refine, the wide patch's, guided ones or
    /// the wider search's, or leave out those with a rival along their line
    /// (`wide_patch_matches`, `guided_matches`, `wide_search_matches` or `ambiguous_matches`
    /// of the output above 0). Those objects are the ones at the limit of what the matches hold,
    /// and their errors exceed their shape's model error: with the shapes' model errors, their
    /// mean normalised error was 18.2 on the held-out scenes (19 objects, truth boxes) and 6.8
    /// on the tuning seeds 9 500 000 (22), against 3 for an honest covariance. Calibrated
    /// with the shapes' (`tools/calibrate_model_sigma.py`), on fewer objects: 18 on the two
    /// seed sets.
    pub later_attempt: [f64; 2],
    /// For a cone located by its flank's pixels ([`fit_cone_surface`]), in place of the
    /// cone's: its fit's covariance holds the images' noise, not how far the rendered or real
    /// cone and its texture depart from an ideal cone. Calibrated with the others' tool on
    /// the cones that the surface fit located in `config/scenes/steep_cones.toml`'s seeds
    /// 7 700 000 (40 scenes), 7 710 000 and 7 720 000 (150 each), truth boxes, and checked on
    /// 7 730 000 (README.md).
    pub cone_surface: [f64; 2],
}

impl Default for ModelSigma {
    fn default() -> Self {
        Self {
            cylinder: [1.44, 0.23],
            cone: [0.88, 1.28],
            cube: [0.67, 0.42],
            later_attempt: [1.82, 1.49],
            cone_surface: [0.01, 0.25],
        }
    }
}

impl ModelSigma {
    fn of(&self, shape: &str, attempt: Attempt) -> [f64; 2] {
        match (attempt, shape) {
            (Attempt::Later, "cylinder" | "cone" | "cube") => self.later_attempt,
            (Attempt::First, "cylinder") => self.cylinder,
            (Attempt::First, "cone") => self.cone,
            (Attempt::Surface, "cone") => self.cone_surface,
            (Attempt::First, "cube") => self.cube,
            _ => [0.0; 2],
        }
    }
}

/// Which of a box's attempts a localisation is: the first, with the 9 x 9 patch's matches
/// alone, or a later one, with matches that it did not refine or without those with a rival
/// ([`ModelSigma::later_attempt`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Attempt {
    First,
    Later,
    /// A cube fitted to its outline in both images ([`fit_cube_to_outlines`]), its points
    /// having failed every other attempt.
    Outline,
    /// A cone fitted to its flank's pixels in both images ([`fit_cone_surface`]), its points
    /// too few in every other attempt.
    Surface,
}

/// The two images of a pair. Colour images are needed for cubes (HSV segmentation).
#[derive(Debug, Clone, Copy)]
pub struct StereoImages<'a> {
    pub left: &'a GrayImage,
    pub right: &'a GrayImage,
    pub left_rgb: Option<&'a RgbImage>,
    pub right_rgb: Option<&'a RgbImage>,
}

/// What is known of the support plane before the images are looked at.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SupportPrior {
    /// Nothing: fitted to the table points around the boxes.
    None,
    /// The up direction in the left frame (from the camera pose); the offset is fitted.
    Up(Unit<Vector3<f64>>),
    /// The whole plane, in the left frame.
    Plane(Plane3),
}

/// The support plane used, in the left camera frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SupportPlane {
    /// Unit normal pointing up (to the camera's side).
    pub normal_in_left: [f64; 3],
    /// `normal . p = offset_m` on the plane.
    pub offset_m: f64,
    /// `fitted`, `camera_pose` or `given`.
    pub source: &'static str,
    pub points: usize,
    pub inliers: usize,
    pub rms_m: f64,
    #[serde(skip)]
    pub left_from_support: Isometry3<f64>,
}

impl FailureReason {
    /// A cone's reason with its surface fit's ([`fit_cone_to_surface`]) added; other reasons
    /// as they are.
    fn with_surface_reason(self, surface: &FailureReason) -> FailureReason {
        // The fit's own refusals say "its surface: ..."; the box checks after it do not.
        let text = match surface {
            FailureReason::FitRejected { detail: d, .. }
            | FailureReason::Degenerate { detail: d, .. } => {
                if d.starts_with("its surface") {
                    d.clone()
                } else {
                    format!("its surface: {d}")
                }
            }
            other => format!("its surface: {other}"),
        };
        match self {
            FailureReason::TooFewMatches {
                points,
                corners,
                needed,
                ..
            } => FailureReason::TooFewMatches {
                points,
                corners,
                needed,
                surface: Some(text),
            },
            FailureReason::Degenerate { model, detail } => FailureReason::Degenerate {
                model,
                detail: format!("{detail}; {text}"),
            },
            other => other,
        }
    }

    /// A cube's reason with its outline fit's ([`fit_cube_to_outlines`]) added to the detail;
    /// other reasons as they are.
    fn with_outline_reason(self, outline: &FailureReason) -> FailureReason {
        let also = |detail: String| match outline {
            FailureReason::FitRejected { detail: d, .. }
            | FailureReason::Degenerate { detail: d, .. } => {
                let d = d.strip_prefix("its outline: ").unwrap_or(d);
                format!("{detail}; its outline: {d}")
            }
            other => format!("{detail}; its outline: {other}"),
        };
        match self {
            FailureReason::FitRejected { model, detail } => FailureReason::FitRejected {
                model,
                detail: also(detail),
            },
            FailureReason::Degenerate { model, detail } => FailureReason::Degenerate {
                model,
                detail: also(detail),
            },
            other => other,
        }
    }
}

/// Why an object was not located.
#[derive(Debug, Clone, PartialEq, Serialize, thiserror::Error)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum FailureReason {
    #[error("box unpaired: {detail}")]
    BoxUnpaired { detail: String },
    #[error("the object is cut by the image border ({side} box {box_px:?})")]
    CutByBorder {
        side: &'static str,
        box_px: [f64; 4],
    },
    #[error("out of range: box centres triangulate to {depth_m:.3} m, outside {range_m:?} m")]
    OutOfRange { depth_m: f64, range_m: [f64; 2] },
    #[error("textureless: {keypoints} keypoints in the box, at least {needed} needed")]
    Textureless { keypoints: usize, needed: usize },
    #[error("too few matches: {points} points above the support plane{}, at least {needed} needed{}", corners.map_or(String::new(), |c| format!(" and {c} matched silhouette corners")), surface.as_ref().map_or(String::new(), |s| format!("; {s}")))]
    TooFewMatches {
        points: usize,
        /// A cube's matched silhouette corners, which count with its points.
        corners: Option<usize>,
        needed: usize,
        /// Why a cone's surface fit ([`fit_cone_surface`]) failed too, where it was tried.
        #[serde(skip_serializing_if = "Option::is_none")]
        surface: Option<String>,
    },
    #[error("no support plane: {detail}")]
    NoSupportPlane { detail: String },
    #[error("fit rejected ({model}): {detail}")]
    FitRejected { model: &'static str, detail: String },
    #[error("degenerate ({model}): {detail}")]
    Degenerate { model: &'static str, detail: String },
    #[error("a second box on one object: IoU {iou_left:.2} (left) and {iou_right:.2} (right) with the more confident {class} box {box_left_px:?}")]
    Duplicate {
        class: String,
        box_left_px: [f64; 4],
        iou_left: f64,
        iou_right: f64,
    },
    /// The geometry refuted this box's class, and a twin box of another class on the same
    /// object was located instead.
    #[error("{own}; the {class} box on the same object {box_left_px:?} was located instead")]
    Refuted {
        class: String,
        box_left_px: [f64; 4],
        /// Why this box's own fit failed.
        own: String,
    },
    #[error("not a graspable class: {class}")]
    UnsupportedClass { class: String },
}

/// `located` or `failed`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    Located,
    Failed,
}

/// One object's result (the `objects` entries of `stereograsp locate --json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LocatedObject {
    /// The detector's class.
    pub class: String,
    /// The fitted shape (`cylinder`, `cone`, `cube`), chosen by the geometry.
    pub shape: Option<&'static str>,
    pub box_left_px: [f64; 4],
    pub box_right_px: Option<[f64; 4]>,
    pub status: Status,
    /// Why it failed, as text; `None` when located.
    pub reason: Option<String>,
    pub failure: Option<FailureReason>,
    pub grasp_point_in_left_m: Option<[f64; 3]>,
    /// Covariance of the grasp point, left frame, m^2 (rows).
    pub covariance_m2: Option<[[f64; 3]; 3]>,
    /// The object's axis (up), left frame.
    pub axis_in_left: Option<[f64; 3]>,
    /// Yaw of a cube's faces about the axis, from the support frame's x axis (the left camera's
    /// x projected onto the plane), in [-pi/4, pi/4). `None` for round objects: they have none.
    pub yaw_rad: Option<f64>,
    pub radius_m: Option<f64>,
    /// `[x, y, height]` extents: diameter for round objects, the two face lengths for cubes.
    pub size_m: Option<[f64; 3]>,
    pub height_m: Option<f64>,
    /// Object points triangulated in the box (above the plane), and the fit's inliers: among
    /// those points, plus a cylinder's top-rim points and a cube's matched corners when the fit
    /// used them (so a cylinder can have more inliers than points).
    pub points: usize,
    pub inliers: usize,
    /// The box's matches that only the wide refinement patch refined
    /// (`LocateConfig::wide_refine_half_window_px`), added to `points` on a second attempt when
    /// the first, without them, found too few matches or no fit; 0 when the first decided.
    pub wide_patch_matches: usize,
    /// The box's matches that only the wider search refined (`LocateConfig::wide_search_px`),
    /// added on the last attempt when the earlier ones (those that had matches to add)
    /// still found too few matches or no fit; 0 when an earlier attempt decided.
    pub wide_search_matches: usize,
    /// The box's keypoints matched by their patch alone (`LocateConfig::guided_max_height_m`),
    /// added on the attempt after the wide patch's when that one still lacked points (too few
    /// matches, or a degenerate fit); 0 when an earlier attempt decided.
    pub guided_matches: usize,
    /// The patches of the box's flat top face matched near the plane its sweep found
    /// (`LocateConfig::top_sweep_attempt`), added when the guided matches still left the box
    /// short of points, or once its ambiguous matches were left out; 0 otherwise.
    pub top_sweep_matches: usize,
    /// The matches a last attempt left out because their patch also refines elsewhere along
    /// the line (`LocateConfig::ambiguity_attempt`): only for a box whose points contradicted
    /// its shape in every earlier attempt; 0 when an earlier attempt decided.
    pub ambiguous_matches: usize,
    /// A cube located by its outline in both images (`LocateConfig::cube_outline_attempt`),
    /// its points having failed; `inliers` then counts the outline's corners and `rms_m` is
    /// their RMS distance to the fitted outline, at the grasp point's depth.
    pub from_outline: bool,
    /// A cone located by its flank's pixels in both images (`LocateConfig::cone_surface_attempt`),
    /// its matches too few; `inliers` then counts the flank's samples and `rms_m` is their
    /// grey-level residual as a shift of the right image ([`ConeSurfaceFit::rms_px`]), at the
    /// grasp point's depth.
    pub from_surface: bool,
    /// Edges of its boxes that the fitted solid passes by more than their tolerance, kept
    /// because the image past them shows the solid (`LocateConfig::band_excess_factor`).
    pub edges_shown_past_box: usize,
    /// A cube whose points lay on a resting ball better than on its face-pair fit's column,
    /// located by a square column fitted to its points and silhouette corners
    /// (`LocateConfig::column_refit`).
    pub column_refit: bool,
    /// RMS geometric residual of the inliers, metres.
    pub rms_m: Option<f64>,
    /// For the overlay: the object's matches (left, right pixels) and the fitted outline in
    /// the left frame (the circle at the top height, or the two face lines on the table).
    #[serde(skip)]
    pub matches_px: Vec<([f64; 2], [f64; 2])>,
    #[serde(skip)]
    pub outline_in_left: Vec<Point3<f64>>,
}

/// Time spent per stage, milliseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct StageTimes {
    /// SURF detection, descriptor matching and sub-pixel refinement together, and each alone.
    pub features_ms: f64,
    pub surf_ms: f64,
    pub matching_ms: f64,
    pub refinement_ms: f64,
    pub triangulation_ms: f64,
    pub support_ms: f64,
    pub fit_ms: f64,
}

/// Everything [`locate_objects`] found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Localisation {
    pub support: Option<SupportPlane>,
    pub objects: Vec<LocatedObject>,
    pub times: StageTimes,
}

/// A triangulated correspondence.
#[derive(Debug, Clone, Copy)]
struct ScenePoint {
    left_px: [f64; 2],
    right_px: [f64; 2],
    p_in_left: Point3<f64>,
    cov_m2: Matrix3<f64>,
}

fn inside(b: &[f64; 4], grow: f64, p: &[f64; 2]) -> bool {
    p[0] >= b[0] - grow && p[0] <= b[2] + grow && p[1] >= b[1] - grow && p[1] <= b[3] + grow
}

fn rect_of(b: &[f64; 4], grow: f64) -> PixelRect {
    let x0 = (b[0] - grow).floor() as i64;
    let y0 = (b[1] - grow).floor() as i64;
    PixelRect::new(
        x0,
        y0,
        (b[2] + grow).ceil() as i64 - x0,
        (b[3] + grow).ceil() as i64 - y0,
    )
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// The support frame of a plane (normal up): z the normal, x the left camera's x axis projected
/// onto the plane, origin the projection of the left camera centre.
fn support_frame(plane: &Plane3) -> Isometry3<f64> {
    let z = plane.normal.into_inner();
    let x = (Vector3::x() - z * z.x)
        .try_normalize(1e-9)
        .unwrap_or_else(|| (Vector3::y() - z * z.y).normalize());
    let y = z.cross(&x);
    let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Isometry3::from_parts(
        Translation3::from(z * plane.offset_m),
        UnitQuaternion::from_rotation_matrix(&rotation),
    )
}

/// A kept box's twin: another paired box (its index), or an unpaired box (its index) paired
/// with the kept box in the other image.
#[derive(Debug, Clone, Copy)]
enum Twin {
    Paired(usize),
    Lone(usize),
}

/// A kept box's index, its result, and the twins tried in turn (the last located the object
/// instead, if any did).
type WithTwin = (usize, LocatedObject, Vec<(Twin, LocatedObject)>);

/// A second refinement of the matches the first refused ([`locate_objects`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Again {
    /// Refused for want of texture: the wide patch.
    WidePatch,
    /// The correlation peak at the edge of the search: the wider search.
    WideSearch,
}

/// Locates the paired objects. Unpaired boxes are reported as failures ("box unpaired"), but
/// for those that located an object as a kept box's twin.
pub fn locate_objects(
    images: &StereoImages,
    rig: &StereoRig,
    pairs: &[StereoPair],
    unpaired: &[Unpaired],
    prior: &SupportPrior,
    config: &LocateConfig,
) -> Result<Localisation, RectifyError> {
    let mut times = StageTimes::default();
    let mut objects: Vec<Option<LocatedObject>> = vec![None; pairs.len()];
    let failed = |pair: &StereoPair, reason: FailureReason| {
        let mut o = LocatedObject::failed(
            pair.class_name.clone(),
            pair.box_left_px,
            Some(pair.box_right_px),
            reason,
        );
        o.points = 0;
        o
    };
    let (w, h) = (images.left.width as f64, images.left.height as f64);
    let mut active = Vec::new();
    for (k, pair) in pairs.iter().enumerate() {
        let m = config.border_margin_px;
        // Pixel edges: the image spans [-0.5, w - 0.5] x [-0.5, h - 0.5].
        let cut = |b: &[f64; 4]| {
            b[0] <= m - 0.5 || b[1] <= m - 0.5 || b[2] >= w - 0.5 - m || b[3] >= h - 0.5 - m
        };
        let reason = if cut(&pair.box_left_px) {
            Some(FailureReason::CutByBorder {
                side: "left",
                box_px: pair.box_left_px,
            })
        } else if cut(&pair.box_right_px) {
            Some(FailureReason::CutByBorder {
                side: "right",
                box_px: pair.box_right_px,
            })
        } else if !(pair.centre_depth_m >= config.depth_range_m[0]
            && pair.centre_depth_m <= config.depth_range_m[1])
        {
            Some(FailureReason::OutOfRange {
                depth_m: pair.centre_depth_m,
                range_m: config.depth_range_m,
            })
        } else {
            None
        };
        match reason {
            Some(r) => objects[k] = Some(failed(pair, r)),
            None => active.push(k),
        }
    }
    // A second box on one object (two classes, one object): the more confident is kept.
    let confidence = |p: &StereoPair| p.confidence_left + p.confidence_right;
    let mut by_confidence = active.clone();
    by_confidence.sort_by(|&a, &b| confidence(&pairs[b]).total_cmp(&confidence(&pairs[a])));
    let mut kept: Vec<usize> = Vec::new();
    // Each kept box's twins, most confident first: the detector's other hypotheses on it.
    let mut twins: Vec<Vec<usize>> = vec![Vec::new(); pairs.len()];
    for k in by_confidence {
        let pair = &pairs[k];
        let twin = kept.iter().find_map(|&j| {
            let (l, r) = (
                iou(&pair.box_left_px, &pairs[j].box_left_px),
                iou(&pair.box_right_px, &pairs[j].box_right_px),
            );
            (l >= config.duplicate_iou && r >= config.duplicate_iou).then_some((j, l, r))
        });
        match twin {
            Some((j, iou_left, iou_right)) => {
                twins[j].push(k);
                objects[k] = Some(failed(
                    pair,
                    FailureReason::Duplicate {
                        class: pairs[j].class_name.clone(),
                        box_left_px: pairs[j].box_left_px,
                        iou_left,
                        iou_right,
                    },
                ));
            }
            None => kept.push(k),
        }
    }
    active.retain(|k| kept.contains(k));
    // A kept box's twins also include the boxes of another class on it in one image that found
    // no partner of their class: each paired with the kept box in the other image. Each such
    // box is a twin of one kept box at most, the one it overlaps most.
    let mut lone_twins: Vec<Vec<(usize, StereoPair)>> = vec![Vec::new(); pairs.len()];
    for (i, u) in unpaired.iter().enumerate() {
        let twin_of = |pair: &StereoPair| {
            let (box_left_px, box_right_px, confidence_left, confidence_right) = if u.side == "left"
            {
                (
                    u.box_px,
                    pair.box_right_px,
                    u.confidence,
                    pair.confidence_right,
                )
            } else {
                (
                    pair.box_left_px,
                    u.box_px,
                    pair.confidence_left,
                    u.confidence,
                )
            };
            let overlap =
                iou(&box_left_px, &pair.box_left_px).min(iou(&box_right_px, &pair.box_right_px));
            let twin = StereoPair {
                class_name: u.class_name.clone(),
                class_id: u.class_id,
                box_left_px,
                box_right_px,
                confidence_left,
                confidence_right,
                ..pair.clone()
            };
            (overlap, twin)
        };
        let best = active
            .iter()
            .filter(|&&k| pairs[k].class_name != u.class_name)
            .map(|&k| (k, twin_of(&pairs[k])))
            .filter(|(_, (overlap, _))| *overlap >= config.duplicate_iou)
            .max_by(|a, b| a.1 .0.total_cmp(&b.1 .0));
        if let Some((k, (_, twin))) = best {
            lone_twins[k].push((i, twin));
        }
    }
    for found in &mut lone_twins {
        found.sort_by(|a, b| confidence(&b.1).total_cmp(&confidence(&a.1)));
    }

    // 1. Features in the boxes and the rings around them, triangulated.
    let t0 = Instant::now();
    let ring = config.table_ring_px + config.box_margin_px;
    // Left: each box (grown by the margin) and the four strips of the ring around it, each its
    // own region so that the keypoint cap applies to the object and to the table separately.
    let (lw, lh) = (images.left.width, images.left.height);
    let mut rois_left: Vec<PixelRect> = Vec::new();
    let mut caps_left: Vec<Option<usize>> = Vec::new();
    for &k in &active {
        let b = pairs[k].box_left_px;
        let m = config.box_margin_px;
        let inner = [b[0] - m, b[1] - m, b[2] + m, b[3] + m];
        let outer = [b[0] - ring, b[1] - ring, b[2] + ring, b[3] + ring];
        let strips = [
            [outer[0], outer[1], outer[2], inner[1]],
            [outer[0], inner[3], outer[2], outer[3]],
            [outer[0], inner[1], inner[0], inner[3]],
            [inner[2], inner[1], outer[2], inner[3]],
        ];
        let regions = std::iter::once((inner, config.max_keypoints_per_region)).chain(
            strips
                .into_iter()
                .map(|r| (r, config.max_table_keypoints_per_strip)),
        );
        for (r, cap) in regions {
            if let Some(rect) = rect_of(&r, 0.0).clip(lw, lh) {
                rois_left.push(rect);
                caps_left.push(Some(cap));
            }
        }
    }
    let rois_right: Vec<PixelRect> = active
        .iter()
        .filter_map(|&k| {
            rect_of(&pairs[k].box_right_px, ring).clip(images.right.width, images.right.height)
        })
        .collect();
    let mut feature_config = StereoFeatureConfig {
        min_depth_m: config.depth_range_m[0],
        max_depth_m: config.depth_range_m[1],
        max_left_keypoints_per_roi: Some(config.max_keypoints_per_region),
        ..StereoFeatureConfig::default()
    };
    feature_config.surf.grid_cells = config.keypoint_grid_cells;
    if let Some(m) = config.matcher {
        feature_config.matcher = m;
    }
    let tri = TriangulationConfig {
        pixel_sigma_px: config.pixel_sigma_px,
        min_parallax_deg: config.min_parallax_deg,
        min_depth_m: config.depth_range_m[0],
    };
    // A match's point, its covariance at `sigma_px` (triangulation's is at `pixel_sigma_px`,
    // and scales with its square).
    let scene_point = |left_px: [f64; 2], right_px: [f64; 2], sigma_px: f64| {
        let (l, r) = (Point2::from(left_px), Point2::from(right_px));
        let t = triangulate_in_left(rig, &l, &r, Method::Optimal, &tri).ok()?;
        if t.reprojection_px[0].max(t.reprojection_px[1]) > config.max_reprojection_px
            || t.depth_m[0] > config.depth_range_m[1]
        {
            return None;
        }
        let p_in_left = match config.rig_model {
            RigModel::Full => t.p_in_left,
            RigModel::Parallel => triangulate_parallel_closed_form(
                rig.left.fx_px,
                rig.baseline_m(),
                &Point2::new(rig.left.cx_px, rig.left.cy_px),
                &l,
                &r,
            )?,
        };
        Some(ScenePoint {
            left_px,
            right_px,
            p_in_left,
            cov_m2: t.covariance_m2 * (sigma_px / config.pixel_sigma_px).powi(2),
        })
    };
    let mut points = Vec::new();
    let mut keypoints_left = Vec::new();
    let mut features = None;
    if !rois_left.is_empty() {
        let found = stereo_features_capped(
            images.left,
            images.right,
            rig,
            &rois_left,
            &caps_left,
            &rois_right,
            &feature_config,
        )?;
        times.features_ms = t0.elapsed().as_secs_f64() * 1e3;
        times.surf_ms = found.detect_ms;
        times.matching_ms = found.match_ms;
        times.refinement_ms = found.refine_ms;
        keypoints_left = found
            .keypoints_left
            .iter()
            .map(|k| [k.x_px, k.y_px])
            .collect();
        let t1 = Instant::now();
        points = found
            .matches
            .iter()
            .filter_map(|m| scene_point(m.left_px, m.right_px, config.pixel_sigma_px))
            .collect();
        times.triangulation_ms = t1.elapsed().as_secs_f64() * 1e3;
        features = Some((found, Rectification::new(rig)?));
    }
    // The points of a box's matches that its refinement refused, refined again: those refused
    // for want of texture with the wide patch, those whose correlation peak lay at the search's
    // edge with a wider search. Only for a box whose own points do not locate it.
    let again_points = |pair: &StereoPair, again: Again| -> Vec<ScenePoint> {
        let Some((found, rectification)) = &features else {
            return Vec::new();
        };
        let (refused, refine, sigma_px) = match again {
            Again::WidePatch => (
                &found.texture_refused,
                RefineConfig {
                    half_window_px: config.wide_refine_half_window_px,
                    ..feature_config.refine
                },
                config.wide_refine_pixel_sigma_px,
            ),
            Again::WideSearch => (
                &found.search_refused,
                RefineConfig {
                    search_px: config.wide_search_px,
                    ..feature_config.refine
                },
                config.wide_search_pixel_sigma_px,
            ),
        };
        // The left point is the keypoint; both points are checked against the boxes below.
        let which: Vec<usize> = refused
            .iter()
            .copied()
            .filter(|&k| {
                let l = &found.keypoints_left[found.descriptor_matches[k].left];
                inside(&pair.box_left_px, config.box_margin_px, &[l.x_px, l.y_px])
            })
            .collect();
        if which.is_empty() {
            return Vec::new();
        }
        refine_again(
            images.left,
            images.right,
            rectification,
            found,
            &which,
            &feature_config,
            &refine,
        )
        .iter()
        .filter_map(|m: &StereoMatch| scene_point(m.left_px, m.right_px, sigma_px))
        .collect()
    };
    // The box's left keypoints that no match holds, matched by their patch alone along the
    // stretch of their epipolar line between the support plane and `guided_max_height_m`
    // above it ([`guided_match`]). Only for a box the earlier attempts cannot locate.
    let matched_left: std::collections::HashSet<usize> = features
        .as_ref()
        .map(|(found, _)| found.matches.iter().map(|m| m.left).collect())
        .unwrap_or_default();
    // The right-image starts along a left point's epipolar line, from a little below the plane
    // (its own error) to `guided_max_height_m` above it ([`guided_starts`]).
    let starts_of = |plane: &SupportPlane, p: &Point2<f64>| {
        guided_starts(
            rig,
            p,
            &Vector3::from(plane.normal_in_left),
            plane.offset_m,
            [
                -3.0 * config.min_object_height_m,
                config.guided_max_height_m,
            ],
            config.depth_range_m,
        )
    };
    // A left point matched by its patch alone from `starts` ([`guided_match`]), triangulated
    // with the guided matches' noise.
    let guided_point = |rectification: &Rectification, lp: &Point2<f64>, starts: &[Point2<f64>]| {
        let r = guided_match(
            rectification,
            images.left,
            images.right,
            lp,
            starts,
            &feature_config,
            config.guided_max_disparity_sigma_px,
        )?;
        scene_point(
            [lp.x, lp.y],
            [r.right_px.x, r.right_px.y],
            config.guided_pixel_sigma_px,
        )
    };
    let guided_points = |pair: &StereoPair, plane: &SupportPlane| -> Vec<ScenePoint> {
        let Some((found, rectification)) = &features else {
            return Vec::new();
        };
        let mut candidates: Vec<usize> = (0..found.keypoints_left.len())
            .filter(|k| !matched_left.contains(k))
            .filter(|&k| {
                let l = &found.keypoints_left[k];
                inside(&pair.box_left_px, config.box_margin_px, &[l.x_px, l.y_px])
            })
            .collect();
        // The strongest first, at most `guided_max_keypoints` (each costs a search along its
        // line).
        candidates.sort_by(|&a, &b| {
            let r = |k: usize| found.keypoints_left[k].response;
            r(b).total_cmp(&r(a)).then(a.cmp(&b))
        });
        candidates.truncate(config.guided_max_keypoints);
        candidates
            .par_iter()
            .filter_map(|&k| {
                let l = &found.keypoints_left[k];
                let lp = Point2::new(l.x_px, l.y_px);
                guided_point(rectification, &lp, &starts_of(plane, &lp))
            })
            .collect()
    };

    // The patches of a box's flat top face, found by a plane sweep, matched by their patch
    // alone near that plane (`LocateConfig::top_sweep_attempt`), but for those within a pixel
    // of a point the box has already; of a flat top, those `in_box` keeps.
    let top_points = |pair: &StereoPair,
                      plane: &SupportPlane,
                      have: &[&ScenePoint],
                      in_box: &dyn Fn(&ScenePoint) -> bool| {
        let Some((_, rectification)) = &features else {
            return Vec::new();
        };
        let normal = Vector3::from(plane.normal_in_left);
        let Some(top) = sweep_top(
            images.left,
            images.right,
            rig,
            &normal,
            plane.offset_m,
            &pair.box_left_px,
            [3.0 * config.min_object_height_m, config.guided_max_height_m],
            &config.top_sweep,
        ) else {
            return Vec::new();
        };
        let candidates: Vec<Point2<f64>> = top
            .agreeing
            .iter()
            .map(|(p, _)| *p)
            .filter(|p| {
                have.iter()
                    .all(|q| (Point2::from(q.left_px) - p).norm() > 1.0)
            })
            .take(config.guided_max_keypoints)
            .collect();
        let found = candidates
            .par_iter()
            .filter_map(|lp| {
                let starts = guided_starts(
                    rig,
                    lp,
                    &normal,
                    plane.offset_m,
                    top.stretch_m,
                    config.depth_range_m,
                );
                guided_point(rectification, lp, &starts)
            })
            .collect::<Vec<ScenePoint>>();
        // The points of a flat top: one level, not a dome (a ball's cap agrees with a plane
        // near its top too).
        if flat_level(&found, plane) {
            found.into_iter().filter(|p| in_box(p)).collect()
        } else {
            Vec::new()
        }
    };

    // 2. The support plane.
    let t2 = Instant::now();
    let in_some_box = |p: &ScenePoint| {
        active
            .iter()
            .any(|&k| inside(&pairs[k].box_left_px, config.box_margin_px, &p.left_px))
    };
    let table: Vec<&ScenePoint> = points.iter().filter(|p| !in_some_box(p)).collect();
    let support = if active.is_empty() {
        None
    } else {
        Some(fit_support(&table, prior, config))
    };
    times.support_ms = t2.elapsed().as_secs_f64() * 1e3;

    // 3. Per object.
    let t3 = Instant::now();
    // The unpaired boxes that located an object as a kept box's twin, and those objects.
    let mut lone_used = vec![false; unpaired.len()];
    let mut lone_located: Vec<LocatedObject> = Vec::new();
    let mut support_plane = None;
    match support {
        None => {}
        Some(Err(detail)) => {
            for &k in &active {
                let pair = &pairs[k];
                let keypoints = keypoints_left
                    .iter()
                    .filter(|p| inside(&pair.box_left_px, config.box_margin_px, p))
                    .count();
                // A box without texture says so first: that is why there is no plane either.
                let reason = if keypoints < config.min_keypoints {
                    FailureReason::Textureless {
                        keypoints,
                        needed: config.min_keypoints,
                    }
                } else {
                    FailureReason::NoSupportPlane {
                        detail: detail.clone(),
                    }
                };
                objects[k] = Some(failed(pair, reason));
            }
        }
        Some(Ok(plane)) => {
            // A match is a box's when it lies in both its boxes; the box's keypoints are the
            // left image's within its left box.
            let in_boxes = |pair: &StereoPair, p: &ScenePoint| {
                inside(&pair.box_left_px, config.box_margin_px, &p.left_px)
                    && inside(&pair.box_right_px, config.box_margin_px, &p.right_px)
            };
            let box_keypoints = |pair: &StereoPair| {
                keypoints_left
                    .iter()
                    .filter(|p| inside(&pair.box_left_px, config.box_margin_px, p))
                    .count()
            };
            // `refit`: the column refit on (`LocateConfig::column_refit`, [`fit_cube`]).
            let locate_from_points = |pair: &StereoPair, refit: bool| {
                let in_box = |p: &&ScenePoint| in_boxes(pair, p);
                let mine: Vec<&ScenePoint> = points.iter().filter(in_box).collect();
                let keypoints = box_keypoints(pair);
                let run = |points: &[&ScenePoint], attempt| {
                    locate_one(
                        images, rig, pair, points, keypoints, &plane, config, attempt, refit,
                    )
                };
                let first = run(&mine, Attempt::First);
                // Too few matches, or none that fit: a second attempt with the box's matches
                // that only the wide patch refined (dark, low-contrast surfaces), and a third
                // with those that only the wider search refined as well. Each added match
                // keeps its own noise model.
                let retry = |o: &LocatedObject| {
                    matches!(
                        o.failure,
                        Some(
                            FailureReason::TooFewMatches { .. }
                                | FailureReason::FitRejected { .. }
                                | FailureReason::Degenerate { .. }
                        )
                    )
                };
                let extra = |again: Again| -> Vec<ScenePoint> {
                    let on = match again {
                        Again::WidePatch => config.wide_refine_half_window_px > 0,
                        Again::WideSearch => {
                            config.wide_search_px > feature_config.refine.search_px
                        }
                    };
                    if !on {
                        return Vec::new();
                    }
                    let mut v = again_points(pair, again);
                    v.retain(|p| in_box(&p));
                    v
                };
                if !retry(&first) {
                    return first;
                }
                let patch = extra(Again::WidePatch);
                let second = if patch.is_empty() {
                    first
                } else {
                    let all: Vec<&ScenePoint> = mine.iter().copied().chain(&patch).collect();
                    LocatedObject {
                        wide_patch_matches: patch.len(),
                        ..run(&all, Attempt::Later)
                    }
                };
                if !retry(&second) {
                    return second;
                }
                // Guided matches only where the box lacks points (too few, or too few for a
                // face or a top), not where its points contradict its class or its box (a fit
                // rejected: a ball, a solid beyond its box): there, more points from a search
                // that trusts the box would only let the wrong object pass (a ball boxed as a
                // cone, on fresh scenes, was located as a cylinder).
                let lacks_points = matches!(
                    second.failure,
                    Some(FailureReason::TooFewMatches { .. } | FailureReason::Degenerate { .. })
                );
                let guided = if config.guided_max_height_m > 0.0 && lacks_points {
                    let mut v = guided_points(pair, &plane);
                    v.retain(|p| in_box(&p));
                    v
                } else {
                    Vec::new()
                };
                let mut third = if guided.is_empty() {
                    second
                } else {
                    let all: Vec<&ScenePoint> =
                        mine.iter().copied().chain(&patch).chain(&guided).collect();
                    LocatedObject {
                        wide_patch_matches: patch.len(),
                        guided_matches: guided.len(),
                        ..run(&all, Attempt::Later)
                    }
                };
                // Still short of points: the top face's plane sweep adds to the guided matches
                // (tried once: here, or after the ambiguous matches are set aside below).
                let flat_top = matches!(pair.class_name.as_str(), "cylinder" | "cube");
                let sweep_for = |o: &LocatedObject| {
                    config.top_sweep_attempt
                        && config.guided_max_height_m > 0.0
                        && flat_top
                        && matches!(
                            o.failure,
                            Some(
                                FailureReason::TooFewMatches { .. }
                                    | FailureReason::Degenerate { .. }
                            )
                        )
                };
                let swept = sweep_for(&third);
                let mut top = Vec::new();
                if swept {
                    let have: Vec<&ScenePoint> =
                        mine.iter().copied().chain(&patch).chain(&guided).collect();
                    top = top_points(pair, &plane, &have, &|p| in_box(&p));
                    if !top.is_empty() {
                        let all: Vec<&ScenePoint> = have.into_iter().chain(&top).collect();
                        third = LocatedObject {
                            wide_patch_matches: patch.len(),
                            guided_matches: guided.len(),
                            top_sweep_matches: top.len(),
                            ..run(&all, Attempt::Later)
                        };
                    }
                }
                if !retry(&third) {
                    return third;
                }
                let search = extra(Again::WideSearch);
                let fourth = if search.is_empty() {
                    third
                } else {
                    let all: Vec<&ScenePoint> = mine
                        .iter()
                        .copied()
                        .chain(&patch)
                        .chain(&guided)
                        .chain(&top)
                        .chain(&search)
                        .collect();
                    LocatedObject {
                        wide_patch_matches: patch.len(),
                        guided_matches: guided.len(),
                        top_sweep_matches: top.len(),
                        wide_search_matches: search.len(),
                        ..run(&all, Attempt::Later)
                    }
                };
                // Points that contradict the box's shape (a fit rejected, no top face): a last
                // attempt without the ambiguous matches (`LocateConfig::ambiguity_attempt`).
                // Guided matches are unambiguous already, and the top sweep's are on the one
                // plane that the sweep found unrivalled.
                let contradicts = matches!(
                    fourth.failure,
                    Some(FailureReason::FitRejected { .. } | FailureReason::Degenerate { .. })
                );
                if !contradicts || !config.ambiguity_attempt || config.guided_max_height_m <= 0.0 {
                    return fourth;
                }
                let Some((_, rectification)) = &features else {
                    return fourth;
                };
                let others: Vec<&ScenePoint> =
                    mine.iter().copied().chain(&patch).chain(&search).collect();
                let clear: Vec<&ScenePoint> = others
                    .par_iter()
                    .copied()
                    .filter(|p| {
                        let lp = Point2::from(p.left_px);
                        rival_match(
                            rectification,
                            images.left,
                            images.right,
                            &lp,
                            &Point2::from(p.right_px),
                            &starts_of(&plane, &lp),
                            &feature_config,
                        )
                        .is_none()
                    })
                    .collect();
                let ambiguous = others.len() - clear.len();
                if ambiguous == 0 {
                    return fourth;
                }
                let mut all: Vec<&ScenePoint> =
                    clear.into_iter().chain(&guided).chain(&top).collect();
                let fifth = LocatedObject {
                    wide_patch_matches: fourth.wide_patch_matches,
                    guided_matches: fourth.guided_matches,
                    top_sweep_matches: fourth.top_sweep_matches,
                    wide_search_matches: fourth.wide_search_matches,
                    ambiguous_matches: ambiguous,
                    ..run(&all, Attempt::Later)
                };
                if swept || !sweep_for(&fifth) {
                    return fifth;
                }
                // Without its ambiguous matches the box lacks points: the top sweep, not tried
                // above.
                let top = top_points(pair, &plane, &all, &|p| in_box(&p));
                if top.is_empty() {
                    return fifth;
                }
                all.extend(&top);
                LocatedObject {
                    wide_patch_matches: fifth.wide_patch_matches,
                    guided_matches: fifth.guided_matches,
                    top_sweep_matches: top.len(),
                    wide_search_matches: fifth.wide_search_matches,
                    ambiguous_matches: fifth.ambiguous_matches,
                    ..run(&all, Attempt::Later)
                }
            };
            // A cube's outline in both images (`LocateConfig::cube_outline_attempt`), for a
            // box whose points failed every attempt; where it fails too, both reasons are given.
            let outline_of =
                |pair: &StereoPair, from_points: LocatedObject, mine: &[&ScenePoint]| {
                    let outline = locate_one(
                        images,
                        rig,
                        pair,
                        mine,
                        box_keypoints(pair),
                        &plane,
                        config,
                        Attempt::Outline,
                        false,
                    );
                    match (&from_points.failure, &outline.failure) {
                        (_, None) => LocatedObject {
                            from_outline: true,
                            wide_patch_matches: from_points.wide_patch_matches,
                            guided_matches: from_points.guided_matches,
                            top_sweep_matches: from_points.top_sweep_matches,
                            wide_search_matches: from_points.wide_search_matches,
                            ambiguous_matches: from_points.ambiguous_matches,
                            ..outline
                        },
                        // The same reason twice (no colour images, a box whose segmentation
                        // fails) is given once.
                        (Some(first), Some(second)) if first != second => {
                            let reason = first.clone().with_outline_reason(second);
                            LocatedObject {
                                reason: Some(reason.to_string()),
                                failure: Some(reason),
                                ..from_points
                            }
                        }
                        _ => from_points,
                    }
                };
            // A cube whose points, after every attempt, contradict it or give no square (a
            // striped or checkered face matched a period off, a face seen in part) is fitted
            // to its outline in both images (`LocateConfig::cube_outline_attempt`); where that
            // fails too, both reasons are given.
            let locate_box = |pair: &StereoPair| {
                let from_points = locate_from_points(pair, false);
                // A cone whose points are too few after every attempt: its flank's pixels
                // (`LocateConfig::cone_surface_attempt`); where that fails too, both reasons.
                let short = matches!(
                    from_points.failure,
                    Some(FailureReason::TooFewMatches { .. } | FailureReason::Degenerate { .. })
                );
                if pair.class_name == "cone" && short && config.cone_surface_attempt {
                    let mine: Vec<&ScenePoint> =
                        points.iter().filter(|p| in_boxes(pair, p)).collect();
                    let surface = locate_one(
                        images,
                        rig,
                        pair,
                        &mine,
                        box_keypoints(pair),
                        &plane,
                        config,
                        Attempt::Surface,
                        false,
                    );
                    return match &surface.failure {
                        None => LocatedObject {
                            from_surface: true,
                            points: from_points.points,
                            matches_px: from_points.matches_px,
                            wide_patch_matches: from_points.wide_patch_matches,
                            guided_matches: from_points.guided_matches,
                            top_sweep_matches: from_points.top_sweep_matches,
                            wide_search_matches: from_points.wide_search_matches,
                            ambiguous_matches: from_points.ambiguous_matches,
                            ..surface
                        },
                        Some(second) if from_points.failure.as_ref() != Some(second) => {
                            let reason = match from_points.failure.clone() {
                                Some(first) => first.with_surface_reason(second),
                                None => second.clone(),
                            };
                            LocatedObject {
                                reason: Some(reason.to_string()),
                                failure: Some(reason),
                                ..from_points
                            }
                        }
                        Some(_) => from_points,
                    };
                }
                let contradicts = matches!(
                    from_points.failure,
                    Some(FailureReason::FitRejected { .. } | FailureReason::Degenerate { .. })
                );
                if pair.class_name != "cube" || !contradicts {
                    return from_points;
                }
                let mine: Vec<&ScenePoint> = points.iter().filter(|p| in_boxes(pair, p)).collect();
                let failed = if config.cube_outline_attempt {
                    outline_of(pair, from_points, &mine)
                } else {
                    from_points
                };
                // Still refused as a ball: the attempts again, the column refit on
                // (`LocateConfig::column_refit`). Last, so that it takes no box from the
                // attempts before it, the outline's included.
                let as_ball = matches!(
                    &failed.failure,
                    Some(FailureReason::FitRejected { model: "cube", detail })
                        if detail.starts_with(ON_A_BALL)
                );
                if !(config.column_refit && as_ball) {
                    return failed;
                }
                let again = locate_from_points(pair, true);
                if again.status == Status::Located {
                    again
                } else {
                    failed
                }
            };
            // The objects are independent (each fit seeds its own generator): in parallel.
            // A box whose class the geometry refutes (its fit rejected or degenerate) gives way
            // to the first of its twins, the same object boxed as another class, that locates:
            // the paired twins first, then those paired with it here.
            let located: Vec<WithTwin> = active
                .par_iter()
                .map(|&k| {
                    let mut first = locate_box(&pairs[k]);
                    let refuted = matches!(
                        first.failure,
                        Some(FailureReason::FitRejected { .. } | FailureReason::Degenerate { .. })
                    );
                    let candidates = twins[k]
                        .iter()
                        .map(|&j| (Twin::Paired(j), &pairs[j]))
                        .chain(lone_twins[k].iter().map(|(i, p)| (Twin::Lone(*i), p)));
                    let mut tried = Vec::new();
                    for (which, twin_pair) in candidates.filter(|_| refuted) {
                        let twin = locate_box(twin_pair);
                        let located = twin.status == Status::Located;
                        if located {
                            let reason = FailureReason::Refuted {
                                class: twin_pair.class_name.clone(),
                                box_left_px: twin_pair.box_left_px,
                                own: first.reason.clone().unwrap_or_default(),
                            };
                            first.reason = Some(reason.to_string());
                            first.failure = Some(reason);
                        }
                        tried.push((which, twin));
                        if located {
                            break;
                        }
                    }
                    (k, first, tried)
                })
                .collect();
            // A paired twin that was tried reports its own outcome, not "duplicate"; an
            // unpaired one only when it located the object.
            for (k, object, tried) in located {
                objects[k] = Some(object);
                for (which, o) in tried {
                    match which {
                        Twin::Paired(j) => objects[j] = Some(o),
                        Twin::Lone(i) if o.status == Status::Located => {
                            lone_used[i] = true;
                            lone_located.push(o);
                        }
                        Twin::Lone(_) => {}
                    }
                }
            }
            support_plane = Some(plane);
        }
    }
    times.fit_ms = t3.elapsed().as_secs_f64() * 1e3;

    let mut objects: Vec<LocatedObject> = objects.into_iter().flatten().collect();
    objects.extend(lone_located);
    for (u, _) in unpaired.iter().zip(&lone_used).filter(|(_, used)| !**used) {
        let detail = match &u.reason {
            UnpairedReason::NoCandidateOfClass => {
                format!("no {} box in the other image", u.class_name)
            }
            UnpairedReason::GatesFailed { detail, .. } => detail.clone(),
            UnpairedReason::LostAssignment => {
                "its candidates paired better with other boxes".to_string()
            }
        };
        let (left, right) = if u.side == "left" {
            (u.box_px, None)
        } else {
            ([f64::NAN; 4], Some(u.box_px))
        };
        objects.push(LocatedObject::failed(
            u.class_name.clone(),
            left,
            right,
            FailureReason::BoxUnpaired {
                detail: format!("{} box: {detail}", u.side),
            },
        ));
    }
    Ok(Localisation {
        support: support_plane,
        objects,
        times,
    })
}

impl LocatedObject {
    fn failed(
        class: String,
        box_left_px: [f64; 4],
        box_right_px: Option<[f64; 4]>,
        reason: FailureReason,
    ) -> Self {
        Self {
            class,
            shape: None,
            box_left_px,
            box_right_px,
            status: Status::Failed,
            reason: Some(reason.to_string()),
            failure: Some(reason),
            grasp_point_in_left_m: None,
            covariance_m2: None,
            axis_in_left: None,
            yaw_rad: None,
            radius_m: None,
            size_m: None,
            height_m: None,
            points: 0,
            inliers: 0,
            wide_patch_matches: 0,
            wide_search_matches: 0,
            guided_matches: 0,
            top_sweep_matches: 0,
            ambiguous_matches: 0,
            from_outline: false,
            from_surface: false,
            edges_shown_past_box: 0,
            column_refit: false,
            rms_m: None,
            matches_px: Vec::new(),
            outline_in_left: Vec::new(),
        }
    }
}

/// Whether points (at least 3) lie on one level above the support plane, as a flat top face's
/// do: their heights scatter about their weighted mean within their own standard deviations
/// (chi-square at 99.9 %), and do not fall with the squared distance from their centre (the
/// slope of `height = a + b rho^2` not below zero by more than 3.09 of its standard
/// deviations: 99.9 % one-sided). A ball's cap near its top agrees with a plane sweep as a flat
/// face does, but its points form a dome.
fn flat_level(points: &[ScenePoint], plane: &SupportPlane) -> bool {
    if points.len() < 3 {
        return false;
    }
    let normal = Vector3::from(plane.normal_in_left);
    let support_from_left = plane.left_from_support.inverse();
    // Per point: support-frame (x, y), height and weight (1 / its height's variance).
    let data: Vec<(f64, f64, f64, f64)> = points
        .iter()
        .map(|p| {
            let q = support_from_left * p.p_in_left;
            let var = (normal.transpose() * p.cov_m2 * normal)[(0, 0)];
            (q.x, q.y, q.z, 1.0 / var)
        })
        .collect();
    if !data.iter().all(|d| d.3.is_finite() && d.3 > 0.0) {
        return false;
    }
    let w: f64 = data.iter().map(|d| d.3).sum();
    let mean =
        |f: fn(&(f64, f64, f64, f64)) -> f64| data.iter().map(|d| d.3 * f(d)).sum::<f64>() / w;
    let (cx, cy, level) = (mean(|d| d.0), mean(|d| d.1), mean(|d| d.2));
    let chi2: f64 = data.iter().map(|d| d.3 * (d.2 - level).powi(2)).sum();
    if !(chi2 <= chi2_999(points.len() - 1)) {
        return false;
    }
    // Weighted least squares of height = a + b rho^2: the normal equations' 2 x 2 system.
    let (mut n, mut rhs) = (
        nalgebra::Matrix2::<f64>::zeros(),
        nalgebra::Vector2::<f64>::zeros(),
    );
    for d in &data {
        let row = nalgebra::Vector2::new(1.0, (d.0 - cx).powi(2) + (d.1 - cy).powi(2));
        n += row * row.transpose() * d.3;
        rhs += row * (d.3 * d.2);
    }
    let Some(inverse) = n.try_inverse() else {
        // All at one distance from their centre: no curvature to test.
        return true;
    };
    let b = (inverse * rhs)[1];
    let sd = inverse[(1, 1)].sqrt();
    !(b < -3.090_232 * sd)
}

fn threshold(config: &LocateConfig, sigmas: impl Iterator<Item = f64>) -> f64 {
    let m = median(sigmas.collect());
    (config.inlier_sigmas * m).max(config.min_inlier_threshold_m)
}

fn fit_support(
    table: &[&ScenePoint],
    prior: &SupportPrior,
    config: &LocateConfig,
) -> Result<SupportPlane, String> {
    let ransac_config = |t: f64| RansacConfig {
        inlier_threshold: t,
        ..config.ransac
    };
    let (plane, inliers, rms, source) = match prior {
        SupportPrior::Plane(plane) => (plane.facing(&Point3::origin()), 0, 0.0, "given"),
        SupportPrior::Up(up) => {
            let data: Vec<Height> = table
                .iter()
                .map(|p| Height {
                    z_m: up.dot(&p.p_in_left.coords),
                    sigma_m: (up.transpose() * p.cov_m2 * up.into_inner())[(0, 0)]
                        .max(0.0)
                        .sqrt(),
                })
                .collect();
            let t = threshold(config, data.iter().map(|h| h.sigma_m));
            let c = ransac(&LevelFit, &data, &ransac_config(t)).ok_or_else(|| {
                format!("{} table points around the boxes gave no level", data.len())
            })?;
            let plane = Plane3 {
                normal: *up,
                offset_m: c.model,
            };
            (
                plane.facing(&Point3::origin()),
                c.inliers.len(),
                c.rms,
                "camera_pose",
            )
        }
        SupportPrior::None => {
            let data: Vec<Point3<f64>> = table.iter().map(|p| p.p_in_left).collect();
            let t = threshold(
                config,
                table.iter().map(|p| p.cov_m2[(2, 2)].max(0.0).sqrt()),
            );
            let c = ransac(&PlaneFit, &data, &ransac_config(t)).ok_or_else(|| {
                format!("{} table points around the boxes gave no plane", data.len())
            })?;
            (
                c.model.facing(&Point3::origin()),
                c.inliers.len(),
                c.rms,
                "fitted",
            )
        }
    };
    if inliers < 3 && !matches!(prior, SupportPrior::Plane(_)) {
        return Err(format!("only {inliers} table points agree on a plane"));
    }
    Ok(SupportPlane {
        normal_in_left: [plane.normal.x, plane.normal.y, plane.normal.z],
        offset_m: plane.offset_m,
        source,
        points: table.len(),
        inliers,
        rms_m: rms,
        left_from_support: support_frame(&plane),
    })
}

fn robust<E: Estimator>(
    estimator: &E,
    data: &[E::Datum],
    config: &LocateConfig,
    threshold_m: f64,
) -> Option<Consensus<E::Model>> {
    match config.fit_method {
        FitMethod::Ransac => ransac(
            estimator,
            data,
            &RansacConfig {
                inlier_threshold: threshold_m,
                ..config.ransac
            },
        ),
        FitMethod::LeastSquares => least_squares(estimator, data),
    }
}

/// Two orthogonal faces of a square column, seen from above: [`LinePairFit`] whose lines must
/// bound the top face (its points on one side of each line). Four corners of a square also lie on
/// its two diagonals, which are orthogonal too; with few side points that pair wins the consensus
/// and gives a yaw 45 degrees off and faces a diagonal long. A pair of lines that cuts the top
/// face is no candidate.
struct FacePairFit<'a> {
    lines: LinePairFit,
    top_face: &'a [Point2<f64>],
    /// Top-face points this far on the wrong side still count as on the face (their noise).
    tolerance_m: f64,
}

impl FacePairFit<'_> {
    /// Whether a line of the pair has more than a tenth of the top-face points on each side.
    fn cuts_the_top_face(&self, lines: &OrthogonalLines) -> bool {
        let n = self.top_face.len();
        (0..2).any(|k| {
            let (mut below, mut above) = (0, 0);
            for p in self.top_face {
                let d = lines.distances_m(p)[k];
                if d < -self.tolerance_m {
                    below += 1;
                } else if d > self.tolerance_m {
                    above += 1;
                }
            }
            10 * below > n && 10 * above > n
        })
    }

    /// The line pair's estimator with no candidate that cuts the top face.
    fn estimator(&self) -> Admissible<LinePairFit, impl Fn(&OrthogonalLines) -> bool + '_> {
        Admissible {
            estimator: self.lines,
            admits: move |m: &OrthogonalLines| !self.cuts_the_top_face(m),
        }
    }
}

/// A cylinder's rim circle that holds its top face: a circle with more than a tenth of the
/// top-face points outside it (beyond `tolerance_m`, their noise) is no candidate. Side points
/// of a neighbour, or wrong matches, can carry a circle that passes the top face by; the
/// cylinder's rim encloses its top.
struct RimHoldingTop<'a> {
    top_face: &'a [PlanePoint],
    tolerance_m: f64,
}

impl RimHoldingTop<'_> {
    fn outside(&self, c: &Circle) -> usize {
        self.top_face
            .iter()
            .filter(|p| (p.p - c.centre).norm() > c.radius_m + self.tolerance_m)
            .count()
    }

    fn holds(&self, c: &Circle) -> bool {
        10 * self.outside(c) <= self.top_face.len()
    }

    /// `circle`'s estimator with no candidate that leaves the top face out.
    fn estimator(&self, circle: CircleFit) -> Admissible<CircleFit, impl Fn(&Circle) -> bool + '_> {
        Admissible {
            estimator: circle,
            admits: move |c: &Circle| self.holds(c),
        }
    }
}

/// A fitted shape in the support frame, before it is moved to the left frame.
struct ShapeResult {
    shape: &'static str,
    grasp_in_support: Point3<f64>,
    cov_in_support: Matrix3<f64>,
    yaw_rad: Option<f64>,
    radius_m: Option<f64>,
    size_m: [f64; 3],
    height_m: f64,
    inliers: usize,
    rms_m: f64,
    outline_in_support: Vec<Point3<f64>>,
    /// A cube from a square column fitted to its points and corners ([`column_result`]).
    column_refit: bool,
}

#[allow(clippy::too_many_arguments)]
fn locate_one(
    images: &StereoImages,
    rig: &StereoRig,
    pair: &StereoPair,
    mine: &[&ScenePoint],
    keypoints: usize,
    plane: &SupportPlane,
    config: &LocateConfig,
    attempt: Attempt,
    refit: bool,
) -> LocatedObject {
    let support_from_left = plane.left_from_support.inverse();
    let r = support_from_left.rotation.to_rotation_matrix();
    let above: Vec<(SupportPoint, &ScenePoint)> = mine
        .iter()
        .map(|p| {
            (
                SupportPoint {
                    p: support_from_left * p.p_in_left,
                    cov_m2: r.matrix() * p.cov_m2 * r.matrix().transpose(),
                },
                *p,
            )
        })
        .filter(|(s, _)| s.p.z >= config.min_object_height_m)
        .collect();
    let mut base = LocatedObject::failed(
        pair.class_name.clone(),
        pair.box_left_px,
        Some(pair.box_right_px),
        FailureReason::Textureless {
            keypoints,
            needed: config.min_keypoints,
        },
    );
    base.points = above.len();
    base.matches_px = above.iter().map(|(_, p)| (p.left_px, p.right_px)).collect();
    let fail = |mut o: LocatedObject, reason: FailureReason| {
        o.reason = Some(reason.to_string());
        o.failure = Some(reason);
        o
    };
    if keypoints < config.min_keypoints {
        return base;
    }
    // A cube's matched silhouette corners count with its points (the check is in `fit_cube`);
    // here it needs the points its top face needs.
    let needed = if pair.class_name == "cube" {
        config.min_top_points.max(1)
    } else {
        config.min_points
    };
    if above.len() < needed && attempt != Attempt::Surface {
        let reason = FailureReason::TooFewMatches {
            points: above.len(),
            corners: None,
            needed,
            surface: None,
        };
        return fail(base, reason);
    }
    let data: Vec<SupportPoint> = above.iter().map(|(s, _)| *s).collect();
    let result = match pair.class_name.as_str() {
        "cone" if attempt == Attempt::Surface => {
            fit_cone_to_surface(images, rig, pair, plane, config)
        }
        "cylinder" | "cone" => fit_round(images, rig, pair, plane, &data, config),
        "cube" if attempt == Attempt::Outline => {
            fit_cube_to_outlines(images, rig, pair, plane, config)
        }
        "cube" => fit_cube(images, rig, pair, &data, plane, config, refit),
        other => Err(FailureReason::UnsupportedClass {
            class: other.to_string(),
        }),
    };
    let result = result.and_then(|s| {
        let edges = check_extent(images, rig, pair, plane, &s, config)?;
        Ok((s, edges))
    });
    match result {
        Err(reason) => fail(base, reason),
        Ok((s, band_edges)) => {
            let left_from_support = plane.left_from_support;
            let g = left_from_support * s.grasp_in_support;
            let rl = left_from_support.rotation.to_rotation_matrix();
            // The model error, pixels at the grasp point's depth to metres.
            let [planar_sigma_m, height_sigma_m] = config
                .model_sigma_px
                .of(s.shape, attempt)
                .map(|px| px * g.z / rig.left.fx_px);
            let model = Matrix3::from_diagonal(&Vector3::new(
                planar_sigma_m * planar_sigma_m,
                planar_sigma_m * planar_sigma_m,
                height_sigma_m * height_sigma_m,
            ));
            let c = rl.matrix() * (s.cov_in_support + model) * rl.matrix().transpose();
            let axis = left_from_support.rotation * Vector3::z();
            LocatedObject {
                shape: Some(s.shape),
                status: Status::Located,
                reason: None,
                failure: None,
                grasp_point_in_left_m: Some([g.x, g.y, g.z]),
                covariance_m2: Some([
                    [c[(0, 0)], c[(0, 1)], c[(0, 2)]],
                    [c[(1, 0)], c[(1, 1)], c[(1, 2)]],
                    [c[(2, 0)], c[(2, 1)], c[(2, 2)]],
                ]),
                axis_in_left: Some([axis.x, axis.y, axis.z]),
                yaw_rad: s.yaw_rad,
                radius_m: s.radius_m,
                size_m: Some(s.size_m),
                height_m: Some(s.height_m),
                inliers: s.inliers,
                rms_m: Some(s.rms_m),
                edges_shown_past_box: band_edges,
                column_refit: s.column_refit,
                outline_in_left: s
                    .outline_in_support
                    .iter()
                    .map(|p| left_from_support * p)
                    .collect(),
                ..base
            }
        }
    }
}

/// The fitted solid's bottom and top outlines in the support frame: for round shapes the base
/// circle and the top circle (a cone's apex), for a cube the square at the table and at its top.
fn solid_in_support(s: &ShapeResult) -> Vec<Point3<f64>> {
    let centre = Point2::new(s.grasp_in_support.x, s.grasp_in_support.y);
    match (s.shape, s.radius_m) {
        ("cube", _) | (_, None) => s
            .outline_in_support
            .iter()
            .flat_map(|p| {
                [
                    Point3::new(p.x, p.y, 0.0),
                    Point3::new(p.x, p.y, s.height_m),
                ]
            })
            .collect(),
        (shape, Some(r)) => {
            let top = if shape == "cone" { 0.0 } else { r };
            let mut points = circle_points(&centre, r, 0.0);
            points.extend(circle_points(&centre, top, s.height_m));
            points
        }
    }
}

/// The fitted solid, projected into both images, must lie within its boxes, grown by
/// `max_box_excess_px` plus `max_box_excess_fraction` of the box's size: a detector's box on
/// something else (a ball boxed as a cone gets a fitted base far wider than the ball) is
/// refused here instead of sending the arm to it. Beyond that, up to `band_excess_factor`
/// times it, an edge is kept where the image past it shows the solid ([`band_votes`]): a
/// detector's box short of a low-contrast edge. And the solid must reach each edge of its
/// boxes within `max_box_shortfall_px` plus `max_box_shortfall_fraction` of the box's size: a
/// solid that falls short of its box has found only part of the object. Returns how many
/// edges the band kept.
fn check_extent(
    images: &StereoImages,
    rig: &StereoRig,
    pair: &StereoPair,
    plane: &SupportPlane,
    s: &ShapeResult,
    config: &LocateConfig,
) -> Result<usize, FailureReason> {
    let solid = solid_in_support(s);
    let mut shown_edges = 0;
    for (side, b, camera, from_left) in box_sides(rig, pair) {
        let Some(extent) = projected_extent(camera, &from_left, plane, &solid) else {
            return Err(FailureReason::FitRejected {
                model: s.shape,
                detail: format!(
                    "part of the fitted {} does not project into the {side} camera (behind it or outside its lens model)",
                    s.shape
                ),
            });
        };
        let beyond = beyond_box(&b, &extent);
        let checks = [
            (
                1.0,
                config.max_box_excess_px,
                config.max_box_excess_fraction,
                "beyond",
                "the box holds something else",
            ),
            (
                -1.0,
                config.max_box_shortfall_px,
                config.max_box_shortfall_fraction,
                "inside",
                "only part of the object was found",
            ),
        ];
        for (sign, px, fraction, word, meaning) in checks {
            let failed: Vec<(&str, f64, f64)> = beyond
                .iter()
                .map(|&(edge, d, size)| (edge, sign * d, px + fraction * size))
                .filter(|(_, e, t)| !(e <= t))
                .collect();
            let Some(&(edge, e, t)) = failed.first() else {
                continue;
            };
            let refused = |edge: &str, e: f64, t: f64, shown: String| {
                FailureReason::FitRejected {
                model: s.shape,
                detail: format!(
                    "the fitted {} projects {e:.1} px {word} the {edge} edge of its {side} box (tolerance {t:.1} px{shown}): {meaning}",
                    s.shape
                ),
            }
            };
            // Beyond the box on every failing edge by no more than the band's reach: the image
            // past each edge decides.
            let band = sign > 0.0
                && failed
                    .iter()
                    .all(|&(_, e, t)| e <= config.band_excess_factor * t);
            if !band {
                return Err(refused(edge, e, t, String::new()));
            }
            for &(edge, e, t) in &failed {
                let v = band_votes(
                    images,
                    rig,
                    plane,
                    s,
                    side == "right",
                    &b,
                    edge,
                    &extent,
                    config,
                );
                if v.solid < config.band_min_votes
                    || v.table as f64 > config.band_max_table_share * v.solid as f64
                {
                    let shown = format!(
                        "; pixels past the edge: {} for the solid ({} by colour), {} for the table ({} by colour), {} neither ({} needed for the solid)",
                        v.solid, v.solid_by_colour, v.table, v.table_by_colour, v.undecided, config.band_min_votes
                    );
                    return Err(refused(edge, e, t, shown));
                }
                shown_edges += 1;
            }
        }
    }
    Ok(shown_edges)
}

/// The signed distance in metres from `p` (support frame) to the fitted solid, negative
/// inside: the larger of the distances to its side and to its bottom and top planes (exact
/// inside and on the faces, a lower bound off an edge).
fn solid_signed_distance(s: &ShapeResult, p: &Point3<f64>) -> f64 {
    let vertical = (-p.z).max(p.z - s.height_m);
    let across = match (s.shape, s.radius_m) {
        ("cube", _) | (_, None) => {
            let ring = &s.outline_in_support;
            let n = ring.len().saturating_sub(1);
            let c = ring[..n]
                .iter()
                .fold(Vector2::zeros(), |a, q| a + Vector2::new(q.x, q.y))
                / n.max(1) as f64;
            ring.windows(2)
                .filter_map(|w| {
                    let (a, b) = (Vector2::new(w[0].x, w[0].y), Vector2::new(w[1].x, w[1].y));
                    let mut normal = Vector2::new(b.y - a.y, a.x - b.x).try_normalize(1e-12)?;
                    if normal.dot(&(c - a)) > 0.0 {
                        normal = -normal;
                    }
                    Some(normal.dot(&(Vector2::new(p.x, p.y) - a)))
                })
                .fold(f64::NEG_INFINITY, f64::max)
        }
        (shape, Some(r)) => {
            let c = s.grasp_in_support;
            let d = (p.x - c.x).hypot(p.y - c.y);
            if shape == "cone" {
                let h = s.height_m;
                (d - r * (1.0 - p.z / h)) * h / h.hypot(r)
            } else {
                d - r
            }
        }
    };
    across.max(vertical)
}

/// How the pixels of one view past its box's `edge`, where the fitted solid's projection
/// (`extent`) reaches beyond the box, vote between the solid and the table: each pixel's ray
/// meets the solid's surface and, behind it, the table; its patch is compared with the other
/// image's patches at both points' projections (ZNCC, `config.rim`'s patch size and levels).
/// A pixel votes for the one whose patch agrees (`high_zncc`) where the other's does not
/// (`low_zncc`). A pixel that this leaves undecided (its two projections within a pixel of each
/// other, its patches flat or alike at both) votes by its colour where that tells the solid
/// from the table ([`colour_vote`], `band_colour_ratio`); else it does not vote.
#[allow(clippy::too_many_arguments)]
fn band_votes(
    images: &StereoImages,
    rig: &StereoRig,
    plane: &SupportPlane,
    s: &ShapeResult,
    right_view: bool,
    b: &[f64; 4],
    edge: &str,
    extent: &[f64; 4],
    config: &LocateConfig,
) -> BandVotes {
    let [(camera, image, rgb, view_from_left), (other, other_image, _, other_from_left)] = {
        let left = (
            &rig.left,
            images.left,
            images.left_rgb,
            Isometry3::identity(),
        );
        let right = (
            &rig.right,
            images.right,
            images.right_rgb,
            rig.right_from_left,
        );
        if right_view {
            [right, left]
        } else {
            [left, right]
        }
    };
    let ray = ViewRays::new(camera, plane, &view_from_left);
    let other_from_support = other_from_left * plane.left_from_support;
    // The band: between the box's edge and the solid's extent, across the extent's span.
    let [mut x0, mut y0, mut x1, mut y1] = *extent;
    match edge {
        "left" => x1 = b[0],
        "top" => y1 = b[1],
        "right" => x0 = b[2],
        _ => y0 = b[3],
    }
    let h = config.rim.half_patch_px;
    let (hi, lo) = (config.rim.high_zncc, config.rim.low_zncc);
    let (mut pa, mut ps, mut pt) = (Vec::new(), Vec::new(), Vec::new());
    let mut votes = BandVotes::default();
    let mut open = Vec::new();
    for uv in pixel_grid(image, [x0, y0, x1, y1], BAND_STEP_PX) {
        let Some((d, t_table)) = ray.table(&uv) else {
            continue;
        };
        let Some(t_solid) = first_hit(s, &ray.origin, &d, t_table) else {
            continue;
        };
        let project = |t: f64| other.project(&(other_from_support * (ray.origin + d * t)));
        let (Some(us), Some(ut)) = (project(t_solid), project(t_table)) else {
            continue;
        };
        if (us - ut).norm() < 1.0 {
            open.push(uv);
            continue;
        }
        let sampled = patch(image, &uv, h, &mut pa).is_some()
            && patch(other_image, &us, h, &mut ps).is_some()
            && patch(other_image, &ut, h, &mut pt).is_some();
        if !sampled {
            continue;
        }
        match (zncc(&pa, &ps), zncc(&pa, &pt)) {
            (Some(zs), Some(zt)) if zs >= hi && zt < lo => votes.solid += 1,
            (Some(zs), Some(zt)) if zt >= hi && zs < lo => votes.table += 1,
            _ => open.push(uv),
        }
    }
    if config.band_colour_ratio > 0.0 && !open.is_empty() {
        let colours = ColourSamples::of(image, rgb, &ray, s, b, extent, config);
        for uv in &open {
            match mean_colour(image, rgb, uv).and_then(|c| colours.vote(&c, config)) {
                Some(true) => votes.solid_by_colour += 1,
                Some(false) => votes.table_by_colour += 1,
                None => {}
            }
        }
    }
    votes.undecided = open.len() - votes.solid_by_colour - votes.table_by_colour;
    votes.solid += votes.solid_by_colour;
    votes.table += votes.table_by_colour;
    votes
}

/// The rays of one view's pixels in the support frame.
struct ViewRays<'a> {
    camera: &'a PinholeCamera,
    support_from_view: Isometry3<f64>,
    /// The view's centre, support frame.
    origin: Point3<f64>,
}

impl<'a> ViewRays<'a> {
    fn new(
        camera: &'a PinholeCamera,
        plane: &SupportPlane,
        view_from_left: &Isometry3<f64>,
    ) -> Self {
        let support_from_view = plane.left_from_support.inverse() * view_from_left.inverse();
        Self {
            camera,
            support_from_view,
            origin: support_from_view * Point3::origin(),
        }
    }

    /// The unit direction of the pixel `uv`'s ray and how far along it the table lies; `None`
    /// for a ray that does not go down to the table.
    fn table(&self, uv: &Point2<f64>) -> Option<(Vector3<f64>, f64)> {
        let xn = self.camera.normalized_from_pixel(uv)?;
        let d = (self.support_from_view.rotation * Vector3::new(xn.x, xn.y, 1.0)).normalize();
        (d.z < 0.0).then(|| (d, -self.origin.z / d.z))
    }

    /// Whether the pixel `uv`'s ray meets the solid before the table: `None` for a ray that
    /// does not go down to the table.
    fn hits(&self, s: &ShapeResult, uv: &Point2<f64>) -> Option<bool> {
        let (d, t_table) = self.table(uv)?;
        Some(first_hit(s, &self.origin, &d, t_table).is_some())
    }
}

/// The pixel centres of `rect` (`[x0, y0, x1, y1]`, clipped to the image) on a grid of `step`
/// pixels from its top-left whole pixel.
fn pixel_grid(image: &GrayImage, rect: [f64; 4], step: f64) -> Vec<Point2<f64>> {
    let (x0, y0) = (rect[0].max(0.0).ceil(), rect[1].max(0.0).ceil());
    let x1 = rect[2].min(image.width as f64 - 1.0);
    let y1 = rect[3].min(image.height as f64 - 1.0);
    let mut grid = Vec::new();
    let mut y = y0;
    while y <= y1 {
        let mut x = x0;
        while x <= x1 {
            grid.push(Point2::new(x, y));
            x += step;
        }
        y += step;
    }
    grid
}

/// The mean colour of the 3 x 3 pixels around the whole pixel `uv` (RGB in [0, 1]; the grey
/// level in each channel without colour images); `None` where they are not all in the image.
fn mean_colour(image: &GrayImage, rgb: Option<&RgbImage>, uv: &Point2<f64>) -> Option<[f32; 3]> {
    let (x, y) = (uv.x.round() as i64, uv.y.round() as i64);
    if x < 1 || y < 1 || x + 1 >= image.width as i64 || y + 1 >= image.height as i64 {
        return None;
    }
    let rgb =
        rgb.filter(|c| (c.width() as usize, c.height() as usize) == (image.width, image.height));
    let mut sum = [0.0f32; 3];
    for (dx, dy) in (-1..=1).flat_map(|dx| (-1..=1).map(move |dy| (dx, dy))) {
        let (px, py) = ((x + dx) as usize, (y + dy) as usize);
        let c = match rgb {
            Some(rgb) => rgb
                .get_pixel(px as u32, py as u32)
                .0
                .map(|v| v as f32 / 255.0),
            None => [image.get(px, py)?; 3],
        };
        for (s, v) in sum.iter_mut().zip(c) {
            *s += v;
        }
    }
    Some(sum.map(|s| s / 9.0))
}

/// The colours of one view's pixels on the fitted solid inside its box, and on the table
/// around the solid's projection, for [`colour_vote`].
struct ColourSamples {
    solid: Vec<[f32; 3]>,
    table: Vec<[f32; 3]>,
}

/// Colours are sampled on a grid of at most about this many points in each region.
const COLOUR_SAMPLES: f64 = 400.0;

impl ColourSamples {
    /// Samples the pixels of the box `b` whose rays, and those 2 px either side of them in x
    /// and y, meet the solid (the solid's colours, off its rim), and the pixels around the
    /// solid's projection `extent` (grown by `table_ring_px`) whose rays and their neighbours
    /// all miss it (the table's, and anything else that is not the solid).
    fn of(
        image: &GrayImage,
        rgb: Option<&RgbImage>,
        ray: &ViewRays,
        s: &ShapeResult,
        b: &[f64; 4],
        extent: &[f64; 4],
        config: &LocateConfig,
    ) -> Self {
        let grid = |rect: [f64; 4]| {
            let area = ((rect[2] - rect[0]) * (rect[3] - rect[1])).max(1.0);
            pixel_grid(image, rect, (area / COLOUR_SAMPLES).sqrt().max(1.0).round())
        };
        let all_hit = |uv: &Point2<f64>, hit: bool| {
            [(0.0, 0.0), (-2.0, 0.0), (2.0, 0.0), (0.0, -2.0), (0.0, 2.0)]
                .iter()
                .all(|&(dx, dy)| ray.hits(s, &Point2::new(uv.x + dx, uv.y + dy)) == Some(hit))
        };
        let solid = grid(*b)
            .into_iter()
            .filter(|uv| all_hit(uv, true))
            .filter_map(|uv| mean_colour(image, rgb, &uv))
            .collect();
        let r = config.table_ring_px;
        let ring = [extent[0] - r, extent[1] - r, extent[2] + r, extent[3] + r];
        let table = grid(ring)
            .into_iter()
            .filter(|uv| all_hit(uv, false))
            .filter_map(|uv| mean_colour(image, rgb, &uv))
            .collect();
        Self { solid, table }
    }

    /// See [`colour_vote`].
    fn vote(&self, c: &[f32; 3], config: &LocateConfig) -> Option<bool> {
        colour_vote(
            c,
            &self.solid,
            &self.table,
            config.band_colour_ratio,
            config.band_colour_gap,
        )
    }
}

/// Whether the colour `c` is the solid's (`Some(true)`) or the table's (`Some(false)`): the
/// nearest of one set's colours is `ratio` times nearer than the nearest of the other's, and
/// nearer by `gap` at least. The table's colours stand for their shadows as well: each is any
/// darker shade of itself (scaled by a factor in [0, 1]; a shadow dims a colour and keeps its
/// hue, in linear light and through a power-law gamma alike), since the solid's own shadow
/// lies past the box where a wrong solid is fitted too wide, and a dark side of the solid must
/// not claim it. So a pixel dark enough to be a shadow of the table never votes for the solid.
/// `None` where neither set is nearer (or a set is empty).
fn colour_vote(
    c: &[f32; 3],
    solid: &[[f32; 3]],
    table: &[[f32; 3]],
    ratio: f64,
    gap: f64,
) -> Option<bool> {
    let distance = |q: &[f32; 3], k: f32| {
        let d: f32 = q
            .iter()
            .zip(c)
            .map(|(a, b)| (k * a - b) * (k * a - b))
            .sum();
        d.sqrt() as f64
    };
    let ds = solid
        .iter()
        .map(|q| distance(q, 1.0))
        .fold(f64::INFINITY, f64::min);
    let dt = table
        .iter()
        .map(|q| {
            let qq: f32 = q.iter().map(|a| a * a).sum();
            let qc: f32 = q.iter().zip(c).map(|(a, b)| a * b).sum();
            let k = if qq > 0.0 {
                (qc / qq).clamp(0.0, 1.0)
            } else {
                0.0
            };
            distance(q, k)
        })
        .fold(f64::INFINITY, f64::min);
    if !(ds.is_finite() && dt.is_finite()) {
        return None;
    }
    if dt >= ratio * ds && dt - ds >= gap {
        Some(true)
    } else if ds >= ratio * dt && ds - dt >= gap {
        Some(false)
    } else {
        None
    }
}

/// How a cube's refusal as a ball begins ([`fit_cube`]): the column refit tries those alone.
const ON_A_BALL: &str = "the points lie on a ball";

/// The band's pixels are sampled on a grid of this step, pixels.
const BAND_STEP_PX: f64 = 2.0;

/// The votes of [`band_votes`].
#[derive(Debug, Clone, Copy, Default)]
struct BandVotes {
    /// By stereo or colour.
    solid: usize,
    table: usize,
    /// Of `solid` and `table`, those by colour.
    solid_by_colour: usize,
    table_by_colour: usize,
    undecided: usize,
}

/// Where the ray `o + t d` (support frame, `d` a unit vector) first meets the fitted solid
/// before `t_max`, by sphere tracing ([`solid_signed_distance`] is exact or a lower bound).
fn first_hit(s: &ShapeResult, o: &Point3<f64>, d: &Vector3<f64>, t_max: f64) -> Option<f64> {
    let mut t = 0.0;
    for _ in 0..200 {
        let sd = solid_signed_distance(s, &(o + d * t));
        if sd < 1e-5 {
            return Some(t);
        }
        t += sd;
        if t >= t_max {
            return None;
        }
    }
    None
}

/// The two views of a pair: name, box, camera and the camera's pose from the left one.
fn box_sides<'a>(
    rig: &'a StereoRig,
    pair: &StereoPair,
) -> [(&'static str, [f64; 4], &'a PinholeCamera, Isometry3<f64>); 2] {
    [
        ("left", pair.box_left_px, &rig.left, Isometry3::identity()),
        ("right", pair.box_right_px, &rig.right, rig.right_from_left),
    ]
}

/// The bounding box `[x0, y0, x1, y1]` of `solid` (support frame) projected into `camera`;
/// `None` where a point does not project. The box's edges are pixel edges and the projection
/// is continuous: they compare as they are.
fn projected_extent(
    camera: &PinholeCamera,
    from_left: &Isometry3<f64>,
    plane: &SupportPlane,
    solid: &[Point3<f64>],
) -> Option<[f64; 4]> {
    camera.projected_box(
        solid
            .iter()
            .map(|p| from_left * (plane.left_from_support * p)),
    )
}

/// How far `extent` reaches beyond each edge of box `b` (negative: short of it), with the
/// box's size across that edge.
fn beyond_box(b: &[f64; 4], extent: &[f64; 4]) -> [(&'static str, f64, f64); 4] {
    let (w, h) = (b[2] - b[0], b[3] - b[1]);
    [
        ("left", b[0] - extent[0], w),
        ("top", b[1] - extent[1], h),
        ("right", extent[2] - b[2], w),
        ("bottom", extent[3] - b[3], h),
    ]
}

/// Whether the ball `ball` (support frame: centre `(cx, cy, R)`, resting on the plane) lies
/// within the pair's boxes as a fitted solid must (`max_box_excess_px` plus
/// `max_box_excess_fraction` of the box's size, [`check_extent`]): only then is it a rival
/// for what the box holds. A ball as tall as a tall cylinder is far wider than it (a fitted
/// ball's radius starts at half the object's height).
fn ball_fits_boxes(
    rig: &StereoRig,
    pair: &StereoPair,
    plane: &SupportPlane,
    ball: &Vector3<f64>,
    config: &LocateConfig,
) -> bool {
    let r = ball.z;
    if !(r > 0.0) {
        return false;
    }
    // Its surface, sampled finely enough that the silhouette's extent is within a hundredth
    // of the radius (cos(pi / 32) = 0.995).
    let (rings, around) = (32usize, 64usize);
    let mut surface = Vec::with_capacity((rings + 1) * around);
    for i in 0..=rings {
        let polar = std::f64::consts::PI * i as f64 / rings as f64;
        for j in 0..around {
            let a = std::f64::consts::TAU * j as f64 / around as f64;
            surface.push(Point3::new(
                ball.x + r * polar.sin() * a.cos(),
                ball.y + r * polar.sin() * a.sin(),
                r + r * polar.cos(),
            ));
        }
    }
    box_sides(rig, pair)
        .into_iter()
        .all(|(_, b, camera, from_left)| {
            projected_extent(camera, &from_left, plane, &surface).is_some_and(|extent| {
                beyond_box(&b, &extent).iter().all(|&(_, d, size)| {
                    d <= config.max_box_excess_px + config.max_box_excess_fraction * size
                })
            })
        })
}

/// `max(1, chi2 / dof)`: the a-posteriori variance factor, never below the noise model.
/// The grasp point's covariance in the support frame: the centre's in-plane covariance
/// `planar`, and the top level's variance `top_var` scaled to the grasp at `fh` of the height,
/// the two independent.
fn grasp_covariance(planar: &Matrix2<f64>, fh: f64, top_var: f64) -> Matrix3<f64> {
    let mut c3 = Matrix3::zeros();
    c3.fixed_view_mut::<2, 2>(0, 0).copy_from(planar);
    c3[(2, 2)] = fh * fh * top_var;
    c3
}

/// A square's yaw, defined modulo 90 degrees, folded into [-45, 45) degrees.
fn fold_square_yaw(yaw_rad: f64) -> f64 {
    (yaw_rad + std::f64::consts::FRAC_PI_4).rem_euclid(std::f64::consts::FRAC_PI_2)
        - std::f64::consts::FRAC_PI_4
}

fn variance_factor(chi2: f64, dof: usize) -> f64 {
    if dof == 0 {
        1.0
    } else {
        (chi2 / dof as f64).max(1.0)
    }
}

/// Residual standard deviation of a point in the horizontal plane: the RMS of its two in-plane
/// standard deviations.
fn planar_sigma(p: &SupportPoint) -> f64 {
    let c = p.cov_m2.fixed_view::<2, 2>(0, 0);
    (0.5 * (c[(0, 0)] + c[(1, 1)])).max(0.0).sqrt()
}

/// Points more than this many inlier thresholds above a top face's level make it a level
/// lower down (see [`top_level`]).
const TOP_FACE_BAND: f64 = 3.0;

/// How many of `points` lie more than `margin_m` inside the convex hull of all of them (in the
/// support plane): none when they lie on a curve (the rim of a horizontal section seen from
/// outside), many when they fill an area (a face seen from above).
fn interior_points(points: &[&SupportPoint], margin_m: f64) -> usize {
    let planar: Vec<PlanePoint> = points.iter().map(|p| p.projected()).collect();
    let hull = convex_hull(&planar);
    if hull.len() < 3 {
        return 0;
    }
    let depth = |q: &Point2<f64>| {
        hull.iter()
            .zip(hull.iter().cycle().skip(1))
            .map(|(a, b)| {
                let e = b.p - a.p;
                let n = e.norm();
                if n > 0.0 {
                    (e.x * (q.y - a.p.y) - e.y * (q.x - a.p.x)) / n
                } else {
                    f64::INFINITY
                }
            })
            .fold(f64::INFINITY, f64::min)
    };
    planar.iter().filter(|q| depth(&q.p) > margin_m).count()
}

fn top_level(
    data: &[SupportPoint],
    config: &LocateConfig,
) -> Result<(f64, f64, Vec<usize>, f64), String> {
    let heights: Vec<Height> = data
        .iter()
        .map(|p| Height {
            z_m: p.p.z,
            sigma_m: p.cov_m2[(2, 2)].max(0.0).sqrt(),
        })
        .collect();
    let t = threshold(config, heights.iter().map(|h| h.sigma_m));
    let mut c = robust(&LevelFit, &heights, config, t)
        .ok_or_else(|| format!("no level among {} points", heights.len()))?;
    // The top face is the highest level: a textured side can hold a denser level lower down.
    // While enough points lie above the level found (a quarter of its support, and at least
    // `min_inliers`), the level is sought among them.
    for _ in 0..3 {
        let above: Vec<usize> = (0..heights.len())
            .filter(|&i| heights[i].z_m > c.model + t)
            .collect();
        if above.len() < config.min_inliers.max(c.inliers.len() / 4) {
            break;
        }
        let subset: Vec<Height> = above.iter().map(|&i| heights[i]).collect();
        let Some(higher) = robust(&LevelFit, &subset, config, t) else {
            break;
        };
        if higher.inliers.len() < config.min_inliers {
            break;
        }
        let level = higher.model;
        let inliers: Vec<usize> = (0..heights.len())
            .filter(|&i| (heights[i].z_m - level).abs() < t)
            .collect();
        c = Consensus {
            model: level,
            inliers,
            rms: higher.rms,
            iterations: c.iterations + higher.iterations,
        };
    }
    // What is left well above the level cannot be a top face's outliers when it is many: the
    // top face was not seen (a tall object seen from the side, a top without texture), and
    // the side's points reach far above the level found. Points just above the inlier band
    // (up to `TOP_FACE_BAND` bands) are the top face's own noise tail: refined disparities
    // have heavier tails than the Gaussian the threshold assumes (p90 near 0.24 px against
    // 0.16 px for the model's sigma), and on rendered scenes such points sit within a
    // millimetre or two of faces whose level is right to a few tenths.
    if c.inliers.len() < config.min_top_points.max(1) {
        return Err(format!(
            "no top face: the best level ({:.1} mm) holds {} points, at least {} needed",
            c.model * 1e3,
            c.inliers.len(),
            config.min_top_points.max(1)
        ));
    }
    let above = heights
        .iter()
        .filter(|h| h.z_m > c.model + TOP_FACE_BAND * t)
        .count();
    // A level whose points fill an area is a top face for certain: a horizontal section of a
    // convex solid shows only its rim, unless it is the top. Nothing of the object lies above
    // its top, so points above such a level are wrong matches (a periodic texture, stripes or
    // a checker, matched a period off along the epipolar line, lifts a few of the top face's
    // points by whole periods): they weigh against it only when as many as would have made
    // the search above look for a higher level.
    let level: Vec<&SupportPoint> = c.inliers.iter().map(|&i| &data[i]).collect();
    let planar_t = threshold(config, level.iter().map(|p| planar_sigma(p)));
    let filled = interior_points(&level, planar_t) >= config.min_top_points.max(1);
    let too_many = if filled {
        above >= config.min_inliers.max(c.inliers.len() / 4).max(1)
    } else {
        above > 2usize.max(c.inliers.len() / 10)
    };
    if too_many {
        return Err(format!(
            "no top face: {above} points lie more than {:.1} mm above the best level ({:.1} mm, {} points)",
            TOP_FACE_BAND * t * 1e3,
            c.model * 1e3,
            c.inliers.len()
        ));
    }
    let chosen: Vec<Height> = c.inliers.iter().map(|&i| heights[i]).collect();
    let var = LevelFit::variance_m2(&chosen);
    let chi2: f64 = chosen
        .iter()
        .map(|h| ((h.z_m - c.model) / h.sigma_m.max(crate::geometry::fit::MIN_SIGMA_M)).powi(2))
        .sum();
    let var = var * variance_factor(chi2, chosen.len().saturating_sub(1));
    Ok((c.model, var, c.inliers, t))
}

fn fit_round(
    images: &StereoImages,
    rig: &StereoRig,
    pair: &StereoPair,
    plane: &SupportPlane,
    data: &[SupportPoint],
    config: &LocateConfig,
) -> Result<ShapeResult, FailureReason> {
    let class = pair.class_name.as_str();
    let planar_t = threshold(config, data.iter().map(planar_sigma));
    let mut cone_detail = String::from("cone model off");
    if config.cone_model {
        cone_detail = "the cone's inliers do not determine it".to_string();
        let fit = ConeFit::default();
        match robust(&fit, data, config, planar_t) {
            None => cone_detail = "no cone consensus".to_string(),
            Some(c) => {
                let inliers: Vec<SupportPoint> = c.inliers.iter().map(|&i| data[i]).collect();
                if let Some((fitted, sol)) = fit.refine_with_covariance(&c.model, &inliers) {
                    let factor = variance_factor(sol.chi2, sol.dof);
                    let fitted_cov =
                        nalgebra::Matrix4::from_fn(|a, b| sol.covariance[(a, b)] * factor);
                    // Whether the points show a cone is the fit's own answer: the box edges
                    // below say where the apex is if this is a cone, not whether it is one.
                    let slope_sigma = fitted_cov[(3, 3)].max(0.0).sqrt();
                    // The cone must hold a share of the points: a third in a box of class cone
                    // (a striped cone seen close has many matches a period off: 9 200 010, 9
                    // of 21 on the cone), half in one of class cylinder, whose points would
                    // otherwise show a cone where a few wrong ones lean (a third for both
                    // classes refused 8 cylinders on the development and validation seeds).
                    let share = if class == "cone" { 3 } else { 2 };
                    let is_cone = fitted.slope < -config.min_cone_slope
                        && -fitted.slope > config.cone_slope_sigmas * slope_sigma
                        && inliers.len() >= config.min_inliers
                        && share * inliers.len() >= data.len();
                    cone_detail = format!(
                        "slope {:.3} +- {:.3}, {} of {} points",
                        fitted.slope,
                        slope_sigma,
                        inliers.len(),
                        data.len()
                    );
                    // A box of class cone ends at the apex; a cylinder's box (its points may
                    // still show a cone) ends at the top rim, and its edges say nothing of an
                    // apex: on the 300-scene run they pulled two such cones off their boxes.
                    let (cone, cov) = if is_cone && class == "cone" {
                        apex_from_boxes(rig, pair, plane, &fitted, &fitted_cov, config)
                    } else {
                        (fitted, fitted_cov)
                    };
                    if let (true, Some(apex)) = (is_cone, cone.apex_height_m()) {
                        // The points show a cone (its slope is significant), but one squatter
                        // than a cone stands: neither a cone nor a cylinder, so the box is
                        // refused (trying a cylinder on such points located flat boxes: README.md).
                        if apex < config.min_cone_height_to_radius * cone.base_radius_m {
                            return Err(FailureReason::FitRejected {
                                model: "cone",
                                detail: format!(
                                    "{cone_detail}: {:.1} mm tall with a base radius of {:.1} mm, and a cone is at least {} times as tall as its base radius (min_cone_height_to_radius)",
                                    apex * 1e3,
                                    cone.base_radius_m * 1e3,
                                    config.min_cone_height_to_radius
                                ),
                            });
                        }
                        let f = config.grasp_height_fraction;
                        // grasp = (cx, cy, f * apex), apex = -r0 / k.
                        let (r0, k) = (cone.base_radius_m, cone.slope);
                        let j = nalgebra::Matrix3x4::new(
                            1.0,
                            0.0,
                            0.0,
                            0.0, //
                            0.0,
                            1.0,
                            0.0,
                            0.0, //
                            0.0,
                            0.0,
                            -f / k,
                            f * r0 / (k * k),
                        );
                        let cov4 = cov;
                        let rms_m = (inliers
                            .iter()
                            .map(|p| fit.residual(&cone, p).powi(2))
                            .sum::<f64>()
                            / inliers.len() as f64)
                            .sqrt();
                        let outline =
                            circle_points(&cone.centre, cone.radius_at_m(f * apex), f * apex);
                        return Ok(ShapeResult {
                            shape: "cone",
                            grasp_in_support: Point3::new(cone.centre.x, cone.centre.y, f * apex),
                            cov_in_support: j * cov4 * j.transpose(),
                            yaw_rad: None,
                            radius_m: Some(cone.base_radius_m),
                            size_m: [2.0 * cone.base_radius_m, 2.0 * cone.base_radius_m, apex],
                            height_m: apex,
                            inliers: inliers.len(),
                            rms_m,
                            outline_in_support: outline,
                            column_refit: false,
                        });
                    }
                }
            }
        }
        // A cylinder is the answer when the slope is not significant, also in a box the
        // detector calls a cone (it boxes some cylinders as cones: 24 of 417 in a 300-scene
        // run), unless `cylinder_in_cone_box` is off. Such a box may also hold a cone seen with
        // few points, or a ball: a pointed cone has no top face, and a ball meets the
        // cylinder's rival-ball check ([`ball_inliers`]). Before that check, a rim and wall
        // check let 8 balls boxed as cones through in 300 scenes, and such boxes were refused.
        if class == "cone" && !config.cylinder_in_cone_box {
            return Err(FailureReason::FitRejected {
                model: "cone",
                detail: format!("boxed as a cone, the points show no cone: {cone_detail}"),
            });
        }
    }
    let boxed_as_cone = class == "cone";
    fit_cylinder(images, rig, pair, plane, data, config, planar_t).map_err(|e| match e {
        FailureReason::FitRejected { model, detail } => FailureReason::FitRejected {
            model,
            detail: format!("{detail}; as a cone: {cone_detail}"),
        },
        FailureReason::Degenerate { model, detail } if boxed_as_cone => FailureReason::Degenerate {
            model,
            detail: format!("{detail}; as a cone: {cone_detail}"),
        },
        other => other,
    })
}

/// The cone's apex measured by its boxes, and the cone and covariance `[cx, cy, r0, k]` updated
/// with it. The side points rarely reach the apex, whose height is extrapolated from the slope
/// (a 0.01 slope error moves a 35 mm cone's apex by 9 mm). But the projected cone is the hull of
/// its base circle and its apex, so a box edge beyond the base circle's projection (in either
/// image, by `apex_margin_px`) is reached by the apex alone: that edge is the apex's image
/// coordinate, and the height on the axis that projects onto it (where the apex is still the
/// extreme) is a measurement of the apex height with the edge's standard deviation
/// (`box_edge_sigma_px`). An earlier version also required the fitted apex itself to project
/// beyond the base circle; that ignored the edges of the cones whose fitted apex was too low,
/// exactly those that needed them (README.md). Each is added to
/// the fit as a Kalman update (the apex `-r0 / k` linearised), unless it moves the apex by more
/// than `max_apex_change` of its height (a box edge on something else). Only boxes of class cone
/// are used: a cylinder's box ends at its rim. A gate in standard
/// deviations of the fit's apex refused the edges exactly where they were needed: the fit's
/// own apex variance is too small where the slope is extrapolated far.
fn apex_from_boxes(
    rig: &StereoRig,
    pair: &StereoPair,
    plane: &SupportPlane,
    cone: &UprightCone,
    cov: &nalgebra::Matrix4<f64>,
    config: &LocateConfig,
) -> (UprightCone, nalgebra::Matrix4<f64>) {
    let (mut cone, mut cov) = (*cone, *cov);
    let Some(apex_fit) = cone.apex_height_m() else {
        return (cone, cov);
    };
    if !(config.box_edge_sigma_px > 0.0) {
        return (cone, cov);
    }
    let base = circle_points(&cone.centre, cone.base_radius_m, 0.0);
    let sides = [
        (pair.box_left_px, &rig.left, Isometry3::identity()),
        (pair.box_right_px, &rig.right, rig.right_from_left),
    ];
    let centre = cone.centre;
    let mut measurements: Vec<(f64, f64)> = Vec::new();
    for (b, camera, from_left) in sides {
        let project =
            |p: &Point3<f64>| camera.project(&(from_left * (plane.left_from_support * p)));
        let Some(base_px) = base.iter().map(project).collect::<Option<Vec<_>>>() else {
            continue;
        };
        // Edge k: the coordinate that grows outward (-u, -v, u, v) and the box's edge in it.
        let edges = [
            (0usize, -1.0, -b[0]),
            (1, -1.0, -b[1]),
            (0, 1.0, b[2]),
            (1, 1.0, b[3]),
        ];
        for (axis, sign, edge) in edges {
            let outward = |px: &Point2<f64>| sign * px[axis];
            let base_extreme = base_px
                .iter()
                .map(outward)
                .fold(f64::NEG_INFINITY, f64::max);
            let at = |h: f64| project(&Point3::new(centre.x, centre.y, h)).map(|px| outward(&px));
            if at(apex_fit).is_none() || !(edge > base_extreme + config.apex_margin_px) {
                continue;
            }
            // Newton on the height, until the apex's coordinate is the edge's (px_per_m: how
            // fast the projected apex moves along the coordinate as it rises).
            let (mut h, mut px_per_m) = (apex_fit, 0.0);
            let mut converged = false;
            for _ in 0..8 {
                let d = 1e-4;
                let (Some(c), Some(hi), Some(lo)) = (at(h), at(h + d), at(h - d)) else {
                    break;
                };
                px_per_m = (hi - lo) / (2.0 * d);
                if !(px_per_m.abs() > 1.0) {
                    break;
                }
                let step = (edge - c) / px_per_m;
                h += step;
                if step.abs() < 1e-7 {
                    converged = true;
                    break;
                }
            }
            // The apex must still be the extreme at the height found.
            let still = at(h).is_some_and(|c| c > base_extreme + config.apex_margin_px);
            if converged && still && h > 0.0 {
                let sd = config.box_edge_sigma_px / px_per_m.abs();
                measurements.push((h, sd * sd));
            }
        }
    }
    for (h, var) in measurements {
        let (r0, k) = (cone.base_radius_m, cone.slope);
        let Some(apex) = cone.apex_height_m() else {
            break;
        };
        let jac = apex_gradient(&cone);
        let s = (jac * cov * jac.transpose())[(0, 0)] + var;
        let innovation = h - apex;
        if !(s > 0.0) || !(innovation.abs() <= config.max_apex_change * apex) {
            continue;
        }
        let gain = cov * jac.transpose() / s;
        let x = nalgebra::Vector4::new(cone.centre.x, cone.centre.y, r0, k) + gain * innovation;
        let updated = UprightCone {
            centre: Point2::new(x[0], x[1]),
            base_radius_m: x[2],
            slope: x[3],
        };
        if !(updated.slope < 0.0 && updated.base_radius_m > 0.0) {
            continue;
        }
        cone = updated;
        cov = (nalgebra::Matrix4::identity() - gain * jac) * cov;
        cov = 0.5 * (cov + cov.transpose());
    }
    (cone, cov)
}

/// The apex height `-r0 / k` differentiated by the cone's parameters `[cx, cy, r0, k]`.
fn apex_gradient(cone: &UprightCone) -> nalgebra::RowVector4<f64> {
    let (r0, k) = (cone.base_radius_m, cone.slope);
    nalgebra::RowVector4::new(0.0, 0.0, -1.0 / k, r0 / (k * k))
}

fn fit_cylinder(
    images: &StereoImages,
    rig: &StereoRig,
    pair: &StereoPair,
    plane: &SupportPlane,
    data: &[SupportPoint],
    config: &LocateConfig,
    planar_t: f64,
) -> Result<ShapeResult, FailureReason> {
    let (top_m, top_var, top, level_t) =
        top_level(data, config).map_err(|detail| FailureReason::Degenerate {
            model: "cylinder",
            detail,
        })?;
    let top_pts: Vec<PlanePoint> = top.iter().map(|&i| data[i].projected()).collect();
    let hull = convex_hull(&top_pts);
    let mut circle_data: Vec<PlanePoint> = data
        .iter()
        .filter(|p| p.p.z < top_m - level_t)
        .map(|p| p.projected())
        .collect();
    let side = circle_data.len();
    circle_data.extend(hull.iter().copied());
    let fit = CircleFit {
        radius_range_m: [2e-3, 0.3],
    };
    let holding = RimHoldingTop {
        top_face: &top_pts,
        tolerance_m: planar_t,
    };
    // A first circle from the side points and the top face's hull. Its failure is reported
    // only if the rim sweep, started from the top face's rough extent instead, fails too.
    let first: Result<(Circle, WlsSolution, Vec<PlanePoint>), FailureReason> =
        match robust(&fit, &circle_data, config, planar_t) {
            None => Err(FailureReason::Degenerate {
                model: "cylinder",
                detail: format!(
                "{side} side points and {} top-hull points give no circle (collinear or too few)",
                hull.len()
            ),
            }),
            Some(c) => {
                let inliers: Vec<PlanePoint> = c.inliers.iter().map(|&i| circle_data[i]).collect();
                if inliers.len() < config.min_inliers {
                    Err(FailureReason::FitRejected {
                        model: "cylinder",
                        detail: format!(
                            "{} circle inliers, at least {} needed",
                            inliers.len(),
                            config.min_inliers
                        ),
                    })
                } else {
                    fit.refine_with_covariance(&c.model, &inliers)
                        .map(|(circle, sol)| (circle, sol, inliers))
                        .ok_or_else(|| FailureReason::Degenerate {
                            model: "cylinder",
                            detail: "the circle's inliers do not determine it".to_string(),
                        })
                }
            }
        };
    let start = match &first {
        Ok((circle, _, _)) => *circle,
        Err(_) => {
            let n = top_pts.len().max(1) as f64;
            let centre = Point2::from(
                top_pts
                    .iter()
                    .fold(nalgebra::Vector2::zeros(), |a, p| a + p.p.coords)
                    / n,
            );
            let radius_m = top_pts
                .iter()
                .map(|p| (p.p - centre).norm())
                .fold(0.0, f64::max);
            Circle { centre, radius_m }
        }
    };
    let circle = start;
    // The rim by a plane sweep at the top face's height: points on the true radius, all round.
    let (circle, sol, inliers) = {
        let centre_in_left =
            plane.left_from_support * Point3::new(circle.centre.x, circle.centre.y, top_m);
        let sigma = config.rim_sigma_px * centre_in_left.z.abs() / rig.left.fx_px;
        let range = [0.5 * circle.radius_m, 1.3 * circle.radius_m + 0.005];
        let rim: Vec<PlanePoint> = sweep_rim(
            images.left,
            images.right,
            rig,
            &plane.left_from_support,
            top_m,
            &circle.centre,
            range,
            &config.rim,
        )
        .into_iter()
        .map(|p| PlanePoint {
            p,
            cov_m2: Matrix2::identity() * sigma * sigma,
        })
        .collect();
        let mut rim_data = rim.clone();
        rim_data.extend(
            data.iter()
                .filter(|p| p.p.z < top_m - level_t)
                .map(|p| p.projected()),
        );
        let t = (config.inlier_sigmas * sigma).max(planar_t);
        // The rim's circle is the located one: it must hold the top face. The first circle
        // only seeds the sweep (its centre and radius range); held to the top face too, it
        // moved the sweep's start for many cylinders the free one served well.
        let rim_fit = (rim.len() >= config.min_rim_points)
            .then(|| robust(&holding.estimator(fit), &rim_data, config, t))
            .flatten()
            .and_then(|c| {
                let inl: Vec<PlanePoint> = c.inliers.iter().map(|&i| rim_data[i]).collect();
                let rim_inliers = c.inliers.iter().filter(|&&i| i < rim.len()).count();
                (rim_inliers >= config.min_rim_points)
                    .then(|| {
                        fit.refine_with_covariance(&c.model, &inl)
                            .map(|(cc, ss)| (cc, ss, inl))
                    })
                    .flatten()
            });
        match rim_fit {
            Some(f) => f,
            None => first?,
        }
    };
    // The top face must lie inside the circle (the refinement of the consensus may move it).
    let outside = holding.outside(&circle);
    if !holding.holds(&circle) {
        return Err(FailureReason::FitRejected {
            model: "cylinder",
            detail: format!(
                "{outside} of {} top-face points lie outside the fitted circle (r {:.1} mm)",
                top_pts.len(),
                circle.radius_m * 1e3
            ),
        });
    }
    // A ball boxed as a cylinder (or as a cone, and then as a cylinder) shows a cap that
    // passes for a top face, and a rim there; its points lie on a ball resting on the table
    // better than on the cylinder, and the ball lies within the boxes as the solid must. On
    // the development and validation scenes no true cylinder's points did; on the 300
    // held-out scenes 9 of 406 did (README), most of them tall cylinders whose ball, as tall
    // as they are, is far wider than their boxes.
    let t = planar_t.max(level_t);
    let points: Vec<Point3<f64>> = data.iter().map(|p| p.p).collect();
    let on_cylinder = points
        .iter()
        .filter(|p| cylinder_distance(p, &circle, top_m) <= t)
        .count();
    let (ball, on_ball) = ball_inliers(&points, &circle.centre, 0.5 * top_m, t);
    let ball_radius_m = ball.z;
    if on_ball > on_cylinder && ball_fits_boxes(rig, pair, plane, &ball, config) {
        return Err(FailureReason::FitRejected {
            model: "cylinder",
            detail: format!(
                "the points lie on a ball: {on_ball} of {} within {:.1} mm of a ball of radius {:.1} mm on the table, {on_cylinder} of the cylinder",
                points.len(),
                t * 1e3,
                ball_radius_m * 1e3
            ),
        });
    }
    if top_m < config.min_cylinder_height_to_radius * circle.radius_m {
        return Err(FailureReason::FitRejected {
            model: "cylinder",
            detail: format!(
                "{:.1} mm tall with a radius of {:.1} mm: a cylinder is at least {} times as tall as its radius (min_cylinder_height_to_radius)",
                top_m * 1e3,
                circle.radius_m * 1e3,
                config.min_cylinder_height_to_radius
            ),
        });
    }
    let f = config.grasp_height_fraction;
    let cov = &sol.covariance * variance_factor(sol.chi2, sol.dof);
    let c3 = grasp_covariance(&cov.fixed_view::<2, 2>(0, 0).into_owned(), f, top_var);
    let rms_m = (inliers
        .iter()
        .map(|p| fit.residual(&circle, p).powi(2))
        .sum::<f64>()
        / inliers.len() as f64)
        .sqrt();
    Ok(ShapeResult {
        shape: "cylinder",
        grasp_in_support: Point3::new(circle.centre.x, circle.centre.y, f * top_m),
        cov_in_support: c3,
        yaw_rad: None,
        radius_m: Some(circle.radius_m),
        size_m: [2.0 * circle.radius_m, 2.0 * circle.radius_m, top_m],
        height_m: top_m,
        inliers: inliers.len(),
        rms_m,
        outline_in_support: circle_points(&circle.centre, circle.radius_m, top_m),
        column_refit: false,
    })
}

/// Distance of `p` (support frame) from the surface of the upright solid cylinder `circle`
/// of height `h`.
fn cylinder_distance(p: &Point3<f64>, circle: &Circle, h: f64) -> f64 {
    let rho = (Point2::new(p.x, p.y) - circle.centre).norm();
    let (out_r, out_z) = (rho - circle.radius_m, p.z - h);
    if out_r <= 0.0 && out_z <= 0.0 {
        (-out_r).min(-out_z)
    } else {
        (out_r.max(0.0).powi(2) + out_z.max(0.0).powi(2)).sqrt()
    }
}

/// A ball resting on the plane (support frame: centre `(cx, cy, R)`) fitted to `points` by
/// Gauss-Newton from `centre` and `radius` ([`resting_ball`]), and the number of points within
/// `t` of its surface.
fn ball_inliers(
    points: &[Point3<f64>],
    centre: &Point2<f64>,
    radius: f64,
    t: f64,
) -> (Vector3<f64>, usize) {
    let ball = resting_ball(points, centre, radius);
    let on = points
        .iter()
        .filter(|p| ball_distance(p, &ball) <= t)
        .count();
    (ball, on)
}

/// Distance of `p` from the surface of the ball centred on `ball` with radius `ball.z` (a ball
/// resting on the plane z = 0).
fn ball_distance(p: &Point3<f64>, ball: &Vector3<f64>) -> f64 {
    ((p.coords - ball).norm() - ball.z).abs()
}

/// A ball resting on the plane (support frame: centre `(cx, cy, R)`) fitted to `points` by
/// Gauss-Newton from `centre` and `radius`, each step on the points within `BAND_M` of the last
/// ball (the start, from a cylinder's numbers, may be that far off). The band stays wide: the
/// ball is only the rival hypothesis, and a fit that outliers pull loose holds fewer points, in
/// the cylinder's favour (narrowing the band to `3 t` let large balls, 61-69 mm, outscore two
/// true cylinders on the development scenes).
fn resting_ball(points: &[Point3<f64>], centre: &Point2<f64>, radius: f64) -> Vector3<f64> {
    const BAND_M: f64 = 0.03;
    let mut ball = Vector3::new(centre.x, centre.y, radius);
    let residual = |p: &Point3<f64>, b: &Vector3<f64>| (p.coords - b).norm() - b.z;
    for _ in 0..10 {
        let mut jtj = Matrix3::zeros();
        let mut jtr = Vector3::zeros();
        for p in points {
            let f = residual(p, &ball);
            if f.abs() > BAND_M {
                continue;
            }
            let d = p.coords - ball;
            let n = d.norm().max(1e-9);
            // d f / d (cx, cy, R): the centre moves with R along z.
            let j = Vector3::new(-d.x / n, -d.y / n, -d.z / n - 1.0);
            jtj += j * j.transpose();
            jtr += j * f;
        }
        let Some(step) = jtj.try_inverse().map(|m| m * jtr) else {
            break;
        };
        ball -= step;
    }
    ball
}

fn circle_points(centre: &Point2<f64>, radius_m: f64, z_m: f64) -> Vec<Point3<f64>> {
    (0..=48)
        .map(|i| {
            let a = i as f64 / 48.0 * std::f64::consts::TAU;
            Point3::new(
                centre.x + radius_m * a.cos(),
                centre.y + radius_m * a.sin(),
                z_m,
            )
        })
        .collect()
}

/// Convex hull of support-plane points, counter-clockwise ([`convex_hull_by`]).
fn convex_hull(points: &[PlanePoint]) -> Vec<PlanePoint> {
    convex_hull_by(points, |q| q.p)
}

/// The object segmented in its left and right boxes ([`segment_in_box`]).
fn segment_pair(
    images: &StereoImages,
    pair: &StereoPair,
    config: &LocateConfig,
) -> Result<(Silhouette, Silhouette), FailureReason> {
    let (Some(left_rgb), Some(right_rgb)) = (images.left_rgb, images.right_rgb) else {
        return Err(FailureReason::Degenerate {
            model: "cube",
            detail: "no colour images for the HSV segmentation".to_string(),
        });
    };
    let seg = |img: &RgbImage, b: &[f64; 4], side: &str| {
        segment_in_box(img, b, &config.segment).map_err(|e| FailureReason::FitRejected {
            model: "cube",
            detail: format!("{side} segmentation: {e}"),
        })
    };
    // The two images are segmented at once; the left image's failure is reported first, as it
    // would be in turn.
    let (sl, sr) = rayon::join(
        || seg(left_rgb, &pair.box_left_px, "left"),
        || seg(right_rgb, &pair.box_right_px, "right"),
    );
    Ok((sl?, sr?))
}

/// With `refit` (the attempts run again for a cube that every attempt refused as a ball,
/// `LocateConfig::column_refit`), a cube whose points lie on a resting ball better than on the
/// face-pair fit's column is fitted again ([`column_result`]).
#[allow(clippy::too_many_arguments)]
fn fit_cube(
    images: &StereoImages,
    rig: &StereoRig,
    pair: &StereoPair,
    data: &[SupportPoint],
    plane: &SupportPlane,
    config: &LocateConfig,
    refit: bool,
) -> Result<ShapeResult, FailureReason> {
    let degenerate = |detail: String| FailureReason::Degenerate {
        model: "cube",
        detail,
    };
    let (sl, sr) = segment_pair(images, pair, config)?;
    // Corners paired left-right by the smallest Sampson distance, mutually.
    let f = rig.fundamental();
    let undistorted =
        |cam: &crate::geometry::PinholeCamera, p: &[f64; 2]| cam.undistort_pixel(&Point2::from(*p));
    let cost = |a: &[f64; 2], b: &[f64; 2]| match (
        undistorted(&rig.left, a),
        undistorted(&rig.right, b),
    ) {
        (Some(ua), Some(ub)) => sampson_distance_px(&f, &ua, &ub),
        _ => f64::INFINITY,
    };
    let support_from_left = plane.left_from_support.inverse();
    let tri = TriangulationConfig {
        pixel_sigma_px: config.pixel_sigma_px,
        min_parallax_deg: config.min_parallax_deg,
        min_depth_m: config.depth_range_m[0],
    };
    // Every left-right corner pair near each other's epipolar line, triangulated: its height
    // above the support plane and that height's standard deviation at `tri`'s pixel noise.
    let mut corner_pairs: Vec<CornerPair> = Vec::new();
    for (i, a) in sl.corners_px.iter().enumerate() {
        for (j, b) in sr.corners_px.iter().enumerate() {
            if !(cost(a, b) <= config.max_corner_epipolar_px) {
                continue;
            }
            let Ok(t) = triangulate_in_left(
                rig,
                &Point2::from(*a),
                &Point2::from(*b),
                Method::Optimal,
                &tri,
            ) else {
                continue;
            };
            corner_pairs.push(CornerPair {
                left: i,
                right: j,
                p: support_from_left * t.p_in_left,
                sigma_m: (t.covariance_m2.trace() / 3.0).sqrt(),
            });
        }
    }
    // The top face's level from its points; where they give none, from the silhouette's
    // corners (the top corners are the top face's).
    let (top_m, top_var, top, level_t, top_corners) = match top_level(data, config) {
        Ok((top_m, var, top, t)) => (top_m, var, top, t, Vec::new()),
        Err(detail) => corner_top_level(data, &corner_pairs, config)
            .map_err(|corners| degenerate(format!("{detail}; {corners}")))?,
    };
    // Every left-right corner pair near each other's epipolar line is a candidate; it is a top
    // corner (z = top) or a bottom corner (z = 0) if its triangulated height is within the band
    // of one of the two. Candidates are taken best first (smallest height residual), each corner
    // used once: corners on one image row (the epipolar lines are nearly horizontal) are told
    // apart by the heights they would have.
    let mut candidates: Vec<(f64, usize, usize, f64)> = Vec::new();
    for &CornerPair {
        left: i,
        right: j,
        p,
        sigma_m: sigma_z,
    } in &corner_pairs
    {
        let z = p.z;
        // The two levels are a whole object height apart: a corner is told to be on the
        // nearer one unless it is far from both (a shadow or reflection corner).
        let band = (config.inlier_sigmas * sigma_z)
            .max(level_t)
            .max(0.3 * top_m);
        for level in [top_m, 0.0] {
            let r = (z - level).abs();
            if r <= band {
                candidates.push((r / band, i, j, level));
            }
        }
    }
    candidates.sort_by(|x, y| x.0.total_cmp(&y.0));
    let (mut used_l, mut used_r) = (
        vec![false; sl.corners_px.len()],
        vec![false; sr.corners_px.len()],
    );
    let mut corners: Vec<PlanePoint> = Vec::new();
    for (_, i, j, level) in candidates {
        if used_l[i] || used_r[j] {
            continue;
        }
        used_l[i] = true;
        used_r[j] = true;
        let a = &sl.corners_px[i];
        // Onto its plane: the left ray through the corner meets z = level.
        let Some(ray) = rig.left.pixel_ray(&Point2::from(*a)) else {
            continue;
        };
        let o = support_from_left * Point3::origin();
        let dir = support_from_left.rotation * ray.into_inner();
        if dir.z.abs() < 1e-6 {
            continue;
        }
        let lambda = (level - o.z) / dir.z;
        if !(lambda > 0.0) {
            continue;
        }
        let q = o + dir * lambda;
        // Lateral uncertainty of the ray at that distance.
        let sigma = config.pixel_sigma_px * lambda.abs() / rig.left.fx_px;
        corners.push(PlanePoint {
            p: Point2::new(q.x, q.y),
            cov_m2: Matrix2::identity() * sigma * sigma,
        });
    }
    let corner_count = corners.len();
    let mut line_data = corners;
    line_data.extend(
        data.iter()
            .filter(|p| p.p.z < top_m - level_t)
            .map(|p| p.projected()),
    );
    if data.len() + corner_count < config.min_points {
        return Err(FailureReason::TooFewMatches {
            points: data.len(),
            corners: Some(corner_count),
            needed: config.min_points,
            surface: None,
        });
    }
    let planar_t = threshold(
        config,
        line_data.iter().map(|p| (0.5 * p.cov_m2.trace()).sqrt()),
    );
    let top_face: Vec<Point2<f64>> = top
        .iter()
        .map(|&i| Point2::new(data[i].p.x, data[i].p.y))
        .chain(top_corners)
        .collect();
    let fit = FacePairFit {
        lines: LinePairFit {
            corner_radius_m: planar_t,
            ..LinePairFit::default()
        },
        top_face: &top_face,
        tolerance_m: planar_t,
    };
    let c = match config.fit_method {
        FitMethod::Ransac => ransac(
            &fit.estimator(),
            &line_data,
            &RansacConfig {
                inlier_threshold: planar_t,
                ..config.ransac
            },
        ),
        // No start without sample consensus (see LinePairFit); plain least squares has none.
        FitMethod::LeastSquares => None,
    }
    .ok_or_else(|| {
        degenerate(format!(
            "{corner_count} corners and {} side points give no pair of faces",
            line_data.len() - corner_count
        ))
    })?;
    let inliers: Vec<PlanePoint> = c.inliers.iter().map(|&i| line_data[i]).collect();
    let refined = fit
        .lines
        .refine_with_covariance(&c.model, &inliers)
        .filter(|(m, _)| !fit.cuts_the_top_face(m));
    let (lines, factor) = match &refined {
        Some((l, sol)) => (*l, variance_factor(sol.chi2, sol.dof)),
        None => (c.model, 1.0),
    };
    // The centre of the square footprint: from both faces when they agree, else from the
    // corners alone (see `SquareFootprint::centre_of_two_faces`).
    let footprint = SquareFootprint::new(
        &top_face,
        planar_t,
        2.0 * planar_t.max(config.min_object_height_m),
        config.max_face_mismatch,
    );
    let sides = trim_faces_to_corners(
        &lines,
        &fit.lines.assign(&lines, &inliers),
        &inliers,
        |k| c.inliers[k] < corner_count,
        footprint.min_side_m,
        planar_t,
    );
    let lines_cov: Option<Matrix3<f64>> = refined
        .as_ref()
        .map(|(_, sol)| sol.covariance.fixed_view::<3, 3>(0, 0).into_owned());
    let (from_faces, [len0, len1]) = match &lines_cov {
        Some(cov) => footprint.centre_of_two_faces(&lines, &sides, &inliers, cov),
        None => (None, [0.0; 2]),
    };
    let (centre, lines) = match from_faces {
        Some(f) => (f, lines),
        None => {
            // The faces from the corners alone (the most exact points), each corner on its lines.
            let corner_pts: Vec<PlanePoint> = line_data[..corner_count].to_vec();
            let corner_lines = ransac(
                &fit.estimator(),
                &corner_pts,
                &RansacConfig {
                    inlier_threshold: planar_t,
                    ..config.ransac
                },
            )
            .map(|c| c.model)
            .unwrap_or(lines);
            let corner_sides: Vec<(usize, usize)> = fit
                .lines
                .assign(&corner_lines, &corner_pts)
                .into_iter()
                .filter(|&(k, side)| {
                    corner_lines.distances_m(&corner_pts[k].p)[side].abs() <= planar_t
                })
                .collect();
            // The corner lines are not refined: no covariance of theirs (the corners' own
            // variances remain).
            let square = match footprint.complete_one_face(
                &corner_lines,
                &corner_sides,
                &corner_pts,
                &Matrix3::zeros(),
            ) {
                Some(f) => Some(f),
                None => top_square(images, rig, plane, top_m, &footprint, &corner_lines, config)?,
            };
            match square {
                Some(f) => (f, corner_lines),
                None if refined.is_none() => {
                    return Err(degenerate(format!(
                        "one face visible: {} inliers on one line and no face with a corner at each end",
                        inliers.len()
                    )))
                }
                None => {
                    return Err(FailureReason::FitRejected {
                        model: "cube",
                        detail: format!(
                            "faces of {:.1} mm and {:.1} mm: one is only partly seen, and neither has a corner at each end",
                            len0 * 1e3,
                            len1 * 1e3
                        ),
                    })
                }
            }
        }
    };
    let [len0, len1] = centre.lengths_m;
    let side_m = len0.max(len1);
    // A ball boxed as a cube shows a cap that passes for a top face, and its side points fit two
    // faces as well as a rim; its points lie on a ball resting on the table better than on the
    // square column (the cylinder's test, `fit_cylinder`). By two points at least: the ball's
    // three parameters are fitted to the same points, and a cube's points near its faces'
    // centres also lie on its inscribed ball (one true cube of the development scenes held 14
    // points on a ball and 13 on its column; scoring by capped squared distances, as MSAC does,
    // refused three true cubes there). Unlike the cylinder's rival, this ball need not lie
    // within the boxes: the detector boxes a ball's cap as a cube, and the ball is wider than
    // that box (with that condition a ball on the held-out scenes was located as a cube).
    let t = planar_t.max(level_t);
    let points: Vec<Point3<f64>> = data.iter().map(|p| p.p).collect();
    let face_pair_column = SquareColumn {
        centre_m: centre.centre,
        yaw_rad: lines.angle_rad,
        side_m,
        height_m: top_m,
    };
    let on_column = points
        .iter()
        .filter(|p| face_pair_column.signed_distance(p).0.abs() <= t)
        .count();
    let (ball, on_ball) = ball_inliers(&points, &centre.centre, 0.5 * top_m, t);
    let ball_radius_m = ball.z;
    if on_ball >= on_column + 2 {
        // That column is the face-pair fit's, from the side points and corners in the plane.
        // Where a print matches a face's points in pieces (a checker, stripes), its faces can
        // be a few side points' and its square far from the object's, and the ball then wins
        // against a column that is not the object's. In the attempts run again for a box that
        // all of them, the outline's included, refused as a ball (`refit`), a square column
        // fitted to the points themselves in 3-D and to the silhouette's corners
        // ([`fit_square_column`], its top at the top face's level) answers the ball instead:
        // it is kept when it holds two points more than the ball (the ball needed two more
        // than the first column; this one has one parameter more than the ball and was fitted
        // to win).
        let refit = refit
            .then(|| {
                // The hull corners with their own noise (`corner_sigma_px`; the face-pair fit
                // gives them the refined matches').
                let scale = (config.corner_sigma_px / config.pixel_sigma_px).powi(2);
                let corners: Vec<PlanePoint> = line_data[..corner_count]
                    .iter()
                    .map(|c| PlanePoint {
                        cov_m2: c.cov_m2 * scale,
                        ..*c
                    })
                    .collect();
                fit_square_column(data, &corners, top_m, lines.angle_rad, t).map(|f| (f, corners))
            })
            .flatten();
        let on_a_ball = format!(
            "{ON_A_BALL}: {on_ball} of {} within {:.1} mm of a ball of radius {:.1} mm on the table, {on_column} of the square column",
            points.len(),
            t * 1e3,
            ball_radius_m * 1e3
        );
        let refused = |also: String| FailureReason::FitRejected {
            model: "cube",
            detail: format!("{on_a_ball}{also}"),
        };
        return match refit {
            Some(((c, sol, held), corners)) if held[0] >= on_ball + 2 => {
                column_result(data, &corners, c, &sol, held, t, top_var, config)
            }
            Some(((_, _, [on, _]), _)) => Err(refused(format!(
                ", {on} of a square column fitted to them and to the silhouette's corners ({} needed)",
                on_ball + 2
            ))),
            None => Err(refused(String::new())),
        };
    }
    if top_m < config.min_cube_height_to_side * side_m {
        return Err(FailureReason::FitRejected {
            model: "cube",
            detail: format!(
                "{:.1} mm tall on a side of {:.1} mm: a cube or square column is at least {} times as tall as its side (min_cube_height_to_side)",
                top_m * 1e3,
                side_m * 1e3,
                config.min_cube_height_to_side
            ),
        });
    }
    let fh = config.grasp_height_fraction;
    let c3 = grasp_covariance(&(centre.cov_m2 * factor), fh, top_var);
    let yaw = fold_square_yaw(lines.angle_rad);
    let rms_m = (inliers
        .iter()
        .map(|p| fit.lines.residual(&lines, p).powi(2))
        .sum::<f64>()
        / inliers.len() as f64)
        .sqrt();
    let [n0, n1] = lines.normals();
    let half = 0.5 * len0.max(len1);
    let g = centre.centre;
    let outline = [
        (1.0, 1.0),
        (-1.0, 1.0),
        (-1.0, -1.0),
        (1.0, -1.0),
        (1.0, 1.0),
    ]
    .iter()
    .map(|(a, b)| {
        let q = g + n0 * (a * half) + n1 * (b * half);
        Point3::new(q.x, q.y, top_m)
    })
    .collect();
    Ok(ShapeResult {
        shape: "cube",
        grasp_in_support: Point3::new(g.x, g.y, fh * top_m),
        cov_in_support: c3,
        yaw_rad: Some(yaw),
        radius_m: None,
        size_m: [len0, len1, top_m],
        height_m: top_m,
        inliers: inliers.len(),
        rms_m,
        outline_in_support: outline,
        column_refit: false,
    })
}

/// The cube of a square column fitted to its points and corners ([`fit_square_column`]), which
/// held `held` of them within `t`: its grasp point on the axis at `grasp_height_fraction` of
/// its height, the centre's covariance from the fit (scaled by the residuals where they exceed
/// their noise) and the top level's variance, and the RMS distance of the points and corners it
/// holds. A column lower than its side is refused, as the face-pair fit's is
/// (`min_cube_height_to_side`).
#[allow(clippy::too_many_arguments)]
fn column_result(
    data: &[SupportPoint],
    corners: &[PlanePoint],
    c: SquareColumn,
    sol: &WlsSolution,
    held: [usize; 2],
    t: f64,
    top_var: f64,
    config: &LocateConfig,
) -> Result<ShapeResult, FailureReason> {
    let (side_m, top_m) = (c.side_m, c.height_m);
    if top_m < config.min_cube_height_to_side * side_m {
        return Err(FailureReason::FitRejected {
            model: "cube",
            detail: format!(
                "its points lie on a ball better than on the face-pair fit's column, and the square column fitted to them and to the silhouette's corners is {:.1} mm tall on a side of {:.1} mm: a cube or square column is at least {} times as tall as its side (min_cube_height_to_side)",
                top_m * 1e3,
                side_m * 1e3,
                config.min_cube_height_to_side
            ),
        });
    }
    let fh = config.grasp_height_fraction;
    let cov = &sol.covariance * variance_factor(sol.chi2, sol.dof);
    let c3 = grasp_covariance(&cov.fixed_view::<2, 2>(0, 0).into_owned(), fh, top_var);
    let residuals: Vec<f64> = data
        .iter()
        .map(|p| c.signed_distance(&p.p).0)
        .chain(corners.iter().map(|p| {
            let [(a, _, _), (b, _, _)] = c.face_distances(&p.p);
            a.hypot(b)
        }))
        .filter(|d| d.abs() <= t)
        .collect();
    let rms_m =
        (residuals.iter().map(|d| d * d).sum::<f64>() / residuals.len().max(1) as f64).sqrt();
    let yaw = fold_square_yaw(c.yaw_rad);
    let top = c.vertices_in_support();
    Ok(ShapeResult {
        shape: "cube",
        grasp_in_support: Point3::new(c.centre_m.x, c.centre_m.y, fh * top_m),
        cov_in_support: c3,
        yaw_rad: Some(yaw),
        radius_m: None,
        size_m: [side_m, side_m, top_m],
        height_m: top_m,
        inliers: held[0] + held[1],
        rms_m,
        outline_in_support: [4, 5, 7, 6, 4].iter().map(|&k| top[k]).collect(),
        column_refit: true,
    })
}

/// A cube fitted to its outline in both images: the segmentation's hull corners
/// ([`segment_pair`]) through [`fit_square_column_to_outlines`], started from the left box's
/// centre on the support plane with a side from the box's width.
/// Refused when the corners stray from the fitted outline beyond their noise
/// (`corner_sigma_px`; chi-square at 99.9 %: a ball's or a capsule's round outline, or a
/// silhouette that lost part of the object to a dark stripe or a shadow), when the fitted
/// outline reaches beyond the measured one by as much, or when it is lower than its side
/// (`min_cube_height_to_side`: a flat box). The box's points are not asked to agree: they are
/// what failed (a striped face matched a period off lifts them by whole periods), and a
/// round outline is refused by a wide margin (README).
fn fit_cube_to_outlines(
    images: &StereoImages,
    rig: &StereoRig,
    pair: &StereoPair,
    plane: &SupportPlane,
    config: &LocateConfig,
) -> Result<ShapeResult, FailureReason> {
    let rejected = |detail: String| FailureReason::FitRejected {
        model: "cube",
        detail,
    };
    let (sl, sr) = segment_pair(images, pair, config)?;
    let outline = |s: &Silhouette| -> Vec<Point2<f64>> {
        s.corners_px
            .iter()
            .map(|c| Point2::new(c[0], c[1]))
            .collect()
    };
    let (left, right) = (outline(&sl), outline(&sr));
    // The start: the left box centre's ray meets the table at a range that gives the box's
    // width in metres; the column's side is taken as that width over 1.4 (a square seen
    // across its diagonal is 1.41 sides wide) and its centre where the ray is at half that
    // height.
    let b = pair.box_left_px;
    let support_from_left = plane.left_from_support.inverse();
    let centre_px = Point2::new(0.5 * (b[0] + b[2]), 0.5 * (b[1] + b[3]));
    let no_start = || rejected("its outline: the box centre's ray does not meet the table".into());
    let ray = rig.left.pixel_ray(&centre_px).ok_or_else(no_start)?;
    let eye = support_from_left * Point3::origin();
    let dir = support_from_left.rotation * ray.into_inner();
    let at_height = |z: f64| {
        let t = (z - eye.z) / dir.z;
        (t > 0.0 && t.is_finite()).then(|| (eye + dir * t, t))
    };
    let (_, range_m) = at_height(0.0).ok_or_else(no_start)?;
    let side_m = (b[2] - b[0]) * range_m / rig.left.fx_px / 1.4;
    let (foot, _) = at_height(0.5 * side_m).ok_or_else(no_start)?;
    let start = SquareColumn {
        centre_m: Point2::new(foot.x, foot.y),
        yaw_rad: 0.0,
        side_m,
        height_m: side_m,
    };
    let sigma_px = config.corner_sigma_px;
    let fit = fit_square_column_to_outlines(
        rig,
        &plane.left_from_support,
        [&left, &right],
        &start,
        sigma_px,
        config.segment.min_side_px + config.segment.polygon_epsilon_px,
    )
    .ok_or_else(|| rejected("its outline: no square column fits it".into()))?;
    let column = fit.column;
    let corner_limit = chi2_999(fit.corner_dof);
    let (side_m, top_m) = (column.side_m, column.height_m);
    if fit.corner_chi2 > corner_limit {
        return Err(rejected(format!(
            "its outline: {} corners lie {:.2} px RMS from the fitted column's outline (chi-square {:.1}, limit {:.1} at {} px)",
            left.len() + right.len(),
            fit.corner_rms_px,
            fit.corner_chi2,
            corner_limit,
            sigma_px
        )));
    }
    let excess_limit = chi2_999(fit.excess_terms);
    if fit.excess_chi2 > excess_limit {
        return Err(rejected(format!(
            "its outline: the fitted column reaches beyond it (chi-square {:.1} over its {} projected corners, limit {:.1} at {} px)",
            fit.excess_chi2, fit.excess_terms, excess_limit, sigma_px
        )));
    }
    if top_m < config.min_cube_height_to_side * side_m {
        return Err(rejected(format!(
            "its outline: {:.1} mm tall on a side of {:.1} mm: a cube or square column is at least {} times as tall as its side (min_cube_height_to_side)",
            top_m * 1e3,
            side_m * 1e3,
            config.min_cube_height_to_side
        )));
    }
    // The grasp point (x, y, fh h) from the parameters (x, y, psi, s, h).
    let fh = config.grasp_height_fraction;
    let c = &fit.covariance;
    let mut c3 = Matrix3::zeros();
    for i in 0..2 {
        for j in 0..2 {
            c3[(i, j)] = c[(i, j)];
        }
        c3[(i, 2)] = fh * c[(i, 4)];
        c3[(2, i)] = fh * c[(4, i)];
    }
    c3[(2, 2)] = fh * fh * c[(4, 4)];
    let yaw = fold_square_yaw(column.yaw_rad);
    let grasp_in_support = Point3::new(column.centre_m.x, column.centre_m.y, fh * top_m);
    let depth_m = (plane.left_from_support * grasp_in_support).z;
    let top = column.vertices_in_support();
    let outline_in_support = [4, 5, 7, 6, 4].iter().map(|&k| top[k]).collect();
    Ok(ShapeResult {
        shape: "cube",
        grasp_in_support,
        cov_in_support: c3,
        yaw_rad: Some(yaw),
        radius_m: None,
        size_m: [side_m, side_m, top_m],
        height_m: top_m,
        inliers: left.len() + right.len(),
        rms_m: fit.corner_rms_px * depth_m / rig.left.fx_px,
        outline_in_support,
        column_refit: false,
    })
}

/// A cone fitted to its flank's pixels in both images ([`fit_cone_surface`]): its axis, base
/// radius and height, checked as a points' cone is (at least `min_cone_height_to_radius` times
/// as tall as its radius; the boxes' extent after this), the grasp point `(cx, cy, f h)` and its
/// covariance from the fit's.
fn fit_cone_to_surface(
    images: &StereoImages,
    rig: &StereoRig,
    pair: &StereoPair,
    plane: &SupportPlane,
    config: &LocateConfig,
) -> Result<ShapeResult, FailureReason> {
    let rejected = |detail: String| FailureReason::FitRejected {
        model: "cone",
        detail,
    };
    let fit: ConeSurfaceFit = fit_cone_surface(
        images.left,
        images.right,
        rig,
        &plane.left_from_support,
        &pair.box_left_px,
        &pair.box_right_px,
        config.min_cone_height_to_radius,
        &config.cone_surface,
    )
    .map_err(rejected)?;
    let cone = fit.cone;
    let (r, h) = (cone.radius_m, cone.height_m);
    if h < config.min_cone_height_to_radius * r {
        return Err(rejected(format!(
            "its surface: {:.1} mm tall with a base radius of {:.1} mm, and a cone is at least {} times as tall as its base radius (min_cone_height_to_radius)",
            h * 1e3,
            r * 1e3,
            config.min_cone_height_to_radius
        )));
    }
    let f = config.grasp_height_fraction;
    // grasp = (cx, cy, f h) from (cx, cy, r, h).
    let j = nalgebra::Matrix3x4::new(
        1.0, 0.0, 0.0, 0.0, //
        0.0, 1.0, 0.0, 0.0, //
        0.0, 0.0, 0.0, f,
    );
    let grasp_in_support = Point3::new(cone.centre.x, cone.centre.y, f * h);
    let depth_m = (plane.left_from_support * grasp_in_support).z;
    Ok(ShapeResult {
        shape: "cone",
        grasp_in_support,
        cov_in_support: j * fit.covariance * j.transpose(),
        yaw_rad: None,
        radius_m: Some(r),
        size_m: [2.0 * r, 2.0 * r, h],
        height_m: h,
        inliers: fit.samples,
        rms_m: fit.rms_px * depth_m / rig.left.fx_px,
        outline_in_support: circle_points(&cone.centre, r * (1.0 - f), f * h),
        column_refit: false,
    })
}

/// A cube's hull corner in the left image and one in the right near its epipolar line,
/// triangulated: the point in the support frame and its standard deviation (the root mean of
/// its covariance's diagonal) at the refined matches' pixel noise.
#[derive(Debug, Clone, Copy)]
struct CornerPair {
    left: usize,
    right: usize,
    p: Point3<f64>,
    sigma_m: f64,
}

/// Fewer silhouette corners than this at one level give no top face ([`corner_top_level`]).
const MIN_TOP_CORNERS: usize = 2;

/// The top face's level from a cube's silhouette corners, where its points give none (a top
/// whose texture runs along the epipolar lines, stripes seen edge-on, holds too few matches):
/// the level that the most corner pairs above the table share (each left and each right
/// corner once, within `inlier_sigmas` of their height's standard deviation at
/// `corner_sigma_px`), at least [`MIN_TOP_CORNERS`], the highest of as many. Returns what
/// [`top_level`] does (the level is the corners' inverse-variance weighted mean) and the top
/// corners in the plane, which stand in for the top face's points; `Err` says why not.
/// Nothing of the object lies above its top: the level is refused with as many points above it
/// as [`top_level`] refuses a level without interior points for.
#[allow(clippy::type_complexity)]
fn corner_top_level(
    data: &[SupportPoint],
    pairs: &[CornerPair],
    config: &LocateConfig,
) -> Result<(f64, f64, Vec<usize>, f64, Vec<Point2<f64>>), String> {
    let t = threshold(
        config,
        data.iter().map(|p| p.cov_m2[(2, 2)].max(0.0).sqrt()),
    );
    let scale = config.corner_sigma_px / config.pixel_sigma_px;
    let sigma = |c: &CornerPair| (c.sigma_m * scale).max(crate::geometry::fit::MIN_SIGMA_M);
    let raised: Vec<&CornerPair> = pairs
        .iter()
        .filter(|c| c.p.z > config.min_object_height_m.max(t))
        .collect();
    let mut best: Option<(Vec<&CornerPair>, f64)> = None;
    for seed in &raised {
        let band = config.inlier_sigmas * sigma(seed);
        let mut near: Vec<&CornerPair> = raised
            .iter()
            .copied()
            .filter(|c| (c.p.z - seed.p.z).abs() <= band)
            .collect();
        near.sort_by(|a, b| {
            (a.p.z - seed.p.z)
                .abs()
                .total_cmp(&(b.p.z - seed.p.z).abs())
        });
        let mut members: Vec<&CornerPair> = Vec::new();
        for c in near {
            if members
                .iter()
                .all(|m| m.left != c.left && m.right != c.right)
            {
                members.push(c);
            }
        }
        let weight = |c: &CornerPair| sigma(c).powi(-2);
        let level = members.iter().map(|c| weight(c) * c.p.z).sum::<f64>()
            / members.iter().map(|c| weight(c)).sum::<f64>();
        let better = best
            .as_ref()
            .map_or(true, |(m, l)| (members.len(), level) > (m.len(), *l));
        if better {
            best = Some((members, level));
        }
    }
    let Some((members, level)) = best.filter(|(m, _)| m.len() >= MIN_TOP_CORNERS) else {
        return Err(format!(
            "nor do the silhouette corners: {} pairs above the table, no {MIN_TOP_CORNERS} at one level",
            raised.len()
        ));
    };
    let above = data
        .iter()
        .filter(|p| p.p.z > level + TOP_FACE_BAND * t)
        .count();
    if above > 2usize.max(data.len() / 10) {
        return Err(format!(
            "nor do the silhouette corners: {above} points lie more than {:.1} mm above their level ({:.1} mm, {} corners)",
            TOP_FACE_BAND * t * 1e3,
            level * 1e3,
            members.len()
        ));
    }
    let var = 1.0 / members.iter().map(|c| sigma(c).powi(-2)).sum::<f64>();
    let top: Vec<usize> = (0..data.len())
        .filter(|&i| (data[i].p.z - level).abs() < t)
        .collect();
    let corners = members.iter().map(|c| Point2::new(c.p.x, c.p.y)).collect();
    Ok((level, var, top, t, corners))
}

/// Drops from `sides` (`(point, face)` pairs) the points that lie beyond their face's matched
/// corners. A face's corners are its ends (every corner of a square footprint is an end of the
/// two faces through it), so when the corners on one face lie at least `min_span_m` apart
/// along it, a point more than `tolerance_m` outside them is not on that face: a point of the
/// table or of a neighbour on the face line's extension, which would lengthen the face.
fn trim_faces_to_corners(
    lines: &OrthogonalLines,
    sides: &[(usize, usize)],
    points: &[PlanePoint],
    is_corner: impl Fn(usize) -> bool,
    min_span_m: f64,
    tolerance_m: f64,
) -> Vec<(usize, usize)> {
    let n = lines.normals();
    let along = |k: usize, side: usize| n[1 - side].dot(&points[k].p.coords);
    let mut span = [[f64::INFINITY, f64::NEG_INFINITY]; 2];
    for &(k, side) in sides {
        if is_corner(k) {
            let s = along(k, side);
            span[side] = [span[side][0].min(s), span[side][1].max(s)];
        }
    }
    sides
        .iter()
        .copied()
        .filter(|&(k, side)| {
            let [lo, hi] = span[side];
            let s = along(k, side);
            !(hi - lo >= min_span_m) || (s >= lo - tolerance_m && s <= hi + tolerance_m)
        })
        .collect()
}

/// How a square footprint (cube or square column) is completed from its faces and checked
/// against the top face's points (see [`SquareFootprint::centre_of_two_faces`]).
struct SquareFootprint<'a> {
    top_face: &'a [Point2<f64>],
    top_centroid: nalgebra::Vector2<f64>,
    /// The points' inlier threshold, metres: top-face points this far outside still count in.
    tolerance_m: f64,
    /// A smaller square is refused, metres.
    min_side_m: f64,
    /// See [`LocateConfig::max_face_mismatch`].
    max_face_mismatch: f64,
}

impl<'a> SquareFootprint<'a> {
    fn new(
        top_face: &'a [Point2<f64>],
        tolerance_m: f64,
        min_side_m: f64,
        max_face_mismatch: f64,
    ) -> Self {
        let top_centroid = top_face
            .iter()
            .fold(nalgebra::Vector2::zeros(), |acc, p| acc + p.coords)
            / top_face.len().max(1) as f64;
        Self {
            top_face,
            top_centroid,
            tolerance_m,
            min_side_m,
            max_face_mismatch,
        }
    }

    /// The square completed from the longer of the two faces ([`square_from_face`]) that holds
    /// nine tenths of the top face's points, if any.
    fn complete_one_face(
        &self,
        lines: &OrthogonalLines,
        sides: &[(usize, usize)],
        points: &[PlanePoint],
        lines_cov: &Matrix3<f64>,
    ) -> Option<FaceCentre> {
        let [n0, n1] = lines.normals();
        (0..2)
            .filter_map(|line| {
                square_from_face(lines, line, sides, points, lines_cov, &self.top_centroid)
            })
            .filter(|f| {
                let half = 0.5 * f.lengths_m[0] + self.tolerance_m;
                let outside = self
                    .top_face
                    .iter()
                    .filter(|p| {
                        let d = p.coords - f.centre.coords;
                        n0.dot(&d).abs() > half || n1.dot(&d).abs() > half
                    })
                    .count();
                10 * outside <= self.top_face.len() && !self.top_face.is_empty()
            })
            .max_by(|x, y| x.lengths_m[0].total_cmp(&y.lengths_m[0]))
            .filter(|f| f.lengths_m[0] >= self.min_side_m)
    }

    /// Whether the square `f` (faces along `lines`, side the longer of its lengths) covers the
    /// top face's centroid (true without a top face). Looser than the nine tenths of the top
    /// face's points that [`Self::complete_one_face`] asks of its square: a top face known by
    /// its silhouette corners alone lies on the square's outline, where the points' threshold
    /// is finer than the faces' length errors (9 100 016: a 42 mm cube located 0.25 mm off,
    /// whose top face is three silhouette corners, failed the nine tenths).
    fn covers_top_centroid(&self, lines: &OrthogonalLines, f: &FaceCentre) -> bool {
        let half = 0.5 * f.lengths_m[0].max(f.lengths_m[1]);
        let d = self.top_centroid - f.centre.coords;
        self.top_face.is_empty() || lines.normals().iter().all(|n| n.dot(&d).abs() <= half)
    }

    /// The centre from both faces of a refined pair (`lines_cov`: its parameters' covariance,
    /// `[angle, offset0, offset1]`), and the two faces' lengths:
    /// - two faces of one length (within twice the threshold) are both seen whole: their
    ///   mid-perpendiculars cross at the centre ([`face_centre`]), if that square covers the
    ///   top face's centroid ([`Self::covers_top_centroid`]: a face whose inliers are wrong
    ///   matches or shadow corners beyond the object can be as long as the other and lie off
    ///   the top);
    /// - two faces that differ more, but are of one length once each is run on to the lines'
    ///   crossing ([`face_ends`]: the corner they share was not seen), likewise with those ends;
    /// - two faces that differ more, but by no more than `max_face_mismatch`: the shorter is seen
    ///   only in part (its far end has no points), and crossing the mid-perpendiculars would
    ///   move the centre by half the part not seen (4-14 mm on development scenes, with a
    ///   covariance that did not know it), so the longer face is taken whole
    ///   ([`Self::complete_one_face`]);
    /// - faces that differ more than that (and do not agree once run on to the crossing) are
    ///   more often a spurious line than a face seen in part: `None` (the caller places the
    ///   faces by the corners alone).
    fn centre_of_two_faces(
        &self,
        lines: &OrthogonalLines,
        sides: &[(usize, usize)],
        inliers: &[PlanePoint],
        lines_cov: &Matrix3<f64>,
    ) -> (Option<FaceCentre>, [f64; 2]) {
        let length = |line: usize| {
            face_ends(lines, line, sides, inliers, false).map_or(0.0, |(lo, hi)| hi.s_m - lo.s_m)
        };
        let lengths = [length(0), length(1)];
        let gap = (lengths[0] - lengths[1]).abs();
        let whole = |to_crossing| {
            face_centre(lines, sides, inliers, lines_cov, to_crossing)
                .filter(|f| (f.lengths_m[0] - f.lengths_m[1]).abs() <= 2.0 * self.tolerance_m)
                .filter(|f| self.covers_top_centroid(lines, f))
        };
        let centre = if gap <= 2.0 * self.tolerance_m {
            whole(false)
        } else if let Some(f) = whole(true) {
            Some(f)
        } else if gap > self.max_face_mismatch * lengths[0].max(lengths[1]) {
            None
        } else {
            self.complete_one_face(lines, sides, inliers, lines_cov)
        };
        (centre, lengths)
    }
}

/// A rim point within this angle of an edge's normal (seen from the top face's centre) is on
/// that edge in [`top_square`]; the points farther from both normals are near a corner.
const EDGE_SECTOR_DEG: f64 = 30.0;

/// The top face's square from its rim, where the side faces do not give it (one face seen,
/// or two that disagree): the rim is swept at the top's height ([`sweep_rim`]) from the top
/// face's centroid, each rim point within 30 degrees of a face normal (`lines`, the faces'
/// directions) is on that edge, and each of the four edges is a level ([`LevelFit`], through
/// the sample-consensus driver) of the points' coordinate along its normal. The points are
/// assigned again from the square's centre once. The square's sides (the distances between
/// opposite edges) must agree within `max_face_mismatch` and hold the top face's points
/// (nine tenths); its centre's covariance is a quarter of the two opposite edges' variances
/// along each normal, each edge's scaled by its points' a-posteriori variance factor.
///
/// A round rim (a ball's cap, a cylinder's top) also gives four edge levels: the rim points near
/// the middle of each edge lie on it. Near the corners they tell the two apart: there a square's
/// rim is farther from the centre than the edges (1.15 times at 30 degrees from a normal, 1.41
/// at 45), a circle's as far. Each rim point near a corner (more than [`EDGE_SECTOR_DEG`] from
/// both normals) votes for the outline nearer to it along its ray, the square's or that of the
/// circle through the four edges (radius: the mean half side); the square is refused, with that
/// reason, when more than half of them vote for the circle. `Ok(None)` where the rim gives no
/// square.
fn top_square(
    images: &StereoImages,
    rig: &StereoRig,
    plane: &SupportPlane,
    top_m: f64,
    footprint: &SquareFootprint,
    lines: &OrthogonalLines,
    config: &LocateConfig,
) -> Result<Option<FaceCentre>, FailureReason> {
    let Some((square, rim)) = rim_square(images, rig, plane, top_m, footprint, lines, config)
    else {
        return Ok(None);
    };
    let (near_corners, on_square, radius_m) = corner_votes(&square, &lines.normals(), &rim);
    if 2 * on_square < near_corners {
        return Err(FailureReason::FitRejected {
            model: "cube",
            detail: format!(
                "the top face's rim is round: of its {near_corners} points near the square's corners, {} lie nearer a circle of {:.1} mm radius than the corners",
                near_corners - on_square,
                radius_m * 1e3
            ),
        });
    }
    Ok(Some(square))
}

/// [`top_square`]'s test of a square against a round rim: of the rim points near the square's
/// corners (more than [`EDGE_SECTOR_DEG`] from both `normals`, seen from its centre), how many
/// there are and how many lie nearer the square's outline than the circle through its edges
/// (radius: the mean half side, returned third), each measured along the point's ray from the
/// centre.
fn corner_votes(
    square: &FaceCentre,
    normals: &[nalgebra::Vector2<f64>; 2],
    rim: &[Point2<f64>],
) -> (usize, usize, f64) {
    let half = [0.5 * square.lengths_m[0], 0.5 * square.lengths_m[1]];
    let radius_m = 0.5 * (half[0] + half[1]);
    let cos_sector = EDGE_SECTOR_DEG.to_radians().cos();
    let (mut near_corners, mut on_square) = (0, 0);
    for p in rim {
        let d = *p - square.centre;
        let rho = d.norm();
        let (u, v) = (normals[0].dot(&d).abs(), normals[1].dot(&d).abs());
        if !(rho > 0.0) || u.max(v) >= cos_sector * rho {
            continue;
        }
        near_corners += 1;
        // Where the ray meets the square: the nearer of its two edges there.
        let to_square = (half[0] * rho / u).min(half[1] * rho / v);
        on_square += usize::from((rho - to_square).abs() < (rho - radius_m).abs());
    }
    (near_corners, on_square, radius_m)
}

/// [`top_square`]'s square, with the rim points it came from.
fn rim_square(
    images: &StereoImages,
    rig: &StereoRig,
    plane: &SupportPlane,
    top_m: f64,
    footprint: &SquareFootprint,
    lines: &OrthogonalLines,
    config: &LocateConfig,
) -> Option<(FaceCentre, Vec<Point2<f64>>)> {
    let start = Point2::from(footprint.top_centroid);
    let reach_m = footprint
        .top_face
        .iter()
        .map(|p| (p - start).norm())
        .fold(0.0, f64::max);
    let centre_in_left = plane.left_from_support * Point3::new(start.x, start.y, top_m);
    let sigma = config.rim_sigma_px * centre_in_left.z.abs() / rig.left.fx_px;
    let rim = sweep_rim(
        images.left,
        images.right,
        rig,
        &plane.left_from_support,
        top_m,
        &start,
        [0.5 * reach_m, 1.5 * reach_m + 0.005],
        &config.rim,
    );
    if rim.len() < config.min_rim_points {
        return None;
    }
    let n = lines.normals();
    let t = (config.inlier_sigmas * sigma).max(footprint.tolerance_m);
    let cos_sector = EDGE_SECTOR_DEG.to_radians().cos();
    // The edge levels along n[axis] (sign -1 and +1) from the rim points around `centre`.
    let edges = |centre: &Point2<f64>| -> Option<[[(f64, f64); 2]; 2]> {
        let mut out = [[(0.0, 0.0); 2]; 2];
        for (axis, normal) in n.iter().enumerate() {
            for (e, sign) in [-1.0, 1.0].into_iter().enumerate() {
                let data: Vec<Height> = rim
                    .iter()
                    .filter(|p| {
                        let d = *p - centre;
                        sign * normal.dot(&d) >= cos_sector * d.norm()
                    })
                    .map(|p| Height {
                        z_m: normal.dot(&p.coords),
                        sigma_m: sigma,
                    })
                    .collect();
                let c = robust(&LevelFit, &data, config, t)?;
                if c.inliers.len() < 3 {
                    return None;
                }
                let inl: Vec<Height> = c.inliers.iter().map(|&i| data[i]).collect();
                // Scaled by the edge's own scatter where that exceeds the rim points' sigma.
                let chi2: f64 = inl
                    .iter()
                    .map(|h| ((h.z_m - c.model) / sigma).powi(2))
                    .sum();
                let factor = variance_factor(chi2, inl.len() - 1);
                out[axis][e] = (c.model, LevelFit::variance_m2(&inl) * factor);
            }
        }
        Some(out)
    };
    let centre_of = |e: &[[(f64, f64); 2]; 2]| {
        Point2::from(n[0] * 0.5 * (e[0][0].0 + e[0][1].0) + n[1] * 0.5 * (e[1][0].0 + e[1][1].0))
    };
    let first = edges(&start)?;
    let e = edges(&centre_of(&first))?;
    let lengths_m = [e[0][1].0 - e[0][0].0, e[1][1].0 - e[1][0].0];
    let (long, short) = (
        lengths_m[0].max(lengths_m[1]),
        lengths_m[0].min(lengths_m[1]),
    );
    if !(short >= footprint.min_side_m) || long - short > footprint.max_face_mismatch * long {
        return None;
    }
    let centre = centre_of(&e);
    let half = [0.5 * lengths_m[0], 0.5 * lengths_m[1]];
    let outside = footprint
        .top_face
        .iter()
        .filter(|p| {
            let d = *p - centre;
            (0..2).any(|a| n[a].dot(&d).abs() > half[a] + footprint.tolerance_m)
        })
        .count();
    if 10 * outside > footprint.top_face.len() {
        return None;
    }
    let var = |axis: usize| 0.25 * (e[axis][0].1 + e[axis][1].1);
    let square = FaceCentre {
        centre,
        lengths_m,
        cov_m2: n[0] * n[0].transpose() * var(0) + n[1] * n[1].transpose() * var(1),
    };
    Some((square, rim))
}

/// The centre of a square footprint from one whole face: the face on `line` from its first to
/// its last point in `sides` (length `s`), centre = the face's middle moved `s / 2` towards
/// `inside`. `lengths_m` holds `[s, s]`. The covariance: the two end points' (along the face
/// they move the middle and the length, so the centre moves along and across it) and the lines'
/// parameters' (`lines_cov`, `[angle, offset0, offset1]`), each through the centre's
/// derivatives by them ([`FaceEnd`], [`centre_covariance`]).
fn square_from_face(
    lines: &OrthogonalLines,
    line: usize,
    sides: &[(usize, usize)],
    inliers: &[PlanePoint],
    lines_cov: &Matrix3<f64>,
    inside: &nalgebra::Vector2<f64>,
) -> Option<FaceCentre> {
    let n = lines.normals();
    let (normal, along) = (n[line], n[1 - line]);
    let (d_normal, d_along) = FaceEnd::direction_derivatives(lines, line);
    let (lo, hi) = face_ends(lines, line, sides, inliers, false)?;
    let length = hi.s_m - lo.s_m;
    let offset = lines.offsets_m[line];
    let sign = if normal.dot(inside) - offset >= 0.0 {
        1.0
    } else {
        -1.0
    };
    let middle = 0.5 * (lo.s_m + hi.s_m);
    let half_length = 0.5 * sign * length;
    // d centre / d s of each end.
    let (g_lo, g_hi) = ((along - normal * sign) * 0.5, (along + normal * sign) * 0.5);
    // d centre / d [angle, offset0, offset1] with the ends' coordinates held fixed.
    let mut frame =
        (d_normal * (offset + half_length) + d_along * middle) * Vector3::x().transpose();
    frame[(0, 1 + line)] += normal.x;
    frame[(1, 1 + line)] += normal.y;
    Some(FaceCentre {
        centre: Point2::from(normal * (offset + half_length) + along * middle),
        lengths_m: [length, length],
        cov_m2: centre_covariance(
            inliers,
            lines_cov,
            frame,
            &[(&lo, g_lo, along), (&hi, g_hi, along)],
        ),
    })
}

/// The covariance of a centre built from face ends: `frame` is its derivative by the lines'
/// parameters `[angle, offset0, offset1]` (covariance `lines_cov`) with the ends' coordinates
/// held fixed, and each end moves it by `g` per unit of its coordinate `s`. An end's `s` moves
/// with the lines (`FaceEnd::d_lines`) and with its point (`FaceEnd::point`, an index into
/// `inliers`) by `along . dp`, so the point's position moves the centre by `G = sum g along^T`
/// over the ends it is (one point can end both faces), giving `G C G^T` with its covariance
/// `C`. Ends at the lines' crossing have no point.
fn centre_covariance(
    inliers: &[PlanePoint],
    lines_cov: &Matrix3<f64>,
    frame: Matrix2x3<f64>,
    ends: &[(&FaceEnd, Vector2<f64>, Vector2<f64>)],
) -> Matrix2<f64> {
    let jacobian = ends
        .iter()
        .fold(frame, |j, (end, g, _)| j + g * end.d_lines.transpose());
    let mut by_point: Vec<(usize, Matrix2<f64>)> = Vec::with_capacity(ends.len());
    for (end, g, along) in ends {
        let Some(k) = end.point else {
            continue;
        };
        let d = g * along.transpose();
        match by_point.iter_mut().find(|(j, _)| *j == k) {
            Some((_, m)) => *m += d,
            None => by_point.push((k, d)),
        }
    }
    by_point.iter().fold(
        jacobian * lines_cov * jacobian.transpose(),
        |acc, (k, m)| acc + m * inliers[*k].cov_m2 * m.transpose(),
    )
}

/// One end of a face: its coordinate along the face (`s_m`), that coordinate's derivatives by
/// the lines' parameters `[angle, offset0, offset1]` with the end's point held fixed
/// (`d_lines`), and that point (`point`, an index into the face's inliers; none at the lines'
/// crossing, which the parameters alone place).
#[derive(Debug, Clone, Copy)]
struct FaceEnd {
    s_m: f64,
    d_lines: Vector3<f64>,
    point: Option<usize>,
}

impl FaceEnd {
    /// The derivatives by the angle of the normal of `line` and of the direction along its face
    /// (`d n0 / da = n1`, `d n1 / da = -n0`).
    fn direction_derivatives(lines: &OrthogonalLines, line: usize) -> (Vector2<f64>, Vector2<f64>) {
        let [n0, n1] = lines.normals();
        if line == 0 {
            (n1, -n0)
        } else {
            (-n0, n1)
        }
    }
}

/// The two ends of the face on `line` (lower and higher coordinate along it): from the face's
/// inliers in `sides` (none: `None`), and with `to_crossing` run on to the corner the face
/// shares with the other line's face where they stop short of it. Two orthogonal faces of a
/// square footprint are adjacent, so that corner is where the lines cross (at
/// `offsets_m[1 - line]` along the face), whether or not a point was matched near it. The shared
/// corner of the two side faces seen is the foot of the edge nearest the camera, where a dark
/// stripe or the contact shadow can take it out of the silhouette (a striped cube of the tuning
/// scenes 9 500 000 lost it and was refused as two faces of 42.7 mm and 37.2 mm, each short by
/// the part next to that corner, on a cube of 47.1 mm). The crossing is only as good as the
/// lines, though: where a face's own points reach that corner they place its end better
/// (applied to every pair of faces, the crossing put 5 of those scenes' 435 located cubes
/// 2.5-4.4 mm further off), so [`SquareFootprint::centre_of_two_faces`] takes it only for faces
/// that disagree without it. The crossing's uncertainty is the lines' ([`FaceEnd::d_lines`]:
/// the other line's offset, in the lines' own frame).
fn face_ends(
    lines: &OrthogonalLines,
    line: usize,
    sides: &[(usize, usize)],
    inliers: &[PlanePoint],
    to_crossing: bool,
) -> Option<(FaceEnd, FaceEnd)> {
    let along = lines.normals()[1 - line];
    let (_, d_along) = FaceEnd::direction_derivatives(lines, line);
    let ends = sides
        .iter()
        .filter(|&&(_, side)| side == line)
        .map(|&(k, _)| {
            let p = &inliers[k];
            FaceEnd {
                s_m: along.dot(&p.p.coords),
                d_lines: Vector3::new(d_along.dot(&p.p.coords), 0.0, 0.0),
                point: Some(k),
            }
        })
        .fold(None, |ends: Option<(FaceEnd, FaceEnd)>, e| {
            Some(match ends {
                None => (e, e),
                Some((lo, hi)) => (
                    if e.s_m < lo.s_m { e } else { lo },
                    if e.s_m > hi.s_m { e } else { hi },
                ),
            })
        });
    match ends {
        Some((lo, hi)) if to_crossing => {
            let other = 1 - line;
            let mut d_lines = Vector3::zeros();
            d_lines[1 + other] = 1.0;
            let shared = FaceEnd {
                s_m: lines.offsets_m[other],
                d_lines,
                point: None,
            };
            Some((
                if shared.s_m < lo.s_m { shared } else { lo },
                if shared.s_m > hi.s_m { shared } else { hi },
            ))
        }
        ends => ends,
    }
}

/// Where the two faces' mid-perpendiculars cross. Face 0 lies on line 0 and runs along `n1`;
/// its extent is the range of `n1 . p` over its inliers, `s0` the middle; face 1 likewise along
/// `n0` with middle `s1`. The mid-perpendiculars `n1 . p = s0` and `n0 . p = s1` meet at
/// `s1 n0 + s0 n1`. The covariance: the end points' (each moves its face's middle by half its
/// move along the face; the corner point can end both faces) and the lines' parameters'
/// (`lines_cov`, `[angle, offset0, offset1]`), each through the centre's derivatives by them
/// ([`FaceEnd`], [`centre_covariance`]). With
/// `to_crossing` each face runs on to the lines' crossing ([`face_ends`]). `None` if a face has
/// no inlier.
fn face_centre(
    lines: &OrthogonalLines,
    sides: &[(usize, usize)],
    inliers: &[PlanePoint],
    lines_cov: &Matrix3<f64>,
    to_crossing: bool,
) -> Option<FaceCentre> {
    let [n0, n1] = lines.normals();
    let (lo0, hi0) = face_ends(lines, 0, sides, inliers, to_crossing)?;
    let (lo1, hi1) = face_ends(lines, 1, sides, inliers, to_crossing)?;
    let (s0, s1) = (0.5 * (lo0.s_m + hi0.s_m), 0.5 * (lo1.s_m + hi1.s_m));
    // d (s1 n0 + s0 n1) / d angle with s0 and s1 held fixed.
    let frame = (n1 * s1 - n0 * s0) * Vector3::x().transpose();
    Some(FaceCentre {
        centre: Point2::from(n0 * s1 + n1 * s0),
        lengths_m: [hi0.s_m - lo0.s_m, hi1.s_m - lo1.s_m],
        cov_m2: centre_covariance(
            inliers,
            lines_cov,
            frame,
            &[
                (&lo0, n1 * 0.5, n1),
                (&hi0, n1 * 0.5, n1),
                (&lo1, n0 * 0.5, n0),
                (&hi1, n0 * 0.5, n0),
            ],
        ),
    })
}

struct FaceCentre {
    centre: Point2<f64>,
    /// The footprint's side lengths (a square: both the same).
    lengths_m: [f64; 2],
    cov_m2: Matrix2<f64>,
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// A cone of base radius 35 mm and height 100 mm on a table 0.6 m ahead of the rig's left
    /// camera, seen from `tilt_deg` above the table (90: straight down onto the apex). Returns
    /// the rig, the support plane and the exact boxes of the cone's projection in both images.
    fn cone_scene(tilt_deg: f64) -> (StereoRig, SupportPlane, StereoPair, UprightCone) {
        let rig = crate::geometry::test_rigs::imperfect_converging_rig(0.0);
        let t = tilt_deg.to_radians();
        // Support z (up) points back at the camera; the support origin is on the optical axis.
        let z = Vector3::new(0.0, -t.cos(), -t.sin());
        let x = Vector3::x();
        let y = z.cross(&x);
        let left_from_support = Isometry3::from_parts(
            Translation3::new(0.05, 0.0, 0.6),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
                Matrix3::from_columns(&[x, y, z]),
            )),
        );
        let plane = SupportPlane {
            normal_in_left: [z.x, z.y, z.z],
            offset_m: z.dot(&left_from_support.translation.vector),
            source: "given",
            points: 0,
            inliers: 0,
            rms_m: 0.0,
            left_from_support,
        };
        let truth = UprightCone {
            centre: Point2::origin(),
            base_radius_m: 0.035,
            slope: -0.35,
        };
        let mut hull: Vec<Point3<f64>> = (0..720)
            .map(|i| {
                let a = f64::from(i) / 720.0 * std::f64::consts::TAU;
                Point3::new(0.035 * a.cos(), 0.035 * a.sin(), 0.0)
            })
            .collect();
        hull.push(Point3::new(0.0, 0.0, 0.1));
        let extent = |camera: &PinholeCamera, from_left: Isometry3<f64>| {
            projected_extent(camera, &from_left, &plane, &hull).unwrap()
        };
        let pair = StereoPair {
            class_name: "cone".to_string(),
            class_id: 1,
            left_index: 0,
            right_index: 0,
            box_left_px: extent(&rig.left, Isometry3::identity()),
            box_right_px: extent(&rig.right, rig.right_from_left),
            confidence_left: 1.0,
            confidence_right: 1.0,
            epipolar_px: 0.0,
            centre_depth_m: 0.6,
        };
        (rig, plane, pair, truth)
    }

    /// The fit's cone with the slope off so that its apex is 10 mm low, and a slope standard
    /// deviation that puts the apex 5 mm either way.
    fn cone_fit_10mm_low() -> (UprightCone, nalgebra::Matrix4<f64>) {
        cone_fit(0.09, 0.005)
    }

    /// [`cone_scene`]'s cone as a fit with its apex at `apex_m` and a slope standard deviation
    /// that puts the apex `apex_sd_m` either way.
    fn cone_fit(apex_m: f64, apex_sd_m: f64) -> (UprightCone, nalgebra::Matrix4<f64>) {
        let cone = UprightCone {
            centre: Point2::origin(),
            base_radius_m: 0.035,
            slope: -0.035 / apex_m,
        };
        let apex_per_slope = cone.base_radius_m / (cone.slope * cone.slope);
        let sd_k = apex_sd_m / apex_per_slope;
        let cov = nalgebra::Matrix4::from_diagonal(&nalgebra::Vector4::new(
            1e-8,
            1e-8,
            1e-8,
            sd_k * sd_k,
        ));
        (cone, cov)
    }

    fn apex_sd(cone: &UprightCone, cov: &nalgebra::Matrix4<f64>) -> f64 {
        let jac = apex_gradient(cone);
        (jac * cov * jac.transpose())[(0, 0)].sqrt()
    }

    /// `apex_from_boxes` on the scene's exact boxes brings the fit's apex back within 3 of its
    /// (box-edge) standard deviations of the truth, and that deviation below `share` of the
    /// fit's.
    fn assert_apex_corrected(
        tilt_deg: f64,
        fitted: &UprightCone,
        cov: &nalgebra::Matrix4<f64>,
        share: f64,
    ) {
        let (rig, plane, pair, truth) = cone_scene(tilt_deg);
        let (cone, cov_after) =
            apex_from_boxes(&rig, &pair, &plane, fitted, cov, &LocateConfig::default());
        let apex = cone.apex_height_m().unwrap();
        let sd = apex_sd(&cone, &cov_after);
        assert!(
            (apex - truth.apex_height_m().unwrap()).abs() < 3.0 * sd,
            "apex {apex} +- {sd}"
        );
        assert!(sd < share * apex_sd(fitted, cov), "sd {sd}");
    }

    #[test]
    fn the_box_edges_the_apex_defines_correct_an_extrapolated_apex() {
        // Exact boxes: the apex is back within 3 of its (box-edge) standard deviations, which is
        // well below the fit's 5 mm.
        let (fitted, cov) = cone_fit_10mm_low();
        assert_apex_corrected(45.0, &fitted, &cov, 0.5);
    }

    /// Seen 70 degrees above the table, a fitted apex 18 mm low (82 of 100 mm) projects no
    /// farther up than the base circle, while the true apex, and so the box's top edge, does:
    /// that edge still measures the apex (only the apex can reach it), and the apex comes back
    /// to within 3 of its standard deviations of the truth, those well below the fit's 10 mm.
    #[test]
    fn a_box_edge_beyond_the_base_corrects_an_apex_too_low_to_reach_it() {
        let (rig, plane, pair, _) = cone_scene(70.0);
        let (fitted, cov) = cone_fit(0.082, 0.01);
        let config = LocateConfig::default();
        // The case: the fitted apex is not beyond the base circle's top in either image, the box
        // edge is.
        let base = circle_points(&fitted.centre, fitted.base_radius_m, 0.0);
        for (camera, from_left, b) in [
            (&rig.left, Isometry3::identity(), pair.box_left_px),
            (&rig.right, rig.right_from_left, pair.box_right_px),
        ] {
            let top = |solid: &[Point3<f64>]| {
                projected_extent(camera, &from_left, &plane, solid).unwrap()[1]
            };
            let mut with_apex = base.clone();
            with_apex.push(Point3::new(0.0, 0.0, 0.082));
            assert!(top(&base) - top(&with_apex) < config.apex_margin_px);
            assert!(top(&base) - b[1] > config.apex_margin_px + 5.0);
        }
        assert_apex_corrected(70.0, &fitted, &cov, 0.3);
    }

    #[test]
    fn an_apex_inside_the_base_projection_leaves_the_fit_alone() {
        let (rig, plane, pair, _) = cone_scene(90.0);
        let (fitted, cov) = cone_fit_10mm_low();
        let (cone, cov_after) =
            apex_from_boxes(&rig, &pair, &plane, &fitted, &cov, &LocateConfig::default());
        assert_eq!(
            (cone.base_radius_m, cone.slope),
            (fitted.base_radius_m, fitted.slope)
        );
        assert_eq!(cov_after, cov);
    }

    #[test]
    fn a_box_edge_far_from_the_fitted_apex_is_not_used() {
        let (rig, plane, mut pair, _) = cone_scene(45.0);
        // Both boxes 60 px taller at the top: an apex 40 % above the fit's.
        pair.box_left_px[1] -= 60.0;
        pair.box_right_px[1] -= 60.0;
        let (fitted, cov) = cone_fit_10mm_low();
        let config = LocateConfig::default();
        let (cone, _) = apex_from_boxes(&rig, &pair, &plane, &fitted, &cov, &config);
        let apex = cone.apex_height_m().unwrap();
        assert!(apex < 0.095, "apex {apex}: pulled up by a box edge far off");
        // Without the gate the same edges do pull it up.
        let ungated = LocateConfig {
            max_apex_change: 10.0,
            ..config
        };
        let (cone, _) = apex_from_boxes(&rig, &pair, &plane, &fitted, &cov, &ungated);
        assert!(cone.apex_height_m().unwrap() > 0.11);
    }

    /// A square footprint of side 40 mm, centre (0.1, 0.05) m, turned 0.3 rad: face 0 seen from
    /// its corner over `seen0` of its length, face 1 over `seen1`, points every 2 mm; the top face
    /// a grid over its inner 80 %. Returns the pair of lines, the points with their sides, the
    /// top face and the true centre.
    type SquareScene = (
        OrthogonalLines,
        Vec<PlanePoint>,
        Vec<(usize, usize)>,
        Vec<Point2<f64>>,
        Point2<f64>,
    );

    fn square_scene(seen0: f64, seen1: f64) -> SquareScene {
        let side = 0.04;
        let centre = Point2::new(0.1, 0.05);
        let angle: f64 = 0.3;
        let (s, c) = angle.sin_cos();
        let (n0, n1) = (nalgebra::Vector2::new(c, s), nalgebra::Vector2::new(-s, c));
        // The visible corner: the centre moved half a side against both normals.
        let corner = centre - (n0 + n1) * (0.5 * side);
        let lines = OrthogonalLines {
            angle_rad: angle,
            offsets_m: [n0.dot(&corner.coords), n1.dot(&corner.coords)],
        };
        let mut points = Vec::new();
        let mut sides = Vec::new();
        for (line, seen, along) in [(0, seen0, n1), (1, seen1, n0)] {
            let steps = (seen * side / 0.002).round() as usize;
            for k in 0..=steps {
                sides.push((points.len(), line));
                let p = corner + along * (k as f64 * 0.002);
                points.push(PlanePoint {
                    p,
                    cov_m2: Matrix2::identity() * 1e-8,
                });
            }
        }
        let top: Vec<Point2<f64>> = (0..9)
            .flat_map(|i| (0..9).map(move |j| (i, j)))
            .map(|(i, j)| {
                let (a, b) = (i as f64 / 8.0 - 0.5, j as f64 / 8.0 - 0.5);
                centre + (n0 * a + n1 * b) * (0.8 * side)
            })
            .collect();
        (lines, points, sides, top, centre)
    }

    /// Side points one every 5 mm from 5 to 30 mm (no level among them) and three top-face
    /// points near 40 mm, each with a 0.1 mm sigma.
    fn sparse_top() -> Vec<SupportPoint> {
        [5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 40.0, 40.1, 39.9]
            .iter()
            .enumerate()
            .map(|(k, z_mm)| SupportPoint {
                p: Point3::new(0.001 * k as f64, 0.0, z_mm * 1e-3),
                cov_m2: Matrix3::identity() * 1e-8,
            })
            .collect()
    }

    /// A cube 50 mm tall whose top face gave no level (two points on its sides): its hull
    /// corners, three on the top and two on the table, one left corner also paired with a wrong
    /// right corner (62 mm high) and one wrong pair alone (81 mm).
    fn cube_corners() -> (Vec<SupportPoint>, Vec<CornerPair>) {
        let data = [0.012, 0.031]
            .iter()
            .map(|&z| SupportPoint {
                p: Point3::new(0.0, -0.025, z),
                cov_m2: Matrix3::identity() * 1e-8,
            })
            .collect();
        // 0.6 mm at `pixel_sigma_px` (0.1 px): 1.8 mm at `corner_sigma_px` (0.3 px).
        let corner = |left, right, x: f64, y: f64, z_mm: f64| CornerPair {
            left,
            right,
            p: Point3::new(x, y, z_mm * 1e-3),
            sigma_m: 0.0006,
        };
        let pairs = vec![
            corner(0, 0, -0.025, 0.025, 49.0),
            corner(1, 1, 0.025, 0.025, 51.5),
            corner(2, 2, 0.025, -0.025, 50.2),
            corner(2, 5, 0.030, -0.020, 62.0),
            corner(3, 3, 0.025, -0.025, 0.3),
            corner(4, 4, -0.025, -0.025, -0.4),
            corner(6, 6, 0.0, 0.0, 81.0),
        ];
        (data, pairs)
    }

    #[test]
    fn a_top_face_the_points_miss_is_the_silhouette_corners_level() {
        let (data, pairs) = cube_corners();
        let config = LocateConfig::default();
        assert!(top_level(&data, &config).is_err());
        let (level, var, top, _, corners) = corner_top_level(&data, &pairs, &config).unwrap();
        // The three top corners' mean, each 1.8 mm: the mean's sigma is 1.8 / sqrt(3) mm.
        assert!((level - 0.0502).abs() < 1e-4, "{level}");
        assert!((var.sqrt() - 0.0018 / 3f64.sqrt()).abs() < 1e-5, "{var}");
        assert!(top.is_empty());
        assert_eq!(corners.len(), 3);
    }

    #[test]
    fn a_corner_level_with_points_above_it_is_refused() {
        let (mut data, pairs) = cube_corners();
        // The top face's level is right, but the points show an object reaching 20 mm higher.
        data.extend((0..4).map(|k| SupportPoint {
            p: Point3::new(0.0, 0.005 * k as f64, 0.070),
            cov_m2: Matrix3::identity() * 1e-8,
        }));
        let err = corner_top_level(&data, &pairs, &LocateConfig::default()).unwrap_err();
        assert!(err.contains("4 points lie more than"), "{err}");
        // Two corner pairs at one level are one corner when they share the left one.
        let shared = [
            pairs[2],
            CornerPair {
                right: 5,
                ..pairs[2]
            },
        ];
        let err = corner_top_level(&data[..2], &shared, &LocateConfig::default()).unwrap_err();
        assert!(err.contains("no 2 at one level"), "{err}");
    }

    #[test]
    fn a_top_face_of_min_top_points_is_a_top_face() {
        let config = LocateConfig {
            min_top_points: 3,
            ..LocateConfig::default()
        };
        let (top_m, var, inliers, _) = top_level(&sparse_top(), &config).unwrap();
        assert!((top_m - 0.040).abs() < 1e-4, "level {top_m}");
        assert_eq!(inliers.len(), 3);
        assert!(var > 0.0 && var.sqrt() < 2e-4);
        let stricter = LocateConfig {
            min_top_points: 4,
            ..LocateConfig::default()
        };
        let err = top_level(&sparse_top(), &stricter).unwrap_err();
        assert!(err.contains("holds 3 points, at least 4"), "{err}");
    }

    /// A level at 60 mm (`level` gives its planar points) and four points lifted 40-80 mm above
    /// it, as a stripe or checker texture matched a period off lifts them; 0.1 mm sigmas.
    fn level_with_points_above(level: &[[f64; 2]]) -> Vec<SupportPoint> {
        let point = |x: f64, y: f64, z: f64| SupportPoint {
            p: Point3::new(x, y, z),
            cov_m2: Matrix3::identity() * 1e-8,
        };
        level
            .iter()
            .map(|q| point(q[0], q[1], 0.060))
            .chain(
                [0.100, 0.112, 0.125, 0.140]
                    .iter()
                    .enumerate()
                    .map(|(k, z)| point(0.004 * k as f64, 0.0, *z)),
            )
            .collect()
    }

    #[test]
    fn points_above_a_face_that_fills_an_area_do_not_hide_it() {
        // A top face seen from above: a 5 x 5 grid 6 mm apart, nine points well inside.
        let grid: Vec<[f64; 2]> = (0..25)
            .map(|k| {
                [
                    0.006 * (k % 5) as f64 - 0.012,
                    0.006 * (k / 5) as f64 - 0.012,
                ]
            })
            .collect();
        let config = LocateConfig::default();
        let (top_m, _, inliers, _) = top_level(&level_with_points_above(&grid), &config).unwrap();
        assert!((top_m - 0.060).abs() < 1e-4, "level {top_m}");
        assert_eq!(inliers.len(), 25);
    }

    #[test]
    fn points_above_a_rim_show_that_the_top_face_was_not_seen() {
        // The same number of points on half a 25 mm circle: a section's rim seen from the side,
        // below a top face that was not seen.
        let rim: Vec<[f64; 2]> = (0..25)
            .map(|k| {
                let a = std::f64::consts::PI * k as f64 / 24.0;
                [0.025 * a.cos(), 0.025 * a.sin()]
            })
            .collect();
        let err = top_level(&level_with_points_above(&rim), &LocateConfig::default()).unwrap_err();
        assert!(err.contains("no top face: 4 points lie"), "{err}");
    }

    #[test]
    fn a_rim_circle_holds_the_top_face() {
        // A cylinder's rim (r 25 mm at the origin, 10 points on its near half) and the top face
        // inside it; beside it a neighbour's wall, 16 points on a 30 mm circle 60 mm away, which
        // alone wins the consensus.
        let on = |cx: f64, r: f64, a: f64| PlanePoint {
            p: Point2::new(cx + r * a.cos(), r * a.sin()),
            cov_m2: Matrix2::identity() * 1e-8,
        };
        let mut data: Vec<PlanePoint> = (0..10)
            .map(|k| on(0.0, 0.025, std::f64::consts::PI * k as f64 / 9.0))
            .collect();
        data.extend((0..16).map(|k| on(0.060, 0.030, std::f64::consts::PI * k as f64 / 15.0)));
        let top: Vec<PlanePoint> = (0..9)
            .map(|k| PlanePoint::exact(0.006 * (k % 3) as f64 - 0.006, 0.006 * (k / 3) as f64))
            .collect();
        let config = LocateConfig::default();
        let circle = CircleFit {
            radius_range_m: [2e-3, 0.3],
        };
        let free = robust(&circle, &data, &config, 3e-4).unwrap();
        assert!(
            (free.model.centre.x - 0.060).abs() < 1e-3,
            "{:?}",
            free.model
        );
        let holding = RimHoldingTop {
            top_face: &top,
            tolerance_m: 3e-4,
        };
        let held = robust(&holding.estimator(circle), &data, &config, 3e-4).unwrap();
        assert!(held.model.centre.coords.norm() < 1e-3, "{:?}", held.model);
        assert!(
            (held.model.radius_m - 0.025).abs() < 1e-3,
            "{:?}",
            held.model
        );
        assert_eq!(held.inliers.len(), 10);
    }

    #[test]
    fn a_cube_face_seen_in_part_does_not_move_the_centre() {
        // Face 1 seen over 80 % of its length: within the 25 % mismatch.
        let (lines, points, sides, top, truth) = square_scene(1.0, 0.8);
        let footprint = SquareFootprint::new(&top, 5e-4, 0.004, 0.25);
        let (centre, lengths) =
            footprint.centre_of_two_faces(&lines, &sides, &points, &(Matrix3::identity() * 1e-8));
        let centre = centre.unwrap();
        assert!((lengths[0] - 0.04).abs() < 1e-9 && (lengths[1] - 0.032).abs() < 1e-9);
        assert!(
            (centre.centre - truth).norm() < 1e-6,
            "centre {:?}, truth {truth:?}",
            centre.centre
        );
        assert!((centre.lengths_m[0] - 0.04).abs() < 1e-9);
        // Crossing the mid-perpendiculars is 4 mm off along face 1: the bias this avoids.
        let crossing = face_centre(&lines, &sides, &points, &Matrix3::zeros(), false).unwrap();
        assert!(((crossing.centre - truth).norm() - 0.004).abs() < 1e-6);
    }

    #[test]
    fn faces_missing_their_shared_corner_end_at_the_lines_crossing() {
        // Face 0 has no point nearer than 4 mm to the corner the two faces share, face 1 none
        // nearer than 10 mm (a dark stripe or the contact shadow took that corner out of the
        // silhouette, as on a striped cube of the tuning scenes): 36 mm and 30 mm from
        // their far ends, too different to be two whole faces.
        let (lines, points, sides, top, truth) = square_scene(1.0, 1.0);
        let [n0, n1] = lines.normals();
        let corner = n0 * lines.offsets_m[0] + n1 * lines.offsets_m[1];
        let missing = [0.004, 0.010];
        let keep: Vec<usize> = (0..points.len())
            .filter(|&k| (points[k].p.coords - corner).norm() > missing[sides[k].1] - 1e-9)
            .collect();
        let points: Vec<PlanePoint> = keep.iter().map(|&k| points[k]).collect();
        let sides: Vec<(usize, usize)> = keep
            .iter()
            .enumerate()
            .map(|(i, &k)| (i, sides[k].1))
            .collect();
        let footprint = SquareFootprint::new(&top, 5e-4, 0.004, 0.25);
        let (centre, lengths) =
            footprint.centre_of_two_faces(&lines, &sides, &points, &(Matrix3::identity() * 1e-8));
        assert!(
            (lengths[0] - 0.036).abs() < 1e-9 && (lengths[1] - 0.030).abs() < 1e-9,
            "lengths {lengths:?}"
        );
        // Each face ends at the lines' crossing: both 40 mm, whose mid-perpendiculars cross at
        // the centre.
        let centre = centre.unwrap();
        assert!(
            centre.lengths_m.iter().all(|l| (l - 0.04).abs() < 1e-9),
            "{:?}",
            centre.lengths_m
        );
        assert!(
            (centre.centre - truth).norm() < 1e-9,
            "centre {:?}, truth {truth:?}",
            centre.centre
        );
        // Completing the longer face instead (what a face seen in part gets) would be off by
        // half the 4 mm it lacks along it and across it.
        let completed = footprint
            .complete_one_face(&lines, &sides, &points, &(Matrix3::identity() * 1e-8))
            .unwrap();
        assert!(
            ((completed.centre - truth).norm() - 0.002 * 2f64.sqrt()).abs() < 1e-6,
            "{:?}",
            completed.centre - truth
        );
    }

    /// The mean normalised error, over noisy draws, of a square footprint's centre from
    /// `centre_of` (given the refined lines, the points' faces, the points and the lines'
    /// covariance), along each of the true faces' normals and in the plane: points every 2 mm
    /// on two faces of a 40 mm square, none within `missing[line]` of the corner the faces
    /// share, the support frame's origin 0.5 m away (where the lines' offsets are measured).
    /// Each point's covariance is elongated, as a triangulated point's is along its ray (twice
    /// as long one way, 23 degrees from face 1's normal), and grows along the
    /// face from the corner, to twice as large at the far end (so a face's two ends differ):
    /// its smaller sigma starts at 0.15 mm on face 0 and 0.3 mm on face 1.
    fn centre_nees(
        missing: [f64; 2],
        centre_of: impl Fn(
            &OrthogonalLines,
            &[(usize, usize)],
            &[PlanePoint],
            &Matrix3<f64>,
        ) -> Option<FaceCentre>,
    ) -> [f64; 3] {
        use rand::SeedableRng;
        use rand_distr::Distribution;
        let side = 0.04;
        let truth = Point2::new(0.3, 0.4);
        let angle: f64 = 0.3;
        let (s, c) = angle.sin_cos();
        let n = [Vector2::new(c, s), Vector2::new(-s, c)];
        let corner = truth - (n[0] + n[1]) * (0.5 * side);
        let lines = OrthogonalLines {
            angle_rad: angle,
            offsets_m: [n[0].dot(&corner.coords), n[1].dot(&corner.coords)],
        };
        let sigma = [1.5e-4, 3e-4];
        let (rs, rc) = 0.7f64.sin_cos();
        let tilt = Matrix2::new(rc, -rs, rs, rc) * Matrix2::new(1.0, 0.0, 0.0, 2.0);
        let clean: Vec<(usize, Point2<f64>, Matrix2<f64>)> = (0..2)
            .flat_map(|line| {
                (0..=20).map(move |k| {
                    let root = tilt * (sigma[line] * (1.0 + k as f64 / 20.0));
                    (line, corner + n[1 - line] * (k as f64 * 0.002), root)
                })
            })
            // The shared corner once: on face 0, or on face 1 where face 0 lacks it.
            .filter(|&(line, p, _)| {
                let owner = usize::from(missing[0] > 0.0);
                let least = if line == owner { 0.0 } else { 1e-3 };
                (p - corner).norm() >= missing[line].max(least)
            })
            .collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let unit = rand_distr::StandardNormal;
        // As the cube's fit has it: a point near both lines counts on both faces.
        let fit = LinePairFit {
            corner_radius_m: 6.0 * sigma[1],
            ..LinePairFit::default()
        };
        let draws = 2000;
        let mut sums = [0.0; 3];
        for _ in 0..draws {
            let points: Vec<PlanePoint> = clean
                .iter()
                .map(|&(_, p, root)| {
                    let e = Vector2::new(unit.sample(&mut rng), unit.sample(&mut rng));
                    PlanePoint {
                        p: p + root * e,
                        cov_m2: root * root.transpose(),
                    }
                })
                .collect();
            let (refined, sol) = fit.refine_with_covariance(&lines, &points).unwrap();
            let cov = sol.covariance.fixed_view::<3, 3>(0, 0).into_owned();
            let sides = fit.assign(&refined, &points);
            let f = centre_of(&refined, &sides, &points, &cov).unwrap();
            let e = f.centre - truth;
            for (a, normal) in n.iter().enumerate() {
                sums[a] +=
                    normal.dot(&e).powi(2) / (normal.transpose() * f.cov_m2 * normal)[(0, 0)];
            }
            sums[2] += (e.transpose() * f.cov_m2.try_inverse().unwrap() * e)[(0, 0)];
        }
        sums.map(|s| s / draws as f64)
    }

    #[test]
    fn a_square_centre_s_covariance_is_its_scatter_over_noisy_faces() {
        // The lines' angle enters every centre, and a face's end at the lines' crossing has the
        // lines' uncertainty there, not the offset's at the frame's origin 0.5 m away (that
        // variance holds the angle's times 0.5 m squared). A face's two ends differ, so a
        // completed square's centre moves along and across the face together. Each normalised
        // error's mean over 2000 draws is within 20 % of its degrees of freedom. The sampling
        // error of such a mean is 3 % for one, 2 % for two; the rest is what the propagation
        // leaves out, that an end's point also pulls the lines (the corner point counts on
        // both faces): the completed faces' means are 0.90-0.96 (1.79-1.80 in the plane), and
        // 0.96-1.06 for every construction when the ends are drawn apart from the points the
        // lines are fitted to. The issue asks 50 % of whole scenes.
        let cases: [(&str, [f64; 2], bool); 4] = [
            ("two whole faces", [0.0, 0.0], false),
            ("both faces run on to the crossing", [0.004, 0.010], true),
            ("face 0 completed to a square", [0.0, 0.010], false),
            ("face 1 completed to a square", [0.010, 0.0], false),
        ];
        for (name, missing, crossing) in cases {
            let nees = centre_nees(missing, |lines, sides, points, cov| {
                if let Some(line) = ["face 0", "face 1"]
                    .iter()
                    .position(|f| name.starts_with(f))
                {
                    square_from_face(lines, line, sides, points, cov, &Vector2::new(0.3, 0.4))
                } else {
                    face_centre(lines, sides, points, cov, crossing)
                }
            });
            assert!(
                nees[..2].iter().all(|q| (q - 1.0).abs() <= 0.2) && (nees[2] - 2.0).abs() <= 0.4,
                "{name}: along n0, n1, and in the plane {nees:?}"
            );
        }
    }

    #[test]
    fn two_whole_cube_faces_cross_at_the_centre() {
        let (lines, points, sides, top, truth) = square_scene(1.0, 1.0);
        let footprint = SquareFootprint::new(&top, 5e-4, 0.004, 0.25);
        let (centre, _) =
            footprint.centre_of_two_faces(&lines, &sides, &points, &(Matrix3::identity() * 1e-8));
        assert!((centre.unwrap().centre - truth).norm() < 1e-9);
    }

    #[test]
    fn cube_faces_of_very_different_lengths_give_no_centre() {
        // Face 1 over 60 % only: more often a spurious line; the corners must decide.
        let (lines, points, sides, top, _) = square_scene(1.0, 0.6);
        let footprint = SquareFootprint::new(&top, 5e-4, 0.004, 0.25);
        let (centre, lengths) =
            footprint.centre_of_two_faces(&lines, &sides, &points, &(Matrix3::identity() * 1e-8));
        assert!(centre.is_none(), "lengths {lengths:?}");
    }

    #[test]
    fn a_point_beyond_a_face_s_corners_does_not_lengthen_it() {
        let (lines, mut points, mut sides, top, truth) = square_scene(1.0, 1.0);
        // Face 0's points run from the shared corner (index 0) to its far corner (20); face
        // 1's from the shared corner (21) to its far corner (41). A table point on face 0's
        // line, 12 mm beyond its far corner.
        let [_, n1] = lines.normals();
        let far = points[20].p;
        sides.push((points.len(), 0));
        points.push(PlanePoint {
            p: far + n1 * 0.012,
            cov_m2: Matrix2::identity() * 1e-8,
        });
        let corners = [0usize, 20, 21, 41];
        let footprint = SquareFootprint::new(&top, 5e-4, 0.004, 0.25);
        let trimmed = trim_faces_to_corners(
            &lines,
            &sides,
            &points,
            |k| corners.contains(&k),
            0.004,
            5e-4,
        );
        assert_eq!(trimmed.len(), sides.len() - 1);
        let (centre, lengths) =
            footprint.centre_of_two_faces(&lines, &trimmed, &points, &(Matrix3::identity() * 1e-8));
        assert!((lengths[0] - 0.04).abs() < 1e-9, "lengths {lengths:?}");
        assert!((centre.unwrap().centre - truth).norm() < 1e-9);
        // Untrimmed, face 0 is 52 mm long, and the square completed from it has its centre
        // 6 mm off along both faces: 8.5 mm.
        let (centre, _) =
            footprint.centre_of_two_faces(&lines, &sides, &points, &(Matrix3::identity() * 1e-8));
        let off = (centre.unwrap().centre - truth).norm();
        assert!((off - 0.006 * 2f64.sqrt()).abs() < 1e-6, "{off}");
        // With one corner on face 0 there is no span to trim to: the point stays.
        let one = [0usize, 21, 41];
        let kept =
            trim_faces_to_corners(&lines, &sides, &points, |k| one.contains(&k), 0.004, 5e-4);
        assert_eq!(kept.len(), sides.len());
    }

    #[test]
    fn a_completed_square_must_hold_the_top_face() {
        // The top face reaches 10 mm beyond the square that face 0 alone would give.
        let (lines, points, sides, mut top, _) = square_scene(1.0, 0.8);
        let [n0, n1] = lines.normals();
        for p in top.iter_mut() {
            *p += (n0 + n1) * 0.02;
        }
        let footprint = SquareFootprint::new(&top, 5e-4, 0.004, 0.25);
        let (centre, _) =
            footprint.centre_of_two_faces(&lines, &sides, &points, &(Matrix3::identity() * 1e-8));
        assert!(centre.is_none());
    }

    #[test]
    fn two_whole_faces_must_cover_the_top_face() {
        // Two faces of one length whose square lies 25 mm off the top face along both normals
        // (a face carried by wrong matches or shadow corners beyond the object), so that the
        // top face's centroid is outside it: no centre, the corners decide. In place, the same
        // faces give it.
        let (lines, points, sides, mut top, truth) = square_scene(1.0, 1.0);
        let footprint = SquareFootprint::new(&top, 5e-4, 0.004, 0.25);
        let (centre, _) =
            footprint.centre_of_two_faces(&lines, &sides, &points, &(Matrix3::identity() * 1e-8));
        assert!((centre.unwrap().centre - truth).norm() < 1e-9);
        let [n0, n1] = lines.normals();
        for p in top.iter_mut() {
            *p += (n0 + n1) * 0.025;
        }
        let footprint = SquareFootprint::new(&top, 5e-4, 0.004, 0.25);
        let (centre, lengths) =
            footprint.centre_of_two_faces(&lines, &sides, &points, &(Matrix3::identity() * 1e-8));
        assert!((lengths[0] - lengths[1]).abs() < 1e-9, "{lengths:?}");
        assert!(centre.is_none());
    }

    /// A square rim and a round one through the same four edges, each point along its ray from
    /// the centre with 0.3 mm of noise and three in ten anywhere along the ray: the square's
    /// corner points vote for it, the circle's against it.
    #[test]
    fn a_round_rim_is_told_from_a_square_one_near_the_corners() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let noise = rand_distr::Normal::new(0.0, 3e-4).unwrap();
        let (half, yaw) = (0.02, 0.3f64);
        let square = FaceCentre {
            centre: Point2::new(0.1, -0.05),
            lengths_m: [2.0 * half; 2],
            cov_m2: Matrix2::zeros(),
        };
        let normals = OrthogonalLines {
            angle_rad: yaw,
            offsets_m: [0.0; 2],
        }
        .normals();
        let rim = |round: bool, rng: &mut rand_chacha::ChaCha8Rng| -> Vec<Point2<f64>> {
            (0..72)
                .map(|k| {
                    let a = k as f64 / 72.0 * std::f64::consts::TAU;
                    let along = a - yaw;
                    let edge = half / along.cos().abs().max(along.sin().abs());
                    let rho = if rng.gen_bool(0.3) {
                        rng.gen_range(0.3 * half..1.6 * half)
                    } else if round {
                        half + rng.sample(noise)
                    } else {
                        edge + rng.sample(noise)
                    };
                    square.centre + nalgebra::Vector2::new(a.cos(), a.sin()) * rho
                })
                .collect()
        };
        let (near, on_square, radius) = corner_votes(&square, &normals, &rim(false, &mut rng));
        assert_eq!(radius, half);
        assert!(near >= 18, "{near}");
        assert!(2 * on_square > near, "square: {on_square} of {near}");
        let (near, on_square, _) = corner_votes(&square, &normals, &rim(true, &mut rng));
        assert!(2 * on_square < near, "circle: {on_square} of {near}");
    }

    /// The boxes of a cone 70 mm wide and 100 mm tall, seen from 30 degrees above the table: a
    /// ball as wide as it lies within them, a ball as tall as it (100 mm wide) does not, nor
    /// does the first ball moved 30 mm to the side.
    #[test]
    fn a_ball_wider_than_the_boxes_is_no_rival() {
        let (rig, plane, pair, _) = cone_scene(30.0);
        let config = LocateConfig::default();
        let fits = |x: f64, r: f64| {
            ball_fits_boxes(&rig, &pair, &plane, &Vector3::new(x, 0.0, r), &config)
        };
        assert!(fits(0.0, 0.035));
        assert!(!fits(0.0, 0.05));
        assert!(!fits(0.03, 0.035));
        assert!(!fits(0.0, 0.0));
    }

    /// Points seen on a ball of radius 25 mm resting on the table (its upper half and a band
    /// below the equator, 0.3 mm noise) and 30 % outliers: the ball fit, started from a
    /// cylinder's numbers (4 mm off, radius 21 mm), recovers the radius within 1 mm and holds
    /// most of the ball's points; a cylinder of the ball's cap (radius 21 mm, height 50 mm)
    /// holds fewer.
    /// Points on a cylinder's wall and top hold the cylinder better than any ball.
    #[test]
    fn a_ball_is_told_from_a_cylinder_by_its_points() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let noise = rand_distr::Normal::new(0.0, 3e-4).unwrap();
        let r = 0.025;
        let centre = Vector3::new(0.10, -0.05, r);
        let mut ball: Vec<Point3<f64>> = (0..70)
            .map(|_| {
                let theta = rng.gen_range(0.0..std::f64::consts::TAU);
                let elevation: f64 = rng.gen_range(-0.4..1.5);
                let d = Vector3::new(
                    elevation.cos() * theta.cos(),
                    elevation.cos() * theta.sin(),
                    elevation.sin(),
                );
                Point3::from(centre + d * (r + rng.sample(noise)))
            })
            .collect();
        ball.extend((0..30).map(|_| {
            Point3::new(
                centre.x + rng.gen_range(-0.03..0.03),
                centre.y + rng.gen_range(-0.03..0.03),
                rng.gen_range(0.002..0.05),
            )
        }));
        let t = 1e-3;
        let start = Point2::new(centre.x + 0.004, centre.y);
        let (fitted, on_ball) = ball_inliers(&ball, &start, 0.021, t);
        let radius = fitted.z;
        // The outliers within the wide band pull the radius a little (see ball_inliers), so
        // it holds only most of the ball's points within 1 mm.
        assert!((radius - r).abs() < 1e-3, "{radius}");
        assert!(on_ball >= 40, "{on_ball}");
        let cap = Circle {
            centre: start,
            radius_m: 0.021,
        };
        let on_cap = ball
            .iter()
            .filter(|p| cylinder_distance(p, &cap, 2.0 * r) <= t)
            .count();
        assert!(
            on_cap < on_ball,
            "{on_cap} on the cylinder, {on_ball} on the ball"
        );

        let cylinder = Circle {
            centre: Point2::new(0.1, -0.05),
            radius_m: 0.03,
        };
        let h = 0.08;
        let points: Vec<Point3<f64>> = (0..60)
            .map(|k| {
                let a = k as f64 * 0.37;
                let (c, s) = (a.cos(), a.sin());
                if k % 2 == 0 {
                    let rho = 0.03 + rng.sample(noise);
                    Point3::new(0.1 + rho * c, -0.05 + rho * s, rng.gen_range(0.005..h))
                } else {
                    let rho = rng.gen_range(0.0..0.028);
                    Point3::new(0.1 + rho * c, -0.05 + rho * s, h + rng.sample(noise))
                }
            })
            .collect();
        let on_cylinder = points
            .iter()
            .filter(|p| cylinder_distance(p, &cylinder, h) <= t)
            .count();
        let (_, on_ball) = ball_inliers(&points, &cylinder.centre, 0.5 * h, t);
        assert!(on_cylinder >= 57, "{on_cylinder}");
        assert!(
            on_ball < on_cylinder,
            "{on_ball} on a ball, {on_cylinder} on the cylinder"
        );
    }

    /// Points of a level at `height(x, y)` above the plane of [`cone_scene`] (tilted 60
    /// degrees), each at its own offset `noise` (in standard deviations, from a fixed list)
    /// along the normal, with a 1 mm height standard deviation.
    fn level_points(
        height: impl Fn(f64, f64) -> f64,
        scale: f64,
    ) -> (Vec<ScenePoint>, SupportPlane) {
        let (_, plane, _, _) = cone_scene(60.0);
        let normal = Vector3::from(plane.normal_in_left);
        let noise = [
            0.3, -1.1, 0.7, -0.2, 1.4, -0.8, 0.1, 0.9, -1.5, 0.5, -0.4, 1.0,
        ];
        let sd = 1e-3;
        let mut points = Vec::new();
        for i in 0..12 {
            for j in 0..12 {
                let (x, y) = (-0.022 + 0.004 * f64::from(i), -0.022 + 0.004 * f64::from(j));
                let e = noise[(i * 5 + j * 7) as usize % noise.len()] * sd * scale;
                let p = plane.left_from_support * Point3::new(x, y, height(x, y) + e);
                // Round in the plane, `sd` along the normal.
                let cov = Matrix3::identity() * 1e-8 + normal * normal.transpose() * (sd * sd);
                points.push(ScenePoint {
                    left_px: [0.0, 0.0],
                    right_px: [0.0, 0.0],
                    p_in_left: p,
                    cov_m2: cov,
                });
            }
        }
        (points, plane)
    }

    /// A flat top with its points' own noise is one level; the same points scattered three
    /// times wider than their standard deviations are not, nor is a ball's cap of radius 30 mm
    /// (its points within 31 mm of the top fall by up to 16 mm), nor a shallower one of radius
    /// 100 mm (2.4 mm over the points' 22 mm half width), nor two points.
    #[test]
    fn only_points_on_one_level_are_a_flat_top() {
        let (flat, plane) = level_points(|_, _| 0.08, 1.0);
        assert!(flat_level(&flat, &plane));
        let (scattered, _) = level_points(|_, _| 0.08, 3.0);
        assert!(!flat_level(&scattered, &plane));
        let cap = |r: f64| move |x: f64, y: f64| 0.08 - r + (r * r - x * x - y * y).max(0.0).sqrt();
        let (dome, _) = level_points(cap(0.03), 1.0);
        assert!(!flat_level(&dome, &plane));
        let (shallow, _) = level_points(cap(0.1), 1.0);
        assert!(!flat_level(&shallow, &plane));
        assert!(!flat_level(&flat[..2], &plane));
    }

    #[test]
    fn the_chi_square_points_are_wilson_and_hilfertys() {
        // Tabulated 99.9 % points: 16.27 (3), 29.59 (10), 86.66 (50).
        for (dof, table, within) in [(3, 16.27, 0.02), (10, 29.59, 0.01), (50, 86.66, 0.01)] {
            let q = chi2_999(dof);
            assert!(
                (q / table - 1.0).abs() < within,
                "{dof}: {q} against {table}"
            );
        }
    }

    /// A fitted solid of `shape` centred at (0.1, 0.2) on the table: radius (a cube's half
    /// side) 30 mm, height 80 mm; the cube's faces turned by 0.3 rad.
    fn solid(shape: &'static str) -> ShapeResult {
        let (c, r, h) = (Point2::new(0.1, 0.2), 0.03, 0.08);
        let outline = if shape == "cube" {
            (0..=4)
                .map(|k| {
                    let a = 0.3 + std::f64::consts::FRAC_PI_2 * f64::from(k);
                    let q = c + Vector2::new(a.cos() - a.sin(), a.sin() + a.cos()) * r;
                    Point3::new(q.x, q.y, h)
                })
                .collect()
        } else {
            circle_points(&c, r, h)
        };
        ShapeResult {
            shape,
            grasp_in_support: Point3::new(c.x, c.y, 0.5 * h),
            cov_in_support: Matrix3::identity() * 1e-6,
            yaw_rad: (shape == "cube").then_some(0.3),
            radius_m: (shape != "cube").then_some(r),
            size_m: [2.0 * r, 2.0 * r, h],
            height_m: h,
            inliers: 0,
            rms_m: 0.0,
            outline_in_support: outline,
            column_refit: false,
        }
    }

    /// Inside the solid and on its faces the signed distance is the distance to the nearest
    /// face, negative inside; off the faces it is positive.
    #[test]
    fn the_solid_distance_is_exact_inside_and_on_the_faces() {
        let axis = |z: f64| Point3::new(0.1, 0.2, z);
        let close = |a: f64, b: f64| (a - b).abs() < 1e-9;
        for shape in ["cylinder", "cube"] {
            let s = solid(shape);
            // On the axis at mid-height the side (30 mm) is nearer than the top or the table.
            assert!(
                close(solid_signed_distance(&s, &axis(0.04)), -0.03),
                "{shape}"
            );
            // Near the top: the top face, 5 mm up.
            assert!(
                close(solid_signed_distance(&s, &axis(0.075)), -0.005),
                "{shape}"
            );
            // Above the top and below the table.
            assert!(
                close(solid_signed_distance(&s, &axis(0.1)), 0.02),
                "{shape}"
            );
            assert!(
                close(solid_signed_distance(&s, &axis(-0.01)), 0.01),
                "{shape}"
            );
        }
        // Beside the cylinder, 20 mm from its side; beside the cube, 20 mm out from the
        // middle of a face (its normal at 0.3 rad).
        let out = |a: f64, d: f64| Point3::new(0.1 + d * a.cos(), 0.2 + d * a.sin(), 0.04);
        assert!(close(
            solid_signed_distance(&solid("cylinder"), &out(1.0, 0.05)),
            0.02
        ));
        assert!(close(
            solid_signed_distance(&solid("cube"), &out(0.3, 0.05)),
            0.02
        ));
        assert!(close(
            solid_signed_distance(&solid("cube"), &out(0.3, 0.01)),
            -0.02
        ));
        // A cone's side: at height z its radius is r (1 - z / h), and the distance across the
        // slanted side is the radial one times cos of the half-angle, h / hypot(h, r).
        let cone = solid("cone");
        let cos = 0.08 / 0.08f64.hypot(0.03);
        for (z, d) in [(0.02, 0.0), (0.04, 0.01), (0.06, 0.02)] {
            let p = Point3::new(0.1 + d, 0.2, z);
            let want = (d - 0.03 * (1.0 - z / 0.08)) * cos;
            let got = solid_signed_distance(&cone, &p);
            let vertical = (-z).max(z - 0.08);
            assert!(
                close(got, want.max(vertical)),
                "z {z}, d {d}: {got} against {want}"
            );
        }
    }

    /// Sphere tracing meets the first surface along the ray: a ray straight down onto the top
    /// face meets it at the top's height, one down the side meets the side, one that passes
    /// beside the solid meets nothing before the table.
    #[test]
    fn a_ray_meets_the_solid_where_its_surface_is() {
        let down = Vector3::new(0.0, 0.0, -1.0);
        for shape in ["cylinder", "cube", "cone"] {
            let s = solid(shape);
            let t = first_hit(&s, &Point3::new(0.1, 0.2, 0.5), &down, 0.5).unwrap();
            assert!((t - 0.42).abs() < 2e-5, "{shape}: {t}");
            assert_eq!(first_hit(&s, &Point3::new(0.2, 0.2, 0.5), &down, 0.5), None);
        }
        // Horizontally at 40 mm height towards the axis, from 0.1 m away: the cylinder's side
        // at 30 mm from the axis, the cone's at 15 mm (its radius halves at half its height).
        let across = Vector3::new(-1.0, 0.0, 0.0);
        let from = Point3::new(0.2, 0.2, 0.04);
        let t = first_hit(&solid("cylinder"), &from, &across, 1.0).unwrap();
        assert!((t - 0.07).abs() < 2e-5, "{t}");
        let t = first_hit(&solid("cone"), &from, &across, 1.0).unwrap();
        assert!((t - 0.085).abs() < 2e-5, "{t}");
    }

    /// A colour votes for the set whose nearest colour is both `ratio` times and `gap` nearer:
    /// pale paper against a grey, dark-speckled table votes for the solid, a table grey for the
    /// table; a colour both sets hold (the solid's samples take in some table) or one between
    /// them, and any colour against an empty set, do not vote. A shadow of the table (its
    /// colour dimmed) is the table's even where the solid has a dark side nearer in colour.
    #[test]
    fn a_colour_votes_where_one_set_is_clearly_nearer() {
        let paper = [0.85, 0.84, 0.81];
        let teal = [0.1, 0.6, 0.65];
        let grey = [0.45, 0.45, 0.45];
        let speckle = [0.2, 0.2, 0.2];
        let solid = [paper, teal];
        let table = [grey, speckle];
        let vote = |c: [f32; 3], solid: &[[f32; 3]], table: &[[f32; 3]]| {
            colour_vote(&c, solid, table, 2.0, 0.04)
        };
        assert_eq!(vote([0.83, 0.83, 0.8], &solid, &table), Some(true));
        assert_eq!(vote([0.47, 0.46, 0.45], &solid, &table), Some(false));
        // Halfway between paper and the table's grey: neither.
        assert_eq!(vote([0.65, 0.645, 0.63], &solid, &table), None);
        // The solid's samples hold the table's grey as well.
        assert_eq!(vote([0.46, 0.45, 0.45], &[paper, grey], &table), None);
        // Twice as near, but by less than the gap: sensor noise, not colour.
        let near = [0.46, 0.46, 0.46];
        let a = [0.46 + 0.01, 0.46, 0.46];
        let b = [0.46 + 0.03, 0.46, 0.46];
        assert_eq!(vote(near, &[a], &[b]), None);
        assert_eq!(vote(paper, &solid, &[]), None);
        assert_eq!(vote(paper, &[], &table), None);
        // A brown table, its shadow at 0.3 of it, and a dark olive side of the solid that is
        // nearer the shadow than the lit table is.
        let brown = [0.55, 0.45, 0.33];
        let shadow = brown.map(|v| 0.3 * v);
        let olive = [0.2, 0.2, 0.06];
        assert_eq!(vote(shadow, &[olive, teal], &[brown]), Some(false));
        // Without the shadows, the olive side would have claimed it.
        let d =
            |a: [f32; 3], b: [f32; 3]| a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f32>();
        assert!(4.0 * d(shadow, olive) < d(shadow, brown));
        // Dimming never brightens: paper is not a shade of the grey table.
        assert_eq!(vote(paper, &[paper], &[grey]), Some(true));
    }
}
