//! The CPU rasterization kernel: face setup, binning into row bands, and K-nearest
//! fragment lists per pixel. Output: face ids only (`EMPTY` padding); every shader
//! recomputes barycentrics and distances from them.

use rayon::prelude::*;

use super::geometry::{FaceSetup, barycentric, depth, floor_index, is_inside, sample_with_bary, setup_face};
use crate::real::Real;

/// Marks an unused fragment slot.
pub(crate) const EMPTY: u32 = u32::MAX;
/// Rows per band: the unit of binning and of parallel work.
pub(crate) const BAND_ROWS: usize = 8;

/// Image and blur parameters in pixel units.
#[derive(Clone, Copy, Debug)]
pub(crate) struct PixelParams {
    pub width: usize,
    pub height: usize,
    pub k: usize,
    /// Squared blur radius, pixels².
    pub blur_px: f64,
    pub perspective: bool,
}

/// Sets up every face of one mesh (`verts` is `[V, 3]` flattened).
pub(crate) fn setup_faces<T: Real>(
    verts: &[T],
    faces: &[[u32; 3]],
    blur_px: T,
    width: usize,
    height: usize,
) -> Vec<Option<FaceSetup<T>>> {
    let corner = |i: u32| {
        let i = i as usize * 3;
        [verts[i], verts[i + 1], verts[i + 2]]
    };
    faces
        .par_iter()
        .with_min_len(2048)
        .map(|f| setup_face([corner(f[0]), corner(f[1]), corner(f[2])], blur_px, width, height))
        .collect()
}

/// Face ids per band, in increasing face order (CSR: `offsets[band]..offsets[band + 1]`).
pub(crate) struct Bins {
    pub offsets: Vec<usize>,
    pub faces: Vec<u32>,
}

pub(crate) fn bin_faces<T: Real>(setups: &[Option<FaceSetup<T>>], height: usize) -> Bins {
    let bands = height.div_ceil(BAND_ROWS);
    let mut counts = vec![0usize; bands + 1];
    for s in setups.iter().flatten() {
        for band in s.bbox[2] as usize / BAND_ROWS..=s.bbox[3] as usize / BAND_ROWS {
            counts[band + 1] += 1;
        }
    }
    for i in 1..=bands {
        counts[i] += counts[i - 1];
    }
    let mut fill = counts.clone();
    let mut faces = vec![0u32; counts[bands]];
    for (id, s) in setups.iter().enumerate() {
        if let Some(s) = s {
            for band in s.bbox[2] as usize / BAND_ROWS..=s.bbox[3] as usize / BAND_ROWS {
                faces[fill[band]] = id as u32;
                fill[band] += 1;
            }
        }
    }
    Bins { offsets: counts, faces }
}

/// Rasterizes one mesh into `out` (`[H, W, K]` face ids, which must arrive filled with
/// `EMPTY`).
pub(crate) fn rasterize_mesh<T: Real>(setups: &[Option<FaceSetup<T>>], p: PixelParams, out: &mut [u32]) {
    let bins = bin_faces(setups, p.height);
    let band_len = BAND_ROWS * p.width * p.k;
    out.par_chunks_mut(band_len).enumerate().for_each_init(Scratch::default, |scratch, (band, ids)| {
        let list = &bins.faces[bins.offsets[band]..bins.offsets[band + 1]];
        rasterize_band(setups, list, band * BAND_ROWS, p, ids, scratch);
    });
}

#[inline(never)]
fn rasterize_band<T: Real>(
    setups: &[Option<FaceSetup<T>>],
    list: &[u32],
    y_start: usize,
    p: PixelParams,
    ids: &mut [u32],
    scratch: &mut Scratch<T>,
) {
    let k = p.k;
    let rows = ids.len() / (p.width * k);
    // Unsorted candidate lists per pixel (appended while not full; once full, the farthest
    // entry is replaced), sorted once at the end: far cheaper than sorted insertion when
    // faces arrive in arbitrary depth order. Stale list entries are never read (`counts`).
    scratch.lists.resize(ids.len(), (T::ZERO, EMPTY));
    scratch.counts.clear();
    scratch.counts.resize(rows * p.width, 0);
    scratch.worst.resize(rows * p.width, 0);
    let Scratch { lists, counts, worst } = scratch;
    let blur = T::of(p.blur_px);
    let radius = T::of(p.blur_px.sqrt());
    let soft = p.blur_px > 0.0;
    let y_end = y_start + rows - 1;
    for &id in list {
        let Some(f) = setups[id as usize].as_ref() else { continue };
        let ya = (f.bbox[2] as usize).max(y_start);
        let yb = (f.bbox[3] as usize).min(y_end);
        for y in ya..=yb {
            let py = T::of(y as f64 + 0.5);
            let Some((xa, xb)) = row_span(f, py, radius, p.width) else { continue };
            let row = (y - y_start) * p.width;
            let mut px = T::of(xa as f64 + 0.5);
            let mut b = barycentric(f, px, py);
            for x in xa..=xb {
                if x > xa {
                    px += T::ONE;
                    b = [b[0] + f.gx[0], b[1] + f.gx[1], b[2] + f.gx[2]];
                }
                let z = if is_inside(f, b) {
                    depth(f, b, p.perspective)
                } else {
                    if !soft {
                        continue;
                    }
                    let s = sample_with_bary(f, b, px, py);
                    if !(s.d2 < blur) {
                        continue;
                    }
                    depth(f, s.bc, p.perspective)
                };
                if !(z >= T::ZERO) {
                    continue;
                }
                let pix = row + x;
                push(&mut lists[pix * k..(pix + 1) * k], &mut counts[pix], &mut worst[pix], z, id);
            }
        }
    }
    for (pix, &n) in counts.iter().enumerate() {
        if n == 0 {
            continue; // `ids` arrives filled with EMPTY.
        }
        let list = &mut lists[pix * k..pix * k + n as usize];
        list.sort_unstable_by(|a, b| a.0.partial_cmp(&b.0).unwrap_or(std::cmp::Ordering::Equal).then(a.1.cmp(&b.1)));
        let out = &mut ids[pix * k..(pix + 1) * k];
        for (o, e) in out.iter_mut().zip(list.iter()) {
            *o = e.1;
        }
    }
}

/// Per-thread buffers reused across bands.
pub(crate) struct Scratch<T> {
    lists: Vec<(T, u32)>,
    counts: Vec<u8>,
    worst: Vec<u8>,
}

impl<T> Default for Scratch<T> {
    fn default() -> Self {
        Self { lists: Vec::new(), counts: Vec::new(), worst: Vec::new() }
    }
}

/// The inclusive pixel columns of row `py` that can hold a candidate of face `f`: the
/// intersection of the three half-planes "within `radius` of the edge's line, on the
/// triangle's side" with the bbox, widened by one pixel against rounding (the exact test
/// follows).
#[inline]
fn row_span<T: Real>(f: &FaceSetup<T>, py: T, radius: T, width: usize) -> Option<(usize, usize)> {
    let mut lo = f.bbox[0];
    let mut hi = f.bbox[1].min(width as i32 - 1);
    let eps = T::of(1e-12);
    for i in 0..3 {
        // Signed distance to edge line i at (x, py) is a·x + c; keep a·x + c + radius >= 0.
        let a = f.gx[i] * f.alt[i];
        let c = (f.gy[i] * py + f.g0[i]) * f.alt[i] + radius;
        if a > eps {
            // x >= -c/a, pixel centre j + 0.5.
            lo = lo.max(floor_index(-c / a - T::of(0.5)) as i32);
        } else if a < -eps {
            hi = hi.min(floor_index(-c / a - T::of(0.5)) as i32 + 1);
        } else if c < T::ZERO {
            return None;
        }
    }
    let lo = lo.max(0);
    (lo <= hi).then_some((lo as usize, hi as usize))
}

/// Adds candidate `(z, id)` to an unsorted list of capacity `list.len()`; once the list is
/// full, `worst` indexes its farthest entry (largest `(z, id)`), which a nearer candidate
/// replaces.
#[inline]
fn push<T: Real>(list: &mut [(T, u32)], count: &mut u8, worst: &mut u8, z: T, id: u32) {
    let n = *count as usize;
    let k = list.len();
    if n < k {
        list[n] = (z, id);
        *count += 1;
        if n + 1 == k {
            *worst = farthest(list);
        }
        return;
    }
    let (wz, wi) = list[*worst as usize];
    if z < wz || (z == wz && id < wi) {
        list[*worst as usize] = (z, id);
        *worst = farthest(list);
    }
}

#[inline]
fn farthest<T: Real>(list: &[(T, u32)]) -> u8 {
    let mut w = 0;
    for i in 1..list.len() {
        let (wz, wi) = list[w];
        let (cz, ci) = list[i];
        if cz > wz || (cz == wz && ci > wi) {
            w = i;
        }
    }
    w as u8
}
