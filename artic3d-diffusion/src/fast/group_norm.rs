//! GroupNorm, optionally followed by SiLU, in two passes over the activation (statistics in
//! f64, then normalise-scale-shift-activate) instead of Candle's eight or more. Tensors that
//! carry a gradient take the reference path (Candle's `GroupNorm` and `silu`), so backward
//! passes are Candle's own.

use candle_core::{CpuStorage, CustomOp1, Layout, Module, Shape, Tensor};
use candle_nn::VarBuilder;
use rayon::prelude::*;

/// A GroupNorm layer with an optional fused SiLU; same weights, names and results as
/// [`candle_nn::GroupNorm`] (then [`candle_nn::ops::silu`]).
///
/// ```
/// use artic3d_diffusion::fast::GroupNorm;
/// use candle_core::{Device, Tensor};
/// let dev = Device::Cpu;
/// let norm = GroupNorm::new(Tensor::ones(8, candle_core::DType::F32, &dev)?, Tensor::zeros(8, candle_core::DType::F32, &dev)?, 2, 1e-6)?;
/// let x = Tensor::randn(0f32, 1.0, (1, 8, 4, 4), &dev)?;
/// let y = norm.forward_silu(&x)?;
/// assert_eq!(y.dims(), x.dims());
/// # Ok::<(), candle_core::Error>(())
/// ```
#[derive(Clone, Debug)]
pub struct GroupNorm {
    reference: candle_nn::GroupNorm,
    weight: Tensor,
    bias: Tensor,
    groups: usize,
    eps: f64,
}

impl GroupNorm {
    /// A GroupNorm of `weight.len()` channels in `groups` groups.
    ///
    /// # Errors
    /// Channels not divisible by the groups.
    pub fn new(weight: Tensor, bias: Tensor, groups: usize, eps: f64) -> candle_core::Result<Self> {
        let channels = weight.elem_count();
        let reference = candle_nn::GroupNorm::new(weight.clone(), bias.clone(), channels, groups, eps)?;
        Ok(Self { reference, weight, bias, groups, eps })
    }

    /// Loads `weight` and `bias` under `vb` (the layout of [`candle_nn::group_norm()`]).
    ///
    /// # Errors
    /// Missing or wrong-shape tensors, or channels not divisible by the groups.
    pub fn load(groups: usize, channels: usize, eps: f64, vb: VarBuilder<'_>) -> candle_core::Result<Self> {
        let reference = candle_nn::group_norm(groups, channels, eps, vb.clone())?;
        let weight = vb.get(channels, "weight")?;
        let bias = vb.get(channels, "bias")?;
        Ok(Self { reference, weight, bias, groups, eps })
    }

    /// `GroupNorm(x)`.
    ///
    /// # Errors
    /// Shape errors.
    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        self.run(x, false)
    }

    /// `SiLU(GroupNorm(x))`.
    ///
    /// # Errors
    /// Shape errors.
    pub fn forward_silu(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        self.run(x, true)
    }

    /// The reference path: Candle's `GroupNorm`, then `silu` when asked.
    ///
    /// # Errors
    /// Shape errors.
    pub fn forward_reference(&self, x: &Tensor, silu: bool) -> candle_core::Result<Tensor> {
        let y = self.reference.forward(x)?;
        if silu { candle_nn::ops::silu(&y) } else { Ok(y) }
    }

    fn run(&self, x: &Tensor, silu: bool) -> candle_core::Result<Tensor> {
        let fast = super::untracked_f32_on_cpu(&[x, &self.weight, &self.bias]) && x.rank() >= 3;
        if !fast {
            return self.forward_reference(x, silu);
        }
        let channels = x.dim(1)?;
        if channels != self.weight.elem_count() || channels % self.groups != 0 {
            return self.forward_reference(x, silu);
        }
        let weight = self.weight.to_vec1::<f32>()?;
        let bias = self.bias.to_vec1::<f32>()?;
        x.contiguous()?.apply_op1_no_bwd(&GroupNormOp { weight, bias, groups: self.groups, eps: self.eps, silu })
    }
}

struct GroupNormOp {
    weight: Vec<f32>,
    bias: Vec<f32>,
    groups: usize,
    eps: f64,
    silu: bool,
}

impl CustomOp1 for GroupNormOp {
    fn name(&self) -> &'static str {
        "artic3d-group-norm"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = super::contiguous_f32(s, l, "fast group norm", "the input")?;
        let dims = l.shape().dims();
        let channels = dims[1];
        let spatial: usize = dims[2..].iter().product();
        let per_group = channels / self.groups;
        let group_len = per_group * spatial;
        let mut out = vec![0f32; x.len()];
        out.par_chunks_mut(group_len).zip(x.par_chunks(group_len)).enumerate().for_each(|(g, (dst, src))| {
            // Two passes (mean, then the squared deviations), each summed in f32 blocks of
            // 256 added up in f64: the one-pass E[x²] − E[x]² loses digits when |mean| ≫ std.
            let n = group_len as f64;
            let block_sum = |f: &dyn Fn(f32) -> f32| -> f64 {
                src.chunks(256).map(|c| c.iter().map(|&v| f(v)).sum::<f32>() as f64).sum()
            };
            let mean = block_sum(&|v| v) / n;
            let m32 = mean as f32;
            let var = block_sum(&|v| (v - m32) * (v - m32)) / n;
            let inv = 1.0 / (var + self.eps).sqrt();
            let first = (g % self.groups) * per_group;
            // (x − mean) first: no cancellation between a large scaled value and its shift.
            let mean = mean as f32;
            for c in 0..per_group {
                let scale = (inv * self.weight[first + c] as f64) as f32;
                let shift = self.bias[first + c];
                let (d, s) = (&mut dst[c * spatial..(c + 1) * spatial], &src[c * spatial..(c + 1) * spatial]);
                if self.silu {
                    for (o, &v) in d.iter_mut().zip(s) {
                        let y = (v - mean) * scale + shift;
                        *o = y / (1.0 + (-y).exp());
                    }
                } else {
                    for (o, &v) in d.iter_mut().zip(s) {
                        *o = (v - mean) * scale + shift;
                    }
                }
            }
        });
        Ok((CpuStorage::F32(out), l.shape().clone()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};

    #[test]
    fn fused_group_norm_equals_candles() {
        let dev = Device::Cpu;
        for (b, c, h, w, g) in [(2, 8, 5, 7, 4), (1, 64, 16, 16, 32), (3, 6, 9, 1, 3)] {
            // An offset and scale far from 0 / 1, where one-pass variance loses digits in f32.
            let x = ((Tensor::randn(0f32, 3.0, (b, c, h, w), &dev).unwrap() + 20.0).unwrap()).contiguous().unwrap();
            let weight = Tensor::randn(1f32, 0.5, c, &dev).unwrap();
            let bias = Tensor::randn(0f32, 0.5, c, &dev).unwrap();
            let norm = GroupNorm::new(weight, bias, g, 1e-6).unwrap();
            // The truth in f64 (Candle's own GroupNorm on f64 copies).
            let f64_norm = GroupNorm::new(
                norm.weight.to_dtype(DType::F64).unwrap(),
                norm.bias.to_dtype(DType::F64).unwrap(),
                g,
                1e-6,
            )
            .unwrap();
            for silu in [false, true] {
                let truth = f64_norm.forward_reference(&x.to_dtype(DType::F64).unwrap(), silu).unwrap();
                let err = |y: Tensor| {
                    let d = (y.to_dtype(DType::F64).unwrap() - &truth).unwrap().abs().unwrap();
                    d.max_all().unwrap().to_scalar::<f64>().unwrap()
                        / truth.abs().unwrap().max_all().unwrap().to_scalar::<f64>().unwrap()
                };
                let fast = err(norm.run(&x, silu).unwrap());
                let reference = err(norm.forward_reference(&x, silu).unwrap());
                assert!(fast < 1e-5, "({b}, {c}, {h}, {w}) / {g}, silu {silu}: fast {fast:e}");
                // No worse than Candle's own f32 path (up to the last bit or two of f32).
                assert!(fast <= 2.0 * reference.max(1e-6), "fast {fast:e} against Candle's f32 {reference:e}");
            }
        }
    }
}
