//! Parallel drivers shared by the shaders: forward over row bands, backward with
//! deterministic per-chunk gradient buffers (no float atomics; the reduction order is fixed,
//! so results are bitwise reproducible for any thread count).

use std::ops::Range;

use candle_core::{CpuStorage, Layout, Tensor};
use rayon::prelude::*;

use crate::pool::Recycled;
use crate::raster::Cached;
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

/// `n` zeros, written by the rayon threads in parallel: a shader's output image is
/// megabytes (4 MB for RGBA at 512²), and zeroing it on the calling thread alone would keep
/// the other threads idle for the whole fill.
pub(crate) fn zeroed<T: Real>(n: usize) -> Vec<T> {
    let mut out = Vec::with_capacity(n);
    out.par_extend(rayon::iter::repeat_n(T::ZERO, n).with_min_len(ZERO_SPAN));
    out
}

/// Values per parallel task when zeroing an output ([`zeroed`]).
const ZERO_SPAN: usize = 1 << 16;

/// Number of gradient buffers per image in the backward pass: fixed by the batch size only,
/// so the summation order never depends on the thread count.
fn chunks_per_image(batch: usize) -> usize {
    (8 / batch.max(1)).max(1)
}

/// Runs `f(b, rows, acc)` over the row bands of every image and returns the `[B, len]` sum of
/// the per-chunk buffers `acc` (each zeroed, `len` values). Chunk c of an image takes bands
/// c, c + C, c + 2C, … (interleaved, so every chunk gets a share of the busy middle rows), and
/// the chunks are added in order: deterministic for any thread count.
pub(crate) fn accumulate<T: Cached, F>(batch: usize, height: usize, len: usize, f: F) -> Vec<T>
where
    F: Fn(usize, Range<usize>, &mut [T]) + Sync,
{
    let chunks = chunks_per_image(batch);
    let bands = height.div_ceil(BAND_ROWS);
    let tasks: Vec<(usize, usize)> = (0..batch).flat_map(|b| (0..chunks).map(move |c| (b, c))).collect();
    let partial: Vec<Recycled<T>> = tasks
        .into_par_iter()
        .map(|(b, c)| {
            // Pooled (already mapped) and zeroed here, in parallel.
            let mut acc = T::value_pool().take(len, T::ZERO);
            acc.fill(T::ZERO);
            for band in (c..bands).step_by(chunks) {
                f(b, band * BAND_ROWS..((band + 1) * BAND_ROWS).min(height), &mut acc);
            }
            acc
        })
        .collect();
    // Sum the chunks of each image in chunk order, in parallel over value ranges.
    let mut out = vec![T::ZERO; batch * len];
    out.par_chunks_mut(len.max(1)).enumerate().for_each(|(b, image)| {
        image.par_chunks_mut(REDUCE_SPAN).enumerate().for_each(|(s, dst)| {
            let span = s * REDUCE_SPAN..s * REDUCE_SPAN + dst.len();
            for p in &partial[b * chunks..(b + 1) * chunks] {
                for (d, v) in dst.iter_mut().zip(&p[span.clone()]) {
                    *d += *v;
                }
            }
        });
    });
    out
}

/// Values per parallel task when summing gradient buffers.
const REDUCE_SPAN: usize = 1 << 14;

/// The contiguous data of a storage as a slice of `T`.
pub(crate) fn storage_slice<'a, T: Real>(s: &'a CpuStorage, l: &Layout) -> candle_core::Result<&'a [T]> {
    let (start, end) = l
        .contiguous_offsets()
        .ok_or_else(|| candle_core::Error::Msg("artic3d-render: shader input must be contiguous".into()))?;
    Ok(&s.as_slice::<T>()?[start..end])
}

/// Runs `f` on a tensor's values as a `&[T]`: borrowed from the CPU storage when the tensor
/// is contiguous and already `T` (no copy; backward passes receive megabyte-sized
/// gradients), else copied.
pub(crate) fn with_values<T: Real, R>(t: &Tensor, f: impl FnOnce(&[T]) -> R) -> candle_core::Result<R> {
    if t.dtype() == T::DTYPE {
        let (storage, layout) = t.storage_and_layout();
        if let (candle_core::Storage::Cpu(cpu), Some((start, end))) = (&*storage, layout.contiguous_offsets()) {
            return Ok(f(&cpu.as_slice::<T>()?[start..end]));
        }
    }
    let v = t.to_dtype(T::DTYPE)?.flatten_all()?.to_vec1::<T>()?;
    Ok(f(&v))
}
