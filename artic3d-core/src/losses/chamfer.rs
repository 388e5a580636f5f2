use candle_core::{Device, Tensor};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

use crate::error::{CoreError, Result};

/// Per image: pixel → vertex pairs `(vertex, cell position, constant part of the distance)`
/// and vertex → pixel pairs `(cell position, constant part)`.
type Pairs = (Vec<(u32, [f32; 2], f32)>, Vec<([f32; 2], f32)>);

/// The nearest neighbours of spec §8.1 with features (`d > 0`), found exactly without
/// comparing every cell with every vertex:
///
/// - cell → vertex: `min_k` splits by part into `‖φ_p − ψ_b‖²/d + min_{k∈b} w²‖c_p − uv_k‖²`;
///   one 2D k-d tree per part answers the inner minimum, and parts are visited in order of
///   their feature distance, stopping once that alone exceeds the best total.
/// - vertex → cell: for a vertex of part `b` the cost of cell `p` is
///   `w²‖uv − c_p‖² + (1 − m_p)² + ‖ψ_b − φ_p‖²/d`; the per-part additive costs are
///   tabulated once, and the cells are searched in rings around the vertex's nearest cell
///   until the ring's distance alone exceeds the best cost found.
///
/// A cell outside the photo (`frame[p] < ½`) may hold any point: its additive cost is 0 (its
/// mask and features are unknown), as the mask-only chamfer treats it.
#[allow(clippy::too_many_arguments)]
fn semantic_pairs<'p>(
    uvb: &[f32],
    m: &[f32],
    phi: &[f32],
    d: usize,
    psi: &dyn Fn(usize) -> &'p [f32],
    verts_per_part: usize,
    hw: usize,
    w: f32,
    frame: Option<&[f32]>,
) -> Pairs {
    let n = uvb.len() / 2;
    let p_count = hw * hw;
    let nb = n.div_ceil(verts_per_part);
    let inv_d = 1.0 / d as f32;
    let step = 1.0 / (hw - 1) as f32;
    let cell = |p: usize| [(p % hw) as f32 * step, (p / hw) as f32 * step];
    let fdist = |p: usize, b: usize| -> f32 {
        phi[p * d..(p + 1) * d].iter().zip(psi(b)).map(|(a, c)| (a - c) * (a - c)).sum::<f32>() * inv_d
    };
    // Per part and cell: the constant part of the vertex → cell cost.
    let outside = |p: usize| frame.is_some_and(|f| f[p] < 0.5);
    let costs: Vec<Vec<f32>> = (0..nb)
        .map(|b| {
            (0..p_count)
                .map(|p| if outside(p) { 0.0 } else { (if m[p] > 0.0 { 0.0 } else { 1.0 }) + fdist(p, b) })
                .collect()
        })
        .collect();
    let trees: Vec<ImmutableKdTree<f32, 2>> = (0..nb)
        .map(|b| {
            let pts: Vec<[f32; 2]> = (b * verts_per_part..((b + 1) * verts_per_part).min(n))
                .map(|k| [w * uvb[k * 2], w * uvb[k * 2 + 1]])
                .collect();
            ImmutableKdTree::new_from_slice(&pts)
        })
        .collect();
    let mut pix = Vec::new();
    for p in (0..p_count).filter(|&p| m[p] > 0.0) {
        let c = cell(p);
        let mut order: Vec<(f32, usize)> = (0..nb).map(|b| (costs[b][p], b)).collect();
        order.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut best = (f32::INFINITY, 0u32, 0f32);
        for (fd, b) in order {
            if fd >= best.0 {
                break;
            }
            let nn = trees[b].nearest_one::<SquaredEuclidean>(&[w * c[0], w * c[1]]);
            if fd + nn.distance < best.0 {
                best = (fd + nn.distance, (b * verts_per_part) as u32 + nn.item as u32, fd);
            }
        }
        pix.push((best.1, c, best.2));
    }
    let mut vtx = Vec::with_capacity(n);
    for k in 0..n {
        let cost = &costs[k / verts_per_part];
        let (u, v) = (uvb[k * 2] / step, uvb[k * 2 + 1] / step);
        let (sj, si) = (u.round().clamp(0.0, (hw - 1) as f32), v.round().clamp(0.0, (hw - 1) as f32));
        let off = (u - sj).abs().max((v - si).abs());
        let (sj, si) = (sj as i64, si as i64);
        let mut best = (f32::INFINITY, 0usize);
        let visit = |i: i64, j: i64, best: &mut (f32, usize)| {
            if i < 0 || j < 0 || i >= hw as i64 || j >= hw as i64 {
                return;
            }
            let p = i as usize * hw + j as usize;
            let c = cell(p);
            let (dx, dy) = (w * (uvb[k * 2] - c[0]), w * (uvb[k * 2 + 1] - c[1]));
            let t = dx * dx + dy * dy + cost[p];
            if t < best.0 {
                *best = (t, p);
            }
        };
        for r in 0..hw as i64 {
            let bound = (r as f32 - off).max(0.0) * step * w;
            if bound * bound >= best.0 {
                break;
            }
            if r == 0 {
                visit(si, sj, &mut best);
                continue;
            }
            for t in -r..=r {
                visit(si - r, sj + t, &mut best);
                visit(si + r, sj + t, &mut best);
                if t != -r && t != r {
                    visit(si + t, sj - r, &mut best);
                    visit(si + t, sj + r, &mut best);
                }
            }
        }
        vtx.push((cell(best.1), cost[best.1]));
    }
    (pix, vtx)
}

/// Per-image feature maps on an `hw × hw` grid over each crop for the semantic losses: a
/// foreground mask and `d`-dimensional features per cell (`d` may be 0: `feat` is then a 2D
/// chamfer between the mask and the projected vertices, with the saliency channel), and the
/// part clusters (spec §2.7–2.8).
#[derive(Clone, Debug)]
pub struct FeatureGrid {
    /// Grid side.
    pub hw: usize,
    /// Feature dimension (0 without features).
    pub dim: usize,
    /// `[N][hw·hw]` mask values (`> 0` = foreground).
    pub masks: Vec<Vec<f32>>,
    /// `[N][hw·hw·dim]` features, cell-major.
    pub features: Vec<Vec<f32>>,
    /// `[N][hw·hw]` part cluster of every cell: 0 = background, `1..=k` = cluster `j − 1`.
    pub labels: Vec<Vec<u8>>,
    /// `[k·dim]` the clusters' centroids (the reference's `feat_part`).
    pub centroids: Vec<f32>,
    /// `[N][k]` each cluster's centre in the crop (normalised `x`, `y`) and whether the
    /// image has it (1) or not (0).
    pub centres: Vec<Vec<[f32; 3]>>,
    /// `[N][hw·hw]` 1 where the cell lies inside the photo, 0 past its edge (empty: all
    /// inside). Surface points over cells outside the photo cost nothing.
    pub in_frame: Vec<Vec<f32>>,
    /// Whether the chamfer with descriptors treats cells outside the photo as unknown too
    /// ([`crate::SemanticsConfig::truncated_parts`]); the mask-only chamfer always does.
    pub truncated_parts: bool,
}

impl FeatureGrid {
    /// A grid of masks only (no features, no clusters).
    pub fn from_masks(hw: usize, masks: Vec<Vec<f32>>) -> Self {
        let features = masks.iter().map(|_| Vec::new()).collect();
        let labels = masks.iter().map(|_| Vec::new()).collect();
        let centres = masks.iter().map(|_| Vec::new()).collect();
        Self {
            hw,
            dim: 0,
            masks,
            features,
            labels,
            centroids: Vec::new(),
            centres,
            in_frame: Vec::new(),
            truncated_parts: false,
        }
    }

    /// Number of part clusters (0 without features).
    pub fn clusters(&self) -> usize {
        self.centroids.len().checked_div(self.dim).unwrap_or(0)
    }

    /// The cell-major features of image `i` at cell `p`.
    pub fn feature(&self, i: usize, p: usize) -> &[f32] {
        &self.features[i][p * self.dim..(p + 1) * self.dim]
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
    // Without ψ the term is the mask-only chamfer, whatever the grid holds.
    let d = if part_feats.is_empty() { 0 } else { grid.dim };
    let p_count = hw * hw;
    let values = uv.detach().to_dtype(candle_core::DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
    let w = w_xy as f32;
    if d > 0 && part_feats.len() < n.div_ceil(verts_per_part.max(1)) * d {
        return Err(CoreError::Length {
            what: "part features ψ".into(),
            expected: n.div_ceil(verts_per_part.max(1)) * d,
            got: part_feats.len(),
        });
    }
    let cell = |p: usize| [(p % hw) as f32 / (hw - 1) as f32, (p / hw) as f32 / (hw - 1) as f32];
    let terms: Vec<Pairs> = images
        .par_iter()
        .enumerate()
        .map(|(bi, &img)| {
            let m = &grid.masks[img];
            let phi = &grid.features[img];
            let uvb = &values[bi * n * 2..(bi + 1) * n * 2];
            // A point over a cell outside the photo may be there: such cells match any point.
            let frame = grid.in_frame.get(img).filter(|f| f.len() == p_count);
            if d > 0 {
                let psi = |b: usize| &part_feats[b * d..(b + 1) * d];
                let frame = frame.filter(|_| grid.truncated_parts).map(Vec::as_slice);
                return semantic_pairs(uvb, m, phi, d, &psi, verts_per_part, hw, w, frame);
            }
            let vval = |p: usize| if m[p] > 0.0 || frame.is_some_and(|f| f[p] < 0.5) { 1.0f32 } else { 0.0 };
            let fg: Vec<usize> = (0..p_count).filter(|&p| m[p] > 0.0).collect();
            let vpts: Vec<[f32; 3]> = (0..n).map(|k| [w * uvb[k * 2], w * uvb[k * 2 + 1], 1.0]).collect();
            let vt: ImmutableKdTree<f32, 3> = ImmutableKdTree::new_from_slice(&vpts);
            let pix = fg
                .iter()
                .map(|&p| {
                    let c = cell(p);
                    (vt.nearest_one::<SquaredEuclidean>(&[w * c[0], w * c[1], 1.0]).item as u32, c, 0.0)
                })
                .collect();
            let ppts: Vec<[f32; 3]> = (0..p_count)
                .map(|p| {
                    let c = cell(p);
                    [w * c[0], w * c[1], vval(p)]
                })
                .collect();
            let pt: ImmutableKdTree<f32, 3> = ImmutableKdTree::new_from_slice(&ppts);
            let vtx = vpts
                .iter()
                .map(|v| {
                    let p = pt.nearest_one::<SquaredEuclidean>(v).item as usize;
                    (cell(p), (vval(p) - 1.0).powi(2))
                })
                .collect();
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

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A random grid with features and a random vertex set in two parts.
    fn setup(seed: u64) -> (FeatureGrid, Vec<f32>, Vec<f32>, usize, usize) {
        let (hw, d, vpp, nb) = (12, 3, 7, 2);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let masks =
            vec![(0..hw * hw).map(|p| if (3..9).contains(&(p % hw)) && p / hw > 2 { 1.0 } else { 0.0 }).collect()];
        let features = vec![(0..hw * hw * d).map(|_| rng.random_range(-1.0..1.0)).collect()];
        let mut grid = FeatureGrid::from_masks(hw, masks);
        grid.dim = d;
        grid.features = features;
        let psi: Vec<f32> = (0..nb * d).map(|_| rng.random_range(-1.0..1.0)).collect();
        let uv: Vec<f32> = (0..nb * vpp * 2).map(|_| rng.random_range(-0.1..1.1)).collect();
        (grid, psi, uv, vpp, nb * vpp)
    }

    /// The loss by comparing every cell with every vertex (spec §8.1 literally); a cell
    /// outside the photo costs a vertex only its distance.
    fn brute_force(grid: &FeatureGrid, psi: &[f32], uv: &[f32], vpp: usize, w: f32) -> f64 {
        let outside = |p: usize| grid.truncated_parts && grid.in_frame.first().is_some_and(|f| f[p] < 0.5);
        let (hw, d) = (grid.hw, grid.dim);
        let n = uv.len() / 2;
        let q = |p: usize| {
            let mut v =
                vec![w * (p % hw) as f32 / (hw - 1) as f32, w * (p / hw) as f32 / (hw - 1) as f32, grid.masks[0][p]];
            v.extend(grid.feature(0, p).iter().map(|f| f / (d as f32).sqrt()));
            v
        };
        let r = |k: usize| {
            let mut v = vec![w * uv[k * 2], w * uv[k * 2 + 1], 1.0];
            v.extend(psi[(k / vpp) * d..(k / vpp + 1) * d].iter().map(|f| f / (d as f32).sqrt()));
            v
        };
        let d2 = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| f64::from(x - y).powi(2)).sum::<f64>();
        let cells: Vec<Vec<f32>> = (0..hw * hw).map(q).collect();
        let verts: Vec<Vec<f32>> = (0..n).map(r).collect();
        let t1: f64 = (0..hw * hw)
            .filter(|&p| grid.masks[0][p] > 0.0)
            .map(|p| verts.iter().map(|v| d2(&cells[p], v)).fold(f64::INFINITY, f64::min))
            .sum::<f64>()
            / (hw * hw) as f64;
        let t2: f64 = verts
            .iter()
            .map(|v| {
                cells
                    .iter()
                    .enumerate()
                    .map(|(p, c)| if outside(p) { d2(&c[..2], &v[..2]) } else { d2(c, v) })
                    .fold(f64::INFINITY, f64::min)
            })
            .sum::<f64>()
            / n as f64;
        t1 + 0.1 * t2
    }

    /// Cells past the photo's edge (the two right columns, the top row) take any vertex at
    /// no cost beyond its distance, with features (`truncated_parts`) and without: the
    /// indexed search equals the brute force, and a vertex moved onto such a cell costs less
    /// than on a background cell.
    #[test]
    fn cells_outside_the_photo_cost_only_distance() {
        for seed in 0..10 {
            let (mut grid, psi, uv, vpp, n) = setup(seed);
            let hw = grid.hw;
            grid.in_frame =
                vec![(0..hw * hw).map(|p| if p % hw >= hw - 2 || p / hw == 0 { 0.0 } else { 1.0 }).collect()];
            grid.truncated_parts = true;
            for w in [1.0f32, 2.0] {
                let t = Tensor::from_vec(uv.clone(), (1, n, 2), &Device::Cpu).unwrap();
                let got = feature_loss(&t, &grid, &[0], &psi, vpp, f64::from(w)).unwrap().to_scalar::<f32>().unwrap();
                let want = brute_force(&grid, &psi, &uv, vpp, w);
                assert!((f64::from(got) - want).abs() < 1e-5 * want.max(1.0), "seed {seed} w {w}: {got} vs {want}");
            }
        }
        // Without features: one vertex over the top-left background cell, then over the top
        // row's out-of-frame cells.
        let (hw, vpp) = (12, 4);
        let mut grid =
            FeatureGrid::from_masks(hw, vec![(0..hw * hw).map(|p| f32::from(u8::from(p / hw > 5))).collect()]);
        let base: Vec<f32> = (0..vpp).flat_map(|k| [0.5 + 0.05 * k as f32, 0.8]).collect();
        let cost = |grid: &FeatureGrid, extra: [f32; 2]| {
            let mut v = base.clone();
            v.extend(extra);
            let t = Tensor::from_vec(v, (1, vpp + 1, 2), &Device::Cpu).unwrap();
            feature_loss(&t, grid, &[0], &[], vpp + 1, 1.0).unwrap().to_scalar::<f32>().unwrap()
        };
        let inside = cost(&grid, [0.0, 0.0]);
        grid.in_frame = vec![(0..hw * hw).map(|p| if p / hw == 0 { 0.0 } else { 1.0 }).collect()];
        let outside = cost(&grid, [0.0, 0.0]);
        // Inside, its nearest admissible cell is the foreground's top-left one, (0, 6/11):
        // the vertex → pixel mean gains 0.1·(6/11)²/5; outside, nothing.
        let want = 0.1 * (6.0f32 / 11.0).powi(2) / (vpp + 1) as f32;
        assert!((inside - outside - want).abs() < 1e-5, "out-of-frame {outside} vs background {inside}, want {want}");
    }

    #[test]
    fn indexed_search_equals_brute_force() {
        for seed in 0..20 {
            let (grid, psi, uv, vpp, n) = setup(seed);
            for w in [1.0f32, 2.0] {
                let t = Tensor::from_vec(uv.clone(), (1, n, 2), &Device::Cpu).unwrap();
                let got = feature_loss(&t, &grid, &[0], &psi, vpp, f64::from(w)).unwrap().to_scalar::<f32>().unwrap();
                let want = brute_force(&grid, &psi, &uv, vpp, w);
                assert!((f64::from(got) - want).abs() < 1e-5 * want.max(1.0), "seed {seed} w {w}: {got} vs {want}");
            }
        }
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let (grid, psi, uv, vpp, n) = setup(5);
        let var =
            candle_core::Var::from_tensor(&Tensor::from_vec(uv.clone(), (1, n, 2), &Device::Cpu).unwrap()).unwrap();
        let loss = feature_loss(var.as_tensor(), &grid, &[0], &psi, vpp, 2.0).unwrap();
        let g = loss.backward().unwrap().get(var.as_tensor()).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let eps = 1e-3f64;
        let at = |v: &[f32]| brute_force(&grid, &psi, v, vpp, 2.0);
        let mut checked = 0;
        for k in 0..uv.len() {
            let mut up = uv.clone();
            let mut dn = uv.clone();
            up[k] += eps as f32;
            dn[k] -= eps as f32;
            let fd = (at(&up) - at(&dn)) / (2.0 * eps);
            // Away from a change of nearest neighbour the loss is smooth (quadratic).
            let second = at(&up) + at(&dn) - 2.0 * at(&uv);
            if second.abs() < 1e-6 {
                assert!((fd - f64::from(g[k])).abs() < 2e-3 * fd.abs().max(1.0), "coordinate {k}: fd {fd} vs {}", g[k]);
                checked += 1;
            }
        }
        assert!(checked > uv.len() / 2, "only {checked} coordinates were smooth");
    }
}
