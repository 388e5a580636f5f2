//! Lloyd's k-means with k-means++ seeding and restarts (the role faiss' `Kmeans` plays in the
//! reference: squared L2, `niter` iterations, `nredo` restarts keeping the lowest inertia,
//! at most `max_points_per_centroid · k` training points).

use rand::seq::index::sample;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// k-means settings (the reference's faiss values by default).
///
/// ```
/// let c = artic3d_diffusion::KMeansConfig::default();
/// assert_eq!((c.k, c.iters, c.restarts), (8, 300, 10));
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KMeansConfig {
    /// Number of clusters.
    pub k: usize,
    /// Most Lloyd iterations per restart (it stops earlier once no assignment changes).
    pub iters: usize,
    /// Restarts; the clustering with the lowest inertia is kept.
    pub restarts: usize,
    /// Training points are subsampled to at most this × `k` (faiss' default 256).
    pub max_points_per_centroid: usize,
    /// Seed of the subsampling and the seeding.
    pub seed: u64,
}

impl Default for KMeansConfig {
    fn default() -> Self {
        Self { k: 8, iters: 300, restarts: 10, max_points_per_centroid: 256, seed: 1234 }
    }
}

/// A fitted clustering.
#[derive(Clone, Debug, PartialEq)]
pub struct KMeans {
    /// Point dimension.
    pub dim: usize,
    /// `[k · dim]` centroids, row-major.
    pub centroids: Vec<f32>,
    /// Sum of squared distances of the training points to their centroids.
    pub inertia: f64,
}

fn d2(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

impl KMeans {
    /// Clusters `points` (`[n · dim]`, row-major). With fewer distinct points than `k` some
    /// centroids coincide; with no points the result has no centroids.
    pub fn fit(points: &[f32], dim: usize, cfg: &KMeansConfig) -> Self {
        let n = points.len().checked_div(dim).unwrap_or(0);
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        if n == 0 || cfg.k == 0 {
            return Self { dim, centroids: Vec::new(), inertia: 0.0 };
        }
        let cap = cfg.max_points_per_centroid.max(1) * cfg.k;
        let train: Vec<f32> = if n > cap {
            let mut idx = sample(&mut rng, n, cap).into_vec();
            idx.sort_unstable();
            idx.iter().flat_map(|&i| points[i * dim..(i + 1) * dim].iter().copied()).collect()
        } else {
            points.to_vec()
        };
        let m = train.len() / dim;
        let mut best: Option<Self> = None;
        for _ in 0..cfg.restarts.max(1) {
            let c = lloyd(&train, m, dim, cfg.k, cfg.iters, &mut rng);
            if best.as_ref().is_none_or(|b| c.inertia < b.inertia) {
                best = Some(c);
            }
        }
        best.unwrap_or(Self { dim, centroids: Vec::new(), inertia: 0.0 })
    }

    /// Number of clusters.
    pub fn k(&self) -> usize {
        self.centroids.len().checked_div(self.dim).unwrap_or(0)
    }

    /// Centroid `j`.
    pub fn centroid(&self, j: usize) -> &[f32] {
        &self.centroids[j * self.dim..(j + 1) * self.dim]
    }

    /// The nearest centroid of `point` and its squared distance (the first on ties).
    pub fn assign(&self, point: &[f32]) -> (usize, f32) {
        (0..self.k())
            .map(|j| (j, d2(point, self.centroid(j))))
            .fold((0, f32::INFINITY), |b, c| if c.1 < b.1 { c } else { b })
    }
}

/// One restart: k-means++ seeding, then Lloyd iterations until no assignment changes.
fn lloyd(x: &[f32], n: usize, dim: usize, k: usize, iters: usize, rng: &mut ChaCha8Rng) -> KMeans {
    let pt = |i: usize| &x[i * dim..(i + 1) * dim];
    let mut cent: Vec<f32> = pt(rng.random_range(0..n)).to_vec();
    let mut nearest: Vec<f32> = (0..n).map(|i| d2(pt(i), &cent[..dim])).collect();
    for _ in 1..k {
        let total: f64 = nearest.iter().map(|&d| f64::from(d)).sum();
        let pick = if total > 0.0 {
            let mut r = rng.random::<f64>() * total;
            let mut pick = n - 1;
            for (i, &d) in nearest.iter().enumerate() {
                r -= f64::from(d);
                if r <= 0.0 {
                    pick = i;
                    break;
                }
            }
            pick
        } else {
            rng.random_range(0..n)
        };
        let c = pt(pick).to_vec();
        for (i, d) in nearest.iter_mut().enumerate() {
            *d = d.min(d2(pt(i), &c));
        }
        cent.extend(c);
    }
    let mut model = KMeans { dim, centroids: cent, inertia: 0.0 };
    let mut labels = vec![usize::MAX; n];
    for _ in 0..iters.max(1) {
        let mut changed = false;
        let mut sums = vec![0f64; k * dim];
        let mut counts = vec![0usize; k];
        let mut inertia = 0f64;
        for i in 0..n {
            let (j, d) = model.assign(pt(i));
            if labels[i] != j {
                labels[i] = j;
                changed = true;
            }
            inertia += f64::from(d);
            counts[j] += 1;
            for (s, &v) in sums[j * dim..(j + 1) * dim].iter_mut().zip(pt(i)) {
                *s += f64::from(v);
            }
        }
        model.inertia = inertia;
        if !changed {
            break;
        }
        for j in 0..k {
            if counts[j] > 0 {
                for c in 0..dim {
                    model.centroids[j * dim + c] = (sums[j * dim + c] / counts[j] as f64) as f32;
                }
            } else {
                // An empty cluster takes a random point (faiss splits a large one; either
                // keeps k clusters alive).
                let p = pt(rng.random_range(0..n)).to_vec();
                model.centroids[j * dim..(j + 1) * dim].copy_from_slice(&p);
            }
        }
    }
    model
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_three_separated_blobs() {
        let centres = [[0.0f32, 0.0], [10.0, 0.0], [0.0, 10.0]];
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut pts = Vec::new();
        for i in 0..300 {
            let c = centres[i % 3];
            pts.push(c[0] + rng.random_range(-0.5..0.5));
            pts.push(c[1] + rng.random_range(-0.5..0.5));
        }
        let km = KMeans::fit(&pts, 2, &KMeansConfig { k: 3, ..Default::default() });
        for c in centres {
            let (j, d) = km.assign(&c);
            assert!(d < 0.05, "centre {c:?} is {d} from centroid {j}");
        }
        // Every point goes to the centroid of its own blob.
        for i in 0..300 {
            let (j, _) = km.assign(&pts[i * 2..i * 2 + 2]);
            assert_eq!(km.assign(&centres[i % 3]).0, j);
        }
        assert!(km.inertia < 300.0 * 0.5);
    }

    #[test]
    fn restarts_keep_the_lowest_inertia_and_degenerate_input_is_safe() {
        let pts = vec![1.0f32; 20];
        let km = KMeans::fit(&pts, 2, &KMeansConfig { k: 4, ..Default::default() });
        assert_eq!(km.k(), 4);
        assert_eq!(km.inertia, 0.0);
        let empty = KMeans::fit(&[], 3, &KMeansConfig::default());
        assert_eq!(empty.k(), 0);
    }
}
