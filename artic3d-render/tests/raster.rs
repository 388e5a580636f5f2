//! Rasterizer semantics: an independent brute-force reference, exact coverage, the σ → 0
//! limit, mirror symmetry, camera equivariance, batching, determinism and bad input.

mod common;

use artic3d_render::{
    Camera, Faces, Projection, RasterSettings, RenderError, coverage_mask, hard_render, layered_rgb, rasterize,
    soft_silhouette,
};
use candle_core::{DType, Device, Tensor};
use common::*;
use glam::{DMat4, DVec3};

/// The reference: for every pixel centre and every face, in the plainest possible code,
/// the candidate test and depth; then sort by (depth, face) and keep K. Written from the
/// definition, sharing nothing with the crate.
fn brute_force(verts: &[f64], faces: &[[u32; 3]], w: usize, h: usize, k: usize, blur_ndc: f64) -> Vec<Vec<u32>> {
    let scale = (w.min(h) as f64 / 2.0).powi(2);
    let blur = blur_ndc * scale;
    let mut out = Vec::new();
    for row in 0..h {
        for col in 0..w {
            let p = [col as f64 + 0.5, row as f64 + 0.5];
            let mut cands: Vec<(f64, u32)> = Vec::new();
            for (fi, f) in faces.iter().enumerate() {
                let v: Vec<[f64; 3]> = f
                    .iter()
                    .map(|&i| [verts[i as usize * 3], verts[i as usize * 3 + 1], verts[i as usize * 3 + 2]])
                    .collect();
                if v.iter().any(|c| c[2] < 1e-8) {
                    continue;
                }
                let area = (v[1][0] - v[0][0]) * (v[2][1] - v[0][1]) - (v[1][1] - v[0][1]) * (v[2][0] - v[0][0]);
                if area.abs() <= 1e-10 {
                    continue;
                }
                let edge = |a: [f64; 3], b: [f64; 3]| (a[0] - p[0]) * (b[1] - p[1]) - (a[1] - p[1]) * (b[0] - p[0]);
                let bary = [edge(v[1], v[2]) / area, edge(v[2], v[0]) / area, edge(v[0], v[1]) / area];
                // Fill rule: a centre exactly on an edge belongs to the face whose outward
                // normal there points left (or up, for a horizontal edge).
                let owns = |i: usize| {
                    let (a, b) = (v[(i + 1) % 3], v[(i + 2) % 3]);
                    let (gx, gy) = ((a[1] - b[1]) / area, (b[0] - a[0]) / area);
                    gx > 0.0 || (gx == 0.0 && gy > 0.0)
                };
                let inside = (0..3).all(|i| bary[i] > 0.0 || (bary[i] == 0.0 && owns(i)));
                let mut d2 = f64::MAX;
                for e in 0..3 {
                    let (a, b) = (v[e], v[(e + 1) % 3]);
                    let ab = [b[0] - a[0], b[1] - a[1]];
                    let t = (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / (ab[0] * ab[0] + ab[1] * ab[1]))
                        .clamp(0.0, 1.0);
                    let q = [a[0] + t * ab[0], a[1] + t * ab[1]];
                    d2 = d2.min((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2));
                }
                if !(inside || (blur > 0.0 && d2 < blur)) {
                    continue;
                }
                let wts: Vec<f64> = bary.iter().map(|b| b.max(0.0)).collect();
                let s: f64 = wts.iter().sum::<f64>().max(1e-5);
                let z: f64 = (0..3).map(|i| wts[i] / s * v[i][2]).sum();
                if z >= 0.0 {
                    cands.push((z, fi as u32));
                }
            }
            cands.sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap().then(a.1.cmp(&b.1)));
            out.push(cands.into_iter().take(k).map(|c| c.1).collect());
        }
    }
    out
}

fn ids_per_pixel(frags: &artic3d_render::Fragments, b: usize) -> Vec<Vec<u32>> {
    let s = frags.settings();
    (0..s.height * s.width)
        .map(|p| (0..s.faces_per_pixel).filter_map(|k| frags.face_at(b, p / s.width, p % s.width, k)).collect())
        .collect()
}

#[test]
fn matches_brute_force_reference_on_random_meshes() {
    for (seed, (w, h, k, blur, nf)) in [
        (17, 13, 1, 0.0, 30),
        (24, 24, 4, 0.01, 40),
        (40, 25, 8, 0.002, 60),
        (32, 32, 50, 0.03, 25),
        (19, 31, 3, 0.0, 80),
    ]
    .into_iter()
    .enumerate()
    {
        let (x, faces) = random_triangles(1000 + seed as u64, 2, nf, w as f64, h as f64, 8.0);
        let frags = rasterize(
            &tensor(&x, &[2, nf * 3, 3]),
            &faces,
            &RasterSettings::new(w, h).with_faces_per_pixel(k).with_blur_radius(blur),
        )
        .unwrap();
        for b in 0..2 {
            let reference = brute_force(&x[b * nf * 9..(b + 1) * nf * 9], faces.indices(), w, h, k, blur);
            assert_eq!(ids_per_pixel(&frags, b), reference, "case {seed}, mesh {b}");
        }
    }
}

#[test]
fn f32_meshes_match_the_reference_too() {
    let (x, faces) = random_triangles(77, 1, 50, 48.0, 48.0, 9.0);
    let x32: Vec<f32> = x.iter().map(|&v| v as f32).collect();
    let xr: Vec<f64> = x32.iter().map(|&v| f64::from(v)).collect();
    let t = Tensor::from_vec(x32, (1, 150, 3), &Device::Cpu).unwrap();
    let frags =
        rasterize(&t, &faces, &RasterSettings::new(48, 48).with_faces_per_pixel(6).with_blur_radius(0.004)).unwrap();
    let reference = brute_force(&xr, faces.indices(), 48, 48, 6, 0.004);
    let ours = ids_per_pixel(&frags, 0);
    let differ = ours.iter().zip(&reference).filter(|(a, b)| a != b).count();
    // f32 rounding can flip a candidate lying within ~1e-6 px of the blur boundary.
    assert!(differ <= 2, "{differ} pixels differ");
}

/// An axis-aligned rectangle [x0, x1] × [y0, y1] in pixels as two triangles at depth z.
fn rect(x0: f64, y0: f64, x1: f64, y1: f64, z: f64) -> (Vec<f64>, Faces) {
    (vec![x0, y0, z, x1, y0, z, x1, y1, z, x0, y1, z], Faces::new(vec![[0, 1, 2], [0, 2, 3]], 4).unwrap())
}

#[test]
fn square_with_integer_edges_covers_exactly_its_pixel_centres() {
    for (x0, y0, x1, y1) in
        [(2.0, 3.0, 9.0, 7.0), (0.0, 0.0, 16.0, 16.0), (5.0, 5.0, 6.0, 6.0), (-4.0, 10.0, 3.0, 20.0)]
    {
        let (v, faces) = rect(x0, y0, x1, y1, 1.0);
        let frags = rasterize(&tensor(&v, &[1, 4, 3]), &faces, &RasterSettings::new(16, 16)).unwrap();
        let expect = ((x1.min(16.0) - x0.max(0.0)) * (y1.min(16.0) - y0.max(0.0))) as usize;
        assert_eq!(frags.num_fragments(), expect);
        let mask: Vec<f32> = coverage_mask(&frags, &Device::Cpu).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        for (p, m) in mask.iter().enumerate() {
            let (cx, cy) = ((p % 16) as f64 + 0.5, (p / 16) as f64 + 0.5);
            assert_eq!(*m == 1.0, cx > x0 && cx < x1 && cy > y0 && cy < y1);
        }
    }
}

#[test]
fn sigma_to_zero_converges_to_the_hard_zbuffer() {
    let (x, faces) = random_triangles(5, 1, 30, 32.0, 32.0, 7.0);
    let t = tensor(&x, &[1, 90, 3]);
    let hard = rasterize(&t, &faces, &RasterSettings::new(32, 32)).unwrap();
    let frame = &hard_render(&t, &hard).unwrap()[0];
    let cover: Vec<f64> = frame.alpha().iter().map(|&a| f64::from(a)).collect();
    let colors = random_unit(6, 90 * 3);
    let ct = tensor(&colors, &[1, 90, 3]);
    let hard_rgb = frame
        .interpolate(faces.indices(), &colors.iter().map(|&c| c as f32).collect::<Vec<_>>(), &[0.0, 0.0, 0.0])
        .unwrap();
    let mut prev = f64::MAX;
    for sigma in [1e-3, 1e-5, 1e-7, 1e-9] {
        let settings = RasterSettings::for_sigma(32, 32, 8, sigma);
        let frags = rasterize(&t, &faces, &settings).unwrap();
        let sil: Vec<f64> = soft_silhouette(&t, &frags, sigma).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        let err: f64 = sil.iter().zip(&cover).map(|(a, b)| (a - b).abs()).sum::<f64>() / cover.len() as f64;
        let rgb: Vec<f64> =
            layered_rgb(&t, &ct, &frags, sigma, &[0.0; 3]).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        let rgb_err = (0..32 * 32)
            .flat_map(|p| (0..3).map(move |c| (p, c)))
            .map(|(p, c)| (rgb[p * 4 + c] - f64::from(hard_rgb[p * 3 + c])).abs())
            .fold(0.0f64, f64::max);
        assert!(err <= prev + 1e-12, "silhouette error should shrink: {err} after {prev}");
        prev = err;
        if sigma <= 1e-9 {
            // The front-most face's colour everywhere (the sigmoid is 1/2 exactly on edges,
            // which no pixel centre of this mesh hits).
            assert!(err < 1e-6, "silhouette vs hard coverage: {err}");
            assert!(rgb_err < 1e-5, "layered vs hard colour: {rgb_err}");
            assert_eq!(frags.ids().chunks(8).map(|c| c[0]).collect::<Vec<_>>(), hard.ids());
        }
    }
}

#[test]
fn mirrored_mesh_gives_the_mirrored_image_and_gradients() {
    let (x, faces) = random_triangles(9, 1, 20, 24.0, 20.0, 6.0);
    let mirrored: Vec<f64> = x.chunks(3).flat_map(|v| [24.0 - v[0], v[1], v[2]]).collect();
    let sigma = 3e-3;
    let settings = RasterSettings::for_sigma(24, 20, 10, sigma);
    let run = |v: &[f64]| {
        let var = candle_core::Var::from_tensor(&tensor(v, &[1, 60, 3])).unwrap();
        let frags = rasterize(var.as_tensor(), &faces, &settings).unwrap();
        let sil = soft_silhouette(var.as_tensor(), &frags, sigma).unwrap();
        let img: Vec<f64> = sil.flatten_all().unwrap().to_vec1().unwrap();
        // A loss that is itself mirror-symmetric: weights depend on |x − centre| only.
        let wts: Vec<f64> = (0..20 * 24).map(|p| 1.0 + ((p % 24) as f64 - 11.5).abs() + (p / 24) as f64).collect();
        let g = sil.mul(&tensor(&wts, &[1, 20, 24])).unwrap().sum_all().unwrap().backward().unwrap();
        let g: Vec<f64> = g.get(var.as_tensor()).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        (img, g)
    };
    let (a, ga) = run(&x);
    let (b, gb) = run(&mirrored);
    for r in 0..20 {
        for c in 0..24 {
            assert!((a[r * 24 + c] - b[r * 24 + 23 - c]).abs() < 1e-9);
        }
    }
    for v in 0..60 {
        assert!((ga[v * 3] + gb[v * 3]).abs() < 1e-7, "x gradient mirrors with a sign flip");
        assert!((ga[v * 3 + 1] - gb[v * 3 + 1]).abs() < 1e-7);
    }
}

#[test]
fn cameras_are_translation_and_scale_equivariant() {
    let (sphere, tris) = artic3d_render::icosphere(2);
    let faces = Faces::new(tris, sphere.len()).unwrap();
    let world: Vec<f64> =
        sphere.iter().flat_map(|v| [f64::from(v[0]) * 0.5, f64::from(v[1]) * 0.4, f64::from(v[2]) * 0.3]).collect();
    let render = |pts: &[f64], cam: &Camera| {
        let screen = Camera::project(std::slice::from_ref(cam), &tensor(pts, &[1, sphere.len(), 3])).unwrap();
        let frags = rasterize(&screen, &faces, &RasterSettings::new(64, 64)).unwrap();
        frags.ids().to_vec()
    };
    let eye = Camera::orbit_eye(DVec3::ZERO, 30.0, 20.0, 5.0);
    for model in [Projection::Orthographic, Projection::Perspective] {
        let cam = match model {
            Projection::Orthographic => Camera::look_at_orthographic(eye, DVec3::ZERO, DVec3::Y, 1.0, 64, 64),
            Projection::Perspective => Camera::look_at_perspective(eye, DVec3::ZERO, DVec3::Y, 30.0, 64, 64),
        };
        let base = render(&world, &cam);
        // Translating the world and the camera together changes nothing.
        let shift = DVec3::new(3.0, -2.0, 7.5);
        let moved: Vec<f64> = world.chunks(3).flat_map(|v| [v[0] + shift.x, v[1] + shift.y, v[2] + shift.z]).collect();
        let cam_moved = Camera {
            world_to_camera: (cam.world_to_camera() * DMat4::from_translation(-shift)).transpose().to_cols_array_2d(),
            ..cam.clone()
        };
        assert_eq!(render(&moved, &cam_moved), base, "{model:?} translation");
        // Scaling the world about the origin, with the camera distance (perspective) or the
        // focal length (orthographic) scaled to match, changes nothing.
        let s = 2.5;
        let scaled: Vec<f64> = world.iter().map(|v| v * s).collect();
        let cam_scaled = match model {
            Projection::Orthographic => Camera { fx: cam.fx / s, fy: cam.fy / s, ..cam.clone() },
            Projection::Perspective => Camera::look_at_perspective(eye * s, DVec3::ZERO, DVec3::Y, 30.0, 64, 64),
        };
        let diff = render(&scaled, &cam_scaled).iter().zip(&base).filter(|(a, b)| a != b).count();
        assert!(diff <= 2, "{model:?} scale: {diff} ids differ (rounding at exact edges only)");
        // Shifting the principal point by whole pixels shifts the image.
        let cam_shift = Camera { cx: cam.cx + 5.0, cy: cam.cy - 3.0, ..cam.clone() };
        let shifted = render(&world, &cam_shift);
        for r in 3..61 {
            for c in 0..59 {
                assert_eq!(shifted[(r - 3) * 64 + c + 5], base[r * 64 + c], "{model:?} principal point");
            }
        }
    }
}

#[test]
fn batch_equals_separate_renders_and_is_deterministic() {
    let (x, faces) = random_triangles(21, 3, 15, 20.0, 20.0, 6.0);
    let nv = 45;
    let cols = random_unit(22, 3 * nv * 3);
    let settings = RasterSettings::for_sigma(20, 20, 6, 4e-3);
    let all = tensor(&x, &[3, nv, 3]);
    let frags = rasterize(&all, &faces, &settings).unwrap();
    let out: Vec<f64> = layered_rgb(&all, &tensor(&cols, &[3, nv, 3]), &frags, 4e-3, &[0.1, 0.2, 0.3])
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    for b in 0..3 {
        let one = tensor(&x[b * nv * 3..(b + 1) * nv * 3], &[1, nv, 3]);
        let f1 = rasterize(&one, &faces, &settings).unwrap();
        let o1: Vec<f64> =
            layered_rgb(&one, &tensor(&cols[b * nv * 3..(b + 1) * nv * 3], &[1, nv, 3]), &f1, 4e-3, &[0.1, 0.2, 0.3])
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1()
                .unwrap();
        assert_eq!(&out[b * 400 * 4..(b + 1) * 400 * 4], &o1[..]);
    }
    let again = rasterize(&all, &faces, &settings).unwrap();
    assert_eq!(frags.ids(), again.ids());
}

#[test]
fn ties_are_broken_by_face_index() {
    // 10 identical faces: every pixel lists them in index order.
    let v = vec![0.0, 0.0, 1.0, 8.0, 0.0, 1.0, 0.0, 8.0, 1.0];
    let faces = Faces::new(vec![[0, 1, 2]; 10], 3).unwrap();
    let frags = rasterize(&tensor(&v, &[1, 3, 3]), &faces, &RasterSettings::new(8, 8).with_faces_per_pixel(4)).unwrap();
    assert_eq!((0..4).map(|k| frags.face_at(0, 1, 1, k)).collect::<Vec<_>>(), vec![Some(0), Some(1), Some(2), Some(3)]);
}

#[test]
fn fragment_details_have_pytorch3d_semantics() {
    let (v, faces) = rect(2.0, 2.0, 6.0, 6.0, 3.0);
    let t = tensor(&v, &[1, 4, 3]);
    let s = RasterSettings::new(8, 8).with_faces_per_pixel(2).with_blur_radius(0.5);
    let d = rasterize(&t, &faces, &s).unwrap().details(&t).unwrap();
    let dists: Vec<f64> = d.dists.flatten_all().unwrap().to_vec1().unwrap();
    let zbuf: Vec<f64> = d.zbuf.flatten_all().unwrap().to_vec1().unwrap();
    let p2f: Vec<i64> = d.pix_to_face.flatten_all().unwrap().to_vec1().unwrap();
    // Pixel (row 3, col 4), centre (4.5, 3.5): inside the upper triangle, √½ px from the
    // diagonal, outside the lower one by as much: ∓½ px² = ∓1/32 NDC² for an 8-px image
    // (4 px per NDC unit).
    let i = (3 * 8 + 4) * 2;
    assert!(p2f[i] >= 0 && p2f[i + 1] >= 0);
    assert!(zbuf[i] == 3.0 && zbuf[i + 1] == 3.0);
    let mut pair = [dists[i], dists[i + 1]];
    pair.sort_by(f64::total_cmp);
    assert!((pair[0] + 1.0 / 32.0).abs() < 1e-12 && (pair[1] - 1.0 / 32.0).abs() < 1e-12, "{pair:?}");
    // Pixel (row 0, col 4): 1.5 px above the square: +(1.5/4)² for the face along the top.
    let j = 4 * 2;
    assert!((dists[j] - (1.5f64 / 4.0).powi(2)).abs() < 1e-12, "{}", dists[j]);
    let bary: Vec<f64> = d.bary_coords.flatten_all().unwrap().to_vec1().unwrap();
    let sum: f64 = bary[j * 3..j * 3 + 3].iter().sum();
    assert!((sum - 1.0).abs() < 1e-12 && bary[j * 3..j * 3 + 3].iter().all(|&b| b >= 0.0));
}

#[test]
fn bad_input_gives_typed_errors() {
    let dev = Device::Cpu;
    let (v, faces) = rect(1.0, 1.0, 5.0, 5.0, 1.0);
    let t = tensor(&v, &[1, 4, 3]);
    // Empty meshes and out-of-range indices.
    assert!(matches!(Faces::new(vec![], 4), Err(RenderError::EmptyMesh { .. })));
    assert!(matches!(Faces::new(vec![[0, 1, 2]], 0), Err(RenderError::EmptyMesh { .. })));
    assert!(matches!(Faces::new(vec![[0, 1, 7]], 4), Err(RenderError::FaceIndexOutOfRange { face: 0, index: 7, .. })));
    let neg = Tensor::new(&[[0i64, -1, 2]], &dev).unwrap();
    assert!(matches!(Faces::from_tensor(&neg, 3), Err(RenderError::FaceIndexOutOfRange { index: -1, .. })));
    // K = 0, zero-size and absurd images, negative blur.
    for s in [
        RasterSettings::new(8, 8).with_faces_per_pixel(0),
        RasterSettings::new(0, 8),
        RasterSettings::new(8, 0),
        RasterSettings::new(100_000, 8),
        RasterSettings::new(8, 8).with_blur_radius(-1.0),
        RasterSettings::new(8, 8).with_blur_radius(f64::NAN),
    ] {
        assert!(matches!(rasterize(&t, &faces, &s), Err(RenderError::InvalidSetting(_))), "{s:?}");
    }
    // NaN vertices.
    let mut bad = v.clone();
    bad[4] = f64::NAN;
    assert!(matches!(
        rasterize(&tensor(&bad, &[1, 4, 3]), &faces, &RasterSettings::new(8, 8)),
        Err(RenderError::NonFinite { what: "position", batch: 0, vertex: 1 })
    ));
    // Wrong shapes and dtypes.
    assert!(matches!(
        rasterize(&tensor(&v, &[4, 3]), &faces, &RasterSettings::new(8, 8)),
        Err(RenderError::Shape { .. })
    ));
    assert!(matches!(
        rasterize(&tensor(&v[..9], &[1, 3, 3]), &faces, &RasterSettings::new(8, 8)),
        Err(RenderError::Shape { .. })
    ));
    let ints = Tensor::zeros((1, 4, 3), DType::U32, &dev).unwrap();
    assert!(matches!(rasterize(&ints, &faces, &RasterSettings::new(8, 8)), Err(RenderError::DType { .. })));
    let frags = rasterize(&t, &faces, &RasterSettings::new(8, 8)).unwrap();
    assert!(matches!(soft_silhouette(&t, &frags, 0.0), Err(RenderError::InvalidSetting(_))));
    assert!(matches!(soft_silhouette(&t, &frags, f64::INFINITY), Err(RenderError::InvalidSetting(_))));
    let cols = tensor(&[0.5; 12], &[1, 4, 3]);
    assert!(matches!(layered_rgb(&t, &cols, &frags, 1e-4, &[0.0; 2]), Err(RenderError::Shape { .. })));
    assert!(matches!(
        layered_rgb(&t, &tensor(&[0.5; 8], &[1, 4, 2]), &frags, 1e-4, &[0.0; 3]),
        Err(RenderError::Shape { .. })
    ));
    let mut nan_cols = vec![0.5; 12];
    nan_cols[7] = f64::NAN;
    assert!(matches!(
        layered_rgb(&t, &tensor(&nan_cols, &[1, 4, 3]), &frags, 1e-4, &[0.0; 3]),
        Err(RenderError::NonFinite { what: "colour", vertex: 2, .. })
    ));
    // Bad cameras.
    let broken = Camera { fx: 0.0, ..Camera::artic3d_default(8, 8) };
    assert!(matches!(Camera::project(&[broken], &t), Err(RenderError::InvalidCamera(_))));
    let two =
        [Camera::artic3d_default(8, 8), Camera::look_at_perspective(DVec3::Z * 5.0, DVec3::ZERO, DVec3::Y, 40.0, 8, 8)];
    assert!(matches!(
        Camera::project(&two, &tensor(&[v.clone(), v.clone()].concat(), &[2, 4, 3])),
        Err(RenderError::InvalidCamera(_))
    ));
    assert!(matches!(Camera::project(&[], &t), Err(RenderError::InvalidCamera(_))));
}

#[test]
fn degenerate_hidden_and_offscreen_geometry_is_documented_empty() {
    // Degenerate (zero-area) faces, faces behind the camera and geometry outside the image
    // are skipped: empty fragments, a zero silhouette and zero gradients.
    let deg = vec![1.0, 1.0, 1.0, 5.0, 5.0, 1.0, 3.0, 3.0, 1.0];
    let behind = vec![0.0, 0.0, -1.0, 8.0, 0.0, -1.0, 0.0, 8.0, -1.0];
    let outside = vec![100.0, 100.0, 1.0, 120.0, 100.0, 1.0, 100.0, 120.0, 1.0];
    let faces = Faces::new(vec![[0, 1, 2]], 3).unwrap();
    for v in [deg, behind, outside] {
        let var = candle_core::Var::from_tensor(&tensor(&v, &[1, 3, 3])).unwrap();
        let sigma = 1e-2;
        let frags = rasterize(var.as_tensor(), &faces, &RasterSettings::for_sigma(8, 8, 4, sigma)).unwrap();
        assert_eq!(frags.num_fragments(), 0);
        let sil = soft_silhouette(var.as_tensor(), &frags, sigma).unwrap();
        assert_eq!(sil.sum_all().unwrap().to_scalar::<f64>().unwrap(), 0.0);
        let g = sil.sum_all().unwrap().backward().unwrap();
        let g: Vec<f64> = g.get(var.as_tensor()).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        assert!(g.iter().all(|&x| x == 0.0));
        let frame = &hard_render(var.as_tensor(), &frags).unwrap()[0];
        assert_eq!(frame.coverage(), 0);
        assert!(frame.vertex_visibility(faces.indices(), 3).iter().all(|v| !v));
    }
    // A camera looking away from the geometry sees nothing.
    let (sphere, tris) = artic3d_render::icosphere(1);
    let faces = Faces::new(tris, sphere.len()).unwrap();
    let world: Vec<f64> = sphere.iter().flat_map(|v| v.map(|c| f64::from(c) * 0.5)).collect();
    let away =
        Camera::look_at_perspective(DVec3::new(0.0, 0.0, 5.0), DVec3::new(0.0, 0.0, 10.0), DVec3::Y, 40.0, 16, 16);
    let screen = Camera::project(&[away], &tensor(&world, &[1, sphere.len(), 3])).unwrap();
    assert_eq!(rasterize(&screen, &faces, &RasterSettings::new(16, 16)).unwrap().num_fragments(), 0);
}

#[test]
fn hard_render_outputs_labels_and_visibility() {
    // Two overlapping squares: the nearer (z = 1, part 1) hides part of the farther (part 0).
    let v = vec![
        0.0, 0.0, 2.0, 6.0, 0.0, 2.0, 6.0, 6.0, 2.0, 0.0, 6.0, 2.0, 3.0, 3.0, 1.0, 8.0, 3.0, 1.0, 8.0, 8.0, 1.0, 3.0,
        8.0, 1.0, 20.0, 20.0, 1.0,
    ];
    let faces = Faces::new(vec![[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]], 9).unwrap();
    let t = tensor(&v, &[1, 9, 3]);
    let frags = rasterize(&t, &faces, &RasterSettings::new(8, 8)).unwrap();
    let frame = &hard_render(&t, &frags).unwrap()[0];
    let labels = frame.labels(&[0, 0, 1, 1]);
    assert_eq!(labels[0], Some(0));
    assert_eq!(labels[4 * 8 + 4], Some(1));
    assert_eq!(labels[7 * 8], None);
    assert_eq!(frame.depth[4 * 8 + 4], 1.0);
    assert!(frame.depth[7 * 8].is_infinite());
    let vis = frame.vertex_visibility(faces.indices(), 9);
    assert_eq!(vis, vec![true, true, true, true, true, true, true, true, false]);
    let attrs: Vec<f32> = (0..9).flat_map(|i| [i as f32, 1.0]).collect();
    let img = frame.interpolate(faces.indices(), &attrs, &[-1.0, 0.0]).unwrap();
    assert_eq!(&img[(7 * 8) * 2..(7 * 8) * 2 + 2], &[-1.0, 0.0]);
    assert!((img[(4 * 8 + 4) * 2 + 1] - 1.0).abs() < 1e-6);
}

#[test]
fn soft_coverage_of_a_triangle_matches_the_analytic_integrals() {
    // One generic right triangle (legs 20 and 19.3 px) in a 40×40 image; σ = 4 px².
    let v = vec![10.0, 10.0, 1.0, 30.0, 10.0, 1.0, 10.0, 29.3, 1.0];
    let faces = Faces::new(vec![[0, 1, 2]], 3).unwrap();
    let (area, perimeter) = (20.0 * 19.3 / 2.0, 20.0 + 19.3 + (20.0f64 * 20.0 + 19.3 * 19.3).sqrt());
    let sigma = 0.01;
    let sigma_px = sigma * 400.0;
    let pi = std::f64::consts::PI;
    let settings = RasterSettings::for_sigma(40, 40, 8, sigma);
    let var = candle_core::Var::from_tensor(&tensor(&v, &[1, 3, 3])).unwrap();
    let frags = rasterize(var.as_tensor(), &faces, &settings).unwrap();
    let white = tensor(&[1.0; 9], &[1, 3, 3]);
    let rgba = layered_rgb(var.as_tensor(), &white, &frags, sigma, &[0.0; 3]).unwrap();
    let alpha = rgba.narrow(3, 3, 1).unwrap().sum_all().unwrap();
    // exp(−d²/σ) outside: a strip of √(πσ)/2 per unit of perimeter plus corner sectors whose
    // exterior angles sum to 2π (πσ in all). The blur cut-off at ½·ln(1e4)·σ drops < 1%.
    let band = (pi * sigma_px).sqrt() / 2.0;
    let expect = area + perimeter * band + pi * sigma_px;
    let got = alpha.to_scalar::<f64>().unwrap();
    assert!((got - expect).abs() / expect < 0.015, "layered Σα = {got}, analytic {expect}");
    // Gradients: d/ds of scaling about the centroid is 2·area + perimeter·band; a rigid
    // translation changes the continuous integral not at all, and the pixel-sampled sum only
    // by sampling ripple (well under 0.2% of the scale derivative).
    let g: Vec<f64> = alpha.backward().unwrap().get(var.as_tensor()).unwrap().flatten_all().unwrap().to_vec1().unwrap();
    let c = [(10.0 + 30.0 + 10.0) / 3.0, (10.0 + 10.0 + 29.3) / 3.0];
    let ds: f64 = (0..3).map(|i| g[i * 3] * (v[i * 3] - c[0]) + g[i * 3 + 1] * (v[i * 3 + 1] - c[1])).sum();
    let want = 2.0 * area + perimeter * band;
    assert!((ds - want).abs() / want < 0.02, "dΣα/ds = {ds}, analytic {want}");
    let (tx, ty): (f64, f64) = (g.iter().step_by(3).sum(), g.iter().skip(1).step_by(3).sum());
    assert!(tx.abs() < 2e-3 * want && ty.abs() < 2e-3 * want, "translation gradient ({tx}, {ty})");
    // The sigmoid profile is odd about a straight edge, so only the corners remain: outside,
    // sectors of total angle 2π; inside, the inner parallel band shrinks at a rate of
    // 2·Σ cot(θᵢ/2). Each contributes ∫ sigmoid(−t²/σ)·t dt = σ·ln2/2 per radian-equivalent:
    // Σα = area + (π + Σ cot(θᵢ/2))·σ·ln 2.
    let angles = [pi / 2.0, (19.3f64 / 20.0).atan(), (20.0f64 / 19.3).atan()];
    let cot_sum: f64 = angles.iter().map(|t| 1.0 / (t / 2.0).tan()).sum();
    let expect = area + (pi + cot_sum) * sigma_px * 2f64.ln();
    let sil = soft_silhouette(var.as_tensor(), &frags, sigma).unwrap().sum_all().unwrap().to_scalar::<f64>().unwrap();
    assert!((sil - expect).abs() / expect < 0.01, "sigmoid Σα = {sil}, analytic {expect}");
}
