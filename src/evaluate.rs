//! Evaluating a run folder against annotations: keypoint-transfer PCK (three protocols) and
//! mask IoU at the input resolution. Everything is read back from the files a run wrote
//! (`instances/NAME.glb` skinned at its own pose, `instances/NAME.json` cameras), exactly
//! as a user's tool would see them.

use std::path::Path;

use artic3d_core::eval::{AnnotationSet, PckConfig, PckReport, PckVariant, ProjectedInstance, keypoint_transfer_pck};
use artic3d_core::{CoreError, mask_iou};
use artic3d_render::asset::Asset;
use artic3d_render::{Faces, RasterSettings, hard_render, rasterize};
use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};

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
    /// Why the CLIP score is absent.
    pub clip: String,
}

/// A run's instance as read back from its files.
pub struct LoadedInstance {
    /// The record.
    pub record: InstanceRecord,
    /// Skinned positions at the exported pose.
    pub positions: Vec<[f32; 3]>,
    /// Faces.
    pub faces: Vec<[u32; 3]>,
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
        out.push(LoadedInstance { record, positions, faces: asset.faces.clone() });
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
    let faces = Faces::new(inst.faces.clone(), nv)?;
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

/// Evaluates a run folder.
///
/// # Errors
/// Unreadable run files or annotations, or too few annotated instances.
pub fn evaluate_run(run: &Path, annotations: &AnnotationSet, masks: Option<&Path>) -> Result<EvalReport, CoreError> {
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
    let mean_iou = if ious.is_empty() { f64::NAN } else { ious.iter().sum::<f64>() / ious.len() as f64 };
    Ok(EvalReport {
        instances: projected.iter().map(|p| p.name.clone()).collect(),
        pck,
        pck_crop,
        ious,
        mean_iou,
        clip: "skipped: CLIP ViT-B/32 is not implemented yet".into(),
    })
}
