//! `stereograsp experiment ...`: repeatable experiments writing tables of figures.

use std::path::PathBuf;

use clap::{Args, Subcommand};

use stereograsp::experiment::rig_model;
use stereograsp::io::calib::{read_rig, ReadOptions};

#[derive(Debug, Subcommand)]
pub enum ExperimentCommand {
    /// The full (non-parallel, imperfect) rig model against the ideal parallel-rig closed form
    /// z = f b / d: a table of 3D error against depth.
    RigModel(RigModelArgs),
    /// The detector on freshly rendered scenes with ground truth: mAP50, recall and precision
    /// at the shipped threshold, box-edge errors, latency.
    Detect(DetectEvalArgs),
    /// The whole chain (shipped detector, pairing, matching, triangulation, shape fits) on
    /// freshly rendered scenes against ground truth, with ablations on the same scenes.
    Locate(LocateEvalArgs),
}

#[derive(Debug, Args)]
pub struct LocateEvalArgs {
    /// Number of scenes.
    #[arg(long, default_value_t = 300)]
    pub scenes: u32,
    /// Scene i is rendered with seed `seed + i` (keep it away from the training seeds).
    #[arg(long, default_value_t = 8_000_000)]
    pub seed: u64,
    /// Scene config to render: the wrist-camera tabletop with every object fully visible.
    #[arg(
        long,
        value_name = "FILE",
        default_value = "config/scenes/tabletop_visible.toml"
    )]
    pub scene_config: PathBuf,
    /// Localisation config (it names the detector config).
    #[arg(long, value_name = "FILE", default_value = super::locate::DEFAULT_CONFIG)]
    pub config: PathBuf,
    /// Use the truth boxes instead of the detector (localisation alone).
    #[arg(long)]
    pub truth_boxes: bool,
    /// Run the shipped chain only, without the ablations.
    #[arg(long)]
    pub no_ablations: bool,
    /// ONNX Runtime intra-op threads in all (0: one per core), split between the two views'
    /// detectors when the config's `parallel_views` is on.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Where to write the report (JSON).
    #[arg(long)]
    pub json: PathBuf,
    /// Folder for the Markdown table and the per-object outcomes (CSV).
    #[arg(long)]
    pub report: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct DetectEvalArgs {
    /// Number of scenes (each gives a left and a right image unless --left-only).
    #[arg(long, default_value_t = 300)]
    pub scenes: u32,
    /// Scene i is rendered with seed `seed + i` (keep it away from the training seeds).
    #[arg(long, default_value_t = 7_000_000)]
    pub seed: u64,
    /// Scene config to render.
    #[arg(
        long,
        value_name = "FILE",
        default_value = "config/scenes/tabletop.toml"
    )]
    pub scene: PathBuf,
    /// Detector config; its confidence threshold is the operating point.
    #[arg(long, value_name = "FILE", default_value = super::detect::DEFAULT_CONFIG)]
    pub config: PathBuf,
    /// The ONNX model, overriding the config's.
    #[arg(long, value_name = "FILE")]
    pub model: Option<PathBuf>,
    /// Evaluate the left images only.
    #[arg(long)]
    pub left_only: bool,
    /// ONNX Runtime intra-op threads (0: one per core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Turn the config's mirror pass (`flip_test`) off: half the inference time.
    #[arg(long)]
    pub no_mirror: bool,
    /// Where to write the report (JSON).
    #[arg(long)]
    pub json: PathBuf,
    /// Also write the table as Markdown here.
    #[arg(long)]
    pub markdown: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct RigModelArgs {
    /// Where to write the report (JSON).
    #[arg(long)]
    pub json: PathBuf,
    /// Also write the table as Markdown here.
    #[arg(long)]
    pub markdown: Option<PathBuf>,
    /// Measure on this rig instead of the two built-in rigs: any calibration format the project
    /// reads (give two files for a ROS left/right pair).
    #[arg(long, num_args = 1..=2, value_name = "FILE")]
    pub calib: Vec<PathBuf>,
    /// Depths in metres, comma separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0.3,0.4,0.5,0.6,0.8,1.0,1.25,1.5,2.0"
    )]
    pub depths_m: Vec<f64>,
    /// Points per depth.
    #[arg(long, default_value_t = 500)]
    pub points: usize,
    /// Pixel noise standard deviation, in pixels.
    #[arg(long, default_value_t = 0.3)]
    pub pixel_sigma_px: f64,
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

pub fn run(command: ExperimentCommand) -> anyhow::Result<()> {
    match command {
        ExperimentCommand::RigModel(args) => run_rig_model(args),
        ExperimentCommand::Detect(args) => run_detect(args),
        ExperimentCommand::Locate(args) => run_locate(args),
    }
}

fn run_rig_model(args: RigModelArgs) -> anyhow::Result<()> {
    if !(args.pixel_sigma_px >= 0.0) {
        anyhow::bail!(
            "--pixel-sigma-px must be >= 0, found {}",
            args.pixel_sigma_px
        );
    }
    if let Some(bad) = args.depths_m.iter().find(|d| !(**d > 0.0)) {
        anyhow::bail!("--depths-m must all be positive, found {bad}");
    }
    let rigs = if args.calib.is_empty() {
        rig_model::builtin_rigs()?
    } else {
        let rig = read_rig(&args.calib, &ReadOptions::default())?;
        let name = args
            .calib
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(" + ");
        vec![(name.clone(), format!("from {name}"), rig)]
    };
    let config = rig_model::RigModelConfig {
        depths_m: args.depths_m,
        points_per_depth: args.points,
        pixel_sigma_px: args.pixel_sigma_px,
        seed: args.seed,
        ..Default::default()
    };
    let report = rig_model::run(&config, &rigs)?;
    let table = rig_model::markdown_table(&report);
    write_report(&report, &table, &args.json, args.markdown.as_deref())
}

fn run_detect(args: DetectEvalArgs) -> anyhow::Result<()> {
    use stereograsp::experiment::detection::{evaluate, markdown, DetectionEvalConfig};
    use stereograsp::sim::{Renderer, SceneConfig};

    let scene = SceneConfig::read(&args.scene)?;
    let renderer = Renderer::new(&scene)?;
    let mut file_config = super::detect::DetectFileConfig::read(&args.config)?;
    let operating = file_config.detector.confidence_threshold;
    // The AP curve needs every candidate: run at a near-zero threshold, judge recall and
    // precision at the config's.
    file_config.detector.confidence_threshold = 0.001;
    file_config.detector.max_detections = 300;
    if args.no_mirror {
        file_config.detector.flip_test = false;
    }
    let model = args
        .model
        .clone()
        .or(file_config.model.clone())
        .ok_or_else(|| anyhow::anyhow!("{}: no `model` given", args.config.display()))?;
    let mut loaded = super::detect::load_with(file_config, &model, args.threads)?;
    let config = DetectionEvalConfig {
        scenes: args.scenes,
        seed: args.seed,
        both_views: !args.left_only,
        operating_confidence: operating,
        ..DetectionEvalConfig::default()
    };
    let bar = indicatif::ProgressBar::new(args.scenes as u64);
    let report = evaluate(loaded.object.as_mut(), &renderer, &config, |done, _| {
        bar.set_position(done as u64)
    })?;
    bar.finish_and_clear();
    let table = markdown(&report);
    // The report names what ran: the model and the detector settings (at the evaluation's
    // threshold; the operating one is `config.operating_confidence`).
    #[derive(serde::Serialize)]
    struct Named<'a> {
        model: &'a std::path::Path,
        detector: &'a stereograsp::perception::detect::DetectorConfig,
        #[serde(flatten)]
        report: &'a stereograsp::experiment::detection::DetectionReport,
    }
    let named = Named {
        model: &model,
        detector: &loaded.config.detector,
        report: &report,
    };
    write_report(&named, &table, &args.json, args.markdown.as_deref())
}

fn run_locate(args: LocateEvalArgs) -> anyhow::Result<()> {
    use stereograsp::experiment::locate::{
        evaluate, markdown, plots, standard_variants, BoxSource, LocateEvalConfig,
    };
    use stereograsp::sim::{Renderer, SceneConfig};

    let file = super::locate::LocateFileConfig::read(&args.config)?;
    let scene = SceneConfig::read(&args.scene_config)?;
    let renderer = Renderer::new(&scene)?;
    let mut variants = standard_variants(&file.locate);
    if args.no_ablations {
        variants.truncate(1);
    }
    let config = LocateEvalConfig {
        scenes: args.scenes,
        seed: args.seed,
        ..LocateEvalConfig::default()
    };
    let bar = indicatif::ProgressBar::new(args.scenes as u64);
    let report = if args.truth_boxes {
        evaluate(
            &renderer,
            &mut BoxSource::Truth,
            &variants,
            &config,
            |done, _| bar.set_position(done as u64),
        )?
    } else {
        let mut detector = file.load_detector(args.threads)?;
        let pairing = detector.pairing().clone();
        evaluate(
            &renderer,
            &mut BoxSource::Detector {
                left: &mut detector.left,
                right: detector
                    .right
                    .as_mut()
                    .map(|d| d as &mut dyn stereograsp::perception::detect::Detector),
                pairing,
            },
            &variants,
            &config,
            |done, _| bar.set_position(done as u64),
        )?
    };
    bar.finish_and_clear();
    let table = markdown(&report);
    let md = args.report.as_ref().map(|d| d.join("locate.md"));
    write_report(&report, &table, &args.json, md.as_deref())?;
    if let Some(dir) = &args.report {
        let mut csv = String::from("variant,scene_seed,class,texture,depth_m,outcome,shape,error_mm,planar_error_mm,height_error_mm,nees,nees_planar,nees_height,yaw_error_deg,reason\n");
        for v in &report.variants {
            for o in &v.outcomes {
                let f = |x: Option<f64>| x.map_or(String::new(), |x| format!("{x:.4}"));
                csv.push_str(&format!(
                    "{},{},{},{},{:.4},{},{},{},{},{},{},{},{},{},{}\n",
                    v.name,
                    o.scene_seed,
                    o.class,
                    o.texture,
                    o.depth_m,
                    o.outcome,
                    o.shape.unwrap_or(""),
                    f(o.error_mm),
                    f(o.planar_error_mm),
                    f(o.height_error_mm),
                    f(o.nees),
                    f(o.nees_planar),
                    f(o.nees_height),
                    f(o.yaw_error_deg),
                    o.reason.as_deref().unwrap_or("")
                ));
            }
        }
        let path = dir.join("objects.csv");
        super::write_file(&path, &csv)?;
        println!("wrote {}", path.display());
        for (name, svg) in plots(&report)? {
            let path = dir.join(name);
            super::write_file(&path, &svg)?;
            println!("wrote {}", path.display());
        }
    }
    Ok(())
}

/// Prints the table, writes the report as JSON and, when asked, the table as Markdown.
fn write_report(
    report: &impl serde::Serialize,
    table: &str,
    json: &std::path::Path,
    markdown: Option<&std::path::Path>,
) -> anyhow::Result<()> {
    print!("{table}");
    super::write_file(json, &serde_json::to_string_pretty(report)?)?;
    println!("wrote {}", json.display());
    if let Some(md) = markdown {
        super::write_file(md, table)?;
        println!("wrote {}", md.display());
    }
    Ok(())
}
