//! Benchmark of the differentiable rasterizer on the method's workloads: 16 parts of an
//! icosphere (level 3: 20,480 faces; level 4: 81,920 faces) arranged as a quadruped, seen by
//! the method's orthographic camera at 512×512, K ∈ {8, 50}, σ ∈ {1e-4, 1e-5} (NDC²).
//!
//! `cargo run --release -p artic3d-render --example bench_render [-- --json] [--iters N]`
//!
//! A last row renders one icosphere (2,562 vertices, 5,120 faces) at 512², K = 50,
//! σ = 1e-4: the workload of the pytorch3d CPU anchor (107 s forward + backward).
//!
//! Shaders: the soft silhouette; layered RGB blending of constant per-vertex colours
//! (gradients for the positions), the same over `stop_at_opaque` fragments, and the same
//! with the colours differentiated too (`layered_rgb+colour_grad`).
//!
//! Each row times (median over the iterations, after warm-up) the forward pass
//! (rasterize + shader) and forward + backward (`out.backward()`, an
//! upstream gradient of ones, so Candle's loss arithmetic is not timed), and the peak heap growth during one forward + backward (a counting global
//! allocator, the one `unsafe` spot of this example).
//!
//! The allocator under the counter is mimalloc, as in the `artic3d` program: every call
//! returns fresh multi-megabyte tensors (Candle owns them), which glibc's malloc hands back to
//! the OS and faults in again on the next call, a quarter of the layered shader's time at
//! 20k faces (`docs/notes/render-performance.md` has both allocators' figures).
#![allow(missing_docs)]

use std::alloc::{GlobalAlloc, Layout};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use artic3d_render::{Camera, Faces, RasterSettings, icosphere, layered_rgb, rasterize, soft_silhouette};
use candle_core::{DType, Device, Tensor, Var};
use glam::DVec3;
use mimalloc::MiMalloc;

struct Counting;
static CURRENT: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call forwards to mimalloc unchanged; the counters are only statistics.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: same contract as `MiMalloc.alloc`.
        let p = unsafe { MiMalloc.alloc(layout) };
        if !p.is_null() {
            let now = CURRENT.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SAFETY: same contract as `MiMalloc.alloc_zeroed`.
        let p = unsafe { MiMalloc.alloc_zeroed(layout) };
        if !p.is_null() {
            let now = CURRENT.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: same contract as `MiMalloc.realloc`.
        let p = unsafe { MiMalloc.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            CURRENT.fetch_sub(layout.size(), Ordering::Relaxed);
            let now = CURRENT.fetch_add(new_size, Ordering::Relaxed) + new_size;
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as `MiMalloc.dealloc`.
        unsafe { MiMalloc.dealloc(ptr, layout) };
        CURRENT.fetch_sub(layout.size(), Ordering::Relaxed);
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// 16 ellipsoids roughly shaped like a quadruped (centre, radii), in the method's unit cube.
const PARTS: [([f64; 3], [f64; 3]); 16] = [
    ([0.0, 0.1, 0.0], [0.45, 0.2, 0.2]),      // body
    ([0.5, 0.3, 0.0], [0.12, 0.12, 0.1]),     // neck
    ([0.65, 0.42, 0.0], [0.14, 0.12, 0.11]),  // head
    ([0.8, 0.38, 0.0], [0.08, 0.05, 0.05]),   // snout
    ([0.62, 0.58, 0.06], [0.03, 0.07, 0.03]), // ears
    ([0.62, 0.58, -0.06], [0.03, 0.07, 0.03]),
    ([0.35, -0.2, 0.12], [0.06, 0.16, 0.06]), // front legs, upper and lower
    ([0.35, -0.5, 0.12], [0.05, 0.16, 0.05]),
    ([0.35, -0.2, -0.12], [0.06, 0.16, 0.06]),
    ([0.35, -0.5, -0.12], [0.05, 0.16, 0.05]),
    ([-0.35, -0.2, 0.12], [0.07, 0.16, 0.07]), // hind legs
    ([-0.35, -0.5, 0.12], [0.05, 0.16, 0.05]),
    ([-0.35, -0.2, -0.12], [0.07, 0.16, 0.07]),
    ([-0.35, -0.5, -0.12], [0.05, 0.16, 0.05]),
    ([-0.6, 0.2, 0.0], [0.16, 0.05, 0.05]), // tail
    ([-0.85, 0.3, 0.0], [0.12, 0.05, 0.05]),
];

struct Scene {
    screen: Var,
    colors: Tensor,
    /// The same colours as a variable (the rows that differentiate them too).
    colors_var: Var,
    faces: Faces,
}

/// `parts` = 0: one icosphere of radius 0.8 (the workload of the pytorch3d anchor in
/// `performance-anchors.md`); otherwise the 16-part quadruped.
fn scene(level: u32, size: usize) -> Scene {
    scene_of(level, size, &PARTS)
}

fn anchor_scene(size: usize) -> Scene {
    scene_of(4, size, &[([0.0, 0.0, 0.0], [0.8, 0.8, 0.8])])
}

fn scene_of(level: u32, size: usize, parts: &[([f64; 3], [f64; 3])]) -> Scene {
    let (sphere, tris) = icosphere(level);
    let nv = sphere.len();
    let mut verts = Vec::new();
    let mut faces = Vec::new();
    let mut colors = Vec::new();
    for (p, (c, r)) in parts.iter().enumerate() {
        for v in &sphere {
            verts.extend((0..3).map(|i| (c[i] + r[i] * f64::from(v[i])) as f32));
            colors.extend([p as f32 / 16.0, 0.5 + 0.5 * v[1], 1.0 - p as f32 / 16.0]);
        }
        faces.extend(tris.iter().map(|t| t.map(|i| i + (p * nv) as u32)));
    }
    let n = verts.len() / 3;
    let dev = Device::Cpu;
    let world = Tensor::from_vec(verts, (1, n, 3), &dev).unwrap();
    // A three-quarter view, as the method's pose search sees an animal.
    let eye = Camera::orbit_eye(DVec3::ZERO, 35.0, 15.0, 5.0);
    let cam = Camera::look_at_orthographic(eye, DVec3::ZERO, DVec3::Y, 1.0, size, size);
    let screen = Camera::project(&[cam], &world).unwrap();
    Scene {
        screen: Var::from_tensor(&screen).unwrap(),
        colors_var: Var::from_vec(colors.clone(), (1, n, 3), &dev).unwrap(),
        colors: Tensor::from_vec(colors, (1, n, 3), &dev).unwrap(),
        faces: Faces::new(faces, n).unwrap(),
    }
}

#[derive(Clone, Copy, PartialEq)]
enum Shader {
    Silhouette,
    Layered,
    /// Layered blending over fragments rasterized with `stop_at_opaque` (the same image and
    /// gradients, fewer fragments).
    LayeredStop,
    /// Layered blending differentiated with respect to the colours too (the other layered
    /// rows treat them as constants, like a shape fit rendering fixed features, and the
    /// backward pass then skips their gradient).
    LayeredColourGrad,
}

fn run(s: &Scene, shader: Shader, settings: &RasterSettings, sigma: f64, weights: &Tensor, backward: bool) {
    let frags = rasterize(s.screen.as_tensor(), &s.faces, settings).unwrap();
    let out = match shader {
        Shader::Silhouette => soft_silhouette(s.screen.as_tensor(), &frags, sigma).unwrap(),
        Shader::Layered | Shader::LayeredStop => {
            layered_rgb(s.screen.as_tensor(), &s.colors, &frags, sigma, &[1.0, 1.0, 1.0]).unwrap()
        }
        Shader::LayeredColourGrad => {
            layered_rgb(s.screen.as_tensor(), s.colors_var.as_tensor(), &frags, sigma, &[1.0, 1.0, 1.0]).unwrap()
        }
    };
    if backward {
        // Seeded with ones: measures the renderer's backward, not Candle's loss arithmetic.
        let _ = weights;
        let grads = out.backward().unwrap();
        assert!(grads.get(s.screen.as_tensor()).is_some());
        assert_eq!(grads.get(s.colors_var.as_tensor()).is_some(), shader == Shader::LayeredColourGrad);
    } else {
        std::hint::black_box(out);
    }
}

fn median_ms(iters: usize, mut f: impl FnMut()) -> f64 {
    f();
    f();
    let mut t: Vec<f64> = (0..iters)
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let json = args.iter().any(|a| a == "--json");
    let iters = args
        .iter()
        .position(|a| a == "--iters")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(15usize);
    let size = 512;
    // `--only FACES,K,SIGMA` restricts the run to matching rows (for profiling).
    let only: Option<(usize, usize, f64)> =
        args.iter().position(|a| a == "--only").and_then(|i| args.get(i + 1)).and_then(|v| {
            let p: Vec<&str> = v.split(',').collect();
            Some((p.first()?.parse().ok()?, p.get(1)?.parse().ok()?, p.get(2)?.parse().ok()?))
        });
    let mut rows = Vec::new();
    for level in [3u32, 4, 0] {
        // Level 0 here stands for the single-sphere anchor workload (K = 50, σ = 1e-4 only).
        let s = if level == 0 { anchor_scene(size) } else { scene(level, size) };
        for shader in [Shader::Silhouette, Shader::Layered, Shader::LayeredStop, Shader::LayeredColourGrad] {
            if level == 0 && shader != Shader::Silhouette {
                continue;
            }
            let ch = if shader == Shader::Silhouette { 1 } else { 4 };
            let dims: &[usize] = if ch == 1 { &[1, size, size] } else { &[1, size, size, ch] };
            let weights = Tensor::rand(0f32, 1f32, dims, &Device::Cpu).unwrap().to_dtype(DType::F32).unwrap();
            for k in [8usize, 50] {
                for sigma in [1e-4, 1e-5] {
                    if level == 0 && (k != 50 || sigma != 1e-4) {
                        continue;
                    }
                    if only.is_some_and(|(f, kk, sg)| f != s.faces.len() || kk != k || sg != sigma) {
                        continue;
                    }
                    let settings = RasterSettings::for_sigma(size, size, k, sigma)
                        .with_stop_at_opaque(shader == Shader::LayeredStop);
                    let frags = rasterize(s.screen.as_tensor(), &s.faces, &settings).unwrap();
                    let fragments = frags.num_fragments();
                    drop(frags);
                    let raster = median_ms(iters, || {
                        std::hint::black_box(rasterize(s.screen.as_tensor(), &s.faces, &settings).unwrap());
                    });
                    let fwd = median_ms(iters, || run(&s, shader, &settings, sigma, &weights, false));
                    let fwdbwd = median_ms(iters, || run(&s, shader, &settings, sigma, &weights, true));
                    // The renderer's recycled buffers are freed first, so the peak counts
                    // them as a single call would.
                    artic3d_render::release_buffers();
                    let base = CURRENT.load(Ordering::Relaxed);
                    PEAK.store(base, Ordering::Relaxed);
                    run(&s, shader, &settings, sigma, &weights, true);
                    let peak_mb = (PEAK.load(Ordering::Relaxed) - base) as f64 / 1e6;
                    rows.push((s.faces.len(), size, size, k, sigma, shader, fragments, fwd, fwdbwd, peak_mb, raster));
                }
            }
        }
    }
    let name = |s: Shader| match s {
        Shader::Silhouette => "silhouette",
        Shader::Layered => "layered_rgb",
        Shader::LayeredStop => "layered_rgb+stop",
        Shader::LayeredColourGrad => "layered_rgb+colour_grad",
    };
    if json {
        let items: Vec<String> = rows
            .iter()
            .map(|r| {
                format!(
                    "{{\"faces\":{},\"width\":{},\"height\":{},\"k\":{},\"sigma\":{:e},\"shader\":\"{}\",\"fragments\":{},\"fwd_ms\":{:.3},\"fwdbwd_ms\":{:.3},\"peak_mb\":{:.2},\"raster_ms\":{:.3}}}",
                    r.0, r.1, r.2, r.3, r.4, name(r.5), r.6, r.7, r.8, r.9, r.10
                )
            })
            .collect();
        println!("[{}]", items.join(",\n "));
    } else {
        println!("threads: {}", rayon::current_num_threads());
        println!("| faces | size | K | sigma | shader | fragments | raster ms | fwd ms | fwd+bwd ms | peak MB |");
        println!("|---:|---|---:|---:|---|---:|---:|---:|---:|---:|");
        for r in &rows {
            println!(
                "| {} | {}x{} | {} | {:e} | {} | {} | {:.1} | {:.1} | {:.1} | {:.1} |",
                r.0,
                r.1,
                r.2,
                r.3,
                r.4,
                name(r.5),
                r.6,
                r.10,
                r.7,
                r.8,
                r.9
            );
        }
    }
}
