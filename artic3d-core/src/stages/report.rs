//! What a stage run reports back while it runs and when it ends, and how it is stopped.

use std::collections::BTreeMap;
use std::sync::atomic::AtomicBool;

use serde::{Deserialize, Serialize};

/// What a progress callback receives after every iteration.
#[derive(Clone, Debug)]
pub struct Progress<'a> {
    /// Stage name.
    pub stage: &'a str,
    /// Iteration just finished (1-based).
    pub iter: usize,
    /// Iterations of the stage.
    pub iters: usize,
    /// Weighted total loss of the iteration.
    pub loss: f64,
}

/// Optional progress and cancellation hooks.
#[derive(Clone, Copy, Default)]
pub struct Hooks<'a> {
    /// Called after every iteration.
    pub progress: Option<&'a (dyn Fn(&Progress<'_>) + Sync)>,
    /// Checked before every iteration; when set, the run stops with [`crate::CoreError::Cancelled`].
    pub cancel: Option<&'a AtomicBool>,
}

/// Losses and time of one stage.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct StageReport {
    /// Stage name.
    pub name: String,
    /// Iterations run.
    pub iters: usize,
    /// Wall-clock seconds.
    pub seconds: f64,
    /// Unweighted loss terms at the first iteration.
    pub first: BTreeMap<String, f64>,
    /// Unweighted loss terms at the last iteration.
    pub last: BTreeMap<String, f64>,
}
