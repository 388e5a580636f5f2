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

use artic3d_diffusion::{Clip, cosine_similarities};
use artic3d_render::preview::{orbit_camera, render_hard, shade_textured};
use candle_core::{Device, Tensor};
use glam::{Mat3, Vec3};
use image::RgbImage;
use serde::{Deserialize, Serialize};

use super::instance::LoadedInstance;
use crate::data::{Crop, InputImage};
use crate::error::{CoreError, Result};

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

/// The instance's posed mesh rotated back into the canonical frame.
fn canonical_vertices(inst: &LoadedInstance) -> Result<Vec<Vec3>> {
    let angles = Tensor::from_vec(inst.record.global_rot.to_vec(), (1, 3), &Device::Cpu)?;
    let r = crate::euler::euler_to_matrix(&angles, "ZXY")?.flatten_all()?.to_vec1::<f32>()?;
    // Row-major 3×3 → glam's column-major: the transpose is the inverse rotation.
    let rot_inv = Mat3::from_cols_array(&[r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8]]);
    Ok(inst.positions.iter().map(|p| rot_inv * Vec3::from_array(*p)).collect())
}

/// The 36 renders of an instance, `size`² each.
///
/// # Errors
/// Degenerate geometry.
pub fn orbit_renders(inst: &LoadedInstance, size: usize) -> Result<Vec<RgbImage>> {
    let verts = canonical_vertices(inst)?;
    let faces = artic3d_render::Faces::new(inst.asset.faces.clone(), verts.len())?;
    let mut out = Vec::with_capacity(CLIP_VIEWS);
    for k in 0..CLIP_VIEWS {
        let az = 360.0 * k as f64 / CLIP_VIEWS as f64;
        let (cam, light) = orbit_camera(&verts, az, CLIP_ELEVATION_DEG, size);
        let frame = render_hard(&verts, &faces, &cam, size, size)?;
        let mut rgb = vec![1.0f32; size * size * 3];
        shade_textured(&inst.asset, &verts, &cam, &frame, Some(light), &mut rgb);
        out.push(crate::export::rgb_image(&rgb, size, size));
    }
    Ok(out)
}

/// The input photo inside its mask, on white, cut to the square working crop at the
/// crop's own resolution (nearest samples; white outside the photo).
pub fn masked_input(image: &InputImage, crop: &Crop) -> RgbImage {
    let side = crop.side.round().max(1.0) as usize;
    let (rgb, mask) = image.sample_nearest(crop, side, 1.0);
    let mut out = rgb;
    for (px, &m) in out.chunks_exact_mut(3).zip(&mask) {
        if m <= 0.0 {
            px.copy_from_slice(&[1.0; 3]);
        }
    }
    crate::export::rgb_image(&out, side, side)
}

fn mean(v: &[f32]) -> f64 {
    v.iter().map(|&x| f64::from(x)).sum::<f64>() / v.len().max(1) as f64
}

/// Scores every instance. `inputs[i]` is instance `i`'s masked input ([`masked_input`]);
/// an instance without one gets no image–image score. `class` gives the prompt
/// "A photo of a CLASS".
///
/// # Errors
/// CLIP failures, or an `inputs` list whose length differs from `instances`.
pub fn clip_similarity(
    instances: &[LoadedInstance],
    clip: &Clip,
    inputs: &[Option<RgbImage>],
    class: Option<&str>,
) -> Result<ClipReport> {
    if inputs.len() != instances.len() {
        return Err(CoreError::Length {
            what: "CLIP masked inputs".into(),
            expected: instances.len(),
            got: inputs.len(),
        });
    }
    let prompt = class.map(|c| format!("A photo of a {c}"));
    let text = match &prompt {
        Some(p) => Some(clip.embed_texts(&[p.as_str()])?),
        None => None,
    };
    let size = 2 * clip.vision().config().image_size;
    let mut per_instance = Vec::with_capacity(instances.len());
    for (inst, input) in instances.iter().zip(inputs) {
        let renders = clip.embed_images(&orbit_renders(inst, size)?)?;
        let image_image = match input {
            Some(img) => {
                let e = clip.embed_images(std::slice::from_ref(img))?;
                Some(mean(&column(&cosine_similarities(&renders, &e)?)))
            }
            None => None,
        };
        let image_text = match &text {
            Some(t) => Some(mean(&column(&cosine_similarities(&renders, t)?))),
            None => None,
        };
        per_instance.push(ClipInstanceScore { name: inst.record.name.clone(), image_image, image_text });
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
