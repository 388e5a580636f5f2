//! Per-part UV textures (spec §6): 128 × 128 logit images per part, sampled bilinearly at
//! each vertex's spherical UV (sample first, then the sigmoid), then mirror-symmetrised.
//! The sampling is a fixed sparse linear map of the logits (the UVs come from sphere
//! points, which carry no gradient), so it is written with `index_select`, whose backward
//! (an `index_add`) is the exact bilinear-sampling gradient; Candle's bilinear upsampling
//! has no backward.

use candle_core::{DType, Device, Tensor};

use crate::error::Result;

/// Texture side in texels.
pub const TEXTURE_SIZE: usize = 128;

/// The spherical UV of a sphere point, both in `[−1, 1]`: `u = atan2(x, z)/π`,
/// `v = atan2(y, √(x² + z²))·2/π` (`v = −1` at the south pole, texture row 0).
pub fn sphere_uv(p: [f32; 3]) -> [f32; 2] {
    let u = p[0].atan2(p[2]) / std::f32::consts::PI;
    let v = p[1].atan2((p[0] * p[0] + p[2] * p[2]).sqrt()) * 2.0 / std::f32::consts::PI;
    [u, v]
}

/// Bilinear sampling of `nb` part textures at the UVs of a sphere's vertices.
#[derive(Clone, Debug)]
pub struct UvSampler {
    idx: [Tensor; 4],
    wgt: [Tensor; 4],
}

impl UvSampler {
    /// Precomputes corner indices and weights for `points` (one sphere's vertices, shared by
    /// every part) and `parts` textures; `align_corners = True`: `u` selects column
    /// `(u + 1)·(T − 1)/2`.
    ///
    /// # Errors
    /// Tensor errors.
    pub fn new(points: &[[f32; 3]], parts: usize, device: &Device) -> Result<Self> {
        let t = TEXTURE_SIZE;
        let scale = (t - 1) as f32 / 2.0;
        let n = points.len();
        let mut idx = [(); 4].map(|_| Vec::with_capacity(parts * n));
        let mut wgt = [(); 4].map(|_| Vec::with_capacity(parts * n));
        for b in 0..parts {
            for p in points {
                let [u, v] = sphere_uv(*p);
                let x = ((u + 1.0) * scale).clamp(0.0, (t - 1) as f32);
                let y = ((v + 1.0) * scale).clamp(0.0, (t - 1) as f32);
                let (x0, y0) = ((x.floor() as usize).min(t - 2), (y.floor() as usize).min(t - 2));
                let (fx, fy) = (x - x0 as f32, y - y0 as f32);
                let base = b * t * t;
                let corners = [
                    (x0, y0, (1.0 - fx) * (1.0 - fy)),
                    (x0 + 1, y0, fx * (1.0 - fy)),
                    (x0, y0 + 1, (1.0 - fx) * fy),
                    (x0 + 1, y0 + 1, fx * fy),
                ];
                for (c, &(cx, cy, w)) in corners.iter().enumerate() {
                    idx[c].push((base + cy * t + cx) as u32);
                    wgt[c].push(w);
                }
            }
        }
        let mk_i = |v: &Vec<u32>| Tensor::new(v.as_slice(), device);
        let mk_w = |v: &Vec<f32>| Tensor::from_vec(v.clone(), (v.len(), 1), device);
        Ok(Self {
            idx: [mk_i(&idx[0])?, mk_i(&idx[1])?, mk_i(&idx[2])?, mk_i(&idx[3])?],
            wgt: [mk_w(&wgt[0])?, mk_w(&wgt[1])?, mk_w(&wgt[2])?, mk_w(&wgt[3])?],
        })
    }

    /// Vertex colours `[nb·V, 3]` in `[0, 1]` from logits `[nb·T·T, 3]`, symmetrised over
    /// the vertex mirror map `mirror` (`c ← (c + c_σ)/2`).
    ///
    /// # Errors
    /// Shape errors.
    pub fn colors(&self, logits: &Tensor, mirror: &Tensor) -> Result<Tensor> {
        let mut acc: Option<Tensor> = None;
        for (i, w) in self.idx.iter().zip(&self.wgt) {
            let s = logits.index_select(i, 0)?.broadcast_mul(&w.to_dtype(logits.dtype())?)?;
            acc = Some(match acc {
                Some(a) => (a + s)?,
                None => s,
            });
        }
        let c = candle_nn::ops::sigmoid(&acc.unwrap_or(logits.zeros_like()?))?;
        let m = c.index_select(mirror, 0)?;
        Ok(((c + m)? * 0.5)?)
    }
}

/// Zero logits (0.5 grey after the sigmoid) for `parts` textures: `[parts·T·T, 3]`.
///
/// # Errors
/// Tensor errors.
pub fn blank_texture(parts: usize, device: &Device) -> Result<Tensor> {
    Ok(Tensor::zeros((parts * TEXTURE_SIZE * TEXTURE_SIZE, 3), DType::F32, device)?)
}

/// Sample-mode vertex colours (spec §6): each vertex takes the crop's colour at its
/// projection, unless its mirror vertex is nearer the camera (larger world Z), whose colour
/// it then takes. `verts` are world positions, `mirror` σV, `rgb` the `size²` crop,
/// `distance` the camera (see [`crate::to_screen`]).
pub fn sample_vertex_colors(
    verts: &[[f32; 3]],
    mirror: &[u32],
    rgb: &[f32],
    size: usize,
    distance: Option<f64>,
) -> Vec<[f32; 3]> {
    let sample = |p: &[f32; 3]| -> [f32; 3] {
        let k = distance.map_or(1.0, |d| (d / (d - f64::from(p[2]))) as f32);
        let u = (1.0 + k * p[0]) * size as f32 / 2.0 - 0.5;
        let v = (1.0 - k * p[1]) * size as f32 / 2.0 - 0.5;
        let (x0, y0) = (u.floor(), v.floor());
        let (fx, fy) = (u - x0, v - y0);
        let at = |x: f32, y: f32, c: usize| -> f32 {
            if x < 0.0 || y < 0.0 || x >= size as f32 || y >= size as f32 {
                0.0
            } else {
                rgb[(y as usize * size + x as usize) * 3 + c]
            }
        };
        [0, 1, 2].map(|c| {
            let top = at(x0, y0, c) * (1.0 - fx) + at(x0 + 1.0, y0, c) * fx;
            let bot = at(x0, y0 + 1.0, c) * (1.0 - fx) + at(x0 + 1.0, y0 + 1.0, c) * fx;
            top * (1.0 - fy) + bot * fy
        })
    };
    let own: Vec<[f32; 3]> = verts.iter().map(sample).collect();
    verts
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let m = mirror.get(k).map_or(k, |&m| m as usize);
            if p[2] >= verts[m][2] { own[k] } else { own[m] }
        })
        .collect()
}
