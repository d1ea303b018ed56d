//! `train` (a network on a recording or scenario, saved as a model folder) and `predict` (a
//! saved model applied to a recording).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use aoifusion_core::Recording;
use aoifusion_core::Vec3;
use aoifusion_eval::pipeline::{prepare, run_methods, PipelineConfig, Prepared};
use aoifusion_eval::tables;
use aoifusion_nn::bilstm::BiLstmConfig;
use aoifusion_nn::data::Part;
use aoifusion_nn::inference::Prediction;
use aoifusion_nn::model::ModelConfig;
use aoifusion_nn::residual::augment::WindowAugment;
use aoifusion_nn::residual::GeneratorKind;
use aoifusion_nn::training::{EpochLog, NetConfig, TrainConfig, TrainingData};
use aoifusion_preprocess::GridReference;

use crate::config::RunConfig;
use crate::dataset::{content_sha256, Dataset, Provenance, Role};
use crate::learned::{
    aoi_config, augment_settings, bilstm_settings, build_augmenter, ride_seed, training_data,
    write_gates, Labeled,
};
use crate::method::MethodId;
use crate::setup::{learning_setup, train_config, LearningSetup};
use crate::source::Source;

/// What `train` did.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainSummary {
    /// Epochs run.
    pub epochs: usize,
    /// The epoch kept.
    pub best_epoch: usize,
    /// Training wall time, s.
    pub wall_s: f64,
    /// Best validation endpoint error, m.
    pub best_val_endpoint_m: f64,
    /// The recording's name.
    pub source_name: String,
    /// Extra rides used.
    pub extra_rides: usize,
}

/// Trains `net` on the source's training part (and extra rides) and saves it in `out`.
pub fn train(
    net: MethodId,
    source: &Source,
    seed: u64,
    cfg: &RunConfig,
    out: &Path,
) -> Result<TrainSummary> {
    if !net.is_learned() {
        bail!("`{net}` is not a learned method (aoi-fusionnet, aoi-fusionnet-dgan or lc-bilstm)");
    }
    cfg.validate()?;
    let LearningSetup {
        rec,
        name,
        main,
        extra,
        scenario,
        ..
    } = learning_setup(source, seed, cfg)?;
    let data = training_data(&main, &extra);
    let (epochs, best_epoch, wall_s, best_val_endpoint_m) =
        fit_and_save(net, data, rec.anchors.len(), cfg, seed, out)?;
    let record = |role, name: String, sha256: String, steps| Provenance {
        role,
        name,
        sha256,
        steps,
        weight: 1.0,
    };
    let own = content_sha256(source, scenario.as_ref(), seed)?;
    let mut records = vec![
        record(
            Role::Train,
            name.clone(),
            own.clone(),
            main.prep.split.train.len(),
        ),
        record(Role::Validate, name.clone(), own, main.prep.split.val.len()),
    ];
    for (i, ride) in extra.iter().enumerate() {
        // a ride is the scenario varied by its own seed (see `simulate_rides`)
        let s = ride_seed(seed, i);
        let sha = content_sha256(source, scenario.as_ref(), s)?;
        let (role, steps) = match ride.prep.split.train.len() {
            0 => (Role::Validate, ride.prep.split.val.len()),
            n => (Role::Train, n),
        };
        records.push(record(
            role,
            format!("{name}, extra ride {i} (seed {s})"),
            sha,
            steps,
        ));
    }
    write_provenance(out, None, &records)?;
    Ok(TrainSummary {
        epochs,
        best_epoch,
        wall_s,
        best_val_endpoint_m,
        source_name: name,
        extra_rides: extra.len(),
    })
}

/// Trains `net` on `data` (with the residual augmentation its settings ask for) and saves it
/// in `out`: epochs run, best epoch, wall time and best validation endpoint error.
fn fit_and_save(
    net: MethodId,
    data: TrainingData,
    anchors: usize,
    cfg: &RunConfig,
    seed: u64,
    out: &Path,
) -> Result<(usize, usize, f64, f64)> {
    let tcfg = train_config(cfg, seed);
    let default_gen = (net == MethodId::AoiFusionNetDgan).then_some(GeneratorKind::Diffusion);
    let augment = augment_settings(cfg.augment.generator, default_gen, cfg, seed);
    if augment.is_some() && net == MethodId::LcBiLstm {
        bail!("--augment applies to aoi-fusionnet only");
    }
    let augmenter = augment
        .as_ref()
        .map(|s| build_augmenter(&data.train, s, true))
        .transpose()?;
    if let Some((_, fit_s, draw_s)) = &augmenter {
        eprintln!(
            "residual generator trained in {fit_s:.1} s, fake residuals drawn in {draw_s:.1} s"
        );
    }
    let data = TrainingData {
        augment: augmenter
            .as_ref()
            .map(|(a, _, _)| a as &dyn WindowAugment)
            .or(data.augment),
        ..data
    };
    match net {
        MethodId::LcBiLstm => {
            let (mcfg, tcfg) = bilstm_settings(cfg.lc_bilstm.preset, &tcfg);
            train_and_save(&data, mcfg, &tcfg, out)
        }
        _ => train_and_save(&data, aoi_config(anchors, cfg), &tcfg, out),
    }
}

/// Writes `out/provenance.json`: the recordings that trained and validated the model (and
/// the dataset file, when one was used).
fn write_provenance(out: &Path, dataset: Option<&Path>, records: &[Provenance]) -> Result<()> {
    let v = serde_json::json!({
        "dataset": dataset.map(|p| p.display().to_string()),
        "recordings": records,
    });
    let path = out.join("provenance.json");
    std::fs::write(&path, serde_json::to_string_pretty(&v)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))
}

/// Trains `net` on the training recordings of the dataset file `path` (whole, each by its
/// weight), selects on its validation recordings, and saves the model in `out` with its
/// provenance. All recordings need a reference, the same anchors and an IMU; they are put
/// on the first training recording's grid rate.
pub fn train_dataset(
    net: MethodId,
    path: &Path,
    seed: u64,
    cfg: &RunConfig,
    out: &Path,
) -> Result<TrainSummary> {
    if !net.is_learned() {
        bail!("`{net}` is not a learned method (aoi-fusionnet, aoi-fusionnet-dgan or lc-bilstm)");
    }
    cfg.validate()?;
    let dataset = Dataset::from_path(path)?;
    let mut loaded: Vec<(Role, usize, Labeled, Provenance)> = Vec::new();
    let mut grid_hz = cfg.grid.rate_hz;
    for role in [Role::Train, Role::Validate] {
        for (i, e) in dataset.entries(role).iter().enumerate() {
            let what = format!("{}: [[{role}]] entry {}", path.display(), i + 1);
            let l = e.source.load(e.seed, |m| eprintln!("      {m} ({what})"))?;
            if l.recording.truth.is_empty() {
                bail!(
                    "{what} ({}) has no reference trajectory (truth.csv) to train or validate on",
                    l.name
                );
            }
            let mut pcfg = cfg.pipeline(Some(&l.recording));
            // one grid for all: the model's step is the first training recording's
            let hz = *grid_hz.get_or_insert(pcfg.grid.rate_hz);
            pcfg.grid.rate_hz = hz;
            let labeled = Labeled::prepare(&l.recording, &pcfg)
                .with_context(|| format!("{what} ({})", l.name))?;
            let steps = labeled.prep.grid.len();
            let rec = Provenance {
                role,
                name: l.name.clone(),
                sha256: content_sha256(&e.source, l.scenario.as_ref(), e.seed)?,
                steps,
                weight: e.weight,
            };
            loaded.push((role, i, labeled, rec));
        }
    }
    let first = &loaded[0].2.prep.grid;
    for (role, i, l, rec) in &loaded {
        let g = &l.prep.grid;
        if g.anchor_ids != first.anchor_ids {
            bail!(
                "{}: [[{role}]] entry {} ({}) has anchors {:?}, the first training recording {:?}: \
                 a model with per-anchor embeddings learns one layout",
                path.display(), i + 1, rec.name, g.anchor_ids, first.anchor_ids
            );
        }
        if g.imu.is_none() {
            bail!(
                "{}: [[{role}]] entry {} ({}) has no usable IMU",
                path.display(),
                i + 1,
                rec.name
            );
        }
    }
    fn part(l: &Labeled) -> Part<'_> {
        Part {
            grid: &l.prep.grid,
            reference: &l.reference,
            uwb_fix_m: &l.prep.uwb.estimate.pos_m,
            steps: 0..l.prep.grid.len(),
        }
    }
    let of = |r: Role| loaded.iter().filter(move |x| x.0 == r);
    let mut val = of(Role::Validate).map(|x| part(&x.2));
    let data = TrainingData {
        train: of(Role::Train).map(|x| part(&x.2)).collect(),
        weights: of(Role::Train).map(|x| x.3.weight).collect(),
        val: val.next().expect("a dataset has a validation entry"),
        extra_val: val.collect(),
        augment: None,
    };
    let anchors = first.anchor_ids.len();
    let (epochs, best_epoch, wall_s, best_val_endpoint_m) =
        fit_and_save(net, data, anchors, cfg, seed, out)?;
    let records: Vec<Provenance> = loaded.into_iter().map(|x| x.3).collect();
    write_provenance(out, Some(path), &records)?;
    Ok(TrainSummary {
        epochs,
        best_epoch,
        wall_s,
        best_val_endpoint_m,
        source_name: path.display().to_string(),
        extra_rides: 0,
    })
}

/// Trains a network of config `C`, saves it in `out` and returns its [`summary`].
fn train_and_save<C: NetConfig>(
    data: &TrainingData,
    net: C,
    tcfg: &TrainConfig,
    out: &Path,
) -> Result<(usize, usize, f64, f64)> {
    let t = aoifusion_nn::training::train(data, net, tcfg, true)?;
    aoifusion_nn::training::save(&t, out)?;
    Ok(summary(&t.log, t.best_epoch))
}

/// Epochs run, best epoch, training wall time and best validation endpoint error of a log.
fn summary(log: &[EpochLog], best_epoch: usize) -> (usize, usize, f64, f64) {
    let best = log
        .iter()
        .map(|l| l.val_endpoint_m)
        .fold(f64::INFINITY, f64::min);
    (
        log.len(),
        best_epoch,
        log.last().map_or(0.0, |l| l.elapsed_s),
        best,
    )
}

/// Where a prediction's chained positions start.
#[derive(Debug, Clone, PartialEq)]
pub struct PredictionStart {
    /// The first predicted grid step.
    pub step: usize,
    /// The position there, local frame, m.
    pub pos_m: Vec3,
    /// Where it came from: `reference`, or the classical method whose estimate it is.
    pub from: String,
}

/// The start of a prediction over the whole recording: the reference at the first step when
/// the recording has one; else the first step of the tightly coupled smoother (`tc-rts`)
/// where the IMU allows it, or of the robust multilateration (`uwb-robust`).
pub fn prediction_start(
    rec: &Recording,
    prep: &Prepared,
    reference: &GridReference,
    pcfg: &PipelineConfig,
) -> Result<PredictionStart> {
    if let Some(p) = reference.at(0) {
        return Ok(PredictionStart {
            step: 0,
            pos_m: p,
            from: "reference".into(),
        });
    }
    let method = if crate::run::why_cannot_run(MethodId::TcRts, rec, prep).is_none() {
        MethodId::TcRts
    } else {
        MethodId::UwbRobust
    };
    let classical = method.classical().expect("a classical method");
    let est = run_methods(rec, prep, &[classical], pcfg)?.remove(0);
    let (step, pos_m) = est
        .pos_m
        .iter()
        .enumerate()
        .find_map(|(k, p)| p.map(|p| (k, p)))
        .with_context(|| {
            format!("`{method}` has no position anywhere to start the prediction from")
        })?;
    Ok(PredictionStart {
        step,
        pos_m,
        from: method.name().into(),
    })
}

/// What a prediction produced, with the recording prepared at the model's grid rate and its
/// reference there.
type PredictionRun = (Prediction, Prepared, GridReference, PredictionStart);

/// Loads a model folder of config `C` and predicts from `start` to the recording's end.
fn predict_with<C: NetConfig>(
    model: &Path,
    rec: &Recording,
    pcfg: &mut PipelineConfig,
    window: usize,
    method: &str,
) -> Result<PredictionRun> {
    let (net, norm, _) = aoifusion_nn::training::load::<C>(model)?;
    pcfg.grid.rate_hz = 1.0 / norm.dt_s;
    let prep = prepare(rec, pcfg)?;
    let reference = GridReference::from_recording(rec, &prep.grid);
    let start = prediction_start(rec, &prep, &reference, pcfg)?;
    let pred = aoifusion_nn::inference::predict(
        &net,
        &norm,
        &prep.grid,
        &prep.uwb.estimate.pos_m,
        start.pos_m,
        start.step..prep.grid.len(),
        window,
        method,
    )?;
    Ok((pred, prep, reference, start))
}

/// What `predict` wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct PredictOutcome {
    /// The trajectory file.
    pub trajectory: PathBuf,
    /// The gate weights file, for a network with a gate.
    pub gates: Option<PathBuf>,
    /// Grid steps predicted.
    pub steps: usize,
    /// Where the chained positions start.
    pub start: PredictionStart,
}

/// Applies the model in `model` to the recording in `recording`; writes into `out`.
pub fn predict(
    model: &Path,
    recording: &Path,
    out: &Path,
    cfg: &RunConfig,
) -> Result<PredictOutcome> {
    cfg.validate()?;
    let method = aoifusion_nn::training::saved_method(model)?;
    let learned: MethodId = method
        .parse()
        .ok()
        .filter(|m: &MethodId| m.is_learned())
        .with_context(|| {
            format!(
                "{}: unknown method `{method}`",
                model.join("config.json").display()
            )
        })?;
    let rec = crate::source::load_recording(recording)?;
    let mut pcfg = cfg.pipeline(Some(&rec));
    let window = cfg.evaluation.window_steps;
    let (pred, prep, reference, start) = match learned {
        MethodId::LcBiLstm => {
            predict_with::<BiLstmConfig>(model, &rec, &mut pcfg, window, &method)?
        }
        _ => predict_with::<ModelConfig>(model, &rec, &mut pcfg, window, &method)?,
    };
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let trajectory = out.join(format!("trajectory_{method}.csv"));
    let reference = (!reference.is_empty()).then_some(&reference);
    tables::write_trajectory_csv(&trajectory, &prep.grid, reference, &pred.estimate)?;
    tables::write_trajectory_tum(
        &trajectory.with_extension("tum"),
        &prep.grid,
        &pred.estimate,
    )?;
    if let Some(r) = reference {
        tables::write_reference_tum(&out.join("reference.tum"), &prep.grid, r)?;
    }
    let [x, y, z] = [start.pos_m.x, start.pos_m.y, start.pos_m.z];
    let doc = serde_json::json!({
        "model": model.display().to_string(),
        "recording": recording.display().to_string(),
        "method": method,
        "start_step": start.step,
        "start_position_m": [x, y, z],
        "start_from": start.from,
    });
    std::fs::write(
        out.join("predict.json"),
        serde_json::to_string_pretty(&doc)? + "\n",
    )?;
    let gates = if pred.alpha.iter().any(Option::is_some) {
        let path = out.join(format!("gates_{method}.csv"));
        write_gates(&path, &prep, &pred)?;
        Some(path)
    } else {
        None
    };
    Ok(PredictOutcome {
        trajectory,
        gates,
        steps: prep.grid.len() - start.step,
        start,
    })
}
