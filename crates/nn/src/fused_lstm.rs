//! A fused single-layer LSTM for burn's `flex` CPU backend, with a hand-written backward pass.
//!
//! The way fast frameworks run an LSTM: the input projection of all T steps is one GEMM
//! (`x W_ih + b`, done by the caller with an ordinary `Linear`), the recurrence runs one
//! `[B, H] x [H, 4H]` GEMM per step with the four gates fused, and the backward pass is
//! back-propagation through time written out by hand (one GEMM per step for the hidden
//! gradient and one GEMM over all steps for the recurrent weight gradient) instead of an
//! autodiff graph of some fifteen small operations per step.
//!
//! Gate order in the 4H axis: input i, forget f, cell candidate g, output o (PyTorch's order).
//! The state starts at zero for every sequence.

use std::sync::Arc;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Autodiff, Dispatch, Flex, TensorMetadata};
use burn::prelude::*;
use burn::tensor::TensorData;

use crate::simd::on_widest_simd;

/// Backend operation: the LSTM recurrence over gate pre-activations.
#[backend_extension(Flex, Autodiff)]
pub trait LstmBackend: burn::backend::Backend {
    /// Hidden states `[B, T, H]` from input pre-activations `xw` `[B, T, 4H]` (input
    /// projection plus bias) and recurrent weights `w_hh` `[H, 4H]`.
    fn lstm_recurrence(xw: FloatTensor<Self>, w_hh: FloatTensor<Self>) -> FloatTensor<Self>;
}

/// Hidden states `[B, T, H]` of the recurrence (differentiable on an autodiff device).
pub fn lstm_recurrence(xw: Tensor<3>, w_hh: Tensor<2>) -> Tensor<3> {
    Tensor::from_dispatch(Dispatch::lstm_recurrence(
        xw.into_dispatch(),
        w_hh.into_dispatch(),
    ))
}

/// The recurrence on any backend: the fused kernel on `flex`, else
/// [`lstm_recurrence_stepwise`] (a GPU runs burn's own kernels).
pub fn lstm_recurrence_on_any_backend(xw: Tensor<3>, w_hh: Tensor<2>) -> Tensor<3> {
    if crate::device::is_flex(&xw.device()) {
        lstm_recurrence(xw, w_hh)
    } else {
        lstm_recurrence_stepwise(xw, w_hh)
    }
}

/// The same recurrence from ordinary burn operations, one time step at a time (any
/// backend, differentiable by burn's autodiff; the reference the fused kernel is tested
/// against).
pub fn lstm_recurrence_stepwise(xw: Tensor<3>, w_hh: Tensor<2>) -> Tensor<3> {
    let [b, t, g4] = xw.dims();
    let h = g4 / 4;
    let device = xw.device();
    let mut hs = Tensor::<2>::zeros([b, h], &device);
    let mut cs = Tensor::<2>::zeros([b, h], &device);
    let mut out = Vec::with_capacity(t);
    for k in 0..t {
        let g = xw.clone().narrow(1, k, 1).reshape([b, g4]) + hs.matmul(w_hh.clone());
        let i = burn::tensor::activation::sigmoid(g.clone().narrow(1, 0, h));
        let f = burn::tensor::activation::sigmoid(g.clone().narrow(1, h, h));
        let c_hat = g.clone().narrow(1, 2 * h, h).tanh();
        let o = burn::tensor::activation::sigmoid(g.narrow(1, 3 * h, h));
        cs = f * cs + i * c_hat;
        hs = o * cs.clone().tanh();
        out.push(hs.clone().unsqueeze_dim::<3>(1));
    }
    Tensor::cat(out, 1)
}

/// The float32 elements of a `flex` tensor, row-major.
pub(crate) fn to_vec(t: FlexTensor) -> Vec<f32> {
    t.into_data()
        .try_into_vec::<f32>()
        .expect("the fused kernels run in float32")
}

/// The element-wise sum of equal-length partial results, added in the order given (so that a
/// sum over parallel tasks does not depend on which thread finished first).
pub(crate) fn sum_in_order(parts: impl IntoIterator<Item = Vec<f32>>, len: usize) -> Vec<f32> {
    let mut sum = vec![0.0f32; len];
    for part in parts {
        sum.iter_mut().zip(part).for_each(|(s, p)| *s += p);
    }
    sum
}

/// A `flex` tensor of `shape` from its row-major float32 elements.
pub(crate) fn from_vec<const D: usize>(v: Vec<f32>, shape: [usize; D]) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(v, shape))
}

/// Sizes of one call.
#[derive(Debug, Clone, Copy)]
struct Dims {
    b: usize,
    t: usize,
    h: usize,
}

impl Dims {
    fn of(xw: &FlexTensor, w_hh: &FlexTensor) -> Self {
        let s = xw.shape();
        let w = w_hh.shape();
        assert!(
            s.num_dims() == 3 && w.num_dims() == 2 && w[1] == 4 * w[0] && s[2] == w[1],
            "lstm_recurrence: xw [B, T, 4H] and w_hh [H, 4H] expected, got {s:?} and {w:?}"
        );
        Self {
            b: s[0],
            t: s[1],
            h: w[0],
        }
    }
}

/// Whether every element of a `rows` x `cols` (both at least 1) view starting at `start`
/// with row and column strides `rs`, `cs` (negative for a flipped view) lies in a buffer of
/// `len` elements: the bounds check of every GEMM call here.
pub(crate) fn view_fits(
    len: usize,
    start: usize,
    rows: usize,
    cols: usize,
    rs: isize,
    cs: isize,
) -> bool {
    let (dr, dc) = ((rows as isize - 1) * rs, (cols as isize - 1) * cs);
    let first = start as isize + dr.min(0) + dc.min(0);
    let last = start as isize + dr.max(0) + dc.max(0);
    first >= 0 && last < len as isize
}

/// `dst (m x n) = [dst +] lhs (m x k) rhs (k x n)`, all given by row and column strides.
#[allow(clippy::too_many_arguments)]
fn gemm_f32(
    m: usize,
    n: usize,
    k: usize,
    dst: &mut [f32],
    (dst_rs, dst_cs): (usize, usize),
    accumulate: bool,
    lhs: &[f32],
    (lhs_rs, lhs_cs): (usize, usize),
    rhs: &[f32],
    (rhs_rs, rhs_cs): (usize, usize),
) {
    if m == 0 || n == 0 {
        return;
    }
    let fits = |len: usize, rows: usize, cols: usize, rs: usize, cs: usize| {
        view_fits(len, 0, rows, cols, rs as isize, cs as isize)
    };
    assert!(fits(dst.len(), m, n, dst_rs, dst_cs));
    assert!(k == 0 || fits(lhs.len(), m, k, lhs_rs, lhs_cs));
    assert!(k == 0 || fits(rhs.len(), k, n, rhs_rs, rhs_cs));
    // the callers run in parallel over batch chunks already
    let parallelism = gemm::Parallelism::None;
    // SAFETY: the asserts above keep every access inside the three slices, and `dst` is
    // borrowed mutably, so it aliases neither input.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            dst_cs as isize,
            dst_rs as isize,
            accumulate,
            lhs.as_ptr(),
            lhs_cs as isize,
            lhs_rs as isize,
            rhs.as_ptr(),
            rhs_cs as isize,
            rhs_rs as isize,
            1.0f32,
            1.0f32,
            false,
            false,
            false,
            parallelism,
        );
    }
}

/// tanh(x) as Eigen's rational approximation (a degree-13/6 ratio of odd/even polynomials,
/// exact to a few float32 ulps): unlike libm's `tanhf` it is branch-free, inlines and
/// vectorizes, and the LSTM's gates spent 10-20 % of a step in `tanhf`. (Plain products, no
/// `mul_add`: without the FMA target feature that is a libm call.)
#[inline(always)]
fn tanh(x: f32) -> f32 {
    // the ratio is fitted on [-7.9, 7.9]; beyond, tanh is 1 to float32 precision
    let x = x.clamp(-7.905_311, 7.905_311);
    let x2 = x * x;
    let p = -2.760_768_5e-16f32;
    let p = p * x2 + 2.000_188e-13;
    let p = p * x2 - 8.604_672e-11;
    let p = p * x2 + 5.122_297e-8;
    let p = p * x2 + 1.485_722_4e-5;
    let p = p * x2 + 6.372_619_3e-4;
    let p = p * x2 + 4.893_524_6e-3;
    let q = 1.198_258_4e-6f32;
    let q = q * x2 + 1.185_347e-4;
    let q = q * x2 + 2.268_434_6e-3;
    let q = q * x2 + 4.893_525e-3;
    x * p / q
}

/// The logistic function through [`tanh`]: sigmoid(x) = (1 + tanh(x / 2)) / 2.
#[inline(always)]
fn sigmoid(x: f32) -> f32 {
    0.5 + 0.5 * tanh(0.5 * x)
}

/// Batch rows per parallel task: the recurrence of each chunk runs on its own thread, with
/// its own per-step GEMMs, and its results do not depend on the number of threads.
pub(crate) const ROWS_PER_CHUNK: usize = 32;

/// What the backward pass needs from the forward pass of one batch chunk (time-major).
#[derive(Debug)]
struct ChunkSaved {
    /// Rows in the chunk.
    rows: usize,
    /// Gate activations [i, f, g, o] per step: `[T, rows, 4H]`.
    acts: Vec<f32>,
    /// Cell states: `[T, rows, H]`.
    cells: Vec<f32>,
    /// Hidden states: `[T, rows, H]`.
    hidden: Vec<f32>,
}

/// What the backward pass needs from the forward pass.
#[derive(Debug)]
struct Saved {
    dims: Dims,
    /// One entry per chunk of [`ROWS_PER_CHUNK`] batch rows, in batch order.
    chunks: Vec<ChunkSaved>,
    /// The recurrent weights transposed, W_hh^T `[4H, H]` row-major: the backward pass's
    /// per-step product then reads them contiguously.
    w_hh_t: Vec<f32>,
}

/// The forward recurrence; returns the batch-major hidden states and, when asked, the saved
/// activations. Chunks of batch rows run in parallel.
fn forward(mut xw: Vec<f32>, w: &[f32], d: Dims, save: bool) -> (Vec<f32>, Option<Saved>) {
    use rayon::prelude::*;
    let Dims { b, t, h } = d;
    let mut out = vec![0.0f32; b * t * h];
    let chunks: Vec<Option<ChunkSaved>> = out
        .par_chunks_mut((ROWS_PER_CHUNK * t * h).max(1))
        .zip(xw.par_chunks_mut((ROWS_PER_CHUNK * t * 4 * h).max(1)))
        .map(|(out, xw)| forward_chunk(xw, w, t, h, out, save))
        .collect();
    let saved = save.then(|| Saved {
        dims: d,
        chunks: chunks.into_iter().flatten().collect(),
        w_hh_t: (0..4 * h * h).map(|i| w[(i % h) * 4 * h + i / h]).collect(),
    });
    (out, saved)
}

on_widest_simd! {
    /// The recurrence of one chunk of batch rows: `xw` `[rows, T, 4H]` in (each step's gate
    /// pre-activations are completed and activated in place: no copy per step), hidden
    /// states `[rows, T, H]` written to `out`.
    fn forward_chunk(
        xw: &mut [f32],
        w: &[f32],
        t: usize,
        h: usize,
        out: &mut [f32],
        save: bool,
    ) -> Option<ChunkSaved> {
        let g4 = 4 * h;
        let b = out.len() / (t * h);
        let mut h_prev = vec![0.0f32; b * h];
        let mut c_prev = vec![0.0f32; b * h];
        let (mut acts, mut cells, mut hidden) = if save {
            (
                Vec::with_capacity(t * b * g4),
                Vec::with_capacity(t * b * h),
                Vec::with_capacity(t * b * h),
            )
        } else {
            (Vec::new(), Vec::new(), Vec::new())
        };
        for step in 0..t {
            // the step's rows of xw, T 4H apart: xw += h_{t-1} W_hh
            gemm_f32(
                b,
                g4,
                h,
                &mut xw[step * g4..],
                (t * g4, 1),
                true,
                &h_prev,
                (h, 1),
                w,
                (g4, 1),
            );
            for bi in 0..b {
                let g = &mut xw[(bi * t + step) * g4..][..g4];
                for j in 0..h {
                    let i = sigmoid(g[j]);
                    let f = sigmoid(g[h + j]);
                    let c_hat = tanh(g[2 * h + j]);
                    let o = sigmoid(g[3 * h + j]);
                    let c = f * c_prev[bi * h + j] + i * c_hat;
                    let hv = o * tanh(c);
                    c_prev[bi * h + j] = c;
                    h_prev[bi * h + j] = hv;
                    out[(bi * t + step) * h + j] = hv;
                    g[j] = i;
                    g[h + j] = f;
                    g[2 * h + j] = c_hat;
                    g[3 * h + j] = o;
                }
                if save {
                    acts.extend_from_slice(g);
                }
            }
            if save {
                cells.extend_from_slice(&c_prev);
                hidden.extend_from_slice(&h_prev);
            }
        }
        save.then_some(ChunkSaved {
            rows: b,
            acts,
            cells,
            hidden,
        })
    }
}

/// Back-propagation through time: gradients of the pre-activations `[B, T, 4H]` and of the
/// recurrent weights `[H, 4H]` from the gradient of the hidden states `[B, T, H]`. Chunks of
/// batch rows run in parallel; their weight gradients are summed in batch order.
fn backward(s: &Saved, dh_out: &[f32]) -> (Vec<f32>, Vec<f32>) {
    use rayon::prelude::*;
    let Dims { b, t, h } = s.dims;
    let g4 = 4 * h;
    let mut dxw = vec![0.0f32; b * t * g4];
    let dws: Vec<Vec<f32>> = dxw
        .par_chunks_mut((ROWS_PER_CHUNK * t * g4).max(1))
        .zip(dh_out.par_chunks((ROWS_PER_CHUNK * t * h).max(1)))
        .zip(s.chunks.par_iter())
        .map(|((dxw, dh), saved)| backward_chunk(saved, &s.w_hh_t, t, h, dh, dxw))
        .collect();
    (dxw, sum_in_order(dws, h * g4))
}

on_widest_simd! {
    /// Back-propagation through time for one chunk: `dh_out` `[rows, T, H]` in, pre-activation
    /// gradients `[rows, T, 4H]` written to `dxw`; returns the chunk's `[H, 4H]` weight gradient.
    fn backward_chunk(
        s: &ChunkSaved,
        w_hh_t: &[f32],
        t: usize,
        h: usize,
        dh_out: &[f32],
        dxw: &mut [f32],
    ) -> Vec<f32> {
        let b = s.rows;
        let g4 = 4 * h;
        let mut dgates = vec![0.0f32; t * b * g4]; // time-major
        let mut dh_next = vec![0.0f32; b * h];
        let mut dc_next = vec![0.0f32; b * h];
        let zeros = vec![0.0f32; h]; // the cell state before the first step
        for step in (0..t).rev() {
            let acts = &s.acts[step * b * g4..(step + 1) * b * g4];
            let cells = &s.cells[step * b * h..(step + 1) * b * h];
            let dg = &mut dgates[step * b * g4..(step + 1) * b * g4];
            for bi in 0..b {
                // slices of exactly H elements, so that the loop has no bounds checks and vectorizes
                let a = &acts[bi * g4..(bi + 1) * g4];
                let (a_i, a_f, a_g, a_o) = (&a[..h], &a[h..2 * h], &a[2 * h..3 * h], &a[3 * h..]);
                let c = &cells[bi * h..(bi + 1) * h];
                let c_prev = if step > 0 {
                    &s.cells[(step - 1) * b * h + bi * h..][..h]
                } else {
                    &zeros[..]
                };
                let dh_o = &dh_out[(bi * t + step) * h..][..h];
                let dh_n = &dh_next[bi * h..(bi + 1) * h];
                let dc_n = &mut dc_next[bi * h..(bi + 1) * h];
                let (d_i, rest) = dg[bi * g4..(bi + 1) * g4].split_at_mut(h);
                let (d_f, rest) = rest.split_at_mut(h);
                let (d_g, d_o) = rest.split_at_mut(h);
                for j in 0..h {
                    let (i, f, c_hat, o) = (a_i[j], a_f[j], a_g[j], a_o[j]);
                    let dh = dh_o[j] + dh_n[j];
                    let tc = tanh(c[j]);
                    let dc = dc_n[j] + dh * o * (1.0 - tc * tc);
                    dc_n[j] = dc * f;
                    d_i[j] = dc * c_hat * i * (1.0 - i);
                    d_f[j] = dc * c_prev[j] * f * (1.0 - f);
                    d_g[j] = dc * i * (1.0 - c_hat * c_hat);
                    d_o[j] = dh * tc * o * (1.0 - o);
                }
            }
            // dh_{t-1} = dG_t W_hh^T: [B, 4H] x [4H, H]
            gemm_f32(
                b,
                h,
                g4,
                &mut dh_next,
                (h, 1),
                false,
                dg,
                (g4, 1),
                w_hh_t,
                (h, 1),
            );
        }
        // dW_hh = sum_t h_{t-1}^T dG_t: [H, (T-1) B] x [(T-1) B, 4H] (h_{-1} = 0 adds nothing)
        let mut dw = vec![0.0f32; h * g4];
        if t > 1 {
            let rows = (t - 1) * b;
            gemm_f32(
                h,
                g4,
                rows,
                &mut dw,
                (g4, 1),
                false,
                &s.hidden[..rows * h],
                (1, h),
                &dgates[b * g4..],
                (g4, 1),
            );
        }
        // batch-major pre-activation gradients
        for step in 0..t {
            for bi in 0..b {
                let src = (step * b + bi) * g4;
                let dst = (bi * t + step) * g4;
                dxw[dst..dst + g4].copy_from_slice(&dgates[src..src + g4]);
            }
        }
        dw
    }
}

impl LstmBackend for Flex {
    fn lstm_recurrence(xw: FloatTensor<Self>, w_hh: FloatTensor<Self>) -> FloatTensor<Self> {
        let d = Dims::of(&xw, &w_hh);
        let (out, _) = forward(to_vec(xw), &to_vec(w_hh), d, false);
        from_vec(out, [d.b, d.t, d.h])
    }
}

/// The backward step registered in the autodiff graph.
#[derive(Debug)]
struct LstmRecurrenceBackward;

impl Backward<Flex, 2> for LstmRecurrenceBackward {
    type State = Arc<Saved>;

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_xw, node_w] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        let saved = ops.state;
        let (dxw, dw) = backward(&saved, &to_vec(grad));
        let d = saved.dims;
        if let Some(node) = node_xw {
            grads.register::<Flex>(node.id, from_vec(dxw, [d.b, d.t, 4 * d.h]));
        }
        if let Some(node) = node_w {
            grads.register::<Flex>(node.id, from_vec(dw, [d.h, 4 * d.h]));
        }
    }
}

impl<C: CheckpointStrategy> LstmBackend for Autodiff<Flex, C> {
    fn lstm_recurrence(xw: FloatTensor<Self>, w_hh: FloatTensor<Self>) -> FloatTensor<Self> {
        let (xw_p, xw_node) = xw.into_parts();
        let (w_p, w_node) = w_hh.into_parts();
        let d = Dims::of(&xw_p, &w_p);
        match LstmRecurrenceBackward
            .prepare::<C>([xw_node, w_node])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let (out, saved) = forward(to_vec(xw_p), &to_vec(w_p), d, true);
                let saved = Arc::new(saved.expect("saved when asked"));
                prep.finish(saved, from_vec(out, [d.b, d.t, d.h]))
            }
            OpsKind::UnTracked(prep) => {
                let (out, _) = forward(to_vec(xw_p), &to_vec(w_p), d, false);
                prep.finish(from_vec(out, [d.b, d.t, d.h]))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inputs(device: &Device) -> (Tensor<3>, Tensor<2>) {
        let (b, t, h) = (37, 7, 5); // two batch chunks, the second partial
        let xw = Tensor::<1>::from_floats(
            (0..b * t * 4 * h)
                .map(|k| ((k as f32) * 0.37).sin())
                .collect::<Vec<_>>()
                .as_slice(),
            device,
        )
        .reshape([b, t, 4 * h]);
        let w = Tensor::<1>::from_floats(
            (0..h * 4 * h)
                .map(|k| ((k as f32) * 0.11).cos() * 0.5)
                .collect::<Vec<_>>()
                .as_slice(),
            device,
        )
        .reshape([h, 4 * h]);
        (xw, w)
    }

    fn max_diff<const D: usize>(a: Tensor<D>, b: Tensor<D>) -> f32 {
        (a - b).abs().max().into_scalar::<f32>()
    }

    #[test]
    fn rational_tanh_and_sigmoid_match_libm() {
        let (mut e_tanh, mut e_sig) = (0.0f32, 0.0f32);
        for k in -200_000..=200_000 {
            let x = k as f32 * 1e-4; // -20 ..= 20
            e_tanh = e_tanh.max((tanh(x) - x.tanh()).abs());
            e_sig = e_sig.max((sigmoid(x) - 1.0 / (1.0 + (-x).exp())).abs());
        }
        assert!(e_tanh < 1e-6, "tanh off by {e_tanh}");
        assert!(e_sig < 1e-6, "sigmoid off by {e_sig}");
        assert_eq!(tanh(0.0), 0.0);
        assert!(tanh(f32::INFINITY) <= 1.0 && tanh(f32::NEG_INFINITY) >= -1.0);
        assert!(tanh(f32::NAN).is_nan());
    }

    #[test]
    fn forward_equals_the_step_by_step_reference() {
        let device = Device::flex();
        let (xw, w) = inputs(&device);
        let diff = max_diff(
            lstm_recurrence(xw.clone(), w.clone()),
            lstm_recurrence_stepwise(xw, w),
        );
        assert!(diff < 1e-5, "forward differs by {diff}");
    }

    #[test]
    fn gradients_equal_autodiff_of_the_reference() {
        let device = Device::flex().autodiff();
        let (xw, w) = inputs(&device);
        let weights = |o: Tensor<3>| {
            let [b, t, h] = o.dims();
            let c = Tensor::<1>::from_floats(
                (0..b * t * h)
                    .map(|k| ((k as f32) * 0.7).sin())
                    .collect::<Vec<_>>()
                    .as_slice(),
                &o.device(),
            )
            .reshape([b, t, h]);
            (o * c).sum()
        };
        let (xw1, w1) = (xw.clone().require_grad(), w.clone().require_grad());
        let g1 = weights(lstm_recurrence(xw1.clone(), w1.clone())).backward();
        let (xw2, w2) = (xw.require_grad(), w.require_grad());
        let g2 = weights(lstm_recurrence_stepwise(xw2.clone(), w2.clone())).backward();
        let d_xw = max_diff(xw1.grad(&g1).unwrap(), xw2.grad(&g2).unwrap());
        let d_w = max_diff(w1.grad(&g1).unwrap(), w2.grad(&g2).unwrap());
        assert!(d_xw < 1e-5, "d xw differs by {d_xw}");
        assert!(d_w < 1e-5, "d w_hh differs by {d_w}");
    }
}
