//! The CLIP BPE tokenizer built from the legacy files of a diffusers `tokenizer/` folder
//! (`vocab.json`, `merges.txt`, `tokenizer_config.json`, `special_tokens_map.json`), which
//! usually has no `tokenizer.json`.
//!
//! The pipeline reproduces, component by component, the `tokenizer.json` transformers exports
//! for `CLIPTokenizer`:
//! - added special tokens matched in the text first: `<|startoftext|>`, `<|endoftext|>`
//!   (normalised) and the configured pad token (SD 2.x: `!`, matched in the raw text, so every
//!   `!` becomes id 0);
//! - normaliser: NFC, runs of whitespace → one space, lower case;
//! - pre-tokeniser: the CLIP split regex (pieces kept, whitespace removed), then the GPT-2
//!   byte-level alphabet;
//! - model: BPE with merges ranked by line order and `</w>` appended to each word's last symbol,
//!   `<|endoftext|>` as the unknown token;
//! - post-processor: `<|startoftext|>` … `<|endoftext|>` (RoBERTa-style, no pair handling used).

use std::path::Path;

use serde_json::Value;
use tokenizers::models::bpe::BPE;
use tokenizers::normalizers::replace::ReplacePattern;
use tokenizers::normalizers::{Lowercase, NFC, Replace, Sequence as NormalizerSequence};
use tokenizers::pre_tokenizers::byte_level::ByteLevel;
use tokenizers::pre_tokenizers::sequence::Sequence as PreTokenizerSequence;
use tokenizers::pre_tokenizers::split::{Split, SplitPattern};
use tokenizers::processors::roberta::RobertaProcessing;
use tokenizers::{AddedToken, SplitDelimiterBehavior, Tokenizer};

use crate::error::{DiffusionError, Result};

/// CLIP's pre-tokenisation regex (transformers' `CLIPTokenizer`, OpenAI's `SimpleTokenizer`).
pub const CLIP_SPLIT_REGEX: &str =
    r"<\|startoftext\|>|<\|endoftext\|>|'s|'t|'re|'ve|'m|'ll|'d|[\p{L}]+|[\p{N}]|[^\s\p{L}\p{N}]+";

/// A special token of `tokenizer_config.json` / `special_tokens_map.json`: its text and
/// whether it is matched after normalisation.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct SpecialToken {
    pub content: String,
    pub normalized: bool,
}

/// The `role` token (`bos_token`, `eos_token`, `pad_token`, `unk_token`) of a folder:
/// `tokenizer_config.json` first, then `special_tokens_map.json`. A plain string is an added
/// token with `normalized: false` (as transformers creates it); an `AddedToken` object says.
pub(crate) fn special_token(dir: &Path, role: &str) -> Option<SpecialToken> {
    ["tokenizer_config.json", "special_tokens_map.json"].iter().find_map(|f| {
        let text = std::fs::read_to_string(dir.join(f)).ok()?;
        let v: Value = serde_json::from_str(&text).ok()?;
        match v.get(role)? {
            Value::String(s) => Some(SpecialToken { content: s.clone(), normalized: false }),
            Value::Object(o) => Some(SpecialToken {
                content: o.get("content")?.as_str()?.to_string(),
                normalized: o.get("normalized").and_then(Value::as_bool).unwrap_or(false),
            }),
            _ => None,
        }
    })
}

fn tok_err(path: &Path, e: impl std::fmt::Display) -> DiffusionError {
    DiffusionError::Tokenizer(format!("{}: {e}", path.display()))
}

/// Builds the tokenizer (no truncation, no padding) from `dir`'s `vocab.json` + `merges.txt`.
pub(crate) fn clip_bpe_from_folder(dir: &Path) -> Result<Tokenizer> {
    let vocab = dir.join("vocab.json");
    let merges = dir.join("merges.txt");
    for p in [&vocab, &merges] {
        if !p.is_file() {
            return Err(DiffusionError::Io {
                path: p.clone(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "tokenizer file not found"),
            });
        }
    }
    let bos =
        special_token(dir, "bos_token").unwrap_or(SpecialToken { content: "<|startoftext|>".into(), normalized: true });
    let eos =
        special_token(dir, "eos_token").unwrap_or(SpecialToken { content: "<|endoftext|>".into(), normalized: true });
    let unk = special_token(dir, "unk_token").unwrap_or_else(|| eos.clone());
    let (Some(vocab_s), Some(merges_s)) = (vocab.to_str(), merges.to_str()) else {
        return Err(tok_err(dir, "tokenizer paths must be valid UTF-8"));
    };
    let bpe = BPE::from_file(vocab_s, merges_s)
        .unk_token(unk.content.clone())
        .end_of_word_suffix("</w>".into())
        .build()
        .map_err(|e| tok_err(&vocab, e))?;
    let mut tokenizer = Tokenizer::new(bpe);
    let whitespace = Replace::new(ReplacePattern::Regex(r"\s+".into()), " ").map_err(|e| tok_err(dir, e))?;
    tokenizer
        .with_normalizer(Some(NormalizerSequence::new(vec![NFC.into(), whitespace.into(), Lowercase.into()])))
        .map_err(|e| tok_err(dir, e))?;
    let split = Split::new(SplitPattern::Regex(CLIP_SPLIT_REGEX.into()), SplitDelimiterBehavior::Removed, true)
        .map_err(|e| tok_err(dir, e))?;
    tokenizer.with_pre_tokenizer(Some(PreTokenizerSequence::new(vec![
        split.into(),
        ByteLevel::new(false, true, true).into(),
    ])));
    tokenizer.with_decoder(Some(ByteLevel::new(true, true, true)));
    let id = |t: &SpecialToken| {
        tokenizer
            .token_to_id(&t.content)
            .ok_or_else(|| tok_err(&vocab, format!("`{}` is not in the vocabulary", t.content)))
    };
    let (bos_id, eos_id) = (id(&bos)?, id(&eos)?);
    tokenizer.with_post_processor(Some(
        RobertaProcessing::new((eos.content.clone(), eos_id), (bos.content.clone(), bos_id))
            .trim_offsets(false)
            .add_prefix_space(false),
    ));
    let mut specials = Vec::new();
    if let Some(pad) = special_token(dir, "pad_token") {
        specials.push(pad);
    }
    specials.extend([bos, eos, unk]);
    let mut seen = std::collections::HashSet::new();
    specials.retain(|t| seen.insert(t.content.clone()));
    let added: Vec<AddedToken> =
        specials.iter().map(|t| AddedToken::from(t.content.clone(), true).normalized(t.normalized)).collect();
    tokenizer.add_special_tokens(added).map_err(|e| tok_err(dir, e))?;
    Ok(tokenizer)
}
