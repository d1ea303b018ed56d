//! A dataset description: which recordings (or simulated scenario rides) train, validate and
//! test a learned model, each with a weight, read from TOML
//! ([docs/datasets.md](../../../docs/datasets.md)), and the provenance a model folder records
//! of them (names and content hashes).

use std::fmt;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use toml::Spanned;

use aoifusion_sim::Scenario;

use crate::source::Source;

/// What an entry is used for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// Its windows train the network; normalization is fitted on these only.
    Train,
    /// Its windows select the epoch kept and stop training.
    Validate,
    /// Held out for evaluation; never seen in training.
    Test,
}

impl Role {
    /// The TOML table name of the role's entries.
    pub fn table(self) -> &'static str {
        match self {
            Role::Train => "train",
            Role::Validate => "validate",
            Role::Test => "test",
        }
    }
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.table())
    }
}

/// One recording of a dataset (equal to another for the same recording, seed and weight,
/// whichever line it was written on).
#[derive(Debug, Clone)]
pub struct DatasetEntry {
    /// Where it comes from (a recording folder, or a scenario to simulate).
    pub source: Source,
    /// Seed of the simulation (scenarios only; 0 for a recording).
    pub seed: u64,
    /// Share of its windows in each training epoch: 1 every window once, 2 every window
    /// twice, 0.5 half of them drawn anew each epoch (training entries; default 1).
    pub weight: f64,
    /// 1-based line of its table header in the file it was read from (0: made in code), for
    /// the errors about it found when it is loaded.
    pub line: usize,
}

impl PartialEq for DatasetEntry {
    fn eq(&self, other: &Self) -> bool {
        (&self.source, self.seed, self.weight) == (&other.source, other.seed, other.weight)
    }
}

impl DatasetEntry {
    /// How errors name the entry: `FILE:LINE: [[role]] entry N` (`index` 0-based).
    pub fn locate(&self, path: &Path, role: Role, index: usize) -> String {
        entry_label(&path.display().to_string(), self.line, role, index)
    }
}

/// `ORIGIN:LINE: [[role]] entry N` (`index` 0-based): how every error names an entry, from
/// the parse on.
fn entry_label(origin: &str, line: usize, role: Role, index: usize) -> String {
    format!("{origin}:{line}: [[{role}]] entry {}", index + 1)
}

/// Training, validation and test recordings.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Dataset {
    /// `[[train]]` entries.
    pub train: Vec<DatasetEntry>,
    /// `[[validate]]` entries.
    pub validate: Vec<DatasetEntry>,
    /// `[[test]]` entries.
    pub test: Vec<DatasetEntry>,
}

/// An entry as written in TOML.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEntry {
    #[serde(skip_serializing_if = "Option::is_none")]
    recording: Option<PathBuf>,
    #[serde(skip_serializing_if = "Option::is_none")]
    scenario: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    scenario_file: Option<PathBuf>,
    #[serde(skip_serializing_if = "Option::is_none")]
    seed: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    weight: Option<f64>,
}

/// The file as written in TOML.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDataset {
    #[serde(default)]
    train: Vec<Spanned<RawEntry>>,
    #[serde(default)]
    validate: Vec<Spanned<RawEntry>>,
    #[serde(default)]
    test: Vec<Spanned<RawEntry>>,
}

/// The TOML form written by [`Dataset::to_toml`].
#[derive(Debug, Serialize)]
struct RawDatasetOut {
    train: Vec<RawEntry>,
    validate: Vec<RawEntry>,
    test: Vec<RawEntry>,
}

/// 1-based line of byte `offset` in `text`.
fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

impl RawEntry {
    /// The entry, with relative paths taken from `base` (the dataset file's folder).
    fn resolve(self, role: Role, base: &Path, line: usize) -> Result<DatasetEntry, String> {
        let at = |p: PathBuf| if p.is_absolute() { p } else { base.join(p) };
        let source = match (self.recording, self.scenario, self.scenario_file) {
            (Some(dir), None, None) => Source::Recording(at(dir)),
            (None, Some(name), None) => Source::Builtin(name),
            (None, None, Some(file)) => Source::ScenarioFile(at(file)),
            _ => {
                return Err("give exactly one of `recording`, `scenario` or `scenario_file`".into())
            }
        };
        if matches!(source, Source::Recording(_)) && self.seed.is_some() {
            return Err("`seed` applies to a simulated scenario, not a recording".into());
        }
        let weight = self.weight.unwrap_or(1.0);
        if !(weight.is_finite() && weight > 0.0) {
            return Err(format!("`weight` must be a positive number, not {weight}"));
        }
        if role != Role::Train && self.weight.is_some() {
            return Err(format!(
                "`weight` applies to [[train]] entries only, not [[{role}]]"
            ));
        }
        Ok(DatasetEntry {
            source,
            seed: self.seed.unwrap_or(0),
            weight,
            line,
        })
    }

    fn from_entry(e: &DatasetEntry, role: Role) -> Self {
        let mut raw = RawEntry::default();
        match &e.source {
            Source::Recording(dir) => raw.recording = Some(dir.clone()),
            Source::Builtin(name) => raw.scenario = Some(name.clone()),
            Source::ScenarioFile(f) => raw.scenario_file = Some(f.clone()),
        }
        if !matches!(e.source, Source::Recording(_)) {
            raw.seed = Some(e.seed);
        }
        if role == Role::Train {
            raw.weight = Some(e.weight);
        }
        raw
    }
}

impl Dataset {
    /// Parses a dataset TOML; `origin` names it in errors, relative paths start at `base`.
    pub fn from_toml_str(text: &str, origin: &str, base: &Path) -> Result<Self> {
        let raw: RawDataset = toml::from_str(text).map_err(|e| anyhow::anyhow!("{origin}: {e}"))?;
        let mut out = Dataset::default();
        for (role, entries) in [
            (Role::Train, raw.train),
            (Role::Validate, raw.validate),
            (Role::Test, raw.test),
        ] {
            for (i, e) in entries.into_iter().enumerate() {
                let line = line_of(text, e.span().start);
                let entry = e.into_inner().resolve(role, base, line).map_err(|why| {
                    anyhow::anyhow!("{}: {why}", entry_label(origin, line, role, i))
                })?;
                out.entries_mut(role).push(entry);
            }
        }
        if out.train.is_empty() {
            bail!(
                "{origin}: no [[train]] entry: a dataset needs at least one recording to train on"
            );
        }
        if out.validate.is_empty() {
            bail!(
                "{origin}: no [[validate]] entry: a dataset needs at least one recording that \
                 selects the epoch kept (held out from training)"
            );
        }
        Ok(out)
    }

    /// Reads a dataset file; relative paths in it start at its folder.
    pub fn from_path(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read the dataset {}", path.display()))?;
        let base = path.parent().unwrap_or(Path::new("."));
        Self::from_toml_str(&text, &path.display().to_string(), base)
    }

    /// The dataset as TOML (paths as held: a file read from another folder writes them
    /// resolved).
    pub fn to_toml(&self) -> String {
        let out = RawDatasetOut {
            train: self.raw(Role::Train),
            validate: self.raw(Role::Validate),
            test: self.raw(Role::Test),
        };
        toml::to_string(&out).expect("a dataset always serializes")
    }

    fn raw(&self, role: Role) -> Vec<RawEntry> {
        self.entries(role)
            .iter()
            .map(|e| RawEntry::from_entry(e, role))
            .collect()
    }

    /// The entries of a role.
    pub fn entries(&self, role: Role) -> &[DatasetEntry] {
        match role {
            Role::Train => &self.train,
            Role::Validate => &self.validate,
            Role::Test => &self.test,
        }
    }

    fn entries_mut(&mut self, role: Role) -> &mut Vec<DatasetEntry> {
        match role {
            Role::Train => &mut self.train,
            Role::Validate => &mut self.validate,
            Role::Test => &mut self.test,
        }
    }
}

/// What a model folder records of one recording it was trained or validated on.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Provenance {
    /// What it was used for.
    pub role: Role,
    /// The folder, or `scenario NAME seed S`.
    pub name: String,
    /// SHA-256 of its content: a folder's files (names and bytes, in name order), or a
    /// scenario's TOML and seed.
    pub sha256: String,
    /// Grid steps used.
    pub steps: usize,
    /// Its weight in training.
    pub weight: f64,
}

/// SHA-256 of a recording's content, hex: the files of a recording folder (names and
/// bytes, in name order; subfolders are not part of the format), or for a simulated one
/// its scenario's TOML and seed (the simulation is deterministic given both).
pub fn content_sha256(source: &Source, scenario: Option<&Scenario>, seed: u64) -> Result<String> {
    let mut h = Sha256::new();
    match (source, scenario) {
        (Source::Recording(dir), _) => {
            let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
                .with_context(|| format!("cannot list {}", dir.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_file())
                .collect();
            files.sort();
            for f in files {
                let bytes =
                    std::fs::read(&f).with_context(|| format!("cannot read {}", f.display()))?;
                let name = f.file_name().map(|n| n.to_string_lossy().into_owned());
                h.update(name.unwrap_or_default().as_bytes());
                h.update([0u8]);
                h.update((bytes.len() as u64).to_le_bytes());
                h.update(&bytes);
            }
        }
        (_, Some(scenario)) => {
            h.update(scenario.to_toml().as_bytes());
            h.update([0u8]);
            h.update(seed.to_le_bytes());
        }
        (_, None) => bail!("a simulated recording without its scenario"),
    }
    Ok(hex(h))
}

fn hex(h: Sha256) -> String {
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// SHA-256 of `parts` one after the other, hex.
pub fn sha256_hex(parts: &[&[u8]]) -> String {
    let mut h = Sha256::new();
    for p in parts {
        h.update(p);
    }
    hex(h)
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE: &str = r#"
[[train]]
recording = "flights/a"
weight = 2.0

[[train]]
scenario = "drone-lab"
seed = 3

[[validate]]
recording = "/data/flights/b"

[[test]]
scenario_file = "my_route.toml"
seed = 1
"#;

    #[test]
    fn a_dataset_parses_with_paths_from_its_folder_and_round_trips() {
        let d = Dataset::from_toml_str(EXAMPLE, "d.toml", Path::new("/work/ds")).unwrap();
        assert_eq!(
            d.train[0].source,
            Source::Recording(PathBuf::from("/work/ds/flights/a"))
        );
        assert_eq!(d.train[0].weight, 2.0);
        assert_eq!(d.train[1].source, Source::Builtin("drone-lab".into()));
        assert_eq!((d.train[1].seed, d.train[1].weight), (3, 1.0));
        assert_eq!(
            d.validate[0].source,
            Source::Recording(PathBuf::from("/data/flights/b"))
        );
        assert_eq!(
            d.test[0].source,
            Source::ScenarioFile(PathBuf::from("/work/ds/my_route.toml"))
        );
        let again = Dataset::from_toml_str(&d.to_toml(), "again", Path::new("/elsewhere")).unwrap();
        assert_eq!(again, d);
        // each entry knows its line, for the errors found when it is loaded
        let lines: Vec<usize> = d.train.iter().chain(&d.validate).map(|e| e.line).collect();
        let headers: Vec<usize> = EXAMPLE
            .lines()
            .enumerate()
            .filter(|(_, l)| l.starts_with("[[train]]") || l.starts_with("[[validate]]"))
            .map(|(i, _)| i + 1)
            .collect();
        assert_eq!(lines, headers);
        assert_eq!(
            d.train[1].locate(Path::new("d.toml"), Role::Train, 1),
            format!("d.toml:{}: [[train]] entry 2", headers[1])
        );
    }

    fn error(text: &str) -> String {
        Dataset::from_toml_str(text, "d.toml", Path::new("."))
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn broken_datasets_name_the_file_line_and_entry() {
        let both = "[[train]]\nrecording = \"a\"\n\n[[train]]\nrecording = \"b\"\nscenario = \"nordkette\"\n\n[[validate]]\nrecording = \"c\"\n";
        assert_eq!(
            error(both),
            "d.toml:4: [[train]] entry 2: give exactly one of `recording`, `scenario` or `scenario_file`"
        );
        let weight =
            "[[train]]\nrecording = \"a\"\nweight = -1.0\n[[validate]]\nrecording = \"c\"\n";
        assert!(error(weight)
            .starts_with("d.toml:1: [[train]] entry 1: `weight` must be a positive number"));
        let val_weight =
            "[[train]]\nrecording = \"a\"\n[[validate]]\nrecording = \"c\"\nweight = 2.0\n";
        assert!(error(val_weight).contains(
            "d.toml:3: [[validate]] entry 1: `weight` applies to [[train]] entries only"
        ));
        let seed = "[[train]]\nrecording = \"a\"\nseed = 4\n[[validate]]\nrecording = \"c\"\n";
        assert!(error(seed).contains("`seed` applies to a simulated scenario"));
        let unknown = "[[train]]\nrecordings = \"a\"\n";
        let e = error(unknown);
        assert!(
            e.starts_with("d.toml: ") && e.contains("recordings") && e.contains("line 2"),
            "{e}"
        );
        assert!(error("[[validate]]\nrecording = \"c\"\n").contains("no [[train]] entry"));
        assert!(error("[[train]]\nrecording = \"c\"\n").contains("no [[validate]] entry"));
    }

    #[test]
    fn content_hashes_follow_the_bytes_and_the_seed() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("uwb.csv"), "t,anchor,range\n").unwrap();
        let src = Source::Recording(dir.path().to_path_buf());
        let a = content_sha256(&src, None, 0).unwrap();
        assert_eq!(a.len(), 64);
        assert_eq!(a, content_sha256(&src, None, 0).unwrap());
        std::fs::write(dir.path().join("uwb.csv"), "t,anchor,range\n1,2,3\n").unwrap();
        assert_ne!(a, content_sha256(&src, None, 0).unwrap());
        let scenario = Scenario::builtin("drone-lab").unwrap();
        let builtin = Source::Builtin("drone-lab".into());
        assert_ne!(
            content_sha256(&builtin, Some(&scenario), 1).unwrap(),
            content_sha256(&builtin, Some(&scenario), 2).unwrap()
        );
        assert!(content_sha256(&builtin, None, 1).is_err());
    }
}
