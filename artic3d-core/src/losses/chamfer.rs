use candle_core::{Device, Tensor};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

use crate::error::{CoreError, Result};

/// Per-image feature maps on an `hw × hw` grid for the semantic (`feat`) loss: a foreground
/// mask and `d`-dimensional features per cell (`d` may be 0: the loss is then a 2D chamfer
/// between the mask and the projected vertices, with the saliency channel).
#[derive(Clone, Debug)]
pub struct FeatureGrid {
    /// Grid side.
    pub hw: usize,
    /// Feature dimension.
    pub dim: usize,
    /// `[N][hw·hw]` mask values (`> 0` = foreground).
    pub masks: Vec<Vec<f32>>,
    /// `[N][hw·hw·dim]` features.
    pub features: Vec<Vec<f32>>,
}

impl FeatureGrid {
    /// A grid of masks only (no features).
    pub fn from_masks(hw: usize, masks: Vec<Vec<f32>>) -> Self {
        let features = masks.iter().map(|_| Vec::new()).collect();
        Self { hw, dim: 0, masks, features }
    }
}

/// The semantic consistency loss of spec §8.1.
///
/// Pixel points `q = (w·j/(hw−1), w·i/(hw−1), m, φ/√d)`, vertex points
/// `r = (w·u, w·v, 1, ψ_part/√d)`; `L = mean_b[(1/hw²)·Σ_p m_p·min_k ‖q_p − r_k‖²] +
/// 0.1·mean_b[(1/n)·Σ_k min_p ‖r_k − q_p‖²]`. Nearest neighbours are found outside the graph
/// (k-d tree when `d = 0`); the distances are differentiable in the vertex positions.
///
/// `uv` is `[B, n, 2]` (normalised image coordinates of every vertex of the selected
/// images `images`), `part_feats` `[nb·d]` (ψ), `verts_per_part` maps vertex `k` to part
/// `k / verts_per_part`.
///
/// # Errors
/// Shape mismatches.
pub fn feature_loss(
    uv: &Tensor,
    grid: &FeatureGrid,
    images: &[usize],
    part_feats: &[f32],
    verts_per_part: usize,
    w_xy: f64,
) -> Result<Tensor> {
    let (b, n, _) = uv.dims3()?;
    if images.len() != b {
        return Err(CoreError::Input(format!("feature loss: {} images for a batch of {b}", images.len())));
    }
    let hw = grid.hw;
    let d = grid.dim;
    let p_count = hw * hw;
    let values = uv.detach().to_dtype(candle_core::DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
    let w = w_xy as f32;
    let inv_sqrt_d = if d > 0 { 1.0 / (d as f32).sqrt() } else { 0.0 };
    let cell = |p: usize| [(p % hw) as f32 / (hw - 1) as f32, (p / hw) as f32 / (hw - 1) as f32];
    // Per image: (pixel terms: vertex index, target uv, constant) and (vertex terms: target uv, constant).
    type Terms = (Vec<(u32, [f32; 2], f32)>, Vec<([f32; 2], f32)>);
    let terms: Vec<Terms> = images
        .par_iter()
        .enumerate()
        .map(|(bi, &img)| {
            let m = &grid.masks[img];
            let phi = &grid.features[img];
            let uvb = &values[bi * n * 2..(bi + 1) * n * 2];
            let feat_d2 = |p: usize, k: usize| -> f32 {
                if d == 0 {
                    return 0.0;
                }
                let part = k / verts_per_part;
                (0..d).map(|c| ((phi[p * d + c] - part_feats[part * d + c]) * inv_sqrt_d).powi(2)).sum()
            };
            let mval = |p: usize| if m[p] > 0.0 { 1.0f32 } else { 0.0 };
            let full = |p: usize, k: usize| -> f32 {
                let c = cell(p);
                let (dx, dy) = (w * (c[0] - uvb[k * 2]), w * (c[1] - uvb[k * 2 + 1]));
                dx * dx + dy * dy + (mval(p) - 1.0).powi(2) + feat_d2(p, k)
            };
            let fg: Vec<usize> = (0..p_count).filter(|&p| m[p] > 0.0).collect();
            let mut pix = Vec::with_capacity(fg.len());
            let mut vtx = Vec::with_capacity(n);
            if d == 0 {
                let vpts: Vec<[f32; 3]> = (0..n).map(|k| [w * uvb[k * 2], w * uvb[k * 2 + 1], 1.0]).collect();
                let vt: ImmutableKdTree<f32, 3> = ImmutableKdTree::new_from_slice(&vpts);
                for &p in &fg {
                    let c = cell(p);
                    let k = vt.nearest_one::<SquaredEuclidean>(&[w * c[0], w * c[1], 1.0]).item as usize;
                    pix.push((k as u32, c, 0.0));
                }
                let ppts: Vec<[f32; 3]> = (0..p_count)
                    .map(|p| {
                        let c = cell(p);
                        [w * c[0], w * c[1], mval(p)]
                    })
                    .collect();
                let pt: ImmutableKdTree<f32, 3> = ImmutableKdTree::new_from_slice(&ppts);
                for v in &vpts {
                    let p = pt.nearest_one::<SquaredEuclidean>(v).item as usize;
                    vtx.push((cell(p), (mval(p) - 1.0).powi(2)));
                }
            } else {
                for &p in &fg {
                    let k = (0..n).min_by(|&a, &b| full(p, a).total_cmp(&full(p, b))).unwrap_or(0);
                    pix.push((k as u32, cell(p), feat_d2(p, k)));
                }
                for k in 0..n {
                    let p = (0..p_count).min_by(|&a, &b| full(a, k).total_cmp(&full(b, k))).unwrap_or(0);
                    vtx.push((cell(p), (mval(p) - 1.0).powi(2) + feat_d2(p, k)));
                }
            }
            (pix, vtx)
        })
        .collect();
    let dev: &Device = uv.device();
    let flat = uv.reshape((b * n, 2))?;
    // Pixel → vertex terms.
    let mut idx = Vec::new();
    let mut tgt = Vec::new();
    let mut c1 = 0f64;
    for (bi, (pix, _)) in terms.iter().enumerate() {
        for &(k, c, cst) in pix {
            idx.push(bi as u32 * n as u32 + k);
            tgt.extend(c);
            c1 += f64::from(cst);
        }
    }
    let scale1 = 1.0 / (p_count * b) as f64;
    let l1 = if idx.is_empty() {
        Tensor::zeros((), uv.dtype(), dev)?
    } else {
        let gathered = flat.index_select(&Tensor::new(idx.as_slice(), dev)?, 0)?;
        let t = Tensor::from_vec(tgt, (idx.len(), 2), dev)?.to_dtype(uv.dtype())?;
        (gathered - t)?.sqr()?.sum_all()?.affine(w_xy * w_xy * scale1, c1 * scale1)?
    };
    // Vertex → pixel terms.
    let mut tgt2 = Vec::with_capacity(b * n * 2);
    let mut c2 = 0f64;
    for (_, vtx) in &terms {
        for &(c, cst) in vtx {
            tgt2.extend(c);
            c2 += f64::from(cst);
        }
    }
    let scale2 = 0.1 / (b * n) as f64;
    let t2 = Tensor::from_vec(tgt2, (b * n, 2), dev)?.to_dtype(uv.dtype())?;
    let l2 = (flat - t2)?.sqr()?.sum_all()?.affine(w_xy * w_xy * scale2, c2 * scale2)?;
    Ok((l1 + l2)?)
}
