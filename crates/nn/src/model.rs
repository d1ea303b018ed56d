//! The AoI-FusionNet model and its config.
//!
//! Shapes: B batch, T steps, A anchors, H hidden (128), E anchor embedding (3).

use burn::module::Param;
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::{relu, sigmoid, softplus, tanh};
use burn::tensor::Distribution;
use serde::{Deserialize, Serialize};

use crate::data::{window_steps, AnchorInput, GEOMETRY_FEATURES};
use crate::fused_lstm::lstm_recurrence_on_any_backend;
use crate::fused_pooling::relu_weighted_sum;
use crate::matmul::{linear, matmul_2d};

/// Which availability the AoI decay multiplies in the aggregation weight.
/// Written `held` / `literal` (models saved as `Held` / `Literal` read as well).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum AoiWeighting {
    /// SPEC default: the held value's availability times exp(-tau/lambda).
    #[serde(rename = "held", alias = "Held")]
    Held,
    /// The paper's literal m * exp(-tau/lambda) (equal to m, since tau = 0 where m = 1).
    #[serde(rename = "literal", alias = "Literal")]
    Literal,
}

/// Model configuration (paper's hyperparameter table; switches for the ablation).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ModelConfig {
    /// Number of anchors A.
    pub anchors: usize,
    /// Hidden size H (default 128).
    pub hidden: usize,
    /// Anchor embedding size E (default 3).
    pub embed: usize,
    /// Learned attention gate on (default true); off: a fixed 0.5 mix.
    pub use_gate: bool,
    /// AoI decay on (default true); off: exp(-tau/lambda) replaced by 1.
    pub use_aoi_decay: bool,
    /// Aggregation weight (default `Held`).
    pub aoi_weighting: AoiWeighting,
    /// Held range rate as a third per-anchor input (default true; our addition to the paper's
    /// [range, decay, embedding], docs/aoi-fusionnet.md; false gives the paper's inputs, and
    /// folders written before it existed).
    #[serde(default)]
    pub use_range_rate: bool,
    /// Lower bound of alpha when no anchor is ranged (default 0.8).
    pub alpha_min: f64,
    /// Step scale s per axis, m (from the training data).
    pub step_scale_m: [f64; 3],
    /// q_prior (from the training data).
    pub q_prior: f64,
    /// What identifies an anchor to the anchor encoder (default the paper's embedding;
    /// `embedding` in folders written before the option existed).
    #[serde(default)]
    pub anchor_input: AnchorInput,
    /// A second head predicts the variance of each increment's error (trained with a Gaussian
    /// negative log-likelihood on displacements over blocks of steps, see
    /// [`crate::training::displacement_nll`]): what `tc-rts+net` weighs the network by
    /// (default false; false in folders written before it existed).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub displacement_variance: bool,
}

impl ModelConfig {
    /// Defaults for `anchors` anchors, with the data-derived `step_scale_m` and `q_prior`.
    pub fn new(anchors: usize, step_scale_m: [f64; 3], q_prior: f64) -> Self {
        Self {
            anchors,
            hidden: 128,
            embed: 3,
            use_gate: true,
            use_aoi_decay: true,
            aoi_weighting: AoiWeighting::Held,
            use_range_rate: true,
            alpha_min: 0.8,
            step_scale_m,
            q_prior,
            anchor_input: AnchorInput::Embedding,
            displacement_variance: false,
        }
    }

    /// Builds the network on `device`.
    pub fn init(&self, device: &Device) -> AoiFusionNet {
        let h = self.hidden;
        let mlp = |i: usize, o: usize| Mlp::new(i, h, o, device);
        let geometry = self.anchor_input == AnchorInput::Geometry;
        // the geometry input has no per-anchor parameters: one (unused) embedding row and one
        // decay constant for every anchor
        let per_anchor = if geometry { 1 } else { self.anchors };
        let identity = if geometry {
            GEOMETRY_FEATURES
        } else {
            self.embed
        };
        AoiFusionNet {
            imu_encoder: mlp(3, h),
            anchor_encoder: mlp(2 + usize::from(self.use_range_rate) + identity, h),
            embedding: Param::from_tensor(Tensor::random(
                [per_anchor, self.embed],
                Distribution::Normal(0.0, 0.5),
                device,
            )),
            // lambda = softplus(raw) + 1 step; raw = 3 gives lambda of about 4 steps at start
            lambda_raw: Param::from_tensor(Tensor::ones([per_anchor], device) * 3.0),
            geometry,
            lstm: FusedLstm::new(2 * h + 2, h, device),
            gate: Mlp::new(2 * h + 1, h / 2, 1, device),
            head: mlp(2 * h, 3),
            // built last, so that the other layers draw the same initial weights without it
            variance_head: self.displacement_variance.then(|| mlp(2 * h, 3)),
            anchors: self.anchors,
            hidden: h,
            use_gate: self.use_gate,
            use_aoi_decay: self.use_aoi_decay,
            literal_weighting: self.aoi_weighting == AoiWeighting::Literal,
            use_range_rate: self.use_range_rate,
            alpha_min: self.alpha_min,
            step_scale: self.step_scale_m,
            q_prior: self.q_prior,
        }
    }
}

/// Two linear layers with a ReLU between them.
#[derive(Module, Debug)]
pub struct Mlp {
    a: Linear,
    b: Linear,
}

impl Mlp {
    /// `inputs -> hidden -> outputs`.
    pub fn new(inputs: usize, hidden: usize, outputs: usize, device: &Device) -> Self {
        Self {
            a: LinearConfig::new(inputs, hidden).init(device),
            b: LinearConfig::new(hidden, outputs).init(device),
        }
    }

    /// The weighted mean over axis 2 of the encoded inputs, sum_a w_a f(x_a) / (sum_a w_a + eps):
    /// `x` `[B, T, A, in]`, `w` `[B, T, A]` -> `[B, T, out]`.
    ///
    /// The second layer is linear, so it is applied once to the weighted mean of the hidden
    /// activations instead of once per anchor (the same function, A times fewer GEMM rows):
    /// sum_a w_a (W r_a + c) = W (sum_a w_a r_a) + c sum_a w_a.
    pub fn weighted_mean(&self, x: Tensor<4>, w: Tensor<3>) -> Tensor<3> {
        let [b, t, a, i] = x.dims();
        let bias = self.a.bias.as_ref().map_or_else(
            || Tensor::zeros([self.a.weight.val().dims()[1]], &x.device()),
            |bias| bias.val(),
        );
        // sum_a w_a relu(x_a W + c) as one fused kernel (crate::fused_pooling): [B T, H]
        let pooled = relu_weighted_sum(
            x.reshape([b * t, a, i]),
            w.clone().reshape([b * t, a]),
            self.a.weight.val(),
            bias,
        );
        let w_sum = w.sum_dim(2); // [B, T, 1]
        let weight = self.b.weight.val(); // [in, out]
        let out = weight.dims()[1];
        let mut y = matmul_2d(pooled, weight).reshape([b, t, out]);
        if let Some(bias) = &self.b.bias {
            y = y + bias.val().reshape([1, 1, out]) * w_sum.clone();
        }
        y / (w_sum + 1e-6)
    }

    /// `[..., in] -> [..., out]`.
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        linear_2d(x, |x| linear(&self.b, relu(linear(&self.a, x))))
    }
}

/// Applies `f` to `x` flattened to `[rows, features]` and restores the leading dimensions.
///
/// burn's `Linear` on a rank-D input broadcasts its weight over the leading dimensions, and
/// the weight gradient then materializes one `[in, out]` matrix per leading index before
/// summing them (about 1 s per step for the anchor encoder); a single 2-D GEMM avoids it.
fn linear_2d<const D: usize>(x: Tensor<D>, f: impl FnOnce(Tensor<2>) -> Tensor<2>) -> Tensor<D> {
    let dims = x.dims();
    let rows: usize = dims[..D - 1].iter().product();
    let y = f(x.reshape([rows, dims[D - 1]]));
    let mut out = dims;
    out[D - 1] = y.dims()[1];
    y.reshape(out)
}

/// A single-layer LSTM (zero initial state): one GEMM projects the inputs of all steps, the
/// recurrence and its backward pass are the fused kernels of [`crate::fused_lstm`].
#[derive(Module, Debug)]
pub struct FusedLstm {
    /// Input projection to the four gates [i, f, g, o], with the bias.
    input: Linear,
    /// Recurrent weights `[H, 4H]`.
    w_hh: Param<Tensor<2>>,
}

impl FusedLstm {
    /// An LSTM from `inputs` features to `hidden` units; weights uniform in +-1/sqrt(H) as in
    /// PyTorch, forget-gate bias 1 so that early training keeps its memory.
    pub fn new(inputs: usize, hidden: usize, device: &Device) -> Self {
        let k = 1.0 / (hidden as f64).sqrt();
        let uniform = Distribution::Uniform(-k, k);
        let mut input = LinearConfig::new(inputs, 4 * hidden).init(device);
        input.weight = Param::from_tensor(Tensor::random([inputs, 4 * hidden], uniform, device));
        let mut bias = vec![0.0f32; 4 * hidden];
        bias[hidden..2 * hidden].fill(1.0);
        input.bias = Some(Param::from_tensor(Tensor::<1>::from_floats(
            bias.as_slice(),
            device,
        )));
        Self {
            input,
            w_hh: Param::from_tensor(Tensor::random([hidden, 4 * hidden], uniform, device)),
        }
    }

    /// `[B, T, inputs] -> [B, T, H]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        lstm_recurrence_on_any_backend(linear_2d(x, |x| linear(&self.input, x)), self.w_hh.val())
    }
}

/// AoI-FusionNet.
#[derive(Module, Debug)]
pub struct AoiFusionNet {
    imu_encoder: Mlp,
    anchor_encoder: Mlp,
    embedding: Param<Tensor<2>>,
    lambda_raw: Param<Tensor<1>>,
    /// The anchor encoder reads geometry ([`AnchorInput::Geometry`]) instead of the embedding.
    geometry: bool,
    lstm: FusedLstm,
    gate: Mlp,
    head: Mlp,
    /// Log-variance of each increment's error relative to the step scale squared (see
    /// [`ModelConfig::displacement_variance`]).
    variance_head: Option<Mlp>,
    anchors: usize,
    hidden: usize,
    use_gate: bool,
    use_aoi_decay: bool,
    literal_weighting: bool,
    use_range_rate: bool,
    alpha_min: f64,
    step_scale: [f64; 3],
    q_prior: f64,
}

/// Model outputs.
#[derive(Debug, Clone)]
pub struct Output {
    /// Predicted increments, m: `[B, T, 3]`.
    pub dp: Tensor<3>,
    /// IMU gate weight alpha_t: `[B, T, 1]` (w_UWB = 1 - alpha).
    pub alpha: Tensor<3>,
    /// Variance of each increment's error, m^2: `[B, T, 3]` (a model with the variance
    /// head only).
    pub var: Option<Tensor<3>>,
}

impl AoiFusionNet {
    /// Per-anchor decay constants lambda_a = softplus(raw) + 1, steps: `[A]`.
    pub fn lambda(&self) -> Tensor<1> {
        softplus(self.lambda_raw.val(), 1.0) + 1.0
    }

    /// Forward pass over windows: imu `[B,T,3]`, range/rate/aoi/mask/avail `[B,T,A]` (`rate`
    /// is ignored by a model without the range-rate input).
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        &self,
        imu: Tensor<3>,
        range: Tensor<3>,
        rate: Tensor<3>,
        aoi: Tensor<3>,
        mask: Tensor<3>,
        avail: Tensor<3>,
    ) -> Output {
        self.forward_after_context(0, imu, range, rate, aoi, mask, avail, None)
    }

    /// [`AoiFusionNet::forward`] over `[B, C + T, ...]` inputs whose first `context` (C)
    /// steps only run the encoders and the LSTM: outputs `[B, T, ...]` for the steps after them.
    #[allow(clippy::too_many_arguments)]
    pub fn forward_after_context(
        &self,
        context: usize,
        imu: Tensor<3>,
        range: Tensor<3>,
        rate: Tensor<3>,
        aoi: Tensor<3>,
        mask: Tensor<3>,
        avail: Tensor<3>,
        geometry: Option<Tensor<4>>,
    ) -> Output {
        let [b, t, a] = range.dims();
        let device = range.device();
        let h_imu = self.imu_encoder.forward(imu); // [B, T, H]
                                                   // exp(-tau / lambda_a): [B, T, A]
        let decay = if self.use_aoi_decay {
            let lambda = self.lambda();
            let l = lambda.dims()[0];
            (aoi.neg() / lambda.reshape([1, 1, l])).exp()
        } else {
            Tensor::ones([b, t, a], &device)
        };
        let identity = if self.geometry {
            geometry.expect("a geometry-input model gets the geometry input")
        } else {
            self.embedding
                .val()
                .reshape([1, 1, a, self.embed_dim()])
                .expand([b, t, a, self.embed_dim()])
        };
        let mut parts = vec![range.unsqueeze_dim::<4>(3)];
        if self.use_range_rate {
            parts.push(rate.unsqueeze_dim::<4>(3));
        }
        parts.extend([decay.clone().unsqueeze_dim::<4>(3), identity]);
        let x = Tensor::cat(parts, 3); // [B, T, A, 2 (+1) + E]
                                       // aggregation weight m~: [B, T, A]
        let weight = if self.literal_weighting {
            mask.clone() * decay
        } else {
            avail * decay
        };
        let h_uwb = self.anchor_encoder.weighted_mean(x, weight.clone()); // [B, T, H]
        let q_raw = mask.mean_dim(2); // [B, T, 1]
        let q = (q_raw.clone() + weight.mean_dim(2)) * 0.5;
        let q_prior = Tensor::<3>::ones([b, t, 1], &device) * self.q_prior;
        let z = Tensor::cat(vec![h_imu.clone(), h_uwb.clone(), q.clone(), q_prior], 2); // [B, T, 2H + 2]
        let h_rnn = self.lstm.forward(z); // [B, C + T, H]
                                          // the gate and the head only for the window steps
        let window = |x: Tensor<3>| window_steps(x, context);
        let (h_rnn, h_imu, h_uwb) = (window(h_rnn), window(h_imu), window(h_uwb));
        let (q, q_raw, t) = (window(q), window(q_raw), t - context);
        let alpha = if self.use_gate {
            let g = Tensor::cat(vec![h_imu.clone(), h_uwb.clone(), q], 2);
            let alpha = sigmoid(self.gate.forward(g)); // [B, T, 1]
                                                       // alpha >= alpha_min when no anchor is ranged in the step
            let no_uwb = q_raw.lower_elem(1e-6);
            alpha
                .clone()
                .mask_where(no_uwb, alpha.clamp_min(self.alpha_min))
        } else {
            Tensor::ones([b, t, 1], &device) * 0.5
        };
        let h_att = h_imu * alpha.clone() + h_uwb * (alpha.clone().neg() + 1.0);
        let features = Tensor::cat(vec![h_rnn, h_att], 2); // [B, T, 2H]
                                                           // the variance head reads the features without training them: the increments are
                                                           // learned as without it
        let log_var = self
            .variance_head
            .as_ref()
            .map(|head| head.forward(features.clone().detach()));
        let f = self.head.forward(features); // [B, T, 3]
        let s = Tensor::<1>::from_floats(
            [
                self.step_scale[0] as f32,
                self.step_scale[1] as f32,
                self.step_scale[2] as f32,
            ],
            &device,
        )
        .reshape([1, 1, 3]);
        // var = s^2 exp(v), v clamped to keep exp finite
        let var = log_var.map(|v| v.clamp(-30.0, 10.0).exp() * s.clone() * s.clone());
        // dp = s tanh(f / s)
        let dp = tanh(f / s.clone()) * s;
        Output { dp, alpha, var }
    }

    fn embed_dim(&self) -> usize {
        self.embedding.val().dims()[1]
    }

    /// Number of anchors the model was built for.
    pub fn anchors(&self) -> usize {
        self.anchors
    }
}

#[cfg(test)]
mod tests {
    use super::AoiWeighting;

    #[test]
    fn aoi_weighting_is_written_lowercase_and_reads_the_older_capitalized_names() {
        assert_eq!(
            serde_json::to_string(&AoiWeighting::Literal).unwrap(),
            "\"literal\""
        );
        for (text, want) in [
            ("\"held\"", AoiWeighting::Held),
            ("\"Held\"", AoiWeighting::Held),
            ("\"literal\"", AoiWeighting::Literal),
            ("\"Literal\"", AoiWeighting::Literal),
        ] {
            assert_eq!(serde_json::from_str::<AoiWeighting>(text).unwrap(), want);
        }
        assert!(serde_json::from_str::<AoiWeighting>("\"decayed\"").is_err());
    }
}
