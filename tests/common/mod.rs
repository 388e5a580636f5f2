//! Helpers shared by the facade's integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

/// The repository root, and fresh scratch folders (`scratch(prefix, name)`): the workspace's
/// test kit.
pub use artic3d_testkit::{scratch_dir as scratch, workspace_root as root};

/// The `artic3d` binary.
pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_artic3d"))
}

/// Copies the named demo images and their masks (`0000`…) into `dir/images`, `dir/masks`.
pub fn demo_images(dir: &Path, indices: &[usize]) {
    let src = root().join("examples/data/fox");
    for sub in ["images", "masks"] {
        std::fs::create_dir_all(dir.join(sub)).unwrap();
        for i in indices {
            let f = format!("{i:04}.png");
            std::fs::copy(src.join(sub).join(&f), dir.join(sub).join(&f)).unwrap();
        }
    }
}

/// Writes a configuration small enough for a test (64 px, a handful of iterations per
/// stage) to `dir/tiny.toml` and returns its path.
pub fn tiny_config(dir: &Path) -> PathBuf {
    tiny_config_with(dir, |_| {})
}

/// [`tiny_config`] with `edit` applied last.
#[allow(dead_code)]
pub fn tiny_config_with(dir: &Path, edit: impl FnOnce(&mut artic3d::ReconstructConfig)) -> PathBuf {
    let mut cfg = artic3d::ReconstructConfig::fast();
    cfg.size = 64;
    cfg.faces_per_pixel = 4;
    cfg.feature_grid = 16;
    cfg.reg_level = 2;
    cfg.export_level = 2;
    cfg.azimuth_search.candidates = 4;
    cfg.azimuth_search.tilts = vec![0.0];
    cfg.azimuth_search.iters = 3;
    cfg.azimuth_search.size = 32;
    for s in cfg.joint_stages.iter_mut().chain(cfg.instance_stages.iter_mut()) {
        s.iters = 2;
        s.mesh_level = s.mesh_level.min(2);
    }
    edit(&mut cfg);
    let path = dir.join("tiny.toml");
    std::fs::write(&path, artic3d::run_folder::config_to_toml(&cfg, 0).unwrap()).unwrap();
    path
}

/// Assembles a tiny Stable Diffusion folder in the diffusers layout under `dir/sd` from the
/// random-weight parity fixtures (UNet, VAE, tokenizer as shipped; the text encoder's
/// vocabulary widened to the real tokenizer's 49,408 ids with seeded random rows) and
/// returns its path. Everything SD-shaped runs on it in seconds: it is the real loader and
/// the real architectures, with weights that mean nothing.
#[allow(dead_code)]
pub fn tiny_stable_diffusion(dir: &Path) -> PathBuf {
    use candle_core::{DType, Device, Tensor};
    let sd = dir.join("sd");
    let parity = root().join("fixtures/parity");
    let copy = |from: &str, file: &str, to: &str| {
        std::fs::create_dir_all(sd.join(to)).unwrap();
        std::fs::copy(parity.join(from).join(file), sd.join(to).join(file)).unwrap();
    };
    copy("unet", "config.json", "unet");
    copy("unet", "diffusion_pytorch_model.safetensors", "unet");
    copy("vae_decode", "config.json", "vae");
    copy("vae_decode", "diffusion_pytorch_model.safetensors", "vae");
    for f in ["vocab.json", "merges.txt", "tokenizer_config.json", "special_tokens_map.json"] {
        copy("tokenizer", f, "tokenizer");
    }
    let te = sd.join("text_encoder");
    std::fs::create_dir_all(&te).unwrap();
    let mut cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(parity.join("clip_text/config.json")).unwrap()).unwrap();
    cfg["vocab_size"] = 49408.into();
    cfg["eos_token_id"] = 49407.into();
    std::fs::write(te.join("config.json"), serde_json::to_string_pretty(&cfg).unwrap()).unwrap();
    let mut w = candle_core::safetensors::load(parity.join("clip_text/model.safetensors"), &Device::Cpu).unwrap();
    let name = "text_model.embeddings.token_embedding.weight";
    let hidden = w[name].dim(1).unwrap();
    let rows: Vec<f32> = (0..49408 * hidden).map(|i| (((i * 7919) % 1000) as f32 / 1000.0 - 0.5) * 0.1).collect();
    w.insert(name.into(), Tensor::from_vec(rows, (49408, hidden), &Device::Cpu).unwrap().to_dtype(DType::F32).unwrap());
    candle_core::safetensors::save(&w, te.join("model.safetensors")).unwrap();
    sd
}

/// Runs the Khronos glTF-Validator on `glbs` when `ARTIC3D_GLTF_VALIDATOR` names its
/// `validate.js` wrapper (`.ci/run` sets it), asserting zero errors and warnings; says so
/// on stderr when it is skipped.
#[allow(dead_code)]
pub fn validate_glbs(glbs: &[PathBuf]) {
    if let Some(validator) = std::env::var_os("ARTIC3D_GLTF_VALIDATOR") {
        let out = Command::new("node").arg(validator).args(glbs).output().unwrap();
        assert!(out.status.success(), "glTF-Validator: {}", String::from_utf8_lossy(&out.stdout));
    } else {
        eprintln!("SKIPPED the Khronos glTF-Validator check: set ARTIC3D_GLTF_VALIDATOR (.ci/run does)");
    }
}

/// `artic3d reconstruct --quiet` of `dir/images` + `dir/masks` with `skeleton` and the
/// configuration file `config` into `dir/run`, plus `extra` arguments.
#[allow(dead_code)]
pub fn reconstruct_into_run(dir: &Path, skeleton: &Path, config: &Path, extra: &[&str]) -> std::process::Output {
    bin()
        .arg("reconstruct")
        .arg("--images")
        .arg(dir.join("images"))
        .arg("--masks")
        .arg(dir.join("masks"))
        .arg("--skeleton")
        .arg(skeleton)
        .arg("--config")
        .arg(config)
        .arg("--out")
        .arg(dir.join("run"))
        .arg("--quiet")
        .args(extra)
        .output()
        .unwrap()
}
