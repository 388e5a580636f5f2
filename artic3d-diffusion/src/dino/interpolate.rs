//! Resizing the stored position grid to an input's patch grid: PyTorch's bicubic
//! interpolation (A = −0.75, `align_corners=False`, source coordinate not clamped, the four
//! taps clamped to the grid, separable over both axes) with either of the two scale rules the
//! DINO code bases use.

use candle_core::Tensor;

use crate::error::{DiffusionError, Result};

/// Which rule maps output positions to stored positions.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum PosInterpolation {
    /// transformers' `interpolate_pos_encoding` (ViT and DINOv2): resize to exactly `g` rows,
    /// source coordinate `(i + 0.5)·n/g − 0.5`.
    #[default]
    SizeBased,
    /// torch.hub DINO's (and ARTIC3D's): `scale_factor = (g + 0.1)/n`, so the source
    /// coordinate is `(i + 0.5)·n/(g + 0.1) − 0.5`, output size `g`. The stored table is used
    /// unchanged when the input grid is already `n × n`, as the hub code does.
    HubScaleFactor,
}

/// PyTorch's bicubic constant.
const A: f64 = -0.75;

fn cubic1(x: f64) -> f64 {
    ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0
}

fn cubic2(x: f64) -> f64 {
    ((A * x - 5.0 * A) * x + 8.0 * A) * x - 4.0 * A
}

/// `[g, n]` row-major weights resizing `n` stored rows to `g` output rows.
pub(crate) fn bicubic_weights(n: usize, g: usize, rule: PosInterpolation) -> Vec<f64> {
    let ratio = match rule {
        PosInterpolation::SizeBased => n as f64 / g as f64,
        PosInterpolation::HubScaleFactor => n as f64 / (g as f64 + 0.1),
    };
    let mut w = vec![0.0; g * n];
    for i in 0..g {
        let src = (i as f64 + 0.5) * ratio - 0.5;
        let f = src.floor();
        let t = src - f;
        let taps = [cubic2(t + 1.0), cubic1(t), cubic1(1.0 - t), cubic2(2.0 - t)];
        for (k, wk) in taps.iter().enumerate() {
            let j = (f as i64 - 1 + k as i64).clamp(0, n as i64 - 1) as usize;
            w[i * n + j] += wk;
        }
    }
    w
}

/// Resizes a `[1, 1 + n², D]` position table (class row first) to `[1, 1 + gh·gw, D]`;
/// the class row is kept as is.
///
/// # Errors
/// [`DiffusionError::Input`] when the table is not `[1, 1 + n², D]`.
pub(crate) fn interpolate_positions(pos: &Tensor, gh: usize, gw: usize, rule: PosInterpolation) -> Result<Tensor> {
    let (one, rows, d) = pos.dims3()?;
    let n = (((rows.max(1) - 1) as f64).sqrt().round()) as usize;
    if one != 1 || n * n + 1 != rows {
        return Err(DiffusionError::Input(format!("position table {:?} is not [1, 1 + n², D]", pos.dims())));
    }
    if gh == n && gw == n {
        return Ok(pos.clone());
    }
    let table = pos.to_dtype(candle_core::DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
    let (wh, ww) = (bicubic_weights(n, gh, rule), bicubic_weights(n, gw, rule));
    // First along the columns: [n, gw, D], then along the rows: [gh, gw, D].
    let mut cols = vec![0.0f64; n * gw * d];
    for y in 0..n {
        for x in 0..gw {
            let out = &mut cols[(y * gw + x) * d..][..d];
            for j in 0..n {
                let wgt = ww[x * n + j];
                if wgt != 0.0 {
                    let src = &table[d * (1 + y * n + j)..][..d];
                    out.iter_mut().zip(src).for_each(|(o, &s)| *o += wgt * f64::from(s));
                }
            }
        }
    }
    let mut result = Vec::with_capacity((1 + gh * gw) * d);
    result.extend_from_slice(&table[..d]);
    let mut row = vec![0.0f64; d];
    for y in 0..gh {
        for x in 0..gw {
            row.iter_mut().for_each(|r| *r = 0.0);
            for j in 0..n {
                let wgt = wh[y * n + j];
                if wgt != 0.0 {
                    let src = &cols[(j * gw + x) * d..][..d];
                    row.iter_mut().zip(src).for_each(|(o, &s)| *o += wgt * s);
                }
            }
            result.extend(row.iter().map(|&v| v as f32));
        }
    }
    Ok(Tensor::from_vec(result, (1, 1 + gh * gw, d), pos.device())?.to_dtype(pos.dtype())?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_sum_to_one_and_same_size_is_identity() {
        for rule in [PosInterpolation::SizeBased, PosInterpolation::HubScaleFactor] {
            for (n, g) in [(28, 64), (4, 6), (5, 3), (3, 3)] {
                let w = bicubic_weights(n, g, rule);
                for i in 0..g {
                    let s: f64 = w[i * n..(i + 1) * n].iter().sum();
                    assert!((s - 1.0).abs() < 1e-12, "{rule:?} {n}->{g} row {i}: {s}");
                }
            }
        }
        let w = bicubic_weights(4, 4, PosInterpolation::SizeBased);
        for i in 0..4 {
            for j in 0..4 {
                assert!((w[i * 4 + j] - f64::from(u8::from(i == j))).abs() < 1e-12);
            }
        }
    }
}
