//! Differentiable shaders over fixed fragments, with hand-written backward passes.

mod driver;
mod layered;
mod silhouette;

pub use layered::layered_rgb;
pub use silhouette::soft_silhouette;

#[cfg(test)]
mod tests {
    use candle_core::{DType, Device, Tensor};
    use rand::{Rng, SeedableRng};

    use super::{layered_rgb, soft_silhouette};
    use crate::{Faces, RasterSettings, rasterize};

    /// Random overlapping triangles in a 24 × 20 image.
    fn scene(dtype: DType, seed: u64) -> (Tensor, Tensor, Faces) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let (nf, batch) = (40, 2);
        let nv = nf * 3;
        let verts: Vec<f64> = (0..batch * nv)
            .flat_map(|_| [rng.random_range(-2.0..26.0), rng.random_range(-2.0..22.0), rng.random_range(0.5..3.0)])
            .collect();
        let colors: Vec<f64> = (0..batch * nv * 3).map(|_| rng.random_range(0.0..1.0)).collect();
        let faces = Faces::new((0..nf as u32).map(|f| [3 * f, 3 * f + 1, 3 * f + 2]).collect(), nv).unwrap();
        let dev = Device::Cpu;
        let v = Tensor::from_vec(verts, (batch, nv, 3), &dev).unwrap().to_dtype(dtype).unwrap();
        let c = Tensor::from_vec(colors, (batch, nv, 3), &dev).unwrap().to_dtype(dtype).unwrap();
        (v, c, faces)
    }

    fn max_diff(a: &Tensor, b: &Tensor) -> f64 {
        let d = (a - b).unwrap().abs().unwrap().flatten_all().unwrap();
        d.max(0).unwrap().to_dtype(DType::F64).unwrap().to_scalar::<f64>().unwrap()
    }

    #[test]
    fn stopping_at_the_first_opaque_fragment_changes_nothing_in_layered_blending() {
        for dtype in [DType::F64, DType::F32] {
            for (seed, k, sigma) in [(4, 8, 1e-3), (5, 3, 1e-4), (6, 16, 3e-3)] {
                let (v, c, faces) = scene(dtype, seed);
                let all = RasterSettings::for_sigma(24, 20, k, sigma);
                let (full, cut) = (
                    rasterize(&v, &faces, &all).unwrap(),
                    rasterize(&v, &faces, &all.with_stop_at_opaque(true)).unwrap(),
                );
                assert!(cut.num_fragments() < full.num_fragments(), "seed {seed}: nothing was cut");
                let var = candle_core::Var::from_tensor(&v).unwrap();
                let run = |frags: &crate::Fragments| {
                    let rgb = layered_rgb(var.as_tensor(), &c, frags, sigma, &[0.2, 0.5, 1.0]).unwrap();
                    let w = Tensor::arange(0u32, rgb.elem_count() as u32, &Device::Cpu).unwrap();
                    let w = (w.to_dtype(dtype).unwrap().reshape(rgb.shape()).unwrap() * 0.01).unwrap().sin().unwrap();
                    let g = (&rgb * w).unwrap().sum_all().unwrap().backward().unwrap();
                    (rgb, g.get(var.as_tensor()).unwrap().clone())
                };
                let ((a, ga), (b, gb)) = (run(&full), run(&cut));
                assert_eq!(max_diff(&a, &b), 0.0, "image, seed {seed}");
                assert_eq!(max_diff(&ga, &gb), 0.0, "gradient, seed {seed}");
            }
        }
    }

    #[test]
    fn the_rasterizers_distances_give_the_same_images_as_recomputing() {
        for (dtype, tol) in [(DType::F64, 1e-12), (DType::F32, 2e-5)] {
            for (seed, k, sigma) in [(1, 4, 1e-3), (2, 8, 1e-4), (3, 1, 3e-3)] {
                let (v, c, faces) = scene(dtype, seed);
                let settings = RasterSettings::for_sigma(24, 20, k, sigma);
                let frags = rasterize(&v, &faces, &settings).unwrap();
                let bare = frags.without_cache();
                let sil = soft_silhouette(&v, &frags, sigma).unwrap();
                let sil_bare = soft_silhouette(&v, &bare, sigma).unwrap();
                assert!(max_diff(&sil, &sil_bare) < tol, "silhouette {dtype:?} seed {seed}");
                let rgb = layered_rgb(&v, &c, &frags, sigma, &[1.0, 0.5, 0.0]).unwrap();
                let rgb_bare = layered_rgb(&v, &c, &bare, sigma, &[1.0, 0.5, 0.0]).unwrap();
                assert!(max_diff(&rgb, &rgb_bare) < tol, "layered {dtype:?} seed {seed}");
                // And so do the gradients (the backward passes reuse the nearest edges).
                let var = candle_core::Var::from_tensor(&v).unwrap();
                let grad = |frags: &crate::Fragments| {
                    let sil = soft_silhouette(var.as_tensor(), frags, sigma).unwrap();
                    let rgb = layered_rgb(var.as_tensor(), &c, frags, sigma, &[1.0, 0.5, 0.0]).unwrap();
                    let w = Tensor::arange(0u32, rgb.elem_count() as u32, &Device::Cpu).unwrap();
                    let w = (w.to_dtype(dtype).unwrap().reshape(rgb.shape()).unwrap() * 1e-3).unwrap().cos().unwrap();
                    let loss = ((rgb * w).unwrap().sum_all().unwrap() + sil.sqr().unwrap().sum_all().unwrap()).unwrap();
                    loss.backward().unwrap().get(var.as_tensor()).unwrap().clone()
                };
                let (g, g_bare) = (grad(&frags), grad(&bare));
                let scale = g.abs().unwrap().flatten_all().unwrap().max(0).unwrap();
                let scale = scale.to_dtype(DType::F64).unwrap().to_scalar::<f64>().unwrap();
                assert!(
                    scale > 0.0 && max_diff(&g, &g_bare) < tol * scale.max(1.0) * 10.0,
                    "gradients {dtype:?} seed {seed}"
                );
                // The images are not trivial.
                let covered = sil.flatten_all().unwrap().to_dtype(DType::F64).unwrap().to_vec1::<f64>().unwrap();
                assert!(covered.iter().filter(|&&x| x > 0.5).count() > 20);
            }
        }
    }
}
