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

/// What the prior did in a run (`report.json`'s `prior`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PriorReport {
    /// `none`, `dass` or `sds`.
    pub mode: String,
    /// The class name of the prompt ("A photo of CLASS").
    pub class: Option<String>,
    /// Why the run has no prior or what was adjusted (missing weights with `--prior auto`,
    /// a truncated prompt), when anything.
    pub notes: Vec<String>,
    /// Whether the input photos were enhanced (spec §2.5).
    pub enhanced: bool,
    /// Seconds of the enhancement.
    pub enhance_seconds: f64,
    /// The instance-stage critic per image.
    pub instances: Vec<InstancePrior>,
}

/// The critic's cost on one instance.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct InstancePrior {
    /// Image name.
    pub image: String,
    /// Critic evaluations.
    pub calls: usize,
    /// Seconds spent in them.
    pub seconds: f64,
    /// The process's peak resident memory after the instance, bytes (where the platform
    /// reports it).
    pub peak_rss_bytes: Option<u64>,
}

/// The process's peak resident set size (`VmHWM`), on Linux.
pub fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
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
