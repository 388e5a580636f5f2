//! Differentiable shaders over fixed fragments, with hand-written backward passes.

mod driver;
mod layered;
mod silhouette;

pub use layered::layered_rgb;
pub use silhouette::soft_silhouette;
