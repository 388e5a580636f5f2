//! The full-size openai/clip-vit-base-patch32 layout: building both towers from the
//! manifest in the repository's `fixtures/manifests/` consumes every listed tensor with its listed
//! shape (with a recording backend that allocates nothing), so a real download loads.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, Mutex};

use artic3d_diffusion::{ClipConfig, ClipTextModel, ClipVisionModel, Weights};
use candle_core::{DType, Device, Shape, Tensor};
use candle_nn::var_builder::SimpleBackend;
use candle_nn::{Init, VarBuilder};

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

#[test]
fn clip_vit_base_patch32_manifest_is_consumed_exactly() {
    let dir = artic3d_testkit::manifest_dir("clip_vit_base_patch32");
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
