//! Filling small holes of a mask (an addition for masks from real photos: a segmenter leaves
//! pinholes inside the body, and each one makes a loop in the thinned skeleton).

use crate::discover::mask::{LabelMask, neighbours4};

/// `mask` with every background component that does not touch the image border and has
/// fewer than `max_area` pixels filled (4-connected; a filled pixel takes the label of the
/// foreground pixel met first around the hole).
///
/// ```
/// use artic3d_skeleton::discover::{LabelMask, fill_small_holes};
/// let ring = LabelMask::from_fn("ring", 9, 9, |x, y| (1..8).contains(&x) && (1..8).contains(&y) && (x, y) != (4, 4));
/// assert_eq!(fill_small_holes(&ring, 2).area(), 49);
/// assert_eq!(fill_small_holes(&ring, 1).area(), 48);
/// ```
pub fn fill_small_holes(mask: &LabelMask, max_area: usize) -> LabelMask {
    let (w, h) = (mask.width, mask.height);
    let mut out = mask.clone();
    if mask.labels.len() != w * h {
        return out;
    }
    let mut seen = vec![false; w * h];
    let mut stack = Vec::new();
    for start in 0..w * h {
        if mask.labels[start] != 0 || seen[start] {
            continue;
        }
        let (mut component, mut border, mut label) = (Vec::new(), false, 0u8);
        seen[start] = true;
        stack.push(start);
        while let Some(i) = stack.pop() {
            component.push(i);
            let (x, y) = (i % w, i / w);
            border |= x == 0 || y == 0 || x + 1 == w || y + 1 == h;
            for j in neighbours4(i, w, h) {
                if mask.labels[j] != 0 {
                    if label == 0 {
                        label = mask.labels[j];
                    }
                } else if !seen[j] {
                    seen[j] = true;
                    stack.push(j);
                }
            }
        }
        if !border && component.len() < max_area {
            for i in component {
                out.labels[i] = label.max(1);
            }
        }
    }
    out
}
