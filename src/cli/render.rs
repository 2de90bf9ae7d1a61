//! `stereograsp render`: renders one ground-truth stereo scene and writes its files.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;

use stereograsp::sim::{write_scene, Renderer, SceneConfig, WriteOptions};

/// Render a ground-truth stereo scene from a scene config and a seed.
///
/// Writes left.png, right.png (8-bit RGB), rig.toml (project rig format) and truth.json (object
/// classes, poses, grasp points, boxes and visible fractions; schema in config/scenes/README.md),
/// and optionally depth maps (PFM, metres) and label maps (PNG, object index + 1). The same
/// config and seed always give the same files.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// Scene config (TOML), e.g. config/scenes/tabletop.toml.
    #[arg(long, value_name = "FILE")]
    pub scene: PathBuf,
    /// Scene seed: draws the layout, textures, light and sensor noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Also write depth_left.pfm and depth_right.pfm (f32 metres along each camera's z axis,
    /// NaN where nothing was hit).
    #[arg(long)]
    pub depth: bool,
    /// Also write labels_left.png and labels_right.png (8-bit object index + 1, 0 = background).
    #[arg(long)]
    pub labels: bool,
}

pub fn run(args: RenderArgs) -> anyhow::Result<()> {
    let config = SceneConfig::read(&args.scene)?;
    let start = Instant::now();
    let renderer = Renderer::new(&config)?;
    let setup_s = start.elapsed().as_secs_f64();
    let scene = renderer.render(args.seed)?;
    let render_s = start.elapsed().as_secs_f64() - setup_s;
    let written = write_scene(
        &scene,
        &args.out,
        &WriteOptions {
            depth: args.depth,
            labels: args.labels,
        },
    )?;
    let size = scene.rig.image_size();
    println!(
        "scene `{}` seed {}: {size} stereo pair, rendered in {render_s:.3} s (+ {setup_s:.3} s pixel-ray tables)",
        scene.truth.scene, args.seed
    );
    let counts: Vec<String> = scene
        .truth
        .count_by_class()
        .iter()
        .map(|(class, n)| format!("{n} {}", class.name()))
        .collect();
    println!("objects: {}", counts.join(", "));
    for path in written {
        println!("wrote {}", path.display());
    }
    Ok(())
}
