//! `train` (a network on a recording, a scenario or a [`crate::dataset`], saved as a model
//! folder with its provenance, checkpointed after every epoch and resumable), `predict` (a
//! saved model applied to a recording) and [`apply_saved`] (a saved model on a run's test
//! segment).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use aoifusion_core::Recording;
use aoifusion_core::Vec3;
use aoifusion_estimate::Estimate;
use aoifusion_eval::pipeline::{prepare, run_methods, PipelineConfig, Prepared};
use aoifusion_eval::tables;
use aoifusion_nn::bilstm::BiLstmConfig;
use aoifusion_nn::checkpoint::Checkpointing;
use aoifusion_nn::data::{AnchorInput, Part};
use aoifusion_nn::inference::Prediction;
use aoifusion_nn::model::ModelConfig;
use aoifusion_nn::residual::augment::WindowAugment;
use aoifusion_nn::residual::GeneratorKind;
use aoifusion_nn::training::{EpochLog, NetConfig, TrainConfig, TrainingData};
use aoifusion_preprocess::GridReference;

use crate::config::RunConfig;
use crate::dataset::{content_sha256, sha256_hex, Dataset, Provenance, Role};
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
    /// The network trained.
    pub net: MethodId,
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
    /// False when it stopped before the end as asked, its checkpoint kept.
    pub finished: bool,
}

impl TrainSummary {
    /// A training that stopped as asked before its end.
    fn stopped(net: MethodId) -> Self {
        Self {
            net,
            epochs: 0,
            best_epoch: 0,
            wall_s: 0.0,
            best_val_endpoint_m: f64::NAN,
            source_name: String::new(),
            extra_rides: 0,
            finished: false,
        }
    }
}

/// What `train` trains on.
#[derive(Debug, Clone, PartialEq)]
pub enum TrainFrom {
    /// One recording or scenario: its training part and extra simulated rides.
    Source(Source),
    /// A dataset TOML ([`Dataset`]).
    Dataset(PathBuf),
}

/// A training: what `aoifusion train` asks for.
#[derive(Debug, Clone)]
pub struct TrainRequest {
    /// The network.
    pub net: MethodId,
    /// What it trains on.
    pub from: TrainFrom,
    /// Seed of the simulation and of the training.
    pub seed: u64,
    /// The settings.
    pub config: RunConfig,
    /// The model folder.
    pub out: PathBuf,
    /// Go on from the checkpoint in `out` (see [`resume`]).
    pub resume: bool,
    /// Stop after this many epochs of the schedule, keeping the checkpoint (`None`: train to
    /// the end).
    pub stop_after_epochs: Option<usize>,
}

/// The file in a model folder that holds its training job while it trains.
pub const JOB_FILE: &str = "train_job.json";
/// The checkpoint folder inside a model folder while it trains.
pub const CHECKPOINT_DIR: &str = "checkpoint";

/// A training job as saved for `train --resume`: paths absolute, settings as TOML.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
struct TrainJob {
    net: String,
    seed: u64,
    recording: Option<PathBuf>,
    scenario: Option<String>,
    scenario_file: Option<PathBuf>,
    dataset: Option<PathBuf>,
    config: String,
}

impl TrainJob {
    fn of(req: &TrainRequest) -> Result<Self> {
        let abs = |p: &PathBuf| {
            std::path::absolute(p).with_context(|| format!("cannot resolve {}", p.display()))
        };
        let mut job = TrainJob {
            net: req.net.name().to_string(),
            seed: req.seed,
            recording: None,
            scenario: None,
            scenario_file: None,
            dataset: None,
            config: req.config.to_toml(),
        };
        match &req.from {
            TrainFrom::Source(Source::Recording(p)) => job.recording = Some(abs(p)?),
            TrainFrom::Source(Source::Builtin(n)) => job.scenario = Some(n.clone()),
            TrainFrom::Source(Source::ScenarioFile(p)) => job.scenario_file = Some(abs(p)?),
            TrainFrom::Dataset(p) => job.dataset = Some(abs(p)?),
        }
        Ok(job)
    }

    fn from(&self) -> Result<TrainFrom> {
        Ok(
            match (
                &self.recording,
                &self.scenario,
                &self.scenario_file,
                &self.dataset,
            ) {
                (Some(p), None, None, None) => TrainFrom::Source(Source::Recording(p.clone())),
                (None, Some(n), None, None) => TrainFrom::Source(Source::Builtin(n.clone())),
                (None, None, Some(p), None) => TrainFrom::Source(Source::ScenarioFile(p.clone())),
                (None, None, None, Some(p)) => TrainFrom::Dataset(p.clone()),
                _ => bail!("names no single recording, scenario or dataset"),
            },
        )
    }
}

/// Trains the request's network and saves it in its model folder, writing a checkpoint after
/// every epoch (removed at the end) and the job (`train_job.json`) that [`resume`] reads.
pub fn train(req: &TrainRequest) -> Result<TrainSummary> {
    if !req.net.is_learned() {
        bail!(
            "`{}` is not a learned method (aoi-fusionnet, aoi-fusionnet-dgan or lc-bilstm)",
            req.net
        );
    }
    if req.net.motion_filter().is_some() {
        // the model of a learned-motion method is AoI-FusionNet with its variance head
        let mut r = req.clone();
        r.net = MethodId::AoiFusionNet;
        r.config.aoi_fusionnet.variance_head = true;
        eprintln!(
            "note: `{}` uses an aoi-fusionnet model with the variance head: training that",
            req.net
        );
        return train(&r);
    }
    req.config.validate()?;
    let summary = match &req.from {
        TrainFrom::Source(source) => train_single(req, source)?,
        TrainFrom::Dataset(path) => train_dataset(req, path)?,
    };
    if summary.finished {
        let job = req.out.join(JOB_FILE);
        std::fs::remove_file(&job).with_context(|| format!("cannot remove {}", job.display()))?;
    }
    Ok(summary)
}

/// Goes on with the training whose model folder `out` holds a checkpoint (the job it was
/// started with, its settings included, comes from `out/train_job.json`), to the end or
/// until `stop_after_epochs`; it ends with the same model as an uninterrupted run.
pub fn resume(out: &Path, stop_after_epochs: Option<usize>) -> Result<TrainSummary> {
    let path = out.join(JOB_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| {
        let finished = out.join("model.bpk").exists();
        anyhow::anyhow!(
            "{}: {e}: {}",
            path.display(),
            if finished {
                "this training finished, there is nothing to resume"
            } else {
                "no training to resume (is this a model folder written by `aoifusion train`?)"
            }
        )
    })?;
    let job: TrainJob =
        serde_json::from_str(&text).with_context(|| format!("{}", path.display()))?;
    let req = TrainRequest {
        net: job
            .net
            .parse()
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?,
        from: job.from().with_context(|| format!("{}", path.display()))?,
        seed: job.seed,
        config: RunConfig::from_toml(&job.config).with_context(|| format!("{}", path.display()))?,
        out: out.to_path_buf(),
        // killed before its first epoch ended: nothing to go on from, the job starts again
        resume: aoifusion_nn::checkpoint::exists(&out.join(CHECKPOINT_DIR)),
        stop_after_epochs,
    };
    train(&req)
}

/// The checkpointing of a training of `req` on the recordings `records`.
fn checkpointing(req: &TrainRequest, records: &[Provenance]) -> Checkpointing {
    Checkpointing {
        dir: req.out.join(CHECKPOINT_DIR),
        resume: req.resume,
        data_id: data_id(records),
        stop_after_epochs: req.stop_after_epochs,
    }
}

/// What identifies the data of a training: the recordings' roles, weights and contents
/// (not their names: a resumed job reads them by absolute path), hashed.
fn data_id(records: &[Provenance]) -> String {
    let lines: Vec<String> = records
        .iter()
        .map(|r| format!("{} {} {} {};", r.role, r.weight, r.steps, r.sha256))
        .collect();
    let parts: Vec<&[u8]> = lines.iter().map(|l| l.as_bytes()).collect();
    let hex = sha256_hex(&parts);
    format!("{} recordings, content {}", records.len(), &hex[..16])
}

/// Trains on one source's training part (and extra rides).
fn train_single(req: &TrainRequest, source: &Source) -> Result<TrainSummary> {
    let (cfg, seed) = (&req.config, req.seed);
    let LearningSetup {
        rec,
        name,
        main,
        extra,
        scenario,
        ..
    } = learning_setup(source, seed, cfg)?;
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
        // the ride also follows the rides' settings (speed spread, anchor jitter)
        let mut settings = format!(
            "{} {}",
            cfg.learning.ride_speed_spread, cfg.learning.ride_anchor_jitter_m
        );
        if cfg.learning.ride_randomize {
            settings += " randomized";
        }
        let sha = sha256_hex(&[
            content_sha256(source, scenario.as_ref(), s)?.as_bytes(),
            settings.as_bytes(),
        ]);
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
    let data = training_data(&main, &extra);
    let extra_rides = extra.len();
    fit_and_record(
        req,
        data,
        rec.anchors.len(),
        &records,
        None,
        name,
        extra_rides,
    )
}

/// Trains `net` on `data` (with the residual augmentation its settings ask for) and saves it
/// in `out`: epochs run, best epoch, wall time and best validation endpoint error (`None`:
/// stopped as asked before the end).
fn fit_and_save(
    req: &TrainRequest,
    data: TrainingData,
    anchors: usize,
    ckpt: &Checkpointing,
) -> Result<Option<(usize, usize, f64, f64)>> {
    let (net, cfg, seed, out) = (req.net, &req.config, req.seed, req.out.as_path());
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
    if !req.resume {
        write_job(req)?;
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
            train_and_save(&data, mcfg, &tcfg, ckpt, out)
        }
        _ => train_and_save(&data, aoi_config(anchors, cfg), &tcfg, ckpt, out),
    }
}

/// Writes the job into the (new) model folder, once the data is loaded and checked.
fn write_job(req: &TrainRequest) -> Result<()> {
    std::fs::create_dir_all(&req.out)
        .with_context(|| format!("cannot create {}", req.out.display()))?;
    if aoifusion_nn::checkpoint::exists(&req.out.join(CHECKPOINT_DIR)) {
        eprintln!(
            "note: {} held the checkpoint of an unfinished training; starting afresh",
            req.out.display()
        );
    }
    let job = serde_json::to_string_pretty(&TrainJob::of(req)?)? + "\n";
    let path = req.out.join(JOB_FILE);
    std::fs::write(&path, job).with_context(|| format!("cannot write {}", path.display()))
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
/// provenance. All recordings need a reference and an IMU, and the same anchors unless the
/// anchor input is geometry; they are put on the first training recording's grid rate.
fn train_dataset(req: &TrainRequest, path: &Path) -> Result<TrainSummary> {
    let cfg = &req.config;
    let dataset = Dataset::from_path(path)?;
    let mut loaded: Vec<(Role, String, Labeled, Provenance)> = Vec::new();
    let mut grid_hz = cfg.grid.rate_hz;
    for role in [Role::Train, Role::Validate] {
        for (i, e) in dataset.entries(role).iter().enumerate() {
            let what = e.locate(path, role, i);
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
            loaded.push((role, what, labeled, rec));
        }
    }
    let first = &loaded[0].2.prep.grid;
    for (_, what, l, rec) in &loaded {
        let g = &l.prep.grid;
        // the geometry input has no per-anchor parameters: it trains and validates on any
        // layouts at once
        let geometry = cfg.aoi_fusionnet.anchor_input == AnchorInput::Geometry
            && req.net != MethodId::LcBiLstm;
        if g.anchor_ids != first.anchor_ids && !geometry {
            bail!(
                "{what} ({}) has anchors {:?}, the first training recording {:?}: a model with \
                 per-anchor embeddings learns one layout (with --anchor-input geometry the \
                 recordings may have any anchors)",
                rec.name,
                g.anchor_ids,
                first.anchor_ids
            );
        }
        if g.imu.is_none() {
            bail!("{what} ({}) has no usable IMU", rec.name);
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
    let records: Vec<Provenance> = loaded.iter().map(|x| x.3.clone()).collect();
    let name = path.display().to_string();
    fit_and_record(req, data, anchors, &records, Some(path), name, 0)
}

/// Trains and saves the model of `req` on `data` (checkpointed), then writes the provenance
/// of `records` (and the `dataset` file) beside it: the summary of `train`.
fn fit_and_record(
    req: &TrainRequest,
    data: TrainingData,
    anchors: usize,
    records: &[Provenance],
    dataset: Option<&Path>,
    source_name: String,
    extra_rides: usize,
) -> Result<TrainSummary> {
    let ckpt = checkpointing(req, records);
    let Some((epochs, best_epoch, wall_s, best_val_endpoint_m)) =
        fit_and_save(req, data, anchors, &ckpt)?
    else {
        return Ok(TrainSummary::stopped(req.net));
    };
    write_provenance(&req.out, dataset, records)?;
    Ok(TrainSummary {
        net: req.net,
        epochs,
        best_epoch,
        wall_s,
        best_val_endpoint_m,
        source_name,
        extra_rides,
        finished: true,
    })
}

/// Trains a network of config `C`, saves it in `out` and returns its [`summary`]; `None`
/// when it stopped early as asked (`--stop-after-epochs`), its checkpoint kept.
fn train_and_save<C: NetConfig>(
    data: &TrainingData,
    net: C,
    tcfg: &TrainConfig,
    ckpt: &Checkpointing,
    out: &Path,
) -> Result<Option<(usize, usize, f64, f64)>> {
    let t = match aoifusion_nn::training::train_with_checkpoints(data, net, tcfg, true, Some(ckpt))
    {
        Err(aoifusion_nn::NnError::Stopped(why)) => {
            eprintln!("{why}");
            return Ok(None);
        }
        other => other?,
    };
    aoifusion_nn::training::save(&t, out)?;
    aoifusion_nn::checkpoint::remove(&ckpt.dir)?;
    Ok(Some(summary(&t.log, t.best_epoch)))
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
    warn_of_moved_anchors(&norm, &prep.grid);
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

/// Warns (stderr) when a model with per-anchor embeddings meets anchors of its ids away from
/// where it learned them.
fn warn_of_moved_anchors(
    norm: &aoifusion_nn::data::Normalization,
    grid: &aoifusion_preprocess::TimeGrid,
) {
    let moved = norm.moved_anchors(grid, MOVED_ANCHOR_TOLERANCE_M);
    if let Some(&(id, d)) = moved.iter().max_by(|a, b| a.1.total_cmp(&b.1)) {
        eprintln!(
            "warning: {} of the recording's anchors are more than {MOVED_ANCHOR_TOLERANCE_M} m \
             from where the model learned them (anchor {id}: {d:.1} m); a model with per-anchor \
             embeddings has not seen this layout (docs/results/generalization.md); \
             --anchor-input geometry trains one for any layout",
            moved.len()
        );
    }
}

/// The test-segment prediction of the model saved in `model` on the run's recording `rec`,
/// prepared in `main` (chained from the reference at the segment's first step, as the
/// evaluation protocols do), named `<method>@<model folder name>`: a trained model evaluated
/// beside the run's methods without training. A model with a variance head also gives
/// `tc-rts+net@<folder>` (its displacements in `tc-rts`) where the IMU can be used. The
/// run's grid must be the model's.
pub fn apply_saved(
    model: &Path,
    rec: aoifusion_core::Sensors<'_>,
    main: &Labeled,
    pcfg: &PipelineConfig,
    window: usize,
) -> Result<Vec<Estimate>> {
    let prep = &main.prep;
    let start_m = main
        .reference
        .at(prep.split.test.start)
        .unwrap_or_else(Vec3::zeros);
    let (method, learned) = saved_learned_method(model)?;
    let folder = model
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "model".into());
    let name = format!("{method}@{folder}");
    let context = || format!("applying {}", model.display());
    // the test segment, refused (by the normalization's check) on another grid step
    fn go<C: NetConfig>(
        model: &Path,
        prep: &Prepared,
        start_m: Vec3,
        window: usize,
        name: &str,
    ) -> Result<(Prediction, C::Net, aoifusion_nn::data::Normalization), aoifusion_nn::NnError>
    {
        let (net, norm, _) = aoifusion_nn::training::load::<C>(model)?;
        warn_of_moved_anchors(&norm, &prep.grid);
        let (grid, fixes) = (&prep.grid, &prep.uwb.estimate.pos_m);
        let segment = prep.split.test.clone();
        let p = aoifusion_nn::inference::predict(
            &net, &norm, grid, fixes, start_m, segment, window, name,
        )?;
        Ok((p, net, norm))
    }
    if learned == MethodId::LcBiLstm {
        let (p, _, _) =
            go::<BiLstmConfig>(model, prep, start_m, window, &name).with_context(context)?;
        return Ok(vec![p.estimate]);
    }
    let (p, net, norm) =
        go::<ModelConfig>(model, prep, start_m, window, &name).with_context(context)?;
    let mut out = vec![p.estimate];
    if norm.displacement.is_some() && prep.imu_unusable.is_none() && prep.imu.is_some() {
        let filter = MethodId::TcRtsNet;
        let mut est = crate::learned_motion::fuse_displacements(
            filter.motion_filter().expect("a learned-motion method"),
            rec,
            main,
            pcfg,
            &net,
            &norm,
            window,
        )
        .with_context(context)?;
        est.method = format!("{filter}@{folder}");
        out.push(est);
    }
    Ok(out)
}

/// The method saved in a model folder, as written and as a learned method.
fn saved_learned_method(model: &Path) -> Result<(String, MethodId)> {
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
    Ok((method, learned))
}

/// How far an anchor may lie from where an embedding model learned it before `predict`
/// warns, m.
const MOVED_ANCHOR_TOLERANCE_M: f64 = 0.5;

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
    let (method, learned) = saved_learned_method(model)?;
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
