//! T-DASS's correspondences from rasterization: a known rigid motion of a rendered mesh is
//! recovered to a small fraction of a pixel under orthographic and perspective cameras
//! (checked against an independent ray cast), a translation in the image plane gives the
//! shifted identity flow at latent resolution, and the ping-pong bookkeeping.

use artic3d_core::animation::{correspondences, distinct_prefix, playback_order, sequence_flows};
use artic3d_render::preview::render_hard;
use artic3d_render::{Camera, Faces, Projection, icosphere};
use glam::{DMat4, DQuat, DVec3, Vec3};

/// A lumpy ellipsoid (no symmetry that could hide a wrong correspondence).
fn mesh() -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let (v, f) = icosphere(3);
    let verts = v
        .iter()
        .map(|p| {
            let p = Vec3::from_array(*p);
            let bump = 1.0 + 0.15 * (3.0 * p.x).sin() * (2.0 * p.y).cos();
            Vec3::new(0.7 * p.x, 0.45 * p.y, 0.5 * p.z) * bump
        })
        .collect();
    (verts, f)
}

fn rigid() -> DMat4 {
    let axis = DVec3::new(0.3, 1.0, 0.2).normalize();
    DMat4::from_rotation_translation(DQuat::from_axis_angle(axis, 12f64.to_radians()), DVec3::new(0.1, -0.05, 0.08))
}

/// The world point where the ray through pixel position `(u, v)` meets the plane of
/// triangle `tri` (world coordinates).
fn ray_hit(cam: &Camera, u: f64, v: f64, tri: [DVec3; 3]) -> DVec3 {
    let m = cam.world_to_camera();
    let t = tri.map(|p| m.transform_point3(p));
    let (x, y) = ((u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy);
    let (origin, dir) = match cam.model {
        Projection::Orthographic => (DVec3::new(x, y, 0.0), DVec3::Z),
        Projection::Perspective => (DVec3::ZERO, DVec3::new(x, y, 1.0)),
    };
    let n = (t[1] - t[0]).cross(t[2] - t[0]);
    let s = (t[0] - origin).dot(n) / dir.dot(n);
    m.inverse().transform_point3(origin + dir * s)
}

fn check(cam: &Camera, size: usize) -> (f64, f64) {
    let (a, faces) = mesh();
    let motion = rigid();
    let b: Vec<Vec3> = a.iter().map(|p| motion.transform_point3(p.as_dvec3()).as_vec3()).collect();
    let frame = render_hard(&b, &Faces::new(faces.clone(), b.len()).unwrap(), cam, size, size).unwrap();
    let corr = correspondences(&frame, &faces, &b, &a, cam).unwrap();
    let inv = motion.inverse();
    let (mut worst, mut centroid_sum, mut n) = (0f64, 0f64, 0usize);
    for (p, (id, got)) in frame.face_ids.iter().zip(&corr.points).enumerate() {
        let Some(f) = id else {
            assert!(got.is_none());
            continue;
        };
        let got = got.expect("a covered pixel has a correspondence");
        let (u, v) = ((p % size) as f64 + 0.5, (p / size) as f64 + 0.5);
        let tri = faces[*f as usize];
        let hit = ray_hit(cam, u, v, tri.map(|i| b[i as usize].as_dvec3()));
        let (tu, tv, _) = cam.project_point(inv.transform_point3(hit));
        worst = worst.max((f64::from(got[0]) - tu).hypot(f64::from(got[1]) - tv));
        // The reference's correspondence: the face's centroid in the other pose.
        let c = tri.iter().map(|&i| a[i as usize].as_dvec3()).sum::<DVec3>() / 3.0;
        let (cu, cv, _) = cam.project_point(c);
        centroid_sum += (cu - tu).hypot(cv - tv);
        n += 1;
    }
    assert!(n > size * size / 8, "the mesh covers only {n} pixels");
    (worst, centroid_sum / n as f64)
}

#[test]
fn a_known_rigid_motion_is_recovered_to_a_fraction_of_a_pixel() {
    let size = 128;
    let ortho = Camera::look_at_orthographic(DVec3::new(0.0, 0.3, 5.0), DVec3::ZERO, DVec3::Y, 1.0, size, size);
    let persp = Camera::look_at_perspective(DVec3::new(0.4, 0.3, 2.5), DVec3::ZERO, DVec3::Y, 35.0, size, size);
    for (name, cam) in [("orthographic", ortho), ("perspective", persp)] {
        let (worst, centroid) = check(&cam, size);
        eprintln!("{name}: barycentric worst {worst:.2e} px; face centroid mean {centroid:.3} px");
        assert!(worst < 1e-2, "{name}: worst correspondence error {worst} px");
        assert!(centroid > 10.0 * worst, "{name}: the centroid is as good ({centroid} px)?");
    }
}

#[test]
fn an_image_plane_translation_gives_the_shifted_identity_at_latent_resolution() {
    let (size, cell) = (96, 8);
    let cam = Camera::look_at_orthographic(DVec3::new(0.0, 0.0, 5.0), DVec3::ZERO, DVec3::Y, 1.0, size, size);
    let (a, faces) = mesh();
    for (dx, dy) in [(0.0, 0.0), (3.2, -1.6)] {
        // World +x is image +u; world +y is image −v (the camera looks down −z with +y up).
        let shift = Vec3::new((dx / cam.fx) as f32, (-dy / cam.fy) as f32, 0.0);
        let b: Vec<Vec3> = a.iter().map(|p| *p + shift).collect();
        let flows = sequence_flows(&faces, &[a.clone(), b], &cam, size, cell).unwrap();
        assert_eq!((flows.forward.len(), flows.backward.len()), (1, 1));
        let l = size / cell;
        let (mut full, mut partial, mut empty) = (0, 0, 0);
        for (flow, sign) in [(&flows.forward[0], -1.0), (&flows.backward[0], 1.0)] {
            for (i, (g, v)) in flow.grid.iter().zip(&flow.valid).enumerate() {
                let (r, c) = (i / l, i % l);
                let centre = [(2 * c + 1) as f64 / l as f64 - 1.0, (2 * r + 1) as f64 / l as f64 - 1.0];
                if *v == 1.0 {
                    full += 1;
                    let want = [centre[0] + sign * 2.0 * dx / size as f64, centre[1] + sign * 2.0 * dy / size as f64];
                    let err = (f64::from(g[0]) - want[0]).abs().max((f64::from(g[1]) - want[1]).abs());
                    assert!(err * size as f64 / 2.0 < 1e-3, "cell ({r}, {c}): {g:?} vs {want:?}");
                } else if *v == 0.0 {
                    empty += 1;
                } else {
                    partial += 1;
                }
            }
        }
        assert!(full > 20 && partial > 10 && empty > 10, "{full} full, {partial} partial, {empty} empty cells");
    }
    assert!(sequence_flows(&faces, &[a.clone(), a.clone()], &cam, size, 7).is_err());
    assert!(sequence_flows(&faces, &[], &cam, size, 8).is_err());
}

#[test]
fn ping_pong_playback_is_tuned_once_per_pose() {
    let pose = |x: f32| vec![Vec3::splat(x); 3];
    let distinct: Vec<Vec<Vec3>> = (0..5).map(|i| pose(i as f32)).collect();
    let order = playback_order(5, 8);
    assert_eq!(order, vec![0, 1, 2, 3, 4, 3, 2, 1]);
    let playback: Vec<Vec<Vec3>> = order.iter().map(|&i| distinct[i].clone()).collect();
    assert_eq!(distinct_prefix(&playback), 5);
    assert_eq!(distinct_prefix(&distinct), 5);
    let mut once = playback.clone();
    once[6] = pose(9.0);
    assert_eq!(distinct_prefix(&once), 8);
}

/// A deterministic codec whose answer is known: 8 × 8 average pooling (3 latent channels),
/// decoded by nearest upsampling.
struct PoolCodec;

impl artic3d_diffusion::LatentCodec for PoolCodec {
    fn encode(
        &self,
        x: &candle_core::Tensor,
        _: &mut artic3d_diffusion::NoiseSource,
    ) -> artic3d_diffusion::Result<candle_core::Tensor> {
        let (b, c, h, w) = x.dims4()?;
        Ok(x.reshape((b, c, h / 8, 8, w / 8, 8))?.mean(5)?.mean(3)?)
    }
    fn decode(&self, z: &candle_core::Tensor) -> artic3d_diffusion::Result<candle_core::Tensor> {
        let (_, _, h, w) = z.dims4()?;
        Ok(z.upsample_nearest2d(h * 8, w * 8)?)
    }
    fn downscale(&self) -> usize {
        8
    }
}

#[test]
fn tdass_on_rendered_frames_removes_a_flicker() {
    use artic3d_diffusion::{Dass, LatentCodec, NoiseSchedule, NoiseSource, PointMassDenoiser, TdassConfig};
    let size = 64;
    let cam = Camera::look_at_orthographic(DVec3::new(0.0, 0.2, 5.0), DVec3::ZERO, DVec3::Y, 1.0, size, size);
    let (a, faces) = mesh();
    let k = 6;
    // The mesh turning 4° a frame, shaded by its height (a texture that moves with it).
    let poses: Vec<Vec<Vec3>> = (0..k)
        .map(|v| {
            let m = DMat4::from_rotation_y((4.0 * v as f64).to_radians());
            a.iter().map(|p| m.transform_point3(p.as_dvec3()).as_vec3()).collect()
        })
        .collect();
    let shade = |v: usize, flicker: f32| {
        let f = render_hard(&poses[v], &Faces::new(faces.clone(), a.len()).unwrap(), &cam, size, size).unwrap();
        let heights: Vec<f32> = a.iter().map(|p| 0.5 + 0.8 * p.y).collect();
        let h = f.interpolate(&faces, &heights, &[1.0]).unwrap();
        image::RgbImage::from_fn(size as u32, size as u32, |x, y| {
            let i = y as usize * size + x as usize;
            let g = if f.face_ids[i].is_some() { (h[i] + flicker).clamp(0.0, 1.0) } else { 1.0 };
            image::Rgb([(g * 255.0) as u8, (g * 200.0) as u8, (g * 120.0) as u8])
        })
    };
    let clean: Vec<image::RgbImage> = (0..k).map(|v| shade(v, 0.0)).collect();
    let flickering: Vec<image::RgbImage> = (0..k).map(|v| shade(v, if v % 2 == 0 { 0.15 } else { -0.15 })).collect();
    let to_tensor = |frames: &[image::RgbImage]| {
        let data: Vec<f32> = frames
            .iter()
            .flat_map(|f| (0..3).flat_map(move |c| f.pixels().map(move |p| f32::from(p[c]) / 255.0)))
            .collect();
        candle_core::Tensor::from_vec(data, (k, 3, size, size), &candle_core::Device::Cpu).unwrap()
    };
    let schedule = NoiseSchedule::stable_diffusion();
    let codec = PoolCodec;
    let clean_latents = codec.encode(&to_tensor(&clean), &mut NoiseSource::new(0)).unwrap();
    let denoiser = PointMassDenoiser::new(clean_latents, schedule.clone());
    let dass = Dass { codec: &codec, score: &denoiser, schedule: &schedule };
    let cfg = TdassConfig { batch: k, ..TdassConfig::default() };
    let device = candle_core::Device::Cpu;
    let tuned = artic3d_core::animation::fine_tune_frames(
        &faces,
        &poses,
        &flickering,
        &cam,
        &dass,
        &cfg,
        3,
        &device,
        |_, _| {},
    )
    .unwrap();
    let r = &tuned.report;
    eprintln!("rendered frames: temporal loss {:.5} → {:.5}", r.temporal_before, r.temporal_after);
    assert!(r.temporal_after < 0.5 * r.temporal_before, "temporal loss {} → {}", r.temporal_before, r.temporal_after);
    // The fine-tuned frames are nearer the clean ones than the flickering input (the
    // decoder is blocky, so compare block means: the codec's own view).
    let dist = |frames: &[image::RgbImage]| {
        let z = codec.encode(&to_tensor(frames), &mut NoiseSource::new(0)).unwrap();
        let c = codec.encode(&to_tensor(&clean), &mut NoiseSource::new(0)).unwrap();
        (z - c).unwrap().sqr().unwrap().mean_all().unwrap().to_scalar::<f32>().unwrap()
    };
    let (before, after) = (dist(&flickering), dist(&tuned.frames));
    assert!(after < 0.5 * before, "distance to the clean frames {before} → {after}");
}
