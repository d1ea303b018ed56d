//! Where a run's recording comes from: a recording folder, or a simulated scenario.

use std::path::{Path, PathBuf};

use anyhow::{bail, Result};
use aoifusion_core::Recording;
use aoifusion_io::read_recording;
use aoifusion_sim::Scenario;

/// The name of the default scenario.
pub const DEFAULT_SCENARIO: &str = "nordkette";

/// A scenario to simulate, or a recording to read.
#[derive(Debug, Clone, PartialEq)]
pub enum Source {
    /// A built-in scenario by name.
    Builtin(String),
    /// A scenario TOML file.
    ScenarioFile(PathBuf),
    /// A recording folder.
    Recording(PathBuf),
}

impl Default for Source {
    fn default() -> Self {
        Source::Builtin(DEFAULT_SCENARIO.into())
    }
}

/// A recording read from a folder, or simulated from a scenario (kept, for the provenance).
#[derive(Debug, Clone)]
pub struct Loaded {
    /// The recording.
    pub recording: Recording,
    /// The folder, or `scenario NAME seed S`.
    pub name: String,
    /// The scenario it was simulated from.
    pub scenario: Option<Scenario>,
}

/// Loads a scenario by name or file.
pub fn load_scenario(source: &Source) -> Result<Scenario> {
    Ok(match source {
        Source::Builtin(name) => Scenario::builtin(name)?,
        Source::ScenarioFile(path) => Scenario::from_path(path)?,
        Source::Recording(dir) => bail!("{} is a recording, not a scenario", dir.display()),
    })
}

/// Reads a recording, printing its warnings on stderr; errors list every problem.
pub fn load_recording(dir: &Path) -> Result<Recording> {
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

impl Source {
    /// Reads or simulates the recording with `seed`; `announce` hears what is being done.
    pub fn load(&self, seed: u64, announce: impl Fn(&str)) -> Result<Loaded> {
        match self {
            Source::Recording(dir) => {
                announce(&format!("reading {}", dir.display()));
                Ok(Loaded {
                    recording: load_recording(dir)?,
                    name: dir.display().to_string(),
                    scenario: None,
                })
            }
            _ => {
                let scenario = load_scenario(self)?;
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
}
