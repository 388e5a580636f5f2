//! `artic3d transfer` on a tiny three-image run (and a second run with another skeleton):
//! the texture swap keeps the source's geometry and carries the target's atlas byte for
//! byte, the pose transfer ends in the target's pose, the GLBs pass the Khronos validator
//! (when `.ci/run` provides it), and bad input writes nothing.

use std::path::{Path, PathBuf};

mod common;

use common::{bin, root, tiny_config};

fn make_run(dir: &Path, images: &[usize], skeleton: &Path) -> PathBuf {
    common::demo_images(dir, images);
    let cfg = tiny_config(dir);
    let out = common::reconstruct_into_run(dir, skeleton, &cfg, &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    dir.join("run")
}

fn transfer(from: &str, to: &str, what: &str, out: &Path) -> std::process::Output {
    bin().args(["transfer", "--from", from, "--to", to, "--what", what]).arg("--out").arg(out).output().unwrap()
}

/// The first image's PNG bytes and every mesh's positions of a GLB.
fn texture_and_positions(path: &Path) -> (Vec<u8>, Vec<[f32; 3]>) {
    let (doc, buffers, images) = gltf::import(path).unwrap();
    let img = &images[0];
    let mut pos = Vec::new();
    for mesh in doc.meshes() {
        for prim in mesh.primitives() {
            let r = prim.reader(|b| Some(&buffers[b.index()]));
            pos.extend(r.read_positions().unwrap());
        }
    }
    (img.pixels.clone(), pos)
}

#[test]
fn texture_and_pose_transfer() {
    let dir = common::scratch("transfer", "run");
    let run = make_run(&dir, &[0, 1, 2], &root().join("examples/data/fox/skeleton.json"));
    let (a, b) = (format!("{}/0000", run.display()), format!("{}/0002", run.display()));
    let out = dir.join("out");
    let o = transfer(&a, &b, "texture", &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let swapped = out.join("0000_with_0002_texture.glb");
    let (tex, pos) = texture_and_positions(&swapped);
    let (_, own_pos) = texture_and_positions(&run.join("instances/0000.glb"));
    let (target_tex, _) = texture_and_positions(&run.join("instances/0002.glb"));
    assert_eq!(pos, own_pos, "the source's geometry is kept");
    assert_eq!(tex, target_tex, "the target's atlas is carried");
    let o = transfer(&a, &b, "pose", &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let posed = out.join("0000_posed_as_0002.glb");
    assert!(out.join("0000_posed_as_0002.png").is_file());
    let (doc, _, _) = gltf::import(&posed).unwrap();
    let anim = doc.animations().next().expect("an animation to the target's pose");
    let ch = anim.channels().next().unwrap();
    assert_eq!(ch.sampler().input().count(), 2);
    common::validate_glbs(&[swapped, posed]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_transfers_write_nothing() {
    let dir = common::scratch("transfer", "bad");
    let run = make_run(&dir, &[0, 1], &root().join("examples/data/fox/skeleton.json"));
    let out = dir.join("out");
    let a = format!("{}/0000", run.display());
    let o = transfer(&a, &format!("{}/nope", run.display()), "texture", &out);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("nope"));
    let o = transfer("0000", &a, "texture", &out);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("RUN/NAME"));
    // Another skeleton: the Fox's with its first part 1.5 times as long is not the same rig.
    let sk: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root().join("examples/data/fox/skeleton.json")).unwrap())
            .unwrap();
    let mut other = sk.clone();
    if let Some(s) = other["part_scale_y"].as_array_mut() {
        s[0] = serde_json::json!(s[0].as_f64().unwrap() * 1.5);
    }
    let other_path = dir.join("other_skeleton.json");
    std::fs::write(&other_path, serde_json::to_string(&other).unwrap()).unwrap();
    let dir2 = dir.join("second");
    let run2 = make_run(&dir2, &[1], &other_path);
    let o = transfer(&a, &format!("{}/0001", run2.display()), "texture", &out);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("different skeletons"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(!out.exists(), "nothing written");
    let _ = std::fs::remove_dir_all(&dir);
}
