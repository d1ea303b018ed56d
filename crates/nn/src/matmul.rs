//! The 2-D matrix products of the linear layers on burn's `flex` CPU backend, by the same
//! `gemm` calls as burn-flex's but into an output written once.
//!
//! burn-flex 0.22 makes a product's output as a zero-filled `Vec<u8>` and then copies it
//! into a 16-byte aligned allocation (cubecl's `Bytes::from_bytes_vec`, which cannot see
//! that the allocator's block is aligned already), so each product touched its output three
//! times, on the calling thread, while the other threads waited: at batch 64 and 240 steps
//! the LSTM's input projection alone is 31 MB. Here the GEMM writes a fresh `Vec<f32>` that
//! becomes the tensor as it is. The operands' strides, the products in the backward pass
//! (`grad rhs^T` and `lhs^T grad`) and the parallelism rule are burn-flex's, so the numbers
//! are the same to the bit.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Autodiff, Dispatch, Flex};
use burn::nn::Linear;
use burn::prelude::*;

use crate::fused_lstm::{from_vec, view_fits};

/// Backend operation: the product of two matrices.
#[backend_extension(Flex, Autodiff)]
pub trait MatmulBackend: burn::backend::Backend {
    /// `lhs` `[M, K]` times `rhs` `[K, N]`: `[M, N]`.
    fn matmul_2d(lhs: FloatTensor<Self>, rhs: FloatTensor<Self>) -> FloatTensor<Self>;
}

/// `lhs` `[M, K]` times `rhs` `[K, N]` (differentiable on an autodiff device): the kernel here
/// on `flex`, burn's `matmul` elsewhere.
pub fn matmul_2d(lhs: Tensor<2>, rhs: Tensor<2>) -> Tensor<2> {
    if crate::device::is_flex(&lhs.device()) {
        Tensor::from_dispatch(Dispatch::matmul_2d(
            lhs.into_dispatch(),
            rhs.into_dispatch(),
        ))
    } else {
        lhs.matmul(rhs)
    }
}

/// A burn [`Linear`] layer on `[rows, inputs]`: `x W + b`, the same operations as
/// `Linear::forward` with the product from [`matmul_2d`].
pub fn linear(layer: &Linear, x: Tensor<2>) -> Tensor<2> {
    if !crate::device::is_flex(&x.device()) {
        return layer.forward(x);
    }
    let y = matmul_2d(x, layer.weight.val());
    match &layer.bias {
        Some(bias) => {
            let n = y.dims()[1];
            y + bias.val().reshape([1, n])
        }
        None => y,
    }
}

/// burn-flex's threshold (in multiply-adds) from which a product runs on all threads.
const PARALLEL_THRESHOLD: usize = 192 * 192 * 192;

/// `lhs` `[M, K]` times `rhs` `[K, N]`, either operand a strided view, into a new
/// row-major `[M, N]` tensor.
fn product(lhs: &FlexTensor, rhs: &FlexTensor) -> FlexTensor {
    let (ll, rl) = (lhs.layout(), rhs.layout());
    let (ls, rs) = (ll.shape(), rl.shape());
    assert!(
        ls.num_dims() == 2 && rs.num_dims() == 2 && ls[1] == rs[0],
        "matmul_2d: [M, K] and [K, N] expected, got {ls:?} and {rs:?}"
    );
    let (m, k, n) = (ls[0], ls[1], rs[1]);
    if m * n * k == 0 {
        return from_vec(vec![0.0f32; m * n], [m, n]);
    }
    let (l_rs, l_cs) = (ll.strides()[0], ll.strides()[1]);
    let (r_rs, r_cs) = (rl.strides()[0], rl.strides()[1]);
    let (l, r): (&[f32], &[f32]) = (lhs.storage(), rhs.storage());
    // every element each operand's view touches lies inside its storage (a flipped view has
    // a negative stride; gemm walks it as burn-flex's call does)
    assert!(view_fits(l.len(), ll.start_offset(), m, k, l_rs, l_cs));
    assert!(view_fits(r.len(), rl.start_offset(), k, n, r_rs, r_cs));
    let parallelism = if m * n * k >= PARALLEL_THRESHOLD {
        gemm::Parallelism::Rayon(0)
    } else {
        gemm::Parallelism::None
    };
    let mut out: Vec<f32> = Vec::with_capacity(m * n);
    // SAFETY: the asserts keep every operand access inside its storage; `out` has room for
    // m n elements, and a GEMM that does not read its destination (alpha 0, `read_dst`
    // false) writes every one of them before the length is set.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            out.as_mut_ptr(),
            1,
            n as isize,
            false,
            l.as_ptr().add(ll.start_offset()),
            l_cs,
            l_rs,
            r.as_ptr().add(rl.start_offset()),
            r_cs,
            r_rs,
            0.0f32,
            1.0f32,
            false,
            false,
            false,
            parallelism,
        );
        out.set_len(m * n);
    }
    from_vec(out, [m, n])
}

impl MatmulBackend for Flex {
    fn matmul_2d(lhs: FloatTensor<Self>, rhs: FloatTensor<Self>) -> FloatTensor<Self> {
        product(&lhs, &rhs)
    }
}

/// The backward step registered in the autodiff graph; its state is the operands.
#[derive(Debug)]
struct MatmulBackward;

impl Backward<Flex, 2> for MatmulBackward {
    type State = (FlexTensor, FlexTensor);

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_lhs, node_rhs] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        let (lhs, rhs) = ops.state;
        if let Some(node) = node_lhs {
            grads.register::<Flex>(node.id, product(&grad, &rhs.transpose(0, 1)));
        }
        if let Some(node) = node_rhs {
            grads.register::<Flex>(node.id, product(&lhs.transpose(0, 1), &grad));
        }
    }
}

impl<C: CheckpointStrategy> MatmulBackend for Autodiff<Flex, C> {
    fn matmul_2d(lhs: FloatTensor<Self>, rhs: FloatTensor<Self>) -> FloatTensor<Self> {
        let (lhs_p, lhs_node) = lhs.into_parts();
        let (rhs_p, rhs_node) = rhs.into_parts();
        let out = product(&lhs_p, &rhs_p);
        match MatmulBackward
            .prepare::<C>([lhs_node, rhs_node])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish((lhs_p, rhs_p), out),
            OpsKind::UnTracked(prep) => prep.finish(out),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn matrix(rows: usize, cols: usize, phase: f32, device: &Device) -> Tensor<2> {
        Tensor::<1>::from_floats(
            (0..rows * cols)
                .map(|k| ((k as f32) * 0.37 + phase).sin())
                .collect::<Vec<_>>()
                .as_slice(),
            device,
        )
        .reshape([rows, cols])
    }

    fn bits<const D: usize>(t: Tensor<D>) -> Vec<u32> {
        t.into_data()
            .try_to_vec::<f32>()
            .expect("float32")
            .into_iter()
            .map(f32::to_bits)
            .collect()
    }

    #[test]
    fn products_and_gradients_are_burns_to_the_bit() {
        let device = Device::flex().autodiff();
        // one product under and one over the parallel threshold; a transposed (strided) lhs
        for (m, k, n) in [(37, 5, 11), (300, 129, 257)] {
            let (a, b) = (matrix(k, m, 0.1, &device), matrix(k, n, 0.7, &device));
            let weights = matrix(m, n, 1.3, &device);
            let (a1, b1) = (a.clone().require_grad(), b.clone().require_grad());
            let y1 = matmul_2d(a1.clone().transpose(), b1.clone());
            let g1 = (y1.clone() * weights.clone()).sum().backward();
            let (a2, b2) = (a.require_grad(), b.require_grad());
            let y2 = a2.clone().transpose().matmul(b2.clone());
            let g2 = (y2.clone() * weights).sum().backward();
            assert_eq!(bits(y1), bits(y2), "product {m}x{k}x{n}");
            assert_eq!(bits(a1.grad(&g1).unwrap()), bits(a2.grad(&g2).unwrap()));
            assert_eq!(bits(b1.grad(&g1).unwrap()), bits(b2.grad(&g2).unwrap()));
        }
    }

    #[test]
    fn a_flipped_operand_gives_burns_product() {
        let device = Device::flex();
        let (a, b) = (matrix(9, 4, 0.2, &device), matrix(9, 6, 0.9, &device));
        let (a, b) = (a.flip([0]).transpose(), b.flip([1, 0]));
        assert_eq!(bits(matmul_2d(a.clone(), b.clone())), bits(a.matmul(b)));
    }

    #[test]
    fn linear_is_burns_linear_to_the_bit() {
        let device = Device::flex();
        let layer = burn::nn::LinearConfig::new(7, 13).init(&device);
        let x = matrix(50, 7, 0.3, &device);
        assert_eq!(bits(linear(&layer, x.clone())), bits(layer.forward(x)));
    }

    #[test]
    fn an_empty_inner_dimension_gives_zeros() {
        let device = Device::flex();
        let y = matmul_2d(
            Tensor::zeros([3, 0], &device),
            Tensor::zeros([0, 4], &device),
        );
        assert_eq!(y.dims(), [3, 4]);
        assert_eq!(bits(y), vec![0u32; 12]);
    }
}
