//! `stereograsp experiment ...`: repeatable experiments writing tables of figures.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand};

use stereograsp::experiment::rig_model;
use stereograsp::io::calib::{read_rig, ReadOptions};

#[derive(Debug, Subcommand)]
pub enum ExperimentCommand {
    /// The full (non-parallel, imperfect) rig model against the ideal parallel-rig closed form
    /// z = f b / d: a table of 3D error against depth.
    RigModel(RigModelArgs),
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
    print!("{table}");
    write_file(&args.json, &serde_json::to_string_pretty(&report)?)?;
    println!("wrote {}", args.json.display());
    if let Some(md) = &args.markdown {
        write_file(md, &table)?;
        println!("wrote {}", md.display());
    }
    Ok(())
}

fn write_file(path: &PathBuf, text: &str) -> anyhow::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating folder {}", dir.display()))?;
    }
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}
