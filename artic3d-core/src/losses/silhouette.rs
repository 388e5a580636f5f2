use candle_core::Tensor;

use crate::error::Result;

/// `L_sil = mean over batch and pixels of (α − [mask > 0])²` (a mean, as the reference).
/// `alpha` and `mask` are `[B, H, W]`.
///
/// # Errors
/// Shape mismatches.
pub fn silhouette_loss(alpha: &Tensor, mask: &Tensor) -> Result<Tensor> {
    Ok((alpha - mask)?.sqr()?.mean_all()?)
}
