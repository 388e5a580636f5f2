//! Morphological thinning to a one-pixel-wide, 8-connected skeleton: the two-subiteration
//! parallel algorithm of Guo & Hall (1989) as formulated by Lam, Lee & Suen (1992), the one
//! `skimage.morphology.thin` implements (conditions G1, G2 and G3 / G3′).

/// Neighbour bits of a pixel: bit 0 = east, then counter-clockwise (NE, N, NW, W, SW, S, SE).
fn neighbours(img: &[bool], w: usize, h: usize, x: usize, y: usize) -> u8 {
    const OFFSETS: [(i64, i64); 8] = [(1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1), (0, 1), (1, 1)];
    let mut code = 0u8;
    for (bit, (dx, dy)) in OFFSETS.iter().enumerate() {
        let (nx, ny) = (x as i64 + dx, y as i64 + dy);
        if nx >= 0 && ny >= 0 && (nx as usize) < w && (ny as usize) < h && img[ny as usize * w + nx as usize] {
            code |= 1 << bit;
        }
    }
    code
}

fn bit(code: u8, i: usize) -> bool {
    code >> (i % 8) & 1 == 1
}

/// Whether a pixel with this neighbourhood is deleted in subiteration `second` (false: G3,
/// true: G3′).
fn deletable(code: u8, second: bool) -> bool {
    // G1: exactly one 4-connected "crossing".
    let crossings = (0..4).filter(|&k| !bit(code, 2 * k) && (bit(code, 2 * k + 1) || bit(code, 2 * k + 2))).count();
    if crossings != 1 {
        return false;
    }
    // G2: 2 ≤ min(n1, n2) ≤ 3.
    let n1 = (0..4).filter(|&k| bit(code, 2 * k + 1) || bit(code, 2 * k)).count();
    let n2 = (0..4).filter(|&k| bit(code, 2 * k + 1) || bit(code, 2 * k + 2)).count();
    if !(2..=3).contains(&n1.min(n2)) {
        return false;
    }
    // G3 / G3′.
    if second {
        !((bit(code, 5) || bit(code, 6) || !bit(code, 3)) && bit(code, 4))
    } else {
        !((bit(code, 1) || bit(code, 2) || !bit(code, 7)) && bit(code, 0))
    }
}

/// Thins a binary image (row-major, `true` = foreground) until nothing changes.
///
/// ```
/// use artic3d_skeleton::discover::thin;
/// // A 3-pixel-thick horizontal bar thins to a 1-pixel line.
/// let (w, h) = (9, 5);
/// let mut img = vec![false; w * h];
/// for y in 1..4 { for x in 1..8 { img[y * w + x] = true; } }
/// let t = thin(&img, w, h);
/// for x in 0..w { assert!((0..h).filter(|&y| t[y * w + x]).count() <= 1); }
/// assert!(t.iter().filter(|&&p| p).count() >= 5);
/// ```
pub fn thin(image: &[bool], width: usize, height: usize) -> Vec<bool> {
    assert_eq!(image.len(), width * height, "image size");
    let mut lut = [[false; 256]; 2];
    for code in 0..=255u8 {
        lut[0][code as usize] = deletable(code, false);
        lut[1][code as usize] = deletable(code, true);
    }
    let mut img = image.to_vec();
    // Only pixels on the current boundary can change; track candidates to stay near-linear.
    let mut active: Vec<usize> = (0..img.len()).filter(|&i| img[i]).collect();
    let mut delete = Vec::new();
    loop {
        let mut changed = false;
        for pass in lut.iter() {
            delete.clear();
            for &i in &active {
                if img[i] {
                    let code = neighbours(&img, width, height, i % width, i / width);
                    if pass[code as usize] {
                        delete.push(i);
                    }
                }
            }
            for &i in &delete {
                img[i] = false;
            }
            changed |= !delete.is_empty();
        }
        if !changed {
            break;
        }
        active.retain(|&i| img[i]);
    }
    img
}
