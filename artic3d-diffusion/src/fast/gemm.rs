//! The one audited `unsafe` spot of the fast paths: a bounds-checked front for the gemm
//! crate's f32 kernel (the one Candle's own CPU matmul calls).

use gemm::Parallelism;

/// A row-major matrix view: `rows × cols` elements, row `r` starting at `r · row_stride`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct MatRef<'a> {
    pub data: &'a [f32],
    pub rows: usize,
    pub cols: usize,
    pub row_stride: usize,
}

/// A mutable row-major matrix view (see [`MatRef`]).
#[derive(Debug)]
pub(crate) struct MatMut<'a> {
    pub data: &'a mut [f32],
    pub rows: usize,
    pub cols: usize,
    pub row_stride: usize,
}

/// Whether a view's last element lies inside its slice (rows and columns non-empty).
fn fits(len: usize, rows: usize, cols: usize, row_stride: usize) -> bool {
    rows == 0 || cols == 0 || (row_stride >= cols && (rows - 1) * row_stride + cols <= len)
}

/// `dst ← dst + a · b` when `accumulate`, else `dst ← a · b`; `threads` > 1 splits the work
/// with rayon (the pool of the calling thread).
///
/// # Panics
/// When the shapes do not chain (`a.cols ≠ b.rows`, `dst` not `a.rows × b.cols`) or a view
/// reaches past its slice: the callers build their views from the tensors' own shapes, so a
/// panic here is a bug of the fast path, never a user input.
pub(crate) fn sgemm(a: MatRef<'_>, b: MatRef<'_>, dst: MatMut<'_>, accumulate: bool, threads: usize) {
    assert_eq!(a.cols, b.rows, "gemm: inner dimensions");
    assert_eq!((dst.rows, dst.cols), (a.rows, b.cols), "gemm: destination shape");
    assert!(fits(a.data.len(), a.rows, a.cols, a.row_stride), "gemm: lhs view");
    assert!(fits(b.data.len(), b.rows, b.cols, b.row_stride), "gemm: rhs view");
    assert!(fits(dst.data.len(), dst.rows, dst.cols, dst.row_stride), "gemm: destination view");
    if dst.rows == 0 || dst.cols == 0 {
        return;
    }
    if a.cols == 0 {
        if !accumulate {
            for r in 0..dst.rows {
                dst.data[r * dst.row_stride..r * dst.row_stride + dst.cols].fill(0.0);
            }
        }
        return;
    }
    let parallelism = if threads > 1 { Parallelism::Rayon(threads) } else { Parallelism::None };
    // SAFETY: every element the kernel reads or writes, (r, c) ↦ ptr + r·row_stride + c with
    // r < rows, c < cols, lies inside its slice (the asserts above); `dst` is borrowed mutably
    // for the call, so it aliases neither input; column strides are 1.
    #[allow(unsafe_code)]
    unsafe {
        gemm::gemm(
            dst.rows,
            dst.cols,
            a.cols,
            dst.data.as_mut_ptr(),
            1,
            dst.row_stride as isize,
            accumulate,
            a.data.as_ptr(),
            1,
            a.row_stride as isize,
            b.data.as_ptr(),
            1,
            b.row_stride as isize,
            if accumulate { 1.0 } else { 0.0 },
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strided_product_matches_the_naive_one() {
        let (m, k, n) = (5, 7, 3);
        let a: Vec<f32> = (0..m * 9).map(|i| (i as f32 * 0.37).sin()).collect();
        let b: Vec<f32> = (0..k * 4).map(|i| (i as f32 * 0.11).cos()).collect();
        let mut c = vec![1.0f32; m * 6];
        sgemm(
            MatRef { data: &a, rows: m, cols: k, row_stride: 9 },
            MatRef { data: &b, rows: k, cols: n, row_stride: 4 },
            MatMut { data: &mut c, rows: m, cols: n, row_stride: 6 },
            true,
            2,
        );
        for r in 0..m {
            for col in 0..n {
                let want: f32 = 1.0 + (0..k).map(|i| a[r * 9 + i] * b[i * 4 + col]).sum::<f32>();
                assert!((c[r * 6 + col] - want).abs() < 1e-5);
            }
            assert_eq!(c[r * 6 + 5], 1.0, "padding columns untouched");
        }
    }

    #[test]
    #[should_panic(expected = "destination view")]
    fn a_view_past_its_slice_is_refused() {
        let a = [1.0f32; 4];
        let mut c = [0.0f32; 3];
        sgemm(
            MatRef { data: &a, rows: 2, cols: 2, row_stride: 2 },
            MatRef { data: &a, rows: 2, cols: 2, row_stride: 2 },
            MatMut { data: &mut c, rows: 2, cols: 2, row_stride: 2 },
            false,
            1,
        );
    }
}
