//! Small rotation helpers on plain arrays (no tensor library).

/// The rotation that maps `a = (0, −1, 0)` onto the unit vector `d` (Rodrigues, as the
/// reference's `get_mat_align`): `R = I + [v]× + [v]×²/(1 + c)` with `v = a × d`, `c = a·d`.
/// For `d = +y` (c = −1) it returns the half turn about x.
///
/// ```
/// let r = artic3d_skeleton::align_down_to([1.0, 0.0, 0.0]);
/// // R · (0, −1, 0) = (1, 0, 0)
/// let y = [-r[0][1], -r[1][1], -r[2][1]];
/// assert!((y[0] - 1.0).abs() < 1e-12 && y[1].abs() < 1e-12 && y[2].abs() < 1e-12);
/// ```
pub fn align_down_to(d: [f64; 3]) -> [[f64; 3]; 3] {
    let a = [0.0, -1.0, 0.0];
    let v = [a[1] * d[2] - a[2] * d[1], a[2] * d[0] - a[0] * d[2], a[0] * d[1] - a[1] * d[0]];
    let c = a[0] * d[0] + a[1] * d[1] + a[2] * d[2];
    if 1.0 + c < 1e-12 {
        return [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]];
    }
    let k = [[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]];
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            let mut k2 = 0.0;
            for m in 0..3 {
                k2 += k[i][m] * k[m][j];
            }
            r[i][j] = f64::from(u8::from(i == j)) + k[i][j] + k2 / (1.0 + c);
        }
    }
    r
}
