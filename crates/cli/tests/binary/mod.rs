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
