//! The input pipeline (method spec §2): photos (with or without masks) → features → masks by
//! co-segmentation → enhancement by DASS → features and masks again on the enhanced photos →
//! the skeleton, given or discovered. What the stages optimise against comes out of
//! [`prepare_inputs`]; its slow steps report progress and honour cancellation through the
//! same [`Hooks`] as the stages.

use std::time::Instant;

use artic3d_diffusion::{Dass, DinoExtractor, ExtractMode};
use artic3d_skeleton::Skeleton;
use artic3d_skeleton::discover::{Discovery, DiscoveryConfig};
use candle_core::Device;

use crate::config::ReconstructConfig;
use crate::data::{FeatureMap, ImageSet};
use crate::error::{CoreError, Result};
use crate::prior::enhance::enhance_images_with;
use crate::semantics::dino::DinoView;
use crate::stages::{Hooks, Progress};

/// The progress stage name of the feature extraction (one step a photo).
pub const FEATURES_STAGE: &str = "features";
/// The progress stage name of the enhancement (one step a score step of a photo).
pub const ENHANCE_STAGE: &str = "enhance";

/// Where the photos' features come from.
pub enum FeatureSource<'a> {
    /// None: the stages run on masks alone (masks are then required).
    None,
    /// Feature maps, one per photo in the collection's order (a feature folder). When the
    /// photos are enhanced, these still describe the photos before enhancement.
    Maps(Vec<FeatureMap>),
    /// A DINO extractor, run on the photos and again on the enhanced photos.
    Extractor {
        /// The model.
        dino: &'a DinoExtractor,
        /// Its resolution mode.
        mode: ExtractMode,
        /// What of each photo it sees (the crop around the animal, as the reference).
        view: DinoView,
    },
}

/// Whether and how the photos are enhanced before the stages (spec §2.5).
pub enum Enhancement<'a> {
    /// Not enhanced.
    None,
    /// Enhanced by DASS with this codec, guided denoiser and schedule.
    Dass(&'a Dass<'a>),
    /// Already enhanced (e.g. a stopped run's `enhanced/` photos): used as they are.
    Photos(ImageSet),
}

/// Where the skeleton comes from.
pub enum SkeletonSource<'a> {
    /// Given by the user.
    Given(Skeleton),
    /// Discovered from the (prepared) masks.
    Discover {
        /// The reference photo's name; `None` lets discovery choose.
        reference: Option<&'a str>,
        /// Discovery settings.
        config: &'a DiscoveryConfig,
    },
}

/// What the input pipeline is given besides the photos.
pub struct InputSources<'a> {
    /// Features.
    pub features: FeatureSource<'a>,
    /// Enhancement.
    pub enhancement: Enhancement<'a>,
    /// Skeleton.
    pub skeleton: SkeletonSource<'a>,
}

/// What the stages run on.
#[derive(Clone, Debug)]
pub struct PreparedInputs {
    /// The photos (enhanced when asked) with their masks and features.
    pub inputs: ImageSet,
    /// The skeleton.
    pub skeleton: Skeleton,
    /// The discovery, when the skeleton was discovered.
    pub discovery: Option<Discovery>,
    /// Whether the photos were enhanced (by DASS here, or given enhanced).
    pub enhanced: bool,
    /// Seconds spent enhancing (0 when the photos were given enhanced).
    pub enhance_seconds: f64,
    /// What the caller should know (given features describing photos before enhancement).
    pub notes: Vec<String>,
}

/// Runs the input pipeline on `photos` (spec §2, in the reference's order): features from
/// the source; masks by co-segmentation of the features for a collection without masks;
/// enhancement, after which DINO describes the enhanced photos again and masks are
/// co-segmented again unless the user gave them; then the skeleton, discovered from the
/// final masks when none is given (its azimuth ramp and image names dropped: without part
/// clusters it cannot tell left from right, and the stages' own pose search is stronger).
///
/// Progress reaches `hooks.progress` per photo of the feature extraction ([`FEATURES_STAGE`])
/// and per score step of the enhancement ([`ENHANCE_STAGE`]), with `loss: None`;
/// `hooks.cancel` is checked before each of those steps, so a cancelled run stops within one
/// score step with [`CoreError::Cancelled`] and returns nothing partial.
///
/// # Errors
/// Photos without masks and without features ([`CoreError::Input`]); feature maps that do
/// not fit the photos; model, tensor and discovery errors; [`CoreError::Cancelled`].
pub fn prepare_inputs(
    photos: ImageSet,
    sources: InputSources<'_>,
    config: &ReconstructConfig,
    seed: u64,
    device: &Device,
    hooks: Hooks<'_>,
) -> Result<PreparedInputs> {
    let InputSources { features, enhancement, skeleton } = sources;
    let mut notes = Vec::new();
    let user_masks = photos.has_masks();
    let inputs = match &features {
        FeatureSource::None => photos,
        FeatureSource::Maps(maps) => photos.with_features(maps.clone())?,
        FeatureSource::Extractor { dino, mode, view } => {
            let maps = extract(&photos, dino, *mode, *view, &hooks)?;
            photos.with_features(maps)?
        }
    };
    let inputs = with_estimated_masks(inputs, config)?;
    let (inputs, enhanced, enhance_seconds) = match enhancement {
        Enhancement::None => (inputs, false, 0.0),
        Enhancement::Photos(photos) => {
            let photos = with_colours_of(&inputs, &photos)?;
            (redescribe(photos, &inputs, &features, user_masks, config, &hooks, &mut notes)?, true, 0.0)
        }
        Enhancement::Dass(dass) => {
            let start = Instant::now();
            let photos = enhance(&inputs, dass, config, seed, device, &hooks)?;
            let seconds = start.elapsed().as_secs_f64();
            (redescribe(photos, &inputs, &features, user_masks, config, &hooks, &mut notes)?, true, seconds)
        }
    };
    let (skeleton, discovery) = match skeleton {
        SkeletonSource::Given(s) => (s, None),
        SkeletonSource::Discover { reference, config: discovery_config } => {
            let d = crate::discovery::discover_inputs(&inputs, reference, config.crop_margin, discovery_config, None)?;
            let mut s = d.skeleton.clone();
            s.azimuth.clear();
            s.image_names = None;
            (s, Some(d))
        }
    };
    Ok(PreparedInputs { inputs, skeleton, discovery, enhanced, enhance_seconds, notes })
}

/// Co-segmented masks for a collection without masks (features required).
fn with_estimated_masks(inputs: ImageSet, config: &ReconstructConfig) -> Result<ImageSet> {
    if inputs.has_masks() {
        return Ok(inputs);
    }
    if inputs.features().is_none() {
        return Err(CoreError::Input(
            "the photos have no masks and no features to estimate them from: give masks, a feature folder or a DINO \
             model"
                .into(),
        ));
    }
    let masks = crate::semantics::masks::estimate_masks(&inputs, &config.semantics)?;
    inputs.with_masks(masks)
}

/// `inputs` (names, masks) with the colours of `photos`, photo by photo (as
/// [`enhance_images`](crate::enhance_images) returns them: no features).
fn with_colours_of(inputs: &ImageSet, photos: &ImageSet) -> Result<ImageSet> {
    if photos.len() != inputs.len() {
        return Err(CoreError::Input(format!("{} enhanced photos for a collection of {}", photos.len(), inputs.len())));
    }
    let images = inputs
        .iter()
        .zip(photos.iter())
        .map(|(img, e)| {
            if e.name != img.name || (e.width, e.height) != (img.width, img.height) {
                return Err(CoreError::Input(format!(
                    "the enhanced photo \"{}\" ({}×{}) does not match the photo \"{}\" ({}×{})",
                    e.name, e.width, e.height, img.name, img.width, img.height
                )));
            }
            Ok(crate::data::InputImage { rgb: e.rgb.clone(), ..img.clone() })
        })
        .collect::<Result<Vec<_>>>()?;
    ImageSet::new(images)
}

/// The enhanced photos with features again (DINO runs on them; given maps are kept and
/// noted) and, unless the user gave masks, masks co-segmented from the new features.
fn redescribe(
    enhanced: ImageSet,
    before: &ImageSet,
    features: &FeatureSource<'_>,
    user_masks: bool,
    config: &ReconstructConfig,
    hooks: &Hooks<'_>,
    notes: &mut Vec<String>,
) -> Result<ImageSet> {
    match features {
        FeatureSource::None => Ok(enhanced),
        FeatureSource::Maps(_) => {
            notes.push("the given features describe the photos before enhancement".into());
            let maps = before.features().map(<[FeatureMap]>::to_vec).unwrap_or_default();
            enhanced.with_features(maps)
        }
        FeatureSource::Extractor { dino, mode, view } => {
            let maps = extract(&enhanced, dino, *mode, *view, hooks)?;
            let e = enhanced.with_features(maps)?;
            match user_masks {
                true => Ok(e),
                false => {
                    let masks = crate::semantics::masks::estimate_masks(&e, &config.semantics)?;
                    e.with_masks(masks)
                }
            }
        }
    }
}

/// Whether the cancel flag is set.
fn cancelled(hooks: &Hooks<'_>) -> bool {
    hooks.cancel.is_some_and(|c| c.load(std::sync::atomic::Ordering::Relaxed))
}

fn report(hooks: &Hooks<'_>, stage: &str, iter: usize, iters: usize) {
    if let Some(p) = hooks.progress {
        p(&Progress { stage, iter, iters, loss: None });
    }
}

/// DINO features of every photo, one progress step a photo, cancellable between photos.
fn extract(
    photos: &ImageSet,
    dino: &DinoExtractor,
    mode: ExtractMode,
    view: DinoView,
    hooks: &Hooks<'_>,
) -> Result<Vec<FeatureMap>> {
    if cancelled(hooks) {
        return Err(CoreError::Cancelled);
    }
    crate::semantics::dino::extract_features(photos, dino, mode, view, &mut |i, n| {
        report(hooks, FEATURES_STAGE, i, n);
        !cancelled(hooks)
    })
}

/// DASS enhancement, one progress step a score step, cancellable before each score step.
fn enhance(
    inputs: &ImageSet,
    dass: &Dass<'_>,
    config: &ReconstructConfig,
    seed: u64,
    device: &Device,
    hooks: &Hooks<'_>,
) -> Result<ImageSet> {
    let per_photo = config.enhance.steps.steps;
    let total = inputs.len() * per_photo;
    let mut done = 0;
    // Before each score step: report the steps done so far, then honour a cancel (one set by
    // the progress callback itself stops the very next step).
    let mut step = || -> bool {
        if done > 0 {
            report(hooks, ENHANCE_STAGE, done, total);
        }
        if cancelled(hooks) {
            return false;
        }
        done += 1;
        true
    };
    let out = enhance_images_with(inputs, dass, &config.enhance, seed, device, &mut step)?;
    report(hooks, ENHANCE_STAGE, total, total);
    Ok(out)
}
