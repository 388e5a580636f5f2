//! The fragment id slots of a rasterization, `[B, H, W, K]`, with each pixel's count.
//!
//! Unused slots hold [`EMPTY`]. Rather than filling the whole buffer on every call (8 MB at
//! 512² with K = 8, most of it empty pixels), the pooled id buffers are kept all-`EMPTY`
//! while released: the kernel writes only each pixel's used slots, and dropping the slots
//! writes `EMPTY` back over them (found from the counts; per run of pixels one fill from
//! the first used slot to the last, over slots that are `EMPTY` already in between) before
//! the buffer returns to its pool.

use rayon::prelude::*;

use super::kernel::EMPTY;
use crate::pool::{Pool, Recycled};

/// Released fragment-id buffers: every element is [`EMPTY`] (see the module comment).
static IDS: Pool<u32> = Pool::new();
/// Released per-pixel fragment-count buffers (stale contents).
static COUNTS: Pool<u8> = Pool::new();

/// Id slots (`k` per pixel) and per-pixel counts; the slots past a pixel's count are
/// [`EMPTY`].
#[derive(Debug)]
pub(crate) struct Slots {
    ids: Recycled<u32>,
    counts: Recycled<u8>,
    k: usize,
}

impl Slots {
    /// All-`EMPTY` slots for `pixels` pixels of `k` fragments, and zero counts.
    pub(crate) fn new(pixels: usize, k: usize) -> Self {
        let ids = IDS.take(pixels * k, EMPTY);
        let mut counts = COUNTS.take(pixels, 0);
        counts.fill(0);
        Self { ids, counts, k }
    }

    /// The ids and counts to write: a pixel's used slots are its first `counts[pixel]`, and
    /// the writer leaves the others `EMPTY` (dropping the slots resets the used ones).
    pub(crate) fn parts_mut(&mut self) -> (&mut [u32], &mut [u8]) {
        (&mut self.ids, &mut self.counts)
    }

    /// The `[pixels · k]` ids.
    pub(crate) fn ids(&self) -> &[u32] {
        &self.ids
    }

    /// Each pixel's fragment count.
    pub(crate) fn counts(&self) -> &[u8] {
        &self.counts
    }

    /// Frees the released buffers.
    pub(crate) fn release() {
        IDS.clear();
        COUNTS.clear();
    }
}

impl Drop for Slots {
    fn drop(&mut self) {
        reset_used(&mut self.ids, &self.counts, self.k);
    }
}

/// Writes `EMPTY` into the used slots of every pixel (its first `counts[pixel]`, at most `k`:
/// a broken count cannot reach past the last pixel).
///
/// In parallel over runs of [`RESET_RUN`] pixels, and per run one fill from its first to its
/// last used pixel: the slots in between that were not used are `EMPTY` already, so filling
/// them too changes nothing, and one long fill is far cheaper than a short one per pixel.
/// Done in parallel, the reset does not hold the calling thread alone while the other threads
/// wait.
fn reset_used(ids: &mut [u32], counts: &[u8], k: usize) {
    if k == 0 {
        return;
    }
    ids.par_chunks_mut(RESET_RUN * k).zip(counts.par_chunks(RESET_RUN)).for_each(|(ids, counts)| {
        let Some(first) = counts.iter().position(|&n| n > 0) else { return };
        let last = counts.iter().rposition(|&n| n > 0).unwrap_or(first);
        let end = (last * k + usize::from(counts[last]).min(k)).min(ids.len());
        ids[first * k..end].fill(EMPTY);
    });
}

/// Pixels per parallel task of [`reset_used`].
const RESET_RUN: usize = 1024;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resetting_the_used_slots_leaves_every_slot_empty() {
        let k = 3;
        let mut ids = vec![EMPTY; 6 * k];
        let mut counts = vec![0u8; 6];
        ids[3..5].copy_from_slice(&[7, 9]);
        counts[1] = 2;
        ids[15..18].copy_from_slice(&[4, 5, 6]);
        counts[5] = 3;
        reset_used(&mut ids, &counts, k);
        assert!(ids.iter().all(|&i| i == EMPTY));
    }

    #[test]
    fn resetting_runs_of_pixels_leaves_every_slot_empty() {
        // Several parallel runs, used pixels scattered with gaps and at both ends, counts
        // from 1 to k (and one broken count above k, which must not reach the next pixel).
        let (k, pixels) = (4, 3 * RESET_RUN + 17);
        let mut ids = vec![EMPTY; pixels * k];
        let mut counts = vec![0u8; pixels];
        for pixel in (0..pixels).filter(|p| p % 7 == 0 || p % 11 == 3 || *p == pixels - 1) {
            let n = 1 + pixel % k;
            counts[pixel] = n as u8;
            ids[pixel * k..pixel * k + n].fill(pixel as u32);
        }
        counts[RESET_RUN - 1] = 200;
        ids[(RESET_RUN - 1) * k..RESET_RUN * k].fill(1);
        reset_used(&mut ids, &counts, k);
        assert!(ids.iter().all(|&i| i == EMPTY));
    }

    #[test]
    fn new_slots_are_empty_with_zero_counts() {
        let mut a = Slots::new(6, 3);
        let (ids, counts) = a.parts_mut();
        ids[3..5].copy_from_slice(&[7, 9]);
        counts[1] = 2;
        drop(a);
        // Whichever pooled buffer comes back (tests share the pool), it is clean.
        let b = Slots::new(4, 4);
        assert!(b.ids().iter().all(|&i| i == EMPTY));
        assert!(b.counts().iter().all(|&n| n == 0));
    }
}
