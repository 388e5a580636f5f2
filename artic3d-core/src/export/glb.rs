use std::borrow::Cow;

use serde_json::{Value, json};

use super::rig::ExportMesh;
use crate::error::{CoreError, Result};

const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const FLOAT: u32 = 5126;
const UNSIGNED_SHORT: u32 = 5123;
const UNSIGNED_INT: u32 = 5125;

struct Builder {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Builder {
    fn push(&mut self, bytes: &[u8], target: Option<u32>, accessor: Value) -> usize {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        let mut view = json!({"buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len()});
        if let Some(t) = target {
            view["target"] = json!(t);
        }
        self.bin.extend_from_slice(bytes);
        self.views.push(view);
        let mut a = accessor;
        a["bufferView"] = json!(self.views.len() - 1);
        self.accessors.push(a);
        self.accessors.len() - 1
    }
}

fn f32_bytes(v: impl IntoIterator<Item = f32>) -> Vec<u8> {
    v.into_iter().flat_map(f32::to_le_bytes).collect()
}

/// A binary glTF (GLB) of a rigged mesh: positions, normals, `COLOR_0`, one skin whose
/// joints are the rig nodes (each vertex weighted 1.0 to its part's joint), inverse bind
/// matrices that reproduce the exported pose, and the joint hierarchy with local TRS.
///
/// # Errors
/// An empty mesh or a serialisation failure.
pub fn glb_bytes(mesh: &ExportMesh, generator: &str) -> Result<Vec<u8>> {
    if mesh.positions.is_empty() || mesh.faces.is_empty() || mesh.nodes.is_empty() {
        return Err(CoreError::EmptyMesh { what: "GLB".into() });
    }
    let n = mesh.positions.len();
    let mut b = Builder { bin: Vec::new(), views: Vec::new(), accessors: Vec::new() };
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in &mesh.positions {
        for i in 0..3 {
            lo[i] = lo[i].min(p[i]);
            hi[i] = hi[i].max(p[i]);
        }
    }
    let pos = b.push(
        &f32_bytes(mesh.positions.iter().flatten().copied()),
        Some(ARRAY_BUFFER),
        json!({"componentType": FLOAT, "count": n, "type": "VEC3", "min": lo, "max": hi}),
    );
    let nor = b.push(
        &f32_bytes(mesh.normals.iter().flatten().copied()),
        Some(ARRAY_BUFFER),
        json!({"componentType": FLOAT, "count": n, "type": "VEC3"}),
    );
    let col = b.push(
        &f32_bytes(mesh.colors.iter().flatten().map(|c| c.clamp(0.0, 1.0))),
        Some(ARRAY_BUFFER),
        json!({"componentType": FLOAT, "count": n, "type": "VEC3"}),
    );
    let joints: Vec<u8> = mesh.vertex_joint.iter().flat_map(|&j| [j, 0, 0, 0]).flat_map(u16::to_le_bytes).collect();
    let jnt = b.push(&joints, Some(ARRAY_BUFFER), json!({"componentType": UNSIGNED_SHORT, "count": n, "type": "VEC4"}));
    let wgt = b.push(
        &f32_bytes((0..n).flat_map(|_| [1.0, 0.0, 0.0, 0.0])),
        Some(ARRAY_BUFFER),
        json!({"componentType": FLOAT, "count": n, "type": "VEC4"}),
    );
    let idx: Vec<u8> = mesh.faces.iter().flatten().flat_map(|i| i.to_le_bytes()).collect();
    let ind = b.push(
        &idx,
        Some(ELEMENT_ARRAY_BUFFER),
        json!({"componentType": UNSIGNED_INT, "count": mesh.faces.len() * 3, "type": "SCALAR"}),
    );
    let ibm: Vec<f32> = mesh.nodes.iter().flat_map(|nd| nd.world.inverse().to_cols_array().map(|x| x as f32)).collect();
    let ibm = b.push(&f32_bytes(ibm), None, json!({"componentType": FLOAT, "count": mesh.nodes.len(), "type": "MAT4"}));
    // Node 0 holds the mesh; nodes 1.. are the joints.
    let mut nodes = vec![json!({"name": "mesh", "mesh": 0, "skin": 0})];
    for (j, nd) in mesh.nodes.iter().enumerate() {
        let children: Vec<usize> =
            mesh.nodes.iter().enumerate().filter(|(_, c)| c.parent == Some(j)).map(|(i, _)| i + 1).collect();
        let q = nd.rotation;
        let mut node = json!({
            "name": nd.name,
            "translation": [nd.translation.x as f32, nd.translation.y as f32, nd.translation.z as f32],
            "rotation": [q.x as f32, q.y as f32, q.z as f32, q.w as f32],
        });
        if (nd.scale - 1.0).abs() > 1e-12 {
            let s = nd.scale as f32;
            node["scale"] = json!([s, s, s]);
        }
        if !children.is_empty() {
            node["children"] = json!(children);
        }
        nodes.push(node);
    }
    let roots: Vec<usize> = std::iter::once(0)
        .chain(mesh.nodes.iter().enumerate().filter(|(_, nd)| nd.parent.is_none()).map(|(i, _)| i + 1))
        .collect();
    while !b.bin.len().is_multiple_of(4) {
        b.bin.push(0);
    }
    let doc = json!({
        "asset": {"version": "2.0", "generator": generator},
        "scene": 0,
        "scenes": [{"nodes": roots}],
        "nodes": nodes,
        "meshes": [{"name": "animal", "primitives": [{
            "attributes": {"POSITION": pos, "NORMAL": nor, "COLOR_0": col, "JOINTS_0": jnt, "WEIGHTS_0": wgt},
            "indices": ind, "material": 0, "mode": 4}]}],
        "materials": [{"name": "vertex colour", "pbrMetallicRoughness": {
            "baseColorFactor": [1.0, 1.0, 1.0, 1.0], "metallicFactor": 0.0, "roughnessFactor": 1.0}}],
        "skins": [{"inverseBindMatrices": ibm, "joints": (1..=mesh.nodes.len()).collect::<Vec<_>>(), "skeleton": 1}],
        "accessors": b.accessors,
        "bufferViews": b.views,
        "buffers": [{"byteLength": b.bin.len()}],
    });
    let mut text = serde_json::to_vec(&doc).map_err(crate::error::json_err("GLB JSON chunk"))?;
    while !text.len().is_multiple_of(4) {
        text.push(b' ');
    }
    let glb = gltf::Glb {
        header: gltf::binary::Header { magic: *b"glTF", version: 2, length: 0 },
        json: Cow::Owned(text),
        bin: Some(Cow::Owned(b.bin)),
    };
    glb.to_vec().map_err(|source| CoreError::Glb { what: "GLB".into(), source })
}
