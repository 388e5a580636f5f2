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
