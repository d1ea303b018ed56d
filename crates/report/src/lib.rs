//! The report of a run: figures as PNG and SVG ([`figures`], drawn with plotters and an
//! embedded DejaVu font, so nothing is needed from the system) and one self-contained HTML
//! page ([`html`]) with every table and figure of the paper's evaluation that the run's
//! methods allow. [`write_report`] reads a run folder (as written by `aoifusion run`) and
//! writes `report/` inside it.

pub mod data;
pub mod figures;
pub mod html;
pub mod residuals;

use std::path::{Path, PathBuf};

/// Errors while reading a run folder or writing the report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A file of the run could not be read or parsed.
    #[error("{path}: {message}")]
    Input { path: PathBuf, message: String },
    /// Writing a figure or the page failed.
    #[error("cannot write {path}: {message}")]
    Output { path: PathBuf, message: String },
}

/// What was written.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportFiles {
    /// The HTML page.
    pub index: PathBuf,
    /// Every figure: (id, png, svg).
    pub figures: Vec<(String, PathBuf, PathBuf)>,
    /// Figures of SPEC section 4 not produced, with the reason.
    pub skipped: Vec<(String, String)>,
}

/// Reads `run_dir` and writes `run_dir/report/` (index.html, PNG and SVG per figure).
pub fn write_report(run_dir: &Path) -> Result<ReportFiles, ReportError> {
    let run = data::RunData::read(run_dir)?;
    let out = run_dir.join("report");
    std::fs::create_dir_all(&out).map_err(|e| ReportError::Output {
        path: out.clone(),
        message: e.to_string(),
    })?;
    let (figs, skipped) = figures::build(&run);
    let mut written = Vec::new();
    let mut svgs = Vec::new();
    for f in &figs {
        let r = figures::render(f, &out)?;
        written.push((f.id.clone(), r.png, r.svg));
        svgs.push(r.svg_text);
    }
    let index = out.join("index.html");
    let page = html::page(&run, &figs, &svgs, &skipped);
    std::fs::write(&index, page).map_err(|e| ReportError::Output {
        path: index.clone(),
        message: e.to_string(),
    })?;
    Ok(ReportFiles {
        index,
        figures: written,
        skipped,
    })
}
