//! 2D convolution on the CPU without a full-size im2col buffer: the output is computed in bands
//! of rows, each band's patches unfolded straight from the NCHW input (whole row slices for
//! stride 1) into a buffer of a few MiB, multiplied by the weights as they are stored
//! (`[c_out, c_in·k_h·k_w]`, no reshuffle per call) and written in place into the NCHW output,
//! whose rows start as the bias (the bias add costs nothing). 1×1 convolutions multiply the
//! input directly. The backward pass is Candle's own (`conv_transpose2d` and `conv2d`).

use candle_core::{CpuStorage, CustomOp2, CustomOp3, DType, Device, Layout, Module, Shape, Tensor};
use candle_nn::{Conv2dConfig, VarBuilder};
use rayon::prelude::*;

use super::gemm::{MatMut, MatRef, sgemm};

/// Target size of one band's unfolded patches, in f32 elements (8 MiB).
const BAND_ELEMENTS: usize = 1 << 21;

/// A 2D convolution layer (groups 1) with the fast CPU path; same weights, names and results
/// as [`candle_nn::Conv2d`].
///
/// ```
/// use artic3d_diffusion::fast::Conv2d;
/// use candle_core::{Device, Module, Tensor};
/// let dev = Device::Cpu;
/// let w = Tensor::randn(0f32, 1.0, (8, 3, 3, 3), &dev)?;
/// let conv = Conv2d::new(w, None, candle_nn::Conv2dConfig { padding: 1, ..Default::default() });
/// let y = conv.forward(&Tensor::randn(0f32, 1.0, (2, 3, 16, 16), &dev)?)?;
/// assert_eq!(y.dims(), &[2, 8, 16, 16]);
/// # Ok::<(), candle_core::Error>(())
/// ```
#[derive(Clone, Debug)]
pub struct Conv2d {
    weight: Tensor,
    bias: Option<Tensor>,
    config: Conv2dConfig,
}

impl Conv2d {
    /// A convolution from its weight `[c_out, c_in, k_h, k_w]` and optional bias `[c_out]`.
    pub fn new(weight: Tensor, bias: Option<Tensor>, config: Conv2dConfig) -> Self {
        Self { weight, bias, config }
    }

    /// Loads `weight` and `bias` under `vb` (the layout of [`candle_nn::conv2d`]).
    ///
    /// # Errors
    /// Missing or wrong-shape tensors.
    pub fn load(
        c_in: usize,
        c_out: usize,
        kernel: usize,
        config: Conv2dConfig,
        vb: VarBuilder<'_>,
    ) -> candle_core::Result<Self> {
        let c = candle_nn::conv2d(c_in, c_out, kernel, config, vb)?;
        Ok(Self::new(c.weight().clone(), c.bias().cloned(), config))
    }

    /// The weight `[c_out, c_in, k_h, k_w]`.
    pub fn weight(&self) -> &Tensor {
        &self.weight
    }

    /// The bias `[c_out]`, if any.
    pub fn bias(&self) -> Option<&Tensor> {
        self.bias.as_ref()
    }

    /// The reference path: Candle's `conv2d` and a broadcast bias add.
    ///
    /// # Errors
    /// Shape or device errors.
    pub fn forward_reference(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let c = &self.config;
        let y = x.conv2d(&self.weight, c.padding, c.stride, c.dilation, c.groups)?;
        match &self.bias {
            Some(b) => y.broadcast_add(&b.reshape((1, b.elem_count(), 1, 1))?),
            None => Ok(y),
        }
    }

    fn fast_applies(&self, x: &Tensor) -> bool {
        super::enabled()
            && matches!(x.device(), Device::Cpu)
            && x.dtype() == DType::F32
            && self.weight.dtype() == DType::F32
            && self.bias.as_ref().is_none_or(|b| b.dtype() == DType::F32)
            && self.config.groups == 1
            && x.rank() == 4
            && self.weight.rank() == 4
    }
}

impl Module for Conv2d {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        if !self.fast_applies(x) {
            return self.forward_reference(x);
        }
        let op = ConvOp { padding: self.config.padding, stride: self.config.stride, dilation: self.config.dilation };
        let x = x.contiguous()?;
        let w = self.weight.contiguous()?;
        match &self.bias {
            Some(b) => x.apply_op3(&w, &b.contiguous()?, op),
            None => x.apply_op2(&w, op),
        }
    }
}

/// The convolution as a Candle op (f32, contiguous operands).
#[derive(Clone, Copy, Debug)]
struct ConvOp {
    padding: usize,
    stride: usize,
    dilation: usize,
}

/// The sizes of one convolution.
#[derive(Clone, Copy, Debug)]
struct Dims {
    batch: usize,
    c_in: usize,
    h: usize,
    w: usize,
    c_out: usize,
    k_h: usize,
    k_w: usize,
    out_h: usize,
    out_w: usize,
}

impl ConvOp {
    fn dims(&self, x: &Layout, w: &Layout) -> candle_core::Result<Dims> {
        let (batch, c_in, h, wd) = x.shape().dims4()?;
        let (c_out, c_in_w, k_h, k_w) = w.shape().dims4()?;
        if c_in != c_in_w {
            candle_core::bail!("conv2d: input has {c_in} channels, the kernel expects {c_in_w}")
        }
        let out = |size: usize, k: usize| {
            let span = self.dilation * (k - 1) + 1;
            (size + 2 * self.padding).checked_sub(span).map(|v| v / self.stride + 1)
        };
        let (Some(out_h), Some(out_w)) = (out(h, k_h), out(wd, k_w)) else {
            candle_core::bail!("conv2d: a {k_h}×{k_w} kernel does not fit a {h}×{wd} input")
        };
        Ok(Dims { batch, c_in, h, w: wd, c_out, k_h, k_w, out_h, out_w })
    }

    fn run(&self, x: &[f32], w: &[f32], bias: Option<&[f32]>, d: Dims) -> Vec<f32> {
        let plane = d.out_h * d.out_w;
        let k = d.c_in * d.k_h * d.k_w;
        let mut out = vec![0f32; d.batch * d.c_out * plane];
        if let Some(b) = bias {
            out.par_chunks_mut(plane).enumerate().for_each(|(i, p)| p.fill(b[i % d.c_out]));
        }
        let threads = candle_core::utils::get_num_threads();
        let weights = MatRef { data: w, rows: d.c_out, cols: k, row_stride: k };
        let pointwise = d.k_h == 1 && d.k_w == 1 && self.stride == 1 && self.padding == 0;
        let band_rows = (BAND_ELEMENTS / (k * d.out_w).max(1)).clamp(1, d.out_h);
        if d.batch > 1 && !pointwise && d.batch * plane * k <= BAND_ELEMENTS {
            // Small maps (the UNet's 8² and 16² levels): the whole batch in one product, so
            // the weights are packed once, not once per image.
            self.run_batched(x, w, bias, d, &mut out, threads);
            return out;
        }
        let mut col = if pointwise { Vec::new() } else { vec![0f32; k * band_rows * d.out_w] };
        for b in 0..d.batch {
            let input = &x[b * d.c_in * d.h * d.w..(b + 1) * d.c_in * d.h * d.w];
            let output = &mut out[b * d.c_out * plane..(b + 1) * d.c_out * plane];
            if pointwise {
                let rhs = MatRef { data: input, rows: d.c_in, cols: plane, row_stride: plane };
                let dst = MatMut { data: output, rows: d.c_out, cols: plane, row_stride: plane };
                sgemm(weights, rhs, dst, bias.is_some(), threads);
                continue;
            }
            let mut y0 = 0;
            while y0 < d.out_h {
                let rows = band_rows.min(d.out_h - y0);
                let n = rows * d.out_w;
                let col = &mut col[..k * n];
                self.unfold(input, d, y0, rows, col);
                let rhs = MatRef { data: col, rows: k, cols: n, row_stride: n };
                let dst = MatMut { data: &mut output[y0 * d.out_w..], rows: d.c_out, cols: n, row_stride: plane };
                sgemm(weights, rhs, dst, bias.is_some(), threads);
                y0 += rows;
            }
        }
        out
    }

    /// The whole batch as one `[c_out, K] × [K, batch·plane]` product, then scattered into
    /// the NCHW output (whose rows already hold the bias, if any).
    fn run_batched(&self, x: &[f32], w: &[f32], bias: Option<&[f32]>, d: Dims, out: &mut [f32], threads: usize) {
        let plane = d.out_h * d.out_w;
        let k = d.c_in * d.k_h * d.k_w;
        let n = d.batch * plane;
        let mut col = vec![0f32; k * n];
        let mut image_col = vec![0f32; k * plane];
        for b in 0..d.batch {
            let input = &x[b * d.c_in * d.h * d.w..(b + 1) * d.c_in * d.h * d.w];
            self.unfold(input, d, 0, d.out_h, &mut image_col);
            for (r, row) in image_col.chunks_exact(plane).enumerate() {
                col[r * n + b * plane..r * n + (b + 1) * plane].copy_from_slice(row);
            }
        }
        let mut product = vec![0f32; d.c_out * n];
        sgemm(
            MatRef { data: w, rows: d.c_out, cols: k, row_stride: k },
            MatRef { data: &col, rows: k, cols: n, row_stride: n },
            MatMut { data: &mut product, rows: d.c_out, cols: n, row_stride: n },
            false,
            threads,
        );
        for b in 0..d.batch {
            for c in 0..d.c_out {
                let dst = &mut out[(b * d.c_out + c) * plane..(b * d.c_out + c + 1) * plane];
                let src = &product[c * n + b * plane..c * n + (b + 1) * plane];
                match bias {
                    Some(_) => dst.iter_mut().zip(src).for_each(|(o, v)| *o += v),
                    None => dst.copy_from_slice(src),
                }
            }
        }
    }

    /// Unfolds output rows `y0 .. y0 + rows` of one image into `col` `[c_in·k_h·k_w, rows·out_w]`.
    fn unfold(&self, input: &[f32], d: Dims, y0: usize, rows: usize, col: &mut [f32]) {
        let n = rows * d.out_w;
        let (s, dil, pad) = (self.stride, self.dilation, self.padding as isize);
        col.par_chunks_mut(n).enumerate().for_each(|(r, dst)| {
            let (c, i, j) = (r / (d.k_h * d.k_w), (r / d.k_w) % d.k_h, r % d.k_w);
            let chan = &input[c * d.h * d.w..(c + 1) * d.h * d.w];
            // Output columns whose input column ox·s + j·dil − pad lies inside the row.
            let offset = (j * dil) as isize - pad;
            let first = if offset >= 0 { 0 } else { ((-offset) as usize).div_ceil(s) };
            let last =
                if (d.w as isize) > offset { ((d.w as isize - 1 - offset) as usize / s + 1).min(d.out_w) } else { 0 };
            for (row, out_row) in dst.chunks_exact_mut(d.out_w).enumerate() {
                let iy = ((y0 + row) * s + i * dil) as isize - pad;
                if iy < 0 || iy >= d.h as isize || first >= last {
                    out_row.fill(0.0);
                    continue;
                }
                let src = &chan[iy as usize * d.w..(iy as usize + 1) * d.w];
                out_row[..first].fill(0.0);
                out_row[last..].fill(0.0);
                let start = (first * s) as isize + offset;
                if s == 1 {
                    out_row[first..last].copy_from_slice(&src[start as usize..start as usize + last - first]);
                } else {
                    for (o, v) in out_row[first..last].iter_mut().zip(src[start as usize..].iter().step_by(s)) {
                        *o = *v;
                    }
                }
            }
        });
    }
}

impl ConvOp {
    /// The forward pass on CPU storages: input, kernel and optional bias.
    fn forward_cpu(
        &self,
        (s1, l1): (&CpuStorage, &Layout),
        (s2, l2): (&CpuStorage, &Layout),
        bias: Option<(&CpuStorage, &Layout)>,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let d = self.dims(l1, l2)?;
        let bias = bias.map(|(s, l)| super::contiguous_f32(s, l, "fast conv2d", "the bias")).transpose()?;
        if let Some(b) = bias
            && b.len() != d.c_out
        {
            candle_core::bail!("conv2d: {} bias values for {} output channels", b.len(), d.c_out)
        }
        let out = self.run(
            super::contiguous_f32(s1, l1, "fast conv2d", "the input")?,
            super::contiguous_f32(s2, l2, "fast conv2d", "the kernel")?,
            bias,
            d,
        );
        Ok((CpuStorage::F32(out), Shape::from((d.batch, d.c_out, d.out_h, d.out_w))))
    }

    /// Candle's conv2d backward: the input gradient by a transposed convolution, the kernel's
    /// by a convolution of the input with the output gradient.
    fn backward(&self, x: &Tensor, w: &Tensor, grad: &Tensor) -> candle_core::Result<(Tensor, Tensor)> {
        // The rows (columns) a strided convolution never reached come back as output padding,
        // per axis; Candle's transposed convolution takes one, so the larger is used and the
        // other axis cut back (Candle's own conv2d backward uses the rows' for both).
        let (_, _, h, wd) = x.dims4()?;
        let reach = |g: usize, k: usize| (g - 1) * self.stride + self.dilation * (k - 1) + 1 - 2 * self.padding;
        let out_padding = (h - reach(grad.dim(2)?, w.dim(2)?)).max(wd - reach(grad.dim(3)?, w.dim(3)?));
        let grad_x = grad
            .conv_transpose2d(w, self.padding, out_padding, self.stride, self.dilation)?
            .narrow(2, 0, h)?
            .narrow(3, 0, wd)?;
        let grad_w = x
            .transpose(0, 1)?
            .conv2d(&grad.transpose(0, 1)?, self.padding, self.dilation, self.stride, 1)?
            .transpose(0, 1)?;
        let (_, _, k0, k1) = w.dims4()?;
        let grad_w = grad_w.narrow(2, 0, k0)?.narrow(3, 0, k1)?;
        Ok((grad_x, grad_w))
    }
}

impl CustomOp2 for ConvOp {
    fn name(&self) -> &'static str {
        "artic3d-conv2d"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        self.forward_cpu((s1, l1), (s2, l2), None)
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let (gx, gw) = self.backward(x, w, grad)?;
        Ok((Some(gx), Some(gw)))
    }
}

impl CustomOp3 for ConvOp {
    fn name(&self) -> &'static str {
        "artic3d-conv2d-bias"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        self.forward_cpu((s1, l1), (s2, l2), Some((s3, l3)))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (gx, gw) = self.backward(x, w, grad)?;
        let gb = grad.sum((0, 2, 3))?;
        Ok((Some(gx), Some(gw), Some(gb)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn max_rel(a: &Tensor, b: &Tensor) -> f32 {
        let scale = b.abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap().max(1e-12);
        (a - b).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap() / scale
    }

    /// Every shape class the networks use: 3×3 padded (stride 1 and 2), unpadded stride 2,
    /// 1×1, dilation, odd sizes, bias and none, bands smaller than the image.
    #[test]
    fn fast_convolutions_equal_candles() {
        let dev = Device::Cpu;
        let cases = [
            (2, 5, 9, 11, 7, 3, 1, 1, 1, true),
            (1, 4, 10, 10, 6, 3, 2, 1, 1, true),
            (1, 4, 9, 9, 6, 3, 2, 0, 1, false),
            (2, 6, 8, 5, 3, 1, 1, 0, 1, true),
            (1, 3, 12, 12, 4, 3, 1, 2, 2, false),
            (1, 64, 70, 33, 8, 3, 1, 1, 1, true),
            (3, 16, 8, 8, 5, 3, 1, 1, 1, true),
            (2, 16, 16, 16, 5, 3, 2, 1, 1, false),
            // 2,304 × 100 unfolded values a row: bands of 9 rows.
            (1, 256, 100, 100, 4, 3, 1, 1, 1, true),
        ];
        for (b, ci, h, w, co, k, s, p, dil, bias) in cases {
            let x = Tensor::randn(0f32, 1.0, (b, ci, h, w), &dev).unwrap();
            let wt = Tensor::randn(0f32, 1.0, (co, ci, k, k), &dev).unwrap();
            let bt = bias.then(|| Tensor::randn(0f32, 1.0, co, &dev).unwrap());
            let conv = Conv2d::new(wt, bt, Conv2dConfig { padding: p, stride: s, dilation: dil, ..Default::default() });
            let fast = conv.forward(&x).unwrap();
            let reference = conv.forward_reference(&x).unwrap();
            assert_eq!(fast.dims(), reference.dims());
            let e = max_rel(&fast, &reference);
            assert!(e < 1e-5, "case {:?}: relative error {e}", (b, ci, h, w, co, k, s, p, dil, bias));
        }
    }

    #[test]
    fn gradients_are_candles() {
        let dev = Device::Cpu;
        let x = candle_core::Var::randn(0f32, 1.0, (2, 3, 7, 7), &dev).unwrap();
        let w = candle_core::Var::randn(0f32, 1.0, (4, 3, 3, 3), &dev).unwrap();
        let b = candle_core::Var::randn(0f32, 1.0, 4, &dev).unwrap();
        let target = Tensor::randn(0f32, 1.0, (2, 4, 4, 4), &dev).unwrap();
        let conv = Conv2d::new(
            w.as_tensor().clone(),
            Some(b.as_tensor().clone()),
            Conv2dConfig { padding: 1, stride: 2, ..Default::default() },
        );
        let grads = |y: Tensor| {
            let loss = (y * &target).unwrap().sum_all().unwrap();
            let g = loss.backward().unwrap();
            [x.as_tensor(), w.as_tensor(), b.as_tensor()].map(|t| g.get(t).unwrap().clone())
        };
        let fast = grads(conv.forward(x.as_tensor()).unwrap());
        let reference = grads(conv.forward_reference(x.as_tensor()).unwrap());
        for (f, r) in fast.iter().zip(&reference) {
            assert!(max_rel(f, r) < 1e-5);
        }
    }

    /// Odd width, even height, stride 2 (where Candle's own backward fails on the width):
    /// the input gradient against a central difference along a random direction (the loss is
    /// linear in the input, so the difference is exact up to rounding).
    #[test]
    fn input_gradient_of_a_strided_odd_sized_map_is_right() {
        let dev = Device::Cpu;
        let x = candle_core::Var::randn(0f64, 1.0, (1, 3, 8, 7), &dev).unwrap();
        let w = Tensor::randn(0f32, 1.0, (2, 3, 3, 3), &dev).unwrap();
        let conv = Conv2d::new(w, None, Conv2dConfig { padding: 1, stride: 2, ..Default::default() });
        let target = Tensor::randn(0f32, 1.0, (1, 2, 4, 4), &dev).unwrap();
        let loss = |x: &Tensor| {
            conv.forward(&x.to_dtype(DType::F32).unwrap()).unwrap().mul(&target).unwrap().sum_all().unwrap()
        };
        let g = loss(x.as_tensor()).backward().unwrap();
        let grad = g.get(x.as_tensor()).unwrap().to_dtype(DType::F64).unwrap();
        assert_eq!(grad.dims(), x.as_tensor().dims());
        let dir = Tensor::randn(0f64, 1.0, (1, 3, 8, 7), &dev).unwrap();
        let eps = 1e-2;
        let at = |s: f64| loss(&(x.as_tensor() + (&dir * s).unwrap()).unwrap()).to_scalar::<f32>().unwrap() as f64;
        let numeric = (at(eps) - at(-eps)) / (2.0 * eps);
        let analytic = (grad * &dir).unwrap().sum_all().unwrap().to_scalar::<f64>().unwrap();
        assert!((numeric - analytic).abs() < 1e-3 * analytic.abs().max(1.0), "{numeric} against {analytic}");
    }
}
