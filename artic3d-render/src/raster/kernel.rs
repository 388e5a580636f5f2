//! The CPU rasterization kernel: face setup, binning into row bands, and K-nearest
//! fragment lists per pixel. Output: face ids (`EMPTY` padding) and, per fragment, the signed
//! distance and nearest-edge code the row kernel found (the shaders reuse them).

use rayon::prelude::*;

use super::Cached;
use super::geometry::{FaceSetup, barycentric, is_inside, setup_face};
use crate::pool::Recycled;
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

/// Per-fragment outputs of one mesh besides the ids, in the ids' `[H, W, K]` layout.
pub(crate) struct HitsOut<'a, T> {
    /// Signed squared distance to the face's boundary in pixels², negative inside.
    pub dists: &'a mut [T],
    /// Edge code ([`decode_edge`]) of the boundary point nearest to the pixel centre.
    pub edges: &'a mut [u8],
}

/// The nearest edge `e` (from corner e to corner e + 1) and the inside flag of a fragment,
/// from its edge code `e + 4·inside`.
#[inline]
pub(crate) fn decode_edge(code: u8) -> (usize, bool) {
    ((code & 3) as usize, code & 4 != 0)
}

/// Rasterizes one mesh into `out` (`[H, W, K]` face ids; every entry is written, unused
/// slots with `EMPTY`) and `hits` (each fragment's signed distance and nearest edge; unused
/// slots keep whatever they held).
pub(crate) fn rasterize_mesh<T: Cached>(
    setups: &[Option<FaceSetup<T>>],
    p: PixelParams,
    out: &mut [u32],
    hits: HitsOut<'_, T>,
) {
    let bins = bin_faces(setups, p.height);
    let band_len = BAND_ROWS * p.width * p.k;
    let bands = out
        .par_chunks_mut(band_len)
        .zip(hits.dists.par_chunks_mut(band_len))
        .zip(hits.edges.par_chunks_mut(band_len))
        .enumerate();
    // Scratch from the pool: its K-lists are already mapped (no page faults per call).
    bands.for_each_init(
        || T::scratch_pool().take(Scratch::default),
        |scratch, (band, ((ids, dists), edges))| {
            // Nearest faces first: their fragments fill the K-lists early, and farther faces are
            // then rejected per row before any per-pixel work.
            let mut order = std::mem::take(&mut scratch.order);
            order.clear();
            order.extend(
                bins.faces[bins.offsets[band]..bins.offsets[band + 1]]
                    .iter()
                    .filter_map(|&id| setups[id as usize].as_ref().map(|f| ((f.zmin + T::ZERO).order_key(), id))),
            );
            order.sort_unstable();
            rasterize_band(setups, &order, band * BAND_ROWS, p, ids, HitsOut { dists, edges }, scratch);
            scratch.order = order;
        },
    );
}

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
    let k = p.k;
    let rows = ids.len() / (p.width * k);
    // Candidate lists per pixel: appended while not full, then a max-heap whose root (the
    // farthest entry) a nearer candidate replaces; sorted once at the end of the band. Stale
    // list entries are never read (`counts`).
    scratch.lists.resize(ids.len(), T::Packed::NONE);
    scratch.list_d.resize(ids.len(), Hit { d: T::ZERO, code: 0 });
    scratch.counts.clear();
    scratch.counts.resize(rows * p.width, 0);
    scratch.limits.clear();
    // NONE orders before every non-candidate (NONE | id, id > 0) and after every real
    // candidate.
    scratch.limits.resize(rows * p.width, T::Packed::NONE);
    // With `stop_at_opaque`: the key of the nearest inside fragment so far (NONE: none yet).
    scratch.opaque.clear();
    if p.stop_at_opaque {
        scratch.opaque.resize(rows * p.width, T::Packed::NONE);
    }
    scratch.row_z.resize(p.width + LANES, T::ZERO);
    scratch.row_d.resize(p.width + LANES, T::ZERO);
    scratch.row_e.resize(p.width + LANES, T::ZERO);
    let Scratch { lists, list_d, counts, limits, opaque, row_z, row_d, row_e, .. } = scratch;
    let blur = T::of(p.blur_px);
    let y_end = y_start + rows - 1;
    for &(zmin_key, id) in list {
        let Some(f) = setups[id as usize].as_ref() else { continue };
        let ya = (f.bbox[2] as usize).max(y_start);
        let yb = (f.bbox[3] as usize).min(y_end);
        let face_rows = FaceRows::new(f);
        // Narrow faces: one lane chunk covers the bbox row, and the exact per-lane test is
        // cheaper than the span computation (2–3 % of the rasterizer at 20k faces).
        let narrow = f.bbox[1] - f.bbox[0] < LANES as i32;
        for y in ya..=yb {
            let py = T::of(y as f64 + 0.5);
            let span = if narrow { Some((f.bbox[0] as usize, f.bbox[1] as usize)) } else { row_span(f, py, p.width) };
            let Some((xa, xb)) = span else { continue };
            let row = (y - y_start) * p.width;
            let n = xb - xa + 1;
            // Skip rows where every pixel's list is full of nearer fragments.
            let nearest = T::Packed::pack(zmin_key, 0);
            if limits[row + xa..=row + xb].iter().all(|l| *l < nearest) {
                continue;
            }
            let lanes = n.div_ceil(LANES) * LANES;
            let row_out = RowOut { z: &mut row_z[..lanes], d: &mut row_d[..lanes], code: &mut row_e[..lanes] };
            row_depths(f, &face_rows, T::of(xa as f64 + 0.5), py, blur, p.perspective, row_out);
            for (j, ((&z, &d), &code)) in row_z[..n].iter().zip(&row_d[..n]).zip(&row_e[..n]).enumerate() {
                let pix = row + xa + j;
                // `+ 0` turns a −0.0 into +0.0, whose key orders correctly; +∞ marks
                // non-candidates and orders after every finite depth.
                let key = if z < T::of(f64::INFINITY) {
                    T::Packed::pack((z + T::ZERO).order_key(), id)
                } else {
                    T::Packed::none_with(id)
                };
                // Non-candidates carry the none-key; a full list whose farthest entry orders
                // before the candidate (depth, then face id) cannot take it.
                if key < limits[pix] {
                    let slots = pix * k..(pix + 1) * k;
                    let hit = Hit { d, code: code.f64() as u8 };
                    push(&mut lists[slots.clone()], &mut list_d[slots], &mut counts[pix], &mut limits[pix], key, hit);
                    if p.stop_at_opaque {
                        // Nothing behind the nearest inside fragment matters any more.
                        if decode_edge(hit.code).1 && key < opaque[pix] {
                            opaque[pix] = key;
                        }
                        limits[pix] = limits[pix].min(opaque[pix]);
                    }
                }
            }
        }
    }
    let mut sorted = Vec::with_capacity(k);
    for (pix, &n) in counts.iter().enumerate() {
        let out = &mut ids[pix * k..(pix + 1) * k];
        let out_d = &mut hits.dists[pix * k..(pix + 1) * k];
        let out_e = &mut hits.edges[pix * k..(pix + 1) * k];
        let n = n as usize;
        sorted.clear();
        if n > 0 {
            sorted
                .extend(lists[pix * k..pix * k + n].iter().copied().zip(list_d[pix * k..pix * k + n].iter().copied()));
            // Keys are unique (they hold the face id), so the order is total.
            sorted.sort_unstable_by_key(|e| e.0);
            if p.stop_at_opaque {
                // Entries pushed before a nearer inside fragment arrived are dropped here.
                if let Some(first) = sorted.iter().position(|e| decode_edge(e.1.code).1) {
                    sorted.truncate(first + 1);
                }
            }
            for (j, e) in sorted.iter().enumerate() {
                out[j] = e.0.id();
                out_d[j] = e.1.d;
                out_e[j] = e.1.code;
            }
        }
        let n = sorted.len();
        // Unused slots: only the id is written (shaders never read past an EMPTY id).
        out[n..].fill(EMPTY);
    }
}

/// Depths of face `f` at consecutive pixel centres `(x0 + j, py)`, or +∞ where the face is
/// not a candidate (outside and at squared distance ≥ `blur`, or behind the camera), and the
/// signed squared distances to the face's boundary (negative inside) in `out_d`.
/// `out.len()` must be a multiple of [`LANES`]; values past the span are computed and ignored.
///
/// Branch-free and in fixed-width chunks on purpose: inside/outside and the nearest edge vary
/// from pixel to pixel (mispredicted branches cost more than evaluating all three edge
/// distances), and the fixed chunks let the compiler use SIMD lanes.
#[inline]
fn row_depths<T: Real>(
    f: &FaceSetup<T>,
    fr: &FaceRows<T>,
    x0: T,
    py: T,
    blur: T,
    perspective: bool,
    out: RowOut<'_, T>,
) {
    let b0 = barycentric(f, x0, py);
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
    let lane: [T; LANES] = std::array::from_fn(|l| T::of(l as f64));
    let chunks = out.z.chunks_exact_mut(LANES).zip(out.d.chunks_exact_mut(LANES)).zip(out.code.chunks_exact_mut(LANES));
    for ((chunk, chunk_d), chunk_e) in chunks {
        // Fixed-size lanes (computed into arrays, then copied out) keep the loop vectorised.
        let mut zs = [T::ZERO; LANES];
        let mut ds = [T::ZERO; LANES];
        let mut es = [T::ZERO; LANES];
        for l in 0..LANES {
            let dx = T::of(j0 as f64) + lane[l];
            let px = x0 + dx;
            let b = [b0[0] + f.gx[0] * dx, b0[1] + f.gx[1] * dx, b0[2] + f.gx[2] * dx];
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
        j0 += LANES;
    }
}

/// Pixels evaluated together by [`row_depths`].
const LANES: usize = 4;

/// Per-thread buffers reused across bands.
pub(crate) struct Scratch<T: Real> {
    /// Per pixel: packed (depth key, face id) entries; a max-heap once full.
    lists: Vec<T::Packed>,
    /// The distance and nearest edge of each list entry (moved along with it).
    list_d: Vec<Hit<T>>,
    counts: Vec<u8>,
    /// The farthest entry of a full list (the none-key while not full).
    limits: Vec<T::Packed>,
    /// The nearest inside entry of each list (with `stop_at_opaque`).
    opaque: Vec<T::Packed>,
    /// The band's faces ordered by nearest corner depth.
    order: Vec<(u64, u32)>,
    /// Candidate depths along one row of one face (+∞ for non-candidates).
    row_z: Vec<T>,
    /// Signed squared distances along the same row.
    row_d: Vec<T>,
    /// Edge codes along the same row (as floats, for the SIMD lanes).
    row_e: Vec<T>,
}

/// What a fragment carries besides its key: signed squared distance and edge code.
#[derive(Clone, Copy, Debug)]
struct Hit<T> {
    d: T,
    code: u8,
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
            list_d: Vec::new(),
            counts: Vec::new(),
            limits: Vec::new(),
            opaque: Vec::new(),
            order: Vec::new(),
            row_z: Vec::new(),
            row_d: Vec::new(),
            row_e: Vec::new(),
        }
    }
}

/// The inclusive pixel columns of row `py` that can hold a candidate of face `f`: the
/// intersection of the three half-planes "within `radius` of the edge's line, on the
/// triangle's side" with the bbox, widened by one pixel against rounding (the exact test
/// follows).
#[inline]
fn row_span<T: Real>(f: &FaceSetup<T>, py: T, width: usize) -> Option<(usize, usize)> {
    let mut lo = f.bbox[0];
    let mut hi = f.bbox[1].min(width as i32 - 1);
    for i in 0..3 {
        let m = f.span_m[i] * py;
        let x = m + f.span_q[i];
        if f.flat_edge[i] {
            if x < T::ZERO {
                return None;
            }
            continue;
        }
        // Rounding slack: 0.05 px plus the relative error of the bound (steep edges have
        // huge slopes; their bounds then lose all tightness rather than a true candidate).
        let slack = T::of(0.05) + T::of(1e-4) * (m.max_r(-m) + f.span_q[i].max_r(-f.span_q[i]));
        if f.span_lower[i] {
            // Columns j with centre j + 0.5 ≥ x − slack.
            lo = lo.max((x - T::of(0.5) - slack).floor_i32() + 1);
        } else {
            // Columns j with centre j + 0.5 ≤ x + slack.
            hi = hi.min((x + slack - T::of(0.5)).floor_i32());
        }
    }
    let lo = lo.max(0);
    (lo <= hi).then_some((lo as usize, hi as usize))
}

/// Adds a candidate to a list of capacity `list.len()`. While not full, entries are
/// appended; when the list fills it becomes a max-heap, so the farthest entry is at the root
/// and a nearer candidate replaces it in O(log K). `limit` mirrors the root once full. The
/// caller has checked `key < limit`.
#[inline]
fn push<P: FragmentKey, T: Copy>(list: &mut [P], list_d: &mut [T], count: &mut u8, limit: &mut P, key: P, d: T) {
    let n = *count as usize;
    let k = list.len();
    if n < k {
        list[n] = key;
        list_d[n] = d;
        *count += 1;
        if n + 1 == k {
            for i in (0..k / 2).rev() {
                sift_down(list, list_d, i);
            }
            *limit = list[0];
        }
        return;
    }
    list[0] = key;
    list_d[0] = d;
    sift_down(list, list_d, 0);
    *limit = list[0];
}

/// Restores the max-heap order below `i`, moving each entry's distance along with it.
#[inline]
fn sift_down<P: FragmentKey, T: Copy>(heap: &mut [P], heap_d: &mut [T], mut i: usize) {
    let n = heap.len();
    loop {
        let l = 2 * i + 1;
        if l >= n {
            return;
        }
        let r = l + 1;
        let c = if r < n && heap[r] > heap[l] { r } else { l };
        if heap[c] <= heap[i] {
            return;
        }
        heap.swap(i, c);
        heap_d.swap(i, c);
        i = c;
    }
}
