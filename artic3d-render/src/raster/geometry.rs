//! Per-face setup and per-pixel evaluation shared by the rasterizer and the shaders.
//!
//! Everything here is in pixel units: a screen vertex is `(u, v, z)` with `u` to the right,
//! `v` down, pixel centres at `(j + 0.5, i + 0.5)`, and `z` the camera-frame depth.

use crate::real::Real;

/// Smallest |twice the signed area| (pixels²) of a face that is rasterized.
pub(crate) const MIN_AREA: f64 = 1e-10;
/// Smallest vertex depth of a face that is rasterized (faces behind the camera are skipped).
pub(crate) const MIN_DEPTH: f64 = 1e-8;

/// A face projected to the screen, with everything the inner loops need.
///
/// Laid out for the caches: `repr(C)` with the fields in the order the shaders read them
/// (the flags first, where `Option<FaceSetup>` keeps its tag, then the corners, barycentric
/// planes and edge lengths: all a shader's sample needs, in the first 84 bytes), and aligned
/// to a 64-byte cache line (f32: 192 bytes, 3 lines, of which a shader reads the first 2).
/// Faces are read in depth order (rasterizer) or pixel order (shaders), from scattered
/// addresses, so each cache line a record spans is a separate fetch; the compiler's own layout
/// (152 bytes, unaligned) would spread the fields a shader reads over 3–4 lines.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(64))]
pub(crate) struct FaceSetup<T> {
    /// Fill rule: whether a pixel centre exactly on the line opposite corner i (bᵢ = 0)
    /// belongs to this face. Of two faces sharing an edge exactly one owns it (the one whose
    /// outward normal points left, or up for horizontal edges), so meshes are watertight.
    pub owns: [bool; 3],
    pub span_lower: [bool; 3],
    /// Edge line i has no x dependence (a horizontal edge): the row test is
    /// `span_m[i]·py + span_q[i] ≥ 0`.
    pub flat_edge: [bool; 3],
    /// Screen positions of the three corners.
    pub v: [[T; 2]; 3],
    /// Barycentric `b_i(x, y) = gx[i]·x + gy[i]·y + g0[i]`; `(gx[i], gy[i])` is ∇ₚbᵢ.
    pub gx: [T; 3],
    pub gy: [T; 3],
    pub g0: [T; 3],
    /// 1 / |edge e|² for edge e from corner e to corner (e + 1) % 3.
    pub inv_len2: [T; 3],
    /// Depths of the three corners.
    pub z: [T; 3],
    /// Altitude of corner i above its opposite edge: `b_i · alt[i]` is the signed distance to
    /// the line of that edge (positive on the triangle's side).
    pub alt: [T; 3],
    /// Inclusive pixel bounds `[x0, x1, y0, y1]` of the bbox grown by the blur radius.
    pub bbox: [i32; 4],
    /// Smallest corner depth (a lower bound of the interpolated depth).
    pub zmin: T,
    /// Row spans: where edge line i bounds x, the candidate columns of row `py` satisfy
    /// `x ≥ span_m[i]·py + span_q[i]` (`span_lower[i]`) or `x ≤ …`; lines with no x term get
    /// `span_m = 0` and a constant bound (±∞ when always or never satisfied).
    pub span_m: [T; 3],
    pub span_q: [T; 3],
}

// The layout the doc comment above describes: three cache lines, the option's tag in a niche.
const _: () = assert!(size_of::<Option<FaceSetup<f32>>>() == 192);

/// Builds the setup of one face, or `None` if it is degenerate, behind the camera or entirely
/// outside the image.
#[inline]
pub(crate) fn setup_face<T: Real>(p: [[T; 3]; 3], blur_px: T, width: usize, height: usize) -> Option<FaceSetup<T>> {
    let min_depth = T::of(MIN_DEPTH);
    if p[0][2] < min_depth || p[1][2] < min_depth || p[2][2] < min_depth {
        return None;
    }
    let v = [[p[0][0], p[0][1]], [p[1][0], p[1][1]], [p[2][0], p[2][1]]];
    let area = cross(sub(v[1], v[0]), sub(v[2], v[0]));
    let abs_area = if area < T::ZERO { -area } else { area };
    if !(abs_area.f64() > MIN_AREA) {
        return None;
    }
    let inv = T::ONE / area;
    let mut gx = [T::ZERO; 3];
    let mut gy = [T::ZERO; 3];
    let mut g0 = [T::ZERO; 3];
    let mut alt = [T::ZERO; 3];
    let mut inv_len2 = [T::ZERO; 3];
    for e in 0..3 {
        let d = sub(v[(e + 1) % 3], v[e]);
        inv_len2[e] = T::ONE / (d[0] * d[0] + d[1] * d[1]);
    }
    for i in 0..3 {
        let a = v[(i + 1) % 3];
        let b = v[(i + 2) % 3];
        // b_i = cross(a - p, b - p) / area, linear in p.
        gx[i] = (a[1] - b[1]) * inv;
        gy[i] = (b[0] - a[0]) * inv;
        g0[i] = (a[0] * b[1] - a[1] * b[0]) * inv;
        let e = sub(b, a);
        alt[i] = abs_area / (e[0] * e[0] + e[1] * e[1]).sqrt();
    }
    let r = blur_px.sqrt();
    let xmin = v[0][0].min_r(v[1][0]).min_r(v[2][0]) - r;
    let xmax = v[0][0].max_r(v[1][0]).max_r(v[2][0]) + r;
    let ymin = v[0][1].min_r(v[1][1]).min_r(v[2][1]) - r;
    let ymax = v[0][1].max_r(v[1][1]).max_r(v[2][1]) + r;
    // Pixel j has its centre at j + 0.5.
    let x0 = (floor_index(xmin - T::of(0.5)) + 1).max(0);
    let x1 = floor_index(xmax - T::of(0.5)).min(width as i64 - 1);
    let y0 = (floor_index(ymin - T::of(0.5)) + 1).max(0);
    let y1 = floor_index(ymax - T::of(0.5)).min(height as i64 - 1);
    if x0 > x1 || y0 > y1 {
        return None;
    }
    // Signed distance to edge line i at (x, y) is alt_i·(gx_i·x + gy_i·y + g0_i); a candidate
    // needs it ≥ −r, i.e. gx_i·x ≥ −(gy_i·y + g0_i + r/alt_i).
    let mut span_m = [T::ZERO; 3];
    let mut span_q = [T::ZERO; 3];
    let mut span_lower = [true; 3];
    for i in 0..3 {
        let c0 = g0[i] + r / alt[i];
        if gx[i].f64().abs() > 1e-12 {
            span_m[i] = -gy[i] / gx[i];
            span_q[i] = -c0 / gx[i];
            span_lower[i] = gx[i] > T::ZERO;
        } else {
            // No x dependence: the row passes iff gy·y + c0 ≥ 0; encode as x ≥ ∓∞ through
            // the slope term (handled in the kernel by `span_m = gy`, `span_q = c0`).
            span_m[i] = gy[i];
            span_q[i] = c0;
            span_lower[i] = false;
        }
    }
    Some(FaceSetup {
        v,
        z: [p[0][2], p[1][2], p[2][2]],
        gx,
        gy,
        g0,
        alt,
        inv_len2,
        owns: [0, 1, 2].map(|i| gx[i] > T::ZERO || (gx[i] == T::ZERO && gy[i] > T::ZERO)),
        bbox: [x0 as i32, x1 as i32, y0 as i32, y1 as i32],
        zmin: p[0][2].min_r(p[1][2]).min_r(p[2][2]),
        span_m,
        span_q,
        span_lower,
        flat_edge: [0, 1, 2].map(|i| gx[i].f64().abs() <= 1e-12),
    })
}

/// `floor(x)` as an integer, saturating far outside any image (no libm call).
#[inline]
pub(crate) fn floor_index<T: Real>(x: T) -> i64 {
    let x = x.max_r(T::of(-1e9)).min_r(T::of(1e9)).f64();
    let i = x as i64;
    if (i as f64) > x { i - 1 } else { i }
}

#[inline]
pub(crate) fn sub<T: Real>(a: [T; 2], b: [T; 2]) -> [T; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

#[inline]
pub(crate) fn cross<T: Real>(a: [T; 2], b: [T; 2]) -> T {
    a[0] * b[1] - a[1] * b[0]
}

/// What one face looks like at one pixel centre.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Sample<T> {
    /// Unclipped screen-space barycentrics.
    pub b: [T; 3],
    /// Clipped barycentrics: max(b, 0) renormalised.
    pub bc: [T; 3],
    /// 1 / Σ max(bᵢ, 0) (the clip normaliser; Σ max(b,0) ≥ 1 always).
    pub inv_s: T,
    /// Whether the pixel centre is inside (bᵢ > 0, or bᵢ = 0 on an owned edge).
    pub inside: bool,
    /// Unsigned squared distance to the nearest edge, pixels².
    pub d2: T,
    /// The nearest edge: segment from corner `edge` to corner `(edge + 1) % 3`.
    pub edge: usize,
    /// Parameter of the nearest point on that edge, in [0, 1].
    pub t: T,
    /// The nearest point on that edge.
    pub q: [T; 2],
}

/// Barycentrics at a pixel centre.
#[inline]
pub(crate) fn barycentric<T: Real>(f: &FaceSetup<T>, px: T, py: T) -> [T; 3] {
    [
        f.gx[0] * px + f.gy[0] * py + f.g0[0],
        f.gx[1] * px + f.gy[1] * py + f.g0[1],
        f.gx[2] * px + f.gy[2] * py + f.g0[2],
    ]
}

/// The coverage test with the fill rule for centres exactly on an edge.
#[inline]
pub(crate) fn is_inside<T: Real>(f: &FaceSetup<T>, b: [T; 3]) -> bool {
    // Non-short-circuit `&`/`|`: branch-free, so it vectorises in the row evaluation.
    let ok = |i: usize| (b[i] > T::ZERO) | ((b[i] == T::ZERO) & f.owns[i]);
    ok(0) & ok(1) & ok(2)
}

/// Full evaluation of a face at a pixel centre (barycentrics, clip, edge distance).
#[inline]
pub(crate) fn sample<T: Real>(f: &FaceSetup<T>, px: T, py: T) -> Sample<T> {
    let b = barycentric(f, px, py);
    sample_with_bary(f, b, px, py)
}

/// [`sample`] when the rasterizer already found the fragment's signed squared distance `dist`
/// and its edge code ([`decode_edge`]): one segment instead of the nearest-edge search,
/// and none at all for an inside fragment: its `t` and `q` are then placeholders (the edge's
/// start), which the layered shader never reads (its occupancy is constant inside).
#[inline(always)]
pub(crate) fn sample_on_edge<T: Real>(f: &FaceSetup<T>, px: T, py: T, dist: T, code: u8) -> Sample<T> {
    let b = barycentric(f, px, py);
    let (bc, inv_s) = clip_barycentric(b);
    let (edge, inside) = decode_edge(code);
    if inside {
        return Sample { b, bc, inv_s, inside, d2: -dist, edge, t: T::ZERO, q: f.v[edge] };
    }
    let (_, t, q) = segment(f, edge, px, py);
    Sample { b, bc, inv_s, inside, d2: dist, edge, t, q }
}

/// Clipped barycentrics `max(b, 0)` renormalised, and the normaliser `1 / Σ max(bᵢ, 0)`.
#[inline]
fn clip_barycentric<T: Real>(b: [T; 3]) -> ([T; 3], T) {
    let w = [b[0].max_r(T::ZERO), b[1].max_r(T::ZERO), b[2].max_r(T::ZERO)];
    let s = (w[0] + w[1] + w[2]).max_r(T::of(1e-5));
    let inv_s = T::ONE / s;
    ([w[0] * inv_s, w[1] * inv_s, w[2] * inv_s], inv_s)
}

/// Clipped barycentrics `max(b, 0)` renormalised (as [`Sample::bc`]).
#[inline]
pub(crate) fn clipped_barycentric<T: Real>(b: [T; 3]) -> [T; 3] {
    clip_barycentric(b).0
}

/// Evaluation of a face at a pixel centre whose barycentrics `b` are known.
///
/// The nearest boundary point is found from the sign pattern of `b`, exactly: inside, it is
/// the foot of the perpendicular on the nearest edge line; outside one edge only, it lies on
/// that edge; outside two, on one of the two edges meeting at the remaining corner.
#[inline]
pub(crate) fn sample_with_bary<T: Real>(f: &FaceSetup<T>, b: [T; 3], px: T, py: T) -> Sample<T> {
    let inside = is_inside(f, b);
    let (bc, inv_s) = clip_barycentric(b);
    let (edge, (d2, t, q)) = nearest_edge(f, b, inside, px, py);
    Sample { b, bc, inv_s, inside, d2, edge, t, q }
}

/// The nearest edge of face `f` to a pixel centre with barycentrics `b`: its index and
/// [`segment`]'s (squared distance, parameter, nearest point).
#[inline]
pub(crate) fn nearest_edge<T: Real>(
    f: &FaceSetup<T>,
    b: [T; 3],
    inside: bool,
    px: T,
    py: T,
) -> (usize, (T, T, [T; 2])) {
    // Edge e runs from corner e to corner e + 1 and is opposite corner e + 2.
    if inside {
        let dl = [b[0] * f.alt[0], b[1] * f.alt[1], b[2] * f.alt[2]];
        let i = if dl[0] <= dl[1] && dl[0] <= dl[2] {
            0
        } else if dl[1] <= dl[2] {
            1
        } else {
            2
        };
        let e = (i + 1) % 3;
        (e, segment(f, e, px, py))
    } else {
        // bᵢ = 0 on an edge the face does not own counts as outside that edge (distance 0).
        let neg = [b[0] <= T::ZERO, b[1] <= T::ZERO, b[2] <= T::ZERO];
        match (neg[0] as u8) + (neg[1] as u8) + (neg[2] as u8) {
            1 => {
                let i = if neg[0] {
                    0
                } else if neg[1] {
                    1
                } else {
                    2
                };
                let e = (i + 1) % 3;
                (e, segment(f, e, px, py))
            }
            _ => {
                // Corner k is the only one on the positive side: edges k and k + 2 meet there.
                let k = if !neg[0] {
                    0
                } else if !neg[1] {
                    1
                } else {
                    2
                };
                let (e1, e2) = (k, (k + 2) % 3);
                let s1 = segment(f, e1, px, py);
                let s2 = segment(f, e2, px, py);
                if s1.0 <= s2.0 { (e1, s1) } else { (e2, s2) }
            }
        }
    }
}

/// Inside flag and nearest boundary point of face `f` at a pixel centre, without the
/// clipped barycentrics: `(inside, edge, (d², t, q))`.
#[inline]
pub(crate) fn edge_hit<T: Real>(f: &FaceSetup<T>, px: T, py: T) -> (bool, usize, (T, T, [T; 2])) {
    let b = barycentric(f, px, py);
    let inside = is_inside(f, b);
    let (edge, hit) = nearest_edge(f, b, inside, px, py);
    (inside, edge, hit)
}

/// Whether a pixel centre is inside face `f` and its squared distance to the boundary: what
/// the silhouette needs, without the clipped barycentrics.
#[inline]
pub(crate) fn inside_and_d2<T: Real>(f: &FaceSetup<T>, px: T, py: T) -> (bool, T) {
    let b = barycentric(f, px, py);
    let inside = is_inside(f, b);
    (inside, nearest_edge(f, b, inside, px, py).1.0)
}

/// Squared distance from `(px, py)` to edge `e`, the clamped parameter and the nearest point.
#[inline]
pub(crate) fn segment<T: Real>(f: &FaceSetup<T>, e: usize, px: T, py: T) -> (T, T, [T; 2]) {
    let a = f.v[e];
    let bb = f.v[(e + 1) % 3];
    let ab = sub(bb, a);
    let t = (((px - a[0]) * ab[0] + (py - a[1]) * ab[1]) * f.inv_len2[e]).max_r(T::ZERO).min_r(T::ONE);
    let q = [a[0] + t * ab[0], a[1] + t * ab[1]];
    let (dx, dy) = (px - q[0], py - q[1]);
    (dx * dx + dy * dy, t, q)
}

/// Depth at a sample from clipped barycentrics: affine (orthographic) or perspective-correct.
#[inline]
pub(crate) fn depth<T: Real>(f: &FaceSetup<T>, bc: [T; 3], perspective: bool) -> T {
    if perspective {
        let inv = bc[0] / f.z[0] + bc[1] / f.z[1] + bc[2] / f.z[2];
        T::ONE / inv
    } else {
        bc[0] * f.z[0] + bc[1] * f.z[1] + bc[2] * f.z[2]
    }
}

/// Adds `scale · ∂(d²)/∂(corner positions)` into `out[corner]`, for the squared distance
/// from `(px, py)` to its nearest point `q` at parameter `t` on edge `edge`.
#[inline]
pub(crate) fn add_d2_grad<T: Real>(edge: usize, t: T, q: [T; 2], px: T, py: T, scale: T, out: &mut [[T; 2]; 3]) {
    let dx = px - q[0];
    let dy = py - q[1];
    let two = T::of(2.0);
    let ka = -two * (T::ONE - t) * scale;
    let kb = -two * t * scale;
    let a = edge;
    let b = (edge + 1) % 3;
    out[a][0] += ka * dx;
    out[a][1] += ka * dy;
    out[b][0] += kb * dx;
    out[b][1] += kb * dy;
}

/// Adds the position gradient that flows through the clipped barycentrics.
///
/// `g_bc` is ∂L/∂b̂ (clipped barycentrics); applies the clip Jacobian and the identity
/// ∂bᵢ/∂vⱼ = −bⱼ∇ₚbᵢ.
#[inline]
pub(crate) fn add_bary_grad<T: Real>(f: &FaceSetup<T>, s: &Sample<T>, g_bc: [T; 3], out: &mut [[T; 2]; 3]) {
    let dot = g_bc[0] * s.bc[0] + g_bc[1] * s.bc[1] + g_bc[2] * s.bc[2];
    let mut hx = T::ZERO;
    let mut hy = T::ZERO;
    for k in 0..3 {
        if s.b[k] > T::ZERO {
            let gb = (g_bc[k] - dot) * s.inv_s;
            hx += gb * f.gx[k];
            hy += gb * f.gy[k];
        }
    }
    for j in 0..3 {
        out[j][0] -= s.b[j] * hx;
        out[j][1] -= s.b[j] * hy;
    }
}

/// The nearest edge `e` (from corner e to corner e + 1) and the inside flag of a fragment,
/// from its edge code `e + 4·inside`.
#[inline]
pub(crate) fn decode_edge(code: u8) -> (usize, bool) {
    ((code & 3) as usize, code & 4 != 0)
}
