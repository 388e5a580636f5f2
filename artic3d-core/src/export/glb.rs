use std::borrow::Cow;

use serde_json::{Value, json};

use super::atlas::FaceAtlas;
use super::rig::ExportMesh;
use crate::error::{CoreError, Result};

const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const FLOAT: u32 = 5126;
const UNSIGNED_BYTE: u32 = 5121;
const UNSIGNED_SHORT: u32 = 5123;
const UNSIGNED_INT: u32 = 5125;
const LINEAR: u32 = 9729;
const CLAMP_TO_EDGE: u32 = 33071;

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

    /// A buffer view without an accessor (an embedded image); returns the view's index.
    fn push_view(&mut self, bytes: &[u8]) -> usize {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        self.views.push(json!({"buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len()}));
        self.bin.extend_from_slice(bytes);
        self.views.len() - 1
    }
}

fn f32_bytes(v: impl IntoIterator<Item = f32>) -> Vec<u8> {
    v.into_iter().flat_map(f32::to_le_bytes).collect()
}

/// A binary glTF (GLB) of a rigged mesh: positions, normals, `COLOR_0`, one skin whose
/// joints are the rig nodes (each vertex weighted 1.0 to its part's joint; `JOINTS_0` as
/// bytes up to 256 joints, `WEIGHTS_0` as normalised bytes), inverse bind
/// matrices that reproduce the exported pose, and the joint hierarchy with local TRS.
///
/// # Errors
/// An empty mesh or a serialisation failure.
pub fn glb_bytes(mesh: &ExportMesh, generator: &str) -> Result<Vec<u8>> {
    build(mesh, None, generator)
}

/// [`glb_bytes`] with the mesh's baked texture atlas ([`super::face_atlas`]) as the
/// material's `baseColorTexture` (an embedded PNG, `TEXCOORD_0` per vertex) instead of
/// `COLOR_0`. The atlas gives every face its own texture coordinates, so the vertices are
/// written once per face corner (vertex `3f + c` is corner `c` of face `f`, with that
/// vertex's position, normal and joint; the draw is unindexed): the same surface point has
/// the same index on every instance of a run, as before.
///
/// # Errors
/// An empty mesh, an atlas of another mesh, a PNG or serialisation failure.
pub fn textured_glb_bytes(mesh: &ExportMesh, atlas: &FaceAtlas, generator: &str) -> Result<Vec<u8>> {
    if atlas.face_uvs.len() != mesh.faces.len() {
        return Err(CoreError::Length {
            what: "GLB texture atlas faces".into(),
            expected: mesh.faces.len(),
            got: atlas.face_uvs.len(),
        });
    }
    build(mesh, Some(atlas), generator)
}

/// The vertex streams of the GLB: shared vertices with colours, or one vertex per face
/// corner with texture coordinates.
struct Streams {
    positions: Vec<[f32; 3]>,
    normals: Vec<[f32; 3]>,
    joints: Vec<u16>,
    colors: Option<Vec<[f32; 3]>>,
    uvs: Option<Vec<[f32; 2]>>,
    indices: Option<Vec<u32>>,
}

fn streams(mesh: &ExportMesh, atlas: Option<&FaceAtlas>) -> Streams {
    match atlas {
        None => Streams {
            positions: mesh.positions.clone(),
            normals: mesh.normals.clone(),
            joints: mesh.vertex_joint.clone(),
            colors: Some(mesh.colors.clone()),
            uvs: None,
            indices: Some(mesh.faces.iter().flatten().copied().collect()),
        },
        Some(a) => {
            let corners = || mesh.faces.iter().flatten().map(|&i| i as usize);
            Streams {
                positions: corners().map(|i| mesh.positions[i]).collect(),
                normals: corners().map(|i| mesh.normals[i]).collect(),
                joints: corners().map(|i| mesh.vertex_joint[i]).collect(),
                colors: None,
                uvs: Some(a.face_uvs.iter().flatten().copied().collect()),
                indices: None,
            }
        }
    }
}

fn build(mesh: &ExportMesh, atlas: Option<&FaceAtlas>, generator: &str) -> Result<Vec<u8>> {
    if mesh.positions.is_empty() || mesh.faces.is_empty() || mesh.nodes.is_empty() {
        return Err(CoreError::EmptyMesh { what: "GLB".into() });
    }
    let s = streams(mesh, atlas);
    let n = s.positions.len();
    let mut b = Builder { bin: Vec::new(), views: Vec::new(), accessors: Vec::new() };
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in &s.positions {
        for i in 0..3 {
            lo[i] = lo[i].min(p[i]);
            hi[i] = hi[i].max(p[i]);
        }
    }
    let pos = b.push(
        &f32_bytes(s.positions.iter().flatten().copied()),
        Some(ARRAY_BUFFER),
        json!({"componentType": FLOAT, "count": n, "type": "VEC3", "min": lo, "max": hi}),
    );
    let nor = b.push(
        &f32_bytes(s.normals.iter().flatten().copied()),
        Some(ARRAY_BUFFER),
        json!({"componentType": FLOAT, "count": n, "type": "VEC3"}),
    );
    let mut attributes = json!({"POSITION": pos, "NORMAL": nor});
    if let Some(colors) = &s.colors {
        attributes["COLOR_0"] = json!(b.push(
            &f32_bytes(colors.iter().flatten().map(|c| c.clamp(0.0, 1.0))),
            Some(ARRAY_BUFFER),
            json!({"componentType": FLOAT, "count": n, "type": "VEC3"}),
        ));
    }
    if let Some(uvs) = &s.uvs {
        attributes["TEXCOORD_0"] = json!(b.push(
            &f32_bytes(uvs.iter().flatten().copied()),
            Some(ARRAY_BUFFER),
            json!({"componentType": FLOAT, "count": n, "type": "VEC2"}),
        ));
    }
    // One influence per vertex: joints as bytes when they fit, the weight (1, 0, 0, 0) as
    // normalised bytes (exactly 1.0), 8 bytes a vertex instead of 24.
    let (joints, joint_type) = match u8::try_from(mesh.nodes.len().saturating_sub(1)) {
        Ok(_) => (s.joints.iter().flat_map(|&j| [j as u8, 0, 0, 0]).collect::<Vec<u8>>(), UNSIGNED_BYTE),
        Err(_) => (s.joints.iter().flat_map(|&j| [j, 0, 0, 0]).flat_map(u16::to_le_bytes).collect(), UNSIGNED_SHORT),
    };
    attributes["JOINTS_0"] =
        json!(b.push(&joints, Some(ARRAY_BUFFER), json!({"componentType": joint_type, "count": n, "type": "VEC4"})));
    let weights: Vec<u8> = (0..n).flat_map(|_| [255u8, 0, 0, 0]).collect();
    attributes["WEIGHTS_0"] = json!(b.push(
        &weights,
        Some(ARRAY_BUFFER),
        json!({"componentType": UNSIGNED_BYTE, "normalized": true, "count": n, "type": "VEC4"}),
    ));
    let mut primitive = json!({"attributes": attributes, "material": 0, "mode": 4});
    if let Some(idx) = &s.indices {
        let bytes: Vec<u8> = idx.iter().flat_map(|i| i.to_le_bytes()).collect();
        primitive["indices"] = json!(b.push(
            &bytes,
            Some(ELEMENT_ARRAY_BUFFER),
            json!({"componentType": UNSIGNED_INT, "count": idx.len(), "type": "SCALAR"}),
        ));
    }
    let ibm: Vec<f32> = mesh.nodes.iter().flat_map(|nd| nd.world.inverse().to_cols_array().map(|x| x as f32)).collect();
    let ibm = b.push(&f32_bytes(ibm), None, json!({"componentType": FLOAT, "count": mesh.nodes.len(), "type": "MAT4"}));
    let mut pbr = json!({"baseColorFactor": [1.0, 1.0, 1.0, 1.0], "metallicFactor": 0.0, "roughnessFactor": 1.0});
    let mut material = json!({"name": "vertex colour"});
    let mut textures = None;
    if let Some(a) = atlas {
        let png = super::png_bytes(&a.image, "GLB texture atlas")?;
        let view = b.push_view(&png);
        pbr["baseColorTexture"] = json!({"index": 0, "texCoord": 0});
        material = json!({"name": "texture atlas"});
        textures = Some((view, a.image.width(), a.image.height()));
    }
    material["pbrMetallicRoughness"] = pbr;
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
    let mut doc = json!({
        "asset": {"version": "2.0", "generator": generator},
        "scene": 0,
        "scenes": [{"nodes": roots}],
        "nodes": nodes,
        "meshes": [{"name": "animal", "primitives": [primitive]}],
        "materials": [material],
        "skins": [{"inverseBindMatrices": ibm, "joints": (1..=mesh.nodes.len()).collect::<Vec<_>>(), "skeleton": 1}],
        "accessors": b.accessors,
        "bufferViews": b.views,
        "buffers": [{"byteLength": b.bin.len()}],
    });
    if let Some((view, _, _)) = textures {
        doc["images"] = json!([{"bufferView": view, "mimeType": "image/png"}]);
        doc["samplers"] =
            json!([{"magFilter": LINEAR, "minFilter": LINEAR, "wrapS": CLAMP_TO_EDGE, "wrapT": CLAMP_TO_EDGE}]);
        doc["textures"] = json!([{"sampler": 0, "source": 0}]);
    }
    assemble_glb(&doc, b.bin)
}

/// A GLB of a JSON document and its binary chunk (padded to 4 bytes).
pub(crate) fn assemble_glb(doc: &Value, mut bin: Vec<u8>) -> Result<Vec<u8>> {
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    let mut text = serde_json::to_vec(doc).map_err(crate::error::json_err("GLB JSON chunk"))?;
    while !text.len().is_multiple_of(4) {
        text.push(b' ');
    }
    let glb = gltf::Glb {
        header: gltf::binary::Header { magic: *b"glTF", version: 2, length: 0 },
        json: Cow::Owned(text),
        bin: Some(Cow::Owned(bin)),
    };
    glb.to_vec().map_err(|source| CoreError::Glb { what: "GLB".into(), source })
}
