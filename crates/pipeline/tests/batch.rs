//! `batch`: three small recordings, one of them broken; the summary holds the two good runs'
//! rows exactly as single runs write them, lists the broken one with its error, and `merge`
//! of the run folders gives the same summary.

use std::path::PathBuf;

use aoifusion_io::run_files::MetricsRow;
use aoifusion_io::write_recording;
use aoifusion_pipeline::batch::{batch, merge, BatchRequest};
use aoifusion_pipeline::{run, MethodId, MethodSelection, RunConfig, RunRequest, Source};

fn metrics(path: PathBuf) -> Vec<MetricsRow> {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn a_batch_summarizes_the_good_recordings_and_reports_the_broken_one() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = aoifusion_sim::Scenario::builtin("nordkette").unwrap();
    let mut recordings = Vec::new();
    for seed in [0, 1] {
        let path = dir.path().join(format!("ride{seed}"));
        write_recording(&path, &aoifusion_sim::simulate(&scenario, seed).unwrap()).unwrap();
        recordings.push(path);
    }
    let broken = dir.path().join("broken");
    write_recording(&broken, &aoifusion_sim::simulate(&scenario, 2).unwrap()).unwrap();
    std::fs::write(broken.join("anchors.csv"), "id,x,y,z\n1,0,0,zero\n").unwrap();
    recordings.insert(1, broken);
    let methods = MethodSelection::List(vec![MethodId::UwbOnly, MethodId::RangeRts]);
    let out = dir.path().join("batch");
    let outcome = batch(&BatchRequest {
        recordings: recordings.clone(),
        methods: methods.clone(),
        config: RunConfig::default(),
        out: out.clone(),
        jobs: 2,
        report: false,
        command: "batch test".into(),
    })
    .unwrap();
    let names: Vec<&str> = outcome.entries.iter().map(|e| e.name.as_str()).collect();
    assert_eq!(names, ["ride0", "broken", "ride1"]);
    let why = outcome.entries[1].rows.as_ref().unwrap_err();
    assert!(why.contains("anchors.csv"), "{why}");
    for f in aoifusion_pipeline::batch::SUMMARY_FILES {
        assert!(out.join(f).exists(), "{f}");
    }
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(
        md.contains("- broken: ") && md.contains("| ride1 | range-rts | absolute |"),
        "{md}"
    );
    // each good recording's rows equal a single run's
    for (i, name) in [(0, "ride0"), (2, "ride1")] {
        let single = dir.path().join(format!("single-{name}"));
        run(&RunRequest {
            source: Source::Recording(recordings[i].clone()),
            seed: 0,
            methods: methods.clone(),
            config: RunConfig::default(),
            out: single.clone(),
            report: false,
            command: "single".into(),
            quiet: true,
            models: Vec::new(),
            label: None,
        })
        .unwrap();
        // summary.csv holds the single run's metrics.csv lines, digit for digit
        let summary_csv = std::fs::read_to_string(out.join("summary.csv")).unwrap();
        let single_csv = std::fs::read_to_string(single.join("metrics.csv")).unwrap();
        let prefix = format!("{name},");
        let mine: Vec<&str> = summary_csv
            .lines()
            .filter_map(|l| l.strip_prefix(prefix.as_str()))
            .collect();
        assert_eq!(
            mine,
            single_csv.lines().skip(1).collect::<Vec<_>>(),
            "{name}"
        );
        let expected = metrics(single.join("metrics.json"));
        assert_eq!(
            outcome.entries[i].rows.as_ref().unwrap(),
            &expected,
            "{name}"
        );
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let rows = summary["rows"].as_array().unwrap();
    assert_eq!(
        rows.len(),
        2 * outcome.entries[0].rows.as_ref().unwrap().len()
    );
    // the mean of a method over the two good recordings
    let rmse = |e: usize| {
        outcome.entries[e]
            .rows
            .as_ref()
            .unwrap()
            .iter()
            .find(|r| r.method == "range-rts" && r.protocol == "absolute")
            .unwrap()
            .rmse_m
    };
    let mean = summary["mean"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["method"] == "range-rts" && m["protocol"] == "absolute")
        .unwrap();
    assert_eq!(mean["recordings"], 2);
    assert!((mean["rmse_m"].as_f64().unwrap() - (rmse(0) + rmse(2)) / 2.0).abs() < 1e-12);
    // merging the run folders gives the same summary
    let merged_out = dir.path().join("merged");
    let folders: Vec<PathBuf> = outcome.entries.iter().map(|e| e.folder.clone()).collect();
    let merged = merge(&folders, &merged_out).unwrap();
    assert_eq!(merged.entries[0].rows, outcome.entries[0].rows);
    assert_eq!(
        std::fs::read_to_string(merged_out.join("summary.csv")).unwrap(),
        std::fs::read_to_string(out.join("summary.csv")).unwrap()
    );
}
