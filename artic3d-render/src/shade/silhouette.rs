//! Soft silhouette: pytorch3d's sigmoid blend, `α = 1 − Π_k (1 − sigmoid(−dist_k / σ))`.

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp1, DType, Layout, Shape, Tensor};

use super::driver::{accumulate, for_each_band, storage_slice, with_values, zeroed};
use crate::error::{RenderError, Result};
use crate::raster::geometry::{add_d2_grad, decode_edge, edge_hit, inside_and_d2, segment};
use crate::raster::input::{check_vertex_shape, float_dtype};
use crate::raster::{Cached, Fragments};
use crate::real::Real;

/// Differentiable soft silhouette of rasterized meshes: `[B, H, W]`, in [0, 1].
///
/// For the K fragments of a pixel with signed squared distances `dist_k` (NDC², negative
/// inside), `p_k = sigmoid(−dist_k / σ)` and the pixel's value is `1 − Π_k (1 − p_k)`
/// (pytorch3d's `SoftSilhouetteShader`). Gradients flow to `screen_verts` (x and y; depth only
/// orders the fragments). `screen_verts` must be the tensor that `frags` was rasterized from
/// (or a perturbation of it: the fragments are held fixed).
///
/// # Errors
/// `sigma` not positive and finite, or `screen_verts` of the wrong shape or dtype.
pub fn soft_silhouette(screen_verts: &Tensor, frags: &Fragments, sigma: f64) -> Result<Tensor> {
    check_sigma(sigma)?;
    check_vertex_shape(screen_verts, &frags.faces, "screen vertices")?;
    float_dtype(screen_verts, "screen vertices")?;
    if screen_verts.dim(0)? != frags.batch {
        return Err(RenderError::Shape {
            what: "screen vertices",
            expected: format!("a batch of {} (as rasterized)", frags.batch),
            got: screen_verts.dims().to_vec(),
        });
    }
    let op = SilhouetteOp { frags: frags.clone(), sigma_px: sigma * frags.settings.ndc2_to_px2() };
    // The kernels run on the CPU; `to_device` is differentiable, so other devices work too.
    let device = screen_verts.device().clone();
    let out = screen_verts.to_device(&candle_core::Device::Cpu)?.contiguous()?.apply_op1(op)?;
    Ok(out.to_device(&device)?)
}

pub(crate) fn check_sigma(sigma: f64) -> Result<()> {
    if sigma.is_finite() && sigma > 0.0 {
        Ok(())
    } else {
        Err(RenderError::InvalidSetting(format!("sigma must be positive and finite, got {sigma}")))
    }
}

struct SilhouetteOp {
    frags: Fragments,
    sigma_px: f64,
}

/// `1 − sigmoid(−x) = sigmoid(x)` computed without cancellation.
#[inline]
fn one_minus_p<T: Real>(x: T) -> T {
    T::ONE / (T::ONE + (-x).exp())
}

impl SilhouetteOp {
    fn forward<T: Cached>(&self, verts: &[T]) -> Vec<T> {
        let fr = &self.frags;
        let s = fr.settings;
        let (h, w, k) = (s.height, s.width, s.faces_per_pixel);
        let inv_sigma = T::of(1.0 / self.sigma_px);
        let all = fr.all_setups(verts);
        let setups = &all.setups;
        let dists = all.dists();
        let mut out = zeroed(fr.batch * h * w);
        for_each_band(&mut out, h, w, 1, |b, y0, rows| {
            let setups = &setups[b];
            for (r, out_row) in rows.chunks_exact_mut(w).enumerate() {
                let row = y0 + r;
                let py = T::of(row as f64 + 0.5);
                let first = (b * h + row) * w * k;
                for (col, (o, ids)) in out_row.iter_mut().zip(fr.row_ids(b, row)).enumerate() {
                    // Empty pixels (most of the image) stay 0.
                    if ids.is_empty() {
                        continue;
                    }
                    let mut prod = T::ONE;
                    match dists {
                        // The rasterizer's signed distances when it saw these vertices.
                        Some(d) => {
                            let base = first + col * k;
                            for &dist in &d[base..base + ids.len()] {
                                // Once the product is exactly 0 the remaining factors cannot
                                // change it.
                                if prod == T::ZERO {
                                    break;
                                }
                                prod *= one_minus_p(dist * inv_sigma);
                            }
                        }
                        None => {
                            let px = T::of(col as f64 + 0.5);
                            for &id in ids {
                                if prod == T::ZERO {
                                    break;
                                }
                                let Some(f) = setups[id as usize].as_ref() else { continue };
                                let (inside, d2) = inside_and_d2(f, px, py);
                                prod *= one_minus_p(if inside { -d2 } else { d2 } * inv_sigma);
                            }
                        }
                    }
                    *o = T::ONE - prod;
                }
            }
        });
        out
    }

    fn backward<T: Cached>(&self, verts: &[T], grad: &[T]) -> Vec<T> {
        let fr = &self.frags;
        let s = fr.settings;
        let (h, w, k) = (s.height, s.width, s.faces_per_pixel);
        let nv = fr.faces.num_vertices();
        let inv_sigma = T::of(1.0 / self.sigma_px);
        let faces = fr.faces.indices();
        let all = fr.all_setups(verts);
        let setups = &all.setups;
        let hits = all.hits();
        accumulate(fr.batch, h, nv * 3, |b, rows, acc| {
            let setups = &setups[b];
            let mut layer = Vec::with_capacity(k);
            for row in rows {
                let py = T::of(row as f64 + 0.5);
                let first = (b * h + row) * w;
                for (col, (&g, ids)) in grad[first..first + w].iter().zip(fr.row_ids(b, row)).enumerate() {
                    if ids.is_empty() || g == T::ZERO {
                        continue;
                    }
                    let px = T::of(col as f64 + 0.5);
                    let base = (first + col) * k;
                    layer.clear();
                    let mut prod = T::ONE;
                    for (kk, &id) in ids.iter().enumerate() {
                        let Some(f) = setups[id as usize].as_ref() else { continue };
                        // The rasterizer's distance and nearest edge when it saw these
                        // vertices (one segment left to evaluate), else the full search.
                        let (inside, edge, dist, t, q) = match hits {
                            Some((dists, edges)) => {
                                let (edge, inside) = decode_edge(edges[base + kk]);
                                let (_, t, q) = segment(f, edge, px, py);
                                (inside, edge, dists[base + kk], t, q)
                            }
                            None => {
                                let (inside, edge, (d2, t, q)) = edge_hit(f, px, py);
                                (inside, edge, if inside { -d2 } else { d2 }, t, q)
                            }
                        };
                        let keep = one_minus_p(dist * inv_sigma);
                        prod *= keep;
                        // Every fragment's gradient is proportional to the full product: once
                        // it is exactly 0 (a pixel deep inside the silhouette) the pixel
                        // contributes exactly nothing.
                        if prod == T::ZERO {
                            break;
                        }
                        layer.push((id, inside, edge, t, q, T::ONE - keep));
                    }
                    if prod == T::ZERO {
                        continue;
                    }
                    // dα/d dist = −p (1 − α) / σ; d dist / d d² = ∓1.
                    let common = -g * prod * inv_sigma;
                    for &(id, inside, edge, t, q, p) in &layer {
                        let scale = if inside { -common * p } else { common * p };
                        let mut corner = [[T::ZERO; 2]; 3];
                        add_d2_grad(edge, t, q, px, py, scale, &mut corner);
                        for (c, &vi) in corner.iter().zip(&faces[id as usize]) {
                            let a = &mut acc[vi as usize * 3..vi as usize * 3 + 2];
                            a[0] += c[0];
                            a[1] += c[1];
                        }
                    }
                }
            }
        })
    }
}

impl CustomOp1 for SilhouetteOp {
    fn name(&self) -> &'static str {
        "artic3d-soft-silhouette"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let s = self.frags.settings;
        let shape = Shape::from((self.frags.batch, s.height, s.width));
        let out = match storage.dtype() {
            DType::F32 => CpuStorage::F32(self.forward(storage_slice::<f32>(storage, layout)?)),
            DType::F64 => CpuStorage::F64(self.forward(storage_slice::<f64>(storage, layout)?)),
            dt => return Err(candle_core::Error::UnsupportedDTypeForOp(dt, "artic3d-soft-silhouette")),
        };
        Ok((out, shape))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad_res: &Tensor) -> candle_core::Result<Option<Tensor>> {
        let grad = match arg.dtype() {
            DType::F64 => {
                let g = with_values::<f64, _>(arg, |v| with_values::<f64, _>(grad_res, |g| self.backward(v, g)))??;
                Tensor::from_vec(g, arg.shape(), arg.device())?
            }
            _ => {
                let g = with_values::<f32, _>(arg, |v| with_values::<f32, _>(grad_res, |g| self.backward(v, g)))??;
                Tensor::from_vec(g, arg.shape(), arg.device())?
            }
        };
        Ok(Some(grad))
    }
}
