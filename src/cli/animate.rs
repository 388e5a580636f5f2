//! `artic3d animate`.

use std::path::PathBuf;

use anyhow::Context;
use artic3d::animate::{AnimateOptions, Motion, animate, write_animation};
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
    /// T-DASS fine-tuning of the frames with Stable Diffusion (needs --sd). Not implemented
    /// yet: the rigid animation is written, and a note says so.
    #[arg(long, requires = "sd")]
    tdass: bool,
    /// The Stable Diffusion 2.1-base folder for --tdass.
    #[arg(long, requires = "tdass")]
    sd: Option<PathBuf>,
}

pub fn run(a: AnimateArgs) -> anyhow::Result<()> {
    if a.tdass {
        eprintln!(
            "note: T-DASS (--tdass) is not implemented yet; writing the rigid animation only \
             (the frames are not fine-tuned with Stable Diffusion, --sd is not read)"
        );
    }
    let motion = match (a.to, a.keys) {
        (Some(to), _) => Motion::To(to),
        (None, Some(keys)) => Motion::Keys(keys),
        (None, None) => Motion::Reference,
    };
    let options = AnimateOptions { motion, frames: a.frames, size: a.size as usize };
    let anim = animate(&a.run, &a.instance, &options)
        .with_context(|| format!("animating instance {:?} of {}", a.instance, a.run.display()))?;
    let written = write_animation(&a.out, &a.instance, &anim)?;
    println!("animated {}: {} frames → {} ({} files)", a.instance, anim.frames.len(), a.out.display(), written.len());
    Ok(())
}
