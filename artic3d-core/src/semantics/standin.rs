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
    /// Weight of local texture in the background descriptors (0: colour alone). With a
    /// positive weight a background pixel's descriptor adds an embedding of its 7×7
    /// neighbourhood's luminance contrast and mean gradient magnitudes, so busy and smooth
    /// backgrounds of one colour differ, as they do for DINO.
    pub texture: f32,
}

impl Default for StandinConfig {
    fn default() -> Self {
        Self { grid: 64, dim: 64, frequencies: [3.0, 8.0], noise: 0.3, seed: 0, texture: 0.0 }
    }
}

/// Per pixel of a `width × height` image: `[contrast, |∂x|, |∂y|]` of the luminance over its
/// 7×7 neighbourhood (standard deviation and mean absolute central differences, ×4).
fn texture_stats(rgb: &[f32], width: usize, height: usize) -> Vec<[f32; 3]> {
    let lum: Vec<f64> = rgb.chunks(3).map(|c| f64::from(0.299 * c[0] + 0.587 * c[1] + 0.114 * c[2])).collect();
    let at = |x: usize, y: usize| lum[y * width + x];
    let gx: Vec<f64> = (0..width * height)
        .map(|p| {
            let (x, y) = (p % width, p / width);
            (at((x + 1).min(width - 1), y) - at(x.saturating_sub(1), y)).abs() / 2.0
        })
        .collect();
    let gy: Vec<f64> = (0..width * height)
        .map(|p| {
            let (x, y) = (p % width, p / width);
            (at(x, (y + 1).min(height - 1)) - at(x, y.saturating_sub(1))).abs() / 2.0
        })
        .collect();
    let sq: Vec<f64> = lum.iter().map(|v| v * v).collect();
    let sat = |v: &[f64]| {
        let mut t = vec![0f64; (width + 1) * (height + 1)];
        for y in 0..height {
            let mut row = 0.0;
            for x in 0..width {
                row += v[y * width + x];
                t[(y + 1) * (width + 1) + x + 1] = t[y * (width + 1) + x + 1] + row;
            }
        }
        t
    };
    let (s_l, s_q, s_x, s_y) = (sat(&lum), sat(&sq), sat(&gx), sat(&gy));
    let r = 3;
    (0..width * height)
        .map(|p| {
            let (x, y) = (p % width, p / width);
            let (x0, x1, y0, y1) =
                (x.saturating_sub(r), (x + r + 1).min(width), y.saturating_sub(r), (y + r + 1).min(height));
            let n = ((x1 - x0) * (y1 - y0)) as f64;
            let sum = |t: &[f64]| {
                t[y1 * (width + 1) + x1] - t[y0 * (width + 1) + x1] - t[y1 * (width + 1) + x0]
                    + t[y0 * (width + 1) + x0]
            };
            let mean = sum(&s_l) / n;
            let var = (sum(&s_q) / n - mean * mean).max(0.0);
            [(4.0 * var.sqrt()) as f32, (4.0 * sum(&s_x) / n) as f32, (4.0 * sum(&s_y) / n) as f32]
        })
        .collect()
}

/// The embedding shared by a collection: random Fourier features of folded rest positions
/// and of colours.
#[derive(Clone, Debug)]
pub struct StandinEmbedding {
    cfg: StandinConfig,
    surface: Vec<([f32; 3], f32)>,
    colour: Vec<([f32; 3], f32)>,
    texture: Vec<([f32; 3], f32)>,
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
        // Drawn after the others, so the colour and surface embeddings do not depend on it.
        let texture = (0..cfg.dim).map(|_| draw(6.0, &mut rng)).collect();
        Self { cfg: cfg.clone(), surface, colour, texture, faces }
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
        self.image_in(rgb, face_ids, width, height, None, image_seed)
    }

    /// [`StandinEmbedding::image`] on a grid over the box `extent` = `[x0, y0, x1, y1]`
    /// (pixels; it may reach past the image) instead of the whole image: the crop-aligned
    /// map, with its `bbox` set. Cells wholly past the image's edge hold noise only and
    /// saliency 0.
    pub fn image_in(
        &self,
        rgb: &[f32],
        face_ids: &[u16],
        width: usize,
        height: usize,
        extent: Option<[f32; 4]>,
        image_seed: u64,
    ) -> FeatureMap {
        let (g, d) = (self.cfg.grid.max(1), self.cfg.dim.max(1));
        let mut sum = vec![0f32; g * g * d];
        let mut count = vec![0f32; g * g];
        let mut fg = vec![0f32; g * g];
        let mut px = vec![0f32; d];
        let mut tx = vec![0f32; d];
        let texture = (self.cfg.texture > 0.0).then(|| texture_stats(rgb, width, height));
        // The cell of pixel (x, y): exact integer arithmetic over the whole image.
        let cell_of = |x: usize, y: usize| -> Option<usize> {
            match extent {
                None => Some((y * g / height) * g + x * g / width),
                Some([x0, y0, x1, y1]) => {
                    let fx = (x as f32 + 0.5 - x0) / (x1 - x0) * g as f32;
                    let fy = (y as f32 + 0.5 - y0) / (y1 - y0) * g as f32;
                    ((0.0..g as f32).contains(&fx) && (0.0..g as f32).contains(&fy))
                        .then(|| fy as usize * g + fx as usize)
                }
            }
        };
        for y in 0..height {
            for x in 0..width {
                let Some(c) = cell_of(x, y) else { continue };
                px.iter_mut().for_each(|v| *v = 0.0);
                match face_ids[y * width + x] {
                    0 => {
                        let k = (y * width + x) * 3;
                        Self::features(&self.colour, [rgb[k], rgb[k + 1], rgb[k + 2]], &mut px);
                        if let Some(t) = &texture {
                            Self::features(&self.texture, t[y * width + x], &mut tx);
                            px.iter_mut().zip(&tx).for_each(|(p, t)| *p += self.cfg.texture * t);
                        }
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
        // A crop's cells with no pixel lie past the image's edge: no descriptor, no saliency
        // (and none of them sets the normalisation).
        let known = |c: usize| extent.is_none() || count[c] > 0.0;
        let (lo, hi) = (0..g * g)
            .filter(|&c| known(c))
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), c| (a.min(saliency[c]), b.max(saliency[c])));
        let span = (hi - lo).max(1e-6);
        saliency.iter_mut().for_each(|v| *v = ((*v - lo) / span).clamp(0.0, 1.0));
        for c in (0..g * g).filter(|&c| !known(c)) {
            saliency[c] = 0.0;
            (0..d).for_each(|k| features[k * g * g + c] = 0.0);
        }
        FeatureMap { dim: d, h: g, w: g, features, saliency: Some(saliency), bbox: extent }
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

    /// A crop-aligned map over a box inside the image equals the whole-image map of that
    /// box's pixels; cells past the image's edge have saliency 0; texture separates a busy
    /// background from a smooth one of the same mean colour.
    #[test]
    fn crop_aligned_maps_and_texture() {
        let faces = [[0, 1, 2]];
        let verts = [[1.0, 0.0, 0.0], [1.0, 0.1, 0.0], [1.0, 0.0, 0.1]];
        let cfg = StandinConfig { grid: 4, dim: 16, noise: 0.1, ..Default::default() };
        let e = StandinEmbedding::new(&verts, &faces, &cfg);
        let (w, h) = (16usize, 16usize);
        let ids: Vec<u16> = (0..w * h).map(|p| u16::from((4..12).contains(&(p % w)) && p / w >= 8)).collect();
        let rgb: Vec<f32> = (0..w * h).flat_map(|p| [(p % w) as f32 / 16.0, 0.5, (p / w) as f32 / 16.0]).collect();
        // The box [8, 8, 16, 16] against the 8×8 image of its pixels.
        let sub = |v: &[f32], ch: usize| -> Vec<f32> {
            (8..16)
                .flat_map(|y| (8..16).flat_map(move |x| (0..ch).map(move |c| (y * w + x) * ch + c)))
                .map(|k| v[k])
                .collect()
        };
        let ids_ref = &ids;
        let sub_ids: Vec<u16> = (8..16).flat_map(|y| (8..16).map(move |x| ids_ref[y * w + x])).collect();
        let crop = e.image_in(&rgb, &ids, w, h, Some([8.0, 8.0, 16.0, 16.0]), 3);
        let whole = e.image(&sub(&rgb, 3), &sub_ids, 8, 8, 3);
        assert_eq!(crop.bbox, Some([8.0, 8.0, 16.0, 16.0]));
        assert_eq!(crop.features, whole.features);
        assert_eq!(crop.saliency, whole.saliency);
        // Half of this box lies left of the image: those cells know nothing.
        let past = e.image_in(&rgb, &ids, w, h, Some([-8.0, 0.0, 8.0, 16.0]), 3);
        let s = past.saliency.unwrap();
        assert!((0..16).filter(|c| c % 4 < 2).all(|c| s[c] == 0.0), "{s:?}");
        // Texture: one-pixel stripes against two-pixel bands, as background — each cell
        // (4×4 pixels) holds the same colours either way, so colour alone cannot tell them.
        let tcfg = StandinConfig { noise: 0.0, texture: 1.0, ..cfg.clone() };
        let t = StandinEmbedding::new(&verts, &faces, &tcfg);
        let none = vec![0u16; w * h];
        let stripes: Vec<f32> = (0..w * h).flat_map(|p| if p % 2 == 0 { [0.9; 3] } else { [0.1; 3] }).collect();
        let flat: Vec<f32> = (0..w * h).flat_map(|p| if p % 4 < 2 { [0.9; 3] } else { [0.1; 3] }).collect();
        let dist = |a: &FeatureMap, b: &FeatureMap| -> f32 {
            let (a, b) = (a.unit_cells(), b.unit_cells());
            a[5 * 16..6 * 16].iter().zip(&b[5 * 16..6 * 16]).map(|(x, y)| (x - y).powi(2)).sum()
        };
        let (ts, tf) = (t.image(&stripes, &none, w, h, 0), t.image(&flat, &none, w, h, 0));
        let colour_only = StandinEmbedding::new(&verts, &faces, &StandinConfig { noise: 0.0, ..cfg });
        let (cs, cf) = (colour_only.image(&stripes, &none, w, h, 0), colour_only.image(&flat, &none, w, h, 0));
        assert!(dist(&cs, &cf) < 1e-8, "colour alone separates them: {}", dist(&cs, &cf));
        assert!(dist(&ts, &tf) > 0.05, "texture does not: {}", dist(&ts, &tf));
    }
}
