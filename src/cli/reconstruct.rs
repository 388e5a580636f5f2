//! `artic3d reconstruct`.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use anyhow::{Context, bail};
use artic3d::run_folder::RunFile;
use artic3d::{Optimizer, ReconstructConfig};
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Preset {
    /// 256 px, fewer iterations: minutes on a laptop CPU.
    Fast,
    /// The reference's numbers (512 px, K = 50, 1000 joint iterations).
    Paper,
}

/// `--prior`.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum PriorArg {
    /// No diffusion prior.
    None,
    /// DASS, the method (needs --sd and --class).
    Dass,
    /// Score distillation through the encoder, the baseline (needs --sd and --class).
    Sds,
    /// DASS when --sd is given and loads, else none (the run says why).
    Auto,
}

impl From<PriorArg> for artic3d::PriorChoice {
    fn from(p: PriorArg) -> Self {
        match p {
            PriorArg::None => Self::None,
            PriorArg::Dass => Self::Dass,
            PriorArg::Sds => Self::Sds,
            PriorArg::Auto => Self::Auto,
        }
    }
}

#[derive(Debug, Args)]
pub struct ReconstructArgs {
    /// Folder of photos (PNG, JPEG or WebP; EXIF orientation applied).
    #[arg(long)]
    images: PathBuf,
    /// Folder of foreground masks named like the images (optional with --features, --dino or
    /// --dinov2: images without one get a mask by co-segmentation of the features).
    #[arg(long)]
    masks: Option<PathBuf>,
    /// Folder of descriptor files (`NAME.safetensors`, tensor `features` [D, h, w], optional
    /// `saliency` [h, w]), as `artic3d features` writes.
    #[arg(long, conflicts_with_all = ["dino", "dinov2"])]
    features: Option<PathBuf>,
    /// A DINO ViT-S/8 model (a `facebook/dino-vits8` folder or a `.safetensors` file) to
    /// compute the features with.
    #[arg(long, conflicts_with = "dinov2")]
    dino: Option<PathBuf>,
    /// A DINOv2 model (a `facebook/dinov2-small` folder or a `.safetensors` file).
    #[arg(long)]
    dinov2: Option<PathBuf>,
    /// DINO's resolution mode, on the square crop around each animal.
    #[arg(long, value_enum, default_value = "standard")]
    dino_mode: super::DinoMode,
    /// Skeleton JSON; without it the skeleton is discovered from the masks.
    #[arg(long)]
    skeleton: Option<PathBuf>,
    /// Reference image of skeleton discovery (default: the most side-on, most complete mask).
    #[arg(long)]
    reference: Option<String>,
    /// A TOML configuration, or the `run.toml` of an earlier run (its seed, discovery
    /// settings and reference image too, unless given here); overrides --preset.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Configuration preset.
    #[arg(long, value_enum, default_value = "fast")]
    preset: Preset,
    /// Random seed (default: the --config run file's, else 0).
    #[arg(long)]
    seed: Option<u64>,
    /// The diffusion prior of the instance stage (and the input enhancement before
    /// everything else).
    #[arg(long, value_enum, default_value = "auto")]
    prior: PriorArg,
    /// A local Stable Diffusion 2.1-base download (diffusers layout: unet/, vae/,
    /// text_encoder/, tokenizer/).
    #[arg(long)]
    sd: Option<PathBuf>,
    /// The animal's class name, for the prompt "A photo of NAME".
    #[arg(long)]
    class: Option<String>,
    /// With a prior: do not enhance the input photos first.
    #[arg(long)]
    no_enhance: bool,
    /// With a prior: drop the Stable Diffusion networks between the enhancement and the
    /// instance stages (read again from disk), for machines short of memory.
    #[arg(long)]
    low_memory: bool,
    /// Output run folder.
    #[arg(long)]
    out: PathBuf,
    /// Resume from the checkpoint a stopped run left in --out (checkpoint.safetensors,
    /// written after every stage); the same images, masks, features, skeleton, settings and
    /// seed are required. Without a checkpoint the run starts from the beginning.
    #[arg(long)]
    resume: bool,
    /// No progress bars.
    #[arg(long)]
    quiet: bool,
}

pub fn run(a: ReconstructArgs) -> anyhow::Result<()> {
    let file = match &a.config {
        Some(p) => artic3d::run_folder::read_run_file(p).context("reading the configuration")?,
        None => RunFile::new(
            match a.preset {
                Preset::Fast => ReconstructConfig::fast(),
                Preset::Paper => ReconstructConfig::paper(),
            },
            0,
        ),
    };
    let bar: Arc<Mutex<Option<(String, ProgressBar)>>> = Arc::new(Mutex::new(None));
    let quiet = a.quiet;
    let bar2 = bar.clone();
    let seed = a.seed.or(file.seed).unwrap_or(0);
    let mut builder = Optimizer::builder().images(&a.images).config(file.config).seed(seed);
    match (&a.skeleton, a.reference.as_ref().or(file.reference.as_ref())) {
        (Some(_), Some(_)) if a.reference.is_some() => {
            bail!("--reference picks the discovery reference; it cannot be used with --skeleton")
        }
        (Some(s), _) => builder = builder.skeleton_file(s),
        (None, Some(r)) => builder = builder.reference(r.clone()),
        (None, None) => {}
    }
    if a.skeleton.is_none()
        && let Some(d) = file.discovery
    {
        builder = builder.discovery_config(d);
    }
    if let Some(f) = &a.features {
        builder = builder.features(f);
    }
    builder = builder.dino_mode(a.dino_mode.into());
    if let Some(p) = &a.dino {
        builder = builder.dino(p, Some(artic3d_diffusion::DinoVariant::Vit));
    }
    if let Some(p) = &a.dinov2 {
        builder = builder.dino(p, Some(artic3d_diffusion::DinoVariant::Dinov2));
    }
    if let Some(m) = &a.masks {
        builder = builder.masks(m);
    }
    builder = builder.prior(a.prior.into()).enhance(!a.no_enhance).low_memory(a.low_memory).resume(a.resume);
    let enhanced = a.out.join(artic3d::run_folder::ENHANCED_DIR);
    if a.resume && a.out.join(artic3d::run_folder::CHECKPOINT_FILE).is_file() && enhanced.is_dir() {
        // The stopped run's enhanced photos: resuming does not enhance again.
        builder = builder.enhanced_photos(enhanced);
    }
    if let Some(sd) = &a.sd {
        builder = builder.stable_diffusion(sd);
    }
    if let Some(c) = &a.class {
        builder = builder.class_name(c.clone());
    }
    let mut opt = builder
        .progress(move |p| {
            if quiet {
                return;
            }
            let Ok(mut g) = bar2.lock() else { return };
            if g.as_ref().is_none_or(|(name, _)| name != p.stage) {
                if let Some((_, b)) = g.take() {
                    b.finish();
                }
                let b = ProgressBar::new(p.iters as u64);
                b.set_style(
                    ProgressStyle::with_template("{prefix:>16} [{bar:30}] {pos}/{len} {msg} ({elapsed})")
                        .unwrap_or_else(|_| ProgressStyle::default_bar())
                        .progress_chars("=> "),
                );
                b.set_prefix(p.stage.to_string());
                *g = Some((p.stage.to_string(), b));
            }
            if let Some((_, b)) = g.as_ref() {
                b.set_position(p.iter as u64);
                match p.loss {
                    Some(loss) => b.set_message(format!("loss {loss:.5}")),
                    None => b.set_message(""),
                }
            }
        })
        .build()?;
    let prepared =
        opt.prepare().map(|p| p.discovery.as_ref().map(|d| (p.inputs[d.reference].name.clone(), d.skeleton.clone())));
    let discovered = match prepared {
        Ok(d) => d,
        Err(e) => {
            if let Ok(mut g) = bar.lock()
                && let Some((_, b)) = g.take()
            {
                b.finish();
            }
            return Err(e.into());
        }
    };
    let prior = opt.prior_report();
    for n in &prior.notes {
        eprintln!("note: {n}");
    }
    if !quiet && prior.mode != "none" {
        let class = prior.class.as_deref().unwrap_or("?");
        match prior.enhanced {
            true => println!("prior: {} (\"{class}\"); photos enhanced in {:.1} s", prior.mode, prior.enhance_seconds),
            false => println!("prior: {} (\"{class}\"); photos not enhanced", prior.mode),
        }
    }
    if let Some((reference, skeleton)) = discovered
        && !quiet
    {
        println!(
            "discovered a skeleton from {reference}: {} joints, {} symmetric bone pairs",
            skeleton.num_joints(),
            skeleton.symmetric_bone_pairs().len()
        );
    }
    let checkpoint = a.out.join(artic3d::run_folder::CHECKPOINT_FILE);
    if a.resume {
        match checkpoint.is_file() {
            true => eprintln!("note: resuming from {}", checkpoint.display()),
            false => eprintln!("note: no checkpoint in {}: starting from the beginning", a.out.display()),
        }
    }
    let summary = opt.run_to(&a.out);
    if let Ok(mut g) = bar.lock()
        && let Some((_, b)) = g.take()
    {
        b.finish();
    }
    let summary = summary.with_context(|| match (a.resume, checkpoint.is_file()) {
        (false, true) => format!("the run stopped; `--resume` continues from {}", checkpoint.display()),
        _ => "the run stopped".to_string(),
    })?;
    println!("wrote {}", a.out.display());
    if summary.prior.mode != "none" {
        let calls: usize = summary.prior.instances.iter().map(|i| i.calls).sum();
        let secs: f64 = summary.prior.instances.iter().map(|i| i.seconds).sum();
        let peak = summary.prior.instances.iter().filter_map(|i| i.peak_rss_bytes).max().unwrap_or(0);
        println!(
            "prior {}: {calls} critic calls over {} instances, {secs:.1} s, peak memory {:.2} GB",
            summary.prior.mode,
            summary.prior.instances.len(),
            peak as f64 / 1e9
        );
    }
    println!(
        "mean silhouette IoU {:.4} over {} images, {:.1} s",
        summary.mean_iou,
        summary.ious.len(),
        summary.seconds
    );
    Ok(())
}
