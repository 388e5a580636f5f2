//! The CPU rasterization kernel: face setup, binning into row bands, and K-nearest
//! fragment lists per pixel. Output: face ids (`EMPTY` padding) and, per fragment, the signed
//! distance and nearest-edge code the row kernel found (the shaders reuse them).

use rayon::prelude::*;

use super::Cached;
use super::geometry::{FaceSetup, decode_edge, is_inside, setup_face};
use crate::pool::Recycled;
use crate::prefetch::prefetch_record;
use crate::real::{FragmentKey, Real};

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
    /// Keep fragments only up to the nearest inside one (`RasterSettings::stop_at_opaque`).
    pub stop_at_opaque: bool,
}

/// Sets up every face of one mesh (`verts` is `[V, 3]` flattened).
pub(crate) fn setup_faces<T: Cached>(
    verts: &[T],
    faces: &[[u32; 3]],
    blur_px: T,
    width: usize,
    height: usize,
) -> Recycled<Option<FaceSetup<T>>> {
    let corner = |i: u32| {
        let i = i as usize * 3;
        [verts[i], verts[i + 1], verts[i + 2]]
    };
    let mut out = T::setup_pool().take_empty(faces.len());
    faces
        .par_iter()
        .with_min_len(2048)
        .map(|f| setup_face([corner(f[0]), corner(f[1]), corner(f[2])], blur_px, width, height))
        .collect_into_vec(&mut out);
    out
}

/// Faces per band, nearest first (CSR: `offsets[band]..offsets[band + 1]`), each with its
/// nearest corner's depth key.
pub(crate) struct Bins {
    pub offsets: Vec<usize>,
    /// `(depth key of the nearest corner, face id)`, nearest first within each band up to
    /// the depth buckets of [`bin_faces`] (face order within a bucket).
    pub faces: Vec<(u64, u32)>,
}

/// Bins the faces into row bands, nearest first within each band.
///
/// "Nearest first" only needs to be approximate: the K-lists come out exactly the same in
/// any face order (they keep the K nearest by depth, then face id), only the work depends on
/// it (near faces fill the lists early, and farther ones are rejected cheaply). So the faces
/// are ordered by a counting sort of their nearest depth into [`DEPTH_BUCKETS`] buckets
/// (face order within a bucket): linear time, sequential memory access.
pub(crate) fn bin_faces<T: Real>(setups: &[Option<FaceSetup<T>>], height: usize, order: &mut Vec<Binned>) -> Bins {
    let bands = height.div_ceil(BAND_ROWS);
    // One pass over the setups, in parallel (it reads every setup, megabytes at 20k faces):
    // each face's depth key, id and band range; skipped faces get a placeholder.
    order.clear();
    order.par_extend(setups.par_iter().enumerate().with_min_len(BIN_SPAN).map(|(id, s)| match s {
        Some(f) => Binned {
            key: (f.zmin + T::ZERO).order_key(),
            zmin: f.zmin.f64(),
            id: id as u32,
            bands: [(f.bbox[2] as usize / BAND_ROWS) as u32, (f.bbox[3] as usize / BAND_ROWS) as u32],
        },
        None => Binned { id: EMPTY, ..Binned::default() },
    }));
    let live = || order.iter().enumerate().filter(|(_, e)| e.id != EMPTY);
    let (lo, hi) = live().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (_, e)| (lo.min(e.zmin), hi.max(e.zmin)));
    let scale = if hi > lo { (DEPTH_BUCKETS - 1) as f64 / (hi - lo) } else { 0.0 };
    // Finite depths (checked on input), so the bucket is in range.
    let bucket = |e: &Binned| (((e.zmin - lo) * scale) as usize).min(DEPTH_BUCKETS - 1);
    let mut starts = vec![0usize; DEPTH_BUCKETS + 1];
    for (_, e) in live() {
        starts[bucket(e) + 1] += 1;
    }
    for i in 1..=DEPTH_BUCKETS {
        starts[i] += starts[i - 1];
    }
    let mut sorted = vec![0u32; starts[DEPTH_BUCKETS]];
    for (i, e) in live() {
        let b = bucket(e);
        sorted[starts[b]] = i as u32;
        starts[b] += 1;
    }
    let mut counts = vec![0usize; bands + 1];
    for (_, e) in live() {
        for band in e.bands[0]..=e.bands[1] {
            counts[band as usize + 1] += 1;
        }
    }
    for i in 1..=bands {
        counts[i] += counts[i - 1];
    }
    let mut fill = counts.clone();
    let mut faces = vec![(0u64, 0u32); counts[bands]];
    for &i in &sorted {
        let e = &order[i as usize];
        for band in e.bands[0]..=e.bands[1] {
            faces[fill[band as usize]] = (e.key, e.id);
            fill[band as usize] += 1;
        }
    }
    Bins { offsets: counts, faces }
}

/// Setups per parallel task in the binning's first pass.
const BIN_SPAN: usize = 4096;

/// Depth buckets of the face order ([`bin_faces`]).
const DEPTH_BUCKETS: usize = 4096;

/// A face on its way into the bins: its nearest corner's depth (as a key and as a number),
/// id and band range.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Binned {
    key: u64,
    zmin: f64,
    id: u32,
    bands: [u32; 2],
}

/// Per-fragment outputs of one mesh besides the ids, in the ids' `[H, W, K]` layout.
pub(crate) struct HitsOut<'a, T> {
    /// Signed squared distance to the face's boundary in pixels², negative inside.
    pub dists: &'a mut [T],
    /// Edge code ([`decode_edge`]) of the boundary point nearest to the pixel centre.
    pub edges: &'a mut [u8],
    /// `[H, W]`: the number of fragments of each pixel (every entry is written).
    pub counts: &'a mut [u8],
}

/// Rasterizes one mesh into `out` (`[H, W, K]` face ids, all `EMPTY` on entry: only each
/// pixel's used slots are written) and `hits` (each fragment's signed distance and nearest
/// edge; unused slots keep whatever they held).
pub(crate) fn rasterize_mesh<T: Cached>(
    setups: &[Option<FaceSetup<T>>],
    p: PixelParams,
    out: &mut [u32],
    hits: HitsOut<'_, T>,
) {
    let bins = {
        let mut scratch = T::scratch_pool().take(Scratch::default);
        bin_faces(setups, p.height, &mut scratch.order)
    };
    let band_len = BAND_ROWS * p.width * p.k;
    let bands = out
        .par_chunks_mut(band_len)
        .zip(hits.dists.par_chunks_mut(band_len))
        .zip(hits.edges.par_chunks_mut(band_len))
        .zip(hits.counts.par_chunks_mut(BAND_ROWS * p.width))
        .enumerate();
    // Scratch from the pool: its K-lists are already mapped (no page faults per call).
    bands.for_each_init(
        || T::scratch_pool().take(Scratch::default),
        |scratch, (band, (((ids, dists), edges), counts))| {
            // Nearest faces first: their fragments fill the K-lists early, and farther faces are
            // then rejected per row before any per-pixel work.
            let list = &bins.faces[bins.offsets[band]..bins.offsets[band + 1]];
            rasterize_band(setups, list, band * BAND_ROWS, p, ids, HitsOut { dists, edges, counts }, scratch);
        },
    );
}

/// Rasterizes one band: the portable kernel with [`LANES`] lanes, or on x86-64 CPUs with
/// AVX2 the same kernel compiled for AVX2 with [`WIDE_LANES`] lanes (detected once at run
/// time; the crate is built for the baseline x86-64 ISA). Both give bit-identical fragments:
/// every lane evaluates its own pixel centre with the same IEEE operations (no fused
/// multiply-adds), so neither the lane count, nor where a row's span starts, nor the
/// instruction set changes a bit.
// Kept out of line so that profiles attribute the rasterizer's time to it.
#[inline(never)]
fn rasterize_band<T: Real>(
    setups: &[Option<FaceSetup<T>>],
    list: &[(u64, u32)],
    y_start: usize,
    p: PixelParams,
    ids: &mut [u32],
    hits: HitsOut<'_, T>,
    scratch: &mut Scratch<T>,
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: `rasterize_band_avx2` only requires AVX2, which the CPU was just detected
        // to support; it has no other precondition (its body is safe code).
        #[allow(unsafe_code)]
        unsafe {
            return rasterize_band_avx2(setups, list, y_start, p, ids, hits, scratch);
        }
    }
    rasterize_band_lanes::<T, LANES>(setups, list, y_start, p, ids, hits, scratch);
}

/// [`rasterize_band_lanes`] with [`WIDE_LANES`] lanes, compiled for AVX2.
///
/// The three band functions repeat one signature on purpose: the kernel's slices must reach
/// it as function arguments, which the compiler knows not to alias. Slices read out of a
/// struct carry no such knowledge, and the kernel compiles to much slower code.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn rasterize_band_avx2<T: Real>(
    setups: &[Option<FaceSetup<T>>],
    list: &[(u64, u32)],
    y_start: usize,
    p: PixelParams,
    ids: &mut [u32],
    hits: HitsOut<'_, T>,
    scratch: &mut Scratch<T>,
) {
    rasterize_band_lanes::<T, WIDE_LANES>(setups, list, y_start, p, ids, hits, scratch);
}

/// The band kernel, evaluating `L` pixels of a face row together ([`row_depths`]).
#[inline(always)]
fn rasterize_band_lanes<T: Real, const L: usize>(
    setups: &[Option<FaceSetup<T>>],
    list: &[(u64, u32)],
    y_start: usize,
    p: PixelParams,
    ids: &mut [u32],
    hits: HitsOut<'_, T>,
    scratch: &mut Scratch<T>,
) {
    let k = p.k;
    let rows = ids.len() / (p.width * k);
    // Per pixel, the candidates so far sorted front to back: packed keys in `lists`, their
    // distances and edge codes directly in the output slots (moved along with the keys).
    // Faces arrive nearest first, so a new fragment mostly lands at the back: insertion
    // costs little, and no sort is left for the end. Entries past `counts` are stale.
    scratch.lists.resize(ids.len(), T::Packed::NONE);
    scratch.limits.clear();
    // NONE orders before every non-candidate (NONE | id, id > 0) and after every real
    // candidate.
    scratch.limits.resize(rows * p.width, T::Packed::NONE);
    scratch.row_z.resize(p.width + L, T::ZERO);
    scratch.row_d.resize(p.width + L, T::ZERO);
    scratch.row_e.resize(p.width + L, T::ZERO);
    let Scratch { lists: keys, limits, row_z, row_d, row_e, .. } = scratch;
    let HitsOut { dists, edges, counts } = hits;
    counts.fill(0);
    let mut lists = BandLists { k, keys, dists, edges, counts, limits };
    let blur = T::of(p.blur_px);
    let y_end = y_start + rows - 1;
    for (i, &(zmin_key, id)) in list.iter().enumerate() {
        if let Some(&(_, ahead)) = list.get(i + PREFETCH_AHEAD) {
            prefetch_record(&setups[ahead as usize]);
        }
        let Some(f) = setups[id as usize].as_ref() else { continue };
        let ya = (f.bbox[2] as usize).max(y_start);
        let yb = (f.bbox[3] as usize).min(y_end);
        let face_rows = FaceRows::new(f);
        // Narrow faces: one lane chunk covers the bbox row, and the exact per-lane test is
        // cheaper than the span computation.
        let narrow = f.bbox[1] - f.bbox[0] < L as i32;
        let spans = (!narrow).then(|| RowSpans::new(f, p.width));
        for y in ya..yb + 1 {
            let py = T::of(y as f64 + 0.5);
            let span = match &spans {
                Some(spans) => spans.at(py),
                None => Some((f.bbox[0] as usize, f.bbox[1] as usize)),
            };
            let Some((xa, xb)) = span else { continue };
            let row = (y - y_start) * p.width;
            let n = xb - xa + 1;
            // Skip rows where every pixel's list is full of nearer fragments.
            let nearest = T::Packed::pack(zmin_key, 0);
            if lists.limits[row + xa..row + xb + 1].iter().all(|l| *l < nearest) {
                continue;
            }
            let lanes = n.div_ceil(L) * L;
            let row_out = RowOut { z: &mut row_z[..lanes], d: &mut row_d[..lanes], code: &mut row_e[..lanes] };
            row_depths::<T, L>(f, &face_rows, T::of(xa as f64 + 0.5), py, blur, p.perspective, row_out);
            for (j, ((&z, &d), &code)) in row_z[..n].iter().zip(&row_d[..n]).zip(&row_e[..n]).enumerate() {
                let pix = row + xa + j;
                // `+ 0` turns a −0.0 into +0.0, whose key orders correctly; +∞ marks
                // non-candidates, which get the none-key (a select, not a branch: which
                // lanes are candidates is unpredictable).
                let key = if z < T::of(f64::INFINITY) {
                    T::Packed::pack((z + T::ZERO).order_key(), id)
                } else {
                    T::Packed::none_with(id)
                };
                // Non-candidates carry the none-key; a full list whose farthest entry orders
                // before the candidate (depth, then face id) cannot take it.
                if key < lists.limits[pix] {
                    lists.insert(pix, key, d, code.f64() as u8, p.stop_at_opaque);
                }
            }
        }
    }
    let BandLists { keys, counts, .. } = lists;
    // Only the used slots are written: the others are `EMPTY` already (`raster::slots`).
    for (pix, &n) in counts.iter().enumerate().filter(|&(_, &n)| n > 0) {
        let (out, keys) = (&mut ids[pix * k..(pix + 1) * k], &keys[pix * k..(pix + 1) * k]);
        for (o, key) in out.iter_mut().zip(keys).take(n as usize) {
            *o = key.id();
        }
    }
}

/// The band's candidate lists: per pixel, `k` slots of keys sorted front to back with their
/// distances and edge codes, `counts` of them valid, and `limits` the key a newcomer must
/// order before.
struct BandLists<'a, P, T> {
    k: usize,
    keys: &'a mut [P],
    dists: &'a mut [T],
    edges: &'a mut [u8],
    counts: &'a mut [u8],
    limits: &'a mut [P],
}

impl<P: FragmentKey, T: Copy> BandLists<'_, P, T> {
    /// Inserts a candidate into pixel `pix`'s list (the caller has checked
    /// `key < limits[pix]`), dropping the farthest entry of a full list. With
    /// `stop_at_opaque`, an inside fragment drops every entry behind it and then bounds the
    /// list itself.
    #[inline(always)]
    fn insert(&mut self, pix: usize, key: P, dist: T, code: u8, stop_at_opaque: bool) {
        let k = self.k;
        let base = pix * k;
        // The pixel's slots, sliced once (one bounds check each, none in the shifting loop).
        let keys = &mut self.keys[base..base + k];
        let dists = &mut self.dists[base..base + k];
        let edges = &mut self.edges[base..base + k];
        // A full list loses its last entry (it orders after `key`).
        let n = (self.counts[pix] as usize + 1).min(k);
        let mut i = n - 1;
        while i > 0 && keys[i - 1] > key {
            keys[i] = keys[i - 1];
            dists[i] = dists[i - 1];
            edges[i] = edges[i - 1];
            i -= 1;
        }
        keys[i] = key;
        dists[i] = dist;
        edges[i] = code;
        if stop_at_opaque && decode_edge(code).1 {
            // Nothing behind the nearest inside fragment matters any more.
            self.counts[pix] = (i + 1) as u8;
            self.limits[pix] = key;
        } else {
            self.counts[pix] = n as u8;
            if n == k {
                self.limits[pix] = keys[k - 1];
            }
        }
    }
}

/// Depths of face `f` at consecutive pixel centres `(x0 + j, py)`, or +∞ where the face is
/// not a candidate (outside and at squared distance ≥ `blur`, or behind the camera), and the
/// signed squared distances to the face's boundary (negative inside) in `out_d`.
/// `out.len()` must be a multiple of `L`; values past the span are computed and ignored.
///
/// Branch-free and in fixed-width chunks on purpose: inside/outside and the nearest edge vary
/// from pixel to pixel (mispredicted branches cost more than evaluating all three edge
/// distances), and the fixed chunks let the compiler use SIMD lanes.
#[inline(always)]
fn row_depths<T: Real, const L: usize>(
    f: &FaceSetup<T>,
    fr: &FaceRows<T>,
    x0: T,
    py: T,
    blur: T,
    perspective: bool,
    out: RowOut<'_, T>,
) {
    // Barycentrics from each pixel's own centre, `gx·px + gy·py + g0` in the order of
    // `geometry::barycentric` (not stepped from the row's first pixel): the same bits as the
    // shaders compute, whatever column the row's span starts at and however many lanes run.
    let gy_py = [f.gy[0] * py, f.gy[1] * py, f.gy[2] * py];
    let inf = T::of(f64::INFINITY);
    let FaceRows { inv_z, tm, ab, a0_ab0 } = *fr;
    // Per edge e: t(x) = x·tm[e] + tc[e] along the edge, and the offsets of the pixel from
    // the edge's start.
    let mut tc = [T::ZERO; 3];
    let mut ay = [T::ZERO; 3];
    for e in 0..3 {
        ay[e] = py - f.v[e][1];
        tc[e] = (ay[e] * ab[e][1] - a0_ab0[e]) * f.inv_len2[e];
    }
    let mut j0 = 0usize;
    // Lane offsets as floats (exact small integers): `dx = j0 + l` without an int → float
    // conversion per lane.
    let lane: [T; L] = std::array::from_fn(|l| T::of(l as f64));
    let chunks = out.z.chunks_exact_mut(L).zip(out.d.chunks_exact_mut(L)).zip(out.code.chunks_exact_mut(L));
    for ((chunk, chunk_d), chunk_e) in chunks {
        // Fixed-size lanes (computed into arrays, then copied out) keep the loop vectorised.
        let mut zs = [T::ZERO; L];
        let mut ds = [T::ZERO; L];
        let mut es = [T::ZERO; L];
        for l in 0..L {
            let dx = T::of(j0 as f64) + lane[l];
            let px = x0 + dx;
            let b = [
                f.gx[0] * px + gy_py[0] + f.g0[0],
                f.gx[1] * px + gy_py[1] + f.g0[1],
                f.gx[2] * px + gy_py[2] + f.g0[2],
            ];
            let inside = is_inside(f, b);
            let mut d2 = inf;
            let mut edge = T::ZERO;
            for e in 0..3 {
                let t = (px * tm[e] + tc[e]).max_r(T::ZERO).min_r(T::ONE);
                let qx = px - f.v[e][0] - t * ab[e][0];
                let qy = ay[e] - t * ab[e][1];
                let de = qx * qx + qy * qy;
                // Selects, not branches (ties keep the lower edge).
                let nearer = de < d2;
                edge = if nearer { T::of(e as f64) } else { edge };
                d2 = if nearer { de } else { d2 };
            }
            let w = [b[0].max_r(T::ZERO), b[1].max_r(T::ZERO), b[2].max_r(T::ZERO)];
            let s = (w[0] + w[1] + w[2]).max_r(T::of(1e-5));
            let z = if perspective {
                s / (w[0] * inv_z[0] + w[1] * inv_z[1] + w[2] * inv_z[2])
            } else {
                (w[0] * f.z[0] + w[1] * f.z[1] + w[2] * f.z[2]) / s
            };
            let candidate = (inside | (d2 < blur)) & (z >= T::ZERO);
            zs[l] = if candidate { z } else { inf };
            ds[l] = if inside { -d2 } else { d2 };
            // The edge code (`decode_edge`) as a float lane: edge + 4 inside.
            es[l] = if inside { edge + T::of(4.0) } else { edge };
        }
        chunk.copy_from_slice(&zs);
        chunk_d.copy_from_slice(&ds);
        chunk_e.copy_from_slice(&es);
        j0 += L;
    }
}

/// How many faces ahead of the current one the band kernel prefetches a setup. The faces come
/// in depth order, so their setups are read from scattered addresses; asking for each one a
/// few faces early keeps the kernel from waiting on those loads. The exact distance matters
/// little.
const PREFETCH_AHEAD: usize = 8;

/// Pixels evaluated together by [`row_depths`] in the portable kernel (one SSE2 register of
/// f32; wider chunks would span two registers there).
const LANES: usize = 4;
/// Pixels evaluated together in the AVX2 kernel (one AVX register of f32: twice the portable
/// kernel's lanes per chunk).
#[cfg(target_arch = "x86_64")]
const WIDE_LANES: usize = 8;

/// Per-thread buffers reused across bands.
pub(crate) struct Scratch<T: Real> {
    /// Per pixel: packed (depth key, face id) entries, sorted front to back.
    lists: Vec<T::Packed>,
    /// What a newcomer's key must order before: the farthest entry of a full list (or, with
    /// `stop_at_opaque`, the inside entry that ends it); the none-key otherwise.
    limits: Vec<T::Packed>,
    /// All faces ordered by nearest corner depth (binning).
    order: Vec<Binned>,
    /// Candidate depths along one row of one face (+∞ for non-candidates).
    row_z: Vec<T>,
    /// Signed squared distances along the same row.
    row_d: Vec<T>,
    /// Edge codes along the same row (as floats, for the SIMD lanes).
    row_e: Vec<T>,
}

/// The row-independent terms of [`row_depths`] for one face, computed once per face and band.
#[derive(Clone, Copy)]
struct FaceRows<T> {
    inv_z: [T; 3],
    /// Edge e's x step of the segment parameter, `ab[e].x / |ab[e]|²`.
    tm: [T; 3],
    /// Edge vectors, corner e to corner e + 1.
    ab: [[T; 2]; 3],
    /// `v[e].x · ab[e].x`.
    a0_ab0: [T; 3],
}

impl<T: Real> FaceRows<T> {
    #[inline]
    fn new(f: &FaceSetup<T>) -> Self {
        let mut r = Self {
            inv_z: [T::ONE / f.z[0], T::ONE / f.z[1], T::ONE / f.z[2]],
            tm: [T::ZERO; 3],
            ab: [[T::ZERO; 2]; 3],
            a0_ab0: [T::ZERO; 3],
        };
        for e in 0..3 {
            let a = f.v[e];
            let c = f.v[(e + 1) % 3];
            r.ab[e] = [c[0] - a[0], c[1] - a[1]];
            r.tm[e] = r.ab[e][0] * f.inv_len2[e];
            r.a0_ab0[e] = a[0] * r.ab[e][0];
        }
        r
    }
}

/// The per-lane outputs of [`row_depths`].
struct RowOut<'a, T> {
    z: &'a mut [T],
    d: &'a mut [T],
    code: &'a mut [T],
}

impl<T: Real> Default for Scratch<T> {
    fn default() -> Self {
        Self {
            lists: Vec::new(),
            limits: Vec::new(),
            order: Vec::new(),
            row_z: Vec::new(),
            row_d: Vec::new(),
            row_e: Vec::new(),
        }
    }
}

/// The columns of each row of one face that can hold a candidate: the intersection of the
/// three half-planes "within the blur radius of the edge's line, on the triangle's side"
/// with the bbox, widened against rounding (the exact per-lane test follows). Each bound is
/// linear in the row centre `py`; precomputed per face so a row costs two
/// multiply-adds per edge and no branches.
struct RowSpans<T> {
    /// Per edge, `lo_m·py + lo_q` is a lower bound of the span's column centres (−∞-like
    /// for edges that bound from above).
    lo_m: [T; 3],
    lo_q: [T; 3],
    /// Likewise for upper bounds.
    hi_m: [T; 3],
    hi_q: [T; 3],
    /// Edges with no x dependence: the row passes iff `flat_m·py + flat_q ≥ 0`.
    flat: Option<[(T, T); 3]>,
    /// The bbox columns, clamped to the image.
    x_lo: i32,
    x_hi: i32,
}

impl<T: Real> RowSpans<T> {
    #[inline]
    fn new(f: &FaceSetup<T>, width: usize) -> Self {
        let far = T::of(1e9);
        let mut r = Self {
            lo_m: [T::ZERO; 3],
            lo_q: [-far; 3],
            hi_m: [T::ZERO; 3],
            hi_q: [far; 3],
            flat: None,
            x_lo: f.bbox[0].max(0),
            x_hi: f.bbox[1].min(width as i32 - 1),
        };
        // The bbox's farthest row centre bounds |py| (rows are non-negative).
        let py_max = T::of(f64::from(f.bbox[3]) + 0.5);
        for i in 0..3 {
            let (m, q) = (f.span_m[i], f.span_q[i]);
            if f.flat_edge[i] {
                let mut flat = r.flat.unwrap_or([(T::ZERO, T::ONE); 3]);
                flat[i] = (m, q);
                r.flat = Some(flat);
                continue;
            }
            // Rounding slack: 0.05 px plus the relative error of the bound (steep edges have
            // huge slopes; their bounds then lose all tightness rather than a true candidate).
            let slack = T::of(0.05) + T::of(1e-4) * (m.max_r(-m) * py_max + q.max_r(-q));
            if f.span_lower[i] {
                // Columns j with centre j + 0.5 ≥ x − slack: j ≥ x − 0.5 − slack.
                r.lo_m[i] = m;
                r.lo_q[i] = q - T::of(0.5) - slack;
            } else {
                // Columns j with centre j + 0.5 ≤ x + slack.
                r.hi_m[i] = m;
                r.hi_q[i] = q + slack - T::of(0.5);
            }
        }
        r
    }

    /// The inclusive columns of row centre `py`, if any.
    #[inline]
    fn at(&self, py: T) -> Option<(usize, usize)> {
        if let Some(flat) = &self.flat
            && flat.iter().any(|&(m, q)| m * py + q < T::ZERO)
        {
            return None;
        }
        let lo_f = (self.lo_m[0] * py + self.lo_q[0])
            .max_r(self.lo_m[1] * py + self.lo_q[1])
            .max_r(self.lo_m[2] * py + self.lo_q[2]);
        let hi_f = (self.hi_m[0] * py + self.hi_q[0])
            .min_r(self.hi_m[1] * py + self.hi_q[1])
            .min_r(self.hi_m[2] * py + self.hi_q[2]);
        let lo = self.x_lo.max(lo_f.floor_i32() + 1);
        let hi = self.x_hi.min(hi_f.floor_i32());
        (lo <= hi).then_some((lo as usize, hi as usize))
    }
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};

    use super::*;

    /// Every band of a random scene through `kernel` (ids, distances, edge codes, counts).
    type Band = (Vec<u32>, Vec<f32>, Vec<u8>, Vec<u8>);

    /// A band kernel's signature.
    type Kernel = fn(
        &[Option<FaceSetup<f32>>],
        &[(u64, u32)],
        usize,
        PixelParams,
        &mut [u32],
        HitsOut<'_, f32>,
        &mut Scratch<f32>,
    );

    fn run_bands(setups: &[Option<FaceSetup<f32>>], p: PixelParams, kernel: Kernel) -> Vec<Band> {
        let bins = bin_faces(setups, p.height, &mut Vec::new());
        let mut scratch = Scratch::default();
        (0..p.height.div_ceil(BAND_ROWS))
            .map(|band| {
                let rows = BAND_ROWS.min(p.height - band * BAND_ROWS);
                let n = rows * p.width;
                let (mut ids, mut dists, mut edges, mut counts) =
                    (vec![0; n * p.k], vec![0.0; n * p.k], vec![0; n * p.k], vec![0; n]);
                let list = &bins.faces[bins.offsets[band]..bins.offsets[band + 1]];
                let hits = HitsOut { dists: &mut dists, edges: &mut edges, counts: &mut counts };
                kernel(setups, list, band * BAND_ROWS, p, &mut ids, hits, &mut scratch);
                // Only the slots in use carry distances and edge codes.
                for (pix, &c) in counts.iter().enumerate() {
                    dists[pix * p.k + c as usize..(pix + 1) * p.k].fill(0.0);
                    edges[pix * p.k + c as usize..(pix + 1) * p.k].fill(0);
                }
                (ids, dists, edges, counts)
            })
            .collect()
    }

    /// Asserts that the dispatched kernel and the wide lane count compiled for the baseline
    /// ISA (what the AVX2 kernel runs, on CPUs without AVX2 too) give the portable kernel's
    /// bands bit for bit; returns those bands.
    fn assert_kernels_agree(setups: &[Option<FaceSetup<f32>>], p: PixelParams, case: &str) -> Vec<Band> {
        let portable = run_bands(setups, p, rasterize_band_lanes::<f32, LANES>);
        assert!(portable == run_bands(setups, p, rasterize_band::<f32>), "{case}: the kernels disagree");
        #[cfg(target_arch = "x86_64")]
        assert!(
            portable == run_bands(setups, p, rasterize_band_lanes::<f32, WIDE_LANES>),
            "{case}: the lane counts disagree"
        );
        portable
    }

    #[test]
    fn the_dispatched_kernel_gives_the_portable_kernels_fragments_bit_for_bit() {
        let (width, height) = (53, 37);
        for (seed, k, blur_px, stop_at_opaque) in
            [(1, 4, 2.0, false), (2, 8, 0.3, true), (3, 1, 0.0, false), (4, 6, 6.0, true)]
        {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            // Overlapping small and large triangles, some partly outside the image.
            let nf = 300;
            let verts: Vec<f32> = (0..nf * 3)
                .flat_map(|i| {
                    let size = if i / 3 % 5 == 0 { 30.0 } else { 4.0 };
                    let (cx, cy) = (rng.random_range(-5.0..58.0f32), rng.random_range(-5.0..42.0f32));
                    [cx + rng.random_range(-size..size), cy + rng.random_range(-size..size), rng.random_range(0.5..3.0)]
                })
                .collect();
            let faces: Vec<[u32; 3]> = (0..nf as u32).map(|f| [3 * f, 3 * f + 1, 3 * f + 2]).collect();
            let setups = setup_faces(&verts, &faces, blur_px, width, height);
            let p = PixelParams {
                width,
                height,
                k,
                blur_px: f64::from(blur_px),
                perspective: seed % 2 == 0,
                stop_at_opaque,
            };
            let portable = assert_kernels_agree(&setups, p, &format!("seed {seed}"));
            assert!(portable.iter().map(|b| b.3.iter().map(|&c| c as usize).sum::<usize>()).sum::<usize>() > 500);
        }
    }

    #[test]
    fn the_fragments_of_a_closed_mesh_do_not_depend_on_the_lane_count() {
        // Ellipsoids seen by an orthographic camera, as the benchmark renders them: outside
        // its face, a pixel's clipped barycentrics collapse onto a shared corner, so the faces
        // around that corner tie in depth up to the last bit, and their order in the K-list
        // follows the rounding of the barycentrics.
        let (sphere, tris) = crate::icosphere(3);
        let (mut verts, mut faces) = (Vec::new(), Vec::new());
        for (c, r) in [
            ([0.0, 0.1, 0.0], [0.45, 0.2, 0.2]),
            ([0.65, 0.42, 0.0], [0.14, 0.12, 0.11]),
            ([0.35, -0.35, 0.12], [0.06, 0.3, 0.06]),
        ] {
            let first = (verts.len() / 3) as u32;
            verts.extend(sphere.iter().flat_map(|v| (0..3).map(move |i| (c[i] + r[i] * f64::from(v[i])) as f32)));
            faces.extend(tris.iter().map(|t| t.map(|i| i + first)));
        }
        let n = verts.len() / 3;
        let world = candle_core::Tensor::from_vec(verts, (1, n, 3), &candle_core::Device::Cpu).unwrap();
        let eye = crate::Camera::orbit_eye(glam::DVec3::ZERO, 35.0, 15.0, 5.0);
        let cam = crate::Camera::look_at_orthographic(eye, glam::DVec3::ZERO, glam::DVec3::Y, 1.0, 512, 512);
        let screen: Vec<f32> =
            crate::Camera::project(&[cam], &world).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        let settings = crate::RasterSettings::for_sigma(512, 512, 8, 1e-5);
        let blur = (settings.blur_radius * settings.ndc2_to_px2()) as f32;
        let setups = setup_faces(&screen, &faces, blur, 512, 512);
        for stop_at_opaque in [false, true] {
            let p = PixelParams {
                width: 512,
                height: 512,
                k: 8,
                blur_px: f64::from(blur),
                perspective: false,
                stop_at_opaque,
            };
            assert_kernels_agree(&setups, p, &format!("stop_at_opaque {stop_at_opaque}"));
        }
    }
}
