//! Stand-in descriptors for rendered data, so the feature path can be measured without DINO
//! weights. Every foreground pixel gets a smooth embedding (random Fourier features) of the
//! rest-pose position of the surface under it, folded across the symmetry plane so that the
//! left and right sides share a descriptor (DINO's keys barely tell them apart); background
//! pixels get an embedding of their own colour, so the background varies with the image
//! rather than being a constant. Cells average their pixels, noise is added, and the
//! saliency is the cell's foreground coverage with smooth variation and noise.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::data::FeatureMap;

/// Stand-in settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StandinConfig {
    /// Cells per side (DINO ViT-S/8 on a 512² image gives 64).
    pub grid: usize,
    /// Descriptor dimension.
    pub dim: usize,
    /// Angular frequencies of the surface embedding, per unit of the mesh's longest side
    /// (half the features at each).
    pub frequencies: [f32; 2],
    /// Standard deviation of the noise added to every cell, relative to a descriptor's norm.
    pub noise: f32,
    /// Seed of the embedding and the noise (the embedding must be the same for every image
    /// of a collection, so only the noise should differ between images: see `image_seed`).
    pub seed: u64,
}

impl Default for StandinConfig {
    fn default() -> Self {
        Self { grid: 64, dim: 64, frequencies: [3.0, 8.0], noise: 0.3, seed: 0 }
    }
}

/// The embedding shared by a collection: random Fourier features of folded rest positions
/// and of colours.
#[derive(Clone, Debug)]
pub struct StandinEmbedding {
    cfg: StandinConfig,
    surface: Vec<([f32; 3], f32)>,
    colour: Vec<([f32; 3], f32)>,
    /// Per face: the folded, normalised rest-pose centroid.
    faces: Vec<[f32; 3]>,
}

impl StandinEmbedding {
    /// The embedding of a mesh given its rest vertices and faces. The symmetry plane is
    /// `x = 0` (the mesh's left is `+x`); positions are scaled by the longest side.
    pub fn new(vertices: &[[f32; 3]], faces: &[[u32; 3]], cfg: &StandinConfig) -> Self {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for v in vertices {
            for a in 0..3 {
                lo[a] = lo[a].min(v[a]);
                hi[a] = hi[a].max(v[a]);
            }
        }
        let scale = (0..3).map(|a| hi[a] - lo[a]).fold(1e-6f32, f32::max);
        let centre = [0.0, (lo[1] + hi[1]) / 2.0, (lo[2] + hi[2]) / 2.0];
        let faces = faces
            .iter()
            .map(|f| {
                let mut c = [0f32; 3];
                for &i in f {
                    for a in 0..3 {
                        c[a] += vertices.get(i as usize).map_or(0.0, |v| v[a]) / 3.0;
                    }
                }
                [c[0].abs() / scale, (c[1] - centre[1]) / scale, (c[2] - centre[2]) / scale]
            })
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let normal = Normal::new(0f32, 1.0).unwrap_or_else(|_| unreachable!());
        let draw = |freq: f32, rng: &mut ChaCha8Rng| -> ([f32; 3], f32) {
            let w = [normal.sample(rng) * freq, normal.sample(rng) * freq, normal.sample(rng) * freq];
            (w, rng.random_range(0.0..std::f32::consts::TAU))
        };
        let surface = (0..cfg.dim).map(|k| draw(cfg.frequencies[k % 2], &mut rng)).collect();
        let colour = (0..cfg.dim).map(|_| draw(6.0, &mut rng)).collect();
        Self { cfg: cfg.clone(), surface, colour, faces }
    }

    fn features(w: &[([f32; 3], f32)], p: [f32; 3], out: &mut [f32]) {
        let s = (2.0 / w.len() as f32).sqrt();
        for (o, (wk, b)) in out.iter_mut().zip(w) {
            *o += s * (wk[0] * p[0] + wk[1] * p[1] + wk[2] * p[2] + b).cos();
        }
    }

    /// The stand-in map of one image: `rgb` row-major in [0, 1], `face_ids` per pixel (0 =
    /// background, else face index + 1, as the dev set's `aux/NNNN_faceid.png`),
    /// `image_seed` seeds this image's noise.
    pub fn image(&self, rgb: &[f32], face_ids: &[u16], width: usize, height: usize, image_seed: u64) -> FeatureMap {
        let (g, d) = (self.cfg.grid.max(1), self.cfg.dim.max(1));
        let mut sum = vec![0f32; g * g * d];
        let mut count = vec![0f32; g * g];
        let mut fg = vec![0f32; g * g];
        let mut px = vec![0f32; d];
        for y in 0..height {
            let i = y * g / height;
            for x in 0..width {
                let j = x * g / width;
                let c = i * g + j;
                px.iter_mut().for_each(|v| *v = 0.0);
                match face_ids[y * width + x] {
                    0 => {
                        let k = (y * width + x) * 3;
                        Self::features(&self.colour, [rgb[k], rgb[k + 1], rgb[k + 2]], &mut px);
                    }
                    f => {
                        let p = self.faces.get(f as usize - 1).copied().unwrap_or([0.0; 3]);
                        Self::features(&self.surface, p, &mut px);
                        fg[c] += 1.0;
                    }
                }
                for (s, v) in sum[c * d..(c + 1) * d].iter_mut().zip(&px) {
                    *s += v;
                }
                count[c] += 1.0;
            }
        }
        let mut rng = ChaCha8Rng::seed_from_u64(self.cfg.seed ^ image_seed.wrapping_mul(0x9e37_79b9_7f4a_7c15));
        let noise = Normal::new(0f32, self.cfg.noise / (d as f32).sqrt()).unwrap_or_else(|_| unreachable!());
        let mut features = vec![0f32; d * g * g];
        let mut saliency = vec![0f32; g * g];
        let phase: f32 = rng.random_range(0.0..std::f32::consts::TAU);
        for c in 0..g * g {
            let n = count[c].max(1.0);
            for k in 0..d {
                features[k * g * g + c] = sum[c * d + k] / n + noise.sample(&mut rng);
            }
            let (i, j) = ((c / g) as f32 / g as f32, (c % g) as f32 / g as f32);
            let wave = 0.75 + 0.25 * (6.0 * i + 4.0 * j + phase).sin();
            saliency[c] = (fg[c] / n * wave + 0.05 * noise.sample(&mut rng) * (d as f32).sqrt()).max(0.0);
        }
        let (lo, hi) = saliency.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
        let span = (hi - lo).max(1e-6);
        saliency.iter_mut().for_each(|v| *v = ((*v - lo) / span).clamp(0.0, 1.0));
        FeatureMap { dim: d, h: g, w: g, features, saliency: Some(saliency) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two mirrored faces get one descriptor; a far face gets a different one; background
    /// cells follow the image colour.
    #[test]
    fn mirrored_surface_points_share_descriptors() {
        let verts = [
            [1.0, 0.0, 0.0],
            [1.0, 0.1, 0.0],
            [1.0, 0.0, 0.1],
            [-1.0, 0.0, 0.0],
            [-1.0, 0.1, 0.0],
            [-1.0, 0.0, 0.1],
            [0.0, 0.0, 2.0],
            [0.0, 0.1, 2.0],
            [0.1, 0.0, 2.1],
        ];
        let faces = [[0, 1, 2], [3, 4, 5], [6, 7, 8]];
        let cfg = StandinConfig { grid: 4, dim: 32, noise: 0.0, ..Default::default() };
        let e = StandinEmbedding::new(&verts, &faces, &cfg);
        let (w, h) = (8, 8);
        // Columns 0–1 face 1, 2–3 face 2, 4–5 face 3, 6–7 background (two colours by row).
        let ids: Vec<u16> = (0..w * h).map(|p| [1, 1, 2, 2, 3, 3, 0, 0][p % w]).collect();
        let rgb: Vec<f32> =
            (0..w * h).flat_map(|p| if p / w < 4 { [0.9, 0.1, 0.1] } else { [0.1, 0.1, 0.9] }).collect();
        let m = e.image(&rgb, &ids, w, h, 0);
        let cell = |c: usize| m.unit_cells()[c * 32..(c + 1) * 32].to_vec();
        let dist = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f32>();
        assert!(dist(&cell(0), &cell(1)) < 1e-8, "mirrored faces differ");
        assert!(dist(&cell(0), &cell(2)) > 0.1, "a far face matches");
        assert!(dist(&cell(3), &cell(15)) > 0.1, "background ignores colour");
        let s = m.saliency.unwrap();
        assert!(s[0] > 0.5 && s[3] < 0.1, "{s:?}");
    }
}
