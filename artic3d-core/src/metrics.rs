//! Mask metrics.

/// Intersection over union of two binary masks (`> 0.5` = foreground). Two empty masks
/// give 1.
///
/// ```
/// assert_eq!(artic3d_core::mask_iou(&[1.0, 1.0, 0.0, 0.0], &[1.0, 0.0, 1.0, 0.0]), 1.0 / 3.0);
/// ```
pub fn mask_iou(pred: &[f32], gt: &[f32]) -> f64 {
    let (mut i, mut u) = (0usize, 0usize);
    for (&p, &g) in pred.iter().zip(gt) {
        let (p, g) = (p > 0.5, g > 0.5);
        i += usize::from(p && g);
        u += usize::from(p || g);
    }
    if u == 0 { 1.0 } else { i as f64 / u as f64 }
}

/// [`mask_iou`] over the pixels where `valid > 0.5` only (the photo's frame: what lies
/// outside it is unknown, neither foreground nor background). An empty `valid` means all.
///
/// ```
/// let (p, g) = ([1.0, 1.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0]);
/// assert_eq!(artic3d_core::mask_iou_in_frame(&p, &g, &[1.0, 0.0, 1.0, 0.0]), 1.0);
/// ```
pub fn mask_iou_in_frame(pred: &[f32], gt: &[f32], valid: &[f32]) -> f64 {
    if valid.is_empty() {
        return mask_iou(pred, gt);
    }
    let (mut i, mut u) = (0usize, 0usize);
    for ((&p, &g), &v) in pred.iter().zip(gt).zip(valid) {
        if v > 0.5 {
            let (p, g) = (p > 0.5, g > 0.5);
            i += usize::from(p && g);
            u += usize::from(p || g);
        }
    }
    if u == 0 { 1.0 } else { i as f64 / u as f64 }
}
