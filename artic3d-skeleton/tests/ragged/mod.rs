//! Support for the ragged-mask tests: degradations ([`degrade`]), a drawn fox
//! ([`synth`]), the working crop discovery sees, and the quadruped shape check ([`shape`]).

pub mod degrade;
pub mod shape;
pub mod synth;

use artic3d_skeleton::discover::LabelMask;
use degrade::Binary;

/// Side of the square masks discovery works on (as `artic3d_core::discovery` cuts them).
pub const SIDE: usize = 512;

/// The optimiser's working crop of a mask, as `artic3d_core::discovery::crop_labels` cuts
/// it: a square of 1.25 × the box's longer side around the box centre, nearest-neighbour
/// resampled to [`SIDE`]². `labels` (cluster + 1 per pixel) default to 1 inside.
pub fn crop(name: &str, m: &Binary, labels: Option<&[u8]>) -> LabelMask {
    let (w, h) = (m.width, m.height);
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for i in (0..w * h).filter(|&i| m.fg[i]) {
        let (x, y) = (i % w, i / w);
        (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
    }
    if x0 == usize::MAX {
        return LabelMask { name: name.into(), width: SIDE, height: SIDE, labels: vec![0; SIDE * SIDE] };
    }
    let (cx, cy) = ((x0 + x1 + 1) as f64 / 2.0, (y0 + y1 + 1) as f64 / 2.0);
    let side = ((x1 + 1 - x0).max(y1 + 1 - y0) as f64 * 1.25).max(8.0);
    let (ox, oy, step) = (cx - side / 2.0, cy - side / 2.0, side / SIDE as f64);
    let mut out = vec![0u8; SIDE * SIDE];
    for i in 0..SIDE {
        let sy = (oy + (i as f64 + 0.5) * step).floor();
        for j in 0..SIDE {
            let sx = (ox + (j as f64 + 0.5) * step).floor();
            if sx >= 0.0 && sy >= 0.0 && (sx as usize) < w && (sy as usize) < h {
                let k = sy as usize * w + sx as usize;
                if m.fg[k] {
                    out[i * SIDE + j] = labels.map_or(1, |l| l[k].max(1));
                }
            }
        }
    }
    LabelMask { name: name.into(), width: SIDE, height: SIDE, labels: out }
}
