//! Animating an instance of a run folder (`artic3d animate`): the reference's sequence,
//! interpolation to another instance's pose, or a keyframe file, posed by forward
//! kinematics ([`artic3d_core::animation`]) and written as PNG frames, an animated GIF and
//! the instance's GLB with rotation channels.
//!
//! ```text
//! OUT/frames/NNNN.png      the frames, in playback order (0000.png first)
//! OUT/animation.gif        the same frames, looping
//! OUT/NAME_animated.glb    instances/NAME.glb with the sequence as glTF rotation channels
//! OUT/strip.png            the distinct frames in a row (the fine-tuned ones below)
//! OUT/animation.json       frames, times, and what T-DASS did (off / skipped and why / losses)
//! OUT/tdass/NNNN.png       with T-DASS: the fine-tuned frames
//! OUT/animation_tdass.gif  with T-DASS: the same, looping
//! OUT/side_by_side.gif     with T-DASS: rigid | fine-tuned
//! ```
//!
//! Everything is computed before anything is written; each file is written atomically.
//! T-DASS (spec §12 steps 3–6) is [`crate::tdass::fine_tune`].

use std::path::{Path, PathBuf};

use artic3d_core::animation::{AnimatedInstance, Keyframes, REFERENCE_FPS, Sequence, animate_instance, instance_frame};
use artic3d_core::export::InstanceRecord;
use artic3d_core::{ArticulatedModel, CoreError};
use artic3d_render::asset::Asset;
use artic3d_skeleton::Skeleton;
use candle_core::{DType, Device};

use crate::error::{Error, Result, io_err};
use crate::run_folder::write_atomic;
use crate::tdass::{TdassOutcome, TdassSummary};

/// What the poses of the animation are.
#[derive(Clone, Debug, PartialEq)]
pub enum Motion {
    /// The reference's sequence (spec §11, §12 step 2): the instance's pose, through the
    /// rest pose, to the negated offsets, played ping-pong.
    Reference,
    /// From the instance's pose to that of another instance of the run (by name), played
    /// ping-pong.
    To(String),
    /// A keyframe file ([`Keyframes`]), played once.
    Keys(PathBuf),
}

/// How to animate.
#[derive(Clone, Debug, PartialEq)]
pub struct AnimateOptions {
    /// The poses.
    pub motion: Motion,
    /// Distinct poses: the reference sequence's `K` (16 in the reference), the steps of an
    /// interpolation, or the samples of a keyframe file. Ping-pong playback shows `2K − 2`.
    pub frames: usize,
    /// Side of the rendered frames, pixels.
    pub size: usize,
}

impl Default for AnimateOptions {
    fn default() -> Self {
        Self { motion: Motion::Reference, frames: artic3d_core::animation::REFERENCE_FRAMES, size: 256 }
    }
}

/// The names of a run's instances (`instances/*.json`), sorted.
///
/// # Errors
/// An unreadable `instances/` folder.
pub fn instance_names(run: &Path) -> Result<Vec<String>> {
    let dir = run.join("instances");
    let rd = std::fs::read_dir(&dir).map_err(io_err(&dir))?;
    let mut names: Vec<String> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .filter_map(|p| p.file_stem().map(|s| s.to_string_lossy().into_owned()))
        .collect();
    names.sort();
    Ok(names)
}

/// Reads `instances/NAME.json` of a run.
///
/// # Errors
/// [`Error::UnknownInstance`] (listing the run's instances) when there is none of that name;
/// malformed JSON.
pub fn read_record(run: &Path, name: &str) -> Result<InstanceRecord> {
    let path = run.join("instances").join(format!("{name}.json"));
    let valid = !name.is_empty() && !name.contains(['/', '\\']) && name != "." && name != "..";
    if !valid || !path.is_file() {
        return Err(Error::UnknownInstance {
            run: run.to_path_buf(),
            name: name.into(),
            available: instance_names(run)?,
        });
    }
    let text = std::fs::read_to_string(&path).map_err(io_err(&path))?;
    serde_json::from_str(&text).map_err(|error| Error::Json { path, error })
}

/// The run's kinematic model: its skeleton (`skeleton.json`) and rest pose
/// (`bone_rot_rest` of `model.safetensors`) in an [`ArticulatedModel`] (the shapes and
/// instance parameters are not read: animation needs only the kinematics).
///
/// # Errors
/// Missing or malformed files, a rest pose that does not fit the skeleton.
pub fn read_kinematics(run: &Path) -> Result<ArticulatedModel> {
    let sk_path = run.join("skeleton.json");
    let skeleton = Skeleton::from_json_file(&sk_path)?;
    let mut model = ArticulatedModel::new(&skeleton, 1, &[], 1.0, 0, &Device::Cpu)?;
    let path = run.join("model.safetensors");
    let bytes = std::fs::read(&path).map_err(io_err(&path))?;
    let contents = |message: String| Error::RunContents { path: path.clone(), message };
    let st = candle_core::safetensors::SliceSafetensors::new(&bytes).map_err(|e| contents(e.to_string()))?;
    let rest = st.load("bone_rot_rest", &Device::Cpu).map_err(|e| contents(format!("bone_rot_rest: {e}")))?;
    let nb = skeleton.num_bones();
    if rest.dims() != [nb, 3] {
        return Err(contents(format!("bone_rot_rest is {:?}, the skeleton has {nb} bones", rest.dims())));
    }
    model.bone_rot_rest = rest.to_dtype(DType::F32).map_err(CoreError::from)?;
    Ok(model)
}

/// Animates instance `name` of the run folder `run` in memory ([`animate_instance`]).
///
/// # Errors
/// An unknown instance (or `--to` instance), a bad keyframe file, zero frames, unreadable
/// run files.
pub fn animate(run: &Path, name: &str, options: &AnimateOptions) -> Result<AnimatedInstance> {
    if options.frames == 0 {
        return Err(CoreError::from(artic3d_core::animation::AnimationError::ZeroFrames).into());
    }
    let record = read_record(run, name)?;
    let model = read_kinematics(run)?;
    let own = instance_frame(&record).bone_rot;
    let sequence = match &options.motion {
        Motion::Reference => {
            Sequence::reference(&own, options.frames, REFERENCE_FPS).map_err(CoreError::from)?.ping_pong()
        }
        Motion::To(other) => {
            let target = instance_frame(&read_record(run, other)?).bone_rot;
            Sequence::between(&own, &target, options.frames, REFERENCE_FPS).map_err(CoreError::from)?.ping_pong()
        }
        Motion::Keys(path) => {
            let text = std::fs::read_to_string(path).map_err(io_err(path))?;
            let what = path.display().to_string();
            let keys = Keyframes::from_json_str(&text, &what).map_err(CoreError::from)?;
            keys.sequence(&what, &model.skeleton, &own, options.frames).map_err(CoreError::from)?
        }
    };
    let glb_path = run.join("instances").join(format!("{name}.glb"));
    let glb = std::fs::read(&glb_path).map_err(io_err(&glb_path))?;
    let asset = Asset::load(&glb_path)?;
    Ok(animate_instance(&model, &record, &asset, &glb, &sequence, options.size, "artic3d")?)
}

/// What `animation.json` holds.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct AnimationSummary {
    /// The instance animated.
    pub instance: String,
    /// Frames written (playback order).
    pub frames: usize,
    /// Their times, seconds (the GLB's key times).
    pub times: Vec<f64>,
    /// Side of the frames, pixels.
    pub size: u32,
    /// T-DASS: off, skipped (and why) or done (prompt, settings, losses).
    pub tdass: TdassSummary,
}

/// Writes an animation of instance `name` into `out`: `frames/NNNN.png`, `animation.gif`,
/// `NAME_animated.glb`, `strip.png` (the distinct frames in a row; the fine-tuned ones
/// below) and `animation.json` ([`AnimationSummary`]); with a T-DASS result also
/// `tdass/NNNN.png`, `animation_tdass.gif` and `side_by_side.gif` (rigid | fine-tuned).
/// `config` is the T-DASS settings recorded with a result. Returns the files written.
///
/// # Errors
/// I/O and encoding errors.
pub fn write_animation(
    out: &Path,
    name: &str,
    a: &AnimatedInstance,
    tdass: Option<&TdassOutcome>,
    config: &artic3d_diffusion::TdassConfig,
) -> Result<Vec<PathBuf>> {
    let tuned = match tdass {
        Some(TdassOutcome::Tuned(t)) => Some(t.as_ref()),
        _ => None,
    };
    let k = tuned.map_or_else(|| artic3d_core::animation::distinct_prefix(&a.vertices), |t| t.distinct);
    let mut rows = vec![a.frames[..k.min(a.frames.len())].to_vec()];
    let mut written = write_frames(&out.join("frames"), &a.frames)?;
    let mut files = vec![("animation.gif".to_string(), a.gif.clone()), (format!("{name}_animated.glb"), a.glb.clone())];
    if let Some(t) = tuned {
        written.extend(write_frames(&out.join("tdass"), &t.frames)?);
        files.push(("animation_tdass.gif".into(), t.gif.clone()));
        files.push(("side_by_side.gif".into(), t.side_by_side.clone()));
        rows.push(t.frames[..k.min(t.frames.len())].to_vec());
    }
    let strip = artic3d_core::animation::grid_image(&rows);
    files.push(("strip.png".into(), artic3d_core::export::png_bytes(&strip, "strip")?));
    let summary = AnimationSummary {
        instance: name.into(),
        frames: a.frames.len(),
        times: a.times.clone(),
        size: a.frames.first().map_or(0, |f| f.width()),
        tdass: TdassSummary::of(tdass, config),
    };
    let json = serde_json::to_vec_pretty(&summary)
        .map_err(|e| Error::RunContents { path: out.join("animation.json"), message: e.to_string() })?;
    files.push(("animation.json".into(), json));
    for (file, bytes) in files {
        let path = out.join(file);
        write_atomic(&path, &bytes)?;
        written.push(path);
    }
    Ok(written)
}

/// Writes `frames` as `dir/NNNN.png`.
fn write_frames(dir: &Path, frames: &[image::RgbImage]) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let mut written = Vec::new();
    for (i, img) in frames.iter().enumerate() {
        let path = dir.join(format!("{i:04}.png"));
        write_atomic(&path, &artic3d_core::export::png_bytes(img, &format!("frame {i}"))?)?;
        written.push(path);
    }
    Ok(written)
}
