//! `artic3d transfer`: one instance's texture or pose onto another's shape.

use std::path::PathBuf;

use anyhow::Context;
use artic3d::{InstanceRef, TransferWhat};
use clap::{Args, ValueEnum};

#[derive(Debug, Clone, Copy, ValueEnum)]
enum What {
    /// The target's texture on the source's shape.
    Texture,
    /// The target's pose on the source's shape.
    Pose,
}

#[derive(Debug, Args)]
pub struct TransferArgs {
    /// The source instance, `RUN/NAME`: its shape (and rig) is kept.
    #[arg(long)]
    from: String,
    /// The target instance, `RUN/NAME` (the same or another run with the same skeleton):
    /// what is transferred comes from it.
    #[arg(long)]
    to: String,
    /// What to transfer.
    #[arg(long, value_enum)]
    what: What,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(a: TransferArgs) -> anyhow::Result<()> {
    let parse = |s: &str| InstanceRef::parse(s).with_context(|| format!("{s:?}: expected RUN/NAME"));
    let (source, target) = (parse(&a.from)?, parse(&a.to)?);
    let what = match a.what {
        What::Texture => TransferWhat::Texture,
        What::Pose => TransferWhat::Pose,
    };
    let files = artic3d::transfer::transfer(&source, &target, what)?;
    for p in artic3d::transfer::write_transfer(&a.out, &files)? {
        println!("wrote {}", p.display());
    }
    Ok(())
}
