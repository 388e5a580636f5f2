//! The paper's CLIP similarity (§4, Table 3): each instance's textured mesh is rendered from
//! 36 azimuths at 30° elevation and embedded with CLIP ViT-B/32; the score is the mean cosine
//! similarity of those renders against the masked input image (image–image) and against the
//! prompt "A photo of a CLASS" (image–text).
//!
//! Conventions (the paper does not pin them down; see `docs/notes/deviations.md`):
//! - the orbit is about the model's own vertical axis: the exported instance is rotated back
//!   by its global rotation into the canonical frame (+Y up, head towards +Z), so azimuth 0° is
//!   the front view whatever the photo's viewpoint;
//! - renders are orthographic, framed on the mesh, 2× CLIP's input size (CLIP's resize then
//!   anti-aliases), the glTF base colour with a head light (ambient 0.45 + diffuse 0.55), on
//!   white;
//! - the masked input is the input photo inside its mask on white, cut to the run's square
//!   working crop.

use std::path::Path;

use artic3d_core::CoreError;
use artic3d_diffusion::{Clip, cosine_similarities};
use artic3d_render::preview::{orbit_camera, render_hard, shade_textured};
use candle_core::{Device, Tensor};
use glam::{Mat3, Vec3};
use image::{Rgb, RgbImage};
use serde::{Deserialize, Serialize};

use crate::evaluate::LoadedInstance;

/// Azimuths rendered per instance.
pub const CLIP_VIEWS: usize = 36;
/// Elevation of the renders, degrees.
pub const CLIP_ELEVATION_DEG: f64 = 30.0;

/// One instance's CLIP scores.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ClipInstanceScore {
    /// Image name.
    pub name: String,
    /// Mean cosine similarity of the renders to the masked input (when the mask was found).
    pub image_image: Option<f64>,
    /// Mean cosine similarity of the renders to the prompt (when a class was given).
    pub image_text: Option<f64>,
}

/// CLIP similarity over a run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ClipReport {
    /// The text prompt, when a class was given.
    pub prompt: Option<String>,
    /// Renders per instance.
    pub views: usize,
    /// Their elevation, degrees.
    pub elevation_deg: f64,
    /// Per instance.
    pub per_instance: Vec<ClipInstanceScore>,
    /// Mean image–image similarity over the instances that have one.
    pub mean_image_image: Option<f64>,
    /// Mean image–text similarity.
    pub mean_image_text: Option<f64>,
}

fn clip_err(e: artic3d_diffusion::DiffusionError) -> CoreError {
    CoreError::Format(format!("CLIP: {e}"))
}

/// The instance's posed mesh rotated back into the canonical frame.
fn canonical_vertices(inst: &LoadedInstance) -> Result<Vec<Vec3>, CoreError> {
    let angles = Tensor::from_vec(inst.record.global_rot.to_vec(), (1, 3), &Device::Cpu)?;
    let r = artic3d_core::euler_to_matrix(&angles, "ZXY")?.flatten_all()?.to_vec1::<f32>()?;
    // Row-major 3×3 → glam's column-major: the transpose is the inverse rotation.
    let rot_inv = Mat3::from_cols_array(&[r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8]]);
    Ok(inst.positions.iter().map(|p| rot_inv * Vec3::from_array(*p)).collect())
}

/// The 36 renders of an instance, `size`² each.
///
/// # Errors
/// Degenerate geometry.
pub fn orbit_renders(inst: &LoadedInstance, size: usize) -> Result<Vec<RgbImage>, CoreError> {
    let verts = canonical_vertices(inst)?;
    let faces = artic3d_render::Faces::new(inst.asset.faces.clone(), verts.len())?;
    let mut out = Vec::with_capacity(CLIP_VIEWS);
    for k in 0..CLIP_VIEWS {
        let az = 360.0 * k as f64 / CLIP_VIEWS as f64;
        let (cam, light) = orbit_camera(&verts, az, CLIP_ELEVATION_DEG, size);
        let frame = render_hard(&verts, &faces, &cam, size, size)?;
        let mut rgb = vec![1.0f32; size * size * 3];
        shade_textured(&inst.asset, &verts, &cam, &frame, Some(light), &mut rgb);
        out.push(to_image(&rgb, size, size));
    }
    Ok(out)
}

fn to_image(rgb: &[f32], w: usize, h: usize) -> RgbImage {
    RgbImage::from_fn(w as u32, h as u32, |x, y| {
        let i = (y as usize * w + x as usize) * 3;
        Rgb([0, 1, 2].map(|c| (rgb[i + c].clamp(0.0, 1.0) * 255.0).round() as u8))
    })
}

/// The input photo inside its mask, on white, cut to the square working crop (white outside
/// the photo).
///
/// # Errors
/// Unreadable files or a mask whose size differs from the photo's.
pub fn masked_input(image_path: &Path, mask_path: &Path, crop: &artic3d_core::Crop) -> Result<RgbImage, CoreError> {
    let open =
        |p: &Path| image::open(p).map_err(|e| CoreError::Image { path: p.to_path_buf(), message: e.to_string() });
    let img = open(image_path)?.to_rgb8();
    let mask = open(mask_path)?.to_luma8();
    if img.dimensions() != mask.dimensions() {
        return Err(CoreError::Input(format!(
            "{}: mask is {:?}, image is {:?}",
            mask_path.display(),
            mask.dimensions(),
            img.dimensions()
        )));
    }
    let side = crop.side.round().max(1.0) as u32;
    Ok(RgbImage::from_fn(side, side, |x, y| {
        let (sx, sy) = ((crop.x0 + f64::from(x)).floor(), (crop.y0 + f64::from(y)).floor());
        if sx < 0.0 || sy < 0.0 || sx >= f64::from(img.width()) || sy >= f64::from(img.height()) {
            return Rgb([255; 3]);
        }
        let (sx, sy) = (sx as u32, sy as u32);
        if mask.get_pixel(sx, sy).0[0] >= 128 { *img.get_pixel(sx, sy) } else { Rgb([255; 3]) }
    }))
}

fn mean(v: &[f32]) -> f64 {
    v.iter().map(|&x| f64::from(x)).sum::<f64>() / v.len().max(1) as f64
}

/// Scores every instance. `images` and `masks` are the input folders (`NAME.png`,
/// `NAME.jpg`… for images, `NAME.png` for masks); an instance without both gets no
/// image–image score. `class` gives the prompt "A photo of a CLASS".
///
/// # Errors
/// Unreadable files or CLIP failures.
pub fn clip_similarity(
    instances: &[LoadedInstance],
    clip: &Clip,
    images: Option<&Path>,
    masks: Option<&Path>,
    class: Option<&str>,
) -> Result<ClipReport, CoreError> {
    let prompt = class.map(|c| format!("A photo of a {c}"));
    let text = match &prompt {
        Some(p) => Some(clip.embed_texts(&[p.as_str()]).map_err(clip_err)?),
        None => None,
    };
    let size = 2 * clip.vision().config().image_size;
    let mut per_instance = Vec::with_capacity(instances.len());
    for inst in instances {
        let renders = clip.embed_images(&orbit_renders(inst, size)?).map_err(clip_err)?;
        let name = &inst.record.name;
        let input = match (images.and_then(|d| find_image(d, name)), masks.map(|d| d.join(format!("{name}.png")))) {
            (Some(img), Some(mask)) if mask.is_file() => Some(masked_input(&img, &mask, &inst.record.crop)?),
            _ => None,
        };
        let image_image = match input {
            Some(img) => {
                let e = clip.embed_images(&[img]).map_err(clip_err)?;
                Some(mean(&column(&cosine_similarities(&renders, &e).map_err(clip_err)?)))
            }
            None => None,
        };
        let image_text = match &text {
            Some(t) => Some(mean(&column(&cosine_similarities(&renders, t).map_err(clip_err)?))),
            None => None,
        };
        per_instance.push(ClipInstanceScore { name: name.clone(), image_image, image_text });
    }
    let avg = |f: fn(&ClipInstanceScore) -> Option<f64>| {
        let v: Vec<f64> = per_instance.iter().filter_map(f).collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    Ok(ClipReport {
        prompt,
        views: CLIP_VIEWS,
        elevation_deg: CLIP_ELEVATION_DEG,
        mean_image_image: avg(|s| s.image_image),
        mean_image_text: avg(|s| s.image_text),
        per_instance,
    })
}

fn column(m: &[Vec<f32>]) -> Vec<f32> {
    m.iter().map(|r| r[0]).collect()
}

/// `DIR/NAME.{png,jpg,jpeg}`, the first that exists.
fn find_image(dir: &Path, name: &str) -> Option<std::path::PathBuf> {
    ["png", "jpg", "jpeg", "PNG", "JPG", "JPEG"].iter().map(|e| dir.join(format!("{name}.{e}"))).find(|p| p.is_file())
}
