//! What one reconstruction runs on: the collection, the skeleton, the configuration, the
//! seed, the device and the hooks, handed as one value to the steps that need them all.

use artic3d_skeleton::Skeleton;
use candle_core::Device;

use crate::config::ReconstructConfig;
use crate::data::ImageSet;
use crate::stages::Hooks;

/// One reconstruction's inputs and settings.
#[derive(Clone, Copy)]
pub(crate) struct Job<'a> {
    /// The photos and masks.
    pub inputs: &'a ImageSet,
    /// The skeleton.
    pub skeleton: &'a Skeleton,
    /// The configuration.
    pub cfg: &'a ReconstructConfig,
    /// The random seed.
    pub seed: u64,
    /// The Candle device.
    pub device: &'a Device,
    /// Progress and cancellation.
    pub hooks: Hooks<'a>,
}
