//! The embeddable entry point: [`Optimizer::builder`] → [`Reconstruction`].

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use artic3d_core::checkpoint::{Checkpoint, CheckpointStore};
use artic3d_core::{CoreError, Hooks, ImageSet, Prior, PriorReport, Progress, ReconstructConfig, Reconstruction};
use artic3d_diffusion::{DinoExtractor, DinoVariant, ExtractMode, Guided};
use artic3d_skeleton::Skeleton;
use artic3d_skeleton::discover::{Discovery, DiscoveryConfig};
use candle_core::Device;

use crate::error::{Error, Result, io_err};
use crate::prior::{PriorChoice, PriorModels};
use crate::run_folder::{CHECKPOINT_FILE, RunFile, RunReport, RunSetup};

/// A progress callback.
pub type ProgressFn = Arc<dyn Fn(&Progress<'_>) + Send + Sync>;

/// Builds a reconstruction of one image collection.
///
/// ```no_run
/// use artic3d::{Optimizer, ReconstructConfig};
/// let rec = Optimizer::builder()
///     .images("photos/")
///     .masks("masks/")
///     .skeleton_file("skeleton.json")
///     .config(ReconstructConfig::fast())
///     .seed(7)
///     .build()?
///     .run()?;
/// println!("{} instances", rec.model.num_instances());
/// # Ok::<(), artic3d::Error>(())
/// ```
#[derive(Default)]
pub struct OptimizerBuilder {
    images: Option<PathBuf>,
    masks: Option<PathBuf>,
    features: Option<PathBuf>,
    dino: Option<(PathBuf, Option<DinoVariant>)>,
    inputs: Option<ImageSet>,
    skeleton: Option<Skeleton>,
    skeleton_file: Option<PathBuf>,
    reference: Option<String>,
    discovery_config: Option<DiscoveryConfig>,
    config: Option<ReconstructConfig>,
    seed: u64,
    device: Option<Device>,
    progress: Option<ProgressFn>,
    cancel: Option<Arc<AtomicBool>>,
    prior: PriorChoice,
    stable_diffusion: Option<PathBuf>,
    class_name: Option<String>,
    enhance: Option<bool>,
    low_memory: bool,
    resume: bool,
    enhanced_photos: Option<PathBuf>,
}

/// A configured reconstruction, ready to [`Optimizer::run`].
pub struct Optimizer {
    inputs: ImageSet,
    skeleton: Skeleton,
    discovery: Option<Discovery>,
    discovery_config: DiscoveryConfig,
    config: ReconstructConfig,
    seed: u64,
    device: Device,
    progress: Option<ProgressFn>,
    cancel: Option<Arc<AtomicBool>>,
    prior: Option<PriorModels>,
    notes: Vec<String>,
    resume: bool,
}

impl Optimizer {
    /// A builder with the `fast` preset, seed 0 and the CPU.
    pub fn builder() -> OptimizerBuilder {
        OptimizerBuilder::default()
    }

    /// The resolved configuration.
    pub fn config(&self) -> &ReconstructConfig {
        &self.config
    }

    /// The skeleton in use.
    pub fn skeleton(&self) -> &Skeleton {
        &self.skeleton
    }

    /// The skeleton discovery, when no skeleton was given.
    pub fn discovery(&self) -> Option<&Discovery> {
        self.discovery.as_ref()
    }

    /// The loaded images.
    pub fn inputs(&self) -> &ImageSet {
        &self.inputs
    }

    /// The seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The settings of skeleton discovery (used when the skeleton was discovered).
    pub fn discovery_config(&self) -> &DiscoveryConfig {
        &self.discovery_config
    }

    /// Everything needed to repeat this run (`run.toml`): the seed, the configuration and,
    /// when the skeleton was discovered, the discovery settings and the reference image.
    pub fn run_file(&self) -> RunFile {
        let mut file = RunFile::new(self.config.clone(), self.seed);
        if let Some(d) = &self.discovery {
            file.reference = self.inputs.images().get(d.reference).map(|i| i.name.clone());
            file.discovery = Some(self.discovery_config.clone());
        }
        file
    }

    /// What the run folder records besides the reconstruction.
    pub fn setup(&self) -> RunSetup<'_> {
        RunSetup {
            file: self.run_file(),
            skeleton: &self.skeleton,
            discovery: self.discovery.as_ref(),
            prior: self.prior_report(),
        }
    }

    /// The diffusion prior of the run so far: mode, class, whether the photos were
    /// enhanced, and notes (why a `PriorChoice::Auto` run has none, a truncated prompt).
    pub fn prior_report(&self) -> PriorReport {
        let mut r = self
            .prior
            .as_ref()
            .map(|p| p.report.clone())
            .unwrap_or_else(|| PriorReport { mode: "none".into(), ..Default::default() });
        r.notes = self.notes.clone();
        r
    }

    /// Runs every stage.
    ///
    /// # Errors
    /// Tensor errors, a non-finite loss, or cancellation.
    pub fn run(&self) -> Result<Reconstruction> {
        self.run_with(None, None)
    }

    /// [`Optimizer::run`] handing a checkpoint to `checkpoint` at every stage boundary, and
    /// resuming from `resume` when given (its fingerprint must be this run's:
    /// [`artic3d_core::CoreError::CheckpointMismatch`] otherwise).
    ///
    /// # Errors
    /// As [`Optimizer::run`], a checkpoint of another run, and the hook's errors.
    pub fn run_with(
        &self,
        checkpoint: Option<&CheckpointStore<'_>>,
        resume: Option<&Checkpoint>,
    ) -> Result<Reconstruction> {
        let progress = self.progress.clone();
        let cb = move |p: &Progress<'_>| {
            if let Some(f) = &progress {
                f(p);
            }
        };
        let hooks = Hooks { progress: Some(&cb), cancel: self.cancel.as_deref(), checkpoint, resume };
        let Some(p) = &self.prior else {
            return Ok(artic3d_core::reconstruct(
                &self.inputs,
                &self.skeleton,
                &self.config,
                self.seed,
                &self.device,
                hooks,
            )?);
        };
        p.with_nets(&self.device, |unet, vae| {
            let guided = Guided::new(unet, p.uncond.clone(), p.cond_instance.clone(), self.config.prior.guidance)?;
            let prior = Prior::new(p.mode, vae, &guided, self.config.prior.clone(), self.seed);
            Ok(artic3d_core::reconstruct_with_prior(
                &self.inputs,
                &self.skeleton,
                &self.config,
                self.seed,
                &self.device,
                hooks,
                Some(&prior),
            )?)
        })
    }

    /// Runs every stage and writes the run folder `out` ([`crate::run_folder::write`]);
    /// returns the report.
    ///
    /// ```no_run
    /// let report = artic3d::Optimizer::builder()
    ///     .images("photos/")
    ///     .masks("masks/")
    ///     .skeleton_file("skeleton.json")
    ///     .build()?
    ///     .run_to("run/")?;
    /// println!("mean IoU {:.3}", report.mean_iou);
    /// # Ok::<(), artic3d::Error>(())
    /// ```
    ///
    /// # Errors
    /// As [`Optimizer::run`], and I/O errors.
    pub fn run_to(&self, out: impl AsRef<Path>) -> Result<RunReport> {
        let start = std::time::Instant::now();
        let out = out.as_ref();
        let path = out.join(CHECKPOINT_FILE);
        let resume = match self.resume && path.is_file() {
            true => {
                let bytes = std::fs::read(&path).map_err(io_err(&path))?;
                Some(
                    Checkpoint::from_bytes(&bytes, &self.device)
                        .map_err(|e| Error::RunContents { path: path.clone(), message: e.to_string() })?,
                )
            }
            false => None,
        };
        std::fs::create_dir_all(out).map_err(io_err(out))?;
        if self.prior.as_ref().is_some_and(|p| p.report.enhanced) {
            // Kept so that a resumed run reads them instead of enhancing again.
            crate::run_folder::write_photos(&out.join(crate::run_folder::ENHANCED_DIR), &self.inputs)?;
        }
        let store = |ck: &Checkpoint| -> artic3d_core::Result<()> {
            Ok(artic3d_render::image_io::write_atomic(&path, &ck.to_bytes()?)?)
        };
        let rec = self.run_with(Some(&store), resume.as_ref()).map_err(|e| match e {
            Error::Core(ref c) if matches!(**c, CoreError::CheckpointMismatch { .. }) => {
                Error::RunContents { path: path.clone(), message: e.to_string() }
            }
            e => e,
        })?;
        let report = crate::run_folder::write(out, &self.setup(), &rec, start.elapsed().as_secs_f64())?;
        // The run folder is complete: the checkpoint has nothing left to resume.
        std::fs::remove_file(&path).map_err(io_err(&path))?;
        Ok(report)
    }
}

impl OptimizerBuilder {
    /// Folder of input PNG images.
    pub fn images(mut self, dir: impl AsRef<Path>) -> Self {
        self.images = Some(dir.as_ref().to_path_buf());
        self
    }

    /// Folder of masks named like the images. Optional with a feature source: images
    /// without a mask get one by co-segmentation of the features; user masks override.
    pub fn masks(mut self, dir: impl AsRef<Path>) -> Self {
        self.masks = Some(dir.as_ref().to_path_buf());
        self
    }

    /// Folder of precomputed descriptors, `NAME.safetensors` per image (tensor `features`
    /// float32 `[D, h, w]` over the whole image, optional `saliency` `[h, w]`): what
    /// `artic3d features` writes, or any extractor's output in that format.
    pub fn features(mut self, dir: impl AsRef<Path>) -> Self {
        self.features = Some(dir.as_ref().to_path_buf());
        self
    }

    /// A DINO model to compute the descriptors with (ARTIC3D's 64×64 key facet and saliency,
    /// spec §2.3): a Hugging Face folder (`config.json` + `model.safetensors`, as
    /// `facebook/dino-vits8` or `facebook/dinov2-small`) or a `.safetensors` file in either
    /// naming. `variant` insists on DINO v1 or v2 (an error otherwise). Ignored when
    /// [`OptimizerBuilder::features`] is given.
    pub fn dino(mut self, path: impl AsRef<Path>, variant: Option<DinoVariant>) -> Self {
        self.dino = Some((path.as_ref().to_path_buf(), variant));
        self
    }

    /// Images already in memory (instead of [`OptimizerBuilder::images`]).
    pub fn inputs(mut self, inputs: ImageSet) -> Self {
        self.inputs = Some(inputs);
        self
    }

    /// The skeleton.
    pub fn skeleton(mut self, skeleton: Skeleton) -> Self {
        self.skeleton = Some(skeleton);
        self
    }

    /// A skeleton JSON file. Without a skeleton or a file, the skeleton is discovered from
    /// the masks ([`artic3d_core::discovery::discover_inputs`]).
    pub fn skeleton_file(mut self, path: impl AsRef<Path>) -> Self {
        self.skeleton_file = Some(path.as_ref().to_path_buf());
        self
    }

    /// The reference image of skeleton discovery (default: chosen automatically).
    pub fn reference(mut self, name: impl Into<String>) -> Self {
        self.reference = Some(name.into());
        self
    }

    /// Settings of skeleton discovery.
    pub fn discovery_config(mut self, config: DiscoveryConfig) -> Self {
        self.discovery_config = Some(config);
        self
    }

    /// The diffusion prior (default: [`PriorChoice::None`]). DASS and SDS need
    /// [`OptimizerBuilder::stable_diffusion`] and [`OptimizerBuilder::class_name`];
    /// [`PriorChoice::Auto`] runs DASS when the weights load and goes on without a prior
    /// (saying why in [`Optimizer::prior_report`]) when they do not.
    pub fn prior(mut self, prior: PriorChoice) -> Self {
        self.prior = prior;
        self
    }

    /// A local Stable Diffusion 2.1-base download in the diffusers layout (`unet/`, `vae/`,
    /// `text_encoder/`, `tokenizer/`), e.g. `stabilityai/stable-diffusion-2-1-base`.
    pub fn stable_diffusion(mut self, dir: impl AsRef<Path>) -> Self {
        self.stable_diffusion = Some(dir.as_ref().to_path_buf());
        self
    }

    /// The animal's class name: the prompt is "A photo of NAME" (the instance stage uses the
    /// part before the first `-`).
    pub fn class_name(mut self, name: impl Into<String>) -> Self {
        self.class_name = Some(name.into());
        self
    }

    /// Whether a run with a prior first enhances the photos (spec §2.5; default: yes).
    pub fn enhance(mut self, on: bool) -> Self {
        self.enhance = Some(on);
        self
    }

    /// Photos enhanced earlier, `dir/NAME.png` for every image (a run folder's
    /// [`crate::run_folder::ENHANCED_DIR`]): a run that would enhance reads them instead of
    /// enhancing again. `artic3d reconstruct --resume` passes the run folder's own, so a
    /// resumed run skips the enhancement. A missing file, or one of another size than its
    /// photo, is an error when the optimizer is built.
    pub fn enhanced_photos(mut self, dir: impl AsRef<Path>) -> Self {
        self.enhanced_photos = Some(dir.as_ref().to_path_buf());
        self
    }

    /// Drop the Stable Diffusion networks between the enhancement and the instance stages
    /// (they are read again from disk), for machines short of memory.
    pub fn low_memory(mut self, on: bool) -> Self {
        self.low_memory = on;
        self
    }

    /// The configuration (default: [`ReconstructConfig::fast`]).
    pub fn config(mut self, config: ReconstructConfig) -> Self {
        self.config = Some(config);
        self
    }

    /// The random seed (jitter, MLP initialisation).
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    /// The Candle device (default CPU).
    pub fn device(mut self, device: Device) -> Self {
        self.device = Some(device);
        self
    }

    /// A callback after every iteration.
    pub fn progress(mut self, f: impl Fn(&Progress<'_>) + Send + Sync + 'static) -> Self {
        self.progress = Some(Arc::new(f));
        self
    }

    /// A flag that stops the run (with [`artic3d_core::CoreError::Cancelled`]) when set.
    pub fn cancel_flag(mut self, flag: Arc<AtomicBool>) -> Self {
        self.cancel = Some(flag);
        self
    }

    /// Whether [`Optimizer::run_to`] resumes from the run folder's checkpoint
    /// (`OUT/checkpoint.safetensors`, written at every stage boundary and removed when the
    /// folder is complete). Without one the run starts from the beginning; one written by
    /// a run with other inputs, settings or seed is an error. Off by default: a new run
    /// overwrites an old checkpoint.
    pub fn resume(mut self, resume: bool) -> Self {
        self.resume = resume;
        self
    }

    /// Loads the inputs and validates everything.
    ///
    /// # Errors
    /// Missing images or masks; unreadable files; an invalid configuration; a skeleton that
    /// cannot be read or discovered.
    pub fn build(self) -> Result<Optimizer> {
        let inputs = match (self.inputs, &self.images) {
            (Some(i), _) => i,
            (None, Some(dir)) => ImageSet::read_with(dir, self.masks.as_deref())?,
            (None, None) => return Err(Error::NoImages),
        };
        let config = self.config.unwrap_or_default();
        config.validate()?;
        let device = self.device.unwrap_or(Device::Cpu);
        let mut notes = Vec::new();
        let mut prior = PriorModels::open(
            self.prior,
            self.stable_diffusion.as_deref(),
            self.class_name.as_deref(),
            &device,
            &mut notes,
        )?;
        let mut dino_extractor: Option<DinoExtractor> = None;
        let inputs = match (&self.features, &self.dino) {
            (Some(dir), _) => {
                let maps = artic3d_core::read_feature_dir(dir, &inputs.names())?;
                inputs.with_features(maps)?
            }
            (None, Some((path, variant))) => {
                let dino = dino_extractor.insert(DinoExtractor::load(path, &device)?);
                let got = dino.model().config().variant;
                if variant.is_some_and(|v| v != got) {
                    return Err(Error::DinoVariant { path: path.clone(), expected: variant.unwrap_or(got), got });
                }
                let maps = artic3d_core::extract_features(&inputs, dino, ExtractMode::Standard, &|_, _| {})?;
                inputs.with_features(maps)?
            }
            (None, None) => inputs,
        };
        let user_masks = inputs.has_masks();
        let inputs = if inputs.has_masks() {
            inputs
        } else if inputs.features().is_some() {
            let masks = artic3d_core::estimate_masks(&inputs, &config.semantics)?;
            inputs.with_masks(masks)?
        } else {
            return Err(Error::NoMasks { images: self.images.clone().unwrap_or_default() });
        };
        // Enhancement (spec §2.5): the rough masks guide it; everything after reads the
        // enhanced photos — features computed here again, masks estimated again from them.
        let inputs = match prior.as_mut() {
            Some(p) if self.enhance.unwrap_or(true) => {
                let enhanced = match &self.enhanced_photos {
                    Some(dir) => {
                        let e = crate::run_folder::read_photos(dir, &inputs)?;
                        p.report.enhanced = true;
                        notes.push(format!("enhanced photos read from {}", dir.display()));
                        e
                    }
                    None => p.enhance(&inputs, &config.enhance, self.seed, &device)?,
                };
                let enhanced = match (&dino_extractor, inputs.features()) {
                    (Some(dino), _) => {
                        // The extractor loaded for the photos describes the enhanced ones too.
                        let maps = artic3d_core::extract_features(&enhanced, dino, ExtractMode::Standard, &|_, _| {})?;
                        let e = enhanced.with_features(maps)?;
                        if user_masks {
                            e
                        } else {
                            let masks = artic3d_core::estimate_masks(&e, &config.semantics)?;
                            e.with_masks(masks)?
                        }
                    }
                    (None, Some(maps)) => {
                        notes.push("the given features describe the photos before enhancement".into());
                        enhanced.with_features(maps.to_vec())?
                    }
                    (None, None) => enhanced,
                };
                if self.low_memory {
                    p.release();
                }
                enhanced
            }
            _ => inputs,
        };
        let mut discovery = None;
        let discovery_config = self.discovery_config.unwrap_or_default();
        let skeleton = match (self.skeleton, &self.skeleton_file) {
            (Some(s), _) => s,
            (None, Some(p)) => Skeleton::from_json_file(p)?,
            (None, None) => {
                // Discovery from the masks. Its azimuth ramp is dropped: without part
                // clusters it cannot tell left from right, and the optimiser's own pose
                // search is stronger.
                let d = artic3d_core::discovery::discover_inputs(
                    &inputs,
                    self.reference.as_deref(),
                    config.crop_margin,
                    &discovery_config,
                    None,
                )?;
                let mut s = d.skeleton.clone();
                s.azimuth.clear();
                s.image_names = None;
                discovery = Some(d);
                s
            }
        };
        Ok(Optimizer {
            inputs,
            skeleton,
            discovery,
            discovery_config,
            config,
            seed: self.seed,
            device,
            progress: self.progress,
            cancel: self.cancel,
            prior,
            notes,
            resume: self.resume,
        })
    }
}
