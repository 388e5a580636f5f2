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
