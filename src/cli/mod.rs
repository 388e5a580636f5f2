//! Command-line interface: argument definitions and dispatch.

mod animate;
mod enhance;
mod eval;
mod features;
mod message;
mod reconstruct;
mod render;
mod skeleton;
mod standin;
mod synth;
mod transfer;

use clap::{Parser, Subcommand};
pub use message::error_message;

/// artic3d: articulated 3D animals from photos.
#[derive(Debug, Parser)]
#[command(name = "artic3d", version, about)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Render a rigged glTF into an annotated dataset (images/, masks/, gt.json).
    Synth(synth::SynthArgs),
    /// Render a mesh with a camera into a PNG (mask, soft silhouette, RGB or depth).
    Render(render::RenderArgs),
    /// DINO features of a photo collection (feature files, masks, cluster overlays).
    Features(features::FeaturesArgs),
    /// Enhance photos with Stable Diffusion (DASS, t = 100, 10 score steps), as the method
    /// does before reconstructing.
    Enhance(enhance::EnhanceArgs),
    /// Reconstruct articulated, textured models from a folder of photos and masks.
    Reconstruct(reconstruct::ReconstructArgs),
    /// Animate an instance of a run folder: PNG frames, an animated GIF and a GLB with
    /// rotation channels (the reference's sequence, --to another instance, or --keys).
    Animate(animate::AnimateArgs),
    /// Transfer an instance's texture or pose onto another instance's shape (same run, or
    /// runs with the same skeleton).
    Transfer(transfer::TransferArgs),
    /// Discover a skeleton from a collection's masks (skeleton.json + an overlay PNG).
    Skeleton(skeleton::SkeletonArgs),
    /// Evaluate a run folder: keypoint-transfer PCK, mask IoU, CLIP similarity (eval.json).
    Eval(eval::EvalArgs),
    /// Write DINO-like stand-in descriptors for a rendered set with face-id maps (testing the
    /// feature path without DINO weights).
    StandinFeatures(standin::StandinArgs),
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Synth(a) => synth::run(a),
        Command::Render(a) => render::run(a),
        Command::Reconstruct(a) => reconstruct::run(a),
        Command::Enhance(a) => enhance::run(a),
        Command::Skeleton(a) => skeleton::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Animate(a) => animate::run(a),
        Command::Transfer(a) => transfer::run(a),
        Command::Features(a) => features::run(a),
        Command::StandinFeatures(a) => standin::run(a),
    }
}

/// Parses `WxH`.
pub(crate) fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(|| format!("expected WIDTHxHEIGHT, got {s:?}"))?;
    let w: usize = w.trim().parse().map_err(|_| format!("bad width in {s:?}"))?;
    let h: usize = h.trim().parse().map_err(|_| format!("bad height in {s:?}"))?;
    if w == 0 || h == 0 || w > 16384 || h > 16384 {
        return Err(format!("image size must be 1..=16384 a side, got {w}x{h}"));
    }
    Ok((w, h))
}

/// Parses `A,B` into two floats.
pub(crate) fn parse_pair(s: &str) -> Result<[f64; 2], String> {
    let (a, b) = s.split_once(',').ok_or_else(|| format!("expected MIN,MAX, got {s:?}"))?;
    Ok([
        a.trim().parse().map_err(|_| format!("bad number in {s:?}"))?,
        b.trim().parse().map_err(|_| format!("bad number in {s:?}"))?,
    ])
}

/// DINO's resolution mode (`--dino-mode`), on the square crop around each animal.
#[derive(Debug, Clone, Copy, Default, clap::ValueEnum)]
pub(crate) enum DinoMode {
    /// One pass at 512² (ViT-S/8: 64×64 cells), the method's kept features.
    #[default]
    Standard,
    /// 1024², four 512² quadrants (ViT-S/8: 128×128 cells).
    HighRes,
}

impl From<DinoMode> for artic3d_diffusion::ExtractMode {
    fn from(m: DinoMode) -> Self {
        match m {
            DinoMode::Standard => Self::Standard,
            DinoMode::HighRes => Self::HighRes,
        }
    }
}
