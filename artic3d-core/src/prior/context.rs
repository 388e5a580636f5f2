//! The prior a run holds: the critic's models, its settings, and what it spent.

use std::sync::Mutex;
use std::time::Duration;

use artic3d_diffusion::{LatentCodec, NoiseSchedule, ScoreModel};
use serde::{Deserialize, Serialize};

use crate::prior::config::{PriorConfig, PriorMode};

/// The critic of the instance stage.
pub struct Prior<'a> {
    /// DASS or SDS.
    pub mode: PriorMode,
    /// Images ↔ latents.
    pub codec: &'a dyn LatentCodec,
    /// The denoiser, guidance included.
    pub score: &'a dyn ScoreModel,
    /// The noise schedule.
    pub schedule: NoiseSchedule,
    /// Settings.
    pub config: PriorConfig,
    /// Seed of the random views, poses and noises (with the instance and iteration).
    pub seed: u64,
    usage: Mutex<PriorUsage>,
}

/// What the critic cost.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PriorUsage {
    /// Critic evaluations.
    pub calls: usize,
    /// Seconds spent in them (render, encode, score steps, decode).
    pub seconds: f64,
}

impl<'a> Prior<'a> {
    /// A prior over `codec` and `score` with the Stable Diffusion schedule.
    pub fn new(
        mode: PriorMode,
        codec: &'a dyn LatentCodec,
        score: &'a dyn ScoreModel,
        config: PriorConfig,
        seed: u64,
    ) -> Self {
        Self {
            mode,
            codec,
            score,
            schedule: NoiseSchedule::stable_diffusion(),
            config,
            seed,
            usage: Mutex::new(PriorUsage::default()),
        }
    }

    /// What it has cost so far.
    pub fn usage(&self) -> PriorUsage {
        self.usage.lock().map(|u| u.clone()).unwrap_or_default()
    }

    pub(crate) fn record(&self, spent: Duration) {
        if let Ok(mut u) = self.usage.lock() {
            u.calls += 1;
            u.seconds += spent.as_secs_f64();
        }
    }
}

impl std::fmt::Debug for Prior<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Prior").field("mode", &self.mode).field("config", &self.config).finish_non_exhaustive()
    }
}
