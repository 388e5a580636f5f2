//! What a stage run reports back while it runs and when it ends, how it is stopped, and
//! where its checkpoints go.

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
    /// Weighted total loss of the iteration; `None` for the input pipeline's steps, which
    /// minimise nothing (feature extraction, enhancement).
    pub loss: Option<f64>,
}

/// Optional progress and cancellation hooks.
#[derive(Clone, Copy, Default)]
pub struct Hooks<'a> {
    /// Called after every iteration.
    pub progress: Option<&'a (dyn Fn(&Progress<'_>) + Sync)>,
    /// Checked before every iteration; when set, the run stops with [`crate::CoreError::Cancelled`].
    pub cancel: Option<&'a AtomicBool>,
    /// Called with a checkpoint at every stage boundary (to store it; the tensors share the
    /// model's storage, so serialise them in the call). An error stops the run.
    pub checkpoint: Option<&'a crate::checkpoint::CheckpointStore<'a>>,
    /// A checkpoint to resume from; its fingerprint must be the run's
    /// ([`crate::CoreError::CheckpointMismatch`] otherwise).
    pub resume: Option<&'a crate::checkpoint::Checkpoint>,
}

/// Losses and time of one stage.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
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
