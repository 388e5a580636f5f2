//! Layered RGB blending (Monnier et al., UNICORN): front-to-back "over" compositing of the K
//! fragments with occupancy `α_k = exp(−max(dist_k, 0) / σ)`.

use std::ops::Range;

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp2, DType, Layout, Shape, Tensor};

use super::driver::{accumulate, for_each_band, storage_slice, with_values, zeroed};
use super::silhouette::check_sigma;
use crate::error::{RenderError, Result};
use crate::pool::Recycled;
use crate::raster::geometry::{
    FaceSetup, Sample, add_bary_grad, add_d2_grad, barycentric, clipped_barycentric, sample, sample_on_edge,
};
use crate::raster::input::{check_finite, check_vertex_shape, float_dtype, to_vec};
use crate::raster::{Cached, Fragments};
use crate::real::Real;

/// Differentiable layered blend of per-vertex attributes: `[B, H, W, C + 1]`, the C blended
/// channels followed by alpha.
///
/// With the pixel's fragments sorted front to back, `α_k = exp(−max(dist_k, 0)/σ)` (1 inside a
/// face, decaying with the squared NDC distance outside), colour `c_k` interpolated from the
/// face's vertex attributes with clipped barycentrics, and transmittance `T_1 = 1`,
/// `T_{k+1} = T_k (1 − α_k)`:
/// `out = Σ_k T_k α_k c_k + T_{K+1} background`, `alpha = 1 − T_{K+1}`.
///
/// `colors` is `[B, V, C]` (any C ≥ 1: RGB, features, part one-hots), `background` has C
/// values (one colour for the batch) or B·C values (one per mesh) and gets no gradient.
/// Gradients flow to `screen_verts` (x, y) and `colors`, to each only when it depends on a
/// variable: the backward pass skips the work for a constant input (fixed colours, as when
/// rendering fixed features to fit a shape, cost less).
///
/// # Errors
/// A bad sigma, shape or dtype, or non-finite colours.
pub fn layered_rgb(
    screen_verts: &Tensor,
    colors: &Tensor,
    frags: &Fragments,
    sigma: f64,
    background: &[f64],
) -> Result<Tensor> {
    check_sigma(sigma)?;
    let batch = check_vertex_shape(screen_verts, &frags.faces, "screen vertices")?;
    let dtype = float_dtype(screen_verts, "screen vertices")?;
    let cd = colors.dims();
    if cd.len() != 3 || cd[0] != batch || cd[1] != frags.faces.num_vertices() || cd[2] == 0 || batch != frags.batch {
        return Err(RenderError::Shape {
            what: "colors",
            expected: format!(
                "[{}, {}, C] with C >= 1, matching the rasterized batch",
                frags.batch,
                frags.faces.num_vertices()
            ),
            got: cd.to_vec(),
        });
    }
    if colors.dtype() != dtype {
        return Err(RenderError::DType { what: "colors", got: colors.dtype() });
    }
    let channels = cd[2];
    let background = match background.len() {
        n if n == channels => background.repeat(batch),
        n if n == channels * batch => background.to_vec(),
        n => {
            return Err(RenderError::Shape {
                what: "background",
                expected: format!("{channels} or {} values", channels * batch),
                got: vec![n],
            });
        }
    };
    if background.iter().any(|x| !x.is_finite()) {
        return Err(RenderError::InvalidSetting("background colour must be finite".into()));
    }
    match dtype {
        DType::F64 => check_finite(&to_vec::<f64>(colors, "colors")?, cd[1], channels, "colour")?,
        _ => check_finite(&to_vec::<f32>(colors, "colors")?, cd[1], channels, "colour")?,
    }
    let op = LayeredOp { frags: frags.clone(), sigma_px: sigma * frags.settings.ndc2_to_px2(), channels, background };
    // The kernels run on the CPU; `to_device` is differentiable, so other devices work too.
    let device = screen_verts.device().clone();
    let cpu = candle_core::Device::Cpu;
    let out = screen_verts.to_device(&cpu)?.contiguous()?.apply_op2(&colors.to_device(&cpu)?.contiguous()?, op)?;
    Ok(out.to_device(&device)?)
}

struct LayeredOp {
    frags: Fragments,
    sigma_px: f64,
    channels: usize,
    /// `[B, C]`.
    background: Vec<f64>,
}

/// One visible fragment of a pixel, as the backward pass's back-to-front sweep needs it: which
/// of the pixel's slots it is, its occupancy and the transmittance in front of it. The sweep
/// evaluates the face at the pixel itself, so the first pass neither builds nor copies a
/// whole [`Sample`] per layer.
#[derive(Clone, Copy)]
struct Layer<T> {
    slot: usize,
    alpha: T,
    trans: T,
}

/// The layered occupancy of a fragment: 1 inside, `exp(−d²/σ)` outside.
#[inline]
fn occupancy<T: Real>(smp: &Sample<T>, inv_sigma: T) -> T {
    if smp.inside { T::ONE } else { occupancy_outside(smp.d2, inv_sigma) }
}

/// [`occupancy`] from a signed squared distance (negative inside, as the rasterizer stores it;
/// an inside fragment at distance 0 gives `exp(0) = 1` either way).
#[inline]
fn occupancy_signed<T: Real>(dist: T, inv_sigma: T) -> T {
    if dist < T::ZERO { T::ONE } else { occupancy_outside(dist, inv_sigma) }
}

#[inline]
fn occupancy_outside<T: Real>(d2: T, inv_sigma: T) -> T {
    (-d2 * inv_sigma).exp()
}

/// The attributes (`[V, C]`, `c` channels) of the three corners of triangle `tri`.
///
/// With the channel count known at compile time (`C > 0`, then `c == C`) each corner is one
/// bounds-checked row of fixed length, cheaper than the dynamic path's range slicing; this
/// runs for every layer of every pixel.
#[inline(always)]
fn corners<'a, T: Real, const C: usize>(tri: &[u32; 3], colors: &'a [T], c: usize) -> [&'a [T]; 3] {
    if C > 0 {
        let rows = colors.as_chunks::<C>().0;
        tri.map(|vi| &rows[vi as usize][..])
    } else {
        tri.map(|vi| &colors[vi as usize * c..(vi as usize + 1) * c])
    }
}

/// Row `vi` (`c` values) of a `[V, c]` buffer, mutable; fixed-length when `C > 0` (as
/// [`corners`]).
#[inline(always)]
fn row_mut<T, const C: usize>(values: &mut [T], vi: u32, c: usize) -> &mut [T] {
    if C > 0 {
        &mut values.as_chunks_mut::<C>().0[vi as usize][..]
    } else {
        &mut values[vi as usize * c..(vi as usize + 1) * c]
    }
}

/// Channel `ch` of the attributes at clipped barycentrics `bc`, from the triangle's
/// [`corners`].
#[inline(always)]
fn interpolate<T: Real>(corners: &[&[T]; 3], bc: &[T; 3], ch: usize) -> T {
    bc[0] * corners[0][ch] + bc[1] * corners[1][ch] + bc[2] * corners[2][ch]
}

impl LayeredOp {
    /// Collects the visible layers of a pixel (stopping after the first opaque one). Returns
    /// the final transmittance.
    ///
    /// With the rasterizer's hits the occupancies come from its signed distances alone (no
    /// face is evaluated here); without them each face is sampled (and the sweep samples it
    /// again).
    fn layers<T: Real>(
        &self,
        setups: &[Option<FaceSetup<T>>],
        ids: &[u32],
        dists: Option<&[T]>,
        px: T,
        py: T,
        out: &mut Vec<Layer<T>>,
    ) -> T {
        let inv_sigma = T::of(1.0 / self.sigma_px);
        out.clear();
        let mut trans = T::ONE;
        for (slot, &id) in ids.iter().enumerate() {
            let alpha = match dists {
                // The rasterizer kept only faces with setups.
                Some(d) => occupancy_signed(d[slot], inv_sigma),
                None => {
                    let Some(f) = setups[id as usize].as_ref() else { continue };
                    occupancy(&sample(f, px, py), inv_sigma)
                }
            };
            out.push(Layer { slot, alpha, trans });
            trans *= T::ONE - alpha;
            if trans == T::ZERO {
                break;
            }
        }
        trans
    }

    /// The channel count: `C` when the caller specialised for it (the channel loops then
    /// unroll), else the runtime count (`C = 0`).
    #[inline(always)]
    fn channels_for<const C: usize>(&self) -> usize {
        if C > 0 { C } else { self.channels }
    }

    fn forward<T: Cached>(&self, verts: &[T], colors: &[T]) -> Vec<T> {
        match self.channels {
            1 => self.forward_c::<T, 1>(verts, colors),
            3 => self.forward_c::<T, 3>(verts, colors),
            4 => self.forward_c::<T, 4>(verts, colors),
            _ => self.forward_c::<T, 0>(verts, colors),
        }
    }

    fn forward_c<T: Cached, const C: usize>(&self, verts: &[T], colors: &[T]) -> Vec<T> {
        let fr = &self.frags;
        let (h, w, c) = (fr.settings.height, fr.settings.width, self.channels_for::<C>());
        let all = fr.all_setups(verts);
        let inputs = Inputs { setups: &all.setups, hits: all.hits(), colors, grad: &[] };
        let mut out = zeroed(fr.batch * h * w * (c + 1));
        for_each_band(&mut out, h, w, c + 1, |b, y0, rows| self.forward_band::<T, C>(&inputs, b, y0, rows));
        out
    }

    /// The forward pass over the rows of image `b` from `y0` into `rows` (`[rows, W, C + 1]`).
    // A named function, out of line, not a band closure: a closure's many captures are
    // reloaded through references in the inner loops, and profiles attribute the forward's
    // time to a named function.
    #[inline(never)]
    fn forward_band<T: Real, const C: usize>(&self, inputs: &Inputs<'_, T>, b: usize, y0: usize, rows: &mut [T]) {
        let fr = &self.frags;
        let s = fr.settings;
        let (h, w, k, c) = (s.height, s.width, s.faces_per_pixel, self.channels_for::<C>());
        let nv = fr.faces.num_vertices();
        let faces = fr.faces.indices();
        let inv_sigma = T::of(1.0 / self.sigma_px);
        let dists = inputs.hits.map(|(d, _)| d);
        let colors = &inputs.colors[b * nv * c..(b + 1) * nv * c];
        let setups = &inputs.setups[b];
        let background: Vec<T> = self.background[b * c..(b + 1) * c].iter().map(|&x| T::of(x)).collect();
        for (r, out_row) in rows.chunks_exact_mut(w * (c + 1)).enumerate() {
            let row = y0 + r;
            let py = T::of(row as f64 + 0.5);
            let first = (b * h + row) * w * k;
            for (col, (o, ids)) in out_row.chunks_exact_mut(c + 1).zip(fr.row_ids(b, row)).enumerate() {
                // Empty pixels: the background, alpha 0.
                if ids.is_empty() {
                    o[..c].copy_from_slice(&background);
                    continue;
                }
                let base = first + col * k;
                let px = T::of(col as f64 + 0.5);
                // Composite front to back on the fly (the backward pass re-collects the
                // layers it needs).
                let mut trans = T::ONE;
                for (kk, &id) in ids.iter().enumerate() {
                    let Some(f) = setups[id as usize].as_ref() else { continue };
                    // With the rasterizer's signed distance only the barycentrics are left
                    // to compute (no nearest-edge search).
                    let (bc, alpha) = match dists {
                        Some(d) => {
                            let bc = clipped_barycentric(barycentric(f, px, py));
                            (bc, occupancy_signed(d[base + kk], inv_sigma))
                        }
                        None => {
                            let smp = sample(f, px, py);
                            (smp.bc, occupancy(&smp, inv_sigma))
                        }
                    };
                    let wgt = trans * alpha;
                    let a = corners::<T, C>(&faces[id as usize], colors, c);
                    for ch in 0..c {
                        o[ch] += wgt * interpolate(&a, &bc, ch);
                    }
                    trans *= T::ONE - alpha;
                    if trans == T::ZERO {
                        break;
                    }
                }
                for ch in 0..c {
                    o[ch] += trans * background[ch];
                }
                o[c] = T::ONE - trans;
            }
        }
    }

    /// Returns the wanted gradients, `[B, V, 3]` positions (x, y, z = 0) then `[B, V, C]`
    /// colours, flattened per mesh (`[B, V · (3 + C)]` when both are wanted).
    fn backward<T: Cached>(&self, verts: &[T], colors: &[T], grad: &[T], want: Wanted) -> Vec<T> {
        match self.channels {
            1 => self.backward_c::<T, 1>(verts, colors, grad, want),
            3 => self.backward_c::<T, 3>(verts, colors, grad, want),
            4 => self.backward_c::<T, 4>(verts, colors, grad, want),
            _ => self.backward_c::<T, 0>(verts, colors, grad, want),
        }
    }

    fn backward_c<T: Cached, const C: usize>(&self, verts: &[T], colors: &[T], grad: &[T], want: Wanted) -> Vec<T> {
        let fr = &self.frags;
        let s = fr.settings;
        let (nv, c) = (fr.faces.num_vertices(), self.channels_for::<C>());
        let all = fr.all_setups(verts);
        let inputs = Inputs { setups: &all.setups, hits: all.hits(), colors, grad };
        let len = want.len(nv, c);
        accumulate(fr.batch, s.height, len, |b, rows, acc| self.backward_band::<T, C>(&inputs, b, rows, want, acc))
    }

    /// The backward pass over rows `rows` of image `b`, adding into `acc` (the wanted
    /// gradients: `[V, 3]` positions, then `[V, C]` colours).
    // A named function, out of line, for the same reasons as `forward_band`.
    #[inline(never)]
    fn backward_band<T: Real, const C: usize>(
        &self,
        inputs: &Inputs<'_, T>,
        b: usize,
        rows: Range<usize>,
        want: Wanted,
        acc: &mut [T],
    ) {
        let fr = &self.frags;
        let s = fr.settings;
        let (h, w, k, c) = (s.height, s.width, s.faces_per_pixel, self.channels_for::<C>());
        let nv = fr.faces.num_vertices();
        let faces = fr.faces.indices();
        let inv_sigma = T::of(1.0 / self.sigma_px);
        let Inputs { setups, hits, colors, grad } = *inputs;
        let (acc_pos, acc_col) = acc.split_at_mut(want.positions_len(nv));
        let setups = &setups[b];
        let colors = &colors[b * nv * c..(b + 1) * nv * c];
        let mut layers = Vec::with_capacity(k);
        // The colour of the current layer.
        let mut ck = vec![T::ZERO; c];
        let mut behind = vec![T::ZERO; c];
        // The upstream colour gradient weighted by the layer's visibility.
        let mut wg = vec![T::ZERO; c];
        let mut g_bc = [T::ZERO; 3];
        for row in rows {
            for (col, ids) in fr.row_ids(b, row).enumerate() {
                let pix = (b * h + row) * w + col;
                let g = &grad[pix * (c + 1)..(pix + 1) * (c + 1)];
                // No fragments (the background alone) or no upstream gradient: nothing to
                // pass back.
                if ids.is_empty() || g.iter().all(|&x| x == T::ZERO) {
                    continue;
                }
                let (px, py) = (T::of(col as f64 + 0.5), T::of(row as f64 + 0.5));
                let base = pix * k;
                let pix_hits = hits.map(|(d, e)| (&d[base..base + ids.len()], &e[base..base + ids.len()]));
                self.layers(setups, ids, pix_hits.map(|(d, _)| d), px, py, &mut layers);
                // Back-to-front sweep: `behind` = colour seen behind layer l, `rest` = its
                // transmittance.
                for ch in 0..c {
                    behind[ch] = T::of(self.background[b * c + ch]);
                }
                let mut rest = T::ONE;
                for layer in layers.iter().rev() {
                    let id = ids[layer.slot];
                    // Every collected layer has a setup.
                    let Some(f) = setups[id as usize].as_ref() else { continue };
                    let smp = match pix_hits {
                        // The rasterizer's distance and nearest edge: no nearest-edge search.
                        Some((dists, edges)) => sample_on_edge(f, px, py, dists[layer.slot], edges[layer.slot]),
                        None => sample(f, px, py),
                    };
                    let tri = &faces[id as usize];
                    let a = corners::<T, C>(tri, colors, c);
                    for ch in 0..c {
                        ck[ch] = interpolate(&a, &smp.bc, ch);
                    }
                    // Colour: c_k = Σ b̂_i a_i.
                    let wgt = layer.trans * layer.alpha;
                    for ch in 0..c {
                        wg[ch] = wgt * g[ch];
                    }
                    if want.colors {
                        for (&vi, &bj) in tri.iter().zip(&smp.bc) {
                            let dst = row_mut::<T, C>(acc_col, vi, c);
                            for ch in 0..c {
                                dst[ch] += bj * wg[ch];
                            }
                        }
                    }
                    if want.positions {
                        let mut contrast = T::ZERO;
                        for ch in 0..c {
                            contrast += g[ch] * (ck[ch] - behind[ch]);
                        }
                        let g_alpha = layer.trans * (contrast + g[c] * rest);
                        let mut corner = [[T::ZERO; 2]; 3];
                        if !smp.inside {
                            // α = exp(−d²/σ): dα/dd² = −α/σ (0 inside, where α ≡ 1).
                            let scale = -g_alpha * layer.alpha * inv_sigma;
                            add_d2_grad(smp.edge, smp.t, smp.q, px, py, scale, &mut corner);
                        }
                        for (j, a) in a.iter().enumerate() {
                            g_bc[j] = T::ZERO;
                            for ch in 0..c {
                                g_bc[j] += wg[ch] * a[ch];
                            }
                        }
                        add_bary_grad(f, &smp, g_bc, &mut corner);
                        for (cg, &vi) in corner.iter().zip(tri) {
                            let dst = row_mut::<T, 3>(acc_pos, vi, 3);
                            dst[0] += cg[0];
                            dst[1] += cg[1];
                        }
                    }
                    for ch in 0..c {
                        behind[ch] = layer.alpha * ck[ch] + (T::ONE - layer.alpha) * behind[ch];
                    }
                    rest *= T::ONE - layer.alpha;
                }
            }
        }
    }
}

/// Which gradients the backward pass computes.
#[derive(Clone, Copy, Debug)]
struct Wanted {
    positions: bool,
    colors: bool,
}

impl Wanted {
    /// Values per mesh of the position gradients: `V · 3` if wanted, else none (the colour
    /// gradients start there).
    fn positions_len(self, nv: usize) -> usize {
        if self.positions { nv * 3 } else { 0 }
    }

    /// Values per mesh of the wanted gradients (`V · 3` positions, `V · C` colours).
    fn len(self, nv: usize, c: usize) -> usize {
        self.positions_len(nv) + if self.colors { nv * c } else { 0 }
    }
}

/// What a shader's bands read: the face setups of every mesh, the rasterizer's hits (when
/// they apply), the `[B, V, C]` colours and (backward) the `[B, H, W, C + 1]` upstream
/// gradient.
#[derive(Clone, Copy)]
struct Inputs<'a, T: Clone + 'static> {
    setups: &'a [Recycled<Option<FaceSetup<T>>>],
    hits: Option<(&'a [T], &'a [u8])>,
    colors: &'a [T],
    grad: &'a [T],
}

impl CustomOp2 for LayeredOp {
    fn name(&self) -> &'static str {
        "artic3d-layered-rgb"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let st = self.frags.settings;
        let shape = Shape::from((self.frags.batch, st.height, st.width, self.channels + 1));
        let out = match (s1.dtype(), s2.dtype()) {
            (DType::F32, DType::F32) => {
                CpuStorage::F32(self.forward(storage_slice::<f32>(s1, l1)?, storage_slice::<f32>(s2, l2)?))
            }
            (DType::F64, DType::F64) => {
                CpuStorage::F64(self.forward(storage_slice::<f64>(s1, l1)?, storage_slice::<f64>(s2, l2)?))
            }
            (dt, _) => return Err(candle_core::Error::UnsupportedDTypeForOp(dt, "artic3d-layered-rgb")),
        };
        Ok((out, shape))
    }

    fn bwd(
        &self,
        verts: &Tensor,
        colors: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let (b, nv, c) = (self.frags.batch, self.frags.faces.num_vertices(), self.channels);
        // Only what the graph needs: a constant input (no variable upstream) gets no
        // gradient, and its share of the work is skipped (constant colours are the common
        // case: shape fitting renders fixed features).
        let want = Wanted { positions: verts.track_op(), colors: colors.track_op() };
        if !want.positions && !want.colors {
            return Ok((None, None));
        }
        fn run<T: Cached>(
            op: &LayeredOp,
            verts: &Tensor,
            colors: &Tensor,
            grad: &Tensor,
            want: Wanted,
        ) -> candle_core::Result<Vec<T>> {
            with_values::<T, _>(verts, |v| {
                with_values::<T, _>(colors, |c| with_values::<T, _>(grad, |g| op.backward(v, c, g, want)))
            })?
            .and_then(|r| r)
        }
        let len = want.len(nv, c);
        let both = match verts.dtype() {
            DType::F64 => Tensor::from_vec(run::<f64>(self, verts, colors, grad_res, want)?, (b, len), verts.device())?,
            _ => Tensor::from_vec(run::<f32>(self, verts, colors, grad_res, want)?, (b, len), verts.device())?,
        };
        let pos_len = want.positions_len(nv);
        let g_pos = want.positions.then(|| both.narrow(1, 0, pos_len)?.reshape((b, nv, 3))).transpose()?;
        let g_col = want.colors.then(|| both.narrow(1, pos_len, nv * c)?.reshape((b, nv, c))).transpose()?;
        Ok((g_pos, g_col))
    }
}
