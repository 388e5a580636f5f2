//! `artic3d features` and `reconstruct --features/--dino` end to end, with the tiny
//! random-weight DINO of the parity fixtures standing in for real weights (the code path is
//! the one real weights take), and clear errors for bad feature folders.

use std::path::{Path, PathBuf};

mod common;

use common::{bin, demo_images, root, tiny_config};

fn scratch(name: &str) -> PathBuf {
    common::scratch("feat", name)
}

fn tiny_dino() -> PathBuf {
    root().join("fixtures/parity/vit_dino")
}

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn features(dir: &Path, extra: &[&str]) -> std::process::Output {
    bin()
        .arg("features")
        .arg("--images")
        .arg(dir.join("images"))
        .arg("--out")
        .arg(dir.join("feat"))
        .args(extra)
        .output()
        .unwrap()
}

fn reconstruct(dir: &Path, extra: &[&str]) -> std::process::Output {
    let cfg = tiny_config(dir);
    bin()
        .arg("reconstruct")
        .arg("--images")
        .arg(dir.join("images"))
        .arg("--skeleton")
        .arg(root().join("examples/data/fox/skeleton.json"))
        .arg("--config")
        .arg(cfg)
        .arg("--out")
        .arg(dir.join("run"))
        .arg("--quiet")
        .args(extra)
        .output()
        .unwrap()
}

#[test]
fn features_then_reconstruct_from_them() {
    let dir = scratch("flow");
    demo_images(&dir, &[0, 1, 2]);
    let masks = dir.join("masks");
    let out = features(&dir, &["--dino", tiny_dino().to_str().unwrap(), "--masks", masks.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    for name in ["0000", "0001", "0002"] {
        let map = artic3d_core::FeatureMap::read(&dir.join(format!("feat/{name}.safetensors"))).unwrap();
        // The tiny model: 32 channels, patch 8 on a 512² input.
        assert_eq!((map.dim, map.h, map.w), (32, 64, 64));
        assert!(map.saliency.as_ref().is_some_and(|s| s.iter().all(|v| (0.0..=1.0).contains(v))));
        assert!(dir.join(format!("feat/masks/{name}.png")).is_file());
        assert!(dir.join(format!("feat/clusters/{name}.png")).is_file());
    }
    let feat = dir.join("feat");
    let out = reconstruct(&dir, &["--features", feat.to_str().unwrap(), "--masks", masks.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("run/report.json")).unwrap()).unwrap();
    // Stage G runs with the semantic terms.
    let stages = report["stages"].as_array().unwrap();
    let g = stages.iter().find(|s| s["name"] == "G").expect("stage G ran");
    assert!(g["last"]["feat"].as_f64().is_some_and(f64::is_finite), "{g}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn reconstruct_with_a_dino_model_on_the_fly() {
    let dir = scratch("dino");
    demo_images(&dir, &[3, 4]);
    let masks = dir.join("masks");
    let out = reconstruct(&dir, &["--dino", tiny_dino().to_str().unwrap(), "--masks", masks.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(dir.join("run/shared.glb").is_file());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_feature_sources_get_clear_errors() {
    let dir = scratch("bad");
    demo_images(&dir, &[0, 1]);
    let masks = dir.join("masks");
    let m = masks.to_str().unwrap();
    // A DINO v1 model given as DINOv2, and a CLIP model given as DINO.
    let out = features(&dir, &["--dinov2", tiny_dino().to_str().unwrap()]);
    assert!(!out.status.success() && stderr(&out).contains("not Dinov2"), "{}", stderr(&out));
    let clip = root().join("fixtures/parity/clip_vision");
    let out = features(&dir, &["--dino", clip.to_str().unwrap(), "--masks", m]);
    assert!(!out.status.success() && stderr(&out).contains("clip_vision"), "{}", stderr(&out));
    // No masks and no features.
    let out = reconstruct(&dir, &[]);
    assert!(!out.status.success() && stderr(&out).contains("feature source"), "{}", stderr(&out));
    // A feature folder missing an image, then one with a wrong tensor name.
    let feat = dir.join("feat");
    std::fs::create_dir_all(&feat).unwrap();
    let map = artic3d_core::FeatureMap { dim: 2, h: 4, w: 4, features: vec![0.5; 32], saliency: None, bbox: None };
    std::fs::write(feat.join("0000.safetensors"), map.to_bytes().unwrap()).unwrap();
    let f = feat.to_str().unwrap();
    let out = reconstruct(&dir, &["--features", f, "--masks", m]);
    assert!(!out.status.success() && stderr(&out).contains("0001.safetensors"), "{}", stderr(&out));
    let t = candle_core::Tensor::zeros((2, 4, 4), candle_core::DType::F32, &candle_core::Device::Cpu).unwrap();
    std::fs::write(feat.join("0001.safetensors"), safetensors::serialize([("feats", &t)], None).unwrap()).unwrap();
    let out = reconstruct(&dir, &["--features", f, "--masks", m]);
    assert!(
        stderr(&out).contains("0001.safetensors") && stderr(&out).contains("no tensor `features`"),
        "{}",
        stderr(&out)
    );
    assert!(!dir.join("run/report.json").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
