//! Mesh primitives.

/// The unit icosphere of pytorch3d's `ico_sphere(level)`, in its exact vertex and face
/// order: level 0 is the fixed icosahedron with 4-decimal constants; each subdivision
/// appends one midpoint per unique edge (in order of the hash `V·min + max`), splits every
/// face into the blocks `[v0,e01,e20]`, `[v1,e12,e01]`, `[v2,e20,e12]`, `[e12,e20,e01]`, and
/// renormalises all vertices. Level L has `10·4^L + 2` vertices and `20·4^L` faces;
/// faces are outward-oriented.
///
/// ```
/// let (v, f) = artic3d_render::icosphere(3);
/// assert_eq!((v.len(), f.len()), (642, 1280));
/// ```
pub fn icosphere(level: u32) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
    let (mut v, mut f) = icosahedron();
    for _ in 0..level {
        (v, f) = subdivide(&v, &f);
    }
    (v.iter().map(|p| p.map(|x| x as f32)).collect(), f)
}

/// pytorch3d's icosahedron constants, 4 decimals as the reference has them.
const A: f64 = 0.5257;
const B: f64 = 0.8507;

fn icosahedron() -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
    let v = vec![
        [-A, B, 0.0],
        [A, B, 0.0],
        [-A, -B, 0.0],
        [A, -B, 0.0],
        [0.0, -A, B],
        [0.0, A, B],
        [0.0, -A, -B],
        [0.0, A, -B],
        [B, 0.0, -A],
        [B, 0.0, A],
        [-B, 0.0, -A],
        [-B, 0.0, A],
    ];
    let f = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    (v, f)
}

/// One subdivision: midpoints appended per unique edge in order of the hash `V·min + max`,
/// faces split into the four blocks `[v0,e01,e20]`, `[v1,e12,e01]`, `[v2,e20,e12]`,
/// `[e12,e20,e01]`, then every vertex renormalised.
fn subdivide(v: &[[f64; 3]], f: &[[u32; 3]]) -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
    let nv = v.len() as u64;
    let key = |a: u32, b: u32| {
        let (lo, hi) = if a < b { (a, b) } else { (b, a) };
        nv * lo as u64 + hi as u64
    };
    let mut keys: Vec<u64> = f.iter().flat_map(|t| [key(t[0], t[1]), key(t[1], t[2]), key(t[2], t[0])]).collect();
    keys.sort_unstable();
    keys.dedup();
    let mid = |k: u64| v.len() as u32 + keys.binary_search(&k).unwrap_or(0) as u32;
    let mut verts = v.to_vec();
    for &k in &keys {
        let (a, b) = ((k / nv) as usize, (k % nv) as usize);
        verts.push([(v[a][0] + v[b][0]) / 2.0, (v[a][1] + v[b][1]) / 2.0, (v[a][2] + v[b][2]) / 2.0]);
    }
    let mut faces = Vec::with_capacity(f.len() * 4);
    let e: Vec<[u32; 3]> =
        f.iter().map(|t| [mid(key(t[0], t[1])), mid(key(t[1], t[2])), mid(key(t[2], t[0]))]).collect();
    faces.extend(f.iter().zip(&e).map(|(t, e)| [t[0], e[0], e[2]]));
    faces.extend(f.iter().zip(&e).map(|(t, e)| [t[1], e[1], e[0]]));
    faces.extend(f.iter().zip(&e).map(|(t, e)| [t[2], e[2], e[1]]));
    faces.extend(e.iter().map(|e| [e[1], e[2], e[0]]));
    for p in &mut verts {
        let n = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        p.iter_mut().for_each(|x| *x /= n);
    }
    (verts, faces)
}
