//! A drawn side-view fox (body, neck, head with snout and ears, four legs, a tapered tail)
//! with part labels, jittered per variant.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::degrade::{Binary, Tail};

/// One drawn part: a capsule (segment with radius) or an axis-aligned ellipse.
#[derive(Clone, Copy, Debug)]
enum Part {
    Capsule { a: (f64, f64), b: (f64, f64), r: f64 },
    Ellipse { c: (f64, f64), rx: f64, ry: f64 },
}

impl Part {
    /// Approximate signed distance (negative inside).
    fn sd(&self, x: f64, y: f64) -> f64 {
        match *self {
            Part::Capsule { a, b, r } => {
                let (dx, dy) = (b.0 - a.0, b.1 - a.1);
                let t = (((x - a.0) * dx + (y - a.1) * dy) / (dx * dx + dy * dy).max(1e-9)).clamp(0.0, 1.0);
                (x - a.0 - t * dx).hypot(y - a.1 - t * dy) - r
            }
            Part::Ellipse { c, rx, ry } => (((x - c.0) / rx).hypot((y - c.1) / ry) - 1.0) * rx.min(ry),
        }
    }
}

/// A drawn fox: its mask and tail (base, tip); [`relabel`] gives its part labels.
pub struct Fox {
    /// The mask.
    pub mask: Binary,
    /// Tail base and tip.
    pub tail: Tail,
}

/// The labelled parts of variant `v` (positions jittered by a few pixels).
fn parts(v: u64) -> (Vec<(u8, Part)>, Tail) {
    let mut rng = ChaCha8Rng::seed_from_u64(1000 + v);
    let mut j = |s: f64| rng.random_range(-s..s);
    let (fx, hx, legs) = (190.0 + j(5.0), 315.0 + j(5.0), 90.0 + j(6.0));
    let (tail_y, head_y) = (228.0 + j(8.0), 198.0 + j(6.0));
    let cap = |a, b, r| Part::Capsule { a, b, r };
    let mut p = vec![
        (1, Part::Ellipse { c: (256.0, 250.0), rx: 98.0, ry: 34.0 }),
        (2, cap((182.0, 236.0), (150.0, head_y + 5.0), 20.0)),
        (2, Part::Ellipse { c: (140.0, head_y), rx: 27.0, ry: 20.0 }),
        (2, cap((122.0, head_y + 6.0), (92.0, head_y + 15.0), 9.0)),
        (2, cap((130.0, head_y - 12.0), (128.0, head_y - 36.0), 5.0)),
        (2, cap((148.0, head_y - 14.0), (152.0, head_y - 36.0), 5.0)),
    ];
    for (label, x0, r) in [(3, fx, 8.0), (4, hx, 9.0)] {
        let (d1, d2) = (j(8.0), j(8.0));
        p.push((label, cap((x0, 268.0), (x0 - 6.0 + d1, 268.0 + legs), r)));
        p.push((label, cap((x0 + 18.0, 268.0), (x0 + 26.0 + d2, 266.0 + legs), r)));
    }
    let tail = [(345.0, 240.0), (382.0, tail_y), (420.0, tail_y - 2.0), (456.0, tail_y + 12.0)];
    for (k, r) in [13.0, 11.0, 8.0].into_iter().enumerate() {
        p.push((5, cap(tail[k], tail[k + 1], r)));
    }
    (p, (tail[0], tail[3]))
}

/// Variant `v` of the drawn fox on a 512² canvas.
pub fn fox(v: u64) -> Fox {
    let (w, h) = (512, 512);
    let (parts, tail) = parts(v);
    let mut fg = vec![false; w * h];
    for i in 0..w * h {
        let (x, y) = ((i % w) as f64, (i / w) as f64);
        fg[i] = parts.iter().any(|(_, p)| p.sd(x, y) < 0.0);
    }
    Fox { mask: Binary { width: w, height: h, fg }, tail }
}

/// Part labels (cluster + 1) for a possibly degraded mask of variant `fox_variant`: every
/// foreground pixel takes the label of the nearest drawn part (1 body, 2 head, 3 front legs,
/// 4 hind legs, 5 tail); 0 outside.
pub fn relabel(fox_variant: u64, m: &Binary) -> Vec<u8> {
    let (parts, _) = parts(fox_variant);
    (0..m.fg.len())
        .map(|i| {
            if !m.fg[i] {
                return 0;
            }
            let (x, y) = ((i % m.width) as f64, (i / m.width) as f64);
            parts.iter().map(|(l, p)| (*l, p.sd(x, y))).min_by(|a, b| a.1.total_cmp(&b.1)).map_or(1, |(l, _)| l)
        })
        .collect()
}
