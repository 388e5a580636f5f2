//! Per-frame bone rotations → the rig's pose by the model's forward kinematics
//! ([`ArticulatedModel::kinematics`], spec §4): every part's rigid world transform and every
//! joint node's local rotation, as the exported GLB's rig defines them.

use candle_core::Tensor;
use glam::{DMat3, DMat4, DQuat, DVec3, Vec3};

use super::error::AnimationError;
use super::sequence::Frame;
use crate::error::Result;
use crate::export::InstanceRecord;
use crate::model::ArticulatedModel;

/// An instance's global transform: `x′ = s·R_g·x + (t_x, t_y, 0)` (spec §5.7).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GlobalPose {
    /// Euler ZXY angles of `R_g`, radians.
    pub rotation: [f64; 3],
    /// Image-plane translation.
    pub translation: [f64; 2],
    /// The effective scale `s` (`1 + 0.1·global_scale`).
    pub scale: f64,
}

impl GlobalPose {
    /// The global transform recorded in `instances/NAME.json`.
    pub fn from_record(record: &InstanceRecord) -> Self {
        Self {
            rotation: record.global_rot.map(f64::from),
            translation: record.global_trans.map(f64::from),
            scale: f64::from(record.global_scale),
        }
    }

    /// `R_g = R_Z(g0)·R_X(g1)·R_Y(g2)`.
    pub fn rotation_matrix(&self) -> DMat3 {
        let [a, b, c] = self.rotation;
        DMat3::from_rotation_z(a) * DMat3::from_rotation_x(b) * DMat3::from_rotation_y(c)
    }

    /// The transform as a matrix.
    pub fn matrix(&self) -> DMat4 {
        let t = DVec3::new(self.translation[0], self.translation[1], 0.0);
        DMat4::from_translation(t) * DMat4::from_mat3(self.rotation_matrix() * self.scale)
    }
}

/// The rig at one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct RigPose {
    /// Per joint node `j` of the exported rig: its rotation relative to its parent node
    /// (`E(θ_j)` composed as the rig does; node 0, the root, carries the global rotation).
    pub local_rotations: Vec<DQuat>,
    /// Per part `b`: the world transform of the part's frame (origin at the bone's parent
    /// joint, axes rotated by the bone's accumulated rotation `R_{b+1}`), global transform
    /// included. A part's vertices move rigidly with it.
    pub part_transforms: Vec<DMat4>,
}

fn dvec(v: &[f32]) -> DVec3 {
    DVec3::new(v[0].into(), v[1].into(), v[2].into())
}

/// Row-major 3×3 → glam.
fn mat3(v: &[f32]) -> DMat3 {
    DMat3::from_cols(dvec(&[v[0], v[3], v[6]]), dvec(&[v[1], v[4], v[7]]), dvec(&[v[2], v[5], v[8]]))
}

/// The rig at every frame: `θ = bone_rot + bone_rot_rest` through the model's forward
/// kinematics (one batched call), placed by `global`.
///
/// # Errors
/// A frame with the wrong number of bones, tensor errors.
pub fn rig_poses(model: &ArticulatedModel, global: &GlobalPose, frames: &[Frame]) -> Result<Vec<RigPose>> {
    let nb = model.num_parts();
    if frames.is_empty() {
        return Err(AnimationError::ZeroFrames.into());
    }
    if let Some(f) = frames.iter().find(|f| f.bone_rot.len() != nb) {
        return Err(AnimationError::BoneCount { what: "frame pose".into(), expected: nb, got: f.bone_rot.len() }.into());
    }
    let flat: Vec<f32> = frames.iter().flat_map(|f| f.bone_rot.iter().flatten().map(|&x| x as f32)).collect();
    let offsets = Tensor::from_vec(flat, (frames.len(), nb, 3), model.device())?;
    let theta = offsets.broadcast_add(&model.bone_rot_rest.unsqueeze(0)?)?;
    let (joints, rots) = model.kinematics(&theta)?;
    let joints = joints.to_vec3::<f32>()?;
    let rots = rots.flatten_from(2)?.to_vec3::<f32>()?;
    let parents = &model.skeleton.parents;
    let g = global.matrix();
    let g_rot = DQuat::from_mat3(&global.rotation_matrix()).normalize();
    Ok(joints
        .iter()
        .zip(&rots)
        .map(|(t, r)| {
            let t: Vec<DVec3> = t.iter().map(|p| dvec(p.as_slice())).collect();
            let r: Vec<DMat3> = r.iter().map(|m| mat3(m.as_slice())).collect();
            let rot = |j: usize| if j == 0 { DMat3::IDENTITY } else { r[j - 1] };
            let mut local_rotations = vec![g_rot];
            local_rotations
                .extend((1..=nb).map(|j| DQuat::from_mat3(&(rot(parents[j]).transpose() * rot(j))).normalize()));
            let part_transforms =
                (0..nb).map(|b| g * DMat4::from_translation(t[parents[b + 1]]) * DMat4::from_mat3(r[b])).collect();
            RigPose { local_rotations, part_transforms }
        })
        .collect())
}

/// Per part, the rigid motion from pose `from` to pose `to` (`to · from⁻¹`).
pub fn part_deltas(from: &RigPose, to: &RigPose) -> Vec<DMat4> {
    from.part_transforms.iter().zip(&to.part_transforms).map(|(a, b)| *b * a.inverse()).collect()
}

/// Moves points bound to the rig's joints (`joints[k]` is point `k`'s joint node, part
/// `joint − 1`, as `JOINTS_0` of the exported GLB and `ExportMesh::vertex_joint` say) by
/// their part's rigid motion; points of the root or of an unknown part stay put.
pub fn move_points(points: &[Vec3], joints: &[u16], deltas: &[DMat4]) -> Vec<Vec3> {
    points
        .iter()
        .zip(joints)
        .map(|(p, &j)| match (j as usize).checked_sub(1).and_then(|b| deltas.get(b)) {
            Some(m) => m.transform_point3(p.as_dvec3()).as_vec3(),
            None => *p,
        })
        .collect()
}
