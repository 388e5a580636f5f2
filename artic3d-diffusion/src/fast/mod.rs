//! Fast CPU paths behind the networks' own types: the UNet, the VAE, the text encoder and
//! DINO call these layers, which run a faster kernel on the CPU (f32) and Candle's own op
//! everywhere else (CUDA, Metal, f16). Candle's op is the reference: every fast kernel is
//! tested against it, and [`with_reference_ops`] (or `ARTIC3D_REFERENCE_OPS=1` for a whole
//! process) runs the reference instead.

pub mod attention;
mod conv;
mod gelu;
mod gemm;
mod group_norm;

pub use conv::Conv2d;
pub use gelu::gelu_erf;
pub use group_norm::GroupNorm;

use std::cell::Cell;
use std::sync::OnceLock;

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, DType, Layout, Tensor};

thread_local! {
    static REFERENCE: Cell<bool> = const { Cell::new(false) };
}

/// Whether the fast kernels run on this thread (not inside [`with_reference_ops`], and the
/// process was not started with `ARTIC3D_REFERENCE_OPS=1`).
pub fn enabled() -> bool {
    static FROM_ENV: OnceLock<bool> = OnceLock::new();
    let off = *FROM_ENV.get_or_init(|| std::env::var("ARTIC3D_REFERENCE_OPS").is_ok_and(|v| v == "1"));
    !off && !REFERENCE.with(Cell::get)
}

/// Runs `f` with Candle's reference ops instead of the fast kernels (on this thread: the
/// layers decide when they are called, so a forward pass started inside `f` runs the
/// reference throughout).
///
/// ```
/// assert!(artic3d_diffusion::fast::enabled());
/// artic3d_diffusion::fast::with_reference_ops(|| assert!(!artic3d_diffusion::fast::enabled()));
/// ```
pub fn with_reference_ops<R>(f: impl FnOnce() -> R) -> R {
    struct Restore(bool);
    impl Drop for Restore {
        fn drop(&mut self) {
            REFERENCE.with(|r| r.set(self.0));
        }
    }
    let _restore = Restore(REFERENCE.with(|r| r.replace(true)));
    f()
}

/// Whether a kernel without a backward may run on these operands: fast paths on, all on the
/// CPU in f32, and no gradient flowing through any of them.
pub(crate) fn untracked_f32_on_cpu(operands: &[&Tensor]) -> bool {
    enabled() && operands.iter().all(|t| t.device().is_cpu() && t.dtype() == DType::F32 && !t.track_op())
}

/// The f32 values of a contiguous operand `what` of op `op` (the layers make their operands
/// contiguous, so an error here is a bug of the fast path, reported as a tensor error).
pub(crate) fn contiguous_f32<'a>(
    s: &'a CpuStorage,
    l: &Layout,
    op: &str,
    what: &str,
) -> candle_core::Result<&'a [f32]> {
    let CpuStorage::F32(data) = s else { candle_core::bail!("{op}: {what} is {:?}, not f32", s.dtype()) };
    match l.contiguous_offsets() {
        Some((start, end)) => Ok(&data[start..end]),
        None => candle_core::bail!("{op}: {what} is not contiguous"),
    }
}
