//! The learned motion model inside the IMU filters (`tc-eskf+net`, `tc-rts+net`): an
//! AoI-FusionNet with a variance head is trained as the learned methods are, predicts the
//! displacement over every block of [`aoifusion_nn::training::DISPLACEMENT_BLOCK_STEPS`] grid steps of the recording
//! with its variance (calibrated on the validation windows), and the filter fuses each as a
//! velocity measurement at its block's midpoint beside the IMU and the ranges, behind a
//! chi-square gate.

use std::path::Path;

use anyhow::{Context, Result};
use aoifusion_core::method_info::LearnedMotionReport;
use aoifusion_core::{Sensors, Vec3};
use aoifusion_estimate::eskf::VelocityMeasurement;
use aoifusion_estimate::robust::uwb_robust;
use aoifusion_estimate::Estimate;
use aoifusion_eval::pipeline::{imu_filter, Method, PipelineConfig};
use aoifusion_nn::data::Normalization;
use aoifusion_nn::inference::{predict_displacements, BlockDisplacement};
use aoifusion_nn::model::ModelConfig;
use aoifusion_nn::training::{TrainConfig, WindowNet};
use aoifusion_preprocess::{GridReference, TimeGrid};

use crate::estimator::FitData;
use crate::learned::{training_report, FittedNetwork, Labeled, Network};
use crate::method::MethodId;

/// Chi-square bound of 3 degrees of freedom at 95 %.
const CHI2_3DOF_95: f64 = 7.815;

/// The network of the learned-motion methods: AoI-FusionNet (`aoi`) with the variance head,
/// named `name` (model folder `model_<name>` in `out`). Its increments are trained exactly as
/// without the head, so a run that also asks for `aoi-fusionnet` trains it once for all.
pub fn motion_network(
    name: &str,
    aoi: ModelConfig,
    tcfg: &TrainConfig,
    out: &Path,
    progress: bool,
) -> Network<ModelConfig> {
    Network {
        name: name.to_string(),
        net: ModelConfig {
            displacement_variance: true,
            ..aoi
        },
        train: *tcfg,
        augment: None,
        out: out.to_path_buf(),
        progress,
    }
}

/// Learned-motion method `m` on the run's recording `rec` (prepared in `data.main`) with the
/// `fitted` [`motion_network`]: its displacements over the whole recording in the method's
/// filter, named `output_name` (the method's name with its option suffixes).
pub fn motion_estimate(
    m: MethodId,
    rec: Sensors<'_>,
    data: &FitData,
    pcfg: &PipelineConfig,
    fitted: &FittedNetwork<ModelConfig>,
    output_name: &str,
) -> Result<Estimate> {
    let filter = m
        .motion_filter()
        .with_context(|| format!("`{m}` is not a learned-motion method"))?;
    let trained = &fitted.trained;
    let mut est = fuse_displacements(
        filter,
        rec,
        data.main,
        pcfg,
        &trained.model,
        &trained.normalization,
        fitted.params.train.window,
    )
    .with_context(|| format!("running {m}"))?;
    est.method = output_name.to_string();
    est.info.training = Some(training_report(trained, data.extra));
    Ok(est)
}

/// Runs `filter` (`tc-eskf` or `tc-rts`) on the prepared recording with the displacements
/// of `net` (a network with a variance head, `norm` its normalization and calibration) over
/// the whole recording, windows of `window` steps; reports their use and, with a reference,
/// their NEES on the test segment.
pub fn fuse_displacements<N: WindowNet>(
    filter: Method,
    rec: Sensors<'_>,
    main: &Labeled,
    pcfg: &PipelineConfig,
    net: &N,
    norm: &Normalization,
    window: usize,
) -> Result<Estimate> {
    let prep = &main.prep;
    let cal = norm
        .displacement
        .context("the model has no variance head (train it with --variance-head)")?;
    let blocks = predict_displacements(
        net,
        norm,
        &prep.grid,
        &prep.uwb.estimate.pos_m,
        0..prep.grid.len(),
        window,
    )?;
    let velocity = velocity_measurements(&prep.grid, &blocks);
    let fixes = uwb_robust(&prep.grid, &pcfg.robust).fixes;
    let mut est = imu_filter(rec, prep, filter, &fixes, &velocity, pcfg)?.estimate;
    let test = displacement_nees(&blocks, &main.reference, prep.split.test.clone());
    let report = est.info.learned_motion.get_or_insert_with(Default::default);
    *report = LearnedMotionReport {
        interval_s: cal.block_steps as f64 * prep.grid.dt_s,
        variance_scale: cal.variance_scale,
        validation_nees_raw: cal.validation_nees_raw,
        validation_nees_axes: cal.validation_nees_axes,
        test_nees: test.map(|t| t.0),
        test_within_95: test.map(|t| t.1),
        ..report.clone()
    };
    Ok(est)
}

/// The blocks' displacements as velocity measurements at their midpoints, in time order.
pub fn velocity_measurements(
    grid: &TimeGrid,
    blocks: &[BlockDisplacement],
) -> Vec<VelocityMeasurement> {
    let mut v: Vec<VelocityMeasurement> = blocks
        .iter()
        .filter_map(|b| {
            VelocityMeasurement::from_displacement(
                grid.t_s[b.from_step],
                grid.t_s[b.to_step],
                b.d_m,
                b.var_m2,
            )
        })
        .collect();
    v.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    v
}

/// The mean NEES (sum over axes of e^2 / var) of the blocks inside `steps` whose ends have a
/// reference, against the reference's displacement, and the share within the chi-square 95 %
/// bound; `None` when no block has a reference.
pub fn displacement_nees(
    blocks: &[BlockDisplacement],
    reference: &GridReference,
    steps: std::ops::Range<usize>,
) -> Option<(f64, f64)> {
    let nees: Vec<f64> = blocks
        .iter()
        .filter(|b| steps.contains(&b.from_step) && steps.contains(&b.to_step))
        .filter_map(|b| {
            let truth: Vec3 = reference.at(b.to_step)? - reference.at(b.from_step)?;
            let e = b.d_m - truth;
            Some((0..3).map(|i| e[i] * e[i] / b.var_m2[i]).sum())
        })
        .collect();
    if nees.is_empty() {
        return None;
    }
    let n = nees.len() as f64;
    let within = nees.iter().filter(|&&x| x <= CHI2_3DOF_95).count() as f64;
    Some((nees.iter().sum::<f64>() / n, within / n))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nees_of_hand_made_blocks() {
        let reference = GridReference {
            pos_m: (0..5)
                .map(|k| Some(Vec3::new(k as f64, 0.0, 0.0)))
                .collect(),
        };
        let block = |from_step, to_step, d_m| BlockDisplacement {
            from_step,
            to_step,
            d_m,
            var_m2: Vec3::new(0.01, 0.04, 1.0),
        };
        let blocks = [
            // exact: NEES 0
            block(0, 2, Vec3::new(2.0, 0.0, 0.0)),
            // 0.1 / 0.1 in x and 0.4 / 0.2 in y: 1 + 4 = 5
            block(2, 4, Vec3::new(2.1, 0.4, 0.0)),
        ];
        let (mean, within) = displacement_nees(&blocks, &reference, 0..5).unwrap();
        assert!((mean - 2.5).abs() < 1e-9);
        assert_eq!(within, 1.0);
        // only blocks inside the steps count
        let (mean, _) = displacement_nees(&blocks, &reference, 2..5).unwrap();
        assert!((mean - 5.0).abs() < 1e-9);
        assert!(displacement_nees(&blocks, &reference, 3..5).is_none());
    }
}
