//! A reconstruction's artefacts in memory: the shared and per-instance meshes, cameras,
//! overlays, novel views, the report and the parameter tensors.

use std::collections::HashMap;

use candle_core::Tensor;
use glam::Vec3;
use image::RgbImage;
use serde::{Deserialize, Serialize};

use super::obj::{ObjFiles, obj_files};
use super::record::InstanceRecord;
use super::rig::{ExportMesh, PART_COLORS, instance_camera, instance_mesh, rest_mesh};
use crate::error::{CoreError, Result};
use crate::reconstruct::Reconstruction;
use crate::rendering::{render_masks_and_labels, render_masks_with};
use crate::sphere::SphereMesh;
use crate::texture::UvSampler;
use crate::texture::sample_vertex_colors;

/// Format version of the run report (and the run folder).
pub const RUN_FORMAT_VERSION: u32 = 1;

/// Azimuths (degrees, about the mesh's vertical axis) of the novel views.
pub const NOVEL_VIEW_AZIMUTHS: [f64; 4] = [0.0, 90.0, 180.0, 270.0];

/// Side of the novel views, pixels.
pub const NOVEL_VIEW_SIZE: usize = 256;

/// Elevation of the novel views, degrees.
pub const NOVEL_VIEW_ELEVATION_DEG: f64 = 20.0;

/// What a run reports (`report.json`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunReport {
    /// Format version.
    pub version: u32,
    /// artic3d version that wrote it.
    pub artic3d: String,
    /// Wall-clock seconds of the whole run.
    pub seconds: f64,
    /// Image names, in instance order.
    pub images: Vec<String>,
    /// Hard-silhouette IoU per image against the given masks (working crop).
    pub ious: Vec<f64>,
    /// Mean IoU.
    pub mean_iou: f64,
    /// Hard-silhouette IoU per image after the instance stages (empty when none ran).
    pub instance_ious: Vec<f64>,
    /// Their mean (NaN when none ran).
    pub mean_instance_iou: f64,
    /// Initial azimuths (degrees).
    pub initial_azimuth_deg: Vec<f64>,
    /// The camera used: `null` = orthographic, a number = perspective at that distance.
    pub camera_distance: Option<f64>,
    /// Per-stage losses and timings.
    pub stages: Vec<crate::StageReport>,
    /// The diffusion prior: which ran, on what prompt, and its cost per instance.
    #[serde(default)]
    pub prior: crate::prior::context::PriorReport,
}

/// One instance's artefacts.
pub struct InstanceArtefacts {
    /// The image name.
    pub name: String,
    /// The posed, coloured, rigged mesh (for `NAME.glb` and the OBJ).
    pub mesh: ExportMesh,
    /// Its camera and pose (`NAME.json`).
    pub record: InstanceRecord,
    /// The working crop with the rendered part labels blended in.
    pub overlay: RgbImage,
    /// The mesh from [`NOVEL_VIEW_AZIMUTHS`], in that order ([`novel_views`]).
    pub novel_views: Vec<RgbImage>,
}

impl InstanceArtefacts {
    /// The mesh as OBJ + MTL + texture atlas for files named `NAME.*`.
    pub fn obj(&self) -> ObjFiles {
        obj_files(&self.mesh, &self.name)
    }

    /// The mesh as a textured, rigged GLB ([`super::textured_glb_bytes`] with the atlas of
    /// [`Self::obj`]); `generator` goes into the file's `asset.generator`.
    ///
    /// # Errors
    /// Export errors.
    pub fn glb(&self, generator: &str) -> Result<Vec<u8>> {
        super::textured_glb_bytes(&self.mesh, &super::face_atlas(&self.mesh), generator)
    }
}

/// Everything a reconstruction produces, in memory.
pub struct RunArtefacts {
    /// The shared rest-pose model.
    pub shared: ExportMesh,
    /// Per instance, in image order.
    pub instances: Vec<InstanceArtefacts>,
    /// The report (IoUs, initial azimuths, stages).
    pub report: RunReport,
    /// Every optimised parameter by name ([`parameter_tensors`]).
    pub parameters: HashMap<String, Tensor>,
}

impl RunArtefacts {
    /// The artefacts of a reconstruction, exported at icosphere `level`; `seconds` is the
    /// run's wall-clock time for the report.
    ///
    /// # Errors
    /// Tensor and render errors.
    pub fn new(rec: &Reconstruction, level: u32, seconds: f64) -> Result<Self> {
        let model = &rec.model;
        let n = model.num_instances();
        let ids: Vec<usize> = (0..n).collect();
        let size = rec.obs.size;
        let (masks, labels) = render_masks_and_labels(model, &ids, level, true, size)?;
        let ious: Vec<f64> = masks.iter().enumerate().map(|(i, p)| rec.obs.iou(i, p)).collect();
        let instance_ious: Vec<f64> = rec
            .details
            .iter()
            .enumerate()
            .map(|(i, d)| {
                let m = render_masks_with(model, &d.mlp, &[i], level, true, size)?;
                Ok(rec.obs.iou(i, &m[0]))
            })
            .collect::<Result<_>>()?;
        let shared = rest_mesh(model, level)?;
        let sphere = SphereMesh::icosphere(level);
        let mirror_t = model.mirror_indices(&sphere)?;
        let mirror: Vec<u32> = mirror_t.to_vec1::<u32>()?;
        // The UV lookup of the export sphere is the same for every instance.
        let sampler = UvSampler::new(&sphere.verts, model.num_parts(), model.device())?;
        let rot = model.instances.global_rot.as_tensor().to_vec2::<f32>()?;
        let tr = model.instances.global_trans.as_tensor().to_vec2::<f32>()?;
        let sc = model.instances.global_scale.as_tensor().to_vec2::<f32>()?;
        let br = model.instances.bone_rot.as_tensor().to_vec3::<f32>()?;
        let mut instances = Vec::with_capacity(n);
        for (i, name) in rec.obs.names.iter().enumerate() {
            // After the instance stages: the instance's own MLPs and UV texture; before them,
            // the shared shape with colours sampled from the image (spec §6 sample mode).
            let detail = rec.details.get(i);
            let plain = instance_mesh(model, detail.map_or(&model.mlp, |d| &d.mlp), i, level, None)?;
            let colors = match detail {
                Some(d) => {
                    let c = sampler.colors(d.texture.as_tensor(), &mirror_t)?;
                    c.to_vec2::<f32>()?.into_iter().map(|c| [c[0], c[1], c[2]]).collect()
                }
                None => sample_vertex_colors(
                    &plain.positions,
                    &mirror,
                    &rec.obs.rgb_values[i],
                    rec.obs.size,
                    model.camera_distance,
                ),
            };
            let mesh = ExportMesh { colors, ..plain };
            let crop = rec.obs.crops[i];
            let record = InstanceRecord {
                name: name.clone(),
                image_size: [crop.width, crop.height],
                camera: instance_camera(&crop, model.camera_distance),
                crop,
                global_rot: [rot[i][0], rot[i][1], rot[i][2]],
                global_trans: [tr[i][0], tr[i][1]],
                global_scale: 1.0 + 0.1 * sc[i][0],
                bone_rot: br[i].iter().map(|b| [b[0], b[1], b[2]]).collect(),
            };
            let overlay = part_overlay(&rec.obs.rgb_values[i], &labels[i], size);
            let novel_views = novel_views(&mesh)?;
            instances.push(InstanceArtefacts { name: name.clone(), mesh, record, overlay, novel_views });
        }
        let mean_iou = if ious.is_empty() { 0.0 } else { ious.iter().sum::<f64>() / ious.len() as f64 };
        let report = RunReport {
            version: RUN_FORMAT_VERSION,
            artic3d: env!("CARGO_PKG_VERSION").into(),
            seconds,
            images: rec.obs.names.clone(),
            ious,
            mean_iou,
            mean_instance_iou: if instance_ious.is_empty() {
                f64::NAN
            } else {
                instance_ious.iter().sum::<f64>() / instance_ious.len() as f64
            },
            instance_ious,
            initial_azimuth_deg: rec.initial_azimuth.iter().map(|a| a.to_degrees()).collect(),
            camera_distance: rec.model.camera_distance,
            stages: rec.stages.clone(),
            prior: crate::prior::context::PriorReport {
                mode: rec.prior.map_or("none", |m| m.name()).into(),
                instances: rec.prior_usage.clone(),
                ..Default::default()
            },
        };
        Ok(Self { shared, instances, report, parameters: parameter_tensors(rec) })
    }
}

/// A `size`² working crop (`rgb`, `[S, S, 3]`) with each pixel's part (`labels`) blended in
/// half and half with [`PART_COLORS`].
pub fn part_overlay(rgb: &[f32], labels: &[Option<u32>], size: usize) -> RgbImage {
    let mut out = rgb[..size * size * 3].to_vec();
    for (px, label) in out.chunks_exact_mut(3).zip(labels) {
        if let Some(part) = label {
            let pc = PART_COLORS[*part as usize % PART_COLORS.len()];
            for (c, k) in px.iter_mut().zip(pc) {
                *c = 0.5 * *c + 0.5 * k;
            }
        }
    }
    super::rgb_image(&out, size, size)
}

/// The mesh from each of [`NOVEL_VIEW_AZIMUTHS`] at [`NOVEL_VIEW_ELEVATION_DEG`]
/// (orthographic, framed on the mesh, vertex colours shaded with a head light by
/// [`artic3d_render::preview::shade_vertex_colors`]), [`NOVEL_VIEW_SIZE`]², white background.
///
/// # Errors
/// Degenerate geometry.
pub fn novel_views(mesh: &ExportMesh) -> Result<Vec<RgbImage>> {
    use artic3d_render::preview::{orbit_camera, render_hard, shade_vertex_colors};
    let verts: Vec<Vec3> = mesh.positions.iter().map(|p| Vec3::from_array(*p)).collect();
    let faces = artic3d_render::Faces::new(mesh.faces.clone(), verts.len())?;
    let size = NOVEL_VIEW_SIZE;
    NOVEL_VIEW_AZIMUTHS
        .iter()
        .map(|&az| {
            let (cam, light) = orbit_camera(&verts, az, NOVEL_VIEW_ELEVATION_DEG, size);
            let frame = render_hard(&verts, &faces, &cam, size, size)?;
            let mut rgb = vec![1.0f32; size * size * 3];
            shade_vertex_colors(&mesh.faces, &verts, &mesh.colors, &cam, &frame, Some(light), &mut rgb);
            Ok(super::rgb_image(&rgb, size, size))
        })
        .collect()
}

/// All optimised parameters by name: the shared model (`part_codes`, `bone_rot_rest`,
/// `mlp.{layer}.*`), the per-instance pose (`global_rot`, `global_trans`, `global_scale`,
/// `bone_rot`) and, after the instance stages, `instance.{i}.texture` and
/// `instance.{i}.mlp.{layer}.*`.
pub fn parameter_tensors(rec: &Reconstruction) -> HashMap<String, Tensor> {
    crate::checkpoint::model_tensors(&rec.model, &rec.details)
}

/// Tensors as a safetensors file's bytes.
///
/// # Errors
/// Tensors that cannot be serialised.
pub fn safetensors_bytes(tensors: &HashMap<String, Tensor>) -> Result<Vec<u8>> {
    safetensors::serialize(tensors, None).map_err(|source| CoreError::Safetensors { what: "parameters".into(), source })
}

/// An image as PNG bytes; `what` names it in errors.
///
/// # Errors
/// Encoding errors.
pub fn png_bytes(img: &RgbImage, what: &str) -> Result<Vec<u8>> {
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|source| CoreError::Png { what: what.to_string(), source })?;
    Ok(png)
}
