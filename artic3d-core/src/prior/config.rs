//! Settings of the prior (serialisable, every field defaulted to the reference's value).

use artic3d_diffusion::ScoreSteps;
use serde::{Deserialize, Serialize};

/// Which critic the `dass` term of the instance stage runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PriorMode {
    /// DASS: the decoded target after a few latent score steps (the method).
    Dass,
    /// Score distillation through the encoder (the Hi-LASSIE+ baseline).
    Sds,
}

impl PriorMode {
    /// The mode's name (`dass`, `sds`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Dass => "dass",
            Self::Sds => "sds",
        }
    }
}

/// The instance-stage critic (spec §7.5, §8.14, §9.3).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PriorConfig {
    /// Side of the random views, pixels (the denoiser's native 512; a multiple of the
    /// codec's downscale).
    pub resolution: usize,
    /// Classifier-free guidance scale.
    pub guidance: f64,
    /// The latent loop: t = 250, n = 3, step 0.5, clamp ±1.
    pub steps: ScoreSteps,
    /// DASS pixel-gradient weight (the gradient is `weight·(x − x′)`, summed over pixels).
    pub pixel_weight: f64,
    /// SDS latent-gradient weight (used with [`PriorMode::Sds`]).
    pub sds_weight: f64,
    /// Elevation range of the random views, degrees (`[lo, hi)`).
    pub elevation_deg: [f64; 2],
    /// Orthographic focal range of the random views (`[lo, hi)`).
    pub focal: [f64; 2],
    /// Azimuth between the two views, degrees.
    pub view_separation_deg: f64,
    /// Scale the instance's pose towards the rest pose by a random α ∈ [0, 1) each
    /// iteration (pose exploration, §9.3).
    pub pose_exploration: bool,
    /// Evaluate the critic every this many iterations (1 = every iteration, as the
    /// reference; larger values trade the prior's strength for time on a CPU).
    pub every: usize,
}

impl Default for PriorConfig {
    fn default() -> Self {
        Self {
            resolution: 512,
            guidance: 12.0,
            steps: ScoreSteps::default(),
            pixel_weight: 5e-5,
            sds_weight: 1.0,
            elevation_deg: [-15.0, 30.0],
            focal: [1.0, 1.2],
            view_separation_deg: 90.0,
            pose_exploration: true,
            every: 1,
        }
    }
}

/// Input enhancement (spec §2.5).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnhanceConfig {
    /// Side the crop is enhanced at, pixels.
    pub resolution: usize,
    /// Std of the Gaussian noise added to the background before encoding.
    pub background_noise: f64,
    /// Classifier-free guidance scale.
    pub guidance: f64,
    /// The latent loop: t = 100, n = 10.
    pub steps: ScoreSteps,
    /// Crop side as a multiple of the mask's longer box side.
    pub crop_margin: f64,
}

impl Default for EnhanceConfig {
    fn default() -> Self {
        Self {
            resolution: 512,
            background_noise: 0.05,
            guidance: 12.0,
            steps: ScoreSteps::enhancement(),
            crop_margin: 1.25,
        }
    }
}

/// The prompt for a class name: "A photo of NAME" (spec §2.5; the instance stage takes the
/// part before the first `-`, §8.14).
///
/// ```
/// assert_eq!(artic3d_core::prior::config::prompt("fox", false), "A photo of fox");
/// assert_eq!(artic3d_core::prior::config::prompt("zebra-stripes", true), "A photo of zebra");
/// ```
pub fn prompt(class: &str, before_dash: bool) -> String {
    let c = if before_dash { class.split('-').next().unwrap_or(class) } else { class };
    format!("A photo of {}", c.trim())
}
