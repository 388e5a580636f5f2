use artic3d_render::{Camera, Projection};
use glam::{DMat3, DMat4, DQuat, DVec3};

use crate::data::Crop;
use crate::error::Result;
use crate::euler::euler_to_matrix;
use crate::model::{ArticulatedModel, part_faces, sphere_tensor, vec3_rows};
use crate::sphere::SphereMesh;

/// One joint node of an exported rig.
#[derive(Clone, Debug, PartialEq)]
pub struct RigNode {
    /// Joint name.
    pub name: String,
    /// Parent node (`None` for the root).
    pub parent: Option<usize>,
    /// Local translation relative to the parent.
    pub translation: DVec3,
    /// Local rotation relative to the parent.
    pub rotation: DQuat,
    /// Local scale (the global scale sits on the root).
    pub scale: f64,
    /// World matrix at the exported pose.
    pub world: DMat4,
}

/// A posed, coloured, rigged triangle mesh ready for export. Node `j` is joint `j` of the
/// skeleton: it sits at the parent joint of bone `j − 1` and carries that bone's rotation,
/// so rotating node `j` swings part `j − 1` (node 0 is the root, with the global pose).
#[derive(Clone, Debug, PartialEq)]
pub struct ExportMesh {
    /// World positions.
    pub positions: Vec<[f32; 3]>,
    /// Unit vertex normals.
    pub normals: Vec<[f32; 3]>,
    /// Linear RGB colours in `[0, 1]`.
    pub colors: Vec<[f32; 3]>,
    /// Faces.
    pub faces: Vec<[u32; 3]>,
    /// The joint (node index) each vertex is bound to with weight 1.
    pub vertex_joint: Vec<u16>,
    /// Joint nodes.
    pub nodes: Vec<RigNode>,
}

fn vertex_normals(pos: &[[f32; 3]], faces: &[[u32; 3]]) -> Vec<[f32; 3]> {
    let mut n = vec![DVec3::ZERO; pos.len()];
    let p = |i: u32| DVec3::from(pos[i as usize].map(f64::from));
    for f in faces {
        let c = (p(f[1]) - p(f[0])).cross(p(f[2]) - p(f[0]));
        for &i in f {
            n[i as usize] += c;
        }
    }
    n.iter()
        .map(|v| {
            let u = v.normalize_or(DVec3::Y);
            [u.x as f32, u.y as f32, u.z as f32]
        })
        .collect()
}

fn mat3(v: &[f32]) -> DMat3 {
    DMat3::from_cols_array(&[
        f64::from(v[0]),
        f64::from(v[3]),
        f64::from(v[6]),
        f64::from(v[1]),
        f64::from(v[4]),
        f64::from(v[7]),
        f64::from(v[2]),
        f64::from(v[5]),
        f64::from(v[8]),
    ])
}

fn joint_names(model: &ArticulatedModel) -> Vec<String> {
    let nj = model.skeleton.num_joints();
    model.skeleton.joint_names.clone().unwrap_or_else(|| (0..nj).map(|j| format!("joint_{j}")).collect())
}

/// Builds the rig nodes from canonical joints `t` (nj), canonical rotations `r` (nb, row
/// major) and the global transform `g` (scale·rotation, translation).
fn rig_nodes(
    model: &ArticulatedModel,
    t: &[DVec3],
    r: &[DMat3],
    g_rot: DMat3,
    g_scale: f64,
    g_trans: DVec3,
) -> Vec<RigNode> {
    let sk = &model.skeleton;
    let nj = sk.num_joints();
    let names = joint_names(model);
    let rot = |j: usize| if j == 0 { DMat3::IDENTITY } else { r[j - 1] };
    let origin = |j: usize| if j == 0 { t[0] } else { t[sk.parents[j]] };
    let global = DMat4::from_translation(g_trans) * DMat4::from_mat3(g_rot * g_scale);
    (0..nj)
        .map(|j| {
            let world = global * DMat4::from_translation(origin(j)) * DMat4::from_mat3(rot(j));
            if j == 0 {
                RigNode {
                    name: names[0].clone(),
                    parent: None,
                    translation: g_trans + g_rot * (t[0] * g_scale),
                    rotation: DQuat::from_mat3(&g_rot).normalize(),
                    scale: g_scale,
                    world,
                }
            } else {
                let p = sk.parents[j];
                let local_rot = rot(p).transpose() * rot(j);
                let local_t = rot(p).transpose() * (origin(j) - origin(p));
                RigNode {
                    name: names[j].clone(),
                    parent: Some(p),
                    translation: local_t,
                    rotation: DQuat::from_mat3(&local_rot).normalize(),
                    scale: 1.0,
                    world,
                }
            }
        })
        .collect()
}

fn assemble(
    model: &ArticulatedModel,
    sphere: &SphereMesh,
    verts: Vec<[f32; 3]>,
    nodes: Vec<RigNode>,
    colors: Vec<[f32; 3]>,
) -> ExportMesh {
    let nb = model.num_parts();
    let v = sphere.num_verts();
    let faces = part_faces(sphere, nb);
    ExportMesh {
        normals: vertex_normals(&verts, &faces),
        positions: verts,
        colors,
        faces,
        vertex_joint: (0..nb * v).map(|k| (k / v + 1) as u16).collect(),
        nodes,
    }
}

/// Instance `id` posed as in its image, in world coordinates, at `level` with the full MLP
/// `mlp` (the shared one, or the instance's own). `colors` gives one colour per vertex (or
/// part colours when `None`).
///
/// # Errors
/// Tensor errors.
pub fn instance_mesh(
    model: &ArticulatedModel,
    mlp: &crate::PartMlps,
    id: usize,
    level: u32,
    colors: Option<Vec<[f32; 3]>>,
) -> Result<ExportMesh> {
    let sphere = SphereMesh::icosphere(level);
    let x = sphere_tensor(&sphere, model.device())?;
    let posed = model.forward(mlp, &[id], &sphere, &x, true, 10)?;
    let verts = vec3_rows(&posed.verts)?;
    let p = &model.instances;
    let theta = p.bone_rot.as_tensor().narrow(0, id, 1)?.broadcast_add(&model.bone_rot_rest.unsqueeze(0)?)?;
    let (t, r) = model.kinematics(&theta)?;
    let t: Vec<DVec3> =
        t.squeeze(0)?.to_vec2::<f32>()?.iter().map(|q| DVec3::new(q[0].into(), q[1].into(), q[2].into())).collect();
    let r: Vec<DMat3> = r.squeeze(0)?.flatten_from(1)?.to_vec2::<f32>()?.iter().map(|m| mat3(m)).collect();
    let grot = euler_to_matrix(&p.global_rot.as_tensor().narrow(0, id, 1)?, "ZXY")?.flatten_all()?.to_vec1::<f32>()?;
    let s = 1.0 + 0.1 * f64::from(p.global_scale.as_tensor().narrow(0, id, 1)?.flatten_all()?.to_vec1::<f32>()?[0]);
    let tr = p.global_trans.as_tensor().narrow(0, id, 1)?.flatten_all()?.to_vec1::<f32>()?;
    let nodes = rig_nodes(model, &t, &r, mat3(&grot), s, DVec3::new(tr[0].into(), tr[1].into(), 0.0));
    let colors = colors.unwrap_or_else(|| part_colors(model.num_parts(), sphere.num_verts()));
    Ok(assemble(model, &sphere, verts, nodes, colors))
}

/// The shared rest-pose model (canonical frame, rest pose, no global transform).
///
/// # Errors
/// Tensor errors.
pub fn rest_mesh(model: &ArticulatedModel, level: u32) -> Result<ExportMesh> {
    let sphere = SphereMesh::icosphere(level);
    let x = sphere_tensor(&sphere, model.device())?;
    let theta = model.bone_rot_rest.unsqueeze(0)?;
    let (t, r) = model.kinematics(&theta)?;
    let parts = model.part_surfaces(&model.mlp, &sphere, &x, true, 10)?;
    let nb = model.num_parts();
    let v = sphere.num_verts();
    let parents: Vec<usize> = (0..nb).map(|b| model.skeleton.parents[b + 1]).collect();
    let tv: Vec<DVec3> =
        t.squeeze(0)?.to_vec2::<f32>()?.iter().map(|q| DVec3::new(q[0].into(), q[1].into(), q[2].into())).collect();
    let rv: Vec<DMat3> = r.squeeze(0)?.flatten_from(1)?.to_vec2::<f32>()?.iter().map(|m| mat3(m)).collect();
    let pv = parts.flatten_to(1)?.to_vec2::<f32>()?;
    let mut verts = Vec::with_capacity(nb * v);
    for b in 0..nb {
        let mid = (tv[parents[b]] + tv[b + 1]) * 0.5;
        for k in 0..v {
            let q = &pv[b * v + k];
            let w = rv[b] * DVec3::new(q[0].into(), q[1].into(), q[2].into()) + mid;
            verts.push([w.x as f32, w.y as f32, w.z as f32]);
        }
    }
    let nodes = rig_nodes(model, &tv, &rv, DMat3::IDENTITY, 1.0, DVec3::ZERO);
    Ok(assemble(model, &sphere, verts, nodes, part_colors(nb, v)))
}

/// The part-colour table (part `b` gets `PART_COLORS[b % 8]`), for visualisations.
pub const PART_COLORS: [[f32; 3]; 8] = [
    [0.90, 0.10, 0.10],
    [0.10, 0.70, 0.20],
    [0.15, 0.35, 0.95],
    [0.95, 0.75, 0.10],
    [0.75, 0.20, 0.85],
    [0.10, 0.80, 0.85],
    [0.95, 0.50, 0.15],
    [0.55, 0.55, 0.55],
];

/// The part colours, one per vertex.
fn part_colors(parts: usize, per_part: usize) -> Vec<[f32; 3]> {
    (0..parts * per_part).map(|k| PART_COLORS[(k / per_part) % PART_COLORS.len()]).collect()
}

/// The camera of an instance in input-image pixels: the model's view of the crop
/// (orthographic: `u = (1 + X)·side/2 + x0`, `v = (1 − Y)·side/2 + y0`, depth `5 − Z`;
/// perspective at distance `d`: the same with `X, Y` scaled by `d/(d − Z)`).
pub fn instance_camera(crop: &Crop, distance: Option<f64>) -> Camera {
    let h = crop.side / 2.0;
    let d = distance.unwrap_or(5.0);
    let w2c = DMat4::from_cols_array_2d(&[
        [1.0, 0.0, 0.0, 0.0],
        [0.0, -1.0, 0.0, 0.0],
        [0.0, 0.0, -1.0, 0.0],
        [0.0, 0.0, d, 1.0],
    ]);
    match distance {
        None => Camera::new(Projection::Orthographic, h, h, crop.x0 + h, crop.y0 + h, w2c),
        Some(d) => Camera::new(Projection::Perspective, h * d, h * d, crop.x0 + h, crop.y0 + h, w2c),
    }
}
