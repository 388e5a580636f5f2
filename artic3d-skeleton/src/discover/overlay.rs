//! The overlay picture of a discovery: the reference mask (grey), its pixel skeleton (dark),
//! bones coloured by part cluster, joints as discs (the root red, leaves white-ringed).

use crate::discover::graph::Skeleton2d;

/// Distinct colours for part clusters.
pub const PART_PALETTE: [[u8; 3]; 12] = [
    [230, 25, 75],
    [60, 180, 75],
    [0, 130, 200],
    [245, 130, 48],
    [145, 30, 180],
    [70, 240, 240],
    [240, 50, 230],
    [210, 245, 60],
    [0, 128, 128],
    [170, 110, 40],
    [128, 0, 0],
    [0, 0, 128],
];

fn put(rgb: &mut [u8], w: usize, h: usize, x: i64, y: i64, c: [u8; 3]) {
    if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
        let i = (y as usize * w + x as usize) * 3;
        rgb[i..i + 3].copy_from_slice(&c);
    }
}

fn disc(rgb: &mut [u8], w: usize, h: usize, cx: f64, cy: f64, r: f64, c: [u8; 3]) {
    let ri = r.ceil() as i64;
    for dy in -ri..=ri {
        for dx in -ri..=ri {
            if ((dx * dx + dy * dy) as f64) <= r * r {
                put(rgb, w, h, cx as i64 + dx, cy as i64 + dy, c);
            }
        }
    }
}

/// RGB bytes (`width × height × 3`) of the overlay. `labels` are the reference mask's
/// labels; `bone_clusters[b]` colours bone `b` of the 2D skeleton (joint `b + 1`).
pub fn overlay_rgb(labels: &[u8], sk: &Skeleton2d, bone_clusters: &[usize]) -> Vec<u8> {
    let (w, h) = (sk.width, sk.height);
    let mut rgb: Vec<u8> = labels.iter().flat_map(|&l| if l > 0 { [200, 200, 200] } else { [40, 40, 40] }).collect();
    for &p in &sk.pixels {
        put(&mut rgb, w, h, (p % w) as i64, (p / w) as i64, [90, 90, 90]);
    }
    let thickness = (w.max(h) as f64 / 256.0).max(1.0);
    for (c, j) in sk.joints.iter().enumerate().skip(1) {
        let a = &sk.joints[j.parent];
        let colour = PART_PALETTE[bone_clusters.get(c - 1).copied().unwrap_or(c) % PART_PALETTE.len()];
        let steps = ((j.x as f64 - a.x as f64).hypot(j.y as f64 - a.y as f64)).ceil().max(1.0) as usize;
        for s in 0..=steps {
            let t = s as f64 / steps as f64;
            let (x, y) = (a.x as f64 + t * (j.x as f64 - a.x as f64), a.y as f64 + t * (j.y as f64 - a.y as f64));
            disc(&mut rgb, w, h, x, y, thickness, colour);
        }
    }
    let leaves = sk.leaves();
    for (k, j) in sk.joints.iter().enumerate() {
        let r = 2.5 * thickness;
        if leaves.contains(&k) {
            disc(&mut rgb, w, h, j.x as f64, j.y as f64, r + thickness, [255, 255, 255]);
        }
        disc(&mut rgb, w, h, j.x as f64, j.y as f64, r, if k == 0 { [255, 0, 0] } else { [255, 220, 0] });
    }
    rgb
}
