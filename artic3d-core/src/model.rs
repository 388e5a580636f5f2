//! The articulated part model (spec §4–§5): forward kinematics, part surfaces, placement,
//! global transform.

use std::collections::HashMap;

use artic3d_skeleton::Skeleton;
use candle_core::{D, DType, Device, IndexOp, Tensor, Var};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::error::{CoreError, Result};
use crate::euler::euler_to_matrix;
use crate::mirror::mirror_map;
use crate::mlp::PartMlps;
use crate::sphere::SphereMesh;

/// Per-instance pose parameters (camera, global pose, bone rotations) for `N` images.
#[derive(Clone, Debug)]
pub struct InstanceParams {
    /// `[N, 3]` Euler ZXY (roll, tilt, azimuth).
    pub global_rot: Var,
    /// `[N, 2]` image-plane translation.
    pub global_trans: Var,
    /// `[N, 1]`; the effective scale is `1 + 0.1·s`.
    pub global_scale: Var,
    /// `[N, nb, 3]` Euler YZX offsets from the rest pose.
    pub bone_rot: Var,
}

/// What one forward pass produces.
#[derive(Clone, Debug)]
pub struct Posed {
    /// `[B, nb·V, 3]` world vertices (parts concatenated).
    pub verts: Tensor,
    /// `[B, nj, 3]` world joints.
    pub joints: Tensor,
    /// `[B, nj, 3]` joints before the global transform.
    pub joints_can: Tensor,
    /// `[B, nb·V, 3]` vertices before the global transform.
    pub verts_can: Tensor,
}

/// The articulated model: the skeleton, the shared shape (part codes and part MLPs), the
/// rest pose, and per-instance pose parameters.
#[derive(Debug)]
pub struct ArticulatedModel {
    /// The skeleton.
    pub skeleton: Skeleton,
    /// The shared part MLPs.
    pub mlp: PartMlps,
    /// `[nb, 2]` part codes (radius, length).
    pub part_codes: Var,
    /// `[nb, 3]` rest-pose Euler offsets (changed only by re-centring).
    pub bone_rot_rest: Tensor,
    /// Per-instance parameters.
    pub instances: InstanceParams,
    /// `None`: the method's orthographic camera; `Some(d)`: a perspective camera at distance
    /// `d` (world units, i.e. half crop widths) on +Z, with the same image of the `Z = 0`
    /// plane (see [`to_screen`]).
    pub camera_distance: Option<f64>,
    device: Device,
    /// `[nj, 3]` rest-joint offsets from the parent (`J_i − J_parent(i)`, row 0 zero).
    offsets: Tensor,
    /// Half-length of each bone.
    half_len: Vec<f32>,
    /// `[nb, 3, 3]` R_init.
    r_init: Tensor,
    mirror: std::sync::Mutex<HashMap<u32, Tensor>>,
    initial_codes: Tensor,
    /// `[nb · d]` the per-part descriptors ψ of the `feat` loss (empty without features).
    part_features: std::sync::Mutex<Vec<f32>>,
    /// The part cluster of every bone, for `part_cent` (empty without clusters).
    bone_clusters: std::sync::Mutex<Vec<usize>>,
}

impl ArticulatedModel {
    /// A model with the reference's initial values for `n` images: azimuths from the
    /// skeleton (or 0), global translation centring the rest joints, scale parameter 0
    /// `init_scale` (the reference uses 1.1), bone rotations 0,
    /// MLPs with the reference initialisation from `seed`.
    ///
    /// # Errors
    /// An invalid skeleton or tensor errors.
    pub fn new(
        skeleton: &Skeleton,
        n: usize,
        azimuth: &[f64],
        init_scale: f64,
        seed: u64,
        device: &Device,
    ) -> Result<Self> {
        skeleton.validate()?;
        if n == 0 {
            return Err(CoreError::NoInputs);
        }
        let nb = skeleton.num_bones();
        let nj = skeleton.num_joints();
        let rest = skeleton.rest_joints();
        let mut off = vec![0f32; nj * 3];
        let mut half_len = vec![0f32; nb];
        for b in 0..nb {
            let (p, c) = skeleton.bone_joints(b);
            let d: Vec<f64> = (0..3).map(|i| rest[c][i] - rest[p][i]).collect();
            for i in 0..3 {
                off[c * 3 + i] = d[i] as f32;
            }
            half_len[b] = ((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() / 2.0) as f32;
        }
        let offsets = Tensor::from_vec(off, (nj, 3), device)?;
        let r: Vec<f32> =
            skeleton.rest_alignment().iter().flat_map(|m| m.iter().flatten().map(|&x| x as f32)).collect();
        let r_init = Tensor::from_vec(r, (nb, 3, 3), device)?;
        let codes: Vec<f32> = skeleton.part_codes().iter().flat_map(|c| [c[0] as f32, c[1] as f32]).collect();
        let initial_codes = Tensor::from_vec(codes, (nb, 2), device)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mlp = PartMlps::new(nb, &mut rng, device)?;
        let mean_x = rest.iter().map(|j| j[0]).sum::<f64>() / nj as f64;
        let mean_y = rest.iter().map(|j| j[1]).sum::<f64>() / nj as f64;
        let az: Vec<f32> = (0..n).map(|i| azimuth.get(i).copied().unwrap_or(0.0) as f32).collect();
        let mut rot = vec![0f32; n * 3];
        for i in 0..n {
            rot[i * 3 + 2] = az[i];
        }
        let trans: Vec<f32> = (0..n).flat_map(|_| [-mean_x as f32, -mean_y as f32]).collect();
        let s = ((init_scale - 1.0) / 0.1) as f32;
        let instances = InstanceParams {
            global_rot: Var::from_tensor(&Tensor::from_vec(rot, (n, 3), device)?)?,
            global_trans: Var::from_tensor(&Tensor::from_vec(trans, (n, 2), device)?)?,
            global_scale: Var::from_tensor(&Tensor::full(s, (n, 1), device)?)?,
            bone_rot: Var::zeros((n, nb, 3), DType::F32, device)?,
        };
        Ok(Self {
            skeleton: skeleton.clone(),
            mlp,
            part_codes: Var::from_tensor(&initial_codes)?,
            bone_rot_rest: Tensor::zeros((nb, 3), DType::F32, device)?,
            instances,
            camera_distance: None,
            device: device.clone(),
            offsets,
            half_len,
            r_init,
            mirror: std::sync::Mutex::new(HashMap::new()),
            initial_codes,
            part_features: std::sync::Mutex::new(Vec::new()),
            bone_clusters: std::sync::Mutex::new(Vec::new()),
        })
    }

    /// `[nb · d]` the per-part descriptors ψ (spec §8.1 `feat_verts`; empty without features).
    pub fn part_features(&self) -> Vec<f32> {
        self.part_features.lock().map(|g| g.clone()).unwrap_or_default()
    }

    /// Replaces ψ.
    pub fn set_part_features(&self, psi: Vec<f32>) {
        if let Ok(mut g) = self.part_features.lock() {
            *g = psi;
        }
    }

    /// The part cluster of every bone (for `part_cent`; empty when unknown).
    pub fn bone_clusters(&self) -> Vec<usize> {
        self.bone_clusters.lock().map(|g| g.clone()).unwrap_or_default()
    }

    /// Replaces the bone-to-cluster assignment.
    pub fn set_bone_clusters(&self, clusters: Vec<usize>) {
        if let Ok(mut g) = self.bone_clusters.lock() {
            *g = clusters;
        }
    }

    /// The device the parameters live on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Number of bones (parts).
    pub fn num_parts(&self) -> usize {
        self.half_len.len()
    }

    /// Number of instances.
    pub fn num_instances(&self) -> usize {
        self.instances.global_rot.dim(0).unwrap_or(0)
    }

    /// Forward kinematics: `θ` `[B, nb, 3]` (offsets + rest, Euler YZX) → joints `[B, nj, 3]`
    /// and bone rotations `[B, nb, 3, 3]` (`R_i = R_parent · E(θ_i)`,
    /// `T_i = R_i (J_i − J_parent) + T_parent`, `T_0 = 0`).
    ///
    /// # Errors
    /// Shape errors.
    pub fn kinematics(&self, theta: &Tensor) -> Result<(Tensor, Tensor)> {
        let b = theta.dim(0)?;
        let nb = self.num_parts();
        let e = euler_to_matrix(theta, "YZX")?; // [B, nb, 3, 3]
        let eye = Tensor::eye(3, DType::F32, &self.device)?.unsqueeze(0)?.repeat((b, 1, 1))?;
        let mut rots: Vec<Tensor> = vec![eye];
        let mut pos: Vec<Tensor> = vec![Tensor::zeros((b, 3), DType::F32, &self.device)?];
        for i in 1..=nb {
            let p = self.skeleton.parents[i];
            let r = rots[p].matmul(&e.i((.., i - 1))?)?;
            let off = self.offsets.i(i)?.reshape((1, 3, 1))?.repeat((b, 1, 1))?;
            let t = (r.matmul(&off)?.squeeze(2)? + &pos[p])?;
            rots.push(r);
            pos.push(t);
        }
        Ok((Tensor::stack(&pos, 1)?, Tensor::stack(&rots[1..], 1)?))
    }

    /// σV for the sphere of `sphere.level`, from the undeformed rest parts with the initial
    /// part codes (computed once per level, as the reference).
    ///
    /// # Errors
    /// Tensor errors.
    pub fn mirror_indices(&self, sphere: &SphereMesh) -> Result<Tensor> {
        let mut cache = self.mirror.lock().map_err(|_| CoreError::Format("mirror cache poisoned".into()))?;
        if let Some(t) = cache.get(&sphere.level) {
            return Ok(t.clone());
        }
        let x = sphere_tensor(sphere, &self.device)?;
        let parts = self.part_surfaces_with(&x, &self.initial_codes, None)?; // [nb, V, 3]
        let theta = Tensor::zeros((1, self.num_parts(), 3), DType::F32, &self.device)?;
        let (joints, _) = self.kinematics(&theta)?;
        let mid = self.bone_midpoints(&joints)?.squeeze(0)?; // [nb, 3]
        let placed = parts.broadcast_add(&mid.unsqueeze(1)?)?;
        let pts: Vec<[f32; 3]> =
            placed.flatten_to(1)?.to_vec2::<f32>()?.into_iter().map(|v| [v[0], v[1], v[2]]).collect();
        let map: Vec<u32> = mirror_map(&pts).into_iter().map(|i| i as u32).collect();
        let t = Tensor::from_vec(map, pts.len(), &self.device)?;
        cache.insert(sphere.level, t.clone());
        Ok(t)
    }

    /// `[B, nb, 3]` midpoints of every bone.
    fn bone_midpoints(&self, joints: &Tensor) -> Result<Tensor> {
        let nb = self.num_parts();
        let parents: Vec<u32> = (0..nb).map(|b| self.skeleton.parents[b + 1] as u32).collect();
        let children: Vec<u32> = (1..=nb as u32).collect();
        let p = joints.index_select(&Tensor::new(parents.as_slice(), &self.device)?, 1)?;
        let c = joints.index_select(&Tensor::new(children.as_slice(), &self.device)?, 1)?;
        Ok(((p + c)? * 0.5)?)
    }

    /// Part surfaces in the part-centred frame `[nb, V, 3]`: `Y = X (+ F(X))`, scaled by
    /// `h_b · (2·clip(c0, .05, 1.5), clip(c1, 1, 2), 2·clip(c0, .05, 1.5))`, rotated by R_init.
    fn part_surfaces_with(&self, x: &Tensor, codes: &Tensor, deform: Option<(&PartMlps, usize)>) -> Result<Tensor> {
        let nb = self.num_parts();
        let base = x.unsqueeze(0)?.repeat((nb, 1, 1))?;
        let y = match deform {
            Some((mlp, stop)) => (&base + mlp.forward(&x.unsqueeze(0)?, stop)?)?,
            None => base,
        };
        let a = (codes.i((.., 0))?.clamp(0.05, 1.5)? * 2.0)?;
        let e = codes.i((.., 1))?.clamp(1.0, 2.0)?;
        let h = Tensor::new(self.half_len.as_slice(), &self.device)?;
        let scale = Tensor::stack(&[&a, &e, &a], 1)?.broadcast_mul(&h.unsqueeze(1)?)?; // [nb, 3]
        let y = y.broadcast_mul(&scale.unsqueeze(1)?)?;
        Ok(y.matmul(&self.r_init.transpose(1, 2)?)?)
    }

    /// The canonical part shapes `[nb, V, 3]` (part-centred, aligned, symmetrised when
    /// deformed), shared by every instance.
    ///
    /// # Errors
    /// Tensor errors.
    pub fn part_surfaces(
        &self,
        mlp: &PartMlps,
        sphere: &SphereMesh,
        x: &Tensor,
        deform: bool,
        stop_at: usize,
    ) -> Result<Tensor> {
        let codes = self.part_codes.as_tensor();
        if !deform {
            return self.part_surfaces_with(x, codes, None);
        }
        let y = self.part_surfaces_with(x, codes, Some((mlp, stop_at)))?;
        let (nb, v) = (y.dim(0)?, y.dim(1)?);
        let flat = y.reshape((nb * v, 3))?;
        let sigma = self.mirror_indices(sphere)?;
        let m = Tensor::new(&[-1f32, 1.0, 1.0], &self.device)?;
        let mirrored = flat.index_select(&sigma, 0)?.broadcast_mul(&m)?;
        Ok(((flat + mirrored)? * 0.5)?.reshape((nb, v, 3))?)
    }

    /// The canonical (pre-global-transform) joints `[B, nj, 3]` and vertices `[B, nb·V, 3]`
    /// for bone rotations `bone_rot` `[B, nb, 3]` (offsets from the rest pose).
    ///
    /// # Errors
    /// Tensor errors.
    pub fn canonical(
        &self,
        mlp: &PartMlps,
        bone_rot: &Tensor,
        sphere: &SphereMesh,
        x: &Tensor,
        deform: bool,
        stop_at: usize,
    ) -> Result<(Tensor, Tensor)> {
        let theta = bone_rot.broadcast_add(&self.bone_rot_rest.unsqueeze(0)?)?;
        let (joints_can, rots) = self.kinematics(&theta)?;
        let parts = self.part_surfaces(mlp, sphere, x, deform, stop_at)?; // [nb, V, 3]
        let mid = self.bone_midpoints(&joints_can)?; // [B, nb, 3]
        // V_b = Y_b · R_bᵀ + m_b
        let posed = parts.unsqueeze(0)?.broadcast_matmul(&rots.transpose(2, 3)?)?.broadcast_add(&mid.unsqueeze(2)?)?;
        let (b, nb, v) = (posed.dim(0)?, posed.dim(1)?, posed.dim(2)?);
        Ok((joints_can, posed.reshape((b, nb * v, 3))?))
    }

    /// The full forward pass for instances `ids` (their poses, then the global transform).
    ///
    /// # Errors
    /// Tensor errors.
    pub fn forward(
        &self,
        mlp: &PartMlps,
        ids: &[usize],
        sphere: &SphereMesh,
        x: &Tensor,
        deform: bool,
        stop_at: usize,
    ) -> Result<Posed> {
        let idx = Tensor::new(ids.iter().map(|&i| i as u32).collect::<Vec<_>>().as_slice(), &self.device)?;
        let p = &self.instances;
        let bone_rot = p.bone_rot.as_tensor().index_select(&idx, 0)?;
        let (joints_can, verts_can) = self.canonical(mlp, &bone_rot, sphere, x, deform, stop_at)?;
        let b = verts_can.dim(0)?;
        let rg = euler_to_matrix(&p.global_rot.as_tensor().index_select(&idx, 0)?, "ZXY")?; // [B, 3, 3]
        let s = ((p.global_scale.as_tensor().index_select(&idx, 0)? * 0.1)? + 1.0)?; // [B, 1]
        let t = p.global_trans.as_tensor().index_select(&idx, 0)?; // [B, 2]
        let t3 = Tensor::cat(&[&t, &Tensor::zeros((b, 1), DType::F32, &self.device)?], 1)?.unsqueeze(1)?;
        let global = |x: &Tensor| -> Result<Tensor> {
            Ok(x.matmul(&rg.transpose(1, 2)?)?.broadcast_mul(&s.unsqueeze(2)?)?.broadcast_add(&t3)?)
        };
        Ok(Posed { verts: global(&verts_can)?, joints: global(&joints_can)?, joints_can, verts_can })
    }
}

/// A sphere's vertices as a `[V, 3]` tensor.
///
/// # Errors
/// Tensor errors.
pub fn sphere_tensor(sphere: &SphereMesh, device: &Device) -> Result<Tensor> {
    let v: Vec<f32> = sphere.verts.iter().flatten().copied().collect();
    Ok(Tensor::from_vec(v, (sphere.num_verts(), 3), device)?)
}

/// World vertices `[B, V, 3]` → screen vertices of a `size × size` image.
///
/// Orthographic (`distance = None`, the method's camera): `u = (1 + X)·size/2`,
/// `v = (1 − Y)·size/2`, depth `5 − Z`. Perspective at distance `d`: `X` and `Y` are first
/// scaled by `d / (d − Z)` (so the `Z = 0` plane images as in the orthographic case) and the
/// depth is `d − Z`.
///
/// # Errors
/// Tensor errors.
pub fn to_screen(verts: &Tensor, size: usize, distance: Option<f64>) -> Result<Tensor> {
    let h = size as f64 / 2.0;
    let mut x = verts.narrow(D::Minus1, 0, 1)?;
    let mut y = verts.narrow(D::Minus1, 1, 1)?;
    let z = verts.narrow(D::Minus1, 2, 1)?;
    let depth = match distance {
        Some(d) => {
            let depth = z.affine(-1.0, d)?;
            let k = (depth.recip()? * d)?;
            x = (x * &k)?;
            y = (y * &k)?;
            depth
        }
        None => z.affine(-1.0, 5.0)?,
    };
    Ok(Tensor::cat(&[&x.affine(h, h)?, &y.affine(-h, h)?, &depth], D::Minus1)?)
}

/// Face list of `nb` concatenated parts (face indices offset by `b·V`).
pub fn part_faces(sphere: &SphereMesh, parts: usize) -> Vec<[u32; 3]> {
    let v = sphere.num_verts() as u32;
    (0..parts as u32)
        .flat_map(|b| sphere.faces.iter().map(move |f| [f[0] + b * v, f[1] + b * v, f[2] + b * v]))
        .collect()
}

/// The rows of a `[1, V, 3]` or `[V, 3]` tensor as `f32` triples.
///
/// # Errors
/// Shape errors.
pub(crate) fn vec3_rows(t: &Tensor) -> Result<Vec<[f32; 3]>> {
    let t = if t.rank() == 3 { t.squeeze(0)? } else { t.clone() };
    Ok(t.to_dtype(DType::F32)?.to_vec2::<f32>()?.into_iter().map(|p| [p[0], p[1], p[2]]).collect())
}
