//! T-DASS on an animation's rendered frames (method spec §12 steps 3–6): flows from
//! rasterizing the posed mesh, then [`artic3d_diffusion::tdass_frames`] on the frames'
//! latents with a diffusion prior, decoded back to images.

use artic3d_diffusion::{Dass, NoiseSource, TdassConfig, TdassIteration, TdassReport, tdass_frames};
use artic3d_render::Camera;
use candle_core::{Device, Tensor};
use glam::Vec3;
use image::RgbImage;

use super::flow::sequence_flows;
use crate::error::{CoreError, Result};

/// The prompt of T-DASS (spec §12 step 4): "A photo of CLASS in white background", with the
/// full class string.
pub fn animation_prompt(class: &str) -> String {
    format!("A photo of {} in white background", class.trim())
}

/// How many leading frames of a playback are distinct when it is a ping-pong (frames
/// `0 … K−1`, then `K−2 … 1`, as [`super::Sequence::ping_pong`] plays): `K`; otherwise every
/// frame (`vertices.len()`). Frames are compared by their vertices.
pub fn distinct_prefix(vertices: &[Vec<Vec3>]) -> usize {
    let n = vertices.len();
    if n < 4 || !n.is_multiple_of(2) {
        return n;
    }
    let k = n / 2 + 1;
    let mirrored = (k..n).all(|i| vertices[i] == vertices[2 * k - 2 - i]);
    if mirrored { k } else { n }
}

/// The playback index → distinct-frame index of a ping-pong of `k` distinct frames shown as
/// `n` (identity when `k == n`).
pub fn playback_order(k: usize, n: usize) -> Vec<usize> {
    (0..n).map(|i| if i < k { i } else { 2 * k - 2 - i }).collect()
}

/// What [`fine_tune_frames`] returns.
#[derive(Clone, Debug)]
pub struct TunedFrames {
    /// The fine-tuned frames, one per input frame.
    pub frames: Vec<RgbImage>,
    /// Losses, temporal loss before and after, seconds.
    pub report: TdassReport,
}

/// RGB images → `[K, 3, H, W]` in [0, 1].
fn to_tensor(frames: &[RgbImage], device: &Device) -> Result<Tensor> {
    let (w, h) = frames[0].dimensions();
    let (w, h) = (w as usize, h as usize);
    let mut data = Vec::with_capacity(frames.len() * 3 * h * w);
    for f in frames {
        for ch in 0..3 {
            data.extend(f.pixels().map(|p| f32::from(p[ch]) / 255.0));
        }
    }
    Ok(Tensor::from_vec(data, (frames.len(), 3, h, w), device)?)
}

/// `[K, 3, H, W]` in [0, 1] → RGB images.
fn to_images(t: &Tensor) -> Result<Vec<RgbImage>> {
    let (k, _, h, w) = t.dims4()?;
    let v = t.to_dtype(candle_core::DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
    Ok((0..k)
        .map(|f| {
            RgbImage::from_fn(w as u32, h as u32, |x, y| {
                let at = |ch: usize| v[((f * 3 + ch) * h + y as usize) * w + x as usize];
                image::Rgb([0, 1, 2].map(|ch| (at(ch).clamp(0.0, 1.0) * 255.0).round() as u8))
            })
        })
        .collect())
}

/// Fine-tunes the rendered `frames` of a mesh (`faces`) posed at `vertices[v]` and seen by
/// `cam` (the camera they were rendered with) with T-DASS: flows between consecutive frames
/// at the codec's latent resolution ([`sequence_flows`]), the frames encoded, `cfg.iterations`
/// Adam steps on their latents against `dass`'s targets and the temporal term, decoded.
/// `seed` fixes every noise draw; `progress` sees each iteration.
///
/// # Errors
/// [`CoreError::Input`] for no frames, frames of different or non-square sizes, a frame side
/// the codec does not divide, or a vertex list per frame that does not match; model errors
/// and a non-finite loss.
#[allow(clippy::too_many_arguments)]
pub fn fine_tune_frames(
    faces: &[[u32; 3]],
    vertices: &[Vec<Vec3>],
    frames: &[RgbImage],
    cam: &Camera,
    dass: &Dass<'_>,
    cfg: &TdassConfig,
    seed: u64,
    device: &Device,
    progress: impl FnMut(usize, &TdassIteration),
) -> Result<TunedFrames> {
    let Some(first) = frames.first() else {
        return Err(super::AnimationError::ZeroFrames.into());
    };
    let (w, h) = first.dimensions();
    if w != h || frames.iter().any(|f| f.dimensions() != (w, h)) || vertices.len() != frames.len() {
        return Err(CoreError::Input(format!(
            "T-DASS needs square frames of one size and one pose per frame ({} frames, {} poses)",
            frames.len(),
            vertices.len()
        )));
    }
    let cell = dass.codec.downscale();
    if !(w as usize).is_multiple_of(cell) {
        return Err(CoreError::Input(format!("T-DASS frames must be a multiple of {cell} pixels a side, not {w}")));
    }
    let flows = sequence_flows(faces, vertices, cam, w as usize, cell)?;
    let x = to_tensor(frames, device)?;
    let out = tdass_frames(dass, &x, &flows, cfg, &mut NoiseSource::new(seed), progress)?;
    Ok(TunedFrames { frames: to_images(&out.frames)?, report: out.report })
}
