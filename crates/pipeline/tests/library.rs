//! The pipeline as a library user calls it: a learned method end to end without the CLI, and
//! the estimator interface of the classical methods.

use aoifusion_estimate::range_filter::BiasMode;
use aoifusion_eval::pipeline::{run_methods, Method};
use aoifusion_pipeline::estimator::{Classical, Estimator, FitData, Predictor};
use aoifusion_pipeline::learned::Labeled;
use aoifusion_pipeline::run::why_cannot_run;
use aoifusion_pipeline::{MethodId, MethodSelection, RunConfig, RunRequest, Source};

#[test]
fn aoi_fusionnet_runs_end_to_end_from_the_library() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = RunConfig::default();
    config.evaluation.window_steps = 40;
    config.learning.epochs = 1;
    config.learning.stride = 40;
    config.learning.train_rides = Some(0);
    config.aoi_fusionnet.context_steps = 0;
    let outcome = aoifusion_pipeline::run(&RunRequest {
        source: Source::default(),
        seed: 1,
        methods: MethodSelection::List(vec![MethodId::UwbOnly, MethodId::AoiFusionNet]),
        config,
        out: dir.path().to_path_buf(),
        report: false,
        command: "library test".into(),
        quiet: false,
        models: Vec::new(),
        label: None,
    })
    .unwrap();
    assert!(outcome.evaluated);
    assert!(outcome.metrics_markdown.contains("| aoi-fusionnet |"));
    for f in [
        "model_aoi-fusionnet/model.bpk",
        "trajectory_aoi-fusionnet.tum",
        "gates_aoi-fusionnet.csv",
    ] {
        assert!(dir.path().join(f).is_file(), "{f}");
    }
}

#[test]
fn classical_fit_changes_nothing_and_predict_is_the_estimators_output() {
    let scenario = aoifusion_sim::Scenario::builtin("nordkette").unwrap();
    let rec = aoifusion_sim::simulate(&scenario, 4).unwrap();
    let cfg = RunConfig::default().pipeline(Some(&rec));
    let main = Labeled::prepare(&rec, &cfg).unwrap();
    let methods = vec![Method::UwbRobust, Method::RangeRts, Method::TcRts];
    let params = Classical {
        rec: rec.sensors(),
        methods: methods.clone(),
        cfg,
    };
    let data = FitData {
        main: &main,
        extra: &[],
    };
    let fitted = params.fit(&data).unwrap();
    assert_eq!(fitted.methods, params.methods);
    let got = fitted.predict(&data).unwrap();
    let direct = run_methods(&rec, &main.prep, &methods, &cfg).unwrap();
    assert_eq!(got, direct);
}

#[test]
fn the_registry_s_needs_are_what_refuses_a_method() {
    let scenario = aoifusion_sim::Scenario::builtin("nordkette").unwrap();
    let mut rec = aoifusion_sim::simulate(&scenario, 4).unwrap();
    rec.meta.has_imu = false;
    rec.imu.clear();
    rec.truth.clear();
    let cfg = RunConfig::default().pipeline(Some(&rec));
    let main = Labeled::prepare(&rec, &cfg).unwrap();
    for m in MethodId::ALL {
        let why = why_cannot_run(m, &rec, &main.prep);
        let needs = m.needs();
        assert_eq!(
            why.is_some(),
            needs.imu || needs.reference_for_training,
            "{m}: {why:?}"
        );
        if needs.imu {
            assert!(why.unwrap().contains("IMU"), "{m}");
        }
    }
}

#[test]
fn every_classical_estimate_is_named_as_the_registry_says() {
    let scenario = aoifusion_sim::Scenario::builtin("nordkette").unwrap();
    let rec = aoifusion_sim::simulate(&scenario, 5).unwrap();
    for (height, bias) in [
        (false, BiasMode::None),
        (true, BiasMode::Common),
        (true, BiasMode::PerAnchor),
    ] {
        let mut config = RunConfig::default();
        if height {
            config.ranges.height_prior = Some(aoifusion_pipeline::config::HeightPrior {
                z_m: 70.0,
                sigma_m: 30.0,
            });
        }
        config.range_filter.bias = bias;
        let cfg = config.pipeline(Some(&rec));
        let main = Labeled::prepare(&rec, &cfg).unwrap();
        let ids: Vec<MethodId> = MethodId::ALL
            .into_iter()
            .filter(|m| !m.is_learned())
            .collect();
        let methods: Vec<Method> = ids.iter().filter_map(|m| m.classical()).collect();
        let est = run_methods(&rec, &main.prep, &methods, &cfg).unwrap();
        for (id, e) in ids.iter().zip(&est) {
            assert_eq!(e.method, id.output_name(&config), "{id} {height} {bias}");
        }
    }
}
