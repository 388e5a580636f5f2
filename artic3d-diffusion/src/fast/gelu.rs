//! The exact (erf) GELU, `x · Φ(x)`, vectorised: Candle's CPU `gelu_erf` calls a scalar `erff`
//! per element (75 million of them in one 512² DINO pass). Here `erf` is Abramowitz & Stegun
//! 7.1.26 (absolute error ≤ 1.5e-7) over an exponential that vectorises, so GELU's absolute
//! error is at most about 1e-7 · |x|. Tensors carrying a gradient take Candle's op.

use candle_core::{CpuStorage, CustomOp1, Layout, Shape, Tensor};
use rayon::prelude::*;

use super::attention::exp_nonpositive;

/// `GELU(x) = x · ½ (1 + erf(x / √2))`, as `Tensor::gelu_erf`.
///
/// # Errors
/// Tensor errors.
///
/// ```
/// use candle_core::{Device, Tensor};
/// let x = Tensor::new(&[-3f32, -0.5, 0.0, 0.5, 3.0], &Device::Cpu)?;
/// let y = artic3d_diffusion::fast::gelu_erf(&x)?;
/// let want = x.gelu_erf()?;
/// let err = (y - want)?.abs()?.max_all()?.to_scalar::<f32>()?;
/// assert!(err < 1e-6);
/// # Ok::<(), candle_core::Error>(())
/// ```
pub fn gelu_erf(x: &Tensor) -> candle_core::Result<Tensor> {
    if super::untracked_f32_on_cpu(&[x]) { x.contiguous()?.apply_op1_no_bwd(&GeluErf) } else { x.gelu_erf() }
}

struct GeluErf;

impl CustomOp1 for GeluErf {
    fn name(&self) -> &'static str {
        "artic3d-gelu-erf"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let src = super::contiguous_f32(s, l, "fast gelu", "the input")?;
        let mut out = vec![0f32; src.len()];
        let arch = pulp::Arch::new();
        out.par_chunks_mut(16_384).zip(src.par_chunks(16_384)).for_each(|(d, s)| arch.dispatch(Block { d, s }));
        Ok((CpuStorage::F32(out), l.shape().clone()))
    }
}

struct Block<'a> {
    d: &'a mut [f32],
    s: &'a [f32],
}

impl pulp::WithSimd for Block<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        for (o, &x) in self.d.iter_mut().zip(self.s) {
            *o = gelu(x);
        }
    }
}

/// GELU of one value (branch-free, so the loop above vectorises).
#[inline(always)]
fn gelu(x: f32) -> f32 {
    const P: f32 = 0.327_591_1;
    const A: [f32; 5] = [0.254_829_6, -0.284_496_74, 1.421_413_7, -1.453_152_1, 1.061_405_4];
    let z = x.abs() * std::f32::consts::FRAC_1_SQRT_2;
    let t = 1.0 / (1.0 + P * z);
    let poly = t * (A[0] + t * (A[1] + t * (A[2] + t * (A[3] + t * A[4]))));
    // erfc(z) for z ≥ 0; Φ(x) = 1 − ½ erfc(x/√2) for x ≥ 0 and ½ erfc(|x|/√2) below.
    let erfc = poly * exp_nonpositive(-z * z);
    let phi = if x >= 0.0 { 1.0 - 0.5 * erfc } else { 0.5 * erfc };
    x * phi
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::DType;

    /// Against the f64 erf of Candle's reference op on f64 inputs, from −10 to 10.
    #[test]
    fn gelu_matches_the_exact_one() {
        let xs: Vec<f32> = (-20_000..=20_000).map(|i| i as f32 * 5e-4).collect();
        let x = Tensor::new(xs.as_slice(), &candle_core::Device::Cpu).unwrap();
        let fast = gelu_erf(&x).unwrap().to_dtype(DType::F64).unwrap();
        let truth = x.to_dtype(DType::F64).unwrap().gelu_erf().unwrap();
        let err = (fast - truth).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f64>().unwrap();
        assert!(err < 2e-6, "max abs error {err:e}");
    }
}
