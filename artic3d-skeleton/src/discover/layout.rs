//! Per-image layout statistics (spec §3 steps 1–5): largest component, cluster centroid
//! offsets, the anchor cluster, head direction, left/right normalisation and the initial
//! azimuth ranking. Without part clusters the facing cannot be told (every image keeps
//! facing +1) and the horizontal spread is the mask's aspect, std(x)/std(y).

use serde::{Deserialize, Serialize};

use crate::discover::mask::LabelMask;

/// Layout of one image.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImageLayout {
    /// Image name.
    pub name: String,
    /// Foreground pixels of the largest component.
    pub area: usize,
    /// Whether the component touches the image border (truncated).
    pub touches_border: bool,
    /// +1, or −1 when the image was mirrored to face the common direction.
    pub facing: f64,
    /// Horizontal spread (after flipping): larger = more side-on.
    pub spread: f64,
    /// Initial azimuth (radians): facing · rank/(N − 1) · π/2.
    pub azimuth: f64,
}

/// Per-image statistics, plus each image's largest component after left/right normalisation.
pub(crate) struct Layouts {
    pub layouts: Vec<ImageLayout>,
    pub normalised: Vec<LabelMask>,
}

fn centroid(pixels: impl Iterator<Item = (usize, usize)>) -> Option<(f64, f64)> {
    let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
    for (x, y) in pixels {
        sx += x as f64;
        sy += y as f64;
        n += 1;
    }
    (n > 0).then(|| (sx / n as f64, sy / n as f64))
}

pub(crate) fn layouts(masks: &[LabelMask], clusters: bool) -> Layouts {
    let comps: Vec<(LabelMask, usize)> = masks.iter().map(LabelMask::largest_component).collect();
    let n = masks.len();
    let pix = |m: &LabelMask, label: Option<u8>| -> Vec<(usize, usize)> {
        (0..m.labels.len())
            .filter(|&i| m.labels[i] > 0 && label.is_none_or(|l| m.labels[i] == l))
            .map(|i| (i % m.width, i / m.width))
            .collect()
    };
    let centres: Vec<(f64, f64)> =
        comps.iter().map(|(m, _)| centroid(pix(m, None).into_iter()).unwrap_or((0.0, 0.0))).collect();
    let mut facing = vec![1.0; n];
    let mut dx = vec![Vec::new(); n];
    if clusters {
        let k = comps.iter().flat_map(|(m, _)| m.labels.iter().copied()).max().unwrap_or(0) as usize;
        let mut present = vec![true; k];
        let mut dy = vec![vec![0.0; k]; n];
        for (i, (m, _)) in comps.iter().enumerate() {
            dx[i] = vec![0.0; k];
            for j in 0..k {
                match centroid(pix(m, Some(j as u8 + 1)).into_iter()) {
                    Some((x, y)) => {
                        dx[i][j] = x - centres[i].0;
                        dy[i][j] = y - centres[i].1;
                    }
                    None => present[j] = false,
                }
            }
        }
        let anchor = (0..k).max_by(|&a, &b| {
            let s = |j: usize| if present[j] { dx.iter().map(|d| d[j].abs()).sum::<f64>() / n as f64 } else { 0.0 };
            s(a).total_cmp(&s(b))
        });
        if let Some(a) = anchor {
            let head = dy.iter().map(|d| d[a]).sum::<f64>() / (n as f64) < 0.0;
            for i in 0..n {
                if (head && dx[i][a] < 0.0) || (!head && dx[i][a] > 0.0) {
                    facing[i] = -1.0;
                    for v in dx[i].iter_mut() {
                        *v = -*v;
                    }
                }
            }
        }
    }
    let spread: Vec<f64> = comps
        .iter()
        .enumerate()
        .map(|(i, (m, _))| {
            if clusters && !dx[i].is_empty() {
                dx[i].iter().map(|v| v.abs()).sum::<f64>() / dx[i].len() as f64
            } else {
                let p = pix(m, None);
                let (cx, cy) = centres[i];
                let vx = p.iter().map(|&(x, _)| (x as f64 - cx).powi(2)).sum::<f64>();
                let vy = p.iter().map(|&(_, y)| (y as f64 - cy).powi(2)).sum::<f64>();
                if vy > 0.0 { (vx / vy).sqrt() } else { 0.0 }
            }
        })
        .collect();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| spread[a].total_cmp(&spread[b]));
    let mut rank = vec![0usize; n];
    for (r, &i) in order.iter().enumerate() {
        rank[i] = r;
    }
    let layouts = (0..n)
        .map(|i| {
            let (m, area) = &comps[i];
            let touches_border = (0..m.labels.len()).any(|p| {
                let (x, y) = (p % m.width, p / m.width);
                m.labels[p] > 0 && (x == 0 || y == 0 || x + 1 == m.width || y + 1 == m.height)
            });
            let ramp = if n > 1 { rank[i] as f64 / (n - 1) as f64 } else { 1.0 };
            ImageLayout {
                name: m.name.clone(),
                area: *area,
                touches_border,
                facing: facing[i],
                spread: spread[i],
                azimuth: facing[i] * ramp * std::f64::consts::FRAC_PI_2,
            }
        })
        .collect();
    let normalised =
        comps.into_iter().enumerate().map(|(i, (m, _))| if facing[i] < 0.0 { m.flipped() } else { m }).collect();
    Layouts { layouts, normalised }
}
