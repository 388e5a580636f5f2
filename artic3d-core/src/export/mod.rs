//! Exported meshes and a run's artefacts in memory: the rig of an instance (or the rest
//! pose), skinned GLB bytes (vertex-coloured, or textured with the baked atlas), OBJ + MTL +
//! texture atlas, the instance camera and record,
//! part overlays, novel views, the run report and the parameter tensors
//! ([`RunArtefacts`]). Nothing here writes files; the `artic3d` crate maps these onto a
//! run folder.

mod atlas;
mod glb;
mod obj;
mod record;
mod retexture;
mod rig;
mod run;

pub use crate::texture::sample_vertex_colors;
pub use atlas::{ATLAS_CELL, FaceAtlas, face_atlas};
pub(crate) use glb::assemble_glb;
pub use glb::{glb_bytes, textured_glb_bytes};
pub use obj::{ObjFiles, obj_files};
pub use record::InstanceRecord;
pub use retexture::retexture_glb;
pub use rig::{ExportMesh, PART_COLORS, RigNode, instance_camera, instance_mesh, rest_mesh};
pub use run::{
    InstanceArtefacts, NOVEL_VIEW_AZIMUTHS, NOVEL_VIEW_ELEVATION_DEG, NOVEL_VIEW_SIZE, RUN_FORMAT_VERSION,
    RunArtefacts, RunReport, novel_views, parameter_tensors, part_overlay, png_bytes, safetensors_bytes,
};

/// An 8-bit image of `[H, W, 3]` values in `[0, 1]` (clamped, rounded).
pub(crate) fn rgb_image(rgb: &[f32], w: usize, h: usize) -> image::RgbImage {
    image::RgbImage::from_fn(w as u32, h as u32, |x, y| {
        let i = (y as usize * w + x as usize) * 3;
        image::Rgb([0, 1, 2].map(|c| (rgb[i + c].clamp(0.0, 1.0) * 255.0).round() as u8))
    })
}
