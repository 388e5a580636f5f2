//! T-DASS (method spec §12 steps 4–6): the latents of an animation's frames, optimised with
//! Adam towards their own DASS targets (recomputed every iteration) and towards agreement
//! with their neighbours warped by fixed flows, then decoded.

use std::time::Instant;

use candle_core::{DType, Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use serde::{Deserialize, Serialize};

use crate::error::{DiffusionError, Result};
use crate::prior::dass::{Dass, ScoreSteps, check_images, update_latents};
use crate::prior::noise::NoiseSource;
use crate::prior::schedule::NoiseSchedule;
use crate::prior::score::ScoreModel;
use crate::prior::warp::{Gather, LatentFlow, channels_first, check_flows};

/// T-DASS settings; the defaults are the reference's (spec §12).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TdassConfig {
    /// Adam iterations (50).
    pub iterations: usize,
    /// Adam's learning rate (1e-2; β = 0.9, 0.999, ε = 1e-8, no weight decay).
    pub learning_rate: f64,
    /// Weight of the temporal term (0.05).
    pub temporal_weight: f64,
    /// The temporal term is on for the first this many iterations (46 of 50).
    pub temporal_iterations: usize,
    /// The score steps of each iteration's targets (t = 250, n = 3).
    pub steps: ScoreSteps,
    /// Classifier-free guidance of the denoiser (12; the caller builds the guided model).
    pub guidance: f64,
    /// Frames per call of the codec and the denoiser (memory, not results: every frame's
    /// noise is drawn in frame order either way).
    pub batch: usize,
}

impl Default for TdassConfig {
    fn default() -> Self {
        Self {
            iterations: 50,
            learning_rate: 1e-2,
            temporal_weight: 0.05,
            temporal_iterations: 46,
            steps: ScoreSteps::default(),
            guidance: 12.0,
            batch: 4,
        }
    }
}

/// The correspondences between consecutive frames of a `K`-frame sequence, at latent
/// resolution.
#[derive(Clone, Debug, PartialEq)]
pub struct TemporalFlows {
    /// `K − 1` flows: `forward[i]` tells where each cell of frame `i + 1` is in frame `i`.
    pub forward: Vec<LatentFlow>,
    /// `K − 1` flows: `backward[i]` tells where each cell of frame `i` is in frame `i + 1`.
    pub backward: Vec<LatentFlow>,
}

impl TemporalFlows {
    /// The number of frames they connect (`forward.len() + 1`).
    pub fn frames(&self) -> usize {
        self.forward.len() + 1
    }
}

/// The temporal term over fixed flows, its gathers built once.
pub struct TemporalTerm {
    frames: usize,
    cells: usize,
    forward: Gather,
    backward: Gather,
    valid_forward: Tensor,
    valid_backward: Tensor,
}

impl TemporalTerm {
    /// The term of `flows` for latents of `dtype` on `device`.
    ///
    /// # Errors
    /// [`DiffusionError::Input`] when the two directions differ in length or size.
    pub fn new(flows: &TemporalFlows, dtype: DType, device: &candle_core::Device) -> Result<Self> {
        let k = flows.frames();
        let (h, w) = flows.forward.first().map_or((1, 1), |f| (f.height, f.width));
        check_flows(flows.forward.iter(), k - 1, h, w)?;
        check_flows(flows.backward.iter(), k - 1, h, w)?;
        let fwd: Vec<&LatentFlow> = flows.forward.iter().collect();
        let bwd: Vec<&LatentFlow> = flows.backward.iter().collect();
        let valid = |fs: &[&LatentFlow]| -> Result<Tensor> {
            let v: Vec<f32> = fs.iter().flat_map(|f| f.valid.iter().copied()).collect();
            let n = v.len();
            Ok(Tensor::from_vec(v, (1, n), device)?.to_dtype(dtype)?)
        };
        Ok(Self {
            frames: k,
            cells: h * w,
            forward: Gather::new(&fwd, &(0..k - 1).collect::<Vec<_>>(), dtype, device)?,
            backward: Gather::new(&bwd, &(1..k).collect::<Vec<_>>(), dtype, device)?,
            valid_forward: valid(&fwd)?,
            valid_backward: valid(&bwd)?,
        })
    }

    /// `L_temp` of latents `z` `[K, C, h, w]`: the sum of
    /// `mean_{v ≥ 1}[(z_v − warp_f(z_{v−1}))²·valid]` and
    /// `mean_{v < K−1}[(z_v − warp_b(z_{v+1}))²·valid]`, each mean over `(K − 1)·C·h·w`
    /// values whatever the weights (as the reference). Gradients reach both the frame and its
    /// warped neighbour. Zero for a single frame.
    ///
    /// # Errors
    /// [`DiffusionError::Input`] for latents that do not fit the flows.
    pub fn loss(&self, z: &Tensor) -> Result<Tensor> {
        let (k, c, h, w) = z.dims4()?;
        if k == 1 && self.frames == 1 {
            return Ok(Tensor::zeros((), z.dtype(), z.device())?);
        }
        if k != self.frames || h * w != self.cells {
            return Err(DiffusionError::Input(format!(
                "latents {:?} for flows of {} frames of {} cells",
                z.dims(),
                self.frames,
                self.cells
            )));
        }
        let flat = channels_first(z)?;
        let n = (k - 1) * self.cells;
        let denom = (n * c) as f64;
        let later = flat.narrow(1, self.cells, n)?;
        let earlier = flat.narrow(1, 0, n)?;
        let fwd = (later - self.forward.apply(&flat)?)?.sqr()?.broadcast_mul(&self.valid_forward)?.sum_all()?;
        let bwd = (earlier - self.backward.apply(&flat)?)?.sqr()?.broadcast_mul(&self.valid_backward)?.sum_all()?;
        Ok(((fwd + bwd)? / denom)?)
    }
}

/// `L_temp` of latents `z` `[K, C, h, w]` under `flows` ([`TemporalTerm::loss`]).
///
/// # Errors
/// As [`TemporalTerm::new`] and [`TemporalTerm::loss`].
pub fn temporal_loss(z: &Tensor, flows: &TemporalFlows) -> Result<Tensor> {
    TemporalTerm::new(flows, z.dtype(), z.device())?.loss(z)
}

/// One iteration's losses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TdassIteration {
    /// `L_recon = mean (z − z′)²`.
    pub recon: f64,
    /// `L_temp` (0 once the temporal term is off).
    pub temporal: f64,
}

/// What a T-DASS run did.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TdassReport {
    /// Frames fine-tuned.
    pub frames: usize,
    /// The losses of every iteration, in order.
    pub iterations: Vec<TdassIteration>,
    /// `L_temp` of the frames' own latents, before any step.
    pub temporal_before: f64,
    /// `L_temp` of the fine-tuned latents.
    pub temporal_after: f64,
    /// Seconds spent (encoding, iterations and decoding where they ran).
    pub seconds: f64,
}

/// Applies `f` to `z` `[K, …]` in chunks of `batch` frames along the first axis and
/// concatenates the results.
fn chunked(z: &Tensor, batch: usize, mut f: impl FnMut(&Tensor) -> Result<Tensor>) -> Result<Tensor> {
    let k = z.dim(0)?;
    let batch = batch.max(1);
    let mut parts = Vec::with_capacity(k.div_ceil(batch));
    let mut start = 0;
    while start < k {
        let n = batch.min(k - start);
        parts.push(f(&z.narrow(0, start, n)?)?);
        start += n;
    }
    Ok(Tensor::cat(&parts, 0)?)
}

fn scalar(t: &Tensor) -> Result<f64> {
    Ok(t.to_dtype(DType::F64)?.to_scalar::<f64>()?)
}

/// T-DASS on latents (spec §12 step 5): `z` `[K, C, h, w]` is the only variable; each
/// iteration computes the targets `z′ = update_latents(z)` per frame (no gradient), then
/// steps Adam on `L_recon + temporal_weight·L_temp` (`L_temp` only in the first
/// `temporal_iterations`). `progress` sees each iteration's index and losses. Returns the
/// fine-tuned latents and the report (its `seconds` is the iterations').
///
/// # Errors
/// [`DiffusionError::Input`] when the flows do not fit `z` or a loss turns non-finite
/// (the latents are not returned then); tensor and model errors.
pub fn tdass_latents(
    score: &dyn ScoreModel,
    schedule: &NoiseSchedule,
    z: &Tensor,
    flows: &TemporalFlows,
    cfg: &TdassConfig,
    noise: &mut NoiseSource,
    mut progress: impl FnMut(usize, &TdassIteration),
) -> Result<(Tensor, TdassReport)> {
    let start = Instant::now();
    let term = TemporalTerm::new(flows, z.dtype(), z.device())?;
    let var = Var::from_tensor(&z.detach())?;
    let params = ParamsAdamW { lr: cfg.learning_rate, beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: 0.0 };
    let mut adam = AdamW::new(vec![var.clone()], params)?;
    let mut report =
        TdassReport { frames: z.dim(0)?, temporal_before: scalar(&term.loss(&z.detach())?)?, ..Default::default() };
    for j in 0..cfg.iterations {
        let current = var.as_tensor();
        let target =
            chunked(&current.detach(), cfg.batch, |part| update_latents(score, schedule, part, &cfg.steps, noise))?;
        let recon = (current - target)?.sqr()?.mean_all()?;
        let mut it = TdassIteration { recon: scalar(&recon)?, temporal: 0.0 };
        let loss = if j < cfg.temporal_iterations && cfg.temporal_weight != 0.0 {
            let temporal = term.loss(current)?;
            it.temporal = scalar(&temporal)?;
            (recon + (temporal * cfg.temporal_weight)?)?
        } else {
            recon
        };
        if !(it.recon.is_finite() && it.temporal.is_finite()) {
            return Err(DiffusionError::Input(format!(
                "T-DASS iteration {j}: the loss is not finite (recon {}, temporal {})",
                it.recon, it.temporal
            )));
        }
        adam.backward_step(&loss)?;
        progress(j, &it);
        report.iterations.push(it);
    }
    let out = var.as_tensor().detach();
    report.temporal_after = scalar(&term.loss(&out)?)?;
    report.seconds = start.elapsed().as_secs_f64();
    Ok((out, report))
}

/// What [`tdass_frames`] returns.
#[derive(Clone, Debug)]
pub struct TdassFrames {
    /// `[K, 3, H, W]` the fine-tuned frames, decoded and clamped to [0, 1].
    pub frames: Tensor,
    /// `[K, C, h, w]` their latents.
    pub latents: Tensor,
    /// What it did (`seconds` covers encoding, iterations and decoding).
    pub report: TdassReport,
}

/// T-DASS on rendered frames (spec §12 steps 4–6) with `dass`'s codec, denoiser and
/// schedule: `frames` `[K, 3, H, W]` in [0, 1] are encoded (posterior samples), fine-tuned by [`tdass_latents`] under `flows` (at the
/// codec's latent resolution), and decoded.
///
/// # Errors
/// [`DiffusionError::Input`] for frames the codec does not divide or flows of another size;
/// as [`tdass_latents`].
pub fn tdass_frames(
    dass: &Dass<'_>,
    frames: &Tensor,
    flows: &TemporalFlows,
    cfg: &TdassConfig,
    noise: &mut NoiseSource,
    progress: impl FnMut(usize, &TdassIteration),
) -> Result<TdassFrames> {
    let start = Instant::now();
    let codec = dass.codec;
    check_images(frames, codec.downscale())?;
    let (k, _, h, w) = frames.dims4()?;
    let ds = codec.downscale();
    if flows.frames() != k {
        return Err(DiffusionError::Input(format!("flows for {} frames, {k} frames given", flows.frames())));
    }
    check_flows(flows.forward.iter(), k - 1, h / ds, w / ds)?;
    check_flows(flows.backward.iter(), k - 1, h / ds, w / ds)?;
    let z0 = chunked(&frames.detach(), cfg.batch, |part| Ok(codec.encode(part, noise)?.detach()))?;
    let (latents, mut report) = tdass_latents(dass.score, dass.schedule, &z0, flows, cfg, noise, progress)?;
    let frames = chunked(&latents, cfg.batch, |part| Ok(codec.decode(part)?.clamp(0.0, 1.0)?))?;
    report.seconds = start.elapsed().as_secs_f64();
    Ok(TdassFrames { frames, latents, report })
}
