//! Label masks: the input of skeleton discovery.

/// One image's foreground and (optionally) part-cluster labels, row-major: 0 = background,
/// `k ≥ 1` = cluster `k − 1` (a mask without clusters uses 1 for every foreground pixel).
#[derive(Clone, Debug, PartialEq)]
pub struct LabelMask {
    /// Image name (used in errors and to pick the reference).
    pub name: String,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width × height` labels.
    pub labels: Vec<u8>,
}

impl LabelMask {
    /// A mask from a foreground predicate per pixel (label 1 inside).
    ///
    /// ```
    /// use artic3d_skeleton::discover::LabelMask;
    /// let m = LabelMask::from_fn("disc", 9, 9, |x, y| (x as f64 - 4.0).hypot(y as f64 - 4.0) < 3.0);
    /// assert_eq!(m.area(), 25);
    /// ```
    pub fn from_fn(name: &str, width: usize, height: usize, inside: impl Fn(usize, usize) -> bool) -> Self {
        let labels = (0..width * height).map(|i| u8::from(inside(i % width, i / width))).collect();
        Self { name: name.to_string(), width, height, labels }
    }

    /// Foreground pixels.
    pub fn area(&self) -> usize {
        self.labels.iter().filter(|&&l| l > 0).count()
    }

    /// The foreground as booleans.
    pub fn foreground(&self) -> Vec<bool> {
        self.labels.iter().map(|&l| l > 0).collect()
    }

    /// The largest 4-connected foreground component (labels kept, everything else cleared;
    /// ties go to the component met first in raster order), and its pixel count.
    pub fn largest_component(&self) -> (LabelMask, usize) {
        let (w, h) = (self.width, self.height);
        let mut comp = vec![u32::MAX; w * h];
        let mut best = (0usize, u32::MAX);
        let mut next = 0u32;
        let mut stack = Vec::new();
        for start in 0..w * h {
            if self.labels[start] == 0 || comp[start] != u32::MAX {
                continue;
            }
            let mut size = 0;
            comp[start] = next;
            stack.push(start);
            while let Some(i) = stack.pop() {
                size += 1;
                for j in neighbours4(i, w, h) {
                    if self.labels[j] != 0 && comp[j] == u32::MAX {
                        comp[j] = next;
                        stack.push(j);
                    }
                }
            }
            if size > best.0 {
                best = (size, next);
            }
            next += 1;
        }
        let labels = self.labels.iter().zip(&comp).map(|(&l, &c)| if c == best.1 { l } else { 0 }).collect();
        (LabelMask { name: self.name.clone(), width: w, height: h, labels }, best.0)
    }

    /// The mask mirrored left–right.
    pub fn flipped(&self) -> LabelMask {
        let (w, h) = (self.width, self.height);
        let labels = (0..w * h).map(|i| self.labels[(i / w) * w + (w - 1 - i % w)]).collect();
        LabelMask { name: self.name.clone(), width: w, height: h, labels }
    }
}

/// The 4-neighbours of pixel `i` (row-major) of a `width × height` image, in the order left,
/// right, up, down, without those off the image.
///
/// ```
/// use artic3d_skeleton::discover::neighbours4;
/// assert_eq!(neighbours4(0, 3, 2).collect::<Vec<_>>(), vec![1, 3]);
/// assert_eq!(neighbours4(4, 3, 3).collect::<Vec<_>>(), vec![3, 5, 1, 7]);
/// ```
pub fn neighbours4(i: usize, width: usize, height: usize) -> impl Iterator<Item = usize> {
    let (x, y) = (i % width.max(1), i / width.max(1));
    [
        (x > 0).then(|| i - 1),
        (x + 1 < width).then(|| i + 1),
        (y > 0).then(|| i - width),
        (y + 1 < height).then(|| i + width),
    ]
    .into_iter()
    .flatten()
}
