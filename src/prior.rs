//! The diffusion prior of a run: which one the user asked for, the Stable Diffusion models it
//! loads, the prompt embeddings, and the input enhancement.

use std::path::Path;

use artic3d_core::{EnhanceConfig, ImageSet, PriorMode, PriorReport, enhance_images, prompt};
use artic3d_diffusion::{Dass, Guided, NoiseSchedule, SdLoadOptions, SdUnet, SdVae, StableDiffusionFiles};
use candle_core::{Device, Tensor};

use crate::error::{Error, Result};

/// Which diffusion prior a run uses (`--prior`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum PriorChoice {
    /// None: masks (and features) only.
    #[default]
    None,
    /// DASS, the method (needs Stable Diffusion weights).
    Dass,
    /// SDS through the encoder, the baseline (needs Stable Diffusion weights).
    Sds,
    /// DASS when Stable Diffusion weights are given and load, else none (the run says why).
    Auto,
}

/// Stable Diffusion loaded for a run.
pub(crate) struct PriorModels {
    pub mode: PriorMode,
    pub files: StableDiffusionFiles,
    /// `[1, 77, D]` the empty prompt's embedding.
    pub uncond: Tensor,
    /// `[1, 77, D]` "A photo of CLASS" (enhancement, spec §2.5).
    pub cond_full: Tensor,
    /// `[1, 77, D]` "A photo of CLASS-before-the-dash" (instance stage, §8.14).
    pub cond_instance: Tensor,
    /// The UNet and VAE, unless dropped to save memory until they are needed.
    pub nets: Option<(SdUnet, SdVae)>,
    pub report: PriorReport,
}

impl PriorModels {
    /// Resolves the choice against the given folder; `Ok(None)` for no prior (with
    /// `report.notes` saying why under `Auto`).
    pub(crate) fn open(
        choice: PriorChoice,
        sd: Option<&Path>,
        class: Option<&str>,
        device: &Device,
        notes: &mut Vec<String>,
    ) -> Result<Option<Self>> {
        let mode = match choice {
            PriorChoice::None => return Ok(None),
            PriorChoice::Dass | PriorChoice::Auto => PriorMode::Dass,
            PriorChoice::Sds => PriorMode::Sds,
        };
        let files = match (sd, choice) {
            (None, PriorChoice::Auto) => {
                notes.push("no Stable Diffusion folder given: running without a diffusion prior".into());
                return Ok(None);
            }
            (None, _) => return Err(Error::PriorWithoutWeights { prior: mode.name() }),
            (Some(dir), _) => match StableDiffusionFiles::locate(dir) {
                Ok(f) => f,
                Err(e) if choice == PriorChoice::Auto => {
                    notes.push(format!("{e}: running without a diffusion prior"));
                    return Ok(None);
                }
                Err(e) => return Err(e.into()),
            },
        };
        let class = class.map(str::trim).filter(|c| !c.is_empty()).ok_or(Error::NoClassName)?.to_string();
        let prompts = ["".to_string(), prompt(&class, false), prompt(&class, true)];
        let (emb, truncated) = {
            let tokenizer = files.load_tokenizer()?;
            let encoder = files.load_text_encoder(device)?;
            let refs: Vec<&str> = prompts.iter().map(String::as_str).collect();
            encoder.embed_prompts(&tokenizer, &refs)?
        };
        for (p, t) in prompts.iter().zip(&truncated) {
            if *t {
                notes.push(format!("the prompt \"{p}\" is longer than 77 tokens and was truncated"));
            }
        }
        let opts = SdLoadOptions::for_device(device);
        let unet = files.load_unet(opts.unet_dtype, device)?;
        let vae = files.load_vae(device)?;
        let row = |i| emb.narrow(0, i, 1).map_err(artic3d_diffusion::DiffusionError::from);
        let (uncond, cond_full, cond_instance) = (row(0)?, row(1)?, row(2)?);
        let report = PriorReport { mode: mode.name().into(), class: Some(class), ..Default::default() };
        Ok(Some(Self { mode, files, uncond, cond_full, cond_instance, nets: Some((unet, vae)), report }))
    }

    /// Runs `f` on the UNet and VAE, loading them again if they were dropped.
    pub(crate) fn with_nets<R>(&self, device: &Device, f: impl FnOnce(&SdUnet, &SdVae) -> Result<R>) -> Result<R> {
        match &self.nets {
            Some((unet, vae)) => f(unet, vae),
            None => {
                let opts = SdLoadOptions::for_device(device);
                f(&self.files.load_unet(opts.unet_dtype, device)?, &self.files.load_vae(device)?)
            }
        }
    }

    /// Drops the UNet and VAE until they are needed again (they reload from the files).
    pub(crate) fn release(&mut self) {
        self.nets = None;
    }

    /// Runs `f` on the enhancement's DASS (spec §2.5): the VAE, the UNet guided by
    /// "A photo of CLASS" against the empty prompt at `cfg.guidance`, SD's noise schedule.
    pub(crate) fn with_enhancement_dass<R>(
        &self,
        cfg: &EnhanceConfig,
        device: &Device,
        f: impl FnOnce(&Dass<'_>) -> Result<R>,
    ) -> Result<R> {
        self.with_nets(device, |unet, vae| {
            let guided = Guided::new(unet, self.uncond.clone(), self.cond_full.clone(), cfg.guidance)?;
            let schedule = NoiseSchedule::stable_diffusion();
            f(&Dass { codec: vae, score: &guided, schedule: &schedule })
        })
    }

    /// Enhances the photos (spec §2.5) and records the time.
    pub(crate) fn enhance(
        &mut self,
        inputs: &ImageSet,
        cfg: &EnhanceConfig,
        seed: u64,
        device: &Device,
    ) -> Result<ImageSet> {
        let start = std::time::Instant::now();
        let out = self.with_enhancement_dass(cfg, device, |dass| {
            Ok(enhance_images(inputs, dass, cfg, seed, device, |_, _| {})?)
        })?;
        self.report.enhanced = true;
        self.report.enhance_seconds = start.elapsed().as_secs_f64();
        Ok(out)
    }
}

/// Enhances a collection with the Stable Diffusion 2.1-base folder `sd` (spec §2.5: background
/// noise, DASS at t = 100 with 10 score steps and guidance 12, on the crop around each mask,
/// written back over the photo). Returns the enhanced photos (masks unchanged) and notes (a
/// truncated prompt).
///
/// # Errors
/// A missing or malformed Stable Diffusion folder, images without masks, model errors.
pub fn enhance_with_stable_diffusion(
    inputs: &ImageSet,
    sd: &Path,
    class: &str,
    cfg: &EnhanceConfig,
    seed: u64,
    device: &Device,
) -> Result<(ImageSet, Vec<String>)> {
    let mut notes = Vec::new();
    let mut models = PriorModels::open(PriorChoice::Dass, Some(sd), Some(class), device, &mut notes)?
        .ok_or(Error::PriorWithoutWeights { prior: "dass" })?;
    let out = models.enhance(inputs, cfg, seed, device)?;
    Ok((out, notes))
}
