//! Stable Diffusion loading on bad input: a missing folder or file, the `.fp16` variants, a
//! wrong-shape or missing tensor, an unsupported config, inputs that do not fit — each a typed
//! error naming what is wrong (the path; for weights the tensor and the file). The folder is a
//! copy of the tiny parity fixtures in the hub layout, written to a scratch folder.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use artic3d_diffusion::{
    ClipPadding, DiffusionError, SdLoadOptions, SdUnet, SdVae, StableDiffusion, StableDiffusionFiles,
};
use artic3d_testkit::{parity_case, scratch_dir};
use candle_core::{DType, Device, Tensor};

/// A tiny SD folder: `unet/` (parity `unet`), `vae/` (parity `vae_encode`), `text_encoder/`
/// (parity `clip_text`), `tokenizer/` (the legacy files of parity `tokenizer`, no
/// `tokenizer.json`, as diffusers ships it).
fn tiny_sd(name: &str) -> PathBuf {
    let root = scratch_dir("sd", name);
    let copy = |case: &str, sub: &str, files: &[&str]| {
        std::fs::create_dir_all(root.join(sub)).unwrap();
        for f in files {
            std::fs::copy(parity_case(case).join(f), root.join(sub).join(f)).unwrap();
        }
    };
    copy("unet", "unet", &["config.json", "diffusion_pytorch_model.safetensors"]);
    copy("vae_encode", "vae", &["config.json", "diffusion_pytorch_model.safetensors"]);
    copy("clip_text", "text_encoder", &["config.json", "model.safetensors"]);
    copy("tokenizer", "tokenizer", &["vocab.json", "merges.txt", "tokenizer_config.json", "special_tokens_map.json"]);
    root
}

fn load(root: &Path) -> Result<StableDiffusion, DiffusionError> {
    StableDiffusion::load(root, &SdLoadOptions::for_device(&Device::Cpu))
}

fn rewrite(path: &Path, edit: impl FnOnce(&mut HashMap<String, Tensor>)) {
    let mut tensors = candle_core::safetensors::load(path, &Device::Cpu).unwrap();
    edit(&mut tensors);
    candle_core::safetensors::save(&tensors, path).unwrap();
}

#[test]
fn the_tiny_folder_loads_and_runs() {
    let root = tiny_sd("ok");
    let sd = load(&root).unwrap();
    assert_eq!(sd.tokenizer.padding(), ClipPadding::Zero, "SD 2.x pads with `!`");
    assert!(sd.files.unet_weights.ends_with("unet/diffusion_pytorch_model.safetensors"));
    let z = Tensor::zeros((2, 4, 8, 8), DType::F32, &Device::Cpu).unwrap();
    let ctx = Tensor::zeros((2, 77, 32), DType::F32, &Device::Cpu).unwrap();
    assert_eq!(sd.unet.forward(&z, 500.0, &ctx).unwrap().dims(), &[2, 4, 8, 8]);
    // Odd latent sides: the upsampler follows the skip connection's size.
    let z7 = Tensor::zeros((2, 4, 7, 9), DType::F32, &Device::Cpu).unwrap();
    assert_eq!(sd.unet.forward(&z7, 1.0, &ctx).unwrap().dims(), &[2, 4, 7, 9]);
    let img = Tensor::zeros((1, 3, 16, 16), DType::F32, &Device::Cpu).unwrap();
    let (mean, std) = sd.vae.encode_moments(&img).unwrap();
    assert_eq!((mean.dims(), std.dims()), (&[1, 4, 8, 8][..], &[1, 4, 8, 8][..]));
    assert_eq!(sd.vae.decode(&mean).unwrap().dims(), &[1, 3, 16, 16]);
    // The tiny text encoder has 1,000 ids: real CLIP ids are refused, naming the vocabulary.
    let err = sd.text_embeddings(&["A photo of a zebra"]).unwrap_err();
    assert!(matches!(err, DiffusionError::Input(_)) && err.to_string().contains("vocabulary"), "{err}");
    let (ids, truncated) = sd.tokenizer.encode_with_info("Hello, World!!!").unwrap();
    assert_eq!((&ids[..6], truncated), (&[49406, 3306, 267, 1002, 0, 0][..], false), "`!` is the added pad token");
    std::fs::remove_dir_all(&root).ok();
}

#[test]
fn missing_folder_and_files_are_io_errors_naming_the_path() {
    let nowhere = std::env::temp_dir().join("artic3d-sd-no-such-folder");
    let err = StableDiffusionFiles::locate(&nowhere).unwrap_err();
    assert!(matches!(err, DiffusionError::Io { .. }), "{err:?}");
    assert!(err.to_string().contains("artic3d-sd-no-such-folder"), "{err}");
    let root = tiny_sd("missing");
    for (sub, file, expect) in [
        ("unet", "diffusion_pytorch_model.safetensors", "missing unet/diffusion_pytorch_model.safetensors"),
        ("vae", "config.json", "missing vae/config.json"),
        ("text_encoder", "model.safetensors", "missing text_encoder/model.safetensors"),
        ("tokenizer", "merges.txt", "missing tokenizer/merges.txt"),
    ] {
        let path = root.join(sub).join(file);
        let kept = root.join(sub).join(format!("{file}.kept"));
        std::fs::rename(&path, &kept).unwrap();
        let err = load(&root).err().unwrap();
        let msg = err.to_string();
        assert!(matches!(err, DiffusionError::Io { .. }), "{msg}");
        assert!(msg.contains(expect) && msg.contains("Stable Diffusion folder"), "{msg}");
        std::fs::rename(&kept, &path).unwrap();
    }
    std::fs::remove_dir_all(&root).ok();
}

#[test]
fn fp16_and_model_safetensors_variants_are_found() {
    let root = tiny_sd("variants");
    let unet = root.join("unet");
    std::fs::rename(
        unet.join("diffusion_pytorch_model.safetensors"),
        unet.join("diffusion_pytorch_model.fp16.safetensors"),
    )
    .unwrap();
    let vae = root.join("vae");
    std::fs::rename(vae.join("diffusion_pytorch_model.safetensors"), vae.join("model.safetensors")).unwrap();
    let files = StableDiffusionFiles::locate(&root).unwrap();
    assert!(files.unet_weights.ends_with("diffusion_pytorch_model.fp16.safetensors"));
    assert!(files.vae_weights.ends_with("vae/model.safetensors"));
    SdUnet::load(&unet, DType::F32, &Device::Cpu).unwrap();
    SdVae::load(&vae, DType::F32, &Device::Cpu).unwrap();
    std::fs::remove_dir_all(&root).ok();
}

#[test]
fn wrong_shape_and_missing_tensors_name_the_tensor_and_the_file() {
    let root = tiny_sd("shape");
    let unet_file = root.join("unet/diffusion_pytorch_model.safetensors");
    let name = "down_blocks.0.attentions.0.proj_in.weight";
    rewrite(&unet_file, |t| {
        t.insert(name.into(), Tensor::zeros((16, 15), DType::F32, &Device::Cpu).unwrap());
    });
    let err = load(&root).err().unwrap();
    let msg = err.to_string();
    assert!(matches!(err, DiffusionError::Weights { .. }), "{msg}");
    assert!(
        msg.contains(name) && msg.contains("diffusion_pytorch_model.safetensors") && msg.contains("shape"),
        "{msg}"
    );
    std::fs::copy(parity_case("unet").join("diffusion_pytorch_model.safetensors"), &unet_file).unwrap();
    // A missing VAE attention tensor.
    let vae_file = root.join("vae/diffusion_pytorch_model.safetensors");
    let name = "encoder.mid_block.attentions.0.to_v.bias";
    rewrite(&vae_file, |t| {
        t.remove(name).unwrap();
    });
    let msg = load(&root).err().unwrap().to_string();
    assert!(msg.contains("to_v.bias") && msg.contains("vae/diffusion_pytorch_model.safetensors"), "{msg}");
    std::fs::copy(parity_case("vae_encode").join("diffusion_pytorch_model.safetensors"), &vae_file).unwrap();
    // A text encoder with the wrong width of one layer norm.
    let te_file = root.join("text_encoder/model.safetensors");
    let name = "text_model.encoder.layers.1.layer_norm2.weight";
    rewrite(&te_file, |t| {
        t.insert(name.into(), Tensor::zeros(31, DType::F32, &Device::Cpu).unwrap());
    });
    let msg = load(&root).err().unwrap().to_string();
    assert!(msg.contains(name) && msg.contains("text_encoder/model.safetensors"), "{msg}");
    std::fs::remove_dir_all(&root).ok();
}

#[test]
fn unsupported_configs_name_the_file_and_the_field() {
    let root = tiny_sd("config");
    let edit = |sub: &str, from: &str, to: &str| {
        let p = root.join(sub).join("config.json");
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(text.contains(from), "{sub}: {from}");
        std::fs::write(&p, text.replace(from, to)).unwrap();
        text
    };
    for (sub, from, to, field) in [
        ("unet", "\"class_embed_type\": null", "\"class_embed_type\": \"timestep\"", "class_embed_type"),
        (
            "unet",
            "\"time_embedding_type\": \"positional\"",
            "\"time_embedding_type\": \"fourier\"",
            "time_embedding_type",
        ),
        ("unet", "\"num_attention_heads\": null", "\"num_attention_heads\": 4", "num_attention_heads"),
        ("vae", "\"mid_block_add_attention\": true", "\"mid_block_add_attention\": false", "mid_block_add_attention"),
        ("text_encoder", "\"hidden_act\": \"gelu\"", "\"hidden_act\": \"relu\"", "hidden_act"),
    ] {
        let original = edit(sub, from, to);
        let err = load(&root).err().unwrap();
        let msg = err.to_string();
        assert!(matches!(err, DiffusionError::Config { .. }), "{msg}");
        assert!(msg.contains(field) && msg.contains(&format!("{sub}/config.json")), "{msg}");
        std::fs::write(root.join(sub).join("config.json"), original).unwrap();
    }
    std::fs::remove_dir_all(&root).ok();
}

#[test]
fn inputs_that_do_not_fit_are_refused() {
    let dir = parity_case("unet");
    let unet = SdUnet::load(&dir, DType::F32, &Device::Cpu).unwrap();
    let z = Tensor::zeros((1, 4, 8, 8), DType::F32, &Device::Cpu).unwrap();
    let wide = Tensor::zeros((1, 77, 33), DType::F32, &Device::Cpu).unwrap();
    assert!(matches!(unet.forward(&z, 1.0, &wide), Err(DiffusionError::Input(_))));
    let z3 = Tensor::zeros((1, 3, 8, 8), DType::F32, &Device::Cpu).unwrap();
    let ctx = Tensor::zeros((1, 77, 32), DType::F32, &Device::Cpu).unwrap();
    assert!(matches!(unet.forward(&z3, 1.0, &ctx), Err(DiffusionError::Input(_))));
    let vae = SdVae::load(&parity_case("vae_encode"), DType::F32, &Device::Cpu).unwrap();
    let odd = Tensor::zeros((1, 3, 15, 16), DType::F32, &Device::Cpu).unwrap();
    assert!(matches!(vae.encode_moments(&odd), Err(DiffusionError::Input(_))));
    let z8 = Tensor::zeros((1, 8, 4, 4), DType::F32, &Device::Cpu).unwrap();
    assert!(matches!(vae.decode(&z8), Err(DiffusionError::Input(_))));
}
