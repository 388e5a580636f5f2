//! `artic3d eval --clip` end to end: a tiny run folder from three demo images, then the CLIP
//! similarity with a small random-weight `CLIPModel` assembled from the parity fixtures
//! (their vision and text towers, a token embedding widened to the real 49,408-id vocabulary,
//! the real tokenizer). Random weights make the numbers meaningless; what is checked is the
//! protocol — 36 views, both scores per instance, cosines in [-1, 1], `eval.json` — and the
//! errors for a bad weights folder. Parity with transformers is `artic3d-diffusion`'s
//! `parity` test.

use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};

mod common;

use common::{bin, root};

/// The repository's random-weight CLIP parity fixtures (`fixtures/parity`, through
/// `artic3d_testkit`), shared with the parity and manifest tests of `artic3d-diffusion`.
fn fixtures() -> PathBuf {
    for case in ["clip_vision", "clip_text_proj", "tokenizer"] {
        artic3d_testkit::parity_case(case);
    }
    artic3d_testkit::fixtures_dir().join("parity")
}

fn tiny_clip(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    let mut tensors =
        candle_core::safetensors::load(fixtures().join("clip_vision/model.safetensors"), &Device::Cpu).unwrap();
    tensors.extend(
        candle_core::safetensors::load(fixtures().join("clip_text_proj/model.safetensors"), &Device::Cpu).unwrap(),
    );
    let width = tensors["text_model.embeddings.token_embedding.weight"].dim(1).unwrap();
    tensors.insert(
        "text_model.embeddings.token_embedding.weight".into(),
        Tensor::randn(0f32, 0.05, (49408, width), &Device::Cpu).unwrap(),
    );
    candle_core::safetensors::save(&tensors, dir.join("model.safetensors")).unwrap();
    let read = |p: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(fixtures().join(p)).unwrap()).unwrap()
    };
    let mut text = read("clip_text_proj/config.json");
    text["vocab_size"] = 49408.into();
    let vision = read("clip_vision/config.json");
    assert_eq!(text["projection_dim"], vision["projection_dim"]);
    let config = serde_json::json!({
        "architectures": ["CLIPModel"],
        "model_type": "clip",
        "projection_dim": vision["projection_dim"],
        "text_config": text,
        "vision_config": vision,
    });
    std::fs::write(dir.join("config.json"), serde_json::to_string_pretty(&config).unwrap()).unwrap();
    std::fs::copy(fixtures().join("tokenizer/tokenizer.json"), dir.join("tokenizer.json")).unwrap();
}

fn scratch(name: &str) -> PathBuf {
    common::scratch("evalclip", name)
}

fn tiny_run(dir: &Path) -> PathBuf {
    let src = root().join("examples/data/fox");
    common::demo_images(dir, &[0, 1, 2]);
    let cfg = common::tiny_config(dir);
    let out = bin()
        .arg("reconstruct")
        .args(["--images", dir.join("images").to_str().unwrap(), "--masks", dir.join("masks").to_str().unwrap()])
        .args(["--skeleton", src.join("skeleton.json").to_str().unwrap()])
        .args(["--config", cfg.to_str().unwrap(), "--out", dir.join("run").to_str().unwrap(), "--quiet"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    dir.join("run")
}

fn eval(dir: &Path, run: &Path, clip: &Path) -> std::process::Output {
    bin()
        .arg("eval")
        .args(["--run", run.to_str().unwrap()])
        .args(["--annotations", root().join("examples/data/fox/gt.json").to_str().unwrap()])
        .args(["--masks", dir.join("masks").to_str().unwrap(), "--images", dir.join("images").to_str().unwrap()])
        .args(["--clip", clip.to_str().unwrap(), "--class", "fox"])
        .output()
        .unwrap()
}

#[test]
fn eval_computes_clip_similarity_over_36_views() {
    let dir = scratch("clip");
    let run = tiny_run(&dir);
    tiny_clip(&dir.join("clip"));
    let out = eval(&dir, &run, &dir.join("clip"));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}\n{}", stdout, String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("36 views at 30° elevation"), "{stdout}");
    assert!(stdout.contains("A photo of a fox"), "{stdout}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("eval.json")).unwrap()).unwrap();
    let scores = &report["clip"]["scores"];
    assert_eq!(scores["views"], 36);
    let per = scores["per_instance"].as_array().unwrap();
    assert_eq!(per.len(), 3);
    for s in per {
        for key in ["image_image", "image_text"] {
            let v = s[key].as_f64().unwrap_or_else(|| panic!("{key} missing in {s}"));
            assert!((-1.0..=1.0).contains(&v), "{key} = {v}");
        }
    }
    // The renders the scores come from are real pictures of the instance.
    let instances = artic3d::run_folder::load_instances(&run).unwrap();
    let renders = artic3d::core::eval::orbit_renders(&instances[0], 64).unwrap();
    assert_eq!(renders.len(), 36);
    for r in [&renders[0], &renders[9], &renders[18]] {
        let covered = r.pixels().filter(|p| p.0 != [255, 255, 255]).count();
        assert!(covered > 64 * 64 / 20 && covered < 64 * 64 * 9 / 10, "coverage {covered}");
    }
    // A weights folder without the text tower is a clear error.
    let bad = dir.join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::copy(fixtures().join("clip_vision/model.safetensors"), bad.join("model.safetensors")).unwrap();
    std::fs::copy(dir.join("clip/config.json"), bad.join("config.json")).unwrap();
    std::fs::copy(dir.join("clip/tokenizer.json"), bad.join("tokenizer.json")).unwrap();
    let out = eval(&dir, &run, &bad);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("loading CLIP") && stderr.contains("text_model"), "{stderr}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn eval_without_weights_says_clip_was_skipped() {
    let dir = scratch("noclip");
    let run = tiny_run(&dir);
    let out = bin()
        .arg("eval")
        .args(["--run", run.to_str().unwrap()])
        .args(["--annotations", root().join("examples/data/fox/gt.json").to_str().unwrap()])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("CLIP: skipped (no CLIP ViT-B/32 weights given"), "{stdout}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("eval.json")).unwrap()).unwrap();
    assert!(report["clip"]["skipped"].as_str().is_some());
    std::fs::remove_dir_all(&dir).ok();
}
