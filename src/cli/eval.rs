//! `artic3d eval`.

use std::path::PathBuf;

use anyhow::Context;
use artic3d::core::eval::{AnnotationSet, ClipOutcome};
use artic3d::run_folder::{EvalOptions, evaluate_run, write_eval_report};
use clap::Args;

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// A run folder written by `artic3d reconstruct`.
    #[arg(long)]
    run: PathBuf,
    /// Annotations: a `gt.json` (Fox data format).
    #[arg(long)]
    annotations: PathBuf,
    /// Masks folder for IoU at input resolution (default: `masks/` next to the annotations, if present).
    #[arg(long)]
    masks: Option<PathBuf>,
    /// Input photos, for the CLIP image–image score (default: `images/` next to the annotations, if present).
    #[arg(long)]
    images: Option<PathBuf>,
    /// A CLIP ViT-B/32 folder in the Hugging Face layout (`config.json`, `model.safetensors`,
    /// `tokenizer.json`, as in openai/clip-vit-base-patch32); without it CLIP is skipped.
    #[arg(long)]
    clip: Option<PathBuf>,
    /// Class name for the CLIP text prompt "A photo of a CLASS".
    #[arg(long = "class")]
    class_name: Option<String>,
}

pub fn run(a: EvalArgs) -> anyhow::Result<()> {
    let ann = AnnotationSet::from_gt_json(&a.annotations)
        .with_context(|| format!("reading annotations {}", a.annotations.display()))?;
    let masks = a.masks.clone().or_else(|| {
        let d = a.annotations.parent()?.join("masks");
        d.is_dir().then_some(d)
    });
    let images = a.images.clone().or_else(|| {
        let d = a.annotations.parent()?.join("images");
        d.is_dir().then_some(d)
    });
    let clip = match &a.clip {
        Some(dir) => Some(
            artic3d::diffusion::Clip::load(dir, &candle_core::Device::Cpu)
                .with_context(|| format!("loading CLIP from {}", dir.display()))?,
        ),
        None => None,
    };
    let options = EvalOptions {
        masks: masks.as_deref(),
        images: images.as_deref(),
        clip: clip.as_ref(),
        class_name: a.class_name.as_deref(),
    };
    let report = evaluate_run(&a.run, &ann, &options)?;
    let out = write_eval_report(&a.run, &report)?;
    println!(
        "{} instances, {} ordered pairs, {} valid keypoint matches",
        report.instances.len(),
        report.pck.pairs,
        report.pck.valid
    );
    println!("| metric | α = 0.05 | α = 0.1 |\n|---|---:|---:|");
    println!(
        "| PCK (box, mean over pairs) | {:.1} | {:.1} |",
        report.pck.mean_over_pairs[0], report.pck.mean_over_pairs[1]
    );
    println!("| PCK (box, pooled) | {:.1} | {:.1} |", report.pck.pooled[0], report.pck.pooled[1]);
    println!(
        "| PCK (crop, mean over pairs) | {:.1} | {:.1} |",
        report.pck_crop.mean_over_pairs[0], report.pck_crop.mean_over_pairs[1]
    );
    if !report.ious.is_empty() {
        println!("mask IoU (input resolution): {:.4}", report.mean_iou);
    }
    println!("per keypoint (PCK@0.1, box):");
    for (name, v) in report.pck.keypoint_names.iter().zip(&report.pck.per_keypoint) {
        println!("  {name:>18}: {:.1}", v[1]);
    }
    match &report.clip {
        ClipOutcome::Skipped(why) => println!("CLIP: skipped ({why})"),
        ClipOutcome::Scores(c) => {
            let fmt = |v: Option<f64>| v.map_or_else(|| "–".to_string(), |v| format!("{v:.4}"));
            println!(
                "CLIP ViT-B/32, {} views at {}° elevation: image–image {} | image–text {}{}",
                c.views,
                c.elevation_deg,
                fmt(c.mean_image_image),
                fmt(c.mean_image_text),
                c.prompt.as_ref().map_or_else(|| " (no --class given)".to_string(), |p| format!(" (\"{p}\")"))
            );
            if c.mean_image_image.is_none() {
                println!("  image–image skipped: no input images/masks found (--images, --masks)");
            }
        }
    }
    println!("wrote {}", out.display());
    Ok(())
}
