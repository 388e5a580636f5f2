//! Parity with the reference libraries on the random-weight fixtures of
//! the repository's `fixtures/parity/` (plus `ARTIC3D_PARITY_DIR` when set), following the fixtures
//! README: discover every `case.json`, dispatch on `kind`, build the model from the case's
//! `config.json`, compare every output with `|y - y_ref| <= atol + rtol·|y_ref|`.
//!
//! An unknown kind fails. `ARTIC3D_PARITY_KINDS=clip_vision,...` selects kinds.
//!
//! The DINO kinds (`vit_dino`, `dinov2`) are checked three ways: with the default attention chunk,
//! with a chunk of 7 queries (so the chunked path runs over several chunks), and with the weights
//! renamed in memory to the torch.hub layout (the name map and the fused qkv).
//!
//! The Stable Diffusion kinds are checked in the names of the case's file and in the other
//! spelling a real download may use: `clip_text` without the `text_model.` prefix (and with a
//! stray `position_ids` buffer), the VAE with the pre-0.14 diffusers attention names
//! (`query/key/value/proj_attn`). The tokenizer is checked built from `tokenizer.json` and from
//! `vocab.json` + `merges.txt`.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use artic3d_diffusion::{
    ClipConfig, ClipPadding, ClipTextModel, ClipTokenizer, ClipVisionModel, DinoConfig, DinoModel, DinoNaming,
    PosInterpolation, SdTextEncoder, SdUnet, SdUnetConfig, SdVae, SdVaeConfig, Weights, sd_text_config,
};
use artic3d_testkit::{parity_kinds, parity_roots};
use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use serde_json::Value;

mod common;

/// Kinds this crate implements.
const IMPLEMENTED: &[&str] = &[
    "clip_vision",
    "clip_text_proj",
    "tokenizer",
    "vit_dino",
    "dinov2",
    "unet",
    "vae_encode",
    "vae_decode",
    "clip_text",
];

fn cases() -> Vec<(PathBuf, Value)> {
    let mut out = Vec::new();
    for root in parity_roots() {
        let rd = std::fs::read_dir(&root).unwrap_or_else(|e| panic!("parity fixtures {}: {e}", root.display()));
        let mut dirs: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
        dirs.sort();
        for d in dirs {
            let case = d.join("case.json");
            if case.is_file() {
                let v: Value = serde_json::from_str(&std::fs::read_to_string(&case).unwrap()).unwrap();
                out.push((d, v));
            }
        }
    }
    assert!(!out.is_empty(), "no parity cases found under {:?}", parity_roots());
    out
}

fn io(dir: &Path, case: &Value) -> HashMap<String, Tensor> {
    let name = case["io"].as_str().unwrap();
    candle_core::safetensors::load(dir.join(name), &Device::Cpu).unwrap()
}

fn tensor<'a>(io: &'a HashMap<String, Tensor>, case: &Value, group: &str, role: &str) -> &'a Tensor {
    let name = case[group][role].as_str().unwrap_or_else(|| panic!("case has no {group}.{role}"));
    io.get(name).unwrap_or_else(|| panic!("io has no tensor {name}"))
}

/// Worst ratio of error to allowance over the elements (≤ 1 passes).
fn compare(role: &str, got: &Tensor, want: &Tensor, case: &Value) -> f64 {
    assert_eq!(got.dims(), want.dims(), "{role}: shape");
    let rtol = case["rtol"].as_f64().unwrap();
    let atol = case["atol_per_output"][role].as_f64().or_else(|| case["atol"].as_f64()).unwrap();
    let g = got.to_dtype(DType::F64).unwrap().flatten_all().unwrap().to_vec1::<f64>().unwrap();
    let w = want.to_dtype(DType::F64).unwrap().flatten_all().unwrap().to_vec1::<f64>().unwrap();
    g.iter().zip(&w).map(|(g, w)| (g - w).abs() / (atol + rtol * w.abs())).fold(0.0, f64::max)
}

fn weights(dir: &Path, case: &Value) -> Weights {
    Weights::load(&dir.join(case["weights"].as_str().unwrap()), DType::F32, &Device::Cpu).unwrap()
}

/// Compares every computed output with the case's reference of the same role.
fn check_outputs(io: &HashMap<String, Tensor>, case: &Value, outputs: &[(&str, &Tensor)]) -> Vec<(String, f64)> {
    outputs
        .iter()
        .map(|&(role, got)| (role.to_string(), compare(role, got, tensor(io, case, "outputs", role), case)))
        .collect()
}

fn config(dir: &Path, case: &Value) -> ClipConfig {
    ClipConfig::from_file(&dir.join(case["config"].as_str().unwrap())).unwrap()
}

fn run_clip_vision(dir: &Path, case: &Value) -> Vec<(String, f64)> {
    let model = ClipVisionModel::new(&weights(dir, case), &config(dir, case).vision.unwrap()).unwrap();
    let io = io(dir, case);
    let out = model.forward(tensor(&io, case, "inputs", "pixel_values")).unwrap();
    check_outputs(&io, case, &[("image_embeds", &out.image_embeds), ("last_hidden_state", &out.last_hidden_state)])
}

fn run_clip_text_proj(dir: &Path, case: &Value) -> Vec<(String, f64)> {
    let model = ClipTextModel::new(&weights(dir, case), &config(dir, case).text.unwrap()).unwrap();
    let io = io(dir, case);
    let out = model.forward(tensor(&io, case, "inputs", "input_ids")).unwrap();
    check_outputs(&io, case, &[("text_embeds", &out.text_embeds), ("last_hidden_state", &out.last_hidden_state)])
}

/// Every output the case lists: `last_hidden_state`, `keys`, `cls_attention`, each optionally
/// with the suffix `_hubinterp` (torch.hub's position interpolation instead of transformers').
fn run_dino(dir: &Path, case: &Value) -> Vec<(String, f64)> {
    let config = DinoConfig::from_file(&dir.join(case["config"].as_str().unwrap())).unwrap();
    let weights_path = dir.join(case["weights"].as_str().unwrap());
    let hf = Weights::load(&weights_path, DType::F32, &Device::Cpu).unwrap();
    let model = DinoModel::new(&hf, Some(&config)).unwrap();
    assert_eq!(model.naming(), DinoNaming::HuggingFace);
    let mut chunked = model.clone();
    chunked.set_attention_chunk(7);
    let tensors = candle_core::safetensors::load(&weights_path, &Device::Cpu).unwrap();
    let vb = VarBuilder::from_tensors(common::to_hub_tensors(&tensors), DType::F32, &Device::Cpu);
    let hub = DinoModel::new(&Weights::from_var_builder(vb, "renamed in memory"), Some(&config)).unwrap();
    assert_eq!(hub.naming(), DinoNaming::TorchHub);
    let io = io(dir, case);
    let px = tensor(&io, case, "inputs", "pixel_values");
    let mut results = Vec::new();
    let roles: Vec<&String> = case["outputs"].as_object().unwrap().keys().collect();
    assert!(!roles.is_empty(), "{}: no outputs", dir.display());
    for (label, m) in [("", &model), (" (chunk 7)", &chunked), (" (torch.hub names)", &hub)] {
        let mut cache: HashMap<bool, artic3d_diffusion::DinoOutput> = HashMap::new();
        for role in &roles {
            let (base, hubinterp) = match role.strip_suffix("_hubinterp") {
                Some(b) => (b, true),
                None => (role.as_str(), false),
            };
            let out = cache.entry(hubinterp).or_insert_with(|| {
                let rule = if hubinterp { PosInterpolation::HubScaleFactor } else { PosInterpolation::SizeBased };
                m.forward(px, rule).unwrap()
            });
            let got = match base {
                "last_hidden_state" => &out.last_hidden_state,
                "keys" => &out.keys,
                "cls_attention" => &out.cls_attention,
                other => panic!("{}: unknown DINO output role `{other}`", dir.display()),
            };
            let ratio = compare(role, got, tensor(&io, case, "outputs", role), case);
            results.push((format!("{role}{label}"), ratio));
        }
    }
    results
}

fn run_unet(dir: &Path, case: &Value) -> Vec<(String, f64)> {
    let config = SdUnetConfig::from_file(&dir.join(case["config"].as_str().unwrap())).unwrap();
    let model = SdUnet::new(&weights(dir, case), &config).unwrap();
    let io = io(dir, case);
    let t = tensor(&io, case, "inputs", "timestep");
    assert!(t.dims().is_empty(), "the UNet timestep is a 0-d tensor");
    let t = f64::from(t.to_dtype(DType::F32).unwrap().to_scalar::<f32>().unwrap());
    let x = tensor(&io, case, "inputs", "latents");
    let ctx = tensor(&io, case, "inputs", "encoder_hidden_states");
    let sample = model.forward(x, t, ctx).unwrap();
    let results = check_outputs(&io, case, &[("sample", &sample)]);
    // `attention_head_dim` is the head count (diffusers' SD 2.x naming): reading it as the head
    // width instead must fail the case, or the case would not pin the meaning down.
    let mut other = config.clone();
    for b in &mut other.unet.blocks {
        b.attention_head_dim = b.out_channels / b.attention_head_dim;
    }
    if other.heads() != config.heads() {
        let wrong = SdUnet::new(&weights(dir, case), &other).unwrap().forward(x, t, ctx).unwrap();
        let ratio = compare("sample", &wrong, tensor(&io, case, "outputs", "sample"), case);
        eprintln!("{} sample with attention_head_dim read as head width: {ratio:.3e} (must fail)", dir.display());
        assert!(ratio > 10.0, "reading attention_head_dim as the head width passed too ({ratio})");
    }
    results
}

fn vae_config(dir: &Path, case: &Value) -> SdVaeConfig {
    SdVaeConfig::from_file(&dir.join(case["config"].as_str().unwrap())).unwrap()
}

/// The case's VAE, and the same weights with the pre-0.14 diffusers attention names.
fn vae_models(dir: &Path, case: &Value) -> Vec<(&'static str, SdVae)> {
    let config = vae_config(dir, case);
    let path = dir.join(case["weights"].as_str().unwrap());
    let tensors = candle_core::safetensors::load(&path, &Device::Cpu).unwrap();
    let renamed: HashMap<String, Tensor> = tensors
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
    assert!(renamed.keys().any(|k| k.contains(".proj_attn.")), "{}: no VAE attention to rename", dir.display());
    let old =
        Weights::from_var_builder(VarBuilder::from_tensors(renamed, DType::F32, &Device::Cpu), "renamed in memory");
    vec![
        ("", SdVae::new(&weights(dir, case), &config).unwrap()),
        (" (query/key/value names)", SdVae::new(&old, &config).unwrap()),
    ]
}

fn run_vae_encode(dir: &Path, case: &Value) -> Vec<(String, f64)> {
    let io = io(dir, case);
    let x = tensor(&io, case, "inputs", "image");
    let mut out = Vec::new();
    for (label, vae) in vae_models(dir, case) {
        let (mean, std) = vae.encode_moments(x).unwrap();
        for (role, ratio) in check_outputs(&io, case, &[("latent_dist_mean", &mean), ("latent_dist_std", &std)]) {
            out.push((format!("{role}{label}"), ratio));
        }
    }
    out
}

fn run_vae_decode(dir: &Path, case: &Value) -> Vec<(String, f64)> {
    let io = io(dir, case);
    let z = tensor(&io, case, "inputs", "latent");
    let mut out = Vec::new();
    for (label, vae) in vae_models(dir, case) {
        let sample = vae.decode(z).unwrap();
        for (role, ratio) in check_outputs(&io, case, &[("sample", &sample)]) {
            out.push((format!("{role}{label}"), ratio));
        }
    }
    out
}

fn run_clip_text(dir: &Path, case: &Value) -> Vec<(String, f64)> {
    let config = sd_text_config(&dir.join(case["config"].as_str().unwrap())).unwrap();
    let path = dir.join(case["weights"].as_str().unwrap());
    let tensors = candle_core::safetensors::load(&path, &Device::Cpu).unwrap();
    let mut bare: HashMap<String, Tensor> =
        tensors.into_iter().map(|(k, v)| (k.strip_prefix("text_model.").unwrap_or(&k).to_string(), v)).collect();
    bare.insert(
        "embeddings.position_ids".into(),
        Tensor::arange(0i64, 77, &Device::Cpu).unwrap().unsqueeze(0).unwrap(),
    );
    let bare = Weights::from_var_builder(VarBuilder::from_tensors(bare, DType::F32, &Device::Cpu), "renamed in memory");
    let io = io(dir, case);
    let ids = tensor(&io, case, "inputs", "input_ids");
    let mut out = Vec::new();
    for (label, w) in [("", weights(dir, case)), (" (no text_model. prefix)", bare)] {
        let model = SdTextEncoder::new(&w, &config).unwrap();
        let o = model.forward(ids).unwrap();
        for (role, ratio) in
            check_outputs(&io, case, &[("last_hidden_state", &o.last_hidden_state), ("pooler_output", &o.pooled)])
        {
            out.push((format!("{role}{label}"), ratio));
        }
    }
    out
}

/// The tokenizer case, with the tokenizer built by `make` (from `tokenizer.json` or from the
/// legacy files); role names get `label` appended.
fn run_tokenizer(dir: &Path, case: &Value) -> Vec<(String, f64)> {
    let from_json = |p: ClipPadding| ClipTokenizer::from_file(&dir.join("tokenizer.json"), p).unwrap();
    let from_legacy = |p: ClipPadding| ClipTokenizer::from_vocab_merges(dir).unwrap().with_padding(p);
    assert_eq!(ClipTokenizer::from_vocab_merges(dir).unwrap().padding(), ClipPadding::Zero, "SD 2.1 pads with `!`");
    let mut out = run_tokenizer_with(dir, case, " (tokenizer.json)", &from_json);
    out.extend(run_tokenizer_with(dir, case, " (vocab.json + merges.txt)", &from_legacy));
    out
}

fn run_tokenizer_with(
    dir: &Path,
    case: &Value,
    label: &str,
    make: &dyn Fn(ClipPadding) -> ClipTokenizer,
) -> Vec<(String, f64)> {
    let io = io(dir, case);
    let prompts: Vec<&str> = case["prompts"].as_array().unwrap().iter().map(|p| p.as_str().unwrap()).collect();
    let mut out = Vec::new();
    for (role, padding) in [("input_ids", ClipPadding::Zero), ("input_ids_pad_eos", ClipPadding::EndOfText)] {
        let tok = make(padding);
        let want = tensor(&io, case, "outputs", role).to_dtype(DType::I64).unwrap().to_vec2::<i64>().unwrap();
        let mut mismatches = 0;
        for (p, w) in prompts.iter().zip(&want) {
            let got: Vec<i64> = tok.encode(p).unwrap().into_iter().map(i64::from).collect();
            if &got != w {
                eprintln!("{role}: {p:?}\n  got  {got:?}\n  want {w:?}");
                mismatches += 1;
            }
        }
        out.push((format!("{role}{label}"), f64::from(mismatches) * 1e9));
    }
    let want_len = tensor(&io, case, "outputs", "lengths").to_dtype(DType::I64).unwrap().to_vec1::<i64>().unwrap();
    let tok = make(ClipPadding::Zero);
    let bad = prompts
        .iter()
        .zip(&want_len)
        .filter(|(p, l)| {
            let (ids, truncated) = tok.encode_with_info(p).unwrap();
            // Truncated exactly when the text had more than 75 tokens: then EOS is the 77th id.
            let len = ids.iter().position(|&t| t == artic3d_diffusion::END_OF_TEXT).map(|i| i as i64 + 1);
            len != Some(**l) || (truncated && **l != 77)
        })
        .count();
    let n_truncated = prompts.iter().filter(|p| tok.encode_with_info(p).unwrap().1).count();
    assert!(n_truncated >= 1, "the case's long prompts must be reported as truncated{label}");
    out.push((format!("lengths{label}"), bad as f64 * 1e9));
    // The divergent prompts' `input_ids` are the transformers ids, which we follow.
    let mut bad = 0;
    for d in case["divergent_prompts"].as_array().into_iter().flatten() {
        let want: Vec<u32> = d["input_ids"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap() as u32).collect();
        let got = tok.encode(d["prompt"].as_str().unwrap()).unwrap();
        if got != want {
            eprintln!("divergent {:?}\n  got  {got:?}\n  want {want:?}", d["prompt"]);
            bad += 1;
        }
    }
    out.push((format!("divergent_prompts{label}"), f64::from(bad) * 1e9));
    out
}

#[test]
fn parity_with_reference_libraries() {
    let only = parity_kinds();
    let mut ran = 0;
    let mut failures = Vec::new();
    for (dir, case) in cases() {
        let kind = case["kind"].as_str().unwrap_or("").to_string();
        if only.as_ref().is_some_and(|k| !k.contains(&kind)) {
            continue;
        }
        let results = match kind.as_str() {
            "clip_vision" => run_clip_vision(&dir, &case),
            "clip_text_proj" => run_clip_text_proj(&dir, &case),
            "tokenizer" => run_tokenizer(&dir, &case),
            "vit_dino" | "dinov2" => run_dino(&dir, &case),
            "unet" => run_unet(&dir, &case),
            "vae_encode" => run_vae_encode(&dir, &case),
            "vae_decode" => run_vae_decode(&dir, &case),
            "clip_text" => run_clip_text(&dir, &case),
            k => panic!("unknown parity kind `{k}` in {}", dir.display()),
        };
        ran += 1;
        for (role, ratio) in results {
            eprintln!("{} {role}: worst error / allowance = {ratio:.3e}", dir.display());
            if ratio > 1.0 {
                failures.push(format!("{} {role}: {ratio:.3}", dir.display()));
            }
        }
    }
    assert!(ran > 0, "no parity case of the implemented kinds {IMPLEMENTED:?} (or of ARTIC3D_PARITY_KINDS) was found");
    assert!(failures.is_empty(), "parity failures: {failures:#?}");
}
