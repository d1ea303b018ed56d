//! Subcommand implementations.

use std::path::Path;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use aoifusion_core::Recording;
use aoifusion_eval::pipeline::{
    evaluate_all, prepare, run_methods, Method, PipelineConfig, Prepared,
};
use aoifusion_eval::protocol::MetricsRow;
use aoifusion_eval::tables;
use aoifusion_io::{read_recording, summarize, write_recording};
use aoifusion_preprocess::GridConfig;
use aoifusion_sim::Scenario;
use serde::Serialize;

use crate::learned::Learned;
use crate::{
    BenchTarget, Cli, Command, EvalArgs, ImportDataset, ScenarioAction, ScenarioArgs, SourceArgs,
};

/// Runs the parsed command.
pub fn dispatch(cli: Cli) -> Result<()> {
    aoifusion_nn::device::select(aoifusion_nn::device::ComputeDevice::parse(&cli.device)?)?;
    match cli.command {
        Command::Validate { dir } => validate(&dir),
        Command::Simulate {
            scenario,
            seed,
            out,
        } => simulate(&scenario, seed, &out),
        Command::Residuals {
            recording,
            static_dir,
            lag_s,
            bin_m,
            json,
        } => residuals(
            recording.as_deref(),
            static_dir.as_deref(),
            lag_s,
            bin_m,
            json.as_deref(),
        ),
        Command::Import {
            dataset:
                ImportDataset::Hanyang {
                    run,
                    trajectory,
                    out,
                },
        } => import_hanyang(&run, trajectory.as_deref(), &out),
        Command::Scenario {
            action: ScenarioAction::Show { name },
        } => {
            print!("{}", Scenario::builtin_toml(&name)?);
            Ok(())
        }
        Command::Scenario {
            action: ScenarioAction::List,
        } => {
            println!("nordkette  the AvaRange cable-car experiment (default)");
            Ok(())
        }
        Command::Run {
            source,
            seed,
            methods,
            eval,
            out,
            no_report,
        } => run(&source, seed, &methods, &eval, &out, !no_report).map(|_| ()),
        Command::Reproduce {
            seed,
            methods,
            quick,
            out,
        } => reproduce(seed, methods, quick, &out),
        Command::Report { run } => {
            let files = aoifusion_report::write_report(&run)?;
            println!(
                "wrote {} ({} figures)",
                files.index.display(),
                files.figures.len()
            );
            Ok(())
        }
        Command::Bench {
            target: BenchTarget::Estimators,
            source,
            seed,
            methods,
            repeat,
            eval,
            ..
        } => bench(&source, seed, &methods, repeat, &eval),
        Command::Bench {
            target,
            net,
            anchors,
            hidden,
            repeat,
            eval,
            ..
        } => {
            let Some(learned) = Learned::parse(&net) else {
                bail!("unknown --net `{net}` (aoi-fusionnet, aoi-fusionnet-dgan or lc-bilstm)");
            };
            let preset = crate::learned::bilstm_preset(&eval.bilstm_preset)?;
            // LC-Bi-LSTM's width comes from its preset unless --hidden is given
            let hidden = hidden.unwrap_or(match learned {
                Learned::AoiFusionNet | Learned::AoiFusionNetDgan => 128,
                Learned::LcBiLstm => aoifusion_nn::bilstm::BiLstmConfig::new(preset).hidden,
            });
            bench_network(
                target,
                learned,
                preset,
                &aoifusion_nn::bench::BenchShape {
                    batch: eval.batch,
                    window: eval.window,
                    anchors,
                    hidden,
                    context: eval.context_steps,
                },
                repeat,
            )
        }
        Command::Train { net, job } => {
            train_command(&net, &job.source, job.seed, &job.eval, &job.out)
        }
        Command::Predict {
            model,
            recording,
            out,
            eval,
        } => predict_command(&model, &recording, &out, &eval),
        Command::Ablation { job, variants } => {
            ablation(&job.source, job.seed, &job.eval, &job.out, &variants)
        }
        Command::AugmentAblation { job } => {
            crate::residual_models::augment_ablation(&job.source, job.seed, &job.eval, &job.out)
        }
        Command::ResidualModels {
            source,
            static_dir,
            seed,
            generators,
            eval,
            out,
        } => crate::residual_models::residual_models(
            &source,
            static_dir.as_deref(),
            seed,
            &generators,
            &eval,
            &out,
        ),
        Command::Sweep {
            scenario,
            seeds,
            methods,
            protocol,
            eval,
            json,
        } => sweep(
            &scenario,
            &seeds,
            &methods,
            &protocol,
            &eval,
            json.as_deref(),
        ),
    }
}

fn load_scenario(args: &ScenarioArgs) -> Result<Scenario> {
    Ok(match &args.scenario_file {
        Some(path) => Scenario::from_path(path)?,
        None => Scenario::builtin(&args.scenario)?,
    })
}

/// Reads a recording, printing its warnings; errors list every problem.
fn load_recording(dir: &Path) -> Result<Recording> {
    match read_recording(dir) {
        Ok(outcome) => {
            for w in &outcome.warnings {
                eprintln!("{w}");
            }
            Ok(outcome.recording)
        }
        Err(e) => bail!("{e}"),
    }
}

fn validate(dir: &Path) -> Result<()> {
    let rec = load_recording(dir)?;
    print!("{}", summarize(&rec));
    Ok(())
}

fn simulate(args: &ScenarioArgs, seed: u64, out: &Path) -> Result<()> {
    let scenario = load_scenario(args)?;
    let rec = aoifusion_sim::simulate(&scenario, seed)?;
    write_recording(out, &rec)
        .with_context(|| format!("cannot write the recording to {}", out.display()))?;
    eprintln!(
        "wrote {} ({} ranges, {} IMU samples, {} reference samples)",
        out.display(),
        rec.uwb.len(),
        rec.imu.len(),
        rec.truth.len()
    );
    Ok(())
}

fn print_residual_table(title: &str, rows: &[aoifusion_eval::residuals::ResidualStats]) {
    println!("{title}");
    println!(
        "{:<28} {:>7} {:>8} {:>8} {:>7} {:>8} {:>8} {:>8}",
        "group", "n", "mean", "median", "std", "P95|r|", "P99|r|", "outliers"
    );
    for r in rows {
        println!(
            "{:<28} {:>7} {:>8.3} {:>8.3} {:>7.3} {:>8.3} {:>8.3} {:>7.2}%",
            r.group,
            r.n,
            r.mean_m,
            r.median_m,
            r.std_m,
            r.p95_abs_m,
            r.p99_abs_m,
            100.0 * r.outlier_share
        );
    }
}

fn residuals(
    recording: Option<&Path>,
    static_dir: Option<&Path>,
    lag_s: f64,
    bin_m: f64,
    json: Option<&Path>,
) -> Result<()> {
    use aoifusion_eval::residuals::{
        recording_residuals, static_residuals, stats_by_distance, stats_by_group,
    };
    if !(bin_m.is_finite() && bin_m > 0.0) {
        bail!("--bin-m must be a positive number");
    }
    let (res, note) = match (recording, static_dir) {
        (Some(dir), _) => {
            let rec = load_recording(dir)?;
            let (res, outside) = recording_residuals(&rec, lag_s);
            (
                res,
                serde_json::json!({ "recording": dir.display().to_string(), "lag_s": lag_s, "ranges_outside_reference_span": outside }),
            )
        }
        (None, Some(dir)) => {
            let (res, report) = static_residuals(dir).map_err(anyhow::Error::msg)?;
            eprintln!("{} files, {} empty, {} summary rows and {} blank rows skipped, {} garbled rows skipped", report.files, report.empty_files.len(), report.summary_rows, report.blank_rows, report.garbled_rows.len());
            for g in &report.garbled_rows {
                eprintln!("  skipped: {g}");
            }
            (res, serde_json::to_value(&report)?)
        }
        (None, None) => bail!("give --recording DIR or --static DIR"),
    };
    if res.is_empty() {
        bail!("no residual could be computed");
    }
    let groups = stats_by_group(&res);
    let by_distance = stats_by_distance(&res, bin_m);
    print_residual_table("residuals (range minus reference distance), m", &groups);
    println!();
    print_residual_table(&format!("by distance ({bin_m} m bins)"), &by_distance);
    if let Some(path) = json {
        let doc = serde_json::json!({ "source": note, "outlier_threshold_m": aoifusion_eval::residuals::OUTLIER_M, "groups": groups, "by_distance": by_distance });
        std::fs::write(path, serde_json::to_string_pretty(&doc)? + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}

fn import_hanyang(run: &Path, trajectory: Option<&str>, out: &Path) -> Result<()> {
    let imported = aoifusion_io::hanyang::import_dynamic_run(run, trajectory)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    write_recording(out, &imported.recording)
        .with_context(|| format!("cannot write the recording to {}", out.display()))?;
    let per_anchor: Vec<String> = imported
        .ranges_per_anchor
        .iter()
        .map(|(id, n)| format!("{id}: {n}"))
        .collect();
    eprintln!(
        "wrote {} (trajectory {}, ranges per anchor {}, {} reference samples, no IMU)",
        out.display(),
        imported.trajectory,
        per_anchor.join(", "),
        imported.recording.truth.len()
    );
    if imported.out_of_order > 0 {
        eprintln!("warning: {} ranges had a sensor stamp before the previous row of their file; they were sorted into place", imported.out_of_order);
    }
    Ok(())
}

fn parse_methods(names: &[String]) -> Result<Vec<Method>> {
    Ok(split_methods(names)?.0)
}

/// Splits `--methods` into the classical and the learned methods.
fn split_methods(names: &[String]) -> Result<(Vec<Method>, Vec<Learned>)> {
    let mut out = Vec::new();
    let mut learned = Vec::new();
    for n in names.iter().map(|s| s.trim()).filter(|s| !s.is_empty()) {
        if let Some(l) = Learned::parse(n) {
            if !learned.contains(&l) {
                learned.push(l);
            }
            continue;
        }
        let m: Method = n.parse().map_err(|e: String| {
            anyhow::anyhow!(
                "{e}, {}, {}, {}",
                crate::learned::LC_BILSTM,
                crate::learned::AOI_FUSIONNET,
                crate::learned::AOI_FUSIONNET_DGAN,
            )
        })?;
        if !out.contains(&m) {
            out.push(m);
        }
    }
    if out.is_empty() && learned.is_empty() {
        bail!("--methods names no method");
    }
    Ok((out, learned))
}

/// Extra rides of the learned methods on a simulated scenario unless --train-rides says.
const DEFAULT_TRAIN_RIDES: usize = 8;

/// How many of the extra rides validate unless --val-rides says. The run's own validation
/// part holds about four overlapping windows of cruise; selecting and stopping on it kept
/// models from epochs 9-28 that were 2-3 times worse on unseen rides (docs/aoi-fusionnet.md).
const DEFAULT_VAL_RIDES: usize = 2;

/// The extra rides that validate: --val-rides, or [`DEFAULT_VAL_RIDES`] when at least
/// twice as many rides train.
fn validating_rides(eval: &EvalArgs, count: usize) -> usize {
    eval.val_rides.unwrap_or(if count >= 3 * DEFAULT_VAL_RIDES {
        DEFAULT_VAL_RIDES
    } else {
        0
    })
}

/// The extra simulated rides of --train-rides (for a scenario, [`DEFAULT_TRAIN_RIDES`] by
/// default; none for a recording).
fn extra_rides(
    scenario: Option<&aoifusion_sim::Scenario>,
    seed: u64,
    eval: &EvalArgs,
    cfg: &PipelineConfig,
) -> Result<Vec<Prepared>> {
    let count = match (scenario, eval.train_rides) {
        (_, Some(0)) | (None, None) if eval.val_rides.is_some_and(|v| v > 0) => bail!(
            "--val-rides ({}) moves extra rides into validation, but this run has none \
             (they need a simulated scenario and --train-rides above 0)",
            eval.val_rides.unwrap_or(0)
        ),
        (_, Some(0)) | (None, None) => return Ok(Vec::new()),
        (None, Some(_)) => bail!("--train-rides needs a simulated scenario, not a recording"),
        (Some(_), Some(k)) => k,
        (Some(_), None) => DEFAULT_TRAIN_RIDES,
    };
    let scenario = scenario.expect("matched above");
    if !(0.0..0.5).contains(&eval.ride_speed_spread) {
        bail!("--ride-speed-spread must be in [0, 0.5)");
    }
    let rides = crate::learned::ExtraRides {
        count,
        speed_spread: eval.ride_speed_spread,
    };
    let val_rides = validating_rides(eval, count);
    if val_rides >= count {
        bail!("--val-rides ({val_rides}) must be fewer than the extra rides ({count})");
    }
    eprintln!(
        "      simulating {} extra rides ({} training, {val_rides} validating)",
        rides.count,
        rides.count - val_rides
    );
    Ok(crate::learned::simulate_rides(scenario, seed, &rides, cfg)?
        .into_iter()
        .enumerate()
        .map(|(i, (mut p, _))| {
            // a ride trains whole, or (the last --val-rides of them) validates whole; it is
            // never tested on
            let n = p.grid.len();
            let validates = i >= count - val_rides;
            p.split = aoifusion_preprocess::SequenceSplit {
                train: if validates { 0..0 } else { 0..n },
                val: if validates { 0..n } else { n..n },
                test: n..n,
            };
            p
        })
        .collect())
}

fn train_config(eval: &EvalArgs, seed: u64) -> Result<aoifusion_nn::training::TrainConfig> {
    if eval.epochs == 0 || eval.stride == 0 || eval.batch == 0 {
        bail!("--epochs, --stride and --batch must be at least 1");
    }
    Ok(aoifusion_nn::training::TrainConfig {
        window: eval.window,
        stride: eval.stride,
        batch: eval.batch,
        max_epochs: eval.epochs,
        context_steps: eval.context_steps,
        seed,
        ..Default::default()
    })
}

/// Settings for a recording: the grid rate defaults to its UWB rate.
fn pipeline_config(eval: &EvalArgs, rec: Option<&Recording>) -> Result<PipelineConfig> {
    if eval.window == 0 {
        bail!("--window must be at least 1 step");
    }
    let uwb_hz = rec
        .map(|r| r.meta.rates.uwb_hz)
        .filter(|&r| r > 0.0)
        .unwrap_or(20.0);
    let grid_hz = eval.grid_hz.unwrap_or(uwb_hz);
    if !(grid_hz.is_finite() && grid_hz > 0.0) {
        bail!("--grid-hz must be a positive number");
    }
    let mut cfg = PipelineConfig {
        grid: GridConfig { rate_hz: grid_hz },
        window_steps: eval.window,
        ..PipelineConfig::default()
    };
    cfg.robust.max_range_age_steps = eval.range_age;
    if eval.no_gate {
        cfg.robust.gate_m = None;
        cfg.range.ranges.robust.gate_chi2 = f64::INFINITY;
        cfg.range.robust_gate_in_passes = f64::INFINITY;
        cfg.eskf.ranges.robust.gate_chi2 = f64::INFINITY;
    }
    if eval.no_huber {
        cfg.robust.huber_k_m = None;
    }
    cfg.robust.three_anchor_fixes = eval.three_anchor;
    if let Some(v) = &eval.height_prior {
        let (z, sigma) = (v[0], v[1]);
        if !(z.is_finite() && sigma.is_finite() && sigma > 0.0) {
            bail!("--height-prior Z,SIGMA needs a finite Z and a SIGMA > 0");
        }
        cfg.robust.height_prior = Some((z, sigma));
        cfg.range.ranges.height_prior = Some(aoifusion_estimate::measurement::HeightPrior {
            z0_m: z,
            sigma_m: sigma,
        });
        cfg.eskf.ranges.height_prior = cfg.range.ranges.height_prior;
    }
    cfg.range.ranges.bias = match eval.range_bias.as_str() {
        "none" => aoifusion_estimate::range_filter::BiasMode::None,
        "common" => aoifusion_estimate::range_filter::BiasMode::Common,
        "anchor" => aoifusion_estimate::range_filter::BiasMode::PerAnchor,
        other => bail!("--range-bias `{other}` is not one of none, common, anchor"),
    };
    if !(eval.sigma_range.is_finite() && eval.sigma_range > 0.0) {
        bail!("--sigma-range must be a positive number");
    }
    match eval.q_accel.as_str() {
        "auto" => cfg.range.q_accel_auto = true,
        text => match text.parse::<f64>() {
            Ok(q) if q.is_finite() && q > 0.0 => {
                cfg.range.q_accel = q;
                cfg.range.q_accel_auto = false;
            }
            _ => bail!("--q-accel `{text}` is neither `auto` nor a positive number"),
        },
    }
    cfg.eskf.ranges.bias = cfg.range.ranges.bias;
    cfg.range.ranges.sigma_range_m = eval.sigma_range;
    cfg.eskf.ranges.sigma_range_m = eval.sigma_range;
    if eval.passes == 0 {
        bail!("--passes must be at least 1");
    }
    cfg.range.smoother_passes = eval.passes;
    Ok(cfg)
}

/// Where `run` got its recording.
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
    method_info: std::collections::BTreeMap<String, std::collections::BTreeMap<String, String>>,
    wall_time_s: f64,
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
}

fn stage(n: usize, total: usize, what: &str, start: &Instant) {
    eprintln!(
        "[{n}/{total}] {what} ({:.1} s)",
        start.elapsed().as_secs_f64()
    );
}

/// The default method list of `reproduce`: every available method that the recording allows.
const ALL_METHODS: &str =
    "uwb-only,uwb-robust,lc-akf,range-ekf,range-rts,tc-eskf,tc-rts,aoi-fusionnet";

fn reproduce(seed: u64, methods: Option<Vec<String>>, quick: bool, out: &Path) -> Result<()> {
    let methods = match (methods, quick) {
        (Some(m), _) => m,
        (None, true) => "uwb-only,uwb-robust,lc-akf,range-ekf,range-rts,tc-eskf,tc-rts"
            .split(',')
            .map(String::from)
            .collect(),
        (None, false) => ALL_METHODS.split(',').map(String::from).collect(),
    };
    let source = SourceArgs {
        scenario: Some("nordkette".into()),
        scenario_file: None,
        recording: None,
    };
    let eval = EvalArgs {
        window: 200,
        grid_hz: None,
        height_prior: None,
        range_age: 1,
        no_gate: false,
        no_huber: false,
        three_anchor: false,
        range_bias: "none".into(),
        q_accel: "auto".into(),
        sigma_range: 0.15,
        passes: 1,
        epochs: aoifusion_nn::training::DEFAULT_MAX_EPOCHS,
        stride: 20,
        context_steps: aoifusion_nn::training::DEFAULT_CONTEXT_STEPS,
        batch: 64,
        train_rides: None,
        ride_speed_spread: 0.1,
        bilstm_preset: "default".into(),
        val_rides: None,
        no_range_rate: false,
        augment: None,
        alpha_gan: 0.5,
        augment_share: 0.1,
        gen_iterations: 3000,
    };
    let report = run(&source, seed, &methods, &eval, out, true)?;
    if let Some(index) = report {
        println!("report: {}", index.display());
    }
    Ok(())
}

/// Runs the main job; returns the report's index.html when one was written.
fn run(
    source: &SourceArgs,
    seed: u64,
    methods: &[String],
    eval: &EvalArgs,
    out: &Path,
    with_report: bool,
) -> Result<Option<std::path::PathBuf>> {
    let start = Instant::now();
    let (methods, learned) = split_methods(methods)?;
    pipeline_config(eval, None)?;
    let tcfg = train_config(eval, seed)?;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let loaded = source_recording(source, seed, |what| stage(1, 5, what, &start))?;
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
    let cfg = pipeline_config(eval, Some(&rec))?;
    stage(
        2,
        5,
        "preprocessing (grid, multilateration, IMU calibration, bias optimization)",
        &start,
    );
    let prep = prepare(&rec, &cfg)?;
    if let Some(why) = &prep.imu_unusable {
        eprintln!("warning: the IMU cannot be used ({why}); methods that need it will refuse");
    }
    if let Some(info) = prep.imu.as_ref().and_then(|i| i.bias_skipped.as_ref()) {
        eprintln!("warning: acceleration bias optimization skipped: {info}");
    }
    stage(
        3,
        5,
        &format!(
            "estimating: {}",
            methods
                .iter()
                .map(|m| m.name())
                .chain(learned.iter().map(|l| l.name()))
                .collect::<Vec<_>>()
                .join(", ")
        ),
        &start,
    );
    let mut estimates = run_methods(&rec, &prep, &methods, &cfg)?;
    if !learned.is_empty() {
        let extra = extra_rides(loaded.scenario.as_ref(), seed, eval, &cfg)?;
        let preset = crate::learned::bilstm_preset(&eval.bilstm_preset)?;
        let aoi = crate::learned::aoi_config(rec.anchors.len(), eval);
        let augment = crate::learned::augment_settings(
            eval.augment.as_deref(),
            Some(aoifusion_nn::residual::GeneratorKind::Diffusion),
            eval,
            seed,
        )?;
        for &l in &learned {
            let validating = extra.iter().filter(|p| p.split.train.is_empty()).count();
            let with = |k: usize| {
                if k > 0 {
                    format!(" and {k} extra rides")
                } else {
                    String::new()
                }
            };
            eprintln!(
                "      training {} on the training part{} (validation: the next 15 %{})",
                l.name(),
                with(extra.len() - validating),
                with(validating)
            );
            estimates.push(crate::learned::run_learned(
                l,
                &prep,
                &extra,
                &tcfg,
                aoi,
                preset,
                augment.as_ref(),
                out,
                true,
            )?);
        }
    }
    stage(
        4,
        5,
        "evaluating (absolute and window-relative protocols on the test segment)",
        &start,
    );
    let evaluated = evaluate_all(&prep, &estimates, &cfg);
    let rows: Vec<MetricsRow> = evaluated.iter().map(|(r, _)| r.clone()).collect();
    for r in rows.iter().filter(|r| r.n_steps == 0) {
        let why = if rec.truth.is_empty() {
            "the recording has no reference"
        } else {
            "no step of the segment has both an estimate and a reference"
        };
        eprintln!(
            "warning: nothing scored for `{}` under `{}` ({why}); its row holds NaN",
            r.method, r.protocol
        );
    }
    stage(
        5,
        5,
        &format!(
            "writing {}{}",
            out.display(),
            if with_report { " and the report" } else { "" }
        ),
        &start,
    );
    tables::write_imu_steps_csv(&out.join("imu_steps.csv"), &prep.grid)?;
    tables::write_metrics_json(&out.join("metrics.json"), &rows)?;
    tables::write_metrics_csv(&out.join("metrics.csv"), &rows)?;
    let md = tables::metrics_markdown(&rows);
    std::fs::write(out.join("metrics.md"), &md)?;
    tables::write_errors_csv(&out.join("errors.csv"), &prep.grid, &evaluated)?;
    tables::write_fixes_csv(&out.join("fixes_uwb-only.csv"), &prep.grid, &prep.uwb.fixes)?;
    for e in &estimates {
        tables::write_trajectory_csv(
            &out.join(format!("trajectory_{}.csv", e.method)),
            &prep.grid,
            e,
        )?;
    }
    let mut names: Vec<String> = methods.iter().map(|m| m.name().to_string()).collect();
    names.extend(learned.iter().map(|l| l.name().to_string()));
    let mut prov = provenance(
        &prep,
        &source_name,
        seed_used,
        &names,
        &cfg,
        start.elapsed().as_secs_f64(),
    );
    prov.method_info = estimates
        .iter()
        .filter(|e| !e.info.is_empty())
        .map(|e| (e.method.clone(), e.info.iter().cloned().collect()))
        .collect();
    std::fs::write(
        out.join("run.json"),
        serde_json::to_string_pretty(&prov)? + "\n",
    )?;
    let index = if with_report {
        Some(aoifusion_report::write_report(out)?.index)
    } else {
        None
    };
    print!("{md}");
    eprintln!(
        "done in {:.2} s; outputs in {}",
        start.elapsed().as_secs_f64(),
        out.display()
    );
    Ok(index)
}

fn provenance(
    prep: &Prepared,
    source: &str,
    seed: Option<u64>,
    methods: &[String],
    cfg: &PipelineConfig,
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
    });
    let s = &prep.split;
    Provenance {
        command: std::env::args().collect::<Vec<_>>().join(" "),
        version: format!("aoifusion {}", env!("CARGO_PKG_VERSION")),
        config: format!("{cfg:#?}"),
        source: source.to_string(),
        seed,
        methods: methods.to_vec(),
        grid_hz: cfg.grid.rate_hz,
        window_steps: cfg.window_steps,
        grid_steps: prep.grid.len(),
        split_steps: [s.train.len(), s.val.len(), s.test.len()],
        test_start_s: prep.grid.t_s.get(s.test.start).copied().unwrap_or(f64::NAN),
        test_end_s: prep.grid.t_s.last().copied().unwrap_or(f64::NAN),
        share_steps_below_4_anchors: below,
        ranges_merged_into_one_step: prep.grid.merged_ranges,
        imu,
        method_info: Default::default(),
        wall_time_s,
    }
}

/// Loads the recording a run or bench names: a recording folder or a simulation.
/// A recording read from a folder, or simulated from a scenario (kept, for the provenance).
struct Loaded {
    recording: Recording,
    /// The folder, or `scenario NAME seed S`.
    name: String,
    scenario: Option<Scenario>,
}

/// Reads or simulates the recording a command names; `announce` hears what is being done.
fn source_recording(source: &SourceArgs, seed: u64, announce: impl Fn(&str)) -> Result<Loaded> {
    match (&source.recording, &source.scenario_file) {
        (Some(dir), _) => {
            announce(&format!("reading {}", dir.display()));
            Ok(Loaded {
                recording: load_recording(dir)?,
                name: dir.display().to_string(),
                scenario: None,
            })
        }
        (None, file) => {
            let args = ScenarioArgs {
                scenario: source
                    .scenario
                    .clone()
                    .unwrap_or_else(|| "nordkette".into()),
                scenario_file: file.clone(),
            };
            let scenario = load_scenario(&args)?;
            announce(&format!(
                "simulating scenario `{}` with seed {seed}",
                scenario.name
            ));
            let recording = aoifusion_sim::simulate(&scenario, seed)?;
            Ok(Loaded {
                recording,
                name: format!("scenario {} seed {seed}", scenario.name),
                scenario: Some(scenario),
            })
        }
    }
}

/// Times an AoI-FusionNet training step or inference pass (median of `repeat`, after two
/// untimed warm-up passes).
fn bench_network(
    target: BenchTarget,
    net: Learned,
    preset: aoifusion_nn::bilstm::BiLstmPreset,
    shape: &aoifusion_nn::bench::BenchShape,
    repeat: usize,
) -> Result<()> {
    use aoifusion_nn::bench::{aoi_config, infer_seconds, median, train_step_seconds};
    if repeat == 0
        || shape.batch == 0
        || shape.window == 0
        || shape.anchors == 0
        || shape.hidden == 0
    {
        bail!("--repeat, --batch, --window, --anchors and --hidden must be at least 1");
    }
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let train = target == BenchTarget::TrainStep;
    let what = if train { "train-step" } else { "infer" };
    let times = match net {
        Learned::AoiFusionNet | Learned::AoiFusionNetDgan => {
            let c = aoi_config(shape);
            let t = aoifusion_nn::training::TrainConfig::default();
            if train {
                train_step_seconds(&c, &t, shape, 2, repeat)
            } else {
                infer_seconds(&c, shape, 2, repeat)
            }
        }
        Learned::LcBiLstm => {
            let c = aoifusion_nn::bilstm::BiLstmConfig {
                hidden: shape.hidden,
                ..aoifusion_nn::bilstm::BiLstmConfig::new(preset)
            };
            let t = aoifusion_nn::bilstm::BiLstmConfig::train_config(0);
            if train {
                train_step_seconds(&c, &t, shape, 2, repeat)
            } else {
                infer_seconds(&c, shape, 2, repeat)
            }
        }
    };
    let m = median(&times);
    let (lo, hi) = times
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &t| (a.min(t), b.max(t)));
    println!(
        "{what} of {}: batch {} window {} anchors {} hidden {}, {threads} threads (RAYON_NUM_THREADS), {} runs",
        net.name(),
        shape.batch, shape.window, shape.anchors, shape.hidden, times.len()
    );
    println!("median {m:.4} s (min {lo:.4}, max {hi:.4})");
    if target == BenchTarget::Infer {
        println!("{:.1} windows/s", shape.batch as f64 / m);
    }
    Ok(())
}

fn bench(
    source: &SourceArgs,
    seed: u64,
    methods: &[String],
    repeat: usize,
    eval: &EvalArgs,
) -> Result<()> {
    let methods = parse_methods(methods)?;
    if repeat == 0 {
        bail!("--repeat must be at least 1");
    }
    let Loaded {
        recording: rec,
        name,
        ..
    } = source_recording(source, seed, |_| {})?;
    let cfg = pipeline_config(eval, Some(&rec))?;
    let t = Instant::now();
    let prep = prepare(&rec, &cfg)?;
    let prep_s = t.elapsed().as_secs_f64();
    println!("bench on {name}: {} grid epochs at {} Hz, {} ranges, {} IMU samples; preprocessing {:.3} s", prep.grid.len(), cfg.grid.rate_hz, rec.uwb.len(), rec.imu.len(), prep_s);
    println!(
        "{:<14} {:>10} {:>14} {:>14} {:>16} {:>12}",
        "method", "best s", "epochs/s", "ranges/s", "IMU samples/s", "ms/epoch"
    );
    for m in methods {
        if m == Method::UwbOnly {
            println!(
                "{:<14} runs inside the preprocessing above (its fixes feed lc-akf)",
                m.name()
            );
            continue;
        }
        let mut best = f64::INFINITY;
        for _ in 0..repeat {
            let t = Instant::now();
            match run_methods(&rec, &prep, &[m], &cfg) {
                Ok(_) => best = best.min(t.elapsed().as_secs_f64()),
                Err(e) => {
                    println!("{:<14} skipped: {e}", m.name());
                    break;
                }
            }
        }
        if best.is_finite() {
            let per = |n: usize| n as f64 / best;
            let imu = if rec.imu.is_empty()
                || !matches!(m, Method::TcEskf | Method::TcRts | Method::LcAkf)
            {
                "-".to_string()
            } else {
                format!("{:.0}", per(rec.imu.len()))
            };
            println!(
                "{:<14} {:>10.4} {:>14.0} {:>14.0} {:>16} {:>12.4}",
                m.name(),
                best,
                per(prep.grid.len()),
                per(rec.uwb.len()),
                imu,
                1e3 * best / prep.grid.len() as f64
            );
        }
    }
    Ok(())
}

fn train_command(
    net: &str,
    source: &SourceArgs,
    seed: u64,
    eval: &EvalArgs,
    out: &Path,
) -> Result<()> {
    let Some(learned) = Learned::parse(net) else {
        bail!("unknown --net `{net}` (aoi-fusionnet, aoi-fusionnet-dgan or lc-bilstm)");
    };
    let LearningSetup {
        rec,
        name,
        tcfg,
        prep,
        extra,
        ..
    } = learning_setup(source, seed, eval)?;
    let mut data = crate::learned::training_data(&prep, &extra);
    let default_gen = (learned == Learned::AoiFusionNetDgan)
        .then_some(aoifusion_nn::residual::GeneratorKind::Diffusion);
    let augment =
        crate::learned::augment_settings(eval.augment.as_deref(), default_gen, eval, seed)?;
    if augment.is_some() && learned == Learned::LcBiLstm {
        bail!("--augment applies to aoi-fusionnet only");
    }
    let augmenter = augment
        .as_ref()
        .map(|s| crate::learned::build_augmenter(&data.train, s, true))
        .transpose()?;
    if let Some((a, fit_s, draw_s)) = &augmenter {
        eprintln!(
            "residual generator trained in {fit_s:.1} s, fake residuals drawn in {draw_s:.1} s"
        );
        data.augment = Some(a);
    }
    let (epochs, best_epoch, wall, best) = match learned {
        Learned::AoiFusionNet | Learned::AoiFusionNetDgan => {
            let aoi = crate::learned::aoi_config(rec.anchors.len(), eval);
            train_and_save(&data, aoi, &tcfg, out)?
        }
        Learned::LcBiLstm => {
            let preset = crate::learned::bilstm_preset(&eval.bilstm_preset)?;
            let (mcfg, tcfg) = crate::learned::bilstm_settings(preset, &tcfg);
            train_and_save(&data, mcfg, &tcfg, out)?
        }
    };
    println!("trained {net} on {name} and {} extra rides: {epochs} epochs, best epoch {best_epoch} (validation endpoint error {best:.3} m), {wall:.1} s; model in {}", extra.len(), out.display());
    Ok(())
}

/// What the learned commands start from: the recording, its settings and preparation, and the
/// extra training rides.
pub(crate) struct LearningSetup {
    /// The recording (simulated or read).
    pub rec: Recording,
    /// Its name for messages.
    pub name: String,
    /// Pipeline settings.
    pub cfg: PipelineConfig,
    /// Training settings.
    pub tcfg: aoifusion_nn::training::TrainConfig,
    /// The prepared recording.
    pub prep: Prepared,
    /// Extra training rides.
    pub extra: Vec<Prepared>,
}

/// Loads or simulates the source, prepares it and simulates the extra rides.
pub(crate) fn learning_setup(
    source: &SourceArgs,
    seed: u64,
    eval: &EvalArgs,
) -> Result<LearningSetup> {
    let Loaded {
        recording: rec,
        name,
        scenario,
    } = source_recording(source, seed, |_| {})?;
    let cfg = pipeline_config(eval, Some(&rec))?;
    let tcfg = train_config(eval, seed)?;
    let prep = prepare(&rec, &cfg)?;
    let extra = extra_rides(scenario.as_ref(), seed, eval, &cfg)?;
    Ok(LearningSetup {
        rec,
        name,
        cfg,
        tcfg,
        prep,
        extra,
    })
}

/// Trains a network of config `C`, saves it in `out` and returns its [`summary`].
fn train_and_save<C: aoifusion_nn::training::NetConfig>(
    data: &aoifusion_nn::training::TrainingData,
    net: C,
    tcfg: &aoifusion_nn::training::TrainConfig,
    out: &Path,
) -> Result<(usize, usize, f64, f64)> {
    let t = aoifusion_nn::training::train(data, net, tcfg, true)?;
    aoifusion_nn::training::save(&t, out)?;
    Ok(summary(&t.log, t.best_epoch))
}

/// Epochs run, best epoch, training wall time and best validation endpoint error of a log.
fn summary(
    log: &[aoifusion_nn::training::EpochLog],
    best_epoch: usize,
) -> (usize, usize, f64, f64) {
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

/// Loads a model folder of config `C` and predicts over the whole recording.
fn predict_with<C: aoifusion_nn::training::NetConfig>(
    model: &Path,
    rec: &Recording,
    cfg: &mut PipelineConfig,
    eval: &EvalArgs,
    method: &str,
) -> Result<(aoifusion_nn::inference::Prediction, Prepared)> {
    let (net, norm, _) = aoifusion_nn::training::load::<C>(model)?;
    cfg.grid.rate_hz = 1.0 / norm.dt_s;
    let prep = prepare(rec, cfg)?;
    let pred = aoifusion_nn::inference::predict(
        &net,
        &norm,
        &prep.grid,
        &prep.uwb.estimate.pos_m,
        0..prep.grid.len(),
        eval.window,
        method,
    )?;
    Ok((pred, prep))
}

fn predict_command(model: &Path, recording: &Path, out: &Path, eval: &EvalArgs) -> Result<()> {
    use aoifusion_nn::bilstm::BiLstmConfig;
    use aoifusion_nn::model::ModelConfig;
    use aoifusion_nn::training::saved_method;
    let method = saved_method(model)?;
    let Some(learned) = Learned::parse(&method) else {
        bail!(
            "{}: unknown method `{method}`",
            model.join("config.json").display()
        );
    };
    let rec = load_recording(recording)?;
    let mut cfg = pipeline_config(eval, Some(&rec))?;
    let (pred, prep) = match learned {
        Learned::AoiFusionNet | Learned::AoiFusionNetDgan => {
            predict_with::<ModelConfig>(model, &rec, &mut cfg, eval, &method)?
        }
        Learned::LcBiLstm => predict_with::<BiLstmConfig>(model, &rec, &mut cfg, eval, &method)?,
    };
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let traj = out.join(format!("trajectory_{method}.csv"));
    tables::write_trajectory_csv(&traj, &prep.grid, &pred.estimate)?;
    let mut wrote = traj.display().to_string();
    if pred.alpha.iter().any(Option::is_some) {
        let gates = out.join(format!("gates_{method}.csv"));
        crate::learned::write_gates(&gates, &prep, &pred)?;
        wrote += &format!(" and {}", gates.display());
    }
    println!("wrote {wrote} ({} steps; chained from the reference at the first step, or the origin without one)", prep.grid.len());
    Ok(())
}

/// One row of the ablation: which parts of the model are on.
struct AblationVariant {
    label: &'static str,
    gate: bool,
    aoi: bool,
    weighting: aoifusion_nn::model::AoiWeighting,
    rate: bool,
    context_steps: usize,
}

/// The ablation's variants: ATT x AoI, the literal weighting, and our two additions left out
/// one at a time where the command line has them on (`--no-range-rate`, `--context-steps 0`).
fn ablation_variants(rate: bool, context_steps: usize) -> Vec<AblationVariant> {
    use aoifusion_nn::model::AoiWeighting::{Held, Literal};
    let v = |label, gate, aoi, weighting, rate, context_steps| AblationVariant {
        label,
        gate,
        aoi,
        weighting,
        rate,
        context_steps,
    };
    let c = context_steps;
    let mut out = vec![
        v("att-aoi", true, true, Held, rate, c),
        v("att-noaoi", true, false, Held, rate, c),
        v("noatt-aoi", false, true, Held, rate, c),
        v("noatt-noaoi", false, false, Held, rate, c),
        v("att-aoi-literal", true, true, Literal, rate, c),
    ];
    if rate {
        out.push(v("att-aoi-norate", true, true, Held, false, c));
    }
    if c > 0 {
        out.push(v("att-aoi-nocontext", true, true, Held, rate, 0));
    }
    out
}

fn ablation(
    source: &SourceArgs,
    seed: u64,
    eval: &EvalArgs,
    out: &Path,
    only: &[String],
) -> Result<()> {
    use aoifusion_nn::model::ModelConfig;
    let mut variants = ablation_variants(!eval.no_range_rate, eval.context_steps);
    if let Some(unknown) = only
        .iter()
        .find(|name| !variants.iter().any(|v| v.label == name.as_str()))
    {
        let known: Vec<&str> = variants.iter().map(|v| v.label).collect();
        bail!(
            "unknown ablation variant `{unknown}` (with these settings: {})",
            known.join(", ")
        );
    }
    if !only.is_empty() {
        variants.retain(|v| only.iter().any(|name| name == v.label));
    }
    let LearningSetup {
        rec,
        name,
        cfg,
        tcfg,
        prep,
        extra,
    } = learning_setup(source, seed, eval)?;
    let base = crate::learned::aoi_config(rec.anchors.len(), eval);
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut md = format!("### Ablation on {name} (test segment; m)\n\n| ATT | AoI | weighting | range rate | context steps | protocol | RMSE | MAE | P95 | P99 |\n|---|---|---|---|---|---|---|---|---|---|\n");
    let mut all = Vec::new();
    for v in variants {
        eprintln!("variant {}", v.label);
        let mcfg = ModelConfig {
            use_gate: v.gate,
            use_aoi_decay: v.aoi,
            aoi_weighting: v.weighting,
            use_range_rate: v.rate,
            ..base
        };
        let tcfg = aoifusion_nn::training::TrainConfig {
            context_steps: v.context_steps,
            ..tcfg
        };
        let dir = out.join(v.label);
        std::fs::create_dir_all(&dir)?;
        let (est, _) = crate::learned::train_and_predict(
            &prep,
            &extra,
            &tcfg,
            mcfg,
            crate::learned::AOI_FUSIONNET,
            &dir,
            true,
            None,
        )?;
        for (row, _) in evaluate_all(&prep, &[est], &cfg) {
            let mark = |b: bool| if b { "yes" } else { "no" };
            md.push_str(&format!(
                "| {} | {} | {:?} | {} | {} | {} | {:.3} | {:.3} | {:.3} | {:.3} |\n",
                mark(v.gate),
                mark(v.aoi),
                v.weighting,
                mark(v.rate),
                v.context_steps,
                row.protocol,
                row.rmse_m,
                row.mae_m,
                row.p95_m,
                row.p99_m
            ));
            all.push(serde_json::json!({ "variant": v.label, "att": v.gate, "aoi": v.aoi, "weighting": format!("{:?}", v.weighting), "range_rate": v.rate, "context_steps": v.context_steps, "row": row }));
        }
    }
    write_table(out, "ablation", &md, &all)
}

/// Writes `out/STEM.md` (the table `md`, also printed) and `out/STEM.json` (its `rows`).
pub(crate) fn write_table(
    out: &Path,
    stem: &str,
    md: &str,
    rows: &[serde_json::Value],
) -> Result<()> {
    std::fs::write(out.join(format!("{stem}.md")), md)?;
    std::fs::write(
        out.join(format!("{stem}.json")),
        serde_json::to_string_pretty(rows)? + "\n",
    )?;
    print!("{md}");
    Ok(())
}

/// Parses `A..B` or `a,b,c`.
fn parse_seeds(text: &str) -> Result<Vec<u64>> {
    if let Some((a, b)) = text.split_once("..") {
        let (a, b): (u64, u64) = (
            a.trim().parse().context("bad --seeds start")?,
            b.trim().parse().context("bad --seeds end")?,
        );
        if b <= a {
            bail!("--seeds {text}: the end must be greater than the start");
        }
        return Ok((a..b).collect());
    }
    text.split(',')
        .map(|s| {
            s.trim()
                .parse::<u64>()
                .with_context(|| format!("bad seed `{s}` in --seeds"))
        })
        .collect()
}

#[derive(Serialize)]
struct SweepRow {
    seed: u64,
    share_steps_below_4_anchors: f64,
    #[serde(flatten)]
    row: MetricsRow,
}

fn sweep(
    args: &ScenarioArgs,
    seeds: &str,
    methods: &[String],
    protocol: &str,
    eval: &EvalArgs,
    json: Option<&Path>,
) -> Result<()> {
    let scenario = load_scenario(args)?;
    let seeds = parse_seeds(seeds)?;
    let methods = parse_methods(methods)?;
    let cfg = pipeline_config(eval, None)?;
    if !["absolute", "window-relative"].contains(&protocol) {
        bail!("--protocol must be `absolute` or `window-relative`");
    }
    let bar = indicatif::ProgressBar::new(seeds.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:30} {pos}/{len} seeds, {elapsed} elapsed, eta {eta}",
        )
        .expect("valid template"),
    );
    let mut rows = Vec::new();
    for &seed in &seeds {
        let rec = aoifusion_sim::simulate(&scenario, seed)?;
        let prep = prepare(&rec, &cfg)?;
        let estimates = run_methods(&rec, &prep, &methods, &cfg)?;
        let visible = prep.grid.visible_count();
        let below = visible.iter().filter(|&&v| v < 4).count() as f64 / visible.len() as f64;
        for (row, _) in evaluate_all(&prep, &estimates, &cfg)
            .into_iter()
            .filter(|(r, _)| r.protocol == protocol)
        {
            rows.push(SweepRow {
                seed,
                share_steps_below_4_anchors: below,
                row,
            });
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    println!(
        "scenario `{}`, protocol `{protocol}`, seeds {:?}",
        scenario.name, seeds
    );
    println!(
        "{:<10} {:>5} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>8} {:>6}",
        "method",
        "seed",
        "RMSE",
        "MAE",
        "P50",
        "P95",
        "P99",
        "RMSE x",
        "RMSE y",
        "RMSE z",
        "coverage",
        "<4 anc"
    );
    for r in &rows {
        let m = &r.row;
        println!("{:<10} {:>5} {:>7.3} {:>7.3} {:>7.3} {:>7.3} {:>7.3} {:>7.3} {:>7.3} {:>7.3} {:>8.3} {:>6.3}", m.method, r.seed, m.rmse_m, m.mae_m, m.p50_m, m.p95_m, m.p99_m, m.rmse_x_m, m.rmse_y_m, m.rmse_z_m, m.coverage, r.share_steps_below_4_anchors);
    }
    for m in &methods {
        let sel: Vec<&SweepRow> = rows.iter().filter(|r| r.row.method == m.name()).collect();
        let stat = |f: &dyn Fn(&SweepRow) -> f64| {
            let v: Vec<f64> = sel.iter().map(|r| f(r)).collect();
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>()
                / (v.len().max(2) - 1) as f64)
                .sqrt();
            format!("{mean:.3} ± {sd:.3}")
        };
        println!(
            "{:<10} mean ± sd: RMSE {}  P95 {}  RMSE x {}  y {}  z {}  coverage {}  <4 anchors {}",
            m.name(),
            stat(&|r| r.row.rmse_m),
            stat(&|r| r.row.p95_m),
            stat(&|r| r.row.rmse_x_m),
            stat(&|r| r.row.rmse_y_m),
            stat(&|r| r.row.rmse_z_m),
            stat(&|r| r.row.coverage),
            stat(&|r| r.share_steps_below_4_anchors)
        );
    }
    if let Some(path) = json {
        std::fs::write(path, serde_json::to_string_pretty(&rows)? + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}
