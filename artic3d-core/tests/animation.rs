//! Animation without T-DASS: the reference's sequence, interpolation and keyframe files
//! (schedule and typed errors), forward kinematics against the model's own forward pass,
//! the textured GLB, and glTF rotation channels that replay the library's frames.

use artic3d_core::animation::{
    AnimationError, Frame, Key, KeyBase, Keyframes, RotationTracks, Sequence, animate_glb, bone_names, move_points,
    part_deltas, render_silhouette, rig_poses,
};
use artic3d_core::export::{face_atlas, instance_camera, instance_mesh, textured_glb_bytes};
use artic3d_core::{ArticulatedModel, CoreError, Crop};
use artic3d_render::asset::Asset;
use artic3d_testkit::skeletons::quadruped;
use candle_core::{Device, Tensor};
use glam::Vec3;

fn pose(nb: usize, seed: u64) -> Vec<[f64; 3]> {
    (0..nb)
        .map(|b| std::array::from_fn(|i| (((b * 3 + i) as u64 * 7919 + seed * 104_729) % 1000) as f64 / 1000.0 - 0.5))
        .collect()
}

#[test]
fn reference_sequence_goes_from_the_instance_through_rest_to_the_negation() {
    let theta = pose(7, 1);
    let seq = Sequence::reference(&theta, 16, 10.0).unwrap();
    assert_eq!(seq.frames.len(), 16);
    for (v, f) in seq.frames.iter().enumerate() {
        let w = v as f64 / 7.5;
        assert!((f.time - v as f64 / 10.0).abs() < 1e-12);
        for (got, want) in f.bone_rot.iter().zip(&theta) {
            for i in 0..3 {
                assert!((got[i] - (1.0 - w) * want[i]).abs() < 1e-12, "frame {v}");
            }
        }
    }
    // Ping-pong: 16 frames, then 14…1: 30 in all, evenly timed.
    let pp = seq.ping_pong();
    assert_eq!(pp.frames.len(), 30);
    assert_eq!(pp.frames[16].bone_rot, seq.frames[14].bone_rot);
    assert_eq!(pp.frames[29].bone_rot, seq.frames[1].bone_rot);
    assert!((pp.frames[29].time - 2.9).abs() < 1e-9);
    // Between two poses: both ends included.
    let other = pose(7, 2);
    let b = Sequence::between(&theta, &other, 5, 10.0).unwrap();
    assert_eq!(b.frames[0].bone_rot, theta);
    assert_eq!(b.frames[4].bone_rot, other);
    assert!(matches!(Sequence::reference(&theta, 0, 10.0), Err(AnimationError::ZeroFrames)));
    assert!(matches!(Sequence::between(&theta, &other[..3], 4, 10.0), Err(AnimationError::BoneCount { .. })));
}

#[test]
fn keyframe_files_are_checked_and_sampled() {
    let sk = quadruped();
    let names = bone_names(&sk);
    assert_eq!(names[0], "joint_1");
    let instance = pose(7, 3);
    let text = r#"{"keys": [{"time": 0.0}, {"time": 1.0, "bones": {"joint_2": [0, 90, 0]}}]}"#;
    let keys = Keyframes::from_json_str(text, "keys.json").unwrap();
    let seq = keys.sequence("keys.json", &sk, &instance, 3).unwrap();
    assert_eq!(seq.frames.len(), 3);
    assert!((seq.frames[1].time - 0.5).abs() < 1e-12);
    // Unlisted bones keep the instance's pose; the listed one is interpolated in degrees.
    assert_eq!(seq.frames[2].bone_rot[0], instance[0]);
    let mid = instance[1][1] + 0.5 * (90f64.to_radians() - instance[1][1]);
    assert!((seq.frames[1].bone_rot[1][1] - mid).abs() < 1e-12);
    // Base "rest": unlisted bones at the rest pose.
    let rest = Keyframes { base: KeyBase::Rest, ..keys.clone() }.sequence("k", &sk, &instance, 2).unwrap();
    assert_eq!(rest.frames[1].bone_rot[0], [0.0; 3]);
    let key = |time: f64, bone: &str| Key { time, bones: [(bone.to_string(), [1.0, 2.0, 3.0])].into() };
    let check = |keys: Vec<Key>, frames: usize| {
        Keyframes { base: KeyBase::Instance, keys }.sequence("k", &sk, &instance, frames)
    };
    assert!(matches!(
        check(vec![key(0.0, "joint_1"), key(1.0, "tail")], 4),
        Err(AnimationError::UnknownBone { bone, key: 1, .. }) if bone == "tail"
    ));
    assert!(matches!(
        check(vec![key(1.0, "joint_1"), key(0.5, "joint_1")], 4),
        Err(AnimationError::UnsortedTimes { key: 1, .. })
    ));
    assert!(matches!(
        check(vec![key(0.0, "joint_1"), key(0.0, "joint_1")], 4),
        Err(AnimationError::UnsortedTimes { .. })
    ));
    assert!(matches!(check(vec![key(f64::NAN, "joint_1")], 4), Err(AnimationError::BadTime { .. })));
    assert!(matches!(check(vec![key(-1.0, "joint_1")], 4), Err(AnimationError::BadTime { .. })));
    assert!(matches!(check(vec![], 4), Err(AnimationError::NoKeys { .. })));
    assert!(matches!(check(vec![key(0.0, "joint_1")], 0), Err(AnimationError::ZeroFrames)));
    let mut nan = key(0.0, "joint_1");
    nan.bones.insert("joint_2".into(), [f64::NAN, 0.0, 0.0]);
    assert!(matches!(check(vec![nan], 2), Err(AnimationError::BadAngle { .. })));
    // Malformed JSON and unknown fields are typed errors naming the file.
    let e = Keyframes::from_json_str(r#"{"keys": [{"time": NaN}]}"#, "bad.json").unwrap_err();
    assert!(e.to_string().starts_with("bad.json: "), "{e}");
    assert!(Keyframes::from_json_str(r#"{"keys": [], "speed": 2}"#, "k").is_err());
}

/// A two-instance model on the small quadruped with a non-zero rest pose and poses.
fn model() -> ArticulatedModel {
    let mut m = ArticulatedModel::new(&quadruped(), 2, &[0.4, -1.1], 1.1, 5, &Device::Cpu).unwrap();
    let nb = m.num_parts();
    let t = |p: Vec<[f64; 3]>, s: f64| -> Vec<f32> { p.iter().flatten().map(|x| (x * s) as f32).collect() };
    m.bone_rot_rest = Tensor::from_vec(t(pose(nb, 9), 0.5), (nb, 3), &Device::Cpu).unwrap();
    let both: Vec<f32> = [t(pose(nb, 4), 1.0), t(pose(nb, 5), 1.0)].concat();
    m.instances.bone_rot.set(&Tensor::from_vec(both, (2, nb, 3), &Device::Cpu).unwrap()).unwrap();
    m
}

fn bone_rot(m: &ArticulatedModel, id: usize) -> Vec<[f64; 3]> {
    m.instances.bone_rot.as_tensor().to_vec3::<f32>().unwrap()[id]
        .iter()
        .map(|r| [r[0], r[1], r[2]].map(f64::from))
        .collect()
}

fn global(m: &ArticulatedModel, id: usize) -> artic3d_core::animation::GlobalPose {
    let p = &m.instances;
    let r = p.global_rot.as_tensor().to_vec2::<f32>().unwrap()[id].clone();
    let t = p.global_trans.as_tensor().to_vec2::<f32>().unwrap()[id].clone();
    let s = p.global_scale.as_tensor().to_vec2::<f32>().unwrap()[id][0];
    artic3d_core::animation::GlobalPose {
        rotation: [r[0], r[1], r[2]].map(f64::from),
        translation: [t[0], t[1]].map(f64::from),
        scale: 1.0 + 0.1 * f64::from(s),
    }
}

/// The model's own forward pass for instance 0 at another pose.
fn forward_at(m: &ArticulatedModel, offsets: &[[f64; 3]], level: u32) -> Vec<[f32; 3]> {
    let nb = m.num_parts();
    let keep = m.instances.bone_rot.as_tensor().copy().unwrap();
    let mut all = m.instances.bone_rot.as_tensor().to_vec3::<f32>().unwrap();
    all[0] = offsets.iter().map(|r| r.map(|x| x as f32).to_vec()).collect();
    let flat: Vec<f32> = all.into_iter().flatten().flatten().collect();
    m.instances.bone_rot.set(&Tensor::from_vec(flat, (2, nb, 3), &Device::Cpu).unwrap()).unwrap();
    let out = instance_mesh(m, &m.mlp, 0, level, None).unwrap().positions;
    m.instances.bone_rot.set(&keep).unwrap();
    out
}

fn max_dist(a: &[Vec3], b: &[[f32; 3]]) -> f32 {
    a.iter().zip(b).map(|(p, q)| (*p - Vec3::from_array(*q)).length()).fold(0.0, f32::max)
}

#[test]
fn rigid_part_motion_matches_the_forward_pass_and_the_gltf_channels() {
    let m = model();
    let level = 2;
    let mesh = instance_mesh(&m, &m.mlp, 0, level, None).unwrap();
    let inst = Frame { time: 0.0, bone_rot: bone_rot(&m, 0) };
    let seq = Sequence::between(&inst.bone_rot, &bone_rot(&m, 1), 4, 10.0).unwrap().ping_pong();
    let mut frames = vec![inst];
    frames.extend(seq.frames.iter().cloned());
    let poses = rig_poses(&m, &global(&m, 0), &frames).unwrap();
    let points: Vec<Vec3> = mesh.positions.iter().map(|p| Vec3::from_array(*p)).collect();
    // Library FK: each part moved rigidly from the instance's pose equals the model's
    // forward pass at the frame's pose.
    let mut library = Vec::new();
    for (k, f) in seq.frames.iter().enumerate() {
        let moved = move_points(&points, &mesh.vertex_joint, &part_deltas(&poses[0], &poses[k + 1]));
        let want = forward_at(&m, &f.bone_rot, level);
        let d = max_dist(&moved, &want);
        assert!(d < 2e-5, "frame {k}: rigid motion differs from the forward pass by {d}");
        library.push(moved);
    }
    // The textured GLB with the channels, re-imported with the gltf crate and skinned.
    let atlas = face_atlas(&mesh);
    let glb = textured_glb_bytes(&mesh, &atlas, "test").unwrap();
    let tracks = RotationTracks::from_poses("walk", &bone_names(&m.skeleton), &seq.frames, &poses[1..]);
    let animated = animate_glb(&glb, &tracks, "test GLB").unwrap();
    let dir = artic3d_testkit::scratch_dir("core-anim", "glb");
    let path = dir.join("animated.glb");
    std::fs::write(&path, &animated).unwrap();
    let asset = Asset::load(&path).unwrap();
    assert_eq!(asset.animations.len(), 1);
    assert_eq!(asset.animations[0].channels.len(), m.num_parts());
    assert_eq!(asset.positions.len(), 3 * mesh.faces.len());
    assert_eq!(asset.textures.len(), 1);
    // The texture reproduces the vertex colours at the corners (8-bit).
    let colors = asset.vertex_colors();
    for (k, &v) in mesh.faces.iter().flatten().enumerate().step_by(97) {
        for ch in 0..3 {
            assert!((colors[k][ch] - mesh.colors[v as usize][ch]).abs() < 1.0 / 255.0 + 1e-6);
        }
    }
    let crop = Crop { x0: 0.0, y0: 0.0, side: 96.0, width: 96, height: 96 };
    let cam = instance_camera(&crop, None);
    for (k, f) in seq.frames.iter().enumerate() {
        let skinned = asset.pose(Some(0), f.time as f32);
        let corners: Vec<[f32; 3]> = mesh.faces.iter().flatten().map(|&v| library[k][v as usize].to_array()).collect();
        let d = max_dist(&skinned, &corners);
        assert!(d < 1e-4, "frame {k}: glTF playback differs from the library by {d}");
        let a = render_silhouette(&asset, &skinned, &cam, 96).unwrap();
        let lib: Vec<Vec3> = corners.iter().map(|p| Vec3::from_array(*p)).collect();
        let b = render_silhouette(&asset, &lib, &cam, 96).unwrap();
        let inter = a.iter().zip(&b).filter(|(x, y)| **x > 0.5 && **y > 0.5).count() as f64;
        let union = a.iter().zip(&b).filter(|(x, y)| **x > 0.5 || **y > 0.5).count() as f64;
        assert!(union > 0.0 && inter / union >= 0.999, "frame {k}: IoU {}", inter / union);
    }
    // Bad input to the channel writer is a typed error.
    let mut bad = tracks.clone();
    bad.tracks[0].0 = "nobody".into();
    assert!(matches!(animate_glb(&glb, &bad, "g"), Err(CoreError::Animation(AnimationError::Gltf { .. }))));
    let mut bad = tracks;
    bad.times.swap(0, 1);
    assert!(animate_glb(&glb, &bad, "g").is_err());
    let _ = std::fs::remove_dir_all(&dir);
}
