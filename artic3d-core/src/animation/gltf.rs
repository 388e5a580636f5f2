//! A sequence as glTF animation channels: one LINEAR rotation channel (unit quaternions,
//! times in seconds) per joint node of an exported GLB, appended to the GLB as it is.

use serde_json::{Value, json};

use super::error::AnimationError;
use super::kinematics::RigPose;
use super::sequence::Frame;
use crate::error::Result;

const FLOAT: u32 = 5126;

/// Rotation keys for named joint nodes.
#[derive(Clone, Debug, PartialEq)]
pub struct RotationTracks {
    /// The animation's name.
    pub name: String,
    /// Key times, seconds, strictly increasing, ≥ 0.
    pub times: Vec<f32>,
    /// Per joint node: its name and one unit quaternion `[x, y, z, w]` per key.
    pub tracks: Vec<(String, Vec<[f32; 4]>)>,
}

impl RotationTracks {
    /// The tracks of a posed sequence: for bone `b` (named `bone_names[b]`, the rig's joint
    /// node `b + 1`), the node's local rotation at every frame; consecutive quaternions are
    /// kept in one hemisphere so LINEAR (slerp) playback takes the short way.
    pub fn from_poses(name: &str, bone_names: &[String], frames: &[Frame], poses: &[RigPose]) -> Self {
        let times = frames.iter().map(|f| f.time as f32).collect();
        let tracks = bone_names
            .iter()
            .enumerate()
            .map(|(b, n)| {
                let mut prev: Option<glam::DQuat> = None;
                let keys = poses
                    .iter()
                    .map(|p| {
                        let mut q = p.local_rotations.get(b + 1).copied().unwrap_or(glam::DQuat::IDENTITY).normalize();
                        if prev.is_some_and(|r| r.dot(q) < 0.0) {
                            q = -q;
                        }
                        prev = Some(q);
                        [q.x as f32, q.y as f32, q.z as f32, q.w as f32]
                    })
                    .collect();
                (n.clone(), keys)
            })
            .collect();
        Self { name: name.into(), times, tracks }
    }
}

fn gltf_err(what: &str, message: impl Into<String>) -> AnimationError {
    AnimationError::Gltf { what: what.into(), message: message.into() }
}

fn push(bin: &mut Vec<u8>, views: &mut Vec<Value>, bytes: &[u8]) -> usize {
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    views.push(json!({"buffer": 0, "byteOffset": bin.len(), "byteLength": bytes.len()}));
    bin.extend_from_slice(bytes);
    views.len() - 1
}

/// The GLB `glb` (`what` names it in errors) with `tracks` appended as one animation: a
/// shared time accessor and one LINEAR rotation sampler and channel per track, targeting the
/// node of that name. Everything already in the file is kept as it is.
///
/// # Errors
/// A malformed GLB, a track naming no node, keys that do not match the times, times that
/// are not strictly increasing from ≥ 0, non-finite quaternions.
pub fn animate_glb(glb: &[u8], tracks: &RotationTracks, what: &str) -> Result<Vec<u8>> {
    let parsed = gltf::Glb::from_slice(glb).map_err(|e| gltf_err(what, e.to_string()))?;
    let mut doc: Value = serde_json::from_slice(&parsed.json).map_err(|e| gltf_err(what, e.to_string()))?;
    let mut bin = parsed.bin.map(|b| b.into_owned()).unwrap_or_default();
    let n = tracks.times.len();
    if n == 0 {
        return Err(AnimationError::ZeroFrames.into());
    }
    let t = &tracks.times;
    if !(t[0].is_finite() && t[0] >= 0.0) || t.windows(2).any(|w| !(w[1] > w[0]) || !w[1].is_finite()) {
        return Err(gltf_err(what, "animation times must be finite, ≥ 0 and strictly increasing").into());
    }
    let names: Vec<Option<String>> = doc["nodes"]
        .as_array()
        .map(|a| a.iter().map(|nd| nd["name"].as_str().map(str::to_owned)).collect())
        .unwrap_or_default();
    // Joint nodes are looked up among the skin's joints first (a mesh node may share a name).
    let joints: Vec<usize> = doc["skins"][0]["joints"]
        .as_array()
        .map(|a| a.iter().filter_map(|j| j.as_u64().map(|j| j as usize)).collect())
        .unwrap_or_default();
    let find = |name: &str| {
        let named = |i: &usize| names.get(*i).and_then(|m| m.as_deref()) == Some(name);
        joints.iter().copied().find(named).or_else(|| (0..names.len()).find(named))
    };
    let mut views: Vec<Value> = doc["bufferViews"].as_array().cloned().unwrap_or_default();
    let mut accessors: Vec<Value> = doc["accessors"].as_array().cloned().unwrap_or_default();
    let bytes: Vec<u8> = t.iter().flat_map(|x| x.to_le_bytes()).collect();
    let view = push(&mut bin, &mut views, &bytes);
    accessors.push(json!({"bufferView": view, "componentType": FLOAT, "count": n, "type": "SCALAR",
        "min": [t[0]], "max": [t[n - 1]]}));
    let input = accessors.len() - 1;
    let mut samplers = Vec::new();
    let mut channels = Vec::new();
    for (name, keys) in &tracks.tracks {
        let node = find(name).ok_or_else(|| gltf_err(what, format!("no node named {name:?} to animate")))?;
        if keys.len() != n {
            return Err(gltf_err(what, format!("track {name:?} has {} keys for {n} times", keys.len())).into());
        }
        if keys.iter().flatten().any(|x| !x.is_finite()) {
            return Err(gltf_err(what, format!("track {name:?} has a non-finite rotation")).into());
        }
        let bytes: Vec<u8> = keys.iter().flatten().flat_map(|x| x.to_le_bytes()).collect();
        let view = push(&mut bin, &mut views, &bytes);
        accessors.push(json!({"bufferView": view, "componentType": FLOAT, "count": n, "type": "VEC4"}));
        samplers.push(json!({"input": input, "output": accessors.len() - 1, "interpolation": "LINEAR"}));
        channels.push(json!({"sampler": samplers.len() - 1, "target": {"node": node, "path": "rotation"}}));
    }
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    doc["bufferViews"] = Value::Array(views);
    doc["accessors"] = Value::Array(accessors);
    doc["buffers"] = json!([{"byteLength": bin.len()}]);
    let animation = json!({"name": tracks.name, "channels": channels, "samplers": samplers});
    match doc["animations"].as_array_mut() {
        Some(a) => a.push(animation),
        None => doc["animations"] = json!([animation]),
    }
    crate::export::assemble_glb(&doc, bin)
}
