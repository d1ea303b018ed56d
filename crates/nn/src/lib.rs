//! AoI-FusionNet (paper, section "AoI-FusionNet") in burn on the pure-Rust `flex` CPU
//! backend: [`model`] (the network and its config), [`data`] (windows of the training part,
//! normalization fitted on it), [`training`] (AdamW, composite Huber loss, warm-up and cosine
//! schedule, the best epoch by the validation endpoint error, optional early stopping,
//! checkpoints) and [`inference`] (increments chained into a trajectory, gate weights per
//! step).

pub mod alloc;
pub mod averaging;
pub mod bench;
pub mod bilstm;
pub mod checkpoint;
pub mod data;
pub mod device;
pub mod fused_lstm;
pub mod fused_pooling;
pub mod inference;
pub mod matmul;
pub mod model;
pub mod residual;
mod simd;
pub mod training;

/// A progress bar of `len` steps drawn with `template` on stderr, or a hidden one.
pub(crate) fn progress_bar(show: bool, len: usize, template: &str) -> indicatif::ProgressBar {
    let bar = if show {
        indicatif::ProgressBar::new(len as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(indicatif::ProgressStyle::with_template(template).expect("valid template"));
    bar
}

/// Errors of the learned methods.
#[derive(Debug, thiserror::Error)]
pub enum NnError {
    /// The recording lacks what the model needs.
    #[error("{0}")]
    Input(String),
    /// Reading or writing a model folder failed.
    #[error("{path}: {message}")]
    Io { path: String, message: String },
    /// Training stopped on request before its end, its checkpoint written.
    #[error("{0}")]
    Stopped(String),
}
