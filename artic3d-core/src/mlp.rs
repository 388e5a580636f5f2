//! The part MLP: a multiplicative filter network (spec §5.2), one per part, evaluated for
//! all parts at once.

use candle_core::{D, DType, Device, Tensor, Var};
use rand::Rng;

use crate::error::Result;

/// Number of layers of each part MLP.
pub const MLP_LAYERS: usize = 10;
/// First layer that is instance-specific (layers below are the shared base shape).
pub const FIRST_INSTANCE_LAYER: usize = 5;
const WIDTH: usize = 6;

/// `nb` part MLPs stacked along a leading part axis. Layer `i` has a hidden weight
/// `[nb, 6, 6]`, bias `[nb, 1, 6]` and output weight `[nb, 3, 6]`.
#[derive(Clone, Debug)]
pub struct PartMlps {
    /// Hidden weights per layer.
    pub hidden_w: Vec<Var>,
    /// Hidden biases per layer.
    pub hidden_b: Vec<Var>,
    /// Output weights per layer.
    pub out_w: Vec<Var>,
    parts: usize,
}

fn uniform(rng: &mut impl Rng, n: usize, bound: f64, shape: &[usize], device: &Device) -> Result<Var> {
    let v: Vec<f32> = (0..n).map(|_| rng.random_range(-bound..bound) as f32).collect();
    Ok(Var::from_tensor(&Tensor::from_vec(v, shape, device)?)?)
}

impl PartMlps {
    /// The reference initialisation: hidden weights and biases `U(−1/√6, 1/√6)` (PyTorch's
    /// Linear default), output weights Xavier-uniform with gain 0.001 (the initial
    /// deformation is ≈ 0).
    ///
    /// # Errors
    /// Tensor allocation errors.
    pub fn new(parts: usize, rng: &mut impl Rng, device: &Device) -> Result<Self> {
        let hb = 1.0 / (WIDTH as f64).sqrt();
        let ob = 0.001 * (6.0f64 / 9.0).sqrt();
        let mut hidden_w = Vec::new();
        let mut hidden_b = Vec::new();
        let mut out_w = Vec::new();
        for _ in 0..MLP_LAYERS {
            hidden_w.push(uniform(rng, parts * 36, hb, &[parts, WIDTH, WIDTH], device)?);
            hidden_b.push(uniform(rng, parts * 6, hb, &[parts, 1, WIDTH], device)?);
            out_w.push(uniform(rng, parts * 18, ob, &[parts, 3, WIDTH], device)?);
        }
        Ok(Self { hidden_w, hidden_b, out_w, parts })
    }

    /// An independent copy (new variables holding the same values), e.g. an instance's own
    /// MLPs starting from the shared ones.
    ///
    /// # Errors
    /// Tensor errors.
    pub fn duplicate(&self) -> Result<Self> {
        let copy = |v: &Vec<Var>| -> Result<Vec<Var>> {
            v.iter().map(|x| Ok(Var::from_tensor(&x.as_tensor().copy()?)?)).collect()
        };
        Ok(Self {
            hidden_w: copy(&self.hidden_w)?,
            hidden_b: copy(&self.hidden_b)?,
            out_w: copy(&self.out_w)?,
            parts: self.parts,
        })
    }

    /// Number of parts.
    pub fn parts(&self) -> usize {
        self.parts
    }

    /// The trainable variables of layers `layers` (e.g. `FIRST_INSTANCE_LAYER..MLP_LAYERS`
    /// for the instance residual).
    pub fn vars(&self, layers: std::ops::Range<usize>) -> Vec<Var> {
        layers.flat_map(|i| [self.hidden_w[i].clone(), self.hidden_b[i].clone(), self.out_w[i].clone()]).collect()
    }

    /// `F(x; stop_at)` for `x` `[nb, V, 3]` (or `[1, V, 3]`, broadcast to every part):
    /// `h₀ = γ₁(x)`, `h_{i+1} = γ_{i+2}(x) ⊙ (W_i h_i + b_i)`, `F = Σ_{i ≤ stop_at} U_i h_{i+1}`.
    /// `stop_at ≥ 9` is the full network. `γ_k(x) = (sin ω_k x, cos ω_k x)`, `ω_k = 0.3πk`.
    ///
    /// # Errors
    /// Shape errors.
    pub fn forward(&self, x: &Tensor, stop_at: usize) -> Result<Tensor> {
        let x = if x.dim(0)? == 1 && self.parts > 1 { x.repeat((self.parts, 1, 1))? } else { x.clone() };
        let gamma = |k: usize| -> Result<Tensor> {
            let wx = (&x * (0.3 * std::f64::consts::PI * k as f64))?;
            Ok(Tensor::cat(&[wx.sin()?, wx.cos()?], D::Minus1)?)
        };
        let mut h = gamma(1)?;
        let mut out: Option<Tensor> = None;
        for i in 0..=stop_at.min(MLP_LAYERS - 1) {
            let lin = h
                .matmul(&self.hidden_w[i].as_tensor().transpose(1, 2)?)?
                .broadcast_add(self.hidden_b[i].as_tensor())?;
            h = (gamma(i + 2)? * lin)?;
            let o = h.matmul(&self.out_w[i].as_tensor().transpose(1, 2)?)?;
            out = Some(match out {
                Some(acc) => (acc + o)?,
                None => o,
            });
        }
        Ok(out.unwrap_or(x.zeros_like()?))
    }

    /// All weights as named tensors (for checkpoints): `mlp.{layer}.{hidden_w,hidden_b,out_w}`.
    pub fn named(&self) -> Vec<(String, Tensor)> {
        let mut v = Vec::new();
        for i in 0..MLP_LAYERS {
            v.push((format!("mlp.{i}.hidden_w"), self.hidden_w[i].as_tensor().clone()));
            v.push((format!("mlp.{i}.hidden_b"), self.hidden_b[i].as_tensor().clone()));
            v.push((format!("mlp.{i}.out_w"), self.out_w[i].as_tensor().clone()));
        }
        v
    }

    /// Loads weights written by [`PartMlps::named`].
    ///
    /// # Errors
    /// Missing or wrong-shape entries.
    pub fn load(&self, get: &impl Fn(&str, &[usize]) -> Result<Tensor>) -> Result<()> {
        for i in 0..MLP_LAYERS {
            self.hidden_w[i].set(&get(&format!("mlp.{i}.hidden_w"), self.hidden_w[i].dims())?.to_dtype(DType::F32)?)?;
            self.hidden_b[i].set(&get(&format!("mlp.{i}.hidden_b"), self.hidden_b[i].dims())?.to_dtype(DType::F32)?)?;
            self.out_w[i].set(&get(&format!("mlp.{i}.out_w"), self.out_w[i].dims())?.to_dtype(DType::F32)?)?;
        }
        Ok(())
    }
}
