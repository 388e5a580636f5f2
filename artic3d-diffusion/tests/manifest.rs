//! The full-size layouts of openai/clip-vit-base-patch32, facebook/dino-vits8,
//! facebook/dinov2-small and the three networks of stabilityai/stable-diffusion-2-1-base: building the models from the manifests in the repository's
//! `fixtures/manifests/` consumes every listed tensor with its listed shape (with a recording
//! backend that hands out zero tensors), so a real download loads. The DINO manifests are also
//! renamed to the torch.hub layout, whose sizes are inferred from the shapes alone.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, Mutex};

use artic3d_diffusion::{
    ClipConfig, ClipTextModel, ClipVisionModel, DinoConfig, DinoModel, DinoNaming, DinoVariant, SdTextEncoder, SdUnet,
    SdUnetConfig, SdVae, SdVaeConfig, Weights, sd_text_config,
};
use candle_core::{DType, Device, Shape, Tensor};
use candle_nn::var_builder::SimpleBackend;
use candle_nn::{Init, VarBuilder};

mod common;

struct Recording {
    shapes: BTreeMap<String, Vec<usize>>,
    used: Arc<Mutex<BTreeSet<String>>>,
}

impl SimpleBackend for Recording {
    fn get(&self, s: Shape, name: &str, _: Init, dtype: DType, dev: &Device) -> candle_core::Result<Tensor> {
        let want = self.shapes.get(name).ok_or_else(|| candle_core::Error::Msg(format!("unknown tensor {name}")))?;
        if want.as_slice() != s.dims() {
            candle_core::bail!("{name}: manifest shape {want:?}, model asks {:?}", s.dims());
        }
        self.used.lock().unwrap().insert(name.to_string());
        Tensor::zeros((), dtype, dev)?.broadcast_as(s)
    }

    fn get_unchecked(&self, name: &str, dtype: DType, dev: &Device) -> candle_core::Result<Tensor> {
        let s = self.shapes.get(name).ok_or_else(|| candle_core::Error::Msg(format!("unknown tensor {name}")))?.clone();
        self.get(Shape::from(s), name, Init::Const(0.0), dtype, dev)
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.shapes.contains_key(name)
    }
}

/// The manifest's tensor shapes, checked against its `n_tensors`.
fn manifest_shapes(dir: &std::path::Path) -> BTreeMap<String, Vec<usize>> {
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("manifest.json")).expect("manifest.json")).unwrap();
    let shapes: BTreeMap<String, Vec<usize>> = manifest["tensors"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, v)| {
            (k.clone(), v["shape"].as_array().unwrap().iter().map(|d| d.as_u64().unwrap() as usize).collect())
        })
        .collect();
    assert_eq!(shapes.len(), manifest["n_tensors"].as_u64().unwrap() as usize);
    shapes
}

/// Weights over a recording backend, and the set of names the model read.
fn recording(shapes: &BTreeMap<String, Vec<usize>>, label: &str) -> (Weights, Arc<Mutex<BTreeSet<String>>>) {
    let used = Arc::new(Mutex::new(BTreeSet::new()));
    let backend = Recording { shapes: shapes.clone(), used: used.clone() };
    let vb = VarBuilder::from_backend(Box::new(backend), DType::F32, Device::Cpu);
    (Weights::from_var_builder(vb, label), used)
}

#[test]
fn clip_vit_base_patch32_manifest_is_consumed_exactly() {
    let dir = artic3d_testkit::manifest_dir("clip_vit_base_patch32");
    let shapes = manifest_shapes(&dir);
    let config = ClipConfig::from_file(&dir.join("config.json")).unwrap();
    let used = Arc::new(Mutex::new(BTreeSet::new()));
    let backend = Recording { shapes: shapes.clone(), used: used.clone() };
    let vb = VarBuilder::from_backend(Box::new(backend), DType::F32, Device::Cpu);
    let weights = Weights::from_var_builder(vb, "manifest");
    let vision = ClipVisionModel::new(&weights, config.vision.as_ref().unwrap()).unwrap();
    let text = ClipTextModel::new(&weights, config.text.as_ref().unwrap()).unwrap();
    assert_eq!(
        (vision.config().image_size, vision.config().patch_size, vision.config().projection_dim),
        (224, 32, 512)
    );
    assert_eq!(text.config().eos_token_id, 2, "legacy argmax pooling");
    let used = used.lock().unwrap().clone();
    // `logit_scale` only scales logits; cosine similarities do not need it.
    let unused: Vec<_> = shapes.keys().filter(|k| !used.contains(*k) && k.as_str() != "logit_scale").collect();
    assert!(unused.is_empty(), "manifest tensors the model never reads: {unused:?}");
    assert_eq!(used.len(), shapes.len() - 1);
}

#[test]
fn wrong_shape_and_missing_weights_are_typed_errors() {
    let dir = artic3d_testkit::parity_case("clip_vision");
    let config = ClipConfig::from_file(&dir.join("config.json")).unwrap().vision.unwrap();
    let mut tensors = candle_core::safetensors::load(dir.join("model.safetensors"), &Device::Cpu).unwrap();
    let tmp = artic3d_testkit::scratch_dir("clip", "bad");
    // Wrong shape.
    let mut bad = tensors.clone();
    bad.insert("visual_projection.weight".into(), Tensor::zeros((3, 5), DType::F32, &Device::Cpu).unwrap());
    candle_core::safetensors::save(&bad, tmp.join("bad.safetensors")).unwrap();
    let w = Weights::load(&tmp.join("bad.safetensors"), DType::F32, &Device::Cpu).unwrap();
    let err = ClipVisionModel::new(&w, &config).unwrap_err().to_string();
    assert!(err.contains("bad.safetensors") && err.contains("shape"), "{err}");
    // Missing class embedding: refused rather than drawn at random.
    tensors.remove("vision_model.embeddings.class_embedding");
    candle_core::safetensors::save(&tensors, tmp.join("missing.safetensors")).unwrap();
    let w = Weights::load(&tmp.join("missing.safetensors"), DType::F32, &Device::Cpu).unwrap();
    let err = ClipVisionModel::new(&w, &config).unwrap_err().to_string();
    assert!(err.contains("class_embedding"), "{err}");
    // Absent file, garbage file.
    assert!(Weights::load(&tmp.join("nope.safetensors"), DType::F32, &Device::Cpu).is_err());
    std::fs::write(tmp.join("junk.safetensors"), b"not safetensors").unwrap();
    let err = Weights::load(&tmp.join("junk.safetensors"), DType::F32, &Device::Cpu).err().unwrap().to_string();
    assert!(err.contains("junk.safetensors"), "{err}");
    // Unsupported settings are refused at config time.
    let gelu = std::fs::read_to_string(dir.join("config.json")).unwrap().replace("quick_gelu", "gelu");
    assert!(ClipConfig::from_json(&gelu).unwrap_err().contains("gelu"));
    std::fs::remove_dir_all(&tmp).ok();
}

#[test]
fn inputs_of_the_wrong_shape_are_refused() {
    let dir = artic3d_testkit::parity_case("clip_vision");
    let config = ClipConfig::from_file(&dir.join("config.json")).unwrap().vision.unwrap();
    let w = Weights::load(&dir.join("model.safetensors"), DType::F32, &Device::Cpu).unwrap();
    let model = ClipVisionModel::new(&w, &config).unwrap();
    let px = Tensor::zeros((1, 3, 40, 40), DType::F32, &Device::Cpu).unwrap();
    assert!(model.forward(&px).unwrap_err().to_string().contains("expects"));
    let dir = artic3d_testkit::parity_case("clip_text_proj");
    let config = ClipConfig::from_file(&dir.join("config.json")).unwrap().text.unwrap();
    let w = Weights::load(&dir.join("model.safetensors"), DType::F32, &Device::Cpu).unwrap();
    let model = ClipTextModel::new(&w, &config).unwrap();
    let ids = Tensor::new(&[[1i64, 5000]], &Device::Cpu).unwrap();
    assert!(model.forward(&ids).unwrap_err().to_string().contains("vocabulary"));
}

/// Builds a DINO model from the manifest (with its config, then with sizes inferred from the
/// shapes), and from the manifest renamed to torch.hub names; every tensor must be read.
fn dino_manifest_is_consumed_exactly(arch: &str, variant: DinoVariant, patch: usize, grid: usize) {
    let dir = artic3d_testkit::manifest_dir(arch);
    let shapes = manifest_shapes(&dir);
    let config = DinoConfig::from_file(&dir.join("config.json")).unwrap();
    assert_eq!((config.variant, config.patch_size, config.position_grid()), (variant, patch, grid));
    assert_eq!((config.hidden_size, config.num_attention_heads, config.num_hidden_layers), (384, 6, 12));
    let (weights, used) = recording(&shapes, arch);
    let model = DinoModel::new(&weights, Some(&config)).unwrap();
    assert_eq!(model.naming(), DinoNaming::HuggingFace);
    let used = used.lock().unwrap().clone();
    let unused: Vec<_> = shapes.keys().filter(|k| !used.contains(*k)).collect();
    assert!(unused.is_empty(), "{arch}: manifest tensors the model never reads: {unused:?}");
    // Without the config: the same sizes from the shapes alone.
    let (weights, _) = recording(&shapes, arch);
    assert_eq!(DinoModel::new(&weights, None).unwrap().config(), &config, "{arch}: inferred config");
    // torch.hub names: sizes inferred, LayerNorm epsilon 1e-6, every renamed tensor read.
    let hub_shapes = common::to_hub_shapes(&shapes);
    let (weights, used) = recording(&hub_shapes, arch);
    let hub = DinoModel::new(&weights, None).unwrap();
    assert_eq!(hub.naming(), DinoNaming::TorchHub);
    let want = DinoConfig { layer_norm_eps: 1e-6, ..config };
    assert_eq!(hub.config(), &want, "{arch}: config inferred from torch.hub shapes");
    let used = used.lock().unwrap().clone();
    let unused: Vec<_> = hub_shapes.keys().filter(|k| !used.contains(*k)).collect();
    assert!(unused.is_empty(), "{arch} (torch.hub names): tensors the model never reads: {unused:?}");
}

#[test]
fn dino_vits8_manifest_is_consumed_exactly() {
    dino_manifest_is_consumed_exactly("dino_vits8", DinoVariant::Vit, 8, 28);
    // torch.hub's dino_vits8 is this configuration.
    let dir = artic3d_testkit::manifest_dir("dino_vits8");
    let (weights, _) = recording(&common::to_hub_shapes(&manifest_shapes(&dir)), "dino_vits8");
    assert_eq!(DinoModel::new(&weights, None).unwrap().config(), &DinoConfig::dino_vits8());
}

#[test]
fn dinov2_small_manifest_is_consumed_exactly() {
    dino_manifest_is_consumed_exactly("dinov2_small", DinoVariant::Dinov2, 14, 37);
}

/// Builds one of the SD 2.1-base networks over the manifest and requires that every listed
/// tensor (bar `*.position_ids` buffers) was read with its listed shape.
fn sd_manifest_is_consumed_exactly(arch: &str, build: impl FnOnce(&Weights, &std::path::Path)) {
    let dir = artic3d_testkit::manifest_dir(arch);
    let shapes = manifest_shapes(&dir);
    let (weights, used) = recording(&shapes, arch);
    build(&weights, &dir.join("config.json"));
    let used = used.lock().unwrap().clone();
    let unused: Vec<_> = shapes.keys().filter(|k| !used.contains(*k) && !k.ends_with("position_ids")).collect();
    assert!(unused.is_empty(), "{arch}: manifest tensors the model never reads: {unused:?}");
}

#[test]
fn sd21base_unet_manifest_is_consumed_exactly() {
    sd_manifest_is_consumed_exactly("sd21base_unet", |w, config| {
        let config = SdUnetConfig::from_file(config).unwrap();
        assert_eq!(config.heads(), vec![5, 10, 20, 20], "heads per block (head width 64)");
        assert_eq!((config.unet.cross_attention_dim, config.unet.layers_per_block), (1024, 2));
        let unet = SdUnet::new(w, &config).unwrap();
        assert_eq!(unet.dtype(), DType::F32);
    });
}

#[test]
fn sd21base_vae_manifest_is_consumed_exactly() {
    sd_manifest_is_consumed_exactly("sd21base_vae", |w, config| {
        let config = SdVaeConfig::from_file(config).unwrap();
        let vae = SdVae::new(w, &config).unwrap();
        assert_eq!((vae.config().downscale(), vae.scaling_factor()), (8, 0.18215));
    });
    // The same shapes under the pre-0.14 attention names.
    let dir = artic3d_testkit::manifest_dir("sd21base_vae");
    let old: BTreeMap<String, Vec<usize>> = manifest_shapes(&dir)
        .into_iter()
        .map(|(k, v)| {
            let k = k
                .replace(".to_q.", ".query.")
                .replace(".to_k.", ".key.")
                .replace(".to_v.", ".value.")
                .replace(".to_out.0.", ".proj_attn.");
            (k, v)
        })
        .collect();
    let (weights, used) = recording(&old, "sd21base_vae (old names)");
    SdVae::new(&weights, &SdVaeConfig::from_file(&dir.join("config.json")).unwrap()).unwrap();
    assert_eq!(used.lock().unwrap().len(), old.len(), "every renamed VAE tensor is read");
}

#[test]
fn sd21base_text_encoder_manifest_is_consumed_exactly() {
    sd_manifest_is_consumed_exactly("sd21base_text_encoder", |w, config| {
        let config = sd_text_config(config).unwrap();
        assert_eq!((config.hidden_size, config.num_hidden_layers, config.hidden_act.as_str()), (1024, 23, "gelu"));
        SdTextEncoder::new(w, &config).unwrap();
    });
    // Without the `text_model.` prefix (transformers >= 5 from scratch), plus a stray buffer.
    let dir = artic3d_testkit::manifest_dir("sd21base_text_encoder");
    let mut bare: BTreeMap<String, Vec<usize>> = manifest_shapes(&dir)
        .into_iter()
        .map(|(k, v)| (k.strip_prefix("text_model.").unwrap_or(&k).to_string(), v))
        .collect();
    let n = bare.len();
    bare.insert("embeddings.position_ids".into(), vec![1, 77]);
    let (weights, used) = recording(&bare, "sd21base_text_encoder (bare names)");
    SdTextEncoder::new(&weights, &sd_text_config(&dir.join("config.json")).unwrap()).unwrap();
    assert_eq!(used.lock().unwrap().len(), n, "every bare-named tensor is read, position_ids ignored");
}
