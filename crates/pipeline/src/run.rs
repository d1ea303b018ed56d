//! One run: load or simulate, preprocess, estimate every method (classical and learned),
//! evaluate, and write the run folder (docs/outputs.md).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use aoifusion_core::{Recording, SolutionSpread};
use aoifusion_estimate::Estimate;
use aoifusion_eval::pipeline::{evaluate_all, Method, PipelineConfig, Prepared};
use aoifusion_eval::protocol::{MetricsRow, StepError};
use aoifusion_eval::tables;
use aoifusion_eval::Reference;
use aoifusion_io::write_recording;
use aoifusion_nn::residual::GeneratorKind;
use aoifusion_preprocess::TimeGrid;
use serde::Serialize;

use crate::config::RunConfig;
use crate::estimator::{Classical, Estimator, FitData, Predictor};
use crate::learned::FittedNetwork;
use crate::learned::{aoi_config, augment_settings, run_learned, Labeled};
use crate::learned_motion::{motion_estimate, motion_network};
use crate::method::{MethodId, MethodSelection};
use crate::setup::{extra_rides, train_config};
use crate::source::Source;
use aoifusion_nn::model::ModelConfig;

/// What to run.
#[derive(Debug, Clone)]
pub struct RunRequest {
    /// Where the recording comes from.
    pub source: Source,
    /// Seed of the simulation and of the learned methods.
    pub seed: u64,
    /// The methods, in the order given, or every method that can run.
    pub methods: MethodSelection,
    /// Every setting.
    pub config: RunConfig,
    /// The run folder.
    pub out: PathBuf,
    /// Write the HTML report at the end.
    pub report: bool,
    /// The command line, for run.json.
    pub command: String,
    /// No stage lines on the console (a batch shows its own progress).
    pub quiet: bool,
    /// Trained model folders (`aoifusion train`) evaluated on the test segment beside the
    /// methods, without training, each as `<method>@<folder name>`.
    pub models: Vec<PathBuf>,
    /// Put before its notes and warnings on the console (a batch names the recording, as its
    /// runs print side by side); `None`: no prefix.
    pub label: Option<String>,
}

/// Prints a `kind: text` line (`note`, `warning`) on stderr, after `label` when there is one.
fn say(label: Option<&str>, kind: &str, text: &str) {
    match label {
        Some(l) => eprintln!("{l}: {kind}: {text}"),
        None => eprintln!("{kind}: {text}"),
    }
}

/// What a run produced.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    /// The metrics table as Markdown (also in metrics.md); empty without a reference.
    pub metrics_markdown: String,
    /// False when the recording had no reference (no metrics were written).
    pub evaluated: bool,
    /// The report's index.html, when one was written.
    pub report_index: Option<PathBuf>,
    /// Seconds from start to end.
    pub wall_time_s: f64,
}

/// Where `run` got its recording and what it found, written as run.json.
#[derive(Serialize)]
struct Provenance {
    command: String,
    version: String,
    config: String,
    source: String,
    seed: Option<u64>,
    methods: Vec<String>,
    grid_hz: f64,
    window_steps: usize,
    grid_steps: usize,
    split_steps: [usize; 3],
    test_start_s: f64,
    test_end_s: f64,
    share_steps_below_4_anchors: f64,
    ranges_merged_into_one_step: usize,
    imu: Option<ImuReport>,
    #[serde(skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    skipped_methods: std::collections::BTreeMap<String, String>,
    method_info: std::collections::BTreeMap<String, aoifusion_core::MethodInfo>,
    /// The output name of every estimate (`trajectory_<name>.csv`), in table order.
    outputs: Vec<String>,
    /// False when the recording had no reference: no metrics were written.
    evaluated: bool,
    /// Where the learned methods' chained positions start, when any ran.
    #[serde(skip_serializing_if = "Option::is_none")]
    learned_start: Option<String>,
    wall_time_s: f64,
    /// Peak resident memory of the process when run.json was written, MiB (Linux only).
    #[serde(skip_serializing_if = "Option::is_none")]
    peak_resident_mib: Option<f64>,
}

#[derive(Serialize)]
struct ImuReport {
    rest_end_s: f64,
    gyro_bias_b_radps: [f64; 3],
    accel_bias_b_mps2: [f64; 3],
    yaw0_rad: f64,
    yaw0_declared: bool,
    bias_a0_mps2: Option<[f64; 3]>,
    bias_a1_mps3: Option<[f64; 3]>,
    bias_skipped: Option<String>,
    calibrated_at_rest: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    accel_noise_in_motion: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    gyro_noise_in_motion: Option<f64>,
}

fn stage(n: usize, total: usize, what: &str, start: &Instant) {
    eprintln!(
        "[{n}/{total}] {what} ({:.1} s)",
        start.elapsed().as_secs_f64()
    );
}

/// Runs the main job: estimates every requested method and writes the run folder.
pub fn run(req: &RunRequest) -> Result<RunOutcome> {
    let start = Instant::now();
    let stage = |n: usize, total: usize, what: &str, start: &Instant| {
        if !req.quiet {
            stage(n, total, what, start);
        }
    };
    let (out, seed, cfg) = (req.out.as_path(), req.seed, &req.config);
    cfg.validate()?;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let loaded = req.source.load(seed, |what| stage(1, 5, what, &start))?;
    let rec = loaded.recording;
    // a recording is read as is; a simulation is also written into the output folder
    let (source_name, seed_used) = match &loaded.scenario {
        None => (loaded.name, None),
        Some(scenario) => {
            let dir = out.join("recording");
            write_recording(&dir, &rec)
                .with_context(|| format!("cannot write {}", dir.display()))?;
            std::fs::write(out.join("scenario.toml"), scenario.to_toml())?;
            (format!("scenario {}", scenario.name), Some(seed))
        }
    };
    let pcfg = cfg.pipeline(Some(&rec));
    stage(
        2,
        5,
        "preprocessing (grid, multilateration, IMU calibration, bias optimization)",
        &start,
    );
    let main = Labeled::prepare(&rec, &pcfg)?;
    let prep = &main.prep;
    // the learned methods' targets and the evaluation share one interpolation
    let reference = Reference::with_grid(&rec, main.reference.clone());
    let label = req.label.as_deref();
    if let Some(why) = &prep.imu_unusable {
        let text = format!("the IMU cannot be used ({why}); methods that need it will refuse");
        say(label, "warning", &text);
    }
    if let Some(info) = prep.imu.as_ref().and_then(|i| i.bias_skipped.as_ref()) {
        // the fit corrects the strapdown (lc-akf, the networks' IMU input); the tightly
        // coupled filters estimate their biases in the state either way
        let text = format!(
            "the strapdown's accelerometer bias fit was skipped ({info}); lc-akf and the \
             networks' IMU input go without it, the tightly coupled filters estimate the \
             biases themselves"
        );
        say(label, "note", &text);
    }
    let (methods, skipped) = runnable_methods(&req.methods, &rec, prep)?;
    for (m, why) in &skipped {
        match label {
            Some(l) => eprintln!("{l}: skipping {m}: {why}"),
            None => eprintln!("      skipping {m}: {why}"),
        }
    }
    if let Some(note) = rangefinder_note(&rec, &methods, cfg)? {
        say(label, "note", &note);
    }
    let classical: Vec<Method> = methods.iter().filter_map(|m| m.classical()).collect();
    let learned: Vec<MethodId> = methods.iter().copied().filter(|m| m.is_learned()).collect();
    let names: Vec<&str> = classical
        .iter()
        .map(|m| m.name())
        .chain(learned.iter().map(|l| l.name()))
        .collect();
    stage(3, 5, &format!("estimating: {}", names.join(", ")), &start);
    let classical = Classical {
        rec: rec.sensors(),
        methods: classical,
        cfg: pcfg,
    };
    let data = FitData {
        main: &main,
        extra: &[],
    };
    let mut estimates = classical.fit(&data)?.predict(&data)?;
    if !learned.is_empty() {
        let extra = extra_rides(loaded.scenario.as_ref(), seed, cfg, &pcfg)?;
        let ctx = LearnedRun {
            rec: rec.sensors(),
            anchors: rec.anchors.len(),
            main: &main,
            extra: &extra,
            cfg,
            pcfg: &pcfg,
            seed,
            out,
        };
        estimates.extend(learned_estimates(&learned, &ctx)?);
    }
    for m in &req.models {
        eprintln!("      applying the trained model {}", m.display());
        let window = cfg.evaluation.window_steps;
        estimates.extend(crate::train::apply_saved(
            m,
            rec.sensors(),
            &main,
            &pcfg,
            window,
        )?);
    }
    for e in &estimates {
        if let Some(spread) = e.info.solution_spread.as_ref().filter(|s| s.undetermined()) {
            say(label, "warning", &spread_warning(&e.method, spread));
        }
    }
    let evaluated = match &reference {
        Some(reference) => {
            stage(
                4,
                5,
                "evaluating (absolute and window-relative protocols on the test segment)",
                &start,
            );
            Some(evaluate(prep, reference, &estimates, &pcfg, label))
        }
        None => {
            stage(4, 5, "no evaluation: the recording has no reference (truth.csv), so no metrics are written", &start);
            None
        }
    };
    stage(
        5,
        5,
        &format!(
            "writing {}{}",
            out.display(),
            if req.report { " and the report" } else { "" }
        ),
        &start,
    );
    tables::write_imu_steps_csv(&out.join("imu_steps.csv"), &prep.grid)?;
    let md = match &evaluated {
        Some(evaluated) => write_metrics(out, &prep.grid, evaluated)?,
        None => {
            // files of an earlier run in the same folder would pass for this one's
            for f in METRICS_FILES {
                let _ = std::fs::remove_file(out.join(f));
            }
            String::new()
        }
    };
    write_trajectories(out, prep, reference.as_ref(), &estimates)?;
    let mut prov = provenance(
        prep,
        &source_name,
        seed_used,
        &names,
        cfg,
        &pcfg,
        &req.command,
        start.elapsed().as_secs_f64(),
    );
    prov.outputs = estimates.iter().map(|e| e.method.clone()).collect();
    prov.evaluated = reference.is_some();
    prov.learned_start = (!learned.is_empty()).then(|| LEARNED_START.to_string());
    prov.skipped_methods = skipped
        .iter()
        .map(|(m, why)| (m.name().to_string(), why.clone()))
        .collect();
    prov.method_info = estimates
        .iter()
        .filter(|e| !e.info.is_empty())
        .map(|e| (e.method.clone(), e.info.clone()))
        .collect();
    std::fs::write(
        out.join("run.json"),
        serde_json::to_string_pretty(&prov)? + "\n",
    )?;
    let report_index = if req.report {
        Some(aoifusion_report::write_report(out)?.index)
    } else {
        None
    };
    Ok(RunOutcome {
        metrics_markdown: md,
        evaluated: reference.is_some(),
        report_index,
        wall_time_s: start.elapsed().as_secs_f64(),
    })
}

/// What the learned methods of a run train and predict on.
struct LearnedRun<'a> {
    /// The recording's sensors.
    rec: aoifusion_core::Sensors<'a>,
    /// Its anchor count.
    anchors: usize,
    /// The recording, prepared, with its reference.
    main: &'a Labeled,
    /// The extra rides.
    extra: &'a [Labeled],
    /// The run's settings.
    cfg: &'a RunConfig,
    /// The pipeline's settings.
    pcfg: &'a PipelineConfig,
    /// The run's seed.
    seed: u64,
    /// The run folder.
    out: &'a Path,
}

/// Trains and runs the `learned` methods, in order: each network once, one AoI-FusionNet
/// with the variance head for `aoi-fusionnet` and the learned-motion methods together.
fn learned_estimates(learned: &[MethodId], ctx: &LearnedRun) -> Result<Vec<Estimate>> {
    let (main, extra, cfg, pcfg, seed, out) =
        (ctx.main, ctx.extra, ctx.cfg, ctx.pcfg, ctx.seed, ctx.out);
    let tcfg = train_config(cfg, seed);
    let mut estimates = Vec::new();
    let preset = cfg.lc_bilstm.preset;
    let aoi = aoi_config(ctx.anchors, cfg);
    let augment = augment_settings(
        cfg.augment.generator,
        Some(GeneratorKind::Diffusion),
        cfg,
        seed,
    );
    let with_motion = learned.iter().any(|m| m.motion_filter().is_some());
    // the learned-motion methods' network, trained once (also aoi-fusionnet's, whose
    // increments it trains exactly as without its variance head)
    let shares =
        |m: MethodId| m.motion_filter().is_some() || (m == MethodId::AoiFusionNet && with_motion);
    let mut motion: Option<FittedNetwork<ModelConfig>> = None;
    let data = FitData { main, extra };
    for &l in learned {
        let validating = extra
            .iter()
            .filter(|l| l.prep.split.train.is_empty())
            .count();
        let with = |k: usize| {
            if k > 0 {
                format!(" and {k} extra rides")
            } else {
                String::new()
            }
        };
        if !shares(l) || motion.is_none() {
            let shared = if shares(l) {
                " (with the variance head; one network for the learned-motion methods)"
            } else {
                ""
            };
            eprintln!(
                "      training {}{shared} on the training part{} (validation: the next 15 %{})",
                l.name(),
                with(extra.len() - validating),
                with(validating)
            );
        }
        if !shares(l) {
            estimates.push(run_learned(
                l,
                main,
                extra,
                &tcfg,
                aoi,
                preset,
                augment.as_ref(),
                out,
                true,
            )?);
            continue;
        }
        if motion.is_none() {
            // named as aoi-fusionnet's model where it is that too
            let name = if learned.contains(&MethodId::AoiFusionNet) {
                MethodId::AoiFusionNet.name()
            } else {
                l.name()
            };
            let fitted = motion_network(name, aoi, &tcfg, out, true)
                .fit(&data)
                .with_context(|| format!("training {name}"))?;
            motion = Some(fitted);
        }
        let fitted = motion.as_ref().expect("trained above");
        estimates.push(if l == MethodId::AoiFusionNet {
            fitted.predict(&data)?.remove(0)
        } else {
            motion_estimate(l, ctx.rec, &data, pcfg, fitted, &l.output_name(cfg))?
        });
    }
    Ok(estimates)
}

/// The rows of a run folder's `metrics.json` (what `generalize` and `run --dataset` table).
pub fn read_metrics(out: &Path) -> Result<Vec<serde_json::Value>> {
    let path = out.join("metrics.json");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| path.display().to_string())
}

/// The files of the evaluation, written only when the recording has a reference.
pub const METRICS_FILES: [&str; 4] = ["metrics.json", "metrics.csv", "metrics.md", "errors.csv"];

/// How the learned methods place their chained increments in a run (the evaluation
/// protocols).
const LEARNED_START: &str = "the reference at the test segment's first step";

/// What a user is told when the smoother's starts end in trajectories that fit the
/// measurements about as well but lie apart ([`SolutionSpread::undetermined`]).
fn spread_warning(method: &str, s: &SolutionSpread) -> String {
    format!(
        "`{method}`: {} of its {} other smoothed starts fit the measurements about as well \
         (robust misfit within {}) and end {:.2} m RMS from its trajectory ({:.2} m at one \
         step), beyond the {:.2} m its covariance states: these measurements leave the \
         trajectory undetermined, and its error may be that large (`solution_spread` in \
         run.json)",
        s.runs_within_margin,
        s.runs - 1,
        s.misfit_margin,
        s.rms_distance_m,
        s.max_distance_m,
        s.stated_sigma_m,
    )
}

/// Evaluates every estimate, warning about rows with nothing scored.
fn evaluate(
    prep: &Prepared,
    reference: &Reference,
    estimates: &[Estimate],
    pcfg: &PipelineConfig,
    label: Option<&str>,
) -> Vec<(MetricsRow, Vec<StepError>)> {
    let evaluated = evaluate_all(prep, reference, estimates, pcfg);
    for e in estimates {
        let empty: Vec<&str> = evaluated
            .iter()
            .filter(|(r, _)| r.method == e.method && r.n_steps == 0)
            .map(|(r, _)| r.protocol.as_str())
            .collect();
        if empty.is_empty() {
            continue;
        }
        let why = if e.pos_m.iter().all(Option::is_none) {
            "it has no estimate at any step of the recording"
        } else {
            "no step of the scored segment has both an estimate and a reference"
        };
        let text = format!(
            "nothing scored for `{}` under `{}` ({why}); its rows hold NaN",
            e.method,
            empty.join("`, `")
        );
        say(label, "warning", &text);
    }
    evaluated
}

/// Writes metrics.json, metrics.csv, metrics.md and errors.csv; returns the Markdown table.
fn write_metrics(
    out: &Path,
    grid: &TimeGrid,
    evaluated: &[(MetricsRow, Vec<StepError>)],
) -> Result<String> {
    let rows: Vec<MetricsRow> = evaluated.iter().map(|(r, _)| r.clone()).collect();
    tables::write_metrics_json(&out.join("metrics.json"), &rows)?;
    tables::write_metrics_csv(&out.join("metrics.csv"), &rows)?;
    let md = tables::metrics_markdown(&rows);
    std::fs::write(out.join("metrics.md"), &md)?;
    tables::write_errors_csv(&out.join("errors.csv"), grid, evaluated)?;
    Ok(md)
}

/// Writes the fixes, every estimate as CSV and TUM, and the reference as TUM when there is
/// one.
pub fn write_trajectories(
    out: &Path,
    prep: &Prepared,
    reference: Option<&Reference>,
    estimates: &[Estimate],
) -> Result<()> {
    let grid = &prep.grid;
    tables::write_fixes_csv(&out.join("fixes_uwb-only.csv"), grid, &prep.uwb.fixes)?;
    let on_grid = reference.map(|r| &r.on_grid);
    for e in estimates {
        let stem = format!("trajectory_{}", e.method);
        tables::write_trajectory_csv(&out.join(format!("{stem}.csv")), grid, on_grid, e)?;
        tables::write_trajectory_tum(&out.join(format!("{stem}.tum")), grid, e)?;
    }
    match on_grid {
        Some(r) => tables::write_reference_tum(&out.join("reference.tum"), grid, r)?,
        None => {
            let _ = std::fs::remove_file(out.join("reference.tum"));
        }
    }
    Ok(())
}

/// Why method `m` cannot run on the prepared recording, if it cannot.
pub fn why_cannot_run(m: MethodId, rec: &Recording, prep: &Prepared) -> Option<String> {
    let needs = m.needs();
    if needs.imu && (!rec.meta.has_imu || rec.imu.is_empty()) {
        return Some("it needs an IMU, and the recording has none".into());
    }
    if needs.imu {
        if let Some(why) = &prep.imu_unusable {
            return Some(format!("it needs the IMU, which could not be used: {why}"));
        }
    }
    if needs.reference_for_training && rec.truth.is_empty() {
        return Some(
            "it trains in the run and needs a reference trajectory (truth.csv) to train on, \
             which the recording lacks (apply a trained model with `aoifusion predict`)"
                .into(),
        );
    }
    None
}

/// With `--rangefinder`, an error when the recording has no rangefinder readings for the
/// methods that would use them (their `+rf` rows would be the plain filters'); without it, a
/// note when it has readings that those methods leave unused.
fn rangefinder_note(
    rec: &Recording,
    methods: &[MethodId],
    cfg: &RunConfig,
) -> Result<Option<String>> {
    let users: Vec<&str> = methods
        .iter()
        .filter(|m| m.uses_rangefinder())
        .map(|m| m.name())
        .collect();
    if users.is_empty() {
        return Ok(None);
    }
    let leave = if users.len() == 1 { "leaves" } else { "leave" };
    let users = users.join("`, `");
    match (cfg.imu_filter.rangefinder, rec.height.len()) {
        (true, 0) => bail!(
            "--rangefinder: `{users}` would use the recording's downward rangefinder, and it \
             has none (no height.csv readings)"
        ),
        (false, n) if n > 0 => Ok(Some(format!(
            "the recording has {n} downward rangefinder readings (height.csv) that `{users}` \
             {leave} unused; --rangefinder (or [imu_filter] rangefinder = true) uses them"
        ))),
        _ => Ok(None),
    }
}

/// Methods left out of `--methods all` or `classical`, with why.
type Skipped = Vec<(MethodId, String)>;

/// The methods to run and the skipped ones with their reasons; a listed method that cannot
/// run is an error that names it and the reason.
fn runnable_methods(
    selection: &MethodSelection,
    rec: &Recording,
    prep: &Prepared,
) -> Result<(Vec<MethodId>, Skipped)> {
    match selection {
        MethodSelection::List(methods) => {
            for &m in methods {
                if let Some(why) = why_cannot_run(m, rec, prep) {
                    bail!("method `{m}` cannot run on this recording: {why}");
                }
            }
            Ok((methods.clone(), Vec::new()))
        }
        MethodSelection::All | MethodSelection::Classical => {
            let classical_only = *selection == MethodSelection::Classical;
            let (mut run, mut skipped) = (Vec::new(), Vec::new());
            for m in MethodId::ALL
                .into_iter()
                .filter(|m| !(classical_only && m.is_learned()))
            {
                match why_cannot_run(m, rec, prep) {
                    None => run.push(m),
                    Some(why) => skipped.push((m, why)),
                }
            }
            Ok((run, skipped))
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn provenance(
    prep: &Prepared,
    source: &str,
    seed: Option<u64>,
    methods: &[&str],
    cfg: &RunConfig,
    pcfg: &aoifusion_eval::pipeline::PipelineConfig,
    command: &str,
    wall_time_s: f64,
) -> Provenance {
    let visible = prep.grid.visible_count();
    let below = visible.iter().filter(|&&v| v < 4).count() as f64 / visible.len().max(1) as f64;
    let v3 = |v: aoifusion_core::Vec3| [v.x, v.y, v.z];
    let imu = prep.imu.as_ref().map(|i| ImuReport {
        rest_end_s: i.calibration.rest_end_s,
        gyro_bias_b_radps: v3(i.calibration.gyro_bias_b_radps),
        accel_bias_b_mps2: v3(i.calibration.accel_bias_b_mps2),
        yaw0_rad: i.yaw0_rad,
        yaw0_declared: i.yaw0_declared,
        bias_a0_mps2: i.bias.map(|b| v3(b.a0_mps2)),
        bias_a1_mps3: i.bias.map(|b| v3(b.a1_mps3)),
        bias_skipped: i.bias_skipped.clone(),
        calibrated_at_rest: i.calibrated_at_rest,
        accel_noise_in_motion: i.noise_in_motion.map(|n| n.0),
        gyro_noise_in_motion: i.noise_in_motion.map(|n| n.1),
    });
    let s = &prep.split;
    Provenance {
        command: command.to_string(),
        version: format!("aoifusion {}", env!("CARGO_PKG_VERSION")),
        config: cfg.to_toml(),
        source: source.to_string(),
        seed,
        methods: methods.iter().map(|m| m.to_string()).collect(),
        grid_hz: pcfg.grid.rate_hz,
        window_steps: pcfg.window_steps,
        grid_steps: prep.grid.len(),
        split_steps: [s.train.len(), s.val.len(), s.test.len()],
        test_start_s: prep.grid.t_s.get(s.test.start).copied().unwrap_or(f64::NAN),
        test_end_s: prep.grid.t_s.last().copied().unwrap_or(f64::NAN),
        share_steps_below_4_anchors: below,
        ranges_merged_into_one_step: prep.grid.merged_ranges,
        imu,
        skipped_methods: Default::default(),
        method_info: Default::default(),
        outputs: Vec::new(),
        evaluated: false,
        learned_start: None,
        wall_time_s,
        peak_resident_mib: crate::memory::peak_resident_mib(),
    }
}

/// `reproduce`: the whole pipeline on the default scenario with the default settings.
pub fn reproduce(
    seed: u64,
    methods: Vec<MethodId>,
    out: &Path,
    command: &str,
) -> Result<RunOutcome> {
    run(&RunRequest {
        source: Source::default(),
        seed,
        methods: MethodSelection::List(methods),
        config: RunConfig::default(),
        out: out.to_path_buf(),
        report: true,
        command: command.to_string(),
        quiet: false,
        models: Vec::new(),
        label: None,
    })
}
