//! Multi-head self-attention over query chunks, so that no full `T × T` score matrix is ever
//! held: for each chunk of `C` queries, one batched matmul over all heads gives the
//! `[B, H, C, T]` scores, an in-place row softmax turns them into probabilities, and a second
//! batched matmul gives the chunk's output. Peak attention memory is `B·H·C·T` floats instead
//! of `B·H·T²`: by default C is chosen so that block is at most 24 MiB (C = 63 at 16,385 tokens
//! and 6 heads, where the full matrices would take 6.4 GB). DINO always attends this way; the
//! UNet's and the VAE's attention do when no gradient flows through them (the in-place softmax
//! has no backward).

use candle_core::{CpuStorage, Layout, Tensor};
use rayon::prelude::*;

/// Default budget for one chunk's score block, in bytes: 24 MiB stays under glibc's largest
/// mmap threshold (32 MiB), so the block is reused from the heap instead of being mapped and
/// page-faulted in afresh for every chunk (see `docs/notes/dino.md`).
pub const DEFAULT_ATTENTION_BUDGET: usize = 24 << 20;

/// Queries per chunk for a `[batch, heads, tokens, tokens]` attention: `chunk` when given, else
/// as many as fit [`DEFAULT_ATTENTION_BUDGET`] (between 16 and 1024; 255 at 4,097 tokens and
/// 6 heads, 63 at 16,385 tokens).
pub fn attention_chunk(batch: usize, heads: usize, tokens: usize, chunk: Option<usize>) -> usize {
    match chunk {
        Some(c) => c.max(1),
        None => (DEFAULT_ATTENTION_BUDGET / (4 * batch * heads * tokens).max(1)).clamp(16, 1024),
    }
}

/// Whether the chunked attention (and its in-place softmax, which has no backward) may run on
/// these operands ([`super::untracked_f32_on_cpu`]).
pub(crate) fn applies(operands: &[&Tensor]) -> bool {
    super::untracked_f32_on_cpu(operands)
}

/// What one attention call returns.
pub(crate) struct AttentionOutput {
    /// `[B, T, D]` the heads' outputs concatenated (before the output projection).
    pub out: Tensor,
    /// `[B, H, T]` row 0 (the CLS query) of the softmax probabilities, when asked for.
    pub cls_attention: Option<Tensor>,
}

/// Attention from the `[B, H, T, hd]` queries (already scaled by `1/sqrt(hd)`), keys and values.
pub(crate) fn chunked_attention(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    chunk: usize,
    want_cls: bool,
) -> candle_core::Result<AttentionOutput> {
    let (b, h, t, hd) = q.dims4()?;
    let kt = k.t()?;
    let chunk = chunk.max(1);
    let mut outs = Vec::with_capacity(t.div_ceil(chunk));
    let mut cls_attention = None;
    let mut start = 0;
    while start < t {
        let len = chunk.min(t - start);
        let qc = q.narrow(2, start, len)?;
        let scores = qc.matmul(&kt)?;
        let probs = softmax_rows(scores)?;
        if start == 0 && want_cls {
            cls_attention = Some(probs.narrow(2, 0, 1)?.squeeze(2)?.contiguous()?);
        }
        outs.push(probs.matmul(v)?);
        start += len;
    }
    let out = Tensor::cat(&outs, 2)?;
    let out = out.transpose(1, 2)?.reshape((b, t, h * hd))?;
    Ok(AttentionOutput { out, cls_attention })
}

/// Softmax over the last dimension, in place on CPU f32 (a vectorisable exponential, rows in
/// parallel); other devices and types use Candle's kernel.
fn softmax_rows(scores: Tensor) -> candle_core::Result<Tensor> {
    if scores.device().is_cpu() && scores.dtype() == candle_core::DType::F32 && scores.is_contiguous() {
        scores.inplace_op1(&SoftmaxRows)?;
        Ok(scores)
    } else {
        Ok(candle_nn::ops::softmax_last_dim(&scores)?)
    }
}

struct SoftmaxRows;

impl candle_core::InplaceOp1 for SoftmaxRows {
    fn name(&self) -> &'static str {
        "dino-softmax-rows"
    }

    fn cpu_fwd(&self, storage: &mut CpuStorage, layout: &Layout) -> candle_core::Result<()> {
        let CpuStorage::F32(data) = storage else { candle_core::bail!("dino softmax: f32 only") };
        let Some((start, end)) = layout.contiguous_offsets() else {
            candle_core::bail!("dino softmax: contiguous scores only")
        };
        let dim = layout.dims().last().copied().unwrap_or(1).max(1);
        // Several rows per task; each task runs with the best instruction set the CPU has
        // (pulp's safe runtime dispatch, e.g. AVX2 + FMA), so the loops below vectorise wider
        // than the SSE2 baseline the crate is compiled for.
        let rows = (16_384 / dim).max(1);
        let arch = pulp::Arch::new();
        data[start..end].par_chunks_mut(dim * rows).for_each(|block| arch.dispatch(SoftmaxBlock { block, dim }));
        Ok(())
    }
}

struct SoftmaxBlock<'a> {
    block: &'a mut [f32],
    dim: usize,
}

impl pulp::WithSimd for SoftmaxBlock<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        // A plain loop (not `for_each`, whose `fold` LLVM may outline), so that `softmax_row`
        // is inlined into this function and compiled with its instruction set.
        let mut rest = self.block;
        while !rest.is_empty() {
            let (row, tail) = rest.split_at_mut(self.dim.min(rest.len()));
            softmax_row(row);
            rest = tail;
        }
    }
}

const LANES: usize = 8;

/// Softmax of one row in place.
#[inline(always)]
pub(crate) fn softmax_row(row: &mut [f32]) {
    let mut lanes = [f32::NEG_INFINITY; LANES];
    let mut chunks = row.chunks_exact(LANES);
    for c in &mut chunks {
        for l in 0..LANES {
            // A select rather than `f32::max`, so the loop vectorises (NaN is caught below).
            lanes[l] = if c[l] > lanes[l] { c[l] } else { lanes[l] };
        }
    }
    let max = chunks.remainder().iter().fold(f32::NEG_INFINITY, |m, &x| m.max(x));
    let max = lanes.iter().fold(max, |m, &x| m.max(x));
    if !max.is_finite() {
        // All −∞: uniform; +∞: NaN. (A NaN input gives a NaN sum below, so a NaN row.)
        let n = row.len() as f32;
        row.iter_mut().for_each(|x| *x = if max == f32::NEG_INFINITY { 1.0 / n } else { f32::NAN });
        return;
    }
    let mut sums = [0.0f32; LANES];
    let mut chunks = row.chunks_exact_mut(LANES);
    for c in &mut chunks {
        for l in 0..LANES {
            let e = exp_nonpositive(c[l] - max);
            c[l] = e;
            sums[l] += e;
        }
    }
    let mut sum = 0.0f32;
    for x in chunks.into_remainder() {
        *x = exp_nonpositive(*x - max);
        sum += *x;
    }
    sum += sums.iter().sum::<f32>();
    let inv = 1.0 / sum;
    for x in row.iter_mut() {
        *x *= inv;
    }
}

/// `e^x` for `x ≤ 0` (inputs below −80 give e^−80 ≈ 2e−35, nothing next to the row maximum's 1):
/// Cody–Waite reduction by ln 2 and a degree-6 Taylor polynomial, relative error ≈ 2e−7.
/// Branch-free, so the loops above vectorise.
#[inline(always)]
pub(crate) fn exp_nonpositive(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    const ROUND: f32 = 12_582_912.0; // 1.5 · 2^23: adding and subtracting it rounds to an integer
    let x = if x < -80.0 { -80.0 } else { x };
    // t's low mantissa bits hold n = round(x·log2 e) (|n| ≤ 116), read back without a float → int
    // conversion so the whole function stays in vector registers.
    let t = x * LOG2E + ROUND;
    let n = t - ROUND;
    let r = x - n * LN2_HI - n * LN2_LO;
    let p = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    let biased = t.to_bits().wrapping_sub(ROUND.to_bits()).wrapping_add(127);
    let scale = f32::from_bits(biased << 23);
    p * scale
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_exp_is_accurate() {
        let mut worst = 0.0f64;
        for i in 0..=800_000 {
            let x = -(i as f32) * 1e-4;
            let got = f64::from(exp_nonpositive(x));
            let want = f64::from(x).exp();
            worst = worst.max((got - want).abs() / want);
        }
        assert!(worst < 5e-7, "relative error {worst}");
    }

    #[test]
    fn softmax_row_matches_definition() {
        let mut row: Vec<f32> = (0..37).map(|i| ((i * 7919) % 23) as f32 * 0.37 - 3.0).collect();
        let max = row.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
        let want: Vec<f64> = row.iter().map(|&x| f64::from(x - max).exp()).collect();
        let total: f64 = want.iter().sum();
        softmax_row(&mut row);
        for (g, w) in row.iter().zip(&want) {
            assert!((f64::from(*g) - w / total).abs() < 1e-7);
        }
    }
}
