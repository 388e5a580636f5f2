//! Deterministic mask degradations that imitate a segmenter's failures: a ragged outline,
//! fur bumps along the back, small holes, a clipped tail, and all of them together.

use std::collections::VecDeque;

use artic3d_skeleton::discover::{distance_transform, neighbours4};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A binary mask.
#[derive(Clone, Debug)]
pub struct Binary {
    /// Width.
    pub width: usize,
    /// Height.
    pub height: usize,
    /// Foreground, row-major.
    pub fg: Vec<bool>,
}

/// A tail as (base, tip) pixel positions.
pub type Tail = ((f64, f64), (f64, f64));

/// How a mask is degraded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Degradation {
    /// The mask as it is.
    None,
    /// The outline eroded or dilated by up to 4 px following a smooth noise field.
    BoundaryNoise,
    /// Half-discs of radius 3–8 px added on the top contour in the middle of the body.
    BackBumps,
    /// Small discs removed well inside the mask.
    Holes,
    /// The tail beyond the middle of its length removed.
    ClippedTail,
    /// All of the above.
    Combined,
}

impl Degradation {
    /// Every degradation, the undegraded mask first.
    pub const ALL: [Degradation; 6] = [
        Degradation::None,
        Degradation::BoundaryNoise,
        Degradation::BackBumps,
        Degradation::Holes,
        Degradation::ClippedTail,
        Degradation::Combined,
    ];

    /// A short name for tables.
    pub fn name(self) -> &'static str {
        match self {
            Degradation::None => "none",
            Degradation::BoundaryNoise => "boundary noise",
            Degradation::BackBumps => "back bumps",
            Degradation::Holes => "holes",
            Degradation::ClippedTail => "clipped tail",
            Degradation::Combined => "combined",
        }
    }
}

/// Applies `what` to a mask whose tail runs from `tail.0` (base) to `tail.1` (tip), in
/// pixels; `None` when the tail is not known (the tail is then left alone).
pub fn degrade(m: &Binary, what: Degradation, tail: Option<Tail>, seed: u64) -> Binary {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut m = m.clone();
    let all = what == Degradation::Combined;
    if (all || what == Degradation::ClippedTail)
        && let Some((base, tip)) = tail
    {
        m = clip_tail(&m, base, tip, 0.5);
    }
    if all || what == Degradation::BackBumps {
        m = back_bumps(&m, 4, &mut rng);
    }
    if all || what == Degradation::Holes {
        m = holes(&m, 5, &mut rng);
    }
    if all || what == Degradation::BoundaryNoise {
        m = boundary_noise(&m, 4.0, &mut rng);
    }
    m
}

/// A smooth noise field in [−1, 1]: value noise (smoothstep-interpolated random lattices)
/// of two octaves, 32 px and 8 px.
fn noise_field(w: usize, h: usize, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let mut out = vec![0.0; w * h];
    for (spacing, amp) in [(32usize, 0.7), (8, 0.3)] {
        let (gw, gh) = (w / spacing + 2, h / spacing + 2);
        let grid: Vec<f64> = (0..gw * gh).map(|_| rng.random_range(-1.0..1.0)).collect();
        let s = |t: f64| t * t * (3.0 - 2.0 * t);
        for y in 0..h {
            let (gy, fy) = (y / spacing, s((y % spacing) as f64 / spacing as f64));
            for x in 0..w {
                let (gx, fx) = (x / spacing, s((x % spacing) as f64 / spacing as f64));
                let g = |i: usize, j: usize| grid[j * gw + i];
                let top = g(gx, gy) * (1.0 - fx) + g(gx + 1, gy) * fx;
                let bot = g(gx, gy + 1) * (1.0 - fx) + g(gx + 1, gy + 1) * fx;
                out[y * w + x] += amp * (top * (1.0 - fy) + bot * fy);
            }
        }
    }
    out
}

/// The outline moved in or out by `noise · amplitude` px (signed distance plus a smooth field).
pub fn boundary_noise(m: &Binary, amplitude: f64, rng: &mut ChaCha8Rng) -> Binary {
    let (w, h) = (m.width, m.height);
    let inside = distance_transform(&m.fg, w, h);
    let bg: Vec<bool> = m.fg.iter().map(|f| !f).collect();
    let outside = distance_transform(&bg, w, h);
    let field = noise_field(w, h, rng);
    let fg = (0..w * h)
        .map(|i| {
            let sd = if m.fg[i] { f64::from(inside[i]) - 0.5 } else { -(f64::from(outside[i]) - 0.5) };
            sd + (amplitude * field[i]).clamp(-amplitude, amplitude) > 0.0
        })
        .collect();
    Binary { width: w, height: h, fg }
}

/// The foreground's bounding box (x0, y0, x1, y1), inclusive.
fn bbox(m: &Binary) -> Option<(usize, usize, usize, usize)> {
    let mut b: Option<(usize, usize, usize, usize)> = None;
    for i in (0..m.fg.len()).filter(|&i| m.fg[i]) {
        let (x, y) = (i % m.width, i / m.width);
        b = Some(b.map_or((x, y, x, y), |(a, c, d, e)| (a.min(x), c.min(y), d.max(x), e.max(y))));
    }
    b
}

/// `count` upper half-discs of radius 3–8 px centred on the top contour, in the middle half
/// of the mask's width (the back of a side view).
pub fn back_bumps(m: &Binary, count: usize, rng: &mut ChaCha8Rng) -> Binary {
    let mut out = m.clone();
    let Some((x0, _, x1, _)) = bbox(m) else { return out };
    let span = (x1 - x0) as f64;
    for _ in 0..count {
        let xc = (x0 as f64 + rng.random_range(0.25..0.75) * span) as usize;
        let r: f64 = rng.random_range(3.0..8.0);
        let Some(yc) = (0..m.height).find(|&y| m.fg[y * m.width + xc]) else { continue };
        let ri = r.ceil() as usize;
        for y in yc.saturating_sub(ri)..=yc {
            for x in xc.saturating_sub(ri)..(xc + ri + 1).min(m.width) {
                if (x as f64 - xc as f64).hypot(y as f64 - yc as f64) <= r {
                    out.fg[y * m.width + x] = true;
                }
            }
        }
    }
    out
}

/// `count` discs of radius 2–4 px removed around random pixels at least 4 px deeper inside
/// than the disc's radius.
pub fn holes(m: &Binary, count: usize, rng: &mut ChaCha8Rng) -> Binary {
    let (w, h) = (m.width, m.height);
    let dist = distance_transform(&m.fg, w, h);
    let mut out = m.clone();
    for _ in 0..count {
        let r: f64 = rng.random_range(2.0..4.0);
        let deep: Vec<usize> = (0..w * h).filter(|&i| f64::from(dist[i]) >= r + 4.0).collect();
        if deep.is_empty() {
            return out;
        }
        let c = deep[rng.random_range(0..deep.len())];
        let (cx, cy) = ((c % w) as f64, (c / w) as f64);
        for i in 0..w * h {
            if ((i % w) as f64 - cx).hypot((i / w) as f64 - cy) <= r {
                out.fg[i] = false;
            }
        }
    }
    out
}

/// The foreground pixel nearest `p`, if one lies within 8 px.
fn snap(m: &Binary, p: (f64, f64)) -> Option<usize> {
    (0..m.fg.len())
        .filter(|&i| m.fg[i])
        .map(|i| (i, ((i % m.width) as f64 - p.0).hypot((i / m.width) as f64 - p.1)))
        .filter(|&(_, d)| d <= 8.0)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i)
}

/// The tail beyond `keep` of its length removed: every pixel whose geodesic distance (inside
/// the mask) from the tip is under `1 − keep` of the tip's geodesic distance to the base.
pub fn clip_tail(m: &Binary, base: (f64, f64), tip: (f64, f64), keep: f64) -> Binary {
    let (Some(b), Some(t)) = (snap(m, base), snap(m, tip)) else { return m.clone() };
    let (w, h) = (m.width, m.height);
    let mut geo = vec![u32::MAX; w * h];
    geo[t] = 0;
    let mut queue = VecDeque::from([t]);
    while let Some(i) = queue.pop_front() {
        for j in neighbours4(i, w, h) {
            if m.fg[j] && geo[j] == u32::MAX {
                geo[j] = geo[i] + 1;
                queue.push_back(j);
            }
        }
    }
    if geo[b] == u32::MAX {
        return m.clone();
    }
    let cut = (1.0 - keep) * f64::from(geo[b]);
    let fg = (0..w * h).map(|i| m.fg[i] && f64::from(geo[i]) >= cut).collect();
    Binary { width: w, height: h, fg }
}
