//! The small networks of the residual generators: a three-layer MLP (denoiser, GAN
//! generator) and a critic whose gradient with respect to its sample input is built in the
//! forward graph (WGAN-GP's penalty without second-order autodiff).

use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::{leaky_relu, silu};

/// Slope of the critic's leaky ReLU for negative inputs.
pub const LEAKY_SLOPE: f64 = 0.2;

/// `inputs -> hidden -> hidden -> 1` with SiLU activations.
#[derive(Module, Debug)]
pub struct Mlp3 {
    a: Linear,
    b: Linear,
    c: Linear,
}

impl Mlp3 {
    /// A new MLP on `device`.
    pub fn new(inputs: usize, hidden: usize, device: &Device) -> Self {
        Self {
            a: LinearConfig::new(inputs, hidden).init(device),
            b: LinearConfig::new(hidden, hidden).init(device),
            c: LinearConfig::new(hidden, 1).init(device),
        }
    }

    /// `[N, inputs] -> [N, 1]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.c
            .forward(silu(self.b.forward(silu(self.a.forward(x)))))
    }
}

/// A critic D([x, c]): the layers of an [`Mlp3`] with leaky-ReLU activations; the sample x
/// is its first input column.
#[derive(Module, Debug)]
pub struct Critic {
    layers: Mlp3,
}

impl Critic {
    /// A new critic of `inputs` columns (the sample and the context features).
    pub fn new(inputs: usize, hidden: usize, device: &Device) -> Self {
        Self {
            layers: Mlp3::new(inputs, hidden, device),
        }
    }

    /// Scores `[N, 1]` of `x` `[N, inputs]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let l = &self.layers;
        let h = leaky_relu(l.a.forward(x), LEAKY_SLOPE);
        l.c.forward(leaky_relu(l.b.forward(h), LEAKY_SLOPE))
    }

    /// Scores `[N, 1]` and their gradient with respect to the inputs `[N, inputs]`, by the
    /// chain rule through the layers (exact: the activation's slope is piecewise constant),
    /// as a differentiable function of the weights.
    pub fn forward_with_input_gradient(&self, x: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let l = &self.layers;
        let z1 = l.a.forward(x);
        let s1 = slope(&z1);
        let h1 = leaky_relu(z1, LEAKY_SLOPE);
        let z2 = l.b.forward(h1);
        let s2 = slope(&z2);
        let score = l.c.forward(leaky_relu(z2, LEAKY_SLOPE));
        // d score / d h2 = W_c^T (one row), then back through the layers
        let w_c = l.c.weight.val(); // [H, 1]
        let g2 = w_c.transpose() * s2; // [N, H]
        let g1 = g2.matmul(l.b.weight.val().transpose()) * s1; // [N, H]
        let dx = g1.matmul(l.a.weight.val().transpose()); // [N, inputs]
        (score, dx)
    }
}

/// The leaky ReLU's slope at each pre-activation (a constant of the graph).
fn slope(z: &Tensor<2>) -> Tensor<2> {
    let positive = z.clone().detach().greater_elem(0.0).float();
    positive * (1.0 - LEAKY_SLOPE) + LEAKY_SLOPE
}
