//! Errors and warnings about input files, each pointing at file, line and column.

use std::fmt;
use std::path::PathBuf;

/// One problem in an input file.
#[derive(Debug, Clone, PartialEq)]
pub struct InputError {
    /// File the problem is in.
    pub file: PathBuf,
    /// 1-based line number, when the problem is on one line.
    pub line: Option<u64>,
    /// Column (header name) or TOML field, when known.
    pub column: Option<String>,
    /// What is wrong, lowercase, short.
    pub message: String,
}

impl InputError {
    /// A problem about a whole file.
    pub fn file(file: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Self {
            file: file.into(),
            line: None,
            column: None,
            message: message.into(),
        }
    }

    /// A problem at a line and column.
    pub fn at(
        file: impl Into<PathBuf>,
        line: u64,
        column: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        Self {
            file: file.into(),
            line: Some(line),
            column: Some(column.into()),
            message: message.into(),
        }
    }
}

impl fmt::Display for InputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        if let Some(col) = &self.column {
            write!(f, ": column `{col}`")?;
        }
        write!(f, ": {}", self.message)
    }
}

/// A recording that failed validation: every problem found, in file order.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct RecordingError {
    /// All problems found (never empty).
    pub problems: Vec<InputError>,
}

impl fmt::Display for RecordingError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "{} problem(s) in the recording:", self.problems.len())?;
        for p in &self.problems {
            writeln!(f, "  {p}")?;
        }
        Ok(())
    }
}

/// Something accepted but worth telling the user (e.g. samples merged or ignored, counted).
#[derive(Debug, Clone, PartialEq)]
pub struct Warning {
    /// File concerned.
    pub file: PathBuf,
    /// What was noticed, with counts.
    pub message: String,
}

impl fmt::Display for Warning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "warning: {}: {}", self.file.display(), self.message)
    }
}
