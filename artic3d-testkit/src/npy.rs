//! Reading NumPy `.npy` files (the Fox development set's per-image arrays).

use std::path::Path;

/// The values of a little-endian `float32` (`'<f4'`), C-ordered `.npy` file, flattened.
/// Panics, naming the file, on anything else.
pub fn read_f32(path: &Path) -> Vec<f32> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    assert!(bytes.len() >= 10 && &bytes[..6] == b"\x93NUMPY", "not an .npy file: {}", path.display());
    let (header_len, start) = match bytes[6] {
        1 => (usize::from(u16::from_le_bytes([bytes[8], bytes[9]])), 10),
        _ => (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12),
    };
    let header = std::str::from_utf8(&bytes[start..start + header_len])
        .unwrap_or_else(|e| panic!("npy header of {}: {e}", path.display()));
    assert!(
        header.contains("'<f4'") && header.contains("'fortran_order': False"),
        "{}: expected little-endian float32 in C order, header {header}",
        path.display()
    );
    bytes[start + header_len..].chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
}
