//! Dispatch: each subcommand calls the pipeline library and prints what it returns.

use anyhow::{Context, Result};
use aoifusion_io::summarize;
use aoifusion_nn::bench::BenchShape;
use aoifusion_pipeline::bench::{bench_estimators, bench_network, default_hidden, NetBench};
use aoifusion_pipeline::residuals::ResidualSource;
use aoifusion_pipeline::source::load_recording;
use aoifusion_pipeline::train::{TrainFrom, TrainRequest};
use aoifusion_pipeline::{MethodId, MethodSelection, RunRequest};
use aoifusion_sim::Scenario;

use crate::args::{
    BenchTarget, Cli, Command, ConfigAction, ImportDataset, RosTopics, ScenarioAction,
};

/// Writes to stdout; a closed pipe (`aoifusion validate REC | head`) ends the program quietly
/// instead of panicking.
fn write_stdout(text: &str) -> Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => std::process::exit(0),
        r => Ok(r?),
    }
}

/// `print!` through [`write_stdout`].
macro_rules! emit {
    ($($arg:tt)*) => { write_stdout(&format!($($arg)*))? };
}

/// `println!` through [`write_stdout`].
macro_rules! emitln {
    ($($arg:tt)*) => { write_stdout(&(format!($($arg)*) + "\n"))? };
}

/// The command line as typed, for run.json.
fn command_line() -> String {
    std::env::args().collect::<Vec<_>>().join(" ")
}

/// `import rosbag` / `import mcap`: the listing on stdout, or the import's report on stderr.
fn import_ros(
    file: &std::path::Path,
    format: aoifusion_ros::LogFormat,
    t: RosTopics,
) -> Result<()> {
    if t.list {
        for line in aoifusion_pipeline::import::list_ros(file, format)? {
            emitln!("{line}");
        }
        return Ok(());
    }
    let (Some(out), Some(uwb_topic), Some(anchors)) = (t.out, t.uwb_topic, t.anchors) else {
        anyhow::bail!("give --out, --uwb-topic and --anchors (or --list)");
    };
    let opts = aoifusion_ros::ImportOptions {
        uwb_topic,
        uwb_fields: t.uwb_fields,
        anchors,
        tags: t.tags,
        imu_topic: t.imu_topic,
        truth_topic: t.truth_topic,
        truth_child_frame: t.truth_child_frame,
        height_topic: t.height_topic,
        stamps: t.stamps,
        name: t.name,
    };
    for line in aoifusion_pipeline::import::import_ros(file, format, &opts, &out)? {
        eprintln!("{line}");
    }
    Ok(())
}

/// Prints a run's table (or why it has none) and where its outputs are.
fn report_outcome(outcome: &aoifusion_pipeline::RunOutcome, out: &std::path::Path) -> Result<()> {
    if outcome.evaluated {
        emit!("{}", outcome.metrics_markdown);
    } else {
        emitln!("no metrics: the recording has no reference (truth.csv); trajectories, fixes and run.json are written");
    }
    let memory = aoifusion_pipeline::memory::peak_resident_suffix();
    eprintln!(
        "done in {:.2} s{memory}; outputs in {}",
        outcome.wall_time_s,
        out.display()
    );
    Ok(())
}

/// Runs the parsed command.
pub fn dispatch(cli: Cli) -> Result<()> {
    aoifusion_nn::device::select(cli.device)?;
    match cli.command {
        Command::Validate { dir } => {
            let rec = load_recording(&dir)?;
            // anchors are counted per step of the grid that `run` would use
            let grid_hz =
                aoifusion_pipeline::config::GridSettings::default().rate_hz_for(Some(&rec));
            emit!("{}", summarize(&rec, 1.0 / grid_hz));
        }
        Command::Simulate {
            scenario,
            seed,
            out,
        } => eprintln!(
            "{}",
            aoifusion_pipeline::import::simulate(&scenario.source(), seed, &out)?
        ),
        Command::Residuals {
            recording,
            static_dir,
            lag_s,
            bin_m,
            json,
        } => {
            let source = match (&recording, &static_dir) {
                (Some(dir), _) => ResidualSource::Recording { dir, lag_s },
                (None, Some(dir)) => ResidualSource::Static(dir),
                (None, None) => anyhow::bail!("give --recording DIR or --static DIR"),
            };
            emit!(
                "{}",
                aoifusion_pipeline::residuals::residuals(source, bin_m, json.as_deref())?
            );
        }
        Command::Import {
            dataset:
                ImportDataset::Hanyang {
                    run,
                    trajectory,
                    out,
                },
        } => {
            for line in
                aoifusion_pipeline::import::import_hanyang(&run, trajectory.as_deref(), &out)?
            {
                eprintln!("{line}");
            }
        }
        Command::Import {
            dataset:
                ImportDataset::Miluv {
                    dir,
                    drone,
                    constellation,
                    out,
                },
        } => {
            for line in
                aoifusion_pipeline::import::import_miluv(&dir, &drone, &constellation, &out)?
            {
                eprintln!("{line}");
            }
        }
        Command::Import {
            dataset: ImportDataset::Rosbag { bag, topics },
        } => import_ros(&bag, aoifusion_ros::LogFormat::Bag, topics)?,
        Command::Import {
            dataset: ImportDataset::Mcap { file, topics },
        } => import_ros(&file, aoifusion_ros::LogFormat::Mcap, topics)?,
        Command::Import {
            dataset: ImportDataset::Csv { map, out },
        } => {
            for line in aoifusion_pipeline::import::import_csv(&map, &out)? {
                eprintln!("{line}");
            }
        }
        Command::Scenario {
            action: ScenarioAction::Show { name },
        } => emit!("{}", Scenario::builtin_toml(&name)?),
        Command::Scenario {
            action: ScenarioAction::List,
        } => {
            for (name, summary, _) in aoifusion_sim::scenario::BUILTIN {
                emitln!("{name:<16} {summary}");
            }
        }
        Command::Config {
            action: ConfigAction::Show { settings },
        } => emit!("{}", settings.resolve()?.to_documented_toml()),
        Command::Export { run, format: _ } => {
            let written = aoifusion_pipeline::export::export_tum(&run)?;
            emitln!("wrote {} TUM files into {}", written.len(), run.display());
        }
        Command::Report { run } => {
            let files = aoifusion_report::write_report(&run)?;
            emitln!(
                "wrote {} ({} figures)",
                files.index.display(),
                files.figures.len()
            );
        }
        other => estimate(other)?,
    }
    Ok(())
}

/// The commands that estimate: run, reproduce, bench, train, predict, the ablations, the
/// residual models, the sweep and the generalization protocol.
fn estimate(command: Command) -> Result<()> {
    match command {
        Command::Run {
            source,
            seed,
            methods,
            settings,
            out,
            no_report,
            models,
            dataset,
        } => {
            let selection = MethodSelection::parse(&methods).map_err(anyhow::Error::msg)?;
            if let Some(dataset) = dataset {
                let MethodSelection::List(methods) = selection else {
                    anyhow::bail!(
                        "--dataset needs --methods as a list: the learned methods to train \
                         and the classical ones to test beside them (`all` and `classical` \
                         are for one recording)"
                    );
                };
                let md = aoifusion_pipeline::run_dataset::run_dataset(
                    &aoifusion_pipeline::run_dataset::DatasetRunRequest {
                        dataset,
                        seed,
                        methods,
                        config: settings.resolve()?,
                        out: out.clone(),
                        report: !no_report,
                        command: command_line(),
                    },
                )?;
                println!("{md}");
                eprintln!("outputs in {}", out.display());
                return Ok(());
            }
            let outcome = aoifusion_pipeline::run(&RunRequest {
                source: source.source(),
                seed,
                methods: selection,
                config: settings.resolve()?,
                out: out.clone(),
                report: !no_report,
                command: command_line(),
                quiet: false,
                models,
                label: None,
            })?;
            report_outcome(&outcome, &out)?;
        }
        Command::Batch {
            recordings,
            merge,
            methods,
            jobs,
            settings,
            out,
            no_report,
        } => {
            let outcome = if merge.is_empty() {
                let jobs = jobs.unwrap_or_else(|| {
                    std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
                });
                aoifusion_pipeline::batch::batch(&aoifusion_pipeline::batch::BatchRequest {
                    recordings,
                    methods: MethodSelection::parse(&methods).map_err(anyhow::Error::msg)?,
                    config: settings.resolve()?,
                    out: out.clone(),
                    jobs,
                    report: !no_report,
                    command: command_line(),
                })?
            } else {
                aoifusion_pipeline::batch::merge(&merge, &out)?
            };
            emit!("{}", outcome.summary_markdown);
            let failed = outcome.entries.iter().filter(|e| e.rows.is_err()).count();
            eprintln!(
                "done in {:.1} s: {} recordings, {failed} not scored; summary in {}",
                outcome.wall_time_s,
                outcome.entries.len(),
                out.join("summary.md").display()
            );
        }
        Command::Reproduce {
            seed,
            methods,
            quick,
            out,
        } => {
            let methods = match (methods, quick) {
                (Some(m), _) => m,
                (None, true) => MethodId::REPRODUCE
                    .into_iter()
                    .filter(|m| !m.is_learned())
                    .collect(),
                (None, false) => MethodId::REPRODUCE.to_vec(),
            };
            let outcome = aoifusion_pipeline::run::reproduce(seed, methods, &out, &command_line())?;
            report_outcome(&outcome, &out)?;
            if let Some(index) = outcome.report_index {
                emitln!("report: {}", index.display());
            }
        }
        Command::Bench {
            target: BenchTarget::Estimators,
            source,
            seed,
            methods,
            repeat,
            settings,
            ..
        } => emit!(
            "{}",
            bench_estimators(
                &source.source(),
                seed,
                &methods,
                repeat,
                &settings.resolve()?
            )?
        ),
        Command::Bench {
            target,
            net,
            anchors,
            hidden,
            repeat,
            settings,
            ..
        } => {
            let cfg = settings.resolve()?;
            let preset = cfg.lc_bilstm.preset;
            let shape = BenchShape {
                batch: cfg.learning.batch,
                window: cfg.evaluation.window_steps,
                anchors,
                hidden: hidden.unwrap_or(default_hidden(net, preset)),
                context: cfg.aoi_fusionnet.context_steps,
            };
            let target = match target {
                BenchTarget::TrainStep => NetBench::TrainStep,
                _ => NetBench::Infer,
            };
            emit!(
                "{}",
                bench_network(
                    target,
                    net,
                    preset,
                    &shape,
                    repeat,
                    cfg.learning.parallel_halves
                )?
            );
        }
        Command::Train {
            net,
            dataset,
            resume,
            stop_after_epochs,
            source,
            seed,
            settings,
            out,
        } => {
            let stop = stop_after_epochs.map(|n| n as usize);
            let (s, out) = match resume {
                Some(dir) => {
                    if settings.resolve()? != aoifusion_pipeline::RunConfig::default() {
                        anyhow::bail!("--resume goes on with the settings the training was started with; give no settings flags");
                    }
                    (aoifusion_pipeline::train::resume(&dir, stop)?, dir)
                }
                None => {
                    let out = out.expect("clap requires --out without --resume");
                    let from = match dataset {
                        Some(path) => TrainFrom::Dataset(path),
                        None => TrainFrom::Source(source.source()),
                    };
                    let req = TrainRequest {
                        net,
                        from,
                        seed,
                        config: settings.resolve()?,
                        out: out.clone(),
                        resume: false,
                        stop_after_epochs: stop,
                    };
                    (aoifusion_pipeline::train::train(&req)?, out)
                }
            };
            let memory = aoifusion_pipeline::memory::peak_resident_suffix();
            if !s.finished {
                emitln!(
                    "stopped as asked{memory}; continue with `aoifusion train --resume {}`",
                    out.display()
                );
            } else {
                let rides = match s.extra_rides {
                    0 => String::new(),
                    n => format!(" and {n} extra rides"),
                };
                emitln!("trained {} on {}{rides}: {} epochs, best epoch {} (validation endpoint error {:.3} m), {:.1} s{memory}; model in {}", s.net, s.source_name, s.epochs, s.best_epoch, s.best_val_endpoint_m, s.wall_s, out.display());
            }
        }
        Command::Predict {
            model,
            recording,
            out,
            settings,
        } => {
            let p =
                aoifusion_pipeline::train::predict(&model, &recording, &out, &settings.resolve()?)?;
            let mut wrote = p.trajectory.display().to_string();
            if let Some(g) = &p.gates {
                wrote += &format!(" and {}", g.display());
            }
            emitln!(
                "wrote {wrote} ({} steps, chained from step {} at {:.3}, {:.3}, {:.3} m given by {})",
                p.steps, p.start.step, p.start.pos_m.x, p.start.pos_m.y, p.start.pos_m.z, p.start.from
            );
        }
        Command::Ablation {
            job,
            variants,
            dataset: Some(dataset),
        } => emit!(
            "{}",
            aoifusion_pipeline::ablation::ablation_dataset(
                &aoifusion_pipeline::ablation::DatasetAblationRequest {
                    dataset,
                    seed: job.seed,
                    config: job.settings.resolve()?,
                    out: job.out,
                    only: variants,
                    command: command_line(),
                }
            )?
        ),
        Command::Ablation {
            job,
            variants,
            dataset: None,
        } => emit!(
            "{}",
            aoifusion_pipeline::ablation::ablation(
                &job.source.source(),
                job.seed,
                &job.settings.resolve()?,
                &job.out,
                &variants,
            )?
        ),
        Command::AugmentAblation { job } => emit!(
            "{}",
            aoifusion_pipeline::ablation::augment_ablation(
                &job.source.source(),
                job.seed,
                &job.settings.resolve()?,
                &job.out,
            )?
        ),
        Command::ResidualModels {
            source,
            static_dir,
            seed,
            generators,
            settings,
            out,
        } => emit!(
            "{}",
            aoifusion_pipeline::residual_models::residual_models(
                &source.source(),
                static_dir.as_deref(),
                seed,
                &generators,
                &settings.resolve()?,
                &out,
            )?
        ),
        Command::Sweep {
            scenario,
            seeds,
            methods,
            protocol,
            settings,
            json,
        } => {
            let seeds = aoifusion_pipeline::sweep::parse_seeds(&seeds)?;
            let source = scenario.source();
            let rows = aoifusion_pipeline::sweep::sweep(
                &source,
                &seeds,
                &methods,
                protocol,
                &settings.resolve()?,
            )?;
            let name = aoifusion_pipeline::source::load_scenario(&source)?.name;
            emit!(
                "{}",
                aoifusion_pipeline::sweep::sweep_table(
                    &name,
                    protocol.name(),
                    &seeds,
                    &methods,
                    &rows
                )
            );
            if let Some(path) = json {
                std::fs::write(&path, serde_json::to_string_pretty(&rows)? + "\n")
                    .with_context(|| format!("cannot write {}", path.display()))?;
            }
        }
        Command::Generalize {
            train,
            train_seed,
            tests,
            seeds,
            methods,
            anchor_inputs,
            settings,
            out,
        } => {
            let source = |s: &str| {
                if s.ends_with(".toml") {
                    aoifusion_pipeline::Source::ScenarioFile(s.into())
                } else {
                    aoifusion_pipeline::Source::Builtin(s.into())
                }
            };
            aoifusion_pipeline::sweep::classical_only(&methods, "generalize")?;
            let req = aoifusion_pipeline::generalize::GeneralizeRequest {
                train: train.iter().map(|t| source(t)).collect(),
                train_seed,
                tests: tests.iter().map(|t| source(t)).collect(),
                seeds: aoifusion_pipeline::sweep::parse_seeds(&seeds)?,
                methods,
                anchor_inputs,
                config: settings.resolve()?,
                out: out.clone(),
            };
            std::fs::create_dir_all(&out)
                .with_context(|| format!("cannot create {}", out.display()))?;
            emit!("{}", aoifusion_pipeline::generalize::generalize(&req)?);
        }
        other => anyhow::bail!("`{other:?}` is not a command that estimates"),
    }
    Ok(())
}
