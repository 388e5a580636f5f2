//! Foreground by co-segmentation of a collection's descriptors (spec §2.6, steps 2–5): the
//! salient mean descriptor splits cells into foreground and background candidates, each set
//! is clustered with k-means over the whole collection, and a cell is foreground when its
//! nearest foreground centroid is nearer than its nearest background one.

use serde::{Deserialize, Serialize};

use crate::cluster::kmeans::{KMeans, KMeansConfig};

/// Co-segmentation settings (the reference's constants by default).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CosegConfig {
    /// Cells at least this salient form the mean foreground descriptor (reference 0.1).
    pub saliency: f32,
    /// Cells whose normalised distance to that mean is below this are foreground
    /// candidates (reference 0.75).
    pub candidate: f32,
    /// With a saliency, foreground candidates must also be at least this salient (the
    /// threshold of the reference's rough masks, §2.4: 0.03). An addition: without it a
    /// background region that resembles the animal joins the foreground clusters.
    pub candidate_saliency: f32,
    /// The k-means of each of the two sets.
    pub kmeans: KMeansConfig,
}

impl Default for CosegConfig {
    fn default() -> Self {
        Self { saliency: 0.1, candidate: 0.75, candidate_saliency: 0.03, kmeans: KMeansConfig::default() }
    }
}

/// One image's descriptors on its cell grid.
#[derive(Clone, Copy, Debug)]
pub struct CellFeatures<'a> {
    /// Grid rows.
    pub h: usize,
    /// Grid columns.
    pub w: usize,
    /// Descriptor dimension.
    pub dim: usize,
    /// `[h · w · dim]` descriptors, cell-major (cell `i·w + j` at `[(i·w + j)·dim ..]`).
    pub cells: &'a [f32],
    /// `[h · w]` saliency in [0, 1], when the extractor gives one.
    pub saliency: Option<&'a [f32]>,
    /// `[h · w]` whether each cell lies inside the photo (`None`: all do). A grid over a
    /// crop padded past the photo's edge has cells of padding: they join no clustering and
    /// are background.
    pub in_frame: Option<&'a [bool]>,
}

impl CellFeatures<'_> {
    fn inside(&self, c: usize) -> bool {
        self.in_frame.is_none_or(|f| f[c])
    }
}

/// What co-segmentation finds for one image.
#[derive(Clone, Debug, PartialEq)]
pub struct CellForeground {
    /// `[h · w]` 1 for foreground cells, 0 for background.
    pub is_fg: Vec<f32>,
    /// `[h · w]` soft score `d_bg / (d_fg + d_bg)` in [0, 1] (½ at the decision boundary),
    /// for an edge-aware refinement.
    pub score: Vec<f32>,
}

fn d2(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// The saliency of each cell: the extractor's, or without one a centre prior (cells in the
/// middle half of the image count as salient), an assumption stated in the user guide.
fn salient(img: &CellFeatures<'_>, threshold: f32) -> Vec<bool> {
    match img.saliency {
        Some(s) => s.iter().map(|&v| v >= threshold).collect(),
        None => (0..img.h * img.w)
            .map(|c| {
                let (i, j) = (c / img.w, c % img.w);
                let (y, x) = ((i as f32 + 0.5) / img.h as f32, (j as f32 + 0.5) / img.w as f32);
                (0.25..0.75).contains(&x) && (0.25..0.75).contains(&y)
            })
            .collect(),
    }
}

/// Co-segments a collection. Images must share the descriptor dimension.
///
/// Returns the per-image foreground and the two clusterings (foreground, background).
pub fn cosegment(images: &[CellFeatures<'_>], cfg: &CosegConfig) -> (Vec<CellForeground>, KMeans, KMeans) {
    let dim = images.first().map_or(0, |i| i.dim);
    let mut mean = vec![0f64; dim];
    let mut count = 0usize;
    for img in images {
        for (c, s) in salient(img, cfg.saliency).into_iter().enumerate() {
            if s && img.inside(c) {
                for (m, &v) in mean.iter_mut().zip(&img.cells[c * dim..(c + 1) * dim]) {
                    *m += f64::from(v);
                }
                count += 1;
            }
        }
    }
    let mean: Vec<f32> = mean.iter().map(|&m| (m / count.max(1) as f64) as f32).collect();
    let (mut fg, mut bg) = (Vec::new(), Vec::new());
    for img in images {
        let d: Vec<f32> = img
            .cells
            .chunks(dim.max(1))
            .enumerate()
            .map(|(c, f)| if img.inside(c) { d2(f, &mean) } else { 0.0 })
            .collect();
        let max = d.iter().copied().fold(0f32, f32::max).max(1e-12);
        for (c, &dc) in d.iter().enumerate() {
            if !img.inside(c) {
                continue;
            }
            let salient = img.saliency.is_none_or(|s| s[c] >= cfg.candidate_saliency);
            let set = if dc / max < cfg.candidate && salient { &mut fg } else { &mut bg };
            set.extend_from_slice(&img.cells[c * dim..(c + 1) * dim]);
        }
    }
    let fg_km = KMeans::fit(&fg, dim, &cfg.kmeans);
    let bg_km = KMeans::fit(&bg, dim, &KMeansConfig { seed: cfg.kmeans.seed ^ 0xb9, ..cfg.kmeans.clone() });
    let out = images
        .iter()
        .map(|img| {
            let mut is_fg = Vec::with_capacity(img.h * img.w);
            let mut score = Vec::with_capacity(img.h * img.w);
            for (c, f) in img.cells.chunks(dim.max(1)).enumerate() {
                if !img.inside(c) {
                    is_fg.push(0.0);
                    score.push(0.0);
                    continue;
                }
                let df = if fg_km.k() > 0 { fg_km.assign(f).1 } else { f32::INFINITY };
                let db = if bg_km.k() > 0 { bg_km.assign(f).1 } else { f32::INFINITY };
                is_fg.push(if df < db { 1.0 } else { 0.0 });
                let s = match (df.is_finite(), db.is_finite()) {
                    (true, true) if df + db > 0.0 => db / (df + db),
                    (true, false) => 1.0,
                    (false, true) => 0.0,
                    _ => 0.5,
                };
                score.push(s);
            }
            CellForeground { is_fg, score }
        })
        .collect();
    (out, fg_km, bg_km)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Images whose centre square has "animal" descriptors (two parts) and whose border has
    /// varied background descriptors: co-segmentation recovers the square exactly.
    #[test]
    fn separates_a_salient_object_from_varied_background() {
        let (h, w, dim) = (16, 16, 8);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut data = Vec::new();
        let mut truth = Vec::new();
        let mut sal = Vec::new();
        for k in 0..4 {
            let mut cells = Vec::new();
            let mut t = Vec::new();
            let mut s = Vec::new();
            for i in 0..h {
                for j in 0..w {
                    let inside = (4 + k..12).contains(&i) && (3..12 - k).contains(&j);
                    let mut f = vec![0f32; dim];
                    if inside {
                        f[if j < 8 { 0 } else { 1 }] = 1.0;
                    } else {
                        f[2 + (i + j + k) % 6] = 1.0;
                    }
                    f.iter_mut().for_each(|v| *v += rng.random_range(-0.05..0.05));
                    cells.extend(f);
                    t.push(if inside { 1.0 } else { 0.0 });
                    s.push(if inside { 0.8 } else { 0.02 });
                }
            }
            data.push(cells);
            truth.push(t);
            sal.push(s);
        }
        let imgs: Vec<CellFeatures<'_>> = data
            .iter()
            .zip(&sal)
            .map(|(c, s)| CellFeatures { h, w, dim, cells: c, saliency: Some(s), in_frame: None })
            .collect();
        let (fg, _, _) = cosegment(&imgs, &CosegConfig::default());
        for (got, want) in fg.iter().zip(&truth) {
            assert_eq!(&got.is_fg, want);
            assert!(got.score.iter().zip(want).all(|(&s, &t)| (s > 0.5) == (t > 0.5)));
        }
    }
}
