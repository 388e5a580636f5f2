//! `artic3d enhance`: DASS input enhancement of a photo folder (method spec §2.5).

use std::path::PathBuf;

use anyhow::Context;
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
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    for img in out.iter() {
        let rgb: Vec<u8> = img.rgb.iter().map(|&v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).collect();
        let buf = image::RgbImage::from_raw(img.width, img.height, rgb).context("image buffer")?;
        let mut bytes = std::io::Cursor::new(Vec::new());
        buf.write_to(&mut bytes, image::ImageFormat::Png)?;
        artic3d::run_folder::write_atomic(&a.out.join(format!("{}.png", img.name)), bytes.get_ref())?;
    }
    println!("enhanced {} photos into {} in {:.1} s", out.len(), a.out.display(), start.elapsed().as_secs_f64());
    Ok(())
}
