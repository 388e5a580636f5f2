//! The run folder a reconstruction writes (see `docs/guide.md`): `run.toml`,
//! `skeleton.json`, `report.json`, `renders/`.

use std::path::Path;

use artic3d_core::export::{
    PART_COLORS, glb_bytes, instance_camera, instance_mesh, rest_mesh, sample_vertex_colors, write_obj,
};
use artic3d_core::{
    CoreError, ReconstructConfig, Reconstruction, SphereMesh, mask_iou, render_masks, render_part_labels,
};
use serde::{Deserialize, Serialize};

use crate::optimizer::Optimizer;

/// Run-folder format version.
pub const RUN_FORMAT_VERSION: u32 = 1;

/// What `report.json` holds.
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
    pub stages: Vec<artic3d_core::StageReport>,
}

/// The resolved configuration as `run.toml` text (with the seed).
///
/// # Errors
/// Serialisation errors.
pub fn config_to_toml(config: &ReconstructConfig, seed: u64) -> Result<String, CoreError> {
    #[derive(Serialize)]
    struct RunToml<'a> {
        seed: u64,
        artic3d: &'a str,
        #[serde(flatten)]
        config: &'a ReconstructConfig,
    }
    toml::to_string_pretty(&RunToml { seed, artic3d: env!("CARGO_PKG_VERSION"), config })
        .map_err(|e| CoreError::Format(format!("run.toml: {e}")))
}

/// Parses a configuration from TOML (unknown keys such as `seed` are ignored; missing ones
/// take the `fast` defaults).
///
/// # Errors
/// Malformed TOML.
pub fn config_from_toml(text: &str) -> Result<ReconstructConfig, CoreError> {
    toml::from_str(text).map_err(|e| CoreError::Format(format!("configuration TOML: {e}")))
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CoreError> {
    let tmp = path.with_extension("tmp");
    let io = |source| CoreError::Io { path: path.to_path_buf(), source };
    std::fs::write(&tmp, bytes).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)
}

/// Writes the run folder and returns the report.
///
/// # Errors
/// I/O and render errors.
pub fn write(out: &Path, opt: &Optimizer, rec: &Reconstruction, seconds: f64) -> Result<RunReport, CoreError> {
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |source| CoreError::Io { path: p, source }
    };
    std::fs::create_dir_all(out.join("renders")).map_err(io(out))?;
    write_atomic(&out.join("run.toml"), config_to_toml(opt.config(), opt.seed())?.as_bytes())?;
    opt.skeleton().write_json_file(out.join("skeleton.json"))?;
    if let Some(d) = opt.discovery() {
        crate::discovery::write_overlay(&out.join("renders").join("skeleton_overlay.png"), d)?;
    }
    let model = &rec.model;
    let n = model.num_instances();
    let ids: Vec<usize> = (0..n).collect();
    let size = rec.obs.size;
    let level = opt.config().export_level;
    let masks = render_masks(model, &ids, level, true, size)?;
    let ious: Vec<f64> = masks.iter().zip(&rec.obs.mask_values).map(|(p, g)| mask_iou(p, g)).collect();
    let instance_ious: Vec<f64> = rec
        .details
        .iter()
        .enumerate()
        .map(|(i, d)| {
            let m = artic3d_core::render_masks_with(model, &d.mlp, &[i], level, true, size)?;
            Ok(mask_iou(&m[0], &rec.obs.mask_values[i]))
        })
        .collect::<Result<_, CoreError>>()?;
    let labels = render_part_labels(model, &ids, level, true, size)?;
    for (i, name) in rec.obs.names.iter().enumerate() {
        let rgb = &rec.obs.rgb_values[i];
        let mut img = image::RgbImage::new(size as u32, size as u32);
        for (p, px) in img.pixels_mut().enumerate() {
            let mut c = [rgb[p * 3], rgb[p * 3 + 1], rgb[p * 3 + 2]];
            if let Some(part) = labels[i][p] {
                let pc = PART_COLORS[part as usize % PART_COLORS.len()];
                c = [0.5 * c[0] + 0.5 * pc[0], 0.5 * c[1] + 0.5 * pc[1], 0.5 * c[2] + 0.5 * pc[2]];
            }
            *px = image::Rgb(c.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8));
        }
        let path = out.join("renders").join(format!("{name}_overlay.png"));
        let tmp = path.with_extension("png.tmp");
        img.save_with_format(&tmp, image::ImageFormat::Png)
            .map_err(|e| CoreError::Image { path: path.clone(), message: e.to_string() })?;
        std::fs::rename(&tmp, &path).map_err(io(&path))?;
    }
    write_meshes(out, rec, level)?;
    write_parameters(&out.join("model.safetensors"), rec)?;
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
    };
    let json = serde_json::to_string_pretty(&report).map_err(|e| CoreError::Format(e.to_string()))?;
    write_atomic(&out.join("report.json"), json.as_bytes())?;
    Ok(report)
}

/// What `instances/NAME.json` holds besides the camera.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct InstanceRecord {
    /// Image name.
    pub name: String,
    /// Input image width and height.
    pub image_size: [u32; 2],
    /// The instance camera in input-image pixels.
    pub camera: artic3d_render::Camera,
    /// The working crop.
    pub crop: artic3d_core::Crop,
    /// Global rotation (Euler ZXY, radians), translation and effective scale.
    pub global_rot: [f32; 3],
    /// Image-plane translation.
    pub global_trans: [f32; 2],
    /// Effective global scale.
    pub global_scale: f32,
    /// Bone rotation offsets from the rest pose (Euler YZX, radians), one row per bone.
    pub bone_rot: Vec<[f32; 3]>,
}

fn write_meshes(out: &Path, rec: &Reconstruction, level: u32) -> Result<(), CoreError> {
    let inst = out.join("instances");
    std::fs::create_dir_all(&inst).map_err(|source| CoreError::Io { path: inst.clone(), source })?;
    let model = &rec.model;
    let generator = concat!("artic3d ", env!("CARGO_PKG_VERSION"));
    write_atomic(&out.join("shared.glb"), &glb_bytes(&rest_mesh(model, level)?, generator)?)?;
    let sphere = SphereMesh::icosphere(level);
    let mirror_t = model.mirror_indices(&sphere)?;
    let mirror: Vec<u32> = mirror_t.to_vec1::<u32>()?;
    // The UV lookup of the export sphere is the same for every instance.
    let sampler = artic3d_core::UvSampler::new(&sphere.verts, model.num_parts(), model.device())?;
    let rot = model.instances.global_rot.as_tensor().to_vec2::<f32>()?;
    let tr = model.instances.global_trans.as_tensor().to_vec2::<f32>()?;
    let sc = model.instances.global_scale.as_tensor().to_vec2::<f32>()?;
    let br = model.instances.bone_rot.as_tensor().to_vec3::<f32>()?;
    for (i, name) in rec.obs.names.iter().enumerate() {
        // After the instance stages: the instance's own MLPs and UV texture; before them, the
        // shared shape with colours sampled from the image (spec §6 sample mode).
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
        let mesh = artic3d_core::export::ExportMesh { colors, ..plain };
        write_atomic(&inst.join(format!("{name}.glb")), &glb_bytes(&mesh, generator)?)?;
        write_novel_views(&out.join("renders"), name, &mesh)?;
        write_obj(&mesh, &inst, name)?;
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
        let json = serde_json::to_string_pretty(&record).map_err(|e| CoreError::Format(e.to_string()))?;
        write_atomic(&inst.join(format!("{name}.json")), json.as_bytes())?;
    }
    Ok(())
}

/// All optimised parameters as safetensors: the shared model (`part_codes`,
/// `bone_rot_rest`, `mlp.{layer}.*`), the per-instance pose (`global_rot`, `global_trans`,
/// `global_scale`, `bone_rot`) and, after the instance stages, `instance.{i}.texture` and
/// `instance.{i}.mlp.{layer}.*`.
fn write_parameters(path: &Path, rec: &Reconstruction) -> Result<(), CoreError> {
    let m = &rec.model;
    let mut map: std::collections::HashMap<String, candle_core::Tensor> = std::collections::HashMap::new();
    map.insert("part_codes".into(), m.part_codes.as_tensor().clone());
    map.insert("bone_rot_rest".into(), m.bone_rot_rest.clone());
    map.insert("global_rot".into(), m.instances.global_rot.as_tensor().clone());
    map.insert("global_trans".into(), m.instances.global_trans.as_tensor().clone());
    map.insert("global_scale".into(), m.instances.global_scale.as_tensor().clone());
    map.insert("bone_rot".into(), m.instances.bone_rot.as_tensor().clone());
    map.extend(m.mlp.named());
    for (i, d) in rec.details.iter().enumerate() {
        map.insert(format!("instance.{i}.texture"), d.texture.as_tensor().clone());
        map.extend(d.mlp.named().into_iter().map(|(k, v)| (format!("instance.{i}.{k}"), v)));
    }
    let tmp = path.with_extension("safetensors.tmp");
    candle_core::safetensors::save(&map, &tmp)?;
    std::fs::rename(&tmp, path).map_err(|source| CoreError::Io { path: path.to_path_buf(), source })
}

/// Azimuths (degrees, about the mesh's vertical axis) of the novel views in `renders/`.
pub const NOVEL_VIEW_AZIMUTHS: [f64; 4] = [0.0, 90.0, 180.0, 270.0];

/// `renders/NAME_view_AZ.png`: the instance mesh from four azimuths at 20° elevation
/// (orthographic, framed on the mesh, shaded with a head light), 256², white background.
fn write_novel_views(dir: &Path, name: &str, mesh: &artic3d_core::export::ExportMesh) -> Result<(), CoreError> {
    use glam::Vec3;
    let verts: Vec<Vec3> = mesh.positions.iter().map(|p| Vec3::from_array(*p)).collect();
    let faces = artic3d_render::Faces::new(mesh.faces.clone(), verts.len())?;
    let size = 256;
    for az in NOVEL_VIEW_AZIMUTHS {
        let (cam, light) = artic3d_render::preview::orbit_camera(&verts, az, 20.0, size);
        let frame = artic3d_render::preview::render_hard(&verts, &faces, &cam, size, size)?;
        let colors: Vec<f32> = mesh.colors.iter().flatten().copied().collect();
        let mut rgb = frame.interpolate(&mesh.faces, &colors, &[1.0, 1.0, 1.0])?;
        // Flat Lambert shading with the light at the eye, so the shape reads.
        for (p, id) in frame.face_ids.iter().enumerate() {
            if let Some(f) = id {
                let [a, b, c] = mesh.faces[*f as usize].map(|i| verts[i as usize]);
                let k = 0.45 + 0.55 * (b - a).cross(c - a).normalize_or_zero().dot(light).abs();
                for ch in 0..3 {
                    rgb[p * 3 + ch] *= k;
                }
            }
        }
        artic3d_render::image_io::save_rgb_png(&dir.join(format!("{name}_view_{az:03}.png")), size, size, &rgb)?;
    }
    Ok(())
}
