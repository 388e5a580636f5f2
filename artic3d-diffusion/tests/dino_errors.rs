//! DINO loading and extraction on bad input: weights of another model, missing or wrong-shape
//! tensors (in both namings), configs of other models, and images or pixel batches that do not
//! fit — each a typed error naming what is wrong and, for weights, the tensor and the file. Also
//! the extractor's shapes, saliency rule and quadrant assembly on the tiny fixture model.

use std::collections::HashMap;
use std::path::Path;

use artic3d_diffusion::{DiffusionError, DinoConfig, DinoExtractor, DinoModel, ExtractMode, PosInterpolation, Weights};
use artic3d_testkit::{parity_case, scratch_dir};
use candle_core::{DType, Device, Tensor};

mod common;

fn load_tensors(dir: &Path) -> HashMap<String, Tensor> {
    candle_core::safetensors::load(dir.join("model.safetensors"), &Device::Cpu).unwrap()
}

fn save(tensors: &HashMap<String, Tensor>, path: &Path) -> Weights {
    candle_core::safetensors::save(tensors, path).unwrap();
    Weights::load(path, DType::F32, &Device::Cpu).unwrap()
}

#[test]
fn weights_of_another_model_are_refused() {
    let clip = parity_case("clip_vision");
    let w = Weights::load(&clip.join("model.safetensors"), DType::F32, &Device::Cpu).unwrap();
    let err = DinoModel::new(&w, None).unwrap_err();
    assert!(matches!(err, DiffusionError::Weights { .. }), "{err:?}");
    let msg = err.to_string();
    assert!(msg.contains("not a DINO") && msg.contains("clip_vision") && msg.contains("model.safetensors"), "{msg}");
    // A CLIP folder: its config is refused first, naming the file and the model type.
    let msg = DinoExtractor::load(&clip, &Device::Cpu).unwrap_err().to_string();
    assert!(msg.contains("config.json") && msg.contains("clip_vision_model"), "{msg}");
    // The DINO v1 config with the DINOv2 weights: the first missing v1 tensor is named.
    let cfg = DinoConfig::from_file(&parity_case("vit_dino").join("config.json")).unwrap();
    let v2 = Weights::load(&parity_case("dinov2").join("model.safetensors"), DType::F32, &Device::Cpu).unwrap();
    let msg = DinoModel::new(&v2, Some(&cfg)).unwrap_err().to_string();
    assert!(msg.contains("dinov2") && msg.contains("model.safetensors"), "{msg}");
}

#[test]
fn missing_and_wrong_shape_tensors_name_the_tensor_and_the_file() {
    let dir = parity_case("vit_dino");
    let config = DinoConfig::from_file(&dir.join("config.json")).unwrap();
    let tmp = scratch_dir("dino", "bad-weights");
    let tensors = load_tensors(&dir);
    // Missing key projection of the last block.
    let mut missing = tensors.clone();
    let name = "encoder.layer.1.attention.attention.key.weight";
    missing.remove(name).unwrap();
    let w = save(&missing, &tmp.join("missing.safetensors"));
    let msg = DinoModel::new(&w, Some(&config)).unwrap_err().to_string();
    assert!(msg.contains(name) && msg.contains("missing.safetensors"), "{msg}");
    // Wrong-shape position table.
    let mut bad = tensors.clone();
    bad.insert("embeddings.position_embeddings".into(), Tensor::zeros((1, 11, 32), DType::F32, &Device::Cpu).unwrap());
    let w = save(&bad, &tmp.join("shape.safetensors"));
    let msg = DinoModel::new(&w, Some(&config)).unwrap_err().to_string();
    assert!(msg.contains("position_embeddings") && msg.contains("shape.safetensors"), "{msg}");
    // ... also when the sizes are inferred (11 - 1 rows is not a square grid).
    let msg = DinoModel::new(&w, None).unwrap_err().to_string();
    assert!(msg.contains("position_embeddings") && msg.contains("shape.safetensors"), "{msg}");
    // torch.hub names: the fused qkv of the wrong shape, then missing.
    let mut hub = common::to_hub_tensors(&tensors);
    hub.insert("blocks.0.attn.qkv.weight".into(), Tensor::zeros((32, 32), DType::F32, &Device::Cpu).unwrap());
    let w = save(&hub, &tmp.join("hub-shape.safetensors"));
    let msg = DinoModel::new(&w, Some(&config)).unwrap_err().to_string();
    assert!(msg.contains("blocks.0.attn.qkv.weight") && msg.contains("hub-shape.safetensors"), "{msg}");
    hub.remove("blocks.0.attn.qkv.weight");
    let w = save(&hub, &tmp.join("hub-missing.safetensors"));
    let msg = DinoModel::new(&w, Some(&config)).unwrap_err().to_string();
    assert!(msg.contains("blocks.0.attn.qkv.weight") && msg.contains("hub-missing.safetensors"), "{msg}");
    // Sizes cannot be inferred for a width that is not a multiple of 64: the message says so.
    let w = save(&common::to_hub_tensors(&tensors), &tmp.join("hub.safetensors"));
    let msg = DinoModel::new(&w, None).unwrap_err().to_string();
    assert!(msg.contains("multiple of 64") && msg.contains("hub.safetensors"), "{msg}");
    // Absent and garbage files.
    let msg = DinoExtractor::load(&tmp.join("nope.safetensors"), &Device::Cpu).unwrap_err().to_string();
    assert!(msg.contains("nope.safetensors"), "{msg}");
    std::fs::write(tmp.join("junk.safetensors"), b"not safetensors").unwrap();
    let msg = DinoExtractor::load(&tmp.join("junk.safetensors"), &Device::Cpu).unwrap_err().to_string();
    assert!(msg.contains("junk.safetensors"), "{msg}");
    std::fs::remove_dir_all(&tmp).ok();
}

#[test]
fn configs_of_other_models_or_settings_are_refused() {
    let text = std::fs::read_to_string(parity_case("vit_dino").join("config.json")).unwrap();
    let err = DinoConfig::from_json(&text.replace("\"vit\"", "\"clip\"")).unwrap_err();
    assert!(err.contains("clip") && err.contains("model_type"), "{err}");
    let err = DinoConfig::from_json(&text.replace("\"gelu\"", "\"gelu_new\"")).unwrap_err();
    assert!(err.contains("gelu_new"), "{err}");
    let err =
        DinoConfig::from_json(&text.replace("\"num_attention_heads\": 2", "\"num_attention_heads\": 3")).unwrap_err();
    assert!(err.contains("divisible"), "{err}");
    let tmp = scratch_dir("dino", "bad-config");
    std::fs::write(tmp.join("config.json"), "{ not json").unwrap();
    let err = DinoExtractor::load(&tmp, &Device::Cpu).unwrap_err();
    assert!(matches!(err, DiffusionError::Config { .. }) && err.to_string().contains("config.json"), "{err}");
    std::fs::remove_dir_all(&tmp).ok();
}

#[test]
fn inputs_that_do_not_fit_are_refused() {
    let dino = DinoExtractor::load(&parity_case("vit_dino"), &Device::Cpu).unwrap();
    let tiny = image::DynamicImage::new_rgb8(7, 40);
    let err = dino.extract(&tiny, ExtractMode::Standard).unwrap_err();
    assert!(matches!(err, DiffusionError::Input(_)) && err.to_string().contains("smaller than one 8×8"), "{err}");
    let img = image::DynamicImage::new_rgb8(16, 16);
    let err = dino.extract(&img, ExtractMode::Single(5)).unwrap_err();
    assert!(matches!(err, DiffusionError::Input(_)), "{err}");
    for dims in [vec![3, 16, 16], vec![1, 4, 16, 16], vec![1, 3, 4, 16]] {
        let px = Tensor::zeros(dims.as_slice(), DType::F32, &Device::Cpu).unwrap();
        let err = dino.model().forward(&px, PosInterpolation::SizeBased).unwrap_err();
        assert!(matches!(err, DiffusionError::Input(_)), "{dims:?}: {err}");
    }
}

fn test_image(size: u32) -> image::RgbImage {
    image::RgbImage::from_fn(size, size, |x, y| {
        let r = ((x * 7 + y * 3) % 256) as u8;
        let g = ((x * y / 5) % 256) as u8;
        image::Rgb([r, g, ((x ^ y) % 256) as u8])
    })
}

#[test]
fn extractor_shapes_saliency_and_quadrants() {
    let dino = DinoExtractor::load(&parity_case("vit_dino"), &Device::Cpu).unwrap();
    assert_eq!(dino.standard_size(), 512);
    assert_eq!(dino.saliency_heads(), &[0], "two heads: head 0 only");
    assert_eq!(dino.interpolation(), PosInterpolation::HubScaleFactor);
    let img = image::DynamicImage::ImageRgb8(test_image(1024));
    let hr = dino.extract(&img, ExtractMode::HighRes).unwrap();
    assert_eq!((hr.dim, hr.h, hr.w, hr.features.len(), hr.saliency.len()), (32, 128, 128, 32 * 128 * 128, 128 * 128));
    // Each feature is unit length.
    for (y, x) in [(0, 0), (5, 77), (127, 127)] {
        let n: f32 = hr.feature_at(y, x).iter().map(|v| v * v).sum();
        assert!((n - 1.0).abs() < 1e-4, "{n}");
    }
    // Every quadrant is min-max normalised on its own, and equals a standard pass on that quadrant.
    let sub = image::imageops::crop_imm(&test_image(1024), 512, 0, 512, 512).to_image();
    let tr = dino.extract(&image::DynamicImage::ImageRgb8(sub), ExtractMode::Standard).unwrap();
    assert_eq!((tr.h, tr.w), (64, 64));
    for y in 0..64 {
        assert_eq!(hr.saliency[y * 128 + 64..y * 128 + 128], tr.saliency[y * 64..(y + 1) * 64]);
        assert_eq!(hr.feature_at(y, 64 + y % 64), tr.feature_at(y, y % 64));
    }
    for q in 0..4 {
        let (y0, x0) = ((q / 2) * 64, (q % 2) * 64);
        let vals: Vec<f32> =
            (0..64).flat_map(|y| (0..64).map(move |x| (y0 + y) * 128 + x0 + x)).map(|i| hr.saliency[i]).collect();
        let (lo, hi) = vals.iter().fold((1.0f32, 0.0f32), |(l, h), &v| (l.min(v), h.max(v)));
        assert_eq!((lo, hi), (0.0, 1.0), "quadrant {q}");
    }
    // Saliency = head 0's CLS attention over the patches, min-max normalised.
    let px = artic3d_diffusion::dino_pixel_values(&test_image(96), 96, &Device::Cpu).unwrap();
    let out = dino.model().forward(&px, dino.interpolation()).unwrap();
    let cls = out.cls_attention.get(0).unwrap().get(0).unwrap().to_vec1::<f32>().unwrap();
    let (lo, hi) = cls[1..].iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), &v| (l.min(v), h.max(v)));
    let single = dino.extract(&image::DynamicImage::ImageRgb8(test_image(96)), ExtractMode::Single(100)).unwrap();
    assert_eq!((single.h, single.w), (12, 12), "100 rounds down to 96");
    for (s, c) in single.saliency.iter().zip(&cls[1..]) {
        assert!((s - (c - lo) / (hi - lo)).abs() < 1e-5);
    }
    // Features = keys of the last block, CLS dropped, L2-normalised, channel-first.
    let keys = out.keys.get(0).unwrap().transpose(0, 1).unwrap().flatten_from(1).unwrap().to_vec2::<f32>().unwrap();
    let k = &keys[1 + 3 * 12 + 4];
    let norm = k.iter().map(|v| v * v).sum::<f32>().sqrt();
    for (g, w) in single.feature_at(3, 4).iter().zip(k) {
        assert!((g - w / norm).abs() < 1e-5);
    }
    // Greyscale and RGBA inputs go through as RGB.
    let grey = image::DynamicImage::ImageLuma8(image::GrayImage::from_fn(40, 30, |x, y| image::Luma([(x * y) as u8])));
    let rgba = image::DynamicImage::ImageRgba8(image::RgbaImage::from_pixel(20, 20, image::Rgba([10, 20, 30, 0])));
    for img in [grey, rgba] {
        let f = dino.extract(&img, ExtractMode::Single(64)).unwrap();
        assert_eq!((f.dim, f.h, f.w), (32, 8, 8));
        assert!(f.features.iter().chain(&f.saliency).all(|v| v.is_finite()));
    }
}

#[test]
fn dinov2_extractor_uses_its_own_sizes() {
    let dino = DinoExtractor::load(&parity_case("dinov2"), &Device::Cpu).unwrap();
    assert_eq!(dino.standard_size(), 448);
    assert_eq!(dino.interpolation(), PosInterpolation::SizeBased);
    let img = image::DynamicImage::ImageRgb8(test_image(200));
    let f = dino.extract(&img, ExtractMode::Single(100)).unwrap();
    assert_eq!((f.dim, f.h, f.w), (32, 7, 7), "100 rounds down to 98 = 7 patches of 14");
}
