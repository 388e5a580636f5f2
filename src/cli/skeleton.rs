//! `artic3d skeleton`.

use std::path::PathBuf;

use anyhow::Context;
use artic3d::core::discovery::{discover_masks, read_clusters, read_masks};
use artic3d::run_folder::write_discovery;
use artic3d::skeleton::discover::DiscoveryConfig;
use clap::Args;

#[derive(Debug, Args)]
pub struct SkeletonArgs {
    /// Folder of foreground masks (PNG, grey ≥ 128 = foreground).
    #[arg(long)]
    masks: PathBuf,
    /// Folder of part-cluster label maps named like the masks (grey k ≥ 1 = cluster k − 1).
    #[arg(long)]
    clusters: Option<PathBuf>,
    /// The reference image's name (default: the most side-on, most complete mask).
    #[arg(long)]
    reference: Option<String>,
    /// Crop margin around each mask's box (the optimiser's `crop_margin`).
    #[arg(long, default_value_t = 1.25)]
    crop_margin: f64,
    /// Output folder (skeleton.json, skeleton_overlay.png).
    #[arg(long)]
    out: PathBuf,
}

pub fn run(a: SkeletonArgs) -> anyhow::Result<()> {
    anyhow::ensure!(a.crop_margin >= 1.0 && a.crop_margin.is_finite(), "--crop-margin must be ≥ 1");
    let masks = read_masks(&a.masks).with_context(|| format!("reading masks from {}", a.masks.display()))?;
    let clusters = match &a.clusters {
        Some(dir) => {
            Some(read_clusters(dir, &masks).with_context(|| format!("reading clusters from {}", dir.display()))?)
        }
        None => None,
    };
    let d = discover_masks(
        &masks,
        clusters.as_deref(),
        a.reference.as_deref(),
        a.crop_margin,
        &DiscoveryConfig::default(),
    )?;
    write_discovery(&a.out, &d)?;
    let sk = &d.skeleton;
    println!(
        "reference {} ({} of {}): {} joints, {} bones, {} leaves, {} symmetric bone pairs",
        masks[d.reference].name,
        d.reference + 1,
        masks.len(),
        sk.num_joints(),
        sk.num_bones(),
        d.skeleton_2d.leaves().len(),
        sk.symmetric_bone_pairs().len()
    );
    println!("wrote {} and {}", a.out.join("skeleton.json").display(), a.out.join("skeleton_overlay.png").display());
    Ok(())
}
