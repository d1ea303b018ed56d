//! The IMU-driven filters' outputs stay what they were when their propagation was rewritten
//! for speed (structured transitions, the covariance carried only to the nodes, rank-one
//! updates): on two short recordings, dense ranging (with and without per-anchor range
//! biases) and sparse ranging (heading hypotheses and relinearizing smoother passes), every
//! position equals the previous implementation's to 1e-9 m. `fixtures/filter-outputs/README.md`
//! says how the recordings and the expected trajectories were made.

use std::path::{Path, PathBuf};

use aoifusion_estimate::range_filter::BiasMode;
use aoifusion_eval::pipeline::{run_methods, Method};
use aoifusion_pipeline::learned::Labeled;
use aoifusion_pipeline::RunConfig;

/// Largest difference allowed, m.
const TOLERANCE_M: f64 = 1e-9;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/filter-outputs")
        .join(name)
}

/// The expected positions per grid step (`None` where the method had none).
fn expected(path: &Path) -> Vec<Option<[f64; 3]>> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .skip(1)
        .map(|line| {
            let f: Vec<&str> = line.split(',').collect();
            (!f[1].is_empty()).then(|| {
                let v = |i: usize| f[i].parse::<f64>().unwrap();
                [v(1), v(2), v(3)]
            })
        })
        .collect()
}

fn check(recording: &str, bias: BiasMode) {
    let rec = aoifusion_io::reader::read_recording(&fixture(recording))
        .unwrap()
        .recording;
    let mut config = RunConfig::default();
    config.range_filter.bias = bias;
    let cfg = config.pipeline(Some(&rec));
    let main = Labeled::prepare(&rec, &cfg).unwrap();
    let estimates = run_methods(&rec, &main.prep, &[Method::TcEskf, Method::TcRts], &cfg).unwrap();
    for e in estimates {
        let want = expected(&fixture(recording).join(format!("expected_{}.csv", e.method)));
        assert_eq!(e.pos_m.len(), want.len(), "{recording} {}", e.method);
        let mut worst = 0.0f64;
        for (k, (got, want)) in e.pos_m.iter().zip(&want).enumerate() {
            match (got, want) {
                (Some(g), Some(w)) => {
                    for axis in 0..3 {
                        worst = worst.max((g[axis] - w[axis]).abs());
                    }
                }
                (None, None) => {}
                _ => panic!("{recording} {}: step {k} covered differently", e.method),
            }
        }
        assert!(
            worst <= TOLERANCE_M,
            "{recording} {}: positions differ by up to {worst:e} m",
            e.method
        );
    }
}

#[test]
fn dense_ranging_gives_the_previous_positions() {
    check("dense", BiasMode::None);
}

#[test]
fn dense_ranging_with_range_biases_gives_the_previous_positions() {
    check("dense", BiasMode::PerAnchor);
}

#[test]
fn sparse_ranging_gives_the_previous_positions() {
    check("sparse", BiasMode::None);
}
