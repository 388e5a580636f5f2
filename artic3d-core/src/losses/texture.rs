use candle_core::Tensor;

use crate::error::Result;

/// `L_text = mean over channels and pixels of [mask > 0]·(Î − I)²`; `rendered` and `image`
/// are `[B, H, W, 3]`, `mask` `[B, H, W]`.
///
/// # Errors
/// Shape mismatches.
pub fn texture_loss(rendered: &Tensor, image: &Tensor, mask: &Tensor) -> Result<Tensor> {
    let d = (rendered - image)?.sqr()?.broadcast_mul(&mask.unsqueeze(3)?)?;
    Ok(d.mean_all()?)
}

/// `L_text_init = mean (c_uv − sg(c_sample))²` over vertex colours.
///
/// # Errors
/// Shape mismatches.
pub fn texture_init_loss(uv_colors: &Tensor, sampled_colors: &Tensor) -> Result<Tensor> {
    Ok((uv_colors - sampled_colors.detach())?.sqr()?.mean_all()?)
}
