//! The CPU rasterization kernel: face setup, binning into row bands, and K-nearest
//! fragment lists per pixel. Output: face ids only (`EMPTY` padding); every shader
//! recomputes barycentrics and distances from them.

use rayon::prelude::*;

use super::geometry::{FaceSetup, depth, sample_with_bary, barycentric, setup_face};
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

/// Rasterizes one mesh into `out` (`[H, W, K]` face ids, pre-filled by this function).
pub(crate) fn rasterize_mesh<T: Real>(setups: &[Option<FaceSetup<T>>], p: PixelParams, out: &mut [u32]) {
    let bins = bin_faces(setups, p.height);
    let band_len = BAND_ROWS * p.width * p.k;
    out.par_chunks_mut(band_len).enumerate().for_each(|(band, ids)| {
        let list = &bins.faces[bins.offsets[band]..bins.offsets[band + 1]];
        rasterize_band(setups, list, band * BAND_ROWS, p, ids);
    });
}

fn rasterize_band<T: Real>(
    setups: &[Option<FaceSetup<T>>],
    list: &[u32],
    y_start: usize,
    p: PixelParams,
    ids: &mut [u32],
) {
    let k = p.k;
    let rows = ids.len() / (p.width * k);
    ids.fill(EMPTY);
    let mut zs = vec![T::ZERO; ids.len()];
    let mut counts = vec![0u8; rows * p.width];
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
            let row = (y - y_start) * p.width;
            for x in f.bbox[0] as usize..=f.bbox[1] as usize {
                let px = T::of(x as f64 + 0.5);
                let b = barycentric(f, px, py);
                let inside = b[0] > T::ZERO && b[1] > T::ZERO && b[2] > T::ZERO;
                let z = if inside {
                    depth(f, b, p.perspective)
                } else {
                    if !soft {
                        continue;
                    }
                    // The distance to each edge's line bounds the distance to the triangle.
                    if b[0] * f.alt[0] <= -radius || b[1] * f.alt[1] <= -radius || b[2] * f.alt[2] <= -radius {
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
                insert(&mut zs, ids, &mut counts, (row + x) * k, row + x, k, z, id);
            }
        }
    }
}

#[inline]
#[allow(clippy::too_many_arguments)]
fn insert<T: Real>(zs: &mut [T], ids: &mut [u32], counts: &mut [u8], base: usize, pix: usize, k: usize, z: T, id: u32) {
    let n = counts[pix] as usize;
    let before = |zi: T, ii: u32| zi > z || (zi == z && ii > id);
    if n == k && !before(zs[base + k - 1], ids[base + k - 1]) {
        return;
    }
    let mut i = n.min(k - 1);
    while i > 0 && before(zs[base + i - 1], ids[base + i - 1]) {
        zs[base + i] = zs[base + i - 1];
        ids[base + i] = ids[base + i - 1];
        i -= 1;
    }
    zs[base + i] = z;
    ids[base + i] = id;
    if n < k {
        counts[pix] = (n + 1) as u8;
    }
}
