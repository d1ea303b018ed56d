//! The real binary, run by the CLI tests.

use std::process::{Command, Output};

/// Runs `aoifusion` with `args` and waits for it.
pub fn aoifusion(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_aoifusion"))
        .args(args)
        .output()
        .expect("the binary runs")
}

/// Status, stdout and stderr, for an assertion's message.
pub fn text(o: &Output) -> String {
    format!(
        "status {:?}\n--- stdout\n{}\n--- stderr\n{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// `aoifusion predict --model MODEL --recording REC --out OUT` with the tests' 40-step
/// window.
#[allow(dead_code)] // not every test file predicts
pub fn predict(model: &std::path::Path, rec: &std::path::Path, out: &std::path::Path) -> Output {
    aoifusion(&[
        "predict",
        "--model",
        model.to_str().unwrap(),
        "--recording",
        rec.to_str().unwrap(),
        "--window",
        "40",
        "--out",
        out.to_str().unwrap(),
    ])
}

/// Runs `aoifusion` with `args`, which must fail with exit status 1 and a message that
/// contains `message`; returns the output for further checks.
#[allow(dead_code)] // not every test file checks refusals
pub fn refused(args: &[&str], message: &str) -> Output {
    let o = aoifusion(args);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains(message), "{}", text(&o));
    o
}
