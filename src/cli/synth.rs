//! `artic3d synth`.

use std::path::PathBuf;

use anyhow::Context;
use artic3d_render::asset::Asset;
use artic3d_render::synth::{Background, SynthConfig, synthesize};
use clap::Args;

#[derive(Debug, Args)]
pub struct SynthArgs {
    /// The rigged glTF (.glb or .gltf) to render.
    #[arg(long)]
    asset: PathBuf,
    /// Output folder (images/, masks/, aux/ face ids, rest_mesh.json and gt.json are written
    /// there).
    #[arg(long)]
    out: PathBuf,
    /// Number of images.
    #[arg(long, default_value_t = 12)]
    count: usize,
    /// Image size, WIDTHxHEIGHT.
    #[arg(long, default_value = "256x256", value_parser = super::parse_size)]
    size: (usize, usize),
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Comma-separated animation names to draw poses from (default: all).
    #[arg(long, value_delimiter = ',')]
    animations: Vec<String>,
    /// Comma-separated joint names to project into gt.json (default: all skin joints).
    #[arg(long, value_delimiter = ',')]
    joints: Vec<String>,
    /// Azimuth range in degrees, MIN,MAX (0 = in front, 90 = the animal's left; `60,120` keeps
    /// to one side, like the frames of a video; the end may pass 360 to wrap).
    #[arg(long, default_value = "0,360", value_parser = super::parse_pair, allow_hyphen_values = true)]
    azimuth: [f64; 2],
    /// Elevation range in degrees, MIN,MAX.
    #[arg(long, default_value = "-10,40", value_parser = super::parse_pair, allow_hyphen_values = true)]
    elevation: [f64; 2],
    /// Range of the box's longer side as a fraction of the image, MIN,MAX.
    #[arg(long, default_value = "0.6,0.8", value_parser = super::parse_pair)]
    fill: [f64; 2],
    /// Vertical field of view, degrees.
    #[arg(long, default_value_t = 40.0)]
    fov: f64,
    /// Probability of an occluding rectangle per image.
    #[arg(long, default_value_t = 0.0)]
    occluders: f64,
    /// Probability of truncation (animal partly out of frame) per image.
    #[arg(long, visible_alias = "truncate", default_value_t = 0.0)]
    truncation: f64,
    /// The animal's height as a fraction of the image height, S or MIN,MAX (replaces
    /// --fill): `--size 1280x720 --scale 0.3` is a small animal in a wide frame.
    #[arg(long, value_parser = parse_scale)]
    scale: Option<[f64; 2]>,
    /// Background: `random` (plain, gradient or smooth noise per image), `flat`, `noise`
    /// (per-pixel), or a folder of photos to draw from.
    #[arg(long, default_value = "random", value_parser = parse_background)]
    background: Background,
}

fn parse_scale(s: &str) -> Result<[f64; 2], String> {
    match s.parse::<f64>() {
        Ok(v) => Ok([v, v]),
        Err(_) => super::parse_pair(s),
    }
}

fn parse_background(s: &str) -> Result<Background, String> {
    Ok(match s {
        "random" => Background::Random,
        "flat" => Background::Flat,
        "noise" => Background::Noise,
        dir if std::path::Path::new(dir).is_dir() => Background::Photos(PathBuf::from(dir)),
        other => return Err(format!("expected random, flat, noise or a folder of photos, got {other:?}")),
    })
}

pub fn run(a: SynthArgs) -> anyhow::Result<()> {
    let asset = Asset::load(&a.asset).context("loading the asset")?;
    let cfg = SynthConfig {
        count: a.count,
        width: a.size.0,
        height: a.size.1,
        seed: a.seed,
        animations: a.animations,
        joints: a.joints,
        fov_deg: a.fov,
        azimuth_deg: a.azimuth,
        elevation_deg: a.elevation,
        fill: a.fill,
        occluder_probability: a.occluders,
        truncation_probability: a.truncation,
        scale: a.scale,
        background: a.background,
    };
    let bar = indicatif::ProgressBar::new(cfg.count as u64)
        .with_style(
            indicatif::ProgressStyle::with_template("{msg} {bar:40} {pos}/{len} [{elapsed}]")
                .context("progress style")?,
        )
        .with_message("rendering");
    let summary = synthesize(&asset, &cfg, &a.out, |done, _| bar.set_position(done as u64))?;
    bar.finish_and_clear();
    println!(
        "wrote {} images to {} (mean foreground {:.1}%)",
        summary.names.len(),
        a.out.display(),
        100.0 * summary.mean_coverage
    );
    Ok(())
}
