//! `artic3d features`: DINO descriptors of a photo collection as a feature folder, with the
//! masks used (given or co-segmented) and the part clusters to look at.

use std::path::PathBuf;

use anyhow::{Context, bail};
use artic3d::run_folder::write_atomic;
use artic3d_core::{
    DinoView, FEATURE_CROP_MARGIN, ImageSet, ReconstructConfig, cluster_overlay, estimate_masks, extract_features,
    feature_path, pixel_clusters,
};
use artic3d_diffusion::{DinoExtractor, DinoVariant, ExtractMode};
use clap::Args;

#[derive(Debug, Args)]
pub struct FeaturesArgs {
    /// Folder of input photos (PNG, JPEG, WebP).
    #[arg(long)]
    images: PathBuf,
    /// A DINO ViT-S/8 model: a `facebook/dino-vits8` folder or a `.safetensors` file.
    #[arg(long, conflicts_with = "dinov2", required_unless_present = "dinov2")]
    dino: Option<PathBuf>,
    /// A DINOv2 model: a `facebook/dinov2-small` folder or a `.safetensors` file.
    #[arg(long)]
    dinov2: Option<PathBuf>,
    /// Masks named like the photos; photos without one get a co-segmented mask.
    #[arg(long)]
    masks: Option<PathBuf>,
    /// Extraction mode.
    #[arg(long, visible_alias = "dino-mode", value_enum, default_value = "standard")]
    mode: super::DinoMode,
    /// Run DINO on the whole photo (squashed to a square) instead of the square crop around
    /// the animal (its mask's box, or the salient cells' box, × 1.5); the files then have no
    /// `box`.
    #[arg(long)]
    whole_image: bool,
    /// Output folder: NAME.safetensors, masks/NAME.png, clusters/NAME.png.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(a: FeaturesArgs) -> anyhow::Result<()> {
    let (path, want) = match (&a.dino, &a.dinov2) {
        (Some(p), _) => (p, DinoVariant::Vit),
        (None, Some(p)) => (p, DinoVariant::Dinov2),
        (None, None) => bail!("give --dino or --dinov2"),
    };
    let dino = DinoExtractor::load(path, &candle_core::Device::Cpu)?;
    let got = dino.model().config().variant;
    if got != want {
        bail!("{}: is a {got:?} model, not {want:?}", path.display());
    }
    let inputs = ImageSet::read_with(&a.images, a.masks.as_deref())?;
    let mode = ExtractMode::from(a.mode);
    let cfg = ReconstructConfig::default();
    let view = if a.whole_image { DinoView::WholeImage } else { DinoView::Crop { margin: FEATURE_CROP_MARGIN } };
    let maps = extract_features(&inputs, &dino, mode, view, &mut |i, n| {
        eprintln!("features {i}/{n}");
        true
    })?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    for (img, map) in inputs.iter().zip(&maps) {
        write_atomic(&feature_path(&a.out, &img.name), &map.to_bytes()?)?;
    }
    let inputs = inputs.with_features(maps)?;
    let inputs = if inputs.has_masks() {
        inputs
    } else {
        let masks = estimate_masks(&inputs, &cfg.semantics)?;
        inputs.with_masks(masks)?
    };
    let clusters = pixel_clusters(&inputs, cfg.crop_margin, &cfg.semantics)?;
    for sub in ["masks", "clusters"] {
        std::fs::create_dir_all(a.out.join(sub)).with_context(|| format!("creating {}/{sub}", a.out.display()))?;
    }
    for (img, labels) in inputs.iter().zip(&clusters) {
        let mask: Vec<u8> = img.mask.iter().map(|&m| if m > 0.0 { 255 } else { 0 }).collect();
        let mask = image::GrayImage::from_raw(img.width, img.height, mask).context("mask size")?;
        write_atomic(
            &a.out.join("masks").join(format!("{}.png", img.name)),
            &png(&image::DynamicImage::ImageLuma8(mask))?,
        )?;
        let overlay = cluster_overlay(&img.rgb, labels, img.width, img.height)?;
        write_atomic(
            &a.out.join("clusters").join(format!("{}.png", img.name)),
            &png(&image::DynamicImage::ImageRgb8(overlay))?,
        )?;
    }
    println!("wrote {} feature files, masks and cluster overlays to {}", inputs.len(), a.out.display());
    Ok(())
}

fn png(img: &image::DynamicImage) -> anyhow::Result<Vec<u8>> {
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)?;
    Ok(bytes)
}
