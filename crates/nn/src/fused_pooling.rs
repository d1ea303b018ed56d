//! The anchor encoder's first layer and the weighted sum over anchors as one fused CPU kernel
//! for burn's `flex` backend, with a hand-written backward pass.
//!
//! `pooled[n] = sum_a w[n, a] relu(x[n, a] W + b)`, for x `[N, A, I]`, w `[N, A]`, W `[I, H]`,
//! b `[H]` (N = B T rows, I = 6 inputs, H = 128). Through burn's operations this
//! materializes `[N, A, H]` tensors (39 MB at batch 64, T 200, 6 anchors) about ten times
//! per training step (product, bias, ReLU, weighting, sum and their gradients), which took
//! about a quarter of a step. The kernel computes one anchor's H activations at a time into
//! a small buffer, and recomputes them in the backward pass instead of saving them (I = 6,
//! so that is cheap).

use std::sync::Arc;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Autodiff, Dispatch, Flex, TensorMetadata};
use burn::prelude::*;
use rayon::prelude::*;

use crate::fused_lstm::{from_vec, sum_in_order, to_vec};
use crate::simd::on_widest_simd;

/// Backend operation: the ReLU layer of every anchor, weighted and summed over anchors.
#[backend_extension(Flex, Autodiff)]
pub trait AnchorPoolingBackend: burn::backend::Backend {
    /// `sum_a w[n, a] relu(x[n, a] W + b)`: x `[N, A, I]`, w `[N, A]`, W `[I, H]`, b `[H]`
    /// -> `[N, H]`.
    fn relu_weighted_sum(
        x: FloatTensor<Self>,
        w: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
    ) -> FloatTensor<Self>;
}

/// `sum_a w[n, a] relu(x[n, a] W + b)` (differentiable on an autodiff device): the fused
/// kernel on `flex`, burn's operations elsewhere.
pub fn relu_weighted_sum(
    x: Tensor<3>,
    w: Tensor<2>,
    weight: Tensor<2>,
    bias: Tensor<1>,
) -> Tensor<2> {
    if crate::device::is_flex(&x.device()) {
        Tensor::from_dispatch(Dispatch::relu_weighted_sum(
            x.into_dispatch(),
            w.into_dispatch(),
            weight.into_dispatch(),
            bias.into_dispatch(),
        ))
    } else {
        relu_weighted_sum_reference(x, w, weight, bias)
    }
}

/// The same function from burn's operations (any backend; the reference the kernel is tested
/// against).
pub fn relu_weighted_sum_reference(
    x: Tensor<3>,
    w: Tensor<2>,
    weight: Tensor<2>,
    bias: Tensor<1>,
) -> Tensor<2> {
    let [n, a, i] = x.dims();
    let h = weight.dims()[1];
    let r =
        burn::tensor::activation::relu(x.reshape([n * a, i]).matmul(weight) + bias.reshape([1, h]))
            .reshape([n, a, h]);
    (r * w.unsqueeze_dim::<3>(2)).sum_dim(1).reshape([n, h])
}

/// Rows of N per parallel task (fixed, so that the summed weight gradient does not depend on
/// the number of threads).
const ROWS_PER_TASK: usize = 256;

/// Sizes of one call.
#[derive(Debug, Clone, Copy)]
struct Dims {
    /// Rows N.
    n: usize,
    /// Anchors A.
    a: usize,
    /// Inputs per anchor I.
    i: usize,
    /// Hidden units H.
    h: usize,
}

impl Dims {
    fn of(x: &FlexTensor, w: &FlexTensor, weight: &FlexTensor, bias: &FlexTensor) -> Self {
        let (sx, sw, sm, sb) = (x.shape(), w.shape(), weight.shape(), bias.shape());
        assert!(
            sx.num_dims() == 3
                && sw.num_dims() == 2
                && sm.num_dims() == 2
                && sb.num_dims() == 1
                && sw[0] == sx[0]
                && sw[1] == sx[1]
                && sm[0] == sx[2]
                && sb[0] == sm[1],
            "relu_weighted_sum: x [N, A, I], w [N, A], W [I, H], b [H] expected, got {sx:?}, \
             {sw:?}, {sm:?}, {sb:?}"
        );
        Self {
            n: sx[0],
            a: sx[1],
            i: sx[2],
            h: sm[1],
        }
    }
}

/// The operands, kept for the backward pass.
#[derive(Debug)]
struct Operands {
    dims: Dims,
    x: Vec<f32>,
    w: Vec<f32>,
    weight: Vec<f32>,
    bias: Vec<f32>,
}

impl Operands {
    fn rows(&self) -> usize {
        self.dims.n
    }

    /// `pre = x_row W + b` for one anchor's inputs `x_row` `[I]`.
    #[inline(always)]
    fn pre_activation(&self, x_row: &[f32], pre: &mut [f32]) {
        let h = self.dims.h;
        pre.copy_from_slice(&self.bias);
        for (k, &xk) in x_row.iter().enumerate() {
            let w_k = &self.weight[k * h..(k + 1) * h];
            pre.iter_mut().zip(w_k).for_each(|(p, &wk)| *p += xk * wk);
        }
    }
}

/// The forward pass: `[N, H]`.
fn forward(o: &Operands) -> Vec<f32> {
    let mut pooled = vec![0.0f32; o.rows() * o.dims.h];
    pooled
        .par_chunks_mut((ROWS_PER_TASK * o.dims.h).max(1))
        .enumerate()
        .for_each(|(task, out)| forward_task(o, task * ROWS_PER_TASK, out));
    pooled
}

on_widest_simd! {
    /// The forward pass of the rows from `first` on, into `out` `[rows, H]`.
    fn forward_task(o: &Operands, first: usize, out: &mut [f32]) -> () {
        let Dims { a, i, h, .. } = o.dims;
        let mut pre = vec![0.0f32; h];
        for (r, out_row) in out.chunks_mut(h).enumerate() {
            let n = first + r;
            for anchor in 0..a {
                let wa = o.w[n * a + anchor];
                if wa == 0.0 {
                    continue; // adds exactly nothing
                }
                let row = (n * a + anchor) * i;
                o.pre_activation(&o.x[row..row + i], &mut pre);
                out_row
                    .iter_mut()
                    .zip(&pre)
                    .for_each(|(y, &p)| *y += wa * p.max(0.0));
            }
        }
    }
}

/// `sum_j a_j b_j` over 16 partial sums: a float sum in order does not vectorize, this does
/// (and its order is fixed, so it is deterministic).
#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    const LANES: usize = 16;
    let (ca, cb) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let tail: f32 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    let mut lanes = [0.0f32; LANES];
    for (x, y) in ca.zip(cb) {
        for l in 0..LANES {
            lanes[l] += x[l] * y[l];
        }
    }
    lanes.iter().sum::<f32>() + tail
}

/// The gradients of all four operands.
struct Grads {
    dx: Vec<f32>,
    dw: Vec<f32>,
    d_weight: Vec<f32>,
    d_bias: Vec<f32>,
}

/// The backward pass from the gradient of the output `[N, H]`.
fn backward(o: &Operands, grad: &[f32]) -> Grads {
    let Dims { a, i, h, .. } = o.dims;
    let mut dx = vec![0.0f32; o.rows() * a * i];
    let mut dw = vec![0.0f32; o.rows() * a];
    // (with A I = 0, which no model has, there are no tasks and the gradients stay zero)
    let (d_weights, d_biases): (Vec<Vec<f32>>, Vec<Vec<f32>>) = dx
        .par_chunks_mut((ROWS_PER_TASK * a * i).max(1))
        .zip(dw.par_chunks_mut((ROWS_PER_TASK * a).max(1)))
        .enumerate()
        .map(|(task, (dx, dw))| backward_task(o, grad, task * ROWS_PER_TASK, dx, dw))
        .unzip();
    Grads {
        dx,
        dw,
        d_weight: sum_in_order(d_weights, i * h),
        d_bias: sum_in_order(d_biases, h),
    }
}

on_widest_simd! {
    /// The backward pass of the rows from `first` on: their dx `[rows, A, I]` and dw
    /// `[rows, A]` written in place, their shares of dW `[I, H]` and db `[H]` returned.
    fn backward_task(
        o: &Operands,
        grad: &[f32],
        first: usize,
        dx: &mut [f32],
        dw: &mut [f32],
    ) -> (Vec<f32>, Vec<f32>) {
        let Dims { a, i, h, .. } = o.dims;
        let mut d_weight = vec![0.0f32; i * h];
        let mut d_bias = vec![0.0f32; h];
        let mut act = vec![0.0f32; h];
        let mut d_pre = vec![0.0f32; h];
        for r in 0..dw.len() / a {
            let n = first + r;
            let g = &grad[n * h..(n + 1) * h];
            for anchor in 0..a {
                let row = (n * a + anchor) * i;
                let x_row = &o.x[row..row + i];
                let wa = o.w[n * a + anchor];
                o.pre_activation(x_row, &mut act);
                act.iter_mut().for_each(|p| *p = p.max(0.0)); // relu
                dw[r * a + anchor] = dot(g, &act);
                for ((dp, &p), &gj) in d_pre.iter_mut().zip(&act).zip(g) {
                    *dp = if p > 0.0 { wa * gj } else { 0.0 };
                }
                d_bias.iter_mut().zip(&d_pre).for_each(|(d, &dp)| *d += dp);
                for (k, &xk) in x_row.iter().enumerate() {
                    let dw_k = &mut d_weight[k * h..(k + 1) * h];
                    dw_k.iter_mut()
                        .zip(&d_pre)
                        .for_each(|(d, &dp)| *d += xk * dp);
                    dx[(r * a + anchor) * i + k] = dot(&d_pre, &o.weight[k * h..(k + 1) * h]);
                }
            }
        }
        (d_weight, d_bias)
    }
}

fn operands(x: FlexTensor, w: FlexTensor, weight: FlexTensor, bias: FlexTensor) -> Operands {
    Operands {
        dims: Dims::of(&x, &w, &weight, &bias),
        x: to_vec(x),
        w: to_vec(w),
        weight: to_vec(weight),
        bias: to_vec(bias),
    }
}

/// The forward pass as a `[N, H]` tensor.
fn pooled_tensor(o: &Operands) -> FlexTensor {
    from_vec(forward(o), [o.rows(), o.dims.h])
}

impl AnchorPoolingBackend for Flex {
    fn relu_weighted_sum(
        x: FloatTensor<Self>,
        w: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        pooled_tensor(&operands(x, w, weight, bias))
    }
}

/// The backward step registered in the autodiff graph.
#[derive(Debug)]
struct ReluWeightedSumBackward;

impl Backward<Flex, 4> for ReluWeightedSumBackward {
    type State = Arc<Operands>;

    fn backward(self, ops: Ops<Self::State, 4>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x, node_w, node_weight, node_bias] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        let o = ops.state;
        let g = backward(&o, &to_vec(grad));
        let Dims { a, i, h, .. } = o.dims;
        let n = o.rows();
        if let Some(node) = node_x {
            grads.register::<Flex>(node.id, from_vec(g.dx, [n, a, i]));
        }
        if let Some(node) = node_w {
            grads.register::<Flex>(node.id, from_vec(g.dw, [n, a]));
        }
        if let Some(node) = node_weight {
            grads.register::<Flex>(node.id, from_vec(g.d_weight, [i, h]));
        }
        if let Some(node) = node_bias {
            grads.register::<Flex>(node.id, from_vec(g.d_bias, [h]));
        }
    }
}

impl<C: CheckpointStrategy> AnchorPoolingBackend for Autodiff<Flex, C> {
    fn relu_weighted_sum(
        x: FloatTensor<Self>,
        w: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let (x_p, x_node) = x.into_parts();
        let (w_p, w_node) = w.into_parts();
        let (m_p, m_node) = weight.into_parts();
        let (b_p, b_node) = bias.into_parts();
        let o = operands(x_p, w_p, m_p, b_p);
        let out = pooled_tensor(&o);
        match ReluWeightedSumBackward
            .prepare::<C>([x_node, w_node, m_node, b_node])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish(Arc::new(o), out),
            OpsKind::UnTracked(prep) => prep.finish(out),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Operands with some zero weights and some negative pre-activations.
    fn inputs(device: &Device) -> (Tensor<3>, Tensor<2>, Tensor<2>, Tensor<1>) {
        let (n, a, i, h) = (300, 4, 5, 7); // N spans two tasks
        let wave =
            |len: usize, f: f32| (0..len).map(|k| ((k as f32) * f).sin()).collect::<Vec<_>>();
        let x =
            Tensor::<1>::from_floats(wave(n * a * i, 0.37).as_slice(), device).reshape([n, a, i]);
        let w = Tensor::<1>::from_floats(
            wave(n * a, 0.13)
                .into_iter()
                .map(|v| v.max(0.0))
                .collect::<Vec<_>>()
                .as_slice(),
            device,
        )
        .reshape([n, a]);
        let weight = Tensor::<1>::from_floats(wave(i * h, 0.71).as_slice(), device).reshape([i, h]);
        let bias = Tensor::<1>::from_floats(wave(h, 1.3).as_slice(), device);
        (x, w, weight, bias)
    }

    fn max_diff<const D: usize>(a: Tensor<D>, b: Tensor<D>) -> f32 {
        (a - b).abs().max().into_scalar::<f32>()
    }

    #[test]
    fn forward_equals_burn_operations() {
        let device = Device::flex();
        let (x, w, m, b) = inputs(&device);
        let fused = relu_weighted_sum(x.clone(), w.clone(), m.clone(), b.clone());
        let diff = max_diff(fused, relu_weighted_sum_reference(x, w, m, b));
        assert!(diff < 1e-5, "forward differs by {diff}");
    }

    #[test]
    fn gradients_equal_autodiff_of_burn_operations() {
        let device = Device::flex().autodiff();
        let (x, w, m, b) = inputs(&device);
        let loss = |y: Tensor<2>| {
            let [n, h] = y.dims();
            let c = Tensor::<1>::from_floats(
                (0..n * h)
                    .map(|k| ((k as f32) * 0.29).cos())
                    .collect::<Vec<_>>()
                    .as_slice(),
                &y.device(),
            )
            .reshape([n, h]);
            (y * c).sum()
        };
        let leaves = || {
            (
                x.clone().require_grad(),
                w.clone().require_grad(),
                m.clone().require_grad(),
                b.clone().require_grad(),
            )
        };
        let (x1, w1, m1, b1) = leaves();
        let g1 = loss(relu_weighted_sum(
            x1.clone(),
            w1.clone(),
            m1.clone(),
            b1.clone(),
        ))
        .backward();
        let (x2, w2, m2, b2) = leaves();
        let g2 = loss(relu_weighted_sum_reference(
            x2.clone(),
            w2.clone(),
            m2.clone(),
            b2.clone(),
        ))
        .backward();
        let pairs = [
            ("x", max_diff(x1.grad(&g1).unwrap(), x2.grad(&g2).unwrap())),
            ("w", max_diff(w1.grad(&g1).unwrap(), w2.grad(&g2).unwrap())),
            ("W", max_diff(m1.grad(&g1).unwrap(), m2.grad(&g2).unwrap())),
            ("b", max_diff(b1.grad(&g1).unwrap(), b2.grad(&g2).unwrap())),
        ];
        for (name, diff) in pairs {
            assert!(diff < 1e-4, "d {name} differs by {diff}");
        }
    }
}
