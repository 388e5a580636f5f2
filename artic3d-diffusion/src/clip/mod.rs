//! CLIP (Radford et al. 2021) on Candle: the vision and text towers of transformers'
//! `CLIPModel` in the Hugging Face layout (openai/clip-vit-base-patch32 for evaluation), the
//! BPE tokenizer and the image preprocessing, built on `candle-transformers`' CLIP blocks.

pub(crate) mod bpe;
pub mod config;
pub mod model;
pub mod preprocess;
pub mod text;
pub mod tokenizer;
pub mod vision;
