//! Exact Euclidean distance transform (Felzenszwalb & Huttenlocher 2012, two passes of the
//! 1D lower envelope of parabolas). The reference uses OpenCV's 3×3 chamfer approximation;
//! this is exact (a recorded deviation).

/// For every pixel, the Euclidean distance (in pixels) from its centre to the centre of the
/// nearest background pixel; background pixels get 0. Pixels outside the image count as
/// background, so a shape touching the border has a small radius there.
///
/// ```
/// use artic3d_skeleton::discover::distance_transform;
/// // A 5×5 square of foreground inside a 7×7 image: the centre is 3 px from the background.
/// let mut fg = vec![false; 49];
/// for y in 1..6 { for x in 1..6 { fg[y * 7 + x] = true; } }
/// let d = distance_transform(&fg, 7, 7);
/// assert_eq!(d[3 * 7 + 3], 3.0);
/// assert_eq!(d[1 * 7 + 1], 1.0);
/// assert_eq!(d[0], 0.0);
/// ```
pub fn distance_transform(foreground: &[bool], width: usize, height: usize) -> Vec<f32> {
    assert_eq!(foreground.len(), width * height, "mask size");
    // Pad by one background pixel on every side so the outside counts as background.
    let (w, h) = (width + 2, height + 2);
    let inf = f64::from(u32::MAX);
    let mut f = vec![inf; w * h];
    for y in 0..height {
        for x in 0..width {
            if !foreground[y * width + x] {
                f[(y + 1) * w + x + 1] = 0.0;
            }
        }
    }
    for x in 0..w {
        f[x] = 0.0;
        f[(h - 1) * w + x] = 0.0;
    }
    for y in 0..h {
        f[y * w] = 0.0;
        f[y * w + w - 1] = 0.0;
    }
    let mut column = vec![0.0; h];
    let mut out = vec![0.0; h.max(w)];
    for x in 0..w {
        for y in 0..h {
            column[y] = f[y * w + x];
        }
        lower_envelope(&column, &mut out[..h]);
        for y in 0..h {
            f[y * w + x] = out[y];
        }
    }
    let mut row = vec![0.0; w];
    for y in 0..h {
        row.copy_from_slice(&f[y * w..(y + 1) * w]);
        lower_envelope(&row, &mut out[..w]);
        f[y * w..(y + 1) * w].copy_from_slice(&out[..w]);
    }
    let mut d = vec![0f32; width * height];
    for y in 0..height {
        for x in 0..width {
            d[y * width + x] = f[(y + 1) * w + x + 1].sqrt() as f32;
        }
    }
    d
}

/// `out[q] = min_p (q − p)² + f[p]` in linear time.
fn lower_envelope(f: &[f64], out: &mut [f64]) {
    let n = f.len();
    let mut v = vec![0usize; n];
    let mut z = vec![0f64; n + 1];
    let mut k = 0;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    let inf = f64::from(u32::MAX);
    // Skip leading "infinite" samples: a parabola rooted at +inf never wins.
    let mut first = None;
    for (q, &fq) in f.iter().enumerate() {
        if fq < inf {
            first = Some(q);
            break;
        }
    }
    let Some(first) = first else {
        out.fill(inf);
        return;
    };
    v[0] = first;
    for q in first + 1..n {
        if f[q] >= inf {
            continue;
        }
        loop {
            let p = v[k];
            let s = ((f[q] + (q * q) as f64) - (f[p] + (p * p) as f64)) / (2.0 * (q as f64 - p as f64));
            if s <= z[k] && k > 0 {
                k -= 1;
            } else {
                k += 1;
                v[k] = q;
                z[k] = s;
                z[k + 1] = f64::INFINITY;
                break;
            }
        }
    }
    let mut k = 0;
    for q in 0..n {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let p = v[k];
        out[q] = (q as f64 - p as f64).powi(2) + f[p];
    }
}
