//! The embeddable entry point: [`Optimizer::builder`] → [`Reconstruction`].

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use artic3d_core::checkpoint::{Checkpoint, CheckpointStore};
use artic3d_core::{
    CoreError, DinoView, Enhancement, FeatureMap, FeatureSource, Hooks, ImageSet, InputSources, PreparedInputs, Prior,
    PriorReport, Progress, ReconstructConfig, Reconstruction, SkeletonSource,
};
use artic3d_diffusion::{DinoExtractor, DinoVariant, ExtractMode, Guided};
use artic3d_skeleton::Skeleton;
use artic3d_skeleton::discover::DiscoveryConfig;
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
    dino_mode: Option<ExtractMode>,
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

/// A configured reconstruction, ready to [`Optimizer::run`]: the photos and every source
/// read and validated, the networks loaded; nothing slow has run yet.
pub struct Optimizer {
    photos: ImageSet,
    feature_maps: Option<Vec<FeatureMap>>,
    dino: Option<DinoExtractor>,
    dino_mode: ExtractMode,
    enhance: bool,
    enhanced_photos: Option<ImageSet>,
    skeleton: Option<Skeleton>,
    reference: Option<String>,
    discovery_config: DiscoveryConfig,
    config: ReconstructConfig,
    seed: u64,
    device: Device,
    progress: Option<ProgressFn>,
    cancel: Option<Arc<AtomicBool>>,
    prior: Option<PriorModels>,
    low_memory: bool,
    notes: Vec<String>,
    resume: bool,
    prepared: Option<PreparedInputs>,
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

    /// The photos as read (before features, estimated masks and enhancement).
    pub fn photos(&self) -> &ImageSet {
        &self.photos
    }

    /// What the stages run on, once [`Optimizer::prepare`] (or a run) has made it.
    pub fn prepared(&self) -> Option<&PreparedInputs> {
        self.prepared.as_ref()
    }

    /// The seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The settings of skeleton discovery (used when the skeleton is discovered).
    pub fn discovery_config(&self) -> &DiscoveryConfig {
        &self.discovery_config
    }

    /// Everything needed to repeat this run (`run.toml`): the seed, the configuration and,
    /// when the skeleton was discovered ([`Optimizer::prepare`]), the discovery settings and
    /// the reference image.
    pub fn run_file(&self) -> RunFile {
        let mut file = RunFile::new(self.config.clone(), self.seed);
        if let Some(p) = &self.prepared
            && let Some(d) = &p.discovery
        {
            file.reference = p.inputs.images().get(d.reference).map(|i| i.name.clone());
            file.discovery = Some(self.discovery_config.clone());
        }
        file
    }

    /// The input pipeline ([`artic3d_core::prepare_inputs`]): features, masks by
    /// co-segmentation, enhancement, the skeleton. Runs once (later calls return the same
    /// result), with the builder's progress and cancel hooks: progress reaches them per photo
    /// of the feature extraction and per score step of the enhancement, and a cancel stops
    /// it within one score step with nothing kept. [`Optimizer::run`] calls it first.
    ///
    /// # Errors
    /// Model and tensor errors, a skeleton that cannot be discovered, cancellation.
    pub fn prepare(&mut self) -> Result<&PreparedInputs> {
        if self.prepared.is_none() {
            let prepared = self.prepare_inputs()?;
            if let Some(p) = &mut self.prior {
                p.report.enhanced = prepared.enhanced;
                p.report.enhance_seconds = prepared.enhance_seconds;
                if self.low_memory && prepared.enhanced {
                    p.release();
                }
            }
            self.notes.extend(prepared.notes.iter().cloned());
            self.prepared = Some(prepared);
        }
        Ok(self.prepared.as_ref().expect("prepared above"))
    }

    fn prepare_inputs(&self) -> Result<PreparedInputs> {
        let progress = self.progress.clone();
        let cb = move |p: &Progress<'_>| {
            if let Some(f) = &progress {
                f(p);
            }
        };
        let hooks = Hooks { progress: Some(&cb), cancel: self.cancel.as_deref(), checkpoint: None, resume: None };
        let features = || match (&self.feature_maps, &self.dino) {
            (Some(maps), _) => FeatureSource::Maps(maps.clone()),
            (None, Some(dino)) => FeatureSource::Extractor {
                dino,
                mode: self.dino_mode,
                view: DinoView::Crop { margin: artic3d_core::FEATURE_CROP_MARGIN },
            },
            (None, None) => FeatureSource::None,
        };
        let skeleton = || match &self.skeleton {
            Some(s) => SkeletonSource::Given(s.clone()),
            None => SkeletonSource::Discover { reference: self.reference.as_deref(), config: &self.discovery_config },
        };
        let prepare = |enhancement: Enhancement<'_>| {
            let sources = InputSources { features: features(), enhancement, skeleton: skeleton() };
            artic3d_core::prepare_inputs(self.photos.clone(), sources, &self.config, self.seed, &self.device, hooks)
        };
        Ok(match (&self.prior, &self.enhanced_photos) {
            (Some(_), Some(photos)) if self.enhance => prepare(Enhancement::Photos(photos.clone()))?,
            (Some(p), None) if self.enhance => p.with_enhancement_dass(&self.config.enhance, &self.device, |dass| {
                Ok(prepare(Enhancement::Dass(dass))?)
            })?,
            _ => prepare(Enhancement::None)?,
        })
    }

    /// What the run folder records besides the reconstruction; `None` until
    /// [`Optimizer::prepare`] has run (the skeleton may be discovered there).
    pub fn setup(&self) -> Option<RunSetup<'_>> {
        let prepared = self.prepared.as_ref()?;
        Some(RunSetup {
            file: self.run_file(),
            skeleton: &prepared.skeleton,
            discovery: prepared.discovery.as_ref(),
            prior: self.prior_report(),
        })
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

    /// Prepares the inputs ([`Optimizer::prepare`]) and runs every stage.
    ///
    /// # Errors
    /// Tensor errors, a non-finite loss, or cancellation.
    pub fn run(&mut self) -> Result<Reconstruction> {
        self.run_with(None, None)
    }

    /// [`Optimizer::run`] handing a checkpoint to `checkpoint` at every stage boundary, and
    /// resuming from `resume` when given (its fingerprint must be this run's:
    /// [`artic3d_core::CoreError::CheckpointMismatch`] otherwise).
    ///
    /// # Errors
    /// As [`Optimizer::run`], a checkpoint of another run, and the hook's errors.
    pub fn run_with(
        &mut self,
        checkpoint: Option<&CheckpointStore<'_>>,
        resume: Option<&Checkpoint>,
    ) -> Result<Reconstruction> {
        self.prepare()?;
        let prepared = self.prepared.as_ref().expect("prepared above");
        let progress = self.progress.clone();
        let cb = move |p: &Progress<'_>| {
            if let Some(f) = &progress {
                f(p);
            }
        };
        let hooks = Hooks { progress: Some(&cb), cancel: self.cancel.as_deref(), checkpoint, resume };
        let Some(p) = &self.prior else {
            return Ok(artic3d_core::reconstruct(
                &prepared.inputs,
                &prepared.skeleton,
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
                &prepared.inputs,
                &prepared.skeleton,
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
    pub fn run_to(&mut self, out: impl AsRef<Path>) -> Result<RunReport> {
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
        // Prepared before the folder exists: a failed or cancelled preparation writes nothing.
        let prepared = self.prepare()?;
        std::fs::create_dir_all(out).map_err(io_err(out))?;
        if prepared.enhanced {
            // Kept so that a resumed run reads them instead of enhancing again.
            crate::run_folder::write_photos(&out.join(crate::run_folder::ENHANCED_DIR), &prepared.inputs)?;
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
        let setup = self.setup().expect("run_with prepares the inputs");
        let report = crate::run_folder::write(out, &setup, &rec, start.elapsed().as_secs_f64())?;
        // The run folder is complete: the checkpoint has nothing left to resume.
        std::fs::remove_file(&path).map_err(io_err(&path))?;
        Ok(report)
    }
}

impl OptimizerBuilder {
    /// Folder of photos (PNG, JPEG or WebP; EXIF orientation applied).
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

    /// DINO's resolution mode ([`ExtractMode::Standard`]: 512², 64×64 cells for ViT-S/8; or
    /// the four-quadrant [`ExtractMode::HighRes`]), run on the square crop around each animal
    /// (its mask's box, or the salient cells' box without a mask, ×
    /// [`artic3d_core::FEATURE_CROP_MARGIN`]).
    pub fn dino_mode(mut self, mode: ExtractMode) -> Self {
        self.dino_mode = Some(mode);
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

    /// Reads the photos, masks, features, skeleton and enhanced photos, loads the networks
    /// and validates everything; the slow steps (features, enhancement, discovery) run in
    /// [`Optimizer::prepare`].
    ///
    /// # Errors
    /// Missing images or masks; unreadable files; an invalid configuration; a skeleton file
    /// that cannot be read; weights that are missing or of the wrong shape.
    pub fn build(self) -> Result<Optimizer> {
        let photos = match (self.inputs, &self.images) {
            (Some(i), _) => i,
            (None, Some(dir)) => ImageSet::read_with(dir, self.masks.as_deref())?,
            (None, None) => return Err(Error::NoImages),
        };
        let config = self.config.unwrap_or_default();
        config.validate()?;
        let device = self.device.unwrap_or(Device::Cpu);
        let mut notes = Vec::new();
        let prior = PriorModels::open(
            self.prior,
            self.stable_diffusion.as_deref(),
            self.class_name.as_deref(),
            &device,
            &mut notes,
        )?;
        let (feature_maps, dino) = match (&self.features, &self.dino) {
            (Some(dir), _) => (Some(artic3d_core::read_feature_dir(dir, &photos.names())?), None),
            (None, Some((path, variant))) => {
                let dino = DinoExtractor::load(path, &device)?;
                let got = dino.model().config().variant;
                if variant.is_some_and(|v| v != got) {
                    return Err(Error::DinoVariant { path: path.clone(), expected: variant.unwrap_or(got), got });
                }
                (None, Some(dino))
            }
            (None, None) => (None, None),
        };
        if !photos.has_masks() && feature_maps.is_none() && dino.is_none() {
            return Err(Error::NoMasks { images: self.images.clone().unwrap_or_default() });
        }
        let enhance = self.enhance.unwrap_or(true);
        let enhanced_photos = match (&self.enhanced_photos, &prior) {
            (Some(dir), Some(_)) if enhance => {
                notes.push(format!("enhanced photos read from {}", dir.display()));
                Some(crate::run_folder::read_photos(dir, &photos)?)
            }
            _ => None,
        };
        let skeleton = match (self.skeleton, &self.skeleton_file) {
            (Some(s), _) => Some(s),
            (None, Some(p)) => Some(Skeleton::from_json_file(p)?),
            (None, None) => None,
        };
        Ok(Optimizer {
            photos,
            feature_maps,
            dino,
            dino_mode: self.dino_mode.unwrap_or(ExtractMode::Standard),
            enhance,
            enhanced_photos,
            skeleton,
            reference: self.reference,
            discovery_config: self.discovery_config.unwrap_or_default(),
            config,
            seed: self.seed,
            device,
            progress: self.progress,
            cancel: self.cancel,
            prior,
            low_memory: self.low_memory,
            notes,
            resume: self.resume,
            prepared: None,
        })
    }
}
