//! The location accuracy experiment: rendered scenes through the whole chain (detection, box
//! pairing, localisation) against the renderer's ground truth, with ablations run on the same
//! scenes and the same detections.
//!
//! Which truth counts: every cylinder, cone and cube with a box in both views. A truth object
//! is "located" when a located output's left box overlaps its truth box by IoU >= `match_iou`
//! and the output's grasp point lies within `wrong_distance_m` of the truth grasp point; an
//! output whose box matches no graspable truth object (a distractor, the table) or whose grasp
//! point is farther than `wrong_distance_m` from its object's is "wrong" (the arm would go to
//! the wrong place). Every other truth object is "missed", with the reason the chain gave
//! (not detected, box unpaired, or the localisation's failure).
//!
//! Errors: the 3-D distance between the grasp points, and its component in the truth support
//! plane ("planar"). The normalised error `e^T C^-1 e` checks the covariance: for an honest
//! covariance its mean is 3.

use std::collections::BTreeMap;
use std::time::Instant;

use nalgebra::{Matrix3, Point3, Quaternion, UnitQuaternion, Vector3};
use serde::Serialize;

use crate::experiment::plot::{histogram_svg, scatter_log_y_svg, Group, PlotError, Reference};
use crate::geometry::rectify::RectifyError;
use crate::io::truth::{ObjectClass, TruthObject};
use crate::perception::detect::pairing::{pair_stereo_detections, PairingConfig, StereoPair};
use crate::perception::detect::{detect_stereo, iou, DetectError, Detection, Detector};
use crate::perception::features::pipeline::MatcherKind;
use crate::perception::image::GrayImage;
use crate::perception::locate::{
    locate_objects, FailureReason, FitMethod, LocateConfig, LocatedObject, RigModel, Status,
    StereoImages, SupportPrior,
};
use crate::sim::{Renderer, SimError};

/// Where the boxes come from.
pub enum BoxSource<'a> {
    /// The detector (both images), then [`pair_stereo_detections`]. With a second detector
    /// the right image is detected on its own thread at the same time ([`detect_stereo`]).
    Detector {
        left: &'a mut dyn Detector,
        right: Option<&'a mut dyn Detector>,
        pairing: PairingConfig,
    },
    /// The truth boxes of the graspable objects, paired by identity: isolates localisation.
    Truth,
}

/// One configuration of the chain run on every scene.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Variant {
    pub name: String,
    #[serde(skip)]
    pub config: LocateConfig,
}

/// The shipped chain and the ablations, each differing from it in one thing.
pub fn standard_variants(shipped: &LocateConfig) -> Vec<Variant> {
    let with = |name: &str, f: &dyn Fn(&mut LocateConfig)| {
        let mut config = shipped.clone();
        f(&mut config);
        Variant {
            name: name.to_string(),
            config,
        }
    };
    vec![
        with("shipped", &|_| {}),
        with("brute_force_matching", &|c| {
            c.matcher = Some(MatcherKind::BruteForce)
        }),
        with("parallel_rig_model", &|c| c.rig_model = RigModel::Parallel),
        with("plain_least_squares", &|c| {
            c.fit_method = FitMethod::LeastSquares
        }),
        with("circle_model_on_cones", &|c| c.cone_model = false),
    ]
}

/// Settings of [`evaluate`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LocateEvalConfig {
    pub scenes: u32,
    /// Scene `i` is rendered with seed `seed + i`.
    pub seed: u64,
    pub match_iou: f64,
    pub wrong_distance_m: f64,
    /// Distance bins (grasp-point depth along the left optical axis), metres.
    pub distance_bins_m: Vec<f64>,
}

impl Default for LocateEvalConfig {
    fn default() -> Self {
        Self {
            scenes: 300,
            seed: 8_000_000,
            match_iou: 0.5,
            wrong_distance_m: 0.02,
            distance_bins_m: vec![0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9],
        }
    }
}

/// Why the experiment stopped.
#[derive(Debug, thiserror::Error)]
pub enum LocateEvalError {
    #[error(transparent)]
    Render(#[from] SimError),
    #[error(transparent)]
    Detect(#[from] DetectError),
    #[error("the rig cannot be rectified: {0}")]
    Rectify(#[from] RectifyError),
}

/// Distribution of errors, millimetres.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ErrorStats {
    pub count: usize,
    pub median_mm: f64,
    pub p95_mm: f64,
    pub max_mm: f64,
    pub mean_mm: f64,
}

/// Distribution of angle errors, degrees (as [`ErrorStats`]).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct AngleStats {
    pub count: usize,
    pub median_deg: f64,
    pub p95_deg: f64,
    pub max_deg: f64,
    pub mean_deg: f64,
}

impl AngleStats {
    pub fn of(values_deg: &[f64]) -> Self {
        let s = ErrorStats::of(values_deg);
        Self {
            count: s.count,
            median_deg: s.median_mm,
            p95_deg: s.p95_mm,
            max_deg: s.max_mm,
            mean_deg: s.mean_mm,
        }
    }
}

impl ErrorStats {
    pub fn of(values_mm: &[f64]) -> Self {
        let mut v: Vec<f64> = values_mm
            .iter()
            .copied()
            .filter(|x| x.is_finite())
            .collect();
        if v.is_empty() {
            return Self::default();
        }
        v.sort_by(|a, b| a.total_cmp(b));
        let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
        Self {
            count: v.len(),
            median_mm: q(0.5),
            p95_mm: q(0.95),
            max_mm: v[v.len() - 1],
            mean_mm: v.iter().sum::<f64>() / v.len() as f64,
        }
    }
}

/// One truth object's outcome in one variant.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ObjectOutcome {
    pub scene_seed: u64,
    pub class: String,
    /// The object's surface texture (the renderer's kind: `noise`, `stripes`, `label`, ...).
    pub texture: String,
    pub depth_m: f64,
    /// `located`, `missed` or `wrong`.
    pub outcome: &'static str,
    pub shape: Option<&'static str>,
    pub error_mm: Option<f64>,
    pub planar_error_mm: Option<f64>,
    /// Signed error along the up direction (located minus truth), millimetres.
    pub height_error_mm: Option<f64>,
    pub nees: Option<f64>,
    /// The normalised error of the grasp point's in-plane part under the covariance's in-plane
    /// marginal (2 for an honest covariance, on average), and of its height under the height's
    /// variance (1): which of the two the covariance gets wrong.
    pub nees_planar: Option<f64>,
    pub nees_height: Option<f64>,
    /// The grasp point's error (located minus truth) and its covariance, in the left camera's
    /// frame, metres: what the normalised errors are computed from.
    pub error_in_left_m: Option<[f64; 3]>,
    pub covariance_m2: Option<[[f64; 3]; 3]>,
    /// The support plane's up direction in the left camera's frame (the truth table's normal).
    pub up_in_left: Option<[f64; 3]>,
    /// A located cube's yaw minus the truth's, folded into [-45, 45) degrees (a square's faces
    /// repeat every quarter turn).
    pub yaw_error_deg: Option<f64>,
    /// The object's triangulated points and the fit's inliers among them, when located.
    pub points: Option<usize>,
    pub inliers: Option<usize>,
    /// The box's matches that only the wide refinement patch refined, added on a second
    /// attempt (0 when the first located the object without them).
    pub wide_patch_matches: Option<usize>,
    /// The matches that only the wider search refined, added on the last attempt (0 when an
    /// earlier one located the object).
    pub wide_search_matches: Option<usize>,
    /// The keypoints matched by their patch alone, added on the attempt after the wide patch's
    /// (0 when an earlier one located the object).
    pub guided_matches: Option<usize>,
    /// The top face's patches matched near the plane its sweep found
    /// (`LocatedObject::top_sweep_matches`).
    pub top_sweep_matches: Option<usize>,
    /// The matches the last attempt left out as ambiguous (`LocatedObject::ambiguous_matches`).
    pub ambiguous_matches: Option<usize>,
    /// Whether a cube was located by its outline (`LocatedObject::from_outline`).
    pub from_outline: Option<bool>,
    /// Whether a cone was located by its flank's pixels (`LocatedObject::from_surface`).
    pub from_surface: Option<bool>,
    /// Box edges kept because the image past them shows the solid
    /// (`LocatedObject::edges_shown_past_box`).
    pub edges_shown_past_box: Option<usize>,
    /// Whether a cube was located by a square column fitted to its points and corners
    /// (`LocatedObject::column_refit`).
    pub column_refit: Option<bool>,
    /// The kind of failure (`not_detected`, or the localisation's reason kind) and its text.
    pub reason: Option<String>,
    pub detail: Option<String>,
}

impl ObjectOutcome {
    fn missed(seed: u64, t: &TruthObject, reason: String, detail: Option<String>) -> Self {
        Self {
            scene_seed: seed,
            class: t.class.name().to_string(),
            texture: t.texture.clone(),
            depth_m: t.grasp_point_in_left_m[2],
            outcome: "missed",
            shape: None,
            error_mm: None,
            planar_error_mm: None,
            height_error_mm: None,
            nees: None,
            nees_planar: None,
            nees_height: None,
            error_in_left_m: None,
            covariance_m2: None,
            up_in_left: None,
            yaw_error_deg: None,
            points: None,
            inliers: None,
            wide_patch_matches: None,
            wide_search_matches: None,
            guided_matches: None,
            top_sweep_matches: None,
            ambiguous_matches: None,
            from_outline: None,
            from_surface: None,
            edges_shown_past_box: None,
            column_refit: None,
            reason: Some(reason),
            detail,
        }
    }
}

/// Figures of one variant.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct VariantReport {
    pub name: String,
    pub objects: usize,
    pub located: usize,
    pub missed: usize,
    /// Outputs that would send the arm to the wrong place.
    pub wrong: usize,
    pub located_share: f64,
    pub error_3d: ErrorStats,
    pub error_planar: ErrorStats,
    pub error_3d_by_class: BTreeMap<String, ErrorStats>,
    /// Keyed by the lower edge of the distance bin, metres.
    pub error_3d_by_distance: BTreeMap<String, ErrorStats>,
    /// Mean of `e^T C^-1 e` over located objects (3 for an honest covariance) and its median.
    pub nees_mean: f64,
    pub nees_median: f64,
    /// Missed objects by reason kind.
    pub missed_by_reason: BTreeMap<String, usize>,
    /// Mean time per stereo pair, milliseconds.
    pub features_ms: f64,
    pub surf_ms: f64,
    pub matching_ms: f64,
    pub refinement_ms: f64,
    pub triangulation_ms: f64,
    pub support_ms: f64,
    pub fit_ms: f64,
    pub localisation_ms: f64,
    /// `|yaw error|` of the located cubes, degrees.
    pub cube_yaw_error_deg: AngleStats,
    /// Each located output that matches no graspable object (by box IoU): the detector's false
    /// positives that the chain located, and a second box on one object.
    pub wrong_outputs: Vec<WrongOutput>,
    #[serde(skip)]
    pub outcomes: Vec<ObjectOutcome>,
}

/// A located output on no graspable object.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WrongOutput {
    pub scene_seed: u64,
    /// The detector's class and the shape the chain fitted.
    pub class: String,
    pub shape: Option<&'static str>,
    pub box_left_px: [f64; 4],
    /// The scene object the box overlaps most (`distractor sphere`, `distractor box`, `cone`,
    /// ...), `None` when it overlaps none (the table).
    pub on: Option<String>,
    /// That overlap's IoU (below the match threshold, or the object was matched by another
    /// box).
    pub iou: f64,
    pub points: usize,
    pub inliers: usize,
}

/// Everything [`evaluate`] measured.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct LocateReport {
    pub config: Option<LocateEvalConfig>,
    pub boxes: String,
    pub scenes: u32,
    /// Mean detection time per stereo pair (both images), milliseconds; 0 with truth boxes.
    pub detection_ms: f64,
    pub pairing_ms: f64,
    pub variants: Vec<VariantReport>,
    /// Per-object outcomes of the first variant.
    pub objects: Vec<ObjectOutcome>,
}

/// The truth cube's yaw in the support frame of `up` (x: the left camera's x axis projected onto
/// the plane, as `locate` sets it): the angle of the cube's x axis, radians.
fn cube_yaw_rad(t: &TruthObject, up: &Vector3<f64>) -> Option<f64> {
    let [x, y, z, w] = t.pose_in_left.quaternion_xyzw;
    let rotation = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
    let face = rotation * Vector3::x();
    let ex = (Vector3::x() - up * up.x).try_normalize(1e-9)?;
    let ey = up.cross(&ex);
    Some(face.dot(&ey).atan2(face.dot(&ex)))
}

/// The normalised error of the in-plane part of `e` (perpendicular to the unit `up`) under the
/// covariance's in-plane marginal, `e_p^T (P C P^T)^-1 e_p` with `P` the 2x3 basis of the plane
/// and `e_p = P e`, and of its height under the height's variance, `(u . e)^2 / (u^T C u)`.
fn marginal_nees(
    c: &Matrix3<f64>,
    e: &Vector3<f64>,
    up: &Vector3<f64>,
) -> (Option<f64>, Option<f64>) {
    let height = {
        let var = (up.transpose() * c * up)[(0, 0)];
        let h = up.dot(e);
        Some(h * h / var).filter(|q| var > 0.0 && q.is_finite())
    };
    let planar = up
        .cross(&Vector3::x())
        .try_normalize(1e-9)
        .or_else(|| up.cross(&Vector3::y()).try_normalize(1e-9))
        .and_then(|b1| {
            let b2 = up.cross(&b1);
            let p = nalgebra::Matrix2x3::from_rows(&[b1.transpose(), b2.transpose()]);
            let ep = p * e;
            (p * c * p.transpose())
                .try_inverse()
                .map(|ci| (ep.transpose() * ci * ep)[(0, 0)])
        })
        .filter(|q| q.is_finite());
    (planar, height)
}

/// An angle difference folded into [-45, 45) degrees, in degrees.
fn quarter_turn_error(d_rad: f64) -> f64 {
    let q = std::f64::consts::FRAC_PI_4;
    ((d_rad + q).rem_euclid(2.0 * q) - q).to_degrees()
}

fn graspable(o: &TruthObject) -> bool {
    matches!(
        o.class,
        ObjectClass::Cylinder | ObjectClass::Cone | ObjectClass::Cube
    ) && o.box_left_px.is_some()
        && o.box_right_px.is_some()
}

fn reason_kind(o: &LocatedObject) -> String {
    o.failure
        .as_ref()
        .and_then(|f| serde_json::to_value(f).ok())
        .and_then(|v| v.get("kind").and_then(|k| k.as_str().map(str::to_string)))
        .unwrap_or_else(|| "unknown".to_string())
}

/// The truth boxes of graspable objects as stereo pairs (class, both boxes, the grasp point's
/// depth as the pair's range): the chain without the detector.
pub fn truth_pairs(truth: &[&TruthObject]) -> Vec<StereoPair> {
    truth
        .iter()
        .enumerate()
        .filter_map(|(k, o)| {
            Some(StereoPair {
                class_name: o.class.name().to_string(),
                class_id: k,
                left_index: k,
                right_index: k,
                box_left_px: o.box_left_px?,
                box_right_px: o.box_right_px?,
                confidence_left: 1.0,
                confidence_right: 1.0,
                epipolar_px: 0.0,
                centre_depth_m: o.grasp_point_in_left_m[2],
            })
        })
        .collect()
}

/// The graspable truth objects of a scene: cylinders, cones and cubes seen in both views.
pub fn graspable_objects(truth: &crate::io::truth::Truth) -> Vec<&TruthObject> {
    truth.objects.iter().filter(|o| graspable(o)).collect()
}

/// Runs every variant on `config.scenes` rendered scenes.
pub fn evaluate(
    renderer: &Renderer,
    boxes: &mut BoxSource,
    variants: &[Variant],
    config: &LocateEvalConfig,
    mut progress: impl FnMut(u32, u32),
) -> Result<LocateReport, LocateEvalError> {
    let mut reports: Vec<VariantReport> = variants
        .iter()
        .map(|v| VariantReport {
            name: v.name.clone(),
            ..VariantReport::default()
        })
        .collect();
    let mut nees: Vec<Vec<f64>> = vec![Vec::new(); variants.len()];
    let mut detection_s = 0.0;
    let mut pairing_s = 0.0;
    for i in 0..config.scenes {
        let seed = config.seed.wrapping_add(i as u64);
        let scene = renderer.render(seed)?;
        let left =
            GrayImage::from_dynamic(&image::DynamicImage::ImageRgb8(scene.left.image.clone()));
        let right =
            GrayImage::from_dynamic(&image::DynamicImage::ImageRgb8(scene.right.image.clone()));
        let truth: Vec<&TruthObject> = scene
            .truth
            .objects
            .iter()
            .filter(|o| graspable(o))
            .collect();
        let (pairs, unpaired) = match boxes {
            BoxSource::Truth => (truth_pairs(&truth), Vec::new()),
            BoxSource::Detector {
                left: detector,
                right: twin,
                pairing,
            } => {
                let t0 = Instant::now();
                let (dl, dr): (Vec<Detection>, Vec<Detection>) = detect_stereo(
                    &mut **detector,
                    match twin {
                        Some(t) => Some(&mut **t),
                        None => None,
                    },
                    &scene.left.image,
                    &scene.right.image,
                )?;
                detection_s += t0.elapsed().as_secs_f64();
                let t1 = Instant::now();
                let p = pair_stereo_detections(&scene.rig, &dl, &dr, pairing);
                pairing_s += t1.elapsed().as_secs_f64();
                (p.pairs, p.unpaired)
            }
        };
        let images = StereoImages {
            left: &left,
            right: &right,
            left_rgb: Some(&scene.left.image),
            right_rgb: Some(&scene.right.image),
        };
        let up = {
            let n = Vector3::from(scene.truth.table_plane_in_left.normal);
            // Oriented to the camera (the origin): the plane's offset is negative along it.
            if scene.truth.table_plane_in_left.offset_m <= 0.0 {
                n
            } else {
                -n
            }
        };
        for (v, variant) in variants.iter().enumerate() {
            let t = Instant::now();
            let loc = locate_objects(
                &images,
                &scene.rig,
                &pairs,
                &unpaired,
                &SupportPrior::None,
                &variant.config,
            )?;
            let total_ms = t.elapsed().as_secs_f64() * 1e3;
            let report = &mut reports[v];
            report.features_ms += loc.times.features_ms;
            report.surf_ms += loc.times.surf_ms;
            report.matching_ms += loc.times.matching_ms;
            report.refinement_ms += loc.times.refinement_ms;
            report.triangulation_ms += loc.times.triangulation_ms;
            report.support_ms += loc.times.support_ms;
            report.fit_ms += loc.times.fit_ms;
            report.localisation_ms += total_ms;
            // Each output to its truth object by box IoU (largest first, each used once), the
            // located outputs before the failed ones: an object is located if any output
            // located it (a failed second box on it is no miss).
            let mut claimed = vec![false; truth.len()];
            let mut truth_of: Vec<Option<usize>> = vec![None; loc.objects.len()];
            let mut candidates: Vec<(f64, usize, usize)> = Vec::new();
            for (k, o) in loc.objects.iter().enumerate() {
                for (j, t) in truth.iter().enumerate() {
                    if let Some(tb) = t.box_left_px {
                        let u = iou(&o.box_left_px, &tb);
                        if u >= config.match_iou {
                            candidates.push((u, k, j));
                        }
                    }
                }
            }
            // Rank 2: located, 1: failed for its own reason, 0: refused as a second box (its
            // miss reason is the kept box's, which claims the object first) or refuted (its
            // twin located the object).
            let rank = |k: usize| match (&loc.objects[k].status, &loc.objects[k].failure) {
                (Status::Located, _) => 2,
                (_, Some(FailureReason::Duplicate { .. } | FailureReason::Refuted { .. })) => 0,
                _ => 1,
            };
            candidates.sort_by(|a, b| rank(b.1).cmp(&rank(a.1)).then(b.0.total_cmp(&a.0)));
            for (_, k, j) in candidates {
                if truth_of[k].is_none() && !claimed[j] {
                    truth_of[k] = Some(j);
                    claimed[j] = true;
                }
            }
            let mut outcome_of: Vec<Option<ObjectOutcome>> = vec![None; truth.len()];
            for (k, o) in loc.objects.iter().enumerate() {
                let located = o.status == Status::Located;
                match (truth_of[k], located, o.grasp_point_in_left_m) {
                    (None, true, _) => {
                        report.wrong += 1;
                        // What the box was on: the scene object (distractors included) it
                        // overlaps most, if any.
                        let best = scene
                            .truth
                            .objects
                            .iter()
                            .filter_map(|t| t.box_left_px.map(|b| (iou(&o.box_left_px, &b), t)))
                            .max_by(|a, b| a.0.total_cmp(&b.0))
                            .filter(|(u, _)| *u > 0.0);
                        report.wrong_outputs.push(WrongOutput {
                            scene_seed: seed,
                            class: o.class.clone(),
                            shape: o.shape,
                            box_left_px: o.box_left_px,
                            on: best.map(|(_, t)| match t.class {
                                ObjectClass::Distractor => {
                                    format!("distractor {}", t.shape.name())
                                }
                                class => class.name().to_string(),
                            }),
                            iou: best.map_or(0.0, |(u, _)| u),
                            points: o.points,
                            inliers: o.inliers,
                        });
                    }
                    (None, false, _) => {}
                    (Some(j), true, Some(g)) => {
                        let t = truth[j];
                        let tg = Point3::from(t.grasp_point_in_left_m);
                        let e = Point3::from(g) - tg;
                        let planar = e - up * up.dot(&e);
                        let q = o
                            .covariance_m2
                            .and_then(|c| {
                                let c = Matrix3::from_fn(|a, b| c[a][b]);
                                c.try_inverse().map(|ci| (e.transpose() * ci * e)[(0, 0)])
                            })
                            .filter(|q| q.is_finite());
                        let (nees_planar, nees_height) = o
                            .covariance_m2
                            .map(|c| marginal_nees(&Matrix3::from_fn(|a, b| c[a][b]), &e, &up))
                            .unwrap_or((None, None));
                        let wrong = e.norm() > config.wrong_distance_m;
                        if wrong {
                            report.wrong += 1;
                        } else if let Some(q) = q {
                            nees[v].push(q);
                        }
                        let yaw_error_deg = match (t.class, o.yaw_rad) {
                            (ObjectClass::Cube, Some(yaw)) => {
                                cube_yaw_rad(t, &up).map(|truth| quarter_turn_error(yaw - truth))
                            }
                            _ => None,
                        };
                        outcome_of[j] = Some(ObjectOutcome {
                            scene_seed: seed,
                            class: t.class.name().to_string(),
                            texture: t.texture.clone(),
                            depth_m: tg.z,
                            yaw_error_deg,
                            outcome: if wrong { "wrong" } else { "located" },
                            shape: o.shape,
                            error_mm: Some(e.norm() * 1e3),
                            planar_error_mm: Some(planar.norm() * 1e3),
                            height_error_mm: Some(up.dot(&e) * 1e3),
                            nees: q,
                            nees_planar,
                            nees_height,
                            error_in_left_m: Some([e.x, e.y, e.z]),
                            covariance_m2: o.covariance_m2,
                            up_in_left: Some([up.x, up.y, up.z]),
                            points: Some(o.points),
                            inliers: Some(o.inliers),
                            wide_patch_matches: Some(o.wide_patch_matches),
                            wide_search_matches: Some(o.wide_search_matches),
                            guided_matches: Some(o.guided_matches),
                            top_sweep_matches: Some(o.top_sweep_matches),
                            ambiguous_matches: Some(o.ambiguous_matches),
                            from_outline: Some(o.from_outline),
                            from_surface: Some(o.from_surface),
                            edges_shown_past_box: Some(o.edges_shown_past_box),
                            column_refit: Some(o.column_refit),
                            reason: None,
                            detail: None,
                        });
                    }
                    (Some(j), _, _) => {
                        outcome_of[j] = Some(ObjectOutcome::missed(
                            seed,
                            truth[j],
                            reason_kind(o),
                            o.reason.clone(),
                        ));
                    }
                }
            }
            for (j, t) in truth.iter().enumerate() {
                let outcome = outcome_of[j].take().unwrap_or_else(|| {
                    ObjectOutcome::missed(seed, t, "not_detected".to_string(), None)
                });
                report.objects += 1;
                match outcome.outcome {
                    "located" => report.located += 1,
                    "missed" => {
                        report.missed += 1;
                        *report
                            .missed_by_reason
                            .entry(outcome.reason.clone().unwrap_or_default())
                            .or_insert(0) += 1;
                    }
                    _ => {}
                }
                report.outcomes.push(outcome);
            }
        }
        progress(i + 1, config.scenes);
    }
    let n = config.scenes.max(1) as f64;
    for (report, q) in reports.iter_mut().zip(&nees) {
        let located: Vec<&ObjectOutcome> = report
            .outcomes
            .iter()
            .filter(|o| o.outcome == "located")
            .collect();
        let e3: Vec<f64> = located.iter().filter_map(|o| o.error_mm).collect();
        let ep: Vec<f64> = located.iter().filter_map(|o| o.planar_error_mm).collect();
        report.error_3d = ErrorStats::of(&e3);
        report.error_planar = ErrorStats::of(&ep);
        for class in ["cylinder", "cone", "cube"] {
            let v: Vec<f64> = located
                .iter()
                .filter(|o| o.class == class)
                .filter_map(|o| o.error_mm)
                .collect();
            report
                .error_3d_by_class
                .insert(class.to_string(), ErrorStats::of(&v));
        }
        let yaw: Vec<f64> = located
            .iter()
            .filter_map(|o| o.yaw_error_deg.map(f64::abs))
            .collect();
        report.cube_yaw_error_deg = AngleStats::of(&yaw);
        for w in config.distance_bins_m.windows(2) {
            let v: Vec<f64> = located
                .iter()
                .filter(|o| o.depth_m >= w[0] && o.depth_m < w[1])
                .filter_map(|o| o.error_mm)
                .collect();
            report
                .error_3d_by_distance
                .insert(format!("{:.1}-{:.1} m", w[0], w[1]), ErrorStats::of(&v));
        }
        report.located_share = report.located as f64 / report.objects.max(1) as f64;
        let mut q = q.clone();
        q.sort_by(|a, b| a.total_cmp(b));
        report.nees_mean = q.iter().sum::<f64>() / q.len().max(1) as f64;
        report.nees_median = q.get(q.len() / 2).copied().unwrap_or(f64::NAN);
        report.features_ms /= n;
        report.surf_ms /= n;
        report.matching_ms /= n;
        report.refinement_ms /= n;
        report.triangulation_ms /= n;
        report.support_ms /= n;
        report.fit_ms /= n;
        report.localisation_ms /= n;
    }
    Ok(LocateReport {
        config: Some(config.clone()),
        boxes: match boxes {
            BoxSource::Truth => "truth".to_string(),
            BoxSource::Detector { .. } => "detector".to_string(),
        },
        scenes: config.scenes,
        detection_ms: detection_s * 1e3 / n,
        pairing_ms: pairing_s * 1e3 / n,
        objects: reports
            .first()
            .map(|r| r.outcomes.clone())
            .unwrap_or_default(),
        variants: reports,
    })
}

/// The report's plots of the first variant (the shipped chain), as `(file name, SVG)`:
/// `error_histogram.svg`, the 3-D grasp-point error of located objects by class, and
/// `error_vs_distance.svg`, each error against the grasp point's depth (log scale) with the median
/// per distance bin and the 1 mm (median) and 3 mm (p95) targets.
pub fn plots(report: &LocateReport) -> Result<Vec<(&'static str, String)>, PlotError> {
    let located: Vec<&ObjectOutcome> = report
        .objects
        .iter()
        .filter(|o| o.outcome == "located" && o.error_mm.is_some())
        .collect();
    let mut by_class: BTreeMap<&str, Vec<&ObjectOutcome>> = BTreeMap::new();
    for o in &located {
        by_class.entry(o.class.as_str()).or_default().push(o);
    }
    let name = report
        .variants
        .first()
        .map_or("shipped", |v| v.name.as_str());
    let title = |what: &str| {
        format!(
            "{what}: {name}, {} boxes, {} scenes",
            report.boxes, report.scenes
        )
    };
    let errors: Vec<Group<f64>> = by_class
        .iter()
        .map(|(class, objects)| Group {
            label: class.to_string(),
            values: objects.iter().filter_map(|o| o.error_mm).collect(),
        })
        .collect();
    let histogram = histogram_svg(
        &title("Grasp-point error"),
        "3-D grasp-point error (mm)",
        &errors,
        0.25,
        10.0,
    )?;
    let points: Vec<Group<(f64, f64)>> = by_class
        .iter()
        .map(|(class, objects)| Group {
            label: class.to_string(),
            values: objects
                .iter()
                .filter_map(|o| o.error_mm.map(|e| (o.depth_m, e)))
                .collect(),
        })
        .collect();
    let bins = report.config.as_ref().map_or_else(
        || LocateEvalConfig::default().distance_bins_m,
        |c| c.distance_bins_m.clone(),
    );
    let medians = Group {
        label: "median per bin".to_string(),
        values: bins
            .windows(2)
            .filter_map(|w| {
                let mut e: Vec<f64> = located
                    .iter()
                    .filter(|o| o.depth_m >= w[0] && o.depth_m < w[1])
                    .filter_map(|o| o.error_mm)
                    .collect();
                e.sort_by(f64::total_cmp);
                e.get(e.len() / 2).map(|m| (0.5 * (w[0] + w[1]), *m))
            })
            .collect(),
    };
    let depths = located.iter().map(|o| o.depth_m);
    let x_range = (
        (depths.clone().fold(f64::INFINITY, f64::min) * 10.0).floor() / 10.0,
        (depths.fold(f64::NEG_INFINITY, f64::max) * 10.0).ceil() / 10.0,
    );
    let x_range = if x_range.1 > x_range.0 {
        x_range
    } else {
        (0.2, 1.0)
    };
    let references = [
        Reference {
            y: 1.0,
            label: "1 mm (median target)".to_string(),
        },
        Reference {
            y: 3.0,
            label: "3 mm (p95 target)".to_string(),
        },
    ];
    let scatter = scatter_log_y_svg(
        &title("Grasp-point error against depth"),
        "depth of the grasp point in the left camera (m)",
        "3-D grasp-point error (mm)",
        &points,
        &medians,
        &references,
        x_range,
        (0.01, 30.0),
    )?;
    Ok(vec![
        ("error_histogram.svg", histogram),
        ("error_vs_distance.svg", scatter),
    ])
}

/// The report as a short Markdown table.
pub fn markdown(report: &LocateReport) -> String {
    let mut s = format!(
        "Location accuracy: {} scenes, boxes from the {}; detection {:.1} ms and pairing {:.2} ms per pair.\n\n",
        report.scenes, report.boxes, report.detection_ms, report.pairing_ms
    );
    s.push_str("| variant | objects | located | missed | wrong | 3-D median / p95 mm | planar median / p95 mm | cylinder / cone / cube median mm | NEES mean | localisation ms |\n");
    s.push_str("|---|---|---|---|---|---|---|---|---|---|\n");
    for v in &report.variants {
        let by = |c: &str| v.error_3d_by_class.get(c).map_or(f64::NAN, |e| e.median_mm);
        s.push_str(&format!(
            "| {} | {} | {} ({:.1} %) | {} | {} | {:.2} / {:.2} | {:.2} / {:.2} | {:.2} / {:.2} / {:.2} | {:.2} | {:.1} |\n",
            v.name,
            v.objects,
            v.located,
            100.0 * v.located_share,
            v.missed,
            v.wrong,
            v.error_3d.median_mm,
            v.error_3d.p95_mm,
            v.error_planar.median_mm,
            v.error_planar.p95_mm,
            by("cylinder"),
            by("cone"),
            by("cube"),
            v.nees_mean,
            v.localisation_ms,
        ));
    }
    if let Some(first) = report.variants.first() {
        s.push_str(&format!("\n{} by distance (3-D error):\n\n| distance | located | median mm | p95 mm |\n|---|---|---|---|\n", first.name));
        for (bin, e) in &first.error_3d_by_distance {
            s.push_str(&format!(
                "| {bin} | {} | {:.2} | {:.2} |\n",
                e.count, e.median_mm, e.p95_mm
            ));
        }
        s.push_str(&format!("\n{} misses by reason: ", first.name));
        let list: Vec<String> = first
            .missed_by_reason
            .iter()
            .map(|(k, n)| format!("{k} {n}"))
            .collect();
        s.push_str(&if list.is_empty() {
            "none".to_string()
        } else {
            list.join(", ")
        });
        let y = &first.cube_yaw_error_deg;
        s.push_str(&format!(
            "\n\n{} cube yaw error (folded to a quarter turn): median {:.2} deg, p95 {:.2} deg, max {:.2} deg over {} cubes",
            first.name, y.median_deg, y.p95_deg, y.max_deg, y.count
        ));
        let mut on: BTreeMap<String, usize> = BTreeMap::new();
        for w in &first.wrong_outputs {
            *on.entry(w.on.clone().unwrap_or_else(|| "nothing".to_string()))
                .or_insert(0) += 1;
        }
        let list: Vec<String> = on.iter().map(|(k, n)| format!("on {k} {n}")).collect();
        s.push_str(&format!(
            "\n\n{} located outputs on no graspable object: {}",
            first.name,
            if list.is_empty() {
                "none".to_string()
            } else {
                list.join(", ")
            }
        ));
        s.push_str(&format!(
            "\n\nStage times of {} per pair: features {:.1} ms (SURF {:.1}, matching {:.1}, refinement {:.1}), triangulation {:.1} ms, support plane {:.1} ms, fits {:.1} ms.\n",
            first.name, first.features_ms, first.surf_ms, first.matching_ms, first.refinement_ms, first.triangulation_ms, first.support_ms, first.fit_ms
        ));
    }
    s
}
