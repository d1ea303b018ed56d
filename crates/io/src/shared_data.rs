//! Where the public data sets live on this machine: `$AOIFUSION_DATA`, else the
//! `shared/data` folder beside the repository (what the real-data tests read, and skip
//! without).

use std::path::PathBuf;

/// The folder of data set `name` (e.g. `miluv-cirobstacles`), or why it is not there.
pub fn dataset(name: &str) -> Result<PathBuf, String> {
    let base = std::env::var_os("AOIFUSION_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"));
    let dir = base.join(name);
    if dir.is_dir() {
        Ok(dir)
    } else {
        Err(format!("{} not found (set AOIFUSION_DATA)", dir.display()))
    }
}
