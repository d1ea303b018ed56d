//! The learned method `aoi-fusionnet` inside `run`, `train`, `predict` and `ablation`.

use std::io::Write;
use std::path::Path;

use anyhow::{Context, Result};
use aoifusion_estimate::Estimate;
use aoifusion_eval::pipeline::Prepared;
use aoifusion_nn::inference::{predict, Prediction};
use aoifusion_nn::model::ModelConfig;
use aoifusion_nn::training::{save, train, TrainConfig, Trained};

/// Method name of AoI-FusionNet.
pub const AOI_FUSIONNET: &str = "aoi-fusionnet";

/// Trains on the prepared recording's training part (selection on validation), predicts on
/// its test segment, and writes the model folder and the gate weights into `out`.
pub fn train_and_predict(
    prep: &Prepared,
    cfg: &TrainConfig,
    model: Option<ModelConfig>,
    name: &str,
    out: &Path,
    progress: bool,
) -> Result<(Estimate, Trained)> {
    let trained = train(&prep.grid, &prep.split, model, cfg, progress)
        .with_context(|| format!("training {name}"))?;
    let pred = predict(
        &trained.model,
        &trained.normalization,
        &prep.grid,
        prep.split.test.clone(),
        cfg.window,
        name,
    )?;
    save(&trained, &out.join(format!("model_{name}"))).with_context(|| format!("saving {name}"))?;
    std::fs::copy(
        out.join(format!("model_{name}")).join("training_log.csv"),
        out.join(format!("training_log_{name}.csv")),
    )?;
    write_gates(&out.join(format!("gates_{name}.csv")), prep, &pred)?;
    let mut est = pred.estimate;
    let last = trained.log.last().map(|l| l.epoch).unwrap_or(0);
    est.info = vec![
        ("best_epoch".into(), trained.best_epoch.to_string()),
        ("epochs_run".into(), last.to_string()),
        (
            "training_wall_s".into(),
            format!("{:.1}", trained.log.last().map_or(0.0, |l| l.elapsed_s)),
        ),
        (
            "best_val_endpoint_m".into(),
            format!(
                "{:.4}",
                trained
                    .log
                    .iter()
                    .map(|l| l.val_endpoint_m)
                    .fold(f64::INFINITY, f64::min)
            ),
        ),
        (
            "step_scale_m".into(),
            format!("{:?}", trained.normalization.step_scale_m),
        ),
        (
            "q_prior".into(),
            format!("{:.4}", trained.normalization.q_prior),
        ),
    ];
    Ok((est, trained))
}

/// Writes t, w_imu (alpha), w_uwb (1 - alpha) and the anchors ranged, per predicted step.
pub fn write_gates(path: &Path, prep: &Prepared, pred: &Prediction) -> Result<()> {
    let mut w = std::io::BufWriter::new(
        std::fs::File::create(path).with_context(|| format!("cannot write {}", path.display()))?,
    );
    writeln!(w, "step,t,w_imu,w_uwb,anchors_ranged")?;
    let visible = prep.grid.visible_count();
    for (k, a) in pred.alpha.iter().enumerate() {
        if let Some(a) = a {
            writeln!(w, "{k},{},{a},{},{}", prep.grid.t_s[k], 1.0 - a, visible[k])?;
        }
    }
    Ok(())
}
