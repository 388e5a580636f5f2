//! A run's instance as exported (record, skinned positions, GLB asset), and its projection
//! into the input image for PCK and IoU.

use artic3d_render::asset::Asset;
use artic3d_render::{Faces, RasterSettings, hard_render, rasterize};
use candle_core::{Device, Tensor};

use super::pck::ProjectedInstance;
use crate::error::Result;
use crate::export::InstanceRecord;

/// A run's instance as read back from its files (`instances/NAME.json` and `NAME.glb`).
pub struct LoadedInstance {
    /// The record.
    pub record: InstanceRecord,
    /// Skinned positions at the exported pose.
    pub positions: Vec<[f32; 3]>,
    /// The GLB as loaded (faces, materials, textures, vertex colours).
    pub asset: Asset,
}

impl LoadedInstance {
    /// An instance from its record and its loaded GLB, skinned at the exported pose.
    pub fn new(record: InstanceRecord, asset: Asset) -> Self {
        let positions = asset.pose(None, 0.0).iter().map(|p| [p.x, p.y, p.z]).collect();
        Self { record, positions, asset }
    }
}

/// Projects an instance with its camera into its input image: the vertices in pixels,
/// which of them are visible, and the hard coverage (`[H, W]`, `{0, 1}`) at the input
/// resolution.
///
/// # Errors
/// Degenerate geometry or an invalid camera.
pub fn project_instance(inst: &LoadedInstance) -> Result<(ProjectedInstance, Vec<f32>)> {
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
