//! Pretrained networks on Candle (Stable Diffusion 2.1-base, DINO ViT, CLIP) and the DASS / T-DASS priors — not yet implemented (see the project issues).
#![deny(missing_docs)]
