//! Parallel drivers shared by the shaders: forward over row bands, backward with
//! deterministic per-chunk gradient buffers (no float atomics; the reduction order is fixed,
//! so results are bitwise reproducible for any thread count).

use std::ops::Range;

use candle_core::{CpuStorage, Layout};
use rayon::prelude::*;

use crate::raster::kernel::BAND_ROWS;
use crate::real::Real;

/// Runs `f(b, first_row, out)` for every band of `BAND_ROWS` rows of every image, in parallel.
/// `out` is the band's slice of a `[B, H, W, channels]` buffer.
pub(crate) fn for_each_band<T: Real, F>(out: &mut [T], height: usize, width: usize, channels: usize, f: F)
where
    F: Fn(usize, usize, &mut [T]) + Sync,
{
    let per_image = height * width * channels;
    out.par_chunks_mut(per_image).enumerate().for_each(|(b, img)| {
        img.par_chunks_mut(BAND_ROWS * width * channels)
            .enumerate()
            .for_each(|(band, rows)| f(b, band * BAND_ROWS, rows));
    });
}

/// Number of row chunks per image in the backward pass: fixed by the batch size only, so the
/// summation order never depends on the thread count.
fn chunks_per_image(batch: usize, height: usize) -> usize {
    (16 / batch.max(1)).clamp(1, height.max(1))
}

/// Runs `f(b, rows, acc)` over row chunks of every image, each chunk accumulating into its own
/// zeroed buffer of `len` values, and returns the `[B, len]` sum (chunks added in order).
pub(crate) fn accumulate<T: Real, F>(batch: usize, height: usize, len: usize, f: F) -> Vec<T>
where
    F: Fn(usize, Range<usize>, &mut [T]) + Sync,
{
    let chunks = chunks_per_image(batch, height);
    let rows_per = height.div_ceil(chunks);
    let tasks: Vec<(usize, Range<usize>)> = (0..batch)
        .flat_map(|b| (0..chunks).map(move |c| (b, (c * rows_per).min(height)..((c + 1) * rows_per).min(height))))
        .collect();
    let partial: Vec<Vec<T>> = tasks
        .into_par_iter()
        .map(|(b, rows)| {
            let mut acc = vec![T::ZERO; len];
            if !rows.is_empty() {
                f(b, rows, &mut acc);
            }
            acc
        })
        .collect();
    let mut out = vec![T::ZERO; batch * len];
    for (i, p) in partial.iter().enumerate() {
        let dst = &mut out[(i / chunks) * len..(i / chunks + 1) * len];
        for (d, s) in dst.iter_mut().zip(p) {
            *d += *s;
        }
    }
    out
}

/// The contiguous data of a storage as a slice of `T`.
pub(crate) fn storage_slice<'a, T: Real>(s: &'a CpuStorage, l: &Layout) -> candle_core::Result<&'a [T]> {
    let (start, end) = l
        .contiguous_offsets()
        .ok_or_else(|| candle_core::Error::Msg("artic3d-render: shader input must be contiguous".into()))?;
    Ok(&s.as_slice::<T>()?[start..end])
}
