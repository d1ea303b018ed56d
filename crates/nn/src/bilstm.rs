//! LC-Bi-LSTM (paper, section "Loose-coupled UWB-IMU Fusion using Bi-LSTM"): per step six
//! features (acceleration, held UWB-only position), stacked bidirectional LSTM layers, a
//! linear head to the step displacement; trained with the weighted MSE by the same loop as
//! AoI-FusionNet ([`crate::training::train`]).
//!
//! Shapes: B batch, T steps, H units per direction. Layer l maps `[B, T, in]` to
//! `[B, T, 2H]` (forward and backward outputs concatenated); the backward direction is the
//! fused LSTM run over the time-reversed sequence and reversed back.

use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::data::{window_steps, Batch, Normalization};
use crate::matmul::linear;
use crate::model::FusedLstm;
use crate::training::{NetConfig, WindowNet};

/// Size presets of LC-Bi-LSTM.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum BiLstmPreset {
    /// The paper's sizes: three layers of 512 units per direction.
    Paper,
    /// Three layers of 64 units per direction: fits `run`'s time budget on 2 cores.
    Default,
}

impl std::fmt::Display for BiLstmPreset {
    /// The name `--bilstm-preset` and `lc_bilstm.preset` read.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            BiLstmPreset::Default => "default",
            BiLstmPreset::Paper => "paper",
        })
    }
}

impl std::str::FromStr for BiLstmPreset {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "default" => Ok(BiLstmPreset::Default),
            "paper" => Ok(BiLstmPreset::Paper),
            other => Err(format!(
                "LC-Bi-LSTM preset `{other}` is not one of default, paper"
            )),
        }
    }
}

/// LC-Bi-LSTM configuration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BiLstmConfig {
    /// The preset it came from.
    pub preset: BiLstmPreset,
    /// Units per direction H.
    pub hidden: usize,
    /// Stacked bidirectional layers.
    pub layers: usize,
}

impl BiLstmConfig {
    /// The sizes of `preset`.
    pub fn new(preset: BiLstmPreset) -> Self {
        let hidden = match preset {
            BiLstmPreset::Paper => 512,
            BiLstmPreset::Default => 64,
        };
        Self {
            preset,
            hidden,
            layers: 3,
        }
    }

    /// The training settings of the paper for it: Adam (AdamW without weight decay) at a
    /// constant 1e-3, batch 64, patience 30, the weighted MSE with the vertical axis weighted
    /// twice (the paper does not give its weights).
    pub fn train_config(seed: u64) -> crate::training::TrainConfig {
        crate::training::TrainConfig {
            lr: 1e-3,
            weight_decay: 0.0,
            warmup_epochs: 0,
            cosine_decay: false,
            patience: Some(30),
            loss: crate::training::LossKind::Wmse(VERTICAL_WEIGHTED),
            weight_average_decay: 0.0, // the paper's baseline keeps its raw weights
            context_steps: 0,          // and its windows
            parallel_halves: false,    // and its whole batches (docs/lc-bilstm.md's figures)
            seed,
            ..Default::default()
        }
    }
}

/// WMSE weights (x, y, z): the vertical axis counts twice.
pub const VERTICAL_WEIGHTED: [f64; 3] = [1.0, 1.0, 2.0];

/// One bidirectional layer.
#[derive(Module, Debug)]
pub struct BiLayer {
    forward: FusedLstm,
    backward: FusedLstm,
}

impl BiLayer {
    /// `[B, T, in] -> [B, T, 2H]`: the forward pass sees steps up to t, the backward pass the
    /// steps from t on.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let f = self.forward.forward(x.clone());
        let b = self.backward.forward(x.flip([1])).flip([1]);
        Tensor::cat(vec![f, b], 2)
    }
}

/// LC-Bi-LSTM.
#[derive(Module, Debug)]
pub struct LcBiLstm {
    layers: Vec<BiLayer>,
    head: Linear,
}

impl LcBiLstm {
    /// Step displacement `[B, T, 3]`, m, from acceleration `[B, T, 3]` and the standardized
    /// held UWB position `[B, T, 3]`.
    pub fn forward(&self, acc: Tensor<3>, uwb_pos: Tensor<3>) -> Tensor<3> {
        let mut x = Tensor::cat(vec![acc, uwb_pos], 2);
        for layer in &self.layers {
            x = layer.forward(x);
        }
        let [b, t, c] = x.dims();
        linear(&self.head, x.reshape([b * t, c])).reshape([b, t, 3])
    }
}

impl WindowNet for LcBiLstm {
    fn increments(&self, b: &Batch) -> (Tensor<3>, Option<Tensor<3>>) {
        let dp = self.forward(b.imu.clone(), b.uwb_pos.clone());
        (window_steps(dp, b.context), None)
    }
}

impl NetConfig for BiLstmConfig {
    type Net = LcBiLstm;
    const METHOD: &'static str = "lc-bilstm";
    fn fitted(self, _: &Normalization) -> Self {
        self
    }
    fn build(&self, device: &Device) -> LcBiLstm {
        let h = self.hidden;
        let layers = (0..self.layers)
            .map(|l| {
                let inputs = if l == 0 { 6 } else { 2 * h };
                BiLayer {
                    forward: FusedLstm::new(inputs, h, device),
                    backward: FusedLstm::new(inputs, h, device),
                }
            })
            .collect();
        LcBiLstm {
            layers,
            head: LinearConfig::new(2 * h, 3).init(device),
        }
    }
}
