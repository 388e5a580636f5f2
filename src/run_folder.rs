//! The run folder (see `docs/guide.md`): writing a reconstruction's artefacts
//! ([`artic3d_core::export::RunArtefacts`]) as files, the `run.toml` that repeats a run, and
//! reading a run's instances back for evaluation.
//!
//! ```text
//! run.toml                      seed, configuration, discovery settings ([`RunFile`])
//! skeleton.json                 the skeleton used
//! report.json                   IoUs, initial azimuths, stages ([`RunReport`]); written last
//! shared.glb                    the shared rest-pose model
//! model.safetensors             every optimised parameter
//! instances/NAME.{glb,obj,mtl,png,json}
//! renders/NAME_overlay.png      part labels over the working crop
//! renders/NAME_view_AZ.png      novel views
//! renders/skeleton_overlay.png  when the skeleton was discovered
//! enhanced/NAME.png             the enhanced photos, when the prior enhanced them
//! checkpoint.safetensors        while the run is under way (resume with `--resume`)
//! ```
//!
//! Every file is written atomically (a temporary file in the same folder, then renamed).

use std::path::{Path, PathBuf};

use artic3d_core::discovery::discovery_overlay;
use artic3d_core::eval::{AnnotationSet, ClipRequest, EvalReport, LoadedInstance, evaluate_instances, masked_input};
use artic3d_core::export::{
    InstanceRecord, NOVEL_VIEW_AZIMUTHS, RunArtefacts, glb_bytes, png_bytes, safetensors_bytes,
};
use artic3d_core::{CoreError, IMAGE_EXTENSIONS, ImageSet, ReconstructConfig, find_named, read_mask};
use artic3d_diffusion::Clip;
use artic3d_render::asset::Asset;
use artic3d_skeleton::discover::{Discovery, DiscoveryConfig};
use serde::{Deserialize, Serialize};

pub use artic3d_core::export::{RUN_FORMAT_VERSION, RunReport};

/// The checkpoint a run folder holds while its run is under way
/// ([`crate::OptimizerBuilder::resume`]); removed when the folder is complete.
pub const CHECKPOINT_FILE: &str = "checkpoint.safetensors";

/// The folder of a run folder that keeps the enhanced photos (`enhanced/NAME.png`), which a
/// resumed run reads instead of enhancing again ([`crate::OptimizerBuilder::enhanced_photos`]).
pub const ENHANCED_DIR: &str = "enhanced";

use crate::error::{Error, Result, io_err};

/// Writes `inputs`' photos as `dir/NAME.png` (8-bit; exact for enhanced photos, which are
/// 8-bit images).
///
/// # Errors
/// I/O and encoding errors.
pub fn write_photos(dir: &Path, inputs: &ImageSet) -> Result<()> {
    create_dir(dir)?;
    for img in inputs.iter() {
        write_png(&dir.join(format!("{}.png", img.name)), &img.to_rgb8())?;
    }
    Ok(())
}

/// `inputs` with the colours of `dir/NAME.png` for every image NAME (names and masks kept;
/// no features, as [`artic3d_core::enhance_images`] returns them), as [`write_photos`]
/// wrote them.
///
/// # Errors
/// [`Error::RunContents`] naming the file when one is missing, unreadable or of another size.
pub fn read_photos(dir: &Path, inputs: &ImageSet) -> Result<ImageSet> {
    let mut images = Vec::with_capacity(inputs.len());
    for img in inputs.iter() {
        let path = dir.join(format!("{}.png", img.name));
        let bad = |message: String| Error::RunContents { path: path.clone(), message };
        if !path.is_file() {
            return Err(bad(format!("missing: the enhanced photo of \"{}\"", img.name)));
        }
        let rgb = image::open(&path).map_err(|e| bad(e.to_string()))?.into_rgb8();
        let (w, h) = rgb.dimensions();
        let same = img.with_rgb8(&rgb).ok_or_else(|| {
            bad(format!("is {w}×{h}, but the photo \"{}\" is {}×{}", img.name, img.width, img.height))
        })?;
        images.push(same);
    }
    Ok(ImageSet::new(images)?)
}

/// The generator string of the GLBs.
const GENERATOR: &str = concat!("artic3d ", env!("CARGO_PKG_VERSION"));

/// Writes `bytes` to `path` atomically: a temporary file beside it, then renamed over it.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(".tmp");
    let tmp = path.with_file_name(name);
    std::fs::write(&tmp, bytes).map_err(io_err(&tmp))?;
    std::fs::rename(&tmp, path).map_err(|source| {
        let _ = std::fs::remove_file(&tmp);
        Error::Io { path: path.to_path_buf(), source }
    })
}

fn create_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))
}

fn write_png(path: &Path, img: &image::RgbImage) -> Result<()> {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    write_atomic(path, &png_bytes(img, &name)?)
}

fn write_json(path: &Path, value: &impl Serialize) -> Result<()> {
    let json = serde_json::to_string_pretty(value).map_err(|error| Error::Json { path: path.to_path_buf(), error })?;
    write_atomic(path, json.as_bytes())
}

/// `run.toml`: everything needed to repeat a run. `artic3d reconstruct --config run.toml`
/// reads it back (and so does [`read_run_file`]).
///
/// ```toml
/// artic3d = "0.1.0"
/// seed = 0
/// reference = "0003"      # when the skeleton was discovered
///
/// [config]                # the ReconstructConfig
/// size = 256
/// # …
///
/// [discovery]             # when the skeleton was discovered: its DiscoveryConfig
/// junction_merge = 0.8
/// # …
/// ```
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunFile {
    /// The artic3d version that wrote it.
    #[serde(default)]
    pub artic3d: String,
    /// The random seed (absent in a plain configuration file).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// The reference image of skeleton discovery, when the skeleton was discovered.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference: Option<String>,
    /// The resolved configuration.
    pub config: ReconstructConfig,
    /// The skeleton discovery settings, when the skeleton was discovered.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub discovery: Option<DiscoveryConfig>,
}

impl RunFile {
    /// A run file of a configuration and seed (no discovery).
    pub fn new(config: ReconstructConfig, seed: u64) -> Self {
        Self { artic3d: env!("CARGO_PKG_VERSION").into(), seed: Some(seed), reference: None, config, discovery: None }
    }

    /// The run file as TOML text.
    ///
    /// # Errors
    /// Serialisation errors.
    pub fn to_toml(&self) -> std::result::Result<String, toml::ser::Error> {
        toml::to_string_pretty(self)
    }

    /// Parses a run file, or a plain [`ReconstructConfig`] in TOML (a file without the
    /// `artic3d`, `seed`, `config` keys; it has no seed or discovery settings).
    ///
    /// # Errors
    /// Malformed TOML or unknown keys.
    pub fn from_toml(text: &str) -> std::result::Result<Self, toml::de::Error> {
        let table: toml::Table = toml::from_str(text)?;
        if ["artic3d", "seed", "config", "reference", "discovery"].iter().any(|k| table.contains_key(*k)) {
            toml::from_str(text)
        } else {
            Ok(Self {
                artic3d: String::new(),
                seed: None,
                reference: None,
                config: toml::from_str(text)?,
                discovery: None,
            })
        }
    }
}

/// Reads a `run.toml` or a plain configuration TOML ([`RunFile::from_toml`]).
///
/// # Errors
/// An unreadable file, malformed TOML or unknown keys.
pub fn read_run_file(path: &Path) -> Result<RunFile> {
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    RunFile::from_toml(&text).map_err(|e| Error::Toml { path: path.to_path_buf(), error: Box::new(e) })
}

/// A configuration and seed as `run.toml` text ([`RunFile::new`]).
///
/// # Errors
/// Serialisation errors.
pub fn config_to_toml(config: &ReconstructConfig, seed: u64) -> Result<String> {
    RunFile::new(config.clone(), seed)
        .to_toml()
        .map_err(|source| Error::TomlWrite { path: PathBuf::from("run.toml"), error: Box::new(source) })
}

/// What a run folder records besides the reconstruction: the run file, the skeleton used
/// and, when it was discovered, the discovery ([`crate::Optimizer::setup`] gives it).
pub struct RunSetup<'a> {
    /// `run.toml`'s content.
    pub file: RunFile,
    /// The skeleton (`skeleton.json`).
    pub skeleton: &'a artic3d_skeleton::Skeleton,
    /// The skeleton discovery, for its overlay.
    pub discovery: Option<&'a Discovery>,
    /// The diffusion prior's class, notes and enhancement (its mode and per-instance cost
    /// come from the reconstruction).
    pub prior: artic3d_core::PriorReport,
}

/// Writes the run folder of a reconstruction and returns the report. `seconds` is the
/// run's wall-clock time.
///
/// # Errors
/// I/O, export and render errors.
pub fn write(out: &Path, setup: &RunSetup<'_>, rec: &artic3d_core::Reconstruction, seconds: f64) -> Result<RunReport> {
    let mut artefacts = RunArtefacts::new(rec, setup.file.config.export_level, seconds)?;
    let p = &mut artefacts.report.prior;
    p.class.clone_from(&setup.prior.class);
    p.notes.clone_from(&setup.prior.notes);
    p.enhanced = setup.prior.enhanced;
    p.enhance_seconds = setup.prior.enhance_seconds;
    create_dir(&out.join("renders"))?;
    let run_toml = out.join("run.toml");
    let text =
        setup.file.to_toml().map_err(|source| Error::TomlWrite { path: run_toml.clone(), error: Box::new(source) })?;
    write_atomic(&run_toml, text.as_bytes())?;
    write_atomic(&out.join("skeleton.json"), setup.skeleton.to_json_string().as_bytes())?;
    if let Some(d) = setup.discovery {
        write_png(&out.join("renders").join("skeleton_overlay.png"), &discovery_overlay(d)?)?;
    }
    write_artefacts(out, &artefacts)?;
    Ok(artefacts.report)
}

/// Writes a run's artefacts: `shared.glb`, `instances/`, `renders/NAME_*.png`,
/// `model.safetensors` and, last, `report.json`.
///
/// # Errors
/// I/O and encoding errors.
pub fn write_artefacts(out: &Path, a: &RunArtefacts) -> Result<()> {
    let renders = out.join("renders");
    let inst = out.join("instances");
    create_dir(&renders)?;
    create_dir(&inst)?;
    for i in &a.instances {
        write_png(&renders.join(format!("{}_overlay.png", i.name)), &i.overlay)?;
    }
    write_atomic(&out.join("shared.glb"), &glb_bytes(&a.shared, GENERATOR)?)?;
    for i in &a.instances {
        let name = &i.name;
        write_atomic(&inst.join(format!("{name}.glb")), &i.glb(GENERATOR)?)?;
        for (az, view) in NOVEL_VIEW_AZIMUTHS.iter().zip(&i.novel_views) {
            write_png(&renders.join(format!("{name}_view_{az:03}.png")), view)?;
        }
        let obj = i.obj();
        write_png(&inst.join(format!("{name}.png")), &obj.atlas)?;
        write_atomic(&inst.join(format!("{name}.mtl")), obj.mtl.as_bytes())?;
        write_atomic(&inst.join(format!("{name}.obj")), obj.obj.as_bytes())?;
        write_json(&inst.join(format!("{name}.json")), &i.record)?;
    }
    write_atomic(&out.join("model.safetensors"), &safetensors_bytes(&a.parameters)?)?;
    write_json(&out.join("report.json"), &a.report)
}

/// Writes `DIR/skeleton.json` and `DIR/skeleton_overlay.png` of a discovery
/// ([`discovery_overlay`]).
///
/// # Errors
/// I/O errors.
pub fn write_discovery(dir: &Path, d: &Discovery) -> Result<()> {
    create_dir(dir)?;
    write_atomic(&dir.join("skeleton.json"), d.skeleton.to_json_string().as_bytes())?;
    write_png(&dir.join("skeleton_overlay.png"), &discovery_overlay(d)?)
}

/// Reads every `instances/NAME.json` of a run folder and its GLB, sorted by name.
///
/// # Errors
/// Missing or malformed files, or a run without instances.
pub fn load_instances(run: &Path) -> Result<Vec<LoadedInstance>> {
    let dir = run.join("instances");
    let rd = std::fs::read_dir(&dir).map_err(io_err(&dir))?;
    let mut jsons: Vec<_> =
        rd.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|e| e == "json")).collect();
    jsons.sort();
    let mut out = Vec::new();
    for j in jsons {
        let text = std::fs::read_to_string(&j).map_err(io_err(&j))?;
        let record: InstanceRecord =
            serde_json::from_str(&text).map_err(|error| Error::Json { path: j.clone(), error })?;
        let asset = Asset::load(&j.with_extension("glb"))?;
        out.push(LoadedInstance::new(record, asset));
    }
    if out.is_empty() {
        return Err(Error::NoInstances { path: dir });
    }
    Ok(out)
}

/// Writes `RUN/eval.json` and returns its path.
///
/// # Errors
/// I/O errors.
pub fn write_eval_report(run: &Path, report: &EvalReport) -> Result<PathBuf> {
    let path = run.join("eval.json");
    write_json(&path, report)?;
    Ok(path)
}

/// What [`evaluate_run`] needs besides the run folder and the annotations.
#[derive(Default)]
pub struct EvalOptions<'a> {
    /// Input masks (`NAME.png`, or JPEG/WebP), for IoU at input resolution and the masked
    /// CLIP input.
    pub masks: Option<&'a Path>,
    /// Input photos (PNG, JPEG or WebP, read with the masks as an [`ImageSet`]), for the
    /// CLIP image–image score.
    pub images: Option<&'a Path>,
    /// A loaded CLIP ViT-B/32; without it the CLIP score is skipped.
    pub clip: Option<&'a Clip>,
    /// The class name for the prompt "A photo of a CLASS".
    pub class_name: Option<&'a str>,
}

/// Evaluates a run folder ([`artic3d_core::eval::evaluate_instances`] on its instances as
/// read back from `instances/`): PCK (both thresholds), IoU when masks are given, CLIP
/// similarity when a CLIP model is given.
///
/// # Errors
/// Unreadable run files, masks or images, too few annotated instances, CLIP failures.
pub fn evaluate_run(run: &Path, annotations: &AnnotationSet, options: &EvalOptions<'_>) -> Result<EvalReport> {
    let instances = load_instances(run)?;
    // The collection is read once, as `reconstruct` reads it: photos and masks feed IoU and
    // the masked CLIP input; a masks folder alone feeds IoU.
    let set = match (options.images, options.masks) {
        (Some(images), Some(masks)) => Some(ImageSet::read(images, masks)?),
        _ => None,
    };
    let image = |name: &str| set.as_ref().and_then(|s| s.get(name));
    let masks = match options.masks {
        Some(dir) => Some(
            instances
                .iter()
                .map(|inst| {
                    let name = &inst.record.name;
                    let (w, h, mask) = match image(name) {
                        Some(im) => (im.width, im.height, im.mask.clone()),
                        None => {
                            let path = find_named(dir, name, &IMAGE_EXTENSIONS)
                                .ok_or_else(|| CoreError::MissingMask { path: dir.join(name), name: name.clone() })?;
                            read_mask(&path)?
                        }
                    };
                    let [iw, ih] = inst.record.image_size;
                    if (w, h) != (iw, ih) {
                        return Err(CoreError::MaskSize { path: dir.join(name), mask: (w, h), image: (iw, ih) }.into());
                    }
                    Ok(mask)
                })
                .collect::<Result<Vec<_>>>()?,
        ),
        None => None,
    };
    let inputs: Vec<Option<image::RgbImage>> =
        instances.iter().map(|inst| image(&inst.record.name).map(|im| masked_input(im, &inst.record.crop))).collect();
    let clip = match options.clip {
        Some(model) => Ok(ClipRequest { model, inputs: &inputs, class_name: options.class_name }),
        None => Err("no CLIP ViT-B/32 weights given (`--clip FOLDER`)".to_string()),
    };
    Ok(evaluate_instances(&instances, annotations, masks.as_deref(), clip)?)
}
