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

/// [`silhouette_loss`] counting only pixels inside the photo (`in_frame` `[B, H, W]`, 1
/// inside, 0 where the crop reaches past the photo's edge): what the photo does not show
/// is unknown, so the model may extend there freely. Still a mean over all pixels, so its
/// weight means the same as the reference's.
///
/// # Errors
/// Shape mismatches.
pub fn silhouette_loss_in_frame(alpha: &Tensor, mask: &Tensor, in_frame: &Tensor) -> Result<Tensor> {
    Ok((alpha - mask)?.sqr()?.mul(in_frame)?.mean_all()?)
}
