//! Reading, writing and validating recordings (the folder format of
//! `docs/recording-format.md`), and importers of public datasets.
//!
//! [`read_recording`] parses and validates a folder in one pass and returns either the
//! [`aoifusion_core::Recording`] with its [`Warning`]s, or a [`RecordingError`] that lists
//! every problem found, each naming file, line and column. [`write_recording`] writes the
//! same format back; a round trip is exact. [`summarize`] computes what `aoifusion validate`
//! prints. [`run_files`] holds the rows of a run folder's CSV files, [`tum`] the TUM
//! trajectory format.

pub mod csv_map;
pub mod error;
pub mod hanyang;
pub mod miluv;
pub mod reader;
pub mod run_files;
pub mod shared_data;
pub mod summary;
mod table;
pub mod tum;
pub mod writer;

pub use error::{InputError, RecordingError, Warning};
pub use reader::{read_recording, ReadOutcome};
pub use summary::{summarize, RecordingSummary};
pub use table::measured_rates;
pub use writer::write_recording;
