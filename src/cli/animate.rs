//! `artic3d animate`.

use std::path::PathBuf;

use anyhow::Context;
use artic3d::animate::{AnimateOptions, Motion, animate, write_animation};
use artic3d::diffusion::TdassConfig;
use artic3d::tdass::{TdassOptions, TdassOutcome, fine_tune};
use clap::Args;

#[derive(Debug, Args)]
pub struct AnimateArgs {
    /// The run folder (what `artic3d reconstruct --out` wrote).
    #[arg(long)]
    run: PathBuf,
    /// The instance to animate (an image name: instances/NAME.json).
    #[arg(long)]
    instance: String,
    /// Interpolate from the instance's pose to this instance's pose (played ping-pong)
    /// instead of the reference's sequence (instance → rest → negated offsets).
    #[arg(long, conflicts_with = "keys")]
    to: Option<String>,
    /// A keyframe file (JSON: keys with a `time` in seconds and bone rotations in degrees by
    /// bone name; see docs/guide.md), played once.
    #[arg(long)]
    keys: Option<PathBuf>,
    /// Distinct poses (the reference's sequence has 16; ping-pong playback shows 2N − 2).
    #[arg(long, default_value_t = 16)]
    frames: usize,
    /// Side of the rendered frames, pixels.
    #[arg(long, default_value_t = 256, value_parser = clap::value_parser!(u32).range(16..=4096))]
    size: u32,
    /// Output folder: frames/NNNN.png, animation.gif, NAME_animated.glb.
    #[arg(long)]
    out: PathBuf,
    /// Fine-tune the frames with T-DASS (Stable Diffusion 2.1-base from --sd; frames a
    /// multiple of 8 pixels, the reference uses --size 512). Without weights it is skipped,
    /// with a note, and the rigid animation is written.
    #[arg(long)]
    tdass: bool,
    /// The Stable Diffusion 2.1-base folder (diffusers layout) for --tdass.
    #[arg(long, requires = "tdass")]
    sd: Option<PathBuf>,
    /// The animal's class for the T-DASS prompt ("A photo of CLASS in white background");
    /// defaults to the run's (report.json), when it had a prior.
    #[arg(long, requires = "tdass")]
    class: Option<String>,
    /// T-DASS Adam iterations (the reference's 50; the temporal term is on for the first 46
    /// of 50, the same share of fewer).
    #[arg(long, default_value_t = 50, requires = "tdass", value_parser = clap::value_parser!(u32).range(1..))]
    tdass_iterations: u32,
    /// Seed of T-DASS's noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

pub fn run(a: AnimateArgs) -> anyhow::Result<()> {
    let motion = match (a.to, a.keys) {
        (Some(to), _) => Motion::To(to),
        (None, Some(keys)) => Motion::Keys(keys),
        (None, None) => Motion::Reference,
    };
    let options = AnimateOptions { motion, frames: a.frames, size: a.size as usize };
    let anim = animate(&a.run, &a.instance, &options)
        .with_context(|| format!("animating instance {:?} of {}", a.instance, a.run.display()))?;
    let iterations = a.tdass_iterations as usize;
    let defaults = TdassConfig::default();
    let config = TdassConfig {
        iterations,
        temporal_iterations: (iterations * defaults.temporal_iterations).div_ceil(defaults.iterations),
        ..defaults
    };
    let outcome = if a.tdass {
        let opts = TdassOptions { sd: a.sd, class: a.class, config, seed: a.seed, ..TdassOptions::default() };
        let outcome = fine_tune(&a.run, &a.instance, &anim, &opts, |j, it| {
            eprintln!("T-DASS {}/{iterations}: recon {:.5}, temporal {:.5}", j + 1, it.recon, it.temporal);
        })
        .with_context(|| format!("T-DASS on instance {:?}", a.instance))?;
        match &outcome {
            TdassOutcome::Skipped(why) => {
                eprintln!("note: T-DASS skipped: {why}; writing the rigid animation only")
            }
            TdassOutcome::Tuned(t) => eprintln!(
                "T-DASS: {} frames, temporal loss {:.5} → {:.5} ({:.0} s)",
                t.distinct, t.report.temporal_before, t.report.temporal_after, t.report.seconds
            ),
        }
        Some(outcome)
    } else {
        None
    };
    let written = write_animation(&a.out, &a.instance, &anim, outcome.as_ref(), &config)?;
    println!("animated {}: {} frames → {} ({} files)", a.instance, anim.frames.len(), a.out.display(), written.len());
    Ok(())
}
