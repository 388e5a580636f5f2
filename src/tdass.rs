//! T-DASS on an animated instance of a run folder (`artic3d animate --tdass`, method spec
//! §12 steps 3–6): the rigid animation's distinct frames fine-tuned with Stable Diffusion
//! 2.1-base, prompted "A photo of CLASS in white background".
//!
//! Without weights (no `--sd`, or a folder that lacks them) it is skipped, and the outcome
//! says why: the rigid animation is still written.

use std::path::{Path, PathBuf};

use artic3d_core::CoreError;
use artic3d_core::animation::{
    AnimatedInstance, TunedFrames, animation_prompt, crop_camera, distinct_prefix, fine_tune_frames, frame_delays,
    gif_bytes, grid_image, playback_order,
};
use artic3d_core::export::RunReport;
use artic3d_diffusion::{
    Dass, Guided, NoiseSchedule, SdLoadOptions, StableDiffusionFiles, TdassConfig, TdassIteration, TdassReport,
};
use artic3d_render::asset::Asset;
use candle_core::Device;
use image::RgbImage;

use crate::animate::read_record;
use crate::error::{Error, Result};

/// How to fine-tune an animation.
#[derive(Clone, Debug)]
pub struct TdassOptions {
    /// The Stable Diffusion 2.1-base folder (diffusers layout); `None` skips T-DASS.
    pub sd: Option<PathBuf>,
    /// The animal's class for the prompt; `None` reads the run's (`report.json`'s
    /// `prior.class`, when the run had a prior).
    pub class: Option<String>,
    /// Iterations, learning rate, weights, score steps, guidance (the reference's defaults).
    pub config: TdassConfig,
    /// Seed of every noise draw.
    pub seed: u64,
    /// Where the networks run.
    pub device: Device,
}

impl Default for TdassOptions {
    fn default() -> Self {
        Self { sd: None, class: None, config: TdassConfig::default(), seed: 0, device: Device::Cpu }
    }
}

/// The fine-tuned animation.
#[derive(Clone, Debug)]
pub struct TunedAnimation {
    /// The fine-tuned frames, in playback order (one per frame of the rigid animation).
    pub frames: Vec<RgbImage>,
    /// How many distinct frames were fine-tuned (a ping-pong playback shows each once each way).
    pub distinct: usize,
    /// The fine-tuned frames as an animated GIF, timed as the rigid one.
    pub gif: Vec<u8>,
    /// Rigid (left) and fine-tuned (right) side by side, as an animated GIF.
    pub side_by_side: Vec<u8>,
    /// The prompt.
    pub prompt: String,
    /// Losses, the temporal loss before and after, seconds.
    pub report: TdassReport,
}

/// What [`fine_tune`] did.
#[derive(Clone, Debug)]
pub enum TdassOutcome {
    /// Not run, and why (no Stable Diffusion weights).
    Skipped(String),
    /// Run.
    Tuned(Box<TunedAnimation>),
}

/// The class name of a run's prompt, from its `report.json` (`None` when the run had none).
fn run_class(run: &Path) -> Option<String> {
    let text = std::fs::read_to_string(run.join("report.json")).ok()?;
    let report: RunReport = serde_json::from_str(&text).ok()?;
    report.prior.class.filter(|c| !c.trim().is_empty())
}

/// Fine-tunes the frames of `anim` (instance `name` of the run folder `run`, animated by
/// [`crate::animate::animate`]) with T-DASS. Weights are looked for first: without them the
/// outcome is [`TdassOutcome::Skipped`] with the reason. `progress` sees every iteration.
///
/// # Errors
/// [`Error::NoClassName`] when neither the options nor the run name a class; frames whose
/// side the VAE does not divide (8 pixels); malformed weights; a non-finite loss.
pub fn fine_tune(
    run: &Path,
    name: &str,
    anim: &AnimatedInstance,
    opts: &TdassOptions,
    progress: impl FnMut(usize, &TdassIteration),
) -> Result<TdassOutcome> {
    let Some(dir) = &opts.sd else {
        return Ok(TdassOutcome::Skipped("no Stable Diffusion 2.1-base folder was given (--sd DIR)".into()));
    };
    let files = match StableDiffusionFiles::locate(dir) {
        Ok(f) => f,
        Err(e) => return Ok(TdassOutcome::Skipped(format!("no Stable Diffusion weights: {e}"))),
    };
    let class = resolve_class(run, opts.class.as_deref())?;
    let Some(first) = anim.frames.first() else {
        return Err(CoreError::from(artic3d_core::animation::AnimationError::ZeroFrames).into());
    };
    let size = first.width() as usize;
    if !size.is_multiple_of(8) {
        return Err(CoreError::Input(format!(
            "T-DASS needs frames a multiple of 8 pixels a side (--size), not {size}"
        ))
        .into());
    }
    let record = read_record(run, name)?;
    let glb = run.join("instances").join(format!("{name}.glb"));
    let asset = Asset::load(&glb)?;
    let cam = crop_camera(&record, size);
    let k = distinct_prefix(&anim.vertices);

    let prompt = animation_prompt(&class);
    let (emb, _) = {
        let tokenizer = files.load_tokenizer()?;
        let encoder = files.load_text_encoder(&opts.device)?;
        encoder.embed_prompts(&tokenizer, &["", &prompt])?
    };
    let row = |i| emb.narrow(0, i, 1).map_err(artic3d_diffusion::DiffusionError::from);
    let unet = files.load_unet(SdLoadOptions::for_device(&opts.device).unet_dtype, &opts.device)?;
    let vae = files.load_vae(&opts.device)?;
    let guided = Guided::new(&unet, row(0)?, row(1)?, opts.config.guidance)?;
    let schedule = NoiseSchedule::stable_diffusion();
    let dass = Dass { codec: &vae, score: &guided, schedule: &schedule };
    let TunedFrames { frames: tuned, report } = fine_tune_frames(
        &asset.faces,
        &anim.vertices[..k],
        &anim.frames[..k],
        &cam,
        &dass,
        &opts.config,
        opts.seed,
        &opts.device,
        progress,
    )?;
    let order = playback_order(k, anim.frames.len());
    let frames: Vec<RgbImage> = order.iter().map(|&i| tuned[i].clone()).collect();
    let d = frame_delays(&anim.times);
    let gif = gif_bytes(&frames, &d)?;
    let pairs: Vec<RgbImage> =
        anim.frames.iter().zip(&frames).map(|(a, b)| grid_image(&[vec![a.clone(), b.clone()]])).collect();
    let side_by_side = gif_bytes(&pairs, &d)?;
    Ok(TdassOutcome::Tuned(Box::new(TunedAnimation { frames, distinct: k, gif, side_by_side, prompt, report })))
}

/// What `animation.json` records about T-DASS.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
#[serde(tag = "status", rename_all = "lowercase")]
pub enum TdassSummary {
    /// Not asked for.
    Off,
    /// Asked for and skipped.
    Skipped {
        /// Why.
        reason: String,
    },
    /// Run.
    Done {
        /// The prompt.
        prompt: String,
        /// Distinct frames fine-tuned.
        distinct: usize,
        /// Its settings.
        config: TdassConfig,
        /// Its losses and cost.
        report: TdassReport,
    },
}

impl TdassSummary {
    /// The summary of an outcome (`None`: T-DASS was not asked for).
    pub fn of(outcome: Option<&TdassOutcome>, config: &TdassConfig) -> Self {
        match outcome {
            None => Self::Off,
            Some(TdassOutcome::Skipped(reason)) => Self::Skipped { reason: reason.clone() },
            Some(TdassOutcome::Tuned(t)) => {
                Self::Done { prompt: t.prompt.clone(), distinct: t.distinct, config: *config, report: t.report.clone() }
            }
        }
    }
}

/// The class of the prompt: `class` when given and not blank, else the run's
/// (`report.json`'s `prior.class`).
///
/// # Errors
/// [`Error::NoClassName`].
pub fn resolve_class(run: &Path, class: Option<&str>) -> Result<String> {
    class.map(str::to_string).filter(|c| !c.trim().is_empty()).or_else(|| run_class(run)).ok_or(Error::NoClassName)
}
