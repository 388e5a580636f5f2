//! `artic3d enhance`: DASS input enhancement of a photo folder (method spec §2.5).

use std::path::PathBuf;

use artic3d::core::{EnhanceConfig, ImageSet};
use clap::Args;

#[derive(Debug, Args)]
pub struct EnhanceArgs {
    /// Folder of input photos.
    #[arg(long)]
    images: PathBuf,
    /// Folder of foreground masks named like the photos (background noise goes outside them).
    #[arg(long)]
    masks: PathBuf,
    /// A local Stable Diffusion 2.1-base download (diffusers layout).
    #[arg(long)]
    sd: PathBuf,
    /// The animal's class name, for the prompt "A photo of NAME".
    #[arg(long)]
    class: String,
    /// Output folder: one PNG per photo, same names and sizes.
    #[arg(long)]
    out: PathBuf,
    /// Side the crop around each mask is enhanced at (a multiple of 8 for SD).
    #[arg(long, default_value_t = 512)]
    resolution: usize,
    /// Random seed of the noises.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

pub fn run(a: EnhanceArgs) -> anyhow::Result<()> {
    let inputs = ImageSet::read(&a.images, &a.masks)?;
    let cfg = EnhanceConfig { resolution: a.resolution, ..EnhanceConfig::default() };
    let start = std::time::Instant::now();
    let (out, notes) =
        artic3d::enhance_with_stable_diffusion(&inputs, &a.sd, &a.class, &cfg, a.seed, &candle_core::Device::Cpu)?;
    for n in &notes {
        eprintln!("note: {n}");
    }
    artic3d::run_folder::write_photos(&a.out, &out)?;
    println!("enhanced {} photos into {} in {:.1} s", out.len(), a.out.display(), start.elapsed().as_secs_f64());
    Ok(())
}
