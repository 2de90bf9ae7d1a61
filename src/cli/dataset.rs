//! `stereograsp dataset`: detector training data, rendered (`synth`) or composed from photos
//! (`compose`).

use std::path::PathBuf;
use std::time::Instant;

use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};

use stereograsp::sim::dataset::{synth_dataset, SynthOptions, YOLO_CLASSES};
use stereograsp::sim::{Renderer, SceneConfig};

#[derive(Debug, Subcommand)]
pub enum DatasetCommand {
    /// Render a domain-randomised YOLO data set (images, labels, data.yaml, index.jsonl).
    Synth(SynthArgs),
    /// Cut objects out of photos on plain backgrounds and paste them onto background images (a
    /// YOLO data set with exact boxes).
    Compose(ComposeArgs),
}

/// Compose a YOLO data set from object photos and background images. Objects: one folder per
/// class (`DIR/<class>/*.png|jpg`), each photo showing one object on a plain background; it is
/// cut out automatically (HSV background model from the photo's border, the largest connected
/// component, hole filling). Each output image gets objects at random scale, rotation,
/// brightness and position on a random background.
#[derive(Debug, Args)]
pub struct ComposeArgs {
    /// Folder of class folders of object photos.
    #[arg(long, value_name = "DIR")]
    pub objects: PathBuf,
    /// Folder of background images.
    #[arg(long, value_name = "DIR")]
    pub backgrounds: PathBuf,
    /// Output folder (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Number of images.
    #[arg(long, default_value_t = 100)]
    pub n: u32,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output image size WxH.
    #[arg(long, default_value = "1280x720", value_parser = super::parse_size)]
    pub size: [u32; 2],
    /// Most objects per image.
    #[arg(long, default_value_t = 4)]
    pub max_objects: u32,
    /// Every n-th image goes to the validation split (0: none).
    #[arg(long, default_value_t = 10)]
    pub val_every: u32,
}

/// Render a YOLO-format data set: both views of each scene as images, one label file per image
/// (`class x_centre y_centre width height`, normalised), `data.yaml` for Ultralytics and
/// `index.jsonl` (scene seed, view, sensor and boxes of every image). Classes: 0 cylinder,
/// 1 cone, 2 cube; distractors are background.
#[derive(Debug, Args)]
pub struct SynthArgs {
    /// Output folder (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Number of scenes; each gives a left and a right image.
    #[arg(long, default_value_t = 100)]
    pub n: u32,
    /// Data-set seed: scene i is rendered with seed `seed * 1000000 + i`.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Scene config to draw scenes from.
    #[arg(long, value_name = "FILE", default_value = "config/scenes/synth.toml")]
    pub scene: PathBuf,
    /// Every n-th scene goes to the validation split (0: no validation split).
    #[arg(long, default_value_t = 10)]
    pub val_every: u32,
    /// Folder of background photos: in half of the views, what lies beyond the table (floor,
    /// walls) is replaced by one of them.
    #[arg(long, value_name = "DIR")]
    pub backgrounds: Option<PathBuf>,
}

pub fn run(command: DatasetCommand) -> anyhow::Result<()> {
    match command {
        DatasetCommand::Synth(args) => run_synth(args),
        DatasetCommand::Compose(args) => run_compose(args),
    }
}

fn run_compose(args: ComposeArgs) -> anyhow::Result<()> {
    use stereograsp::sim::compose::{compose_dataset, ComposeOptions};
    if args.max_objects == 0 {
        anyhow::bail!("--max-objects must be at least 1");
    }
    let options = ComposeOptions {
        images: args.n,
        seed: args.seed,
        size_px: args.size,
        objects_per_image: [1, args.max_objects],
        val_every: args.val_every,
        ..ComposeOptions::default()
    };
    let bar = ProgressBar::new(args.n as u64);
    let start = Instant::now();
    let summary = compose_dataset(
        &args.objects,
        &args.backgrounds,
        &args.out,
        &options,
        |done| bar.set_position(done as u64),
    )?;
    bar.finish_and_clear();
    let sprites: Vec<String> = summary
        .classes
        .iter()
        .zip(&summary.sprites_per_class)
        .map(|(c, n)| format!("{n} {c}"))
        .collect();
    println!(
        "{} images in {:.1} s ({} train + {} val), {} labels; objects cut out: {}; {} objects found no free place",
        args.n,
        start.elapsed().as_secs_f64(),
        summary.train_images,
        summary.val_images,
        summary.labels,
        sprites.join(", "),
        summary.unplaced_objects
    );
    for r in &summary.rejected_photos {
        println!("  skipped {r}");
    }
    println!("wrote {}", summary.data_yaml.display());
    Ok(())
}

fn run_synth(args: SynthArgs) -> anyhow::Result<()> {
    let config = SceneConfig::read(&args.scene)?;
    let renderer = Renderer::new(&config)?;
    let backgrounds = match &args.backgrounds {
        Some(dir) => {
            let files = stereograsp::sim::compose::image_files(dir)?;
            if files.is_empty() {
                anyhow::bail!("{}: no PNG or JPEG background images", dir.display());
            }
            files
                .iter()
                .map(|f| stereograsp::sim::compose::load_rgb(f))
                .collect::<Result<Vec<_>, _>>()?
        }
        None => Vec::new(),
    };
    let options = SynthOptions {
        scenes: args.n,
        seed: args.seed,
        val_every: args.val_every,
        backgrounds,
        ..SynthOptions::default()
    };
    let bar = ProgressBar::new(args.n as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} scenes, {elapsed} elapsed, eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let start = Instant::now();
    let summary = synth_dataset(&renderer, &options, &args.out, |done| {
        bar.set_position(done as u64)
    })?;
    bar.finish_and_clear();
    let per_class: Vec<String> = YOLO_CLASSES
        .iter()
        .zip(summary.labels_per_class)
        .map(|(c, n)| format!("{n} {}", c.name()))
        .collect();
    println!(
        "{} scenes of `{}` (seed {}) in {:.1} s: {} train + {} val images; labels: {}; {} objects too hidden or small to label; {} seeds skipped (no layout)",
        args.n,
        config.name,
        args.seed,
        start.elapsed().as_secs_f64(),
        summary.train_images,
        summary.val_images,
        per_class.join(", "),
        summary.unlabelled_objects,
        summary.skipped_seeds.len()
    );
    println!("wrote {}", summary.data_yaml.display());
    Ok(())
}
