//! The depth-reversal ambiguity of orthographic silhouettes (deliberate addition).
//!
//! A left/right-symmetric animal seen from azimuth `a` and tilt `t` has exactly the same
//! orthographic silhouette as its mirror-posed twin seen from `π − a` and `−t` (the camera
//! ray order is reversed: what was near is far). Silhouettes and the 2D chamfer cannot tell
//! the two apart, and a collection that mixes them transfers left limbs onto right ones.
//! The colours can: a surface point should look alike in every image that sees it. This
//! module samples each image's colours onto the visible vertices under both readings and
//! picks, for every image, the reading that agrees best with the others.

use artic3d_render::{Faces, RasterSettings, hard_render, rasterize};
use candle_core::{DType, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::data::Observations;
use crate::error::Result;
use crate::model::{ArticulatedModel, part_faces, sphere_tensor, to_screen};
use crate::sphere::SphereMesh;

/// Per image, per vertex: the sampled colour of visible vertices.
type Samples = Vec<Vec<Option<[f32; 3]>>>;

fn sample_visible(model: &ArticulatedModel, obs: &Observations, sphere: &SphereMesh, deform: bool) -> Result<Samples> {
    let n = model.num_instances();
    let ids: Vec<usize> = (0..n).collect();
    let x = sphere_tensor(sphere, model.device())?;
    let posed = model.forward(&model.mlp, &ids, sphere, &x, deform, 10)?;
    let size = obs.size;
    let screen = to_screen(&posed.verts, size)?.to_dtype(DType::F32)?;
    let nb = model.num_parts();
    let nv = nb * sphere.num_verts();
    let faces = Faces::new(part_faces(sphere, nb), nv)?;
    let frags = rasterize(&screen, &faces, &RasterSettings::new(size, size))?;
    let frames = hard_render(&screen, &frags)?;
    let uv = screen.to_vec3::<f32>()?;
    let mut out = Vec::with_capacity(n);
    for (i, frame) in frames.iter().enumerate() {
        let vis = frame.vertex_visibility(faces.indices(), nv);
        let rgb = &obs.rgb_values[i];
        let mask = &obs.mask_values[i];
        // Normalise by the mean foreground colour: lighting and exposure differ per image.
        let mut mean = [0f32; 3];
        let mut cnt = 0f32;
        for (p, &m) in mask.iter().enumerate() {
            if m > 0.5 {
                for c in 0..3 {
                    mean[c] += rgb[p * 3 + c];
                }
                cnt += 1.0;
            }
        }
        let mean = mean.map(|m| (m / cnt.max(1.0)).max(1e-3));
        out.push(
            (0..nv)
                .map(|k| {
                    if !vis[k] {
                        return None;
                    }
                    let (u, v) = (uv[i][k][0], uv[i][k][1]);
                    let (x, y) = (u.floor() as i64, v.floor() as i64);
                    if x < 0 || y < 0 || x >= size as i64 || y >= size as i64 {
                        return None;
                    }
                    let p = y as usize * size + x as usize;
                    (mask[p] > 0.5).then(|| [0, 1, 2].map(|c| rgb[p * 3 + c] / mean[c]))
                })
                .collect(),
        );
    }
    Ok(out)
}

/// The twin reading of every instance: global `(g0, −g1, π − g2)`, bone angles taken from
/// the mirror bone with the Y and Z angles negated. Returns (global, absolute bone angles).
fn twin_params(model: &ArticulatedModel) -> Result<(Tensor, Tensor)> {
    let p = &model.instances;
    let rot = p.global_rot.as_tensor();
    let sign = Tensor::new(&[1f32, -1.0, -1.0], rot.device())?;
    let shift = Tensor::new(&[0f32, 0.0, std::f32::consts::PI], rot.device())?;
    let twin_rot = rot.broadcast_mul(&sign)?.broadcast_add(&shift)?;
    let theta = p.bone_rot.as_tensor().broadcast_add(&model.bone_rot_rest.unsqueeze(0)?)?;
    let mirror: Vec<u32> = model.skeleton.bone_mirror().iter().map(|&b| b as u32).collect();
    let idx = Tensor::new(mirror.as_slice(), rot.device())?;
    let bone_sign = Tensor::new(&[-1f32, -1.0, 1.0], rot.device())?;
    let twin_theta = theta.index_select(&idx, 1)?.broadcast_mul(&bone_sign)?;
    Ok((twin_rot, twin_theta))
}

fn cost(samples: &[&Samples], choice: &[usize], skip: Option<usize>, image: usize, option: usize) -> f64 {
    // Mean squared distance of image `image` read as `option` to the consensus of the others.
    let nv = samples[0][0].len();
    let mut total = 0f64;
    let mut count = 0usize;
    for v in 0..nv {
        let Some(c) = samples[option][image][v] else { continue };
        let mut sum = [0f64; 3];
        let mut k = 0usize;
        for (j, &t) in choice.iter().enumerate() {
            if Some(j) == skip {
                continue;
            }
            if let Some(o) = samples[t][j][v] {
                for ch in 0..3 {
                    sum[ch] += f64::from(o[ch]);
                }
                k += 1;
            }
        }
        if k == 0 {
            continue;
        }
        total += (0..3).map(|ch| (f64::from(c[ch]) - sum[ch] / k as f64).powi(2)).sum::<f64>();
        count += 1;
    }
    if count == 0 { 0.0 } else { total / count as f64 }
}

/// Chooses, for every instance, between its current reading and its depth-reversed twin by
/// colour consistency across images, applies the choice, and returns which instances were
/// flipped.
///
/// # Errors
/// Tensor and render errors.
pub fn resolve_twins(model: &mut ArticulatedModel, obs: &Observations, level: u32, deform: bool, seed: u64) -> Result<Vec<bool>> {
    let n = model.num_instances();
    if n < 3 {
        return Ok(vec![false; n]);
    }
    let sphere = SphereMesh::icosphere(level);
    let keep_rot = model.instances.global_rot.as_tensor().copy()?;
    let keep_bone = model.instances.bone_rot.as_tensor().copy()?;
    let a = sample_visible(model, obs, &sphere, deform)?;
    let (twin_rot, twin_theta) = twin_params(model)?;
    let twin_bone = twin_theta.broadcast_sub(&model.bone_rot_rest.unsqueeze(0)?)?;
    model.instances.global_rot.set(&twin_rot)?;
    model.instances.bone_rot.set(&twin_bone)?;
    let b = sample_visible(model, obs, &sphere, deform)?;
    let samples = [&a, &b];
    // Coordinate descent from random starts; the all-flipped labelling is equivalent (a
    // relabelling of left and right), so the result is aligned with the current majority.
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7717);
    let mut best: Option<(f64, Vec<usize>)> = None;
    for restart in 0..8 {
        let mut choice: Vec<usize> = if restart == 0 { vec![0; n] } else { (0..n).map(|_| rng.random_range(0..2)).collect() };
        for _sweep in 0..6 {
            let mut changed = false;
            for i in 0..n {
                let c0 = cost(&samples, &choice, Some(i), i, 0);
                let c1 = cost(&samples, &choice, Some(i), i, 1);
                let t = usize::from(c1 < c0);
                if t != choice[i] {
                    choice[i] = t;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        let total: f64 = (0..n).map(|i| cost(&samples, &choice, Some(i), i, choice[i])).sum();
        if best.as_ref().is_none_or(|(c, _)| total < *c) {
            best = Some((total, choice));
        }
    }
    let mut choice = best.map(|b| b.1).unwrap_or_else(|| vec![0; n]);
    if choice.iter().sum::<usize>() * 2 > n {
        choice.iter_mut().for_each(|c| *c = 1 - *c);
    }
    let flip: Vec<f32> = choice.iter().map(|&c| c as f32).collect();
    let f = Tensor::from_vec(flip.clone(), n, model.device())?;
    let mix = |keep: &Tensor, twin: &Tensor, shape: Vec<usize>| -> Result<Tensor> {
        let f = f.reshape(shape)?;
        Ok((keep.broadcast_mul(&f.affine(-1.0, 1.0)?)? + twin.broadcast_mul(&f)?)?)
    };
    let nb = model.num_parts();
    let _ = nb;
    model.instances.global_rot.set(&mix(&keep_rot, &twin_rot, vec![n, 1])?)?;
    model.instances.bone_rot.set(&mix(&keep_bone, &twin_bone, vec![n, 1, 1])?)?;
    Ok(choice.iter().map(|&c| c == 1).collect())
}
