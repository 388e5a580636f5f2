//! `artic3d eval`.

use std::path::PathBuf;

use anyhow::Context;
use artic3d::core::eval::AnnotationSet;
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
    /// CLIP ViT-B/32 weights folder (not implemented yet: the score is skipped).
    #[arg(long)]
    clip: Option<PathBuf>,
    /// Class name for the CLIP text prompt.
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
    let report = artic3d::evaluate::evaluate_run(&a.run, &ann, masks.as_deref())?;
    let json = serde_json::to_string_pretty(&report)?;
    let out = a.run.join("eval.json");
    std::fs::write(out.with_extension("json.tmp"), json)?;
    std::fs::rename(out.with_extension("json.tmp"), &out)?;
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
    if a.clip.is_some() || a.class_name.is_some() {
        eprintln!("note: CLIP similarity skipped: CLIP ViT-B/32 is not implemented yet");
    } else {
        println!("CLIP: skipped (no --clip weights given; CLIP is not implemented yet)");
    }
    println!("wrote {}", out.display());
    Ok(())
}
