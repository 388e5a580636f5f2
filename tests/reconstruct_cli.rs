//! `artic3d reconstruct` end to end on a few bundled demo images with a tiny configuration:
//! the run folder's files, GLBs that load (and pass the Khronos validator when
//! `ARTIC3D_GLTF_VALIDATOR` names its `validate.js` wrapper), a rig that reproduces the
//! exported pose, and clear errors on bad input.

use std::path::{Path, PathBuf};

mod common;

use common::{bin, root, tiny_config};

fn scratch(name: &str) -> PathBuf {
    common::scratch("rec", name)
}

/// Copies the first `n` demo images and masks into `dir/images`, `dir/masks`.
fn demo_subset(dir: &Path, n: usize) {
    common::demo_images(dir, &(0..n).collect::<Vec<_>>());
}

fn reconstruct(dir: &Path, extra: &[&str]) -> std::process::Output {
    let mut cmd = bin();
    cmd.arg("reconstruct")
        .arg("--images")
        .arg(dir.join("images"))
        .arg("--masks")
        .arg(dir.join("masks"))
        .arg("--skeleton")
        .arg(root().join("examples/data/fox/skeleton.json"))
        .arg("--out")
        .arg(dir.join("run"))
        .arg("--quiet")
        .args(extra);
    cmd.output().unwrap()
}

#[test]
fn writes_a_complete_run_folder() {
    let dir = scratch("full");
    demo_subset(&dir, 3);
    let cfg = tiny_config(&dir);
    let out = reconstruct(&dir, &["--config", cfg.to_str().unwrap(), "--seed", "3"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let run = dir.join("run");
    for f in ["run.toml", "skeleton.json", "report.json", "shared.glb", "model.safetensors"] {
        assert!(run.join(f).is_file(), "missing {f}");
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["images"].as_array().unwrap().len(), 3);
    assert!(report["stages"].as_array().unwrap().len() >= 9);
    let params = candle_core::safetensors::load(run.join("model.safetensors"), &candle_core::Device::Cpu).unwrap();
    assert_eq!(params["bone_rot"].dims(), &[3, 16, 3]);
    assert!(params.contains_key("instance.2.texture"));
    let mut glbs = vec![run.join("shared.glb")];
    let mut counts = Vec::new();
    for i in 0..3 {
        let name = format!("{i:04}");
        for ext in ["glb", "json", "obj", "mtl", "png"] {
            assert!(run.join("instances").join(format!("{name}.{ext}")).is_file(), "missing {name}.{ext}");
        }
        assert!(run.join("renders").join(format!("{name}_overlay.png")).is_file());
        for az in [0, 90, 180, 270] {
            assert!(run.join("renders").join(format!("{name}_view_{az:03}.png")).is_file(), "missing view {az}");
        }
        let glb = run.join("instances").join(format!("{name}.glb"));
        let doc = gltf::Gltf::open(&glb).unwrap();
        let skin = doc.skins().next().expect("a skin");
        let sk = artic3d::skeleton::Skeleton::from_json_file(run.join("skeleton.json")).unwrap();
        assert_eq!(skin.joints().count(), sk.num_joints());
        // The skinned mesh at the exported pose reproduces the stored positions, and every
        // instance shares one vertex order.
        let asset = artic3d::render::asset::Asset::load(&glb).unwrap();
        let posed = asset.pose(None, 0.0);
        let worst = posed.iter().zip(&asset.positions).map(|(a, b)| (*a - *b).length()).fold(0f32, f32::max);
        assert!(worst < 1e-4, "skinning moves vertices by {worst}");
        counts.push(asset.positions.len());
        glbs.push(glb);
    }
    assert!(counts.windows(2).all(|w| w[0] == w[1]));
    // The resolved configuration round-trips: the run can be repeated from its run.toml.
    let cfg2 = artic3d::run_folder::read_run_file(&run.join("run.toml")).unwrap().config;
    assert_eq!(cfg2.size, 64);
    common::validate_glbs(&glbs);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_input_gets_clear_errors() {
    let dir = scratch("bad");
    demo_subset(&dir, 2);
    let cfg = tiny_config(&dir);
    let cfg = cfg.to_str().unwrap();
    // --reference (discovery) together with --skeleton.
    let out = reconstruct(&dir, &["--config", cfg, "--reference", "0000"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot be used with --skeleton"));
    // A missing mask.
    std::fs::remove_file(dir.join("masks/0001.png")).unwrap();
    let out = reconstruct(&dir, &["--config", cfg]);
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("no mask for image 0001"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // A mask of the wrong size.
    image::GrayImage::new(20, 30).save(dir.join("masks/0001.png")).unwrap();
    let out = reconstruct(&dir, &["--config", cfg]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("mask is 20×30"), "{}", String::from_utf8_lossy(&out.stderr));
    // An empty mask.
    image::GrayImage::new(256, 256).save(dir.join("masks/0001.png")).unwrap();
    let out = reconstruct(&dir, &["--config", cfg]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("the mask is empty"));
    // A tiny image.
    image::RgbImage::new(8, 8).save(dir.join("images/0001.png")).unwrap();
    let out = reconstruct(&dir, &["--config", cfg]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("smaller than 32 px"));
    // An unreadable image.
    std::fs::write(dir.join("images/0001.png"), b"not a png").unwrap();
    let out = reconstruct(&dir, &["--config", cfg]);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("0001.png"));
    // A malformed configuration.
    std::fs::write(dir.join("bad.toml"), "size = \"big\"").unwrap();
    let out = reconstruct(&dir, &["--config", dir.join("bad.toml").to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("bad.toml"));
    // Nothing was written for the failed runs.
    assert!(!dir.join("run/report.json").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
