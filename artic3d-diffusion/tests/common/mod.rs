//! Helpers shared by the DINO tests: the Hugging Face → torch.hub renaming of DINO tensors
//! (the inverse of the crate's name map, written independently of it).

#![allow(dead_code)]

use std::collections::HashMap;

use candle_core::Tensor;

/// Where a Hugging Face DINO tensor goes in the torch.hub layout.
pub enum HubName {
    /// A tensor of its own.
    Plain(String),
    /// Part `part` (0 = query, 1 = key, 2 = value) of the fused `blocks.N.attn.qkv.{suffix}`.
    Qkv { fused: String, part: usize },
}

/// The torch.hub name of a Hugging Face DINO (v1 or v2) tensor; panics on a name it does not know.
pub fn hub_name(hf: &str) -> HubName {
    let plain = |s: String| HubName::Plain(s);
    match hf {
        "embeddings.cls_token" => return plain("cls_token".into()),
        "embeddings.position_embeddings" => return plain("pos_embed".into()),
        "embeddings.mask_token" => return plain("mask_token".into()),
        _ => {}
    }
    if let Some(rest) = hf.strip_prefix("embeddings.patch_embeddings.projection.") {
        return plain(format!("patch_embed.proj.{rest}"));
    }
    if let Some(rest) = hf.strip_prefix("layernorm.") {
        return plain(format!("norm.{rest}"));
    }
    let rest = hf.strip_prefix("encoder.layer.").unwrap_or_else(|| panic!("unknown DINO tensor {hf}"));
    let (n, rest) = rest.split_once('.').unwrap();
    let (module, suffix) = rest.rsplit_once('.').unwrap();
    let b = format!("blocks.{n}");
    let parts = ["attention.attention.query", "attention.attention.key", "attention.attention.value"];
    if let Some(part) = parts.iter().position(|p| *p == module) {
        return HubName::Qkv { fused: format!("{b}.attn.qkv.{suffix}"), part };
    }
    let hub = match module {
        "layernorm_before" | "norm1" => "norm1",
        "layernorm_after" | "norm2" => "norm2",
        "attention.output.dense" => "attn.proj",
        "intermediate.dense" | "mlp.fc1" => "mlp.fc1",
        "output.dense" | "mlp.fc2" => "mlp.fc2",
        "layer_scale1" => return plain(format!("{b}.ls1.gamma")),
        "layer_scale2" => return plain(format!("{b}.ls2.gamma")),
        _ => panic!("unknown DINO tensor {hf}"),
    };
    plain(format!("{b}.{hub}.{suffix}"))
}

/// The same tensors under torch.hub names, query / key / value stacked into `attn.qkv`.
pub fn to_hub_tensors(hf: &HashMap<String, Tensor>) -> HashMap<String, Tensor> {
    let mut out = HashMap::new();
    let mut qkv: HashMap<String, [Option<Tensor>; 3]> = HashMap::new();
    for (name, t) in hf {
        match hub_name(name) {
            HubName::Plain(n) => {
                out.insert(n, t.clone());
            }
            HubName::Qkv { fused, part } => qkv.entry(fused).or_default()[part] = Some(t.clone()),
        }
    }
    for (name, parts) in qkv {
        let parts: Vec<Tensor> = parts.into_iter().map(|p| p.expect("q, k and v")).collect();
        out.insert(name, Tensor::cat(&parts, 0).unwrap());
    }
    out
}

/// The same shapes under torch.hub names (the fused qkv has three times the rows).
pub fn to_hub_shapes(
    hf: &std::collections::BTreeMap<String, Vec<usize>>,
) -> std::collections::BTreeMap<String, Vec<usize>> {
    let mut out = std::collections::BTreeMap::new();
    for (name, shape) in hf {
        match hub_name(name) {
            HubName::Plain(n) => {
                out.insert(n, shape.clone());
            }
            HubName::Qkv { fused, .. } => {
                let mut s = shape.clone();
                s[0] *= 3;
                out.insert(fused, s);
            }
        }
    }
    out
}
