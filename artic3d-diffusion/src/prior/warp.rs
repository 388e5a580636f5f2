//! Warping latents by a fixed flow (T-DASS, method spec §12 step 5): torch's
//! `grid_sample(z, grid, mode="bilinear", padding_mode="zeros", align_corners=False)` for a
//! constant grid, built from `index_select` so that gradients reach the sampled values.

use candle_core::{DType, Device, Tensor};

use crate::error::{DiffusionError, Result};

/// Where each cell of an `height × width` grid samples a source grid of the same size, and
/// how much the sample counts.
///
/// Positions are normalised as `grid_sample` with `align_corners = False` reads them: x = −1
/// is the left edge of the source's first column and +1 the right edge of its last (a cell
/// `j`'s centre is `(2j + 1)/width − 1`), y likewise for rows. A position outside the source
/// reads zeros (bilinearly blended with the cells inside).
///
/// ```
/// use artic3d_diffusion::LatentFlow;
/// let id = LatentFlow::identity(2, 4);
/// assert_eq!(id.grid[0], [-0.75, -0.5]);
/// assert_eq!(id.valid, vec![1.0; 8]);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct LatentFlow {
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
    /// Per cell (row-major), the normalised source position `[x, y]`.
    pub grid: Vec<[f32; 2]>,
    /// Per cell, the weight of its temporal residual in `[0, 1]` (the fraction of the cell
    /// the surface covers; 0 where nothing corresponds).
    pub valid: Vec<f32>,
}

impl LatentFlow {
    /// A flow from its parts.
    ///
    /// # Errors
    /// [`DiffusionError::Input`] when the lengths are not `height·width`, or a value is not
    /// finite, or a weight is outside `[0, 1]`.
    pub fn new(height: usize, width: usize, grid: Vec<[f32; 2]>, valid: Vec<f32>) -> Result<Self> {
        let n = height * width;
        if n == 0 || grid.len() != n || valid.len() != n {
            return Err(DiffusionError::Input(format!(
                "a {height}×{width} flow needs {n} positions and weights, got {} and {}",
                grid.len(),
                valid.len()
            )));
        }
        if grid.iter().flatten().any(|v| !v.is_finite()) || valid.iter().any(|v| !(0.0..=1.0).contains(v)) {
            return Err(DiffusionError::Input("a flow has a non-finite position or a weight outside [0, 1]".into()));
        }
        Ok(Self { height, width, grid, valid })
    }

    /// Every cell samples its own centre, with weight 1: warping by it returns the source.
    pub fn identity(height: usize, width: usize) -> Self {
        let grid = (0..height * width)
            .map(|p| {
                let (r, c) = (p / width, p % width);
                [centre(c, width), centre(r, height)]
            })
            .collect();
        Self { height, width, grid, valid: vec![1.0; height * width] }
    }
}

/// The normalised position of cell `i`'s centre along an axis of `n` cells.
fn centre(i: usize, n: usize) -> f32 {
    ((2 * i + 1) as f64 / n as f64 - 1.0) as f32
}

/// A bilinear gather over a flattened source: output `o` is `Σ_k weight[k][o]·src[index[k][o]]`
/// (four corners; corners outside the source have weight 0).
pub(crate) struct Gather {
    index: [Tensor; 4],
    weight: [Tensor; 4],
}

impl Gather {
    /// The gather of `flows`, flow `i` reading the `h × w` block that starts at
    /// `sources[i]·h·w` of a flattened source.
    pub(crate) fn new(flows: &[&LatentFlow], sources: &[usize], dtype: DType, device: &Device) -> Result<Self> {
        let n: usize = flows.iter().map(|f| f.height * f.width).sum();
        let mut index: [Vec<u32>; 4] = std::array::from_fn(|_| Vec::with_capacity(n));
        let mut weight: [Vec<f32>; 4] = std::array::from_fn(|_| Vec::with_capacity(n));
        for (flow, &src) in flows.iter().zip(sources) {
            let (h, w) = (flow.height, flow.width);
            let base = src * h * w;
            for g in &flow.grid {
                // align_corners = False: pixel coordinates of the sample, cell centres at integers.
                let ix = ((g[0] as f64 + 1.0) * w as f64 - 1.0) / 2.0;
                let iy = ((g[1] as f64 + 1.0) * h as f64 - 1.0) / 2.0;
                let (x0, y0) = (ix.floor(), iy.floor());
                let (fx, fy) = (ix - x0, iy - y0);
                let corners = [
                    (x0, y0, (1.0 - fx) * (1.0 - fy)),
                    (x0 + 1.0, y0, fx * (1.0 - fy)),
                    (x0, y0 + 1.0, (1.0 - fx) * fy),
                    (x0 + 1.0, y0 + 1.0, fx * fy),
                ];
                for (k, (cx, cy, wt)) in corners.into_iter().enumerate() {
                    let inside = cx >= 0.0 && cy >= 0.0 && cx < w as f64 && cy < h as f64;
                    let at = if inside { base + cy as usize * w + cx as usize } else { base };
                    index[k].push(at as u32);
                    weight[k].push(if inside { wt as f32 } else { 0.0 });
                }
            }
        }
        let index = index.map(|v| Tensor::from_vec(v, n, device));
        let weight = weight.map(|v| Tensor::from_vec(v, (1, n), device).and_then(|t| t.to_dtype(dtype)));
        let [i0, i1, i2, i3] = index;
        let [w0, w1, w2, w3] = weight;
        Ok(Self { index: [i0?, i1?, i2?, i3?], weight: [w0?, w1?, w2?, w3?] })
    }

    /// `src` `[C, L]` gathered to `[C, N]`.
    pub(crate) fn apply(&self, src: &Tensor) -> Result<Tensor> {
        let mut out: Option<Tensor> = None;
        for (i, w) in self.index.iter().zip(&self.weight) {
            let term = src.index_select(i, 1)?.broadcast_mul(w)?;
            out = Some(match out {
                None => term,
                Some(o) => (o + term)?,
            });
        }
        out.ok_or_else(|| DiffusionError::Input("empty gather".into()))
    }
}

/// `z` `[B, C, h, w]` → `[C, B·h·w]` (frame-major per channel), the layout [`Gather`] reads.
pub(crate) fn channels_first(z: &Tensor) -> Result<Tensor> {
    let (b, c, h, w) = z.dims4()?;
    Ok(z.permute((1, 0, 2, 3))?.contiguous()?.reshape((c, b * h * w))?)
}

/// Warps each latent `src[b]` (`[B, C, h, w]`) by its own flow `flows[b]`: the output's cell
/// `(r, c)` is `src[b]` sampled bilinearly at `flows[b].grid[r·w + c]`, zeros outside (the
/// weights `valid` are not applied). Differentiable with respect to `src`; the flows are
/// constants.
///
/// ```
/// use artic3d_diffusion::{LatentFlow, warp_latents};
/// use candle_core::{Device, Tensor};
/// let z = Tensor::arange(0f32, 8.0, &Device::Cpu)?.reshape((1, 2, 2, 2))?;
/// let back = warp_latents(&z, &[LatentFlow::identity(2, 2)])?;
/// assert_eq!(back.flatten_all()?.to_vec1::<f32>()?, z.flatten_all()?.to_vec1::<f32>()?);
/// # Ok::<(), artic3d_diffusion::DiffusionError>(())
/// ```
///
/// # Errors
/// [`DiffusionError::Input`] when there is not one flow per latent or a flow's size is not
/// the latents'.
pub fn warp_latents(src: &Tensor, flows: &[LatentFlow]) -> Result<Tensor> {
    let (b, c, h, w) = src.dims4()?;
    check_flows(flows.iter(), b, h, w)?;
    let refs: Vec<&LatentFlow> = flows.iter().collect();
    let sources: Vec<usize> = (0..b).collect();
    let gather = Gather::new(&refs, &sources, src.dtype(), src.device())?;
    let out = gather.apply(&channels_first(src)?)?;
    Ok(out.reshape((c, b, h, w))?.permute((1, 0, 2, 3))?.contiguous()?)
}

/// Every flow must be `h × w`, and there must be `count` of them.
pub(crate) fn check_flows<'a>(
    flows: impl ExactSizeIterator<Item = &'a LatentFlow>,
    count: usize,
    h: usize,
    w: usize,
) -> Result<()> {
    let n = flows.len();
    if n != count {
        return Err(DiffusionError::Input(format!("{n} flows for {count} latents")));
    }
    for f in flows {
        if (f.height, f.width) != (h, w) {
            return Err(DiffusionError::Input(format!("a {}×{} flow for {h}×{w} latents", f.height, f.width)));
        }
    }
    Ok(())
}
