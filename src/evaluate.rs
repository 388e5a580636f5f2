//! Evaluating a run folder against annotations: keypoint-transfer PCK (three protocols),
//! mask IoU at the input resolution and CLIP similarity ([`crate::clip_eval`]). Everything
//! is read back from the files a run wrote (`instances/NAME.glb` skinned at its own pose,
//! `instances/NAME.json` cameras), exactly as a user's tool would see them.

use std::path::Path;

use artic3d_core::eval::{AnnotationSet, PckConfig, PckReport, PckVariant, ProjectedInstance, keypoint_transfer_pck};
use artic3d_core::{CoreError, mask_iou};
use artic3d_diffusion::Clip;
use artic3d_render::asset::Asset;
use artic3d_render::{Faces, RasterSettings, hard_render, rasterize};
use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::clip_eval::{ClipReport, clip_similarity};
use crate::run_folder::InstanceRecord;

/// What `eval.json` holds.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EvalReport {
    /// Instances evaluated.
    pub instances: Vec<String>,
    /// PCK with the box-normalised threshold (this project's protocol).
    pub pck: PckReport,
    /// PCK with the reference's crop-normalised threshold.
    pub pck_crop: PckReport,
    /// Mask IoU per instance at input resolution (when masks were given).
    pub ious: Vec<f64>,
    /// Mean IoU (NaN without masks).
    pub mean_iou: f64,
    /// The CLIP similarity, or why it was skipped.
    pub clip: ClipOutcome,
}

/// The CLIP part of an evaluation.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClipOutcome {
    /// Computed.
    Scores(ClipReport),
    /// Not computed, and why.
    Skipped(String),
}

/// What [`evaluate_run`] needs besides the run folder and the annotations.
#[derive(Default)]
pub struct EvalOptions<'a> {
    /// Input masks (`NAME.png`), for IoU at input resolution and the masked CLIP input.
    pub masks: Option<&'a Path>,
    /// Input photos (`NAME.png`/`.jpg`), for the CLIP image–image score.
    pub images: Option<&'a Path>,
    /// A loaded CLIP ViT-B/32; without it the CLIP score is skipped.
    pub clip: Option<&'a Clip>,
    /// The class name for the prompt "A photo of a CLASS".
    pub class_name: Option<&'a str>,
}

/// A run's instance as read back from its files.
pub struct LoadedInstance {
    /// The record.
    pub record: InstanceRecord,
    /// Skinned positions at the exported pose.
    pub positions: Vec<[f32; 3]>,
    /// The GLB as loaded (faces, materials, textures, vertex colours).
    pub asset: Asset,
}

/// Reads every `instances/NAME.json` and its GLB.
///
/// # Errors
/// Missing or malformed files.
pub fn load_instances(run: &Path) -> Result<Vec<LoadedInstance>, CoreError> {
    let dir = run.join("instances");
    let rd = std::fs::read_dir(&dir).map_err(|source| CoreError::Io { path: dir.clone(), source })?;
    let mut jsons: Vec<_> =
        rd.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|e| e == "json")).collect();
    jsons.sort();
    let mut out = Vec::new();
    for j in jsons {
        let text = std::fs::read_to_string(&j).map_err(|source| CoreError::Io { path: j.clone(), source })?;
        let record: InstanceRecord =
            serde_json::from_str(&text).map_err(|e| CoreError::Format(format!("{}: {e}", j.display())))?;
        let asset = Asset::load(&j.with_extension("glb"))?;
        let positions = asset.pose(None, 0.0).iter().map(|p| [p.x, p.y, p.z]).collect();
        out.push(LoadedInstance { record, positions, asset });
    }
    if out.is_empty() {
        return Err(CoreError::Input(format!("{}: no instances", dir.display())));
    }
    Ok(out)
}

/// Projects an instance with its camera and finds its visible vertices and coverage.
fn project(inst: &LoadedInstance) -> Result<(ProjectedInstance, Vec<f32>), CoreError> {
    let cam = &inst.record.camera;
    let nv = inst.positions.len();
    let flat: Vec<f32> = inst.positions.iter().flatten().copied().collect();
    let verts = Tensor::from_vec(flat, (1, nv, 3), &Device::Cpu)?;
    let screen = artic3d_render::Camera::project(std::slice::from_ref(cam), &verts)?;
    let [w, h] = inst.record.image_size;
    let faces = Faces::new(inst.asset.faces.clone(), nv)?;
    let frags = rasterize(&screen, &faces, &RasterSettings::new(w as usize, h as usize))?;
    let frame = hard_render(&screen, &frags)?.remove(0);
    let visible = frame.vertex_visibility(faces.indices(), nv);
    let uv = screen.squeeze(0)?.to_vec2::<f32>()?;
    let verts_2d = uv.iter().map(|p| [f64::from(p[0]), f64::from(p[1])]).collect();
    Ok((
        ProjectedInstance { name: inst.record.name.clone(), verts_2d, visible, crop_side: inst.record.crop.side },
        frame.alpha(),
    ))
}

/// Evaluates a run folder: PCK (both thresholds), IoU when masks are given, CLIP similarity
/// when a CLIP model is given.
///
/// # Errors
/// Unreadable run files or annotations, too few annotated instances, CLIP failures.
pub fn evaluate_run(
    run: &Path,
    annotations: &AnnotationSet,
    options: &EvalOptions<'_>,
) -> Result<EvalReport, CoreError> {
    let masks = options.masks;
    let instances = load_instances(run)?;
    let mut projected = Vec::new();
    let mut ious = Vec::new();
    for inst in &instances {
        let (p, alpha) = project(inst)?;
        if let Some(dir) = masks {
            let path = dir.join(format!("{}.png", inst.record.name));
            let m = image::open(&path).map_err(|e| CoreError::Image { path: path.clone(), message: e.to_string() })?;
            let m: Vec<f32> = m.to_luma8().pixels().map(|p| if p.0[0] >= 128 { 1.0 } else { 0.0 }).collect();
            if m.len() != alpha.len() {
                return Err(CoreError::Input(format!("{}: mask size differs from the image", path.display())));
            }
            ious.push(mask_iou(&alpha, &m));
        }
        projected.push(p);
    }
    let pck = keypoint_transfer_pck(&projected, annotations, &PckConfig::default())?;
    let pck_crop = keypoint_transfer_pck(
        &projected,
        annotations,
        &PckConfig { variant: PckVariant::CropNormalised, ..PckConfig::default() },
    )?;
    let clip = match options.clip {
        Some(model) => {
            ClipOutcome::Scores(clip_similarity(&instances, model, options.images, options.masks, options.class_name)?)
        }
        None => ClipOutcome::Skipped("no CLIP ViT-B/32 weights given (`--clip FOLDER`)".into()),
    };
    let mean_iou = if ious.is_empty() { f64::NAN } else { ious.iter().sum::<f64>() / ious.len() as f64 };
    Ok(EvalReport {
        instances: projected.iter().map(|p| p.name.clone()).collect(),
        pck,
        pck_crop,
        ious,
        mean_iou,
        clip,
    })
}
