//! Principal components of pooled descriptors (spec §2.8: `torch.pca_lowrank(A, q = 20,
//! center = True)`; the spec allows a deterministic top-q eigen-decomposition of the
//! covariance instead, which is what this is: block power iteration with a Rayleigh–Ritz
//! finish, signs fixed so that each component's largest entry is positive).

use candle_core::{Device, Tensor};

use crate::error::Result;

/// A fitted projection: `q` principal directions of `dim`-dimensional points.
#[derive(Clone, Debug, PartialEq)]
pub struct Pca {
    /// Input dimension.
    pub dim: usize,
    /// `[q · dim]` unit directions, row-major, by decreasing variance.
    pub components: Vec<f32>,
    /// `[q]` the variance along each direction.
    pub variances: Vec<f64>,
    /// `[dim]` the mean of the fitted points (kept for reference; [`Pca::project`] does not
    /// centre, as the reference does not).
    pub mean: Vec<f32>,
}

/// Symmetric eigen-decomposition of a small `n × n` matrix by cyclic Jacobi rotations:
/// eigenvalues and the eigenvectors as columns of `v` (row-major).
fn jacobi(a: &mut [f64], n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut v = vec![0f64; n * n];
    for i in 0..n {
        v[i * n + i] = 1.0;
    }
    for _sweep in 0..100 {
        let off: f64 = (0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i * n + j].powi(2))
            .sum();
        let diag: f64 = (0..n).map(|i| a[i * n + i].powi(2)).sum();
        if off <= 1e-24 * diag.max(1e-300) {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                let apq = a[p * n + q];
                if apq.abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q * n + q] - a[p * n + p]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..n {
                    let (akp, akq) = (a[k * n + p], a[k * n + q]);
                    a[k * n + p] = c * akp - s * akq;
                    a[k * n + q] = s * akp + c * akq;
                }
                for k in 0..n {
                    let (apk, aqk) = (a[p * n + k], a[q * n + k]);
                    a[p * n + k] = c * apk - s * aqk;
                    a[q * n + k] = s * apk + c * aqk;
                }
                for k in 0..n {
                    let (vkp, vkq) = (v[k * n + p], v[k * n + q]);
                    v[k * n + p] = c * vkp - s * vkq;
                    v[k * n + q] = s * vkp + c * vkq;
                }
            }
        }
    }
    ((0..n).map(|i| a[i * n + i]).collect(), v)
}

/// Orthonormalises the `p` columns of `q` (`[dim × p]`, row-major) in place (modified
/// Gram–Schmidt; a column that collapses is replaced by a unit axis).
fn orthonormalise(q: &mut [f64], dim: usize, p: usize) {
    for j in 0..p {
        for i in 0..j {
            let dot: f64 = (0..dim).map(|r| q[r * p + i] * q[r * p + j]).sum();
            for r in 0..dim {
                q[r * p + j] -= dot * q[r * p + i];
            }
        }
        let norm = (0..dim).map(|r| q[r * p + j].powi(2)).sum::<f64>().sqrt();
        if norm < 1e-12 {
            for r in 0..dim {
                q[r * p + j] = if r == j % dim { 1.0 } else { 0.0 };
            }
            orthonormalise(q, dim, j + 1);
        } else {
            for r in 0..dim {
                q[r * p + j] /= norm;
            }
        }
    }
}

impl Pca {
    /// Fits `q` components to `points` (`[n · dim]`, row-major). `q` is capped at `dim`.
    ///
    /// # Errors
    /// Tensor errors (the covariance is one Candle matmul).
    pub fn fit(points: &[f32], dim: usize, q: usize) -> Result<Self> {
        let n = points.len().checked_div(dim).unwrap_or(0);
        let q = q.min(dim);
        let mut mean = vec![0f64; dim];
        for i in 0..n {
            for c in 0..dim {
                mean[c] += f64::from(points[i * dim + c]);
            }
        }
        mean.iter_mut().for_each(|m| *m /= n.max(1) as f64);
        let centred: Vec<f32> = (0..n * dim).map(|k| (f64::from(points[k]) - mean[k % dim]) as f32).collect();
        let x = Tensor::from_vec(centred, (n, dim), &Device::Cpu)?;
        let cov32 = x.t()?.matmul(&x)?.affine(1.0 / n.saturating_sub(1).max(1) as f64, 0.0)?;
        let cov: Vec<f64> = cov32.flatten_all()?.to_vec1::<f32>()?.into_iter().map(f64::from).collect();
        let p = (q + 10).min(dim);
        // Block power iteration from a fixed, deterministic start.
        let mut basis: Vec<f64> = (0..dim * p).map(|k| ((k * 7919 % 1009) as f64 / 1009.0) - 0.5).collect();
        orthonormalise(&mut basis, dim, p);
        let mut last = vec![0f64; p];
        for _ in 0..500 {
            let mut next = vec![0f64; dim * p];
            for r in 0..dim {
                let row = &cov[r * dim..(r + 1) * dim];
                for (c, &w) in row.iter().enumerate() {
                    if w != 0.0 {
                        for j in 0..p {
                            next[r * p + j] += w * basis[c * p + j];
                        }
                    }
                }
            }
            let norms: Vec<f64> =
                (0..p).map(|j| (0..dim).map(|r| next[r * p + j].powi(2)).sum::<f64>().sqrt()).collect();
            basis = next;
            orthonormalise(&mut basis, dim, p);
            let done = norms.iter().zip(&last).take(q).all(|(a, b)| (a - b).abs() <= 1e-10 * a.abs().max(1e-30));
            last = norms;
            if done {
                break;
            }
        }
        // Rayleigh–Ritz: B = Qᵀ C Q, eigenvectors rotate the basis.
        let mut cq = vec![0f64; dim * p];
        for r in 0..dim {
            for c in 0..dim {
                let w = cov[r * dim + c];
                for j in 0..p {
                    cq[r * p + j] += w * basis[c * p + j];
                }
            }
        }
        let mut b = vec![0f64; p * p];
        for i in 0..p {
            for j in 0..p {
                b[i * p + j] = (0..dim).map(|r| basis[r * p + i] * cq[r * p + j]).sum();
            }
        }
        let (vals, vecs) = jacobi(&mut b, p);
        let mut order: Vec<usize> = (0..p).collect();
        order.sort_by(|&a, &b| vals[b].total_cmp(&vals[a]));
        let mut components = Vec::with_capacity(q * dim);
        let mut variances = Vec::with_capacity(q);
        for &e in order.iter().take(q) {
            let mut dir: Vec<f64> =
                (0..dim).map(|r| (0..p).map(|k| basis[r * p + k] * vecs[k * p + e]).sum()).collect();
            let big = dir.iter().copied().fold(0f64, |m, v| if v.abs() > m.abs() { v } else { m });
            if big < 0.0 {
                dir.iter_mut().for_each(|v| *v = -*v);
            }
            components.extend(dir.iter().map(|&v| v as f32));
            variances.push(vals[e].max(0.0));
        }
        Ok(Self { dim, components, variances, mean: mean.iter().map(|&m| m as f32).collect() })
    }

    /// Number of components.
    pub fn len(&self) -> usize {
        self.variances.len()
    }

    /// Whether there are no components.
    pub fn is_empty(&self) -> bool {
        self.variances.is_empty()
    }

    /// Projects one point onto the components, without centring (spec §2.8: `f·V`).
    pub fn project(&self, point: &[f32]) -> Vec<f32> {
        self.components.chunks(self.dim.max(1)).map(|c| c.iter().zip(point).map(|(a, b)| a * b).sum()).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Points with variances 16, 9, 4, 1, 0.01… along the axes of a known rotation.
    #[test]
    fn recovers_known_directions_and_variances() {
        let dim = 6;
        let sd = [4.0f64, 3.0, 2.0, 1.0, 0.1, 0.1];
        // A rotation mixing axes 0/1 and 2/3 by 30° and 60°.
        let (c1, s1) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
        let (c2, s2) = (60f64.to_radians().cos(), 60f64.to_radians().sin());
        let mut dirs = vec![vec![0f64; dim]; dim];
        dirs[0][0] = c1;
        dirs[0][1] = s1;
        dirs[1][0] = -s1;
        dirs[1][1] = c1;
        dirs[2][2] = c2;
        dirs[2][3] = s2;
        dirs[3][2] = -s2;
        dirs[3][3] = c2;
        dirs[4][4] = 1.0;
        dirs[5][5] = 1.0;
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let n = 20000;
        let mut pts = Vec::with_capacity(n * dim);
        for _ in 0..n {
            let z: Vec<f64> = (0..dim).map(|k| sd[k] * (rng.random::<f64>() - 0.5) * 12f64.sqrt()).collect();
            for c in 0..dim {
                pts.push((5.0 + (0..dim).map(|k| z[k] * dirs[k][c]).sum::<f64>()) as f32);
            }
        }
        let pca = Pca::fit(&pts, dim, 4).unwrap();
        assert_eq!(pca.len(), 4);
        for k in 0..4 {
            let got = &pca.components[k * dim..(k + 1) * dim];
            let dot: f64 = got.iter().zip(&dirs[k]).map(|(&a, &b)| f64::from(a) * b).sum();
            assert!(dot.abs() > 0.99, "component {k}: |cos| = {}", dot.abs());
            let rel = (pca.variances[k] - sd[k] * sd[k]).abs() / (sd[k] * sd[k]);
            assert!(rel < 0.05, "variance {k}: {} vs {}", pca.variances[k], sd[k] * sd[k]);
        }
        assert!((pca.mean[0] - 5.0).abs() < 0.1);
        // Projection is uncentred: the mean point projects to mean·V, not 0.
        let p = pca.project(&[5.0; 6]);
        let want: f32 = pca.components[..dim].iter().map(|c| c * 5.0).sum();
        assert!((p[0] - want).abs() < 1e-4);
    }
}
