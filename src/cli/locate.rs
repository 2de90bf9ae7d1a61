//! `stereograsp locate`: detection, pairing and localisation of one stereo pair.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use image::{Rgb, RgbImage};
use imageproc::drawing::{
    draw_cross_mut, draw_hollow_circle_mut, draw_hollow_rect_mut, draw_line_segment_mut,
};
use imageproc::rect::Rect;
use nalgebra::{Isometry3, Point2, Unit, Vector3};
use serde::{Deserialize, Serialize};

use stereograsp::io::calib::{read_rig, ReadOptions};
use stereograsp::perception::detect::{detect_stereo, pair_stereo_detections, Detection, Detector};
use stereograsp::perception::image::{load_dynamic, GrayImage};
use stereograsp::perception::locate::{
    locate_objects, Localisation, LocateConfig, Status, StereoImages, SupportPrior,
};

/// The finest keypoint grid a config may ask for: 32 x 32 cells leave a 100-pixel box cells of
/// about 3 pixels, finer than the detector's smallest filter (9 pixels).
const MAX_KEYPOINT_GRID_CELLS: usize = 32;
/// The widest refinement patch accepted, half-size in pixels: a 33 x 33 patch already spans
/// most of a far object's box.
const MAX_WIDE_REFINE_HALF_WINDOW_PX: usize = 16;
/// The wider search's largest reach, pixels: each pixel more costs two more patch correlations per
/// match, and a descriptor match further off than this is a wrong match, not a small error.
const MAX_WIDE_SEARCH_PX: i32 = 8;

/// The chain's detector: one for each view when they run at once, else one for both.
pub struct StereoDetector {
    pub left: super::detect::Loaded,
    pub right: Option<super::detect::Loaded>,
}

impl StereoDetector {
    /// Detections in the left and the right image.
    pub fn detect(
        &mut self,
        left: &RgbImage,
        right: &RgbImage,
    ) -> anyhow::Result<(Vec<Detection>, Vec<Detection>)> {
        let twin = self.right.as_mut().map(|d| d as &mut dyn Detector);
        Ok(detect_stereo(&mut self.left, twin, left, right)?)
    }

    /// The pairing settings of the detector config.
    pub fn pairing(&self) -> &stereograsp::perception::detect::PairingConfig {
        &self.left.config.pairing
    }
}

/// The shipped localisation config.
pub const DEFAULT_CONFIG: &str = "config/locate.toml";

/// `config/locate.toml`: which detector config to use and the localisation settings. Relative
/// paths resolve against the file's folder.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LocateFileConfig {
    /// The detector config (model, thresholds, pairing).
    pub detect_config: PathBuf,
    /// The chain's model, in place of the detector config's (the detector config's other
    /// settings stay). Shipped: the int8 quantisation of the shipped model (models/README.md),
    /// about half the inference time.
    pub detector_model: Option<PathBuf>,
    /// The chain's confidence threshold, in place of the detector config's (0 to 1). The
    /// detector config's threshold is chosen for detection's recall and precision; the chain
    /// refuses a box whose points do not fit its shape, so it can take fainter boxes (shipped:
    /// 0.15, README.md).
    pub detector_confidence_threshold: Option<f32>,
    /// The detector also keeps boxes down to this confidence (0 to 1, below the chain's
    /// threshold), as faint partners only: a box at or above the chain's threshold whose
    /// partner the other view's detections lack may pair with one
    /// (`PairingConfig::faint_below`). None: off.
    pub faint_partner_threshold: Option<f32>,
    /// Run the detector's mirror pass (twice the detection time); `false` overrides the
    /// detector config's `flip_test` for the localisation chain.
    pub mirror_pass: bool,
    /// Detect in the two images at once, one detector per view with half the ONNX Runtime
    /// threads each: on 2 cores a pair takes 66 ms so with the float model, 89 ms one image
    /// after the other on both threads spinning and 110 ms not spinning, as the chain must;
    /// 38, 56 and 66 ms with the int8 model (`benches/detect.rs`, row `stereo_pair`; the same
    /// detections each way). With a single thread in all, one after the other.
    pub parallel_views: bool,
    pub locate: LocateConfig,
}

impl Default for LocateFileConfig {
    fn default() -> Self {
        Self {
            detect_config: PathBuf::from("detect.toml"),
            detector_model: None,
            detector_confidence_threshold: None,
            faint_partner_threshold: None,
            mirror_pass: false,
            parallel_views: true,
            locate: LocateConfig::default(),
        }
    }
}

impl LocateFileConfig {
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("{}: cannot read localisation config", path.display()))?;
        let mut config: Self = toml::from_str(&text).map_err(|e| {
            anyhow::anyhow!("{}: not a valid localisation config: {e}", path.display())
        })?;
        let folder = path.parent().unwrap_or(Path::new("."));
        if config.detect_config.is_relative() {
            config.detect_config = folder.join(&config.detect_config);
        }
        if let Some(model) = config.detector_model.as_mut().filter(|m| m.is_relative()) {
            *model = folder.join(&*model);
        }
        for (key, value) in [
            (
                "detector_confidence_threshold",
                config.detector_confidence_threshold,
            ),
            ("faint_partner_threshold", config.faint_partner_threshold),
        ] {
            if let Some(t) = value.filter(|t| !(0.0..=1.0).contains(t)) {
                anyhow::bail!("{}: {key} must be within 0..=1, found {t}", path.display());
            }
        }
        config
            .validate()
            .with_context(|| format!("{}: [locate]", path.display()))?;
        Ok(config)
    }

    /// The chain's detector: the detector config this file names, with this file's model when
    /// it names one, the mirror pass as this file says, without spinning threads
    /// (`DetectorConfig::spinning`), and `threads` ONNX Runtime threads in all when given (else
    /// the detector config's; 0: one per core), split between the two views when
    /// `parallel_views` is on.
    pub fn load_detector(&self, threads: Option<usize>) -> anyhow::Result<StereoDetector> {
        let mut detect = super::detect::DetectFileConfig::read(&self.detect_config)?;
        if !self.mirror_pass {
            detect.detector.flip_test = false;
        }
        if let Some(t) = self.detector_confidence_threshold {
            detect.detector.confidence_threshold = t;
        }
        if let Some(faint) = self.faint_partner_threshold {
            // The boxes at the chain's threshold do not depend on the detector's
            // (`YoloDetector::detect`): those below it come as faint partners only.
            detect.pairing.faint_below = detect.detector.confidence_threshold;
            detect.detector.confidence_threshold = detect.detector.confidence_threshold.min(faint);
        }
        // The localisation after detection runs on the same cores: no thread may spin there.
        detect.detector.spinning = false;
        let model = self
            .detector_model
            .clone()
            .or_else(|| detect.model.clone())
            .ok_or_else(|| anyhow::anyhow!("{}: no `model` given", self.detect_config.display()))?;
        let total = match threads.unwrap_or(detect.detector.intra_threads) {
            0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
            n => n,
        };
        if !self.parallel_views || total < 2 {
            return Ok(StereoDetector {
                left: super::detect::load_with(detect, &model, threads)?,
                right: None,
            });
        }
        let per_view = Some(total / 2);
        Ok(StereoDetector {
            left: super::detect::load_with(detect.clone(), &model, per_view)?,
            right: Some(super::detect::load_with(detect, &model, per_view)?),
        })
    }

    fn validate(&self) -> anyhow::Result<()> {
        let l = &self.locate;
        let positive = [
            ("pixel_sigma_px", l.pixel_sigma_px),
            ("corner_sigma_px", l.corner_sigma_px),
            ("wide_refine_pixel_sigma_px", l.wide_refine_pixel_sigma_px),
            ("wide_search_pixel_sigma_px", l.wide_search_pixel_sigma_px),
            ("inlier_sigmas", l.inlier_sigmas),
            ("min_inlier_threshold_m", l.min_inlier_threshold_m),
            ("max_reprojection_px", l.max_reprojection_px),
        ];
        for (name, v) in positive {
            if !(v > 0.0) {
                anyhow::bail!("{name} must be > 0, found {v}");
            }
        }
        if l.max_keypoints_per_region == 0 || l.max_table_keypoints_per_strip == 0 {
            anyhow::bail!(
                "max_keypoints_per_region and max_table_keypoints_per_strip must be >= 1 (no keypoints: nothing to locate, no support plane), found {} and {}",
                l.max_keypoints_per_region,
                l.max_table_keypoints_per_strip
            );
        }
        if l.keypoint_grid_cells > MAX_KEYPOINT_GRID_CELLS {
            anyhow::bail!(
                "keypoint_grid_cells must be at most {MAX_KEYPOINT_GRID_CELLS} cells a side (0: off; a box's cells would be a few pixels wide), found {}",
                l.keypoint_grid_cells
            );
        }
        let small =
            stereograsp::perception::features::refine::RefineConfig::default().half_window_px;
        let wide = l.wide_refine_half_window_px;
        if wide != 0 && !(wide > small && wide <= MAX_WIDE_REFINE_HALF_WINDOW_PX) {
            anyhow::bail!(
                "wide_refine_half_window_px must be 0 (off) or larger than the refinement's own half-size ({small}) and at most {MAX_WIDE_REFINE_HALF_WINDOW_PX}, found {wide}"
            );
        }
        let reach = stereograsp::perception::features::refine::RefineConfig::default().search_px;
        let search = l.wide_search_px;
        if search != 0 && !(search > reach && search <= MAX_WIDE_SEARCH_PX) {
            anyhow::bail!(
                "wide_search_px must be 0 (off) or wider than the refinement's own search ({reach}) and at most {MAX_WIDE_SEARCH_PX}, found {search}"
            );
        }
        if !(l.depth_range_m[0] > 0.0 && l.depth_range_m[1] > l.depth_range_m[0]) {
            anyhow::bail!(
                "depth_range_m must be [near, far] with 0 < near < far, found {:?}",
                l.depth_range_m
            );
        }
        if !(l.max_box_excess_px >= 0.0 && l.max_box_excess_fraction >= 0.0) {
            anyhow::bail!(
                "max_box_excess_px and max_box_excess_fraction must be >= 0, found {} and {}",
                l.max_box_excess_px,
                l.max_box_excess_fraction
            );
        }
        if !(l.max_box_shortfall_px >= 0.0 && l.max_box_shortfall_fraction >= 0.0) {
            anyhow::bail!(
                "max_box_shortfall_px and max_box_shortfall_fraction must be >= 0, found {} and {}",
                l.max_box_shortfall_px,
                l.max_box_shortfall_fraction
            );
        }
        if !(l.band_excess_factor >= 1.0 && l.band_excess_factor.is_finite()) {
            anyhow::bail!(
                "band_excess_factor must be a finite factor >= 1 of the box excess tolerance (1: off), found {}",
                l.band_excess_factor
            );
        }
        if l.band_min_votes == 0 {
            anyhow::bail!(
                "band_min_votes must be >= 1 (at 0 an edge that no pixel shows would be kept), found 0"
            );
        }
        if !(0.0..=1.0).contains(&l.band_max_table_share) {
            anyhow::bail!(
                "band_max_table_share must be in [0, 1] (the table's votes as a share of the solid's), found {}",
                l.band_max_table_share
            );
        }
        if !(l.band_colour_ratio == 0.0
            || (l.band_colour_ratio >= 1.0 && l.band_colour_ratio.is_finite()))
        {
            anyhow::bail!(
                "band_colour_ratio must be 0 (off) or a finite ratio >= 1 of the nearest colours' distances, found {}",
                l.band_colour_ratio
            );
        }
        if !(l.band_colour_gap >= 0.0 && l.band_colour_gap.is_finite()) {
            anyhow::bail!(
                "band_colour_gap must be a finite distance >= 0 between colours (RGB in [0, 1]), found {}",
                l.band_colour_gap
            );
        }
        let m = &l.model_sigma_px;
        for (shape, sigma) in [
            ("cylinder", m.cylinder),
            ("cone", m.cone),
            ("cube", m.cube),
            ("later_attempt", m.later_attempt),
            ("cone_surface", m.cone_surface),
        ] {
            if !sigma.iter().all(|s| s.is_finite() && *s >= 0.0) {
                anyhow::bail!(
                    "model_sigma_px.{shape} must be [in-plane, height] standard deviations >= 0 in pixels, found {sigma:?}"
                );
            }
        }
        if !(l.duplicate_iou > 0.0 && l.duplicate_iou <= 1.0) {
            anyhow::bail!("duplicate_iou must be in (0, 1], found {}", l.duplicate_iou);
        }
        if !(0.0..=1.0).contains(&l.grasp_height_fraction) {
            anyhow::bail!(
                "grasp_height_fraction must be in [0, 1], found {}",
                l.grasp_height_fraction
            );
        }
        if !(l.box_edge_sigma_px >= 0.0 && l.apex_margin_px >= 0.0 && l.max_apex_change > 0.0) {
            anyhow::bail!(
                "box_edge_sigma_px and apex_margin_px must be >= 0 and max_apex_change > 0, found {}, {} and {}",
                l.box_edge_sigma_px,
                l.apex_margin_px,
                l.max_apex_change
            );
        }
        if !(0.0..=1.0).contains(&l.min_cube_height_to_side) {
            anyhow::bail!(
                "min_cube_height_to_side must be in [0, 1] (0: no check), found {}",
                l.min_cube_height_to_side
            );
        }
        for (key, ratio) in [
            (
                "min_cylinder_height_to_radius",
                l.min_cylinder_height_to_radius,
            ),
            ("min_cone_height_to_radius", l.min_cone_height_to_radius),
        ] {
            if !(ratio >= 0.0 && ratio.is_finite()) {
                anyhow::bail!("{key} must be a number >= 0 (0: no check), found {ratio}");
            }
        }
        let r = &l.rim;
        if !(r.step_m >= 1e-5 && r.rays >= 3 && r.rays <= 3600 && r.half_patch_px >= 1) {
            anyhow::bail!(
                "rim: step_m must be >= 1e-5 m, rays in 3..=3600, half_patch_px >= 1; found step_m {}, rays {}, half_patch_px {}",
                r.step_m,
                r.rays,
                r.half_patch_px
            );
        }
        let c = &l.cone_surface;
        if !((1..=16).contains(&c.stride_px)
            && (1..=8).contains(&c.sweep_subsample)
            && c.sweep_step_px > 0.0
            && c.sweep_step_px <= 5.0
            && c.max_height_m > 0.0
            && c.max_height_m.is_finite()
            && c.radial_band[0] >= 0.0
            && c.radial_band[0] < c.radial_band[1]
            && c.radial_band[1] <= 1.0
            && c.min_zncc > -1.0
            && c.min_zncc <= 1.0
            && c.min_samples >= 10
            && c.max_iterations >= 1
            && c.correlation_factor > 0.0
            && c.correlation_factor.is_finite()
            && c.min_flank_gradient >= 0.0
            && c.min_flank_gradient.is_finite()
            && (0.0..1.0).contains(&c.min_incidence_cosine))
        {
            anyhow::bail!(
                "cone_surface: stride_px must be in 1..=16, sweep_subsample in 1..=8, sweep_step_px in (0, 5] px, max_height_m > 0, radial_band [a, b] with 0 <= a < b <= 1, min_zncc in (-1, 1], min_samples >= 10, max_iterations >= 1, correlation_factor > 0, min_flank_gradient >= 0 and min_incidence_cosine in [0, 1); found {}, {}, {}, {}, {:?}, {}, {}, {}, {}, {} and {}",
                c.stride_px,
                c.sweep_subsample,
                c.sweep_step_px,
                c.max_height_m,
                c.radial_band,
                c.min_zncc,
                c.min_samples,
                c.max_iterations,
                c.correlation_factor,
                c.min_flank_gradient,
                c.min_incidence_cosine
            );
        }
        let t = &l.top_sweep;
        if !((1..=64).contains(&t.stride_px)
            && (100..=1_000_000).contains(&t.max_patches)
            && (1..=15).contains(&t.half_patch_px)
            && t.step_px >= 0.05
            && t.step_px.is_finite()
            && t.agree_zncc > -1.0
            && t.agree_zncc <= 1.0
            && t.min_agreeing >= 1
            && t.max_rival_share > 0.0
            && t.max_rival_share <= 1.0
            && t.peak_half_width_px >= 0.0
            && t.peak_half_width_px.is_finite())
        {
            anyhow::bail!(
                "top_sweep: stride_px must be in 1..=64, max_patches in 100..=1000000, half_patch_px in 1..=15, step_px >= 0.05 px, agree_zncc in (-1, 1], min_agreeing >= 1, max_rival_share in (0, 1] and peak_half_width_px >= 0; found {}, {}, {}, {}, {}, {}, {} and {}",
                t.stride_px,
                t.max_patches,
                t.half_patch_px,
                t.step_px,
                t.agree_zncc,
                t.min_agreeing,
                t.max_rival_share,
                t.peak_half_width_px
            );
        }
        let g = &l.segment;
        if !(g.hue_tolerance_deg > 0.0
            && g.polygon_epsilon_px > 0.0
            && g.centre_fraction > 0.0
            && g.centre_fraction <= 1.0)
        {
            anyhow::bail!(
                "segment: hue_tolerance_deg and polygon_epsilon_px must be > 0 and centre_fraction in (0, 1]; found {}, {}, {}",
                g.hue_tolerance_deg,
                g.polygon_epsilon_px,
                g.centre_fraction
            );
        }
        if l.ransac.max_iterations == 0 || l.ransac.max_iterations > 1_000_000 {
            anyhow::bail!(
                "ransac.max_iterations must be in 1..=1000000, found {}",
                l.ransac.max_iterations
            );
        }
        if !(l.ransac.confidence > 0.0 && l.ransac.confidence < 1.0) {
            anyhow::bail!(
                "ransac.confidence must be in (0, 1), found {}",
                l.ransac.confidence
            );
        }
        Ok(())
    }
}

/// Locate cylinders, cones and cubes in a stereo pair: grasp point, covariance, axis, yaw,
/// size, as JSON with a top-level `objects` list (each `status` `located` or `failed` with
/// its `reason`).
#[derive(Debug, Args)]
pub struct LocateArgs {
    /// Left image (PNG or JPEG, grey or colour, 8 or 16 bit; cubes need colour).
    #[arg(long)]
    pub left: PathBuf,
    /// Right image.
    #[arg(long)]
    pub right: PathBuf,
    /// The rig calibration, any format the project reads (two files for a ROS pair).
    #[arg(long, num_args = 1..=2, value_name = "FILE", required = true)]
    pub calib: Vec<PathBuf>,
    /// Localisation config (TOML).
    #[arg(long, value_name = "FILE", default_value = DEFAULT_CONFIG)]
    pub config: PathBuf,
    /// The left camera's pose in a frame whose z axis is up (`world_from_left`), as
    /// `x,y,z,qx,qy,qz,qw` (metres, unit quaternion): gives the support plane's normal; its
    /// offset is still fitted to the table.
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "X,Y,Z,QX,QY,QZ,QW",
        allow_hyphen_values = true
    )]
    pub camera_pose: Option<Vec<f64>>,
    /// ONNX Runtime intra-op threads in all (0: one per core), split between the two views'
    /// detectors when the config's `parallel_views` is on.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Where to write the result (JSON).
    #[arg(long)]
    pub json: PathBuf,
    /// Where to write an overlay (PNG): boxes, matches, the fitted outline reprojected and the
    /// grasp point on the left image.
    #[arg(long)]
    pub overlay: Option<PathBuf>,
}

#[derive(Serialize)]
struct Output<'a> {
    left: String,
    right: String,
    detection_ms: f64,
    #[serde(flatten)]
    localisation: &'a Localisation,
}

/// The up direction in the left frame from `world_from_left` given as `x,y,z,qx,qy,qz,qw`.
pub fn up_from_pose(values: &[f64]) -> anyhow::Result<Unit<Vector3<f64>>> {
    let [x, y, z, qx, qy, qz, qw] = <[f64; 7]>::try_from(values).map_err(|_| {
        anyhow::anyhow!(
            "--camera-pose needs 7 numbers x,y,z,qx,qy,qz,qw, found {}",
            values.len()
        )
    })?;
    let world_from_left: Isometry3<f64> =
        stereograsp::geometry::transform::isometry_from_translation_quaternion(
            [x, y, z],
            [qx, qy, qz, qw],
        )
        .map_err(|e| anyhow::anyhow!("--camera-pose: {e}"))?;
    Ok(Unit::new_normalize(
        world_from_left.rotation.inverse() * Vector3::z(),
    ))
}

pub fn run(args: LocateArgs) -> anyhow::Result<()> {
    let file = LocateFileConfig::read(&args.config)?;
    let rig = read_rig(&args.calib, &ReadOptions::default())?;
    let prior = match &args.camera_pose {
        Some(v) => SupportPrior::Up(up_from_pose(v)?),
        None => SupportPrior::None,
    };
    let left_dyn = load_dynamic(&args.left)?;
    let right_dyn = load_dynamic(&args.right)?;
    let size = rig.image_size();
    for (path, img) in [(&args.left, &left_dyn), (&args.right, &right_dyn)] {
        if (img.width(), img.height()) != (size.width_px, size.height_px) {
            anyhow::bail!(
                "{}: image is {}x{}, but the calibration is for {size} images",
                path.display(),
                img.width(),
                img.height()
            );
        }
    }
    let (left_rgb, right_rgb) = (left_dyn.to_rgb8(), right_dyn.to_rgb8());
    let (left, right) = (
        GrayImage::from_dynamic(&left_dyn),
        GrayImage::from_dynamic(&right_dyn),
    );

    let mut detector = file.load_detector(args.threads)?;
    let t0 = Instant::now();
    let (found_left, found_right) = detector.detect(&left_rgb, &right_rgb)?;
    let detection_ms = t0.elapsed().as_secs_f64() * 1e3;
    let pairing = pair_stereo_detections(&rig, &found_left, &found_right, detector.pairing());
    let images = StereoImages {
        left: &left,
        right: &right,
        left_rgb: Some(&left_rgb),
        right_rgb: Some(&right_rgb),
    };
    let localisation = locate_objects(
        &images,
        &rig,
        &pairing.pairs,
        &pairing.unpaired,
        &prior,
        &file.locate,
    )?;
    let out = Output {
        left: args.left.display().to_string(),
        right: args.right.display().to_string(),
        detection_ms,
        localisation: &localisation,
    };
    super::write_file(&args.json, &serde_json::to_string_pretty(&out)?)?;
    let t = &localisation.times;
    println!(
        "detection {detection_ms:.1} ms, features {:.1} ms, triangulation {:.1} ms, support {:.1} ms, fits {:.1} ms",
        t.features_ms, t.triangulation_ms, t.support_ms, t.fit_ms
    );
    for o in &localisation.objects {
        match (o.status, o.grasp_point_in_left_m) {
            (Status::Located, Some(g)) => println!(
                "  {} as {}: grasp [{:.4}, {:.4}, {:.4}] m, {} inliers, {} points in the box",
                o.class,
                o.shape.unwrap_or("?"),
                g[0],
                g[1],
                g[2],
                o.inliers,
                o.points
            ),
            _ => println!(
                "  {}: failed: {}",
                o.class,
                o.reason.as_deref().unwrap_or("")
            ),
        }
    }
    println!("wrote {}", args.json.display());
    if let Some(path) = &args.overlay {
        let canvas = overlay(&left_rgb, &rig, &localisation);
        super::create_parent(path)?;
        canvas
            .save(path)
            .with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

/// The left image with each object's box (green located, red failed), its matches (yellow), the
/// fitted outline reprojected (cyan) and the grasp point (white cross).
pub fn overlay(
    left: &RgbImage,
    rig: &stereograsp::geometry::StereoRig,
    localisation: &Localisation,
) -> RgbImage {
    let mut canvas = left.clone();
    for o in &localisation.objects {
        let colour = if o.status == Status::Located {
            Rgb([60, 220, 60])
        } else {
            Rgb([255, 50, 50])
        };
        let b = o.box_left_px;
        if b.iter().all(|v| v.is_finite()) {
            let x = (b[0] + 0.5).round() as i32;
            let y = (b[1] + 0.5).round() as i32;
            let w = ((b[2] - b[0]).round() as u32).max(1);
            let h = ((b[3] - b[1]).round() as u32).max(1);
            draw_hollow_rect_mut(&mut canvas, Rect::at(x, y).of_size(w, h), colour);
        }
        for (l, _) in &o.matches_px {
            draw_hollow_circle_mut(
                &mut canvas,
                (l[0].round() as i32, l[1].round() as i32),
                2,
                Rgb([255, 220, 0]),
            );
        }
        let projected: Vec<Point2<f64>> = o
            .outline_in_left
            .iter()
            .filter_map(|p| rig.left.project(p))
            .collect();
        for w in projected.windows(2) {
            draw_line_segment_mut(
                &mut canvas,
                (w[0].x as f32, w[0].y as f32),
                (w[1].x as f32, w[1].y as f32),
                Rgb([0, 230, 230]),
            );
        }
        if let Some(g) = o.grasp_point_in_left_m {
            if let Some(uv) = rig.left.project(&nalgebra::Point3::from(g)) {
                for d in -1..=1 {
                    draw_cross_mut(
                        &mut canvas,
                        Rgb([255, 255, 255]),
                        uv.x.round() as i32 + d,
                        uv.y.round() as i32,
                    );
                }
            }
        }
    }
    canvas
}
