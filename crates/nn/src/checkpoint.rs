//! Training checkpoints: everything a training needs to go on after it was killed and end
//! with the same model as an uninterrupted run (the network, its weight average, the best
//! model so far, the optimizer's moments, the random streams' positions, the log), written
//! after every epoch into a folder that is swapped in whole, so that a kill while writing
//! leaves the previous checkpoint.

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::store::ModuleRecord;
use serde::{Deserialize, Serialize};

use crate::training::{EpochLog, NetConfig, TrainConfig};
use crate::NnError;

/// Where and how a training keeps checkpoints.
#[derive(Debug, Clone)]
pub struct Checkpointing {
    /// The checkpoint folder (written after every epoch).
    pub dir: PathBuf,
    /// Go on from the checkpoint in `dir` instead of starting afresh.
    pub resume: bool,
    /// What the data was (names and content hashes of the recordings, from the caller): a
    /// resumed training refuses a checkpoint written for other data.
    pub data_id: String,
    /// End with [`NnError::Stopped`] after this many epochs, as a kill would (tests).
    pub stop_after_epochs: Option<usize>,
}

/// The scalar part of a checkpoint (`state.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct State {
    /// Epochs completed.
    pub epochs_done: usize,
    /// Optimizer steps so far (the weight average's count).
    pub updates: usize,
    /// The best epoch so far (1-based) and its validation endpoint error, m.
    pub best: Option<(usize, f64)>,
    /// Word positions of the training's random streams (shuffle, augmentation, context,
    /// weighted draws), as decimal strings (u128).
    pub rng_word_pos: Vec<String>,
    /// The log so far.
    pub log: Vec<EpochLog>,
    /// The training settings it was written with.
    pub train_config: TrainConfig,
    /// The model config it was written with (JSON).
    pub model_config: serde_json::Value,
    /// The data it was written for ([`Checkpointing::data_id`] and the window counts).
    pub data_id: String,
}

/// A checkpoint read back.
pub(crate) struct Restored<N> {
    pub state: State,
    pub model: N,
    pub average: Option<N>,
    pub best: Option<N>,
    pub optimizer: burn::optim::OptimizerRecord,
}

fn io(path: &Path, e: impl std::fmt::Display) -> NnError {
    NnError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// The folder beside `dir` that a new checkpoint is written into before it replaces `dir`.
fn staging(dir: &Path) -> PathBuf {
    dir.with_extension("new")
}

/// The previous checkpoint while it is being replaced.
fn previous(dir: &Path) -> PathBuf {
    dir.with_extension("old")
}

fn save_module<M: Module>(m: &M, path: &Path) -> Result<(), NnError> {
    m.clone().into_record().save(path).map_err(|e| io(path, e))
}

/// Writes the checkpoint into `dir`, replacing the one there.
pub(crate) fn save<N: Module>(
    dir: &Path,
    state: &State,
    model: &N,
    average: Option<&N>,
    best: Option<&N>,
    optimizer: &ModuleOptimizer,
) -> Result<(), NnError> {
    let new = staging(dir);
    if new.exists() {
        std::fs::remove_dir_all(&new).map_err(|e| io(&new, e))?;
    }
    std::fs::create_dir_all(&new).map_err(|e| io(&new, e))?;
    save_module(model, &new.join("model.bpk"))?;
    if let Some(a) = average {
        save_module(a, &new.join("average.bpk"))?;
    }
    if let Some(b) = best {
        save_module(b, &new.join("best.bpk"))?;
    }
    let opt = new.join("optimizer.bpk");
    optimizer.save(&opt).map_err(|e| io(&opt, e))?;
    let json = serde_json::to_string_pretty(state).expect("serializable") + "\n";
    std::fs::write(new.join("state.json"), json).map_err(|e| io(&new, e))?;
    let old = previous(dir);
    if old.exists() {
        std::fs::remove_dir_all(&old).map_err(|e| io(&old, e))?;
    }
    if dir.exists() {
        std::fs::rename(dir, &old).map_err(|e| io(dir, e))?;
    }
    std::fs::rename(&new, dir).map_err(|e| io(dir, e))?;
    if old.exists() {
        std::fs::remove_dir_all(&old).map_err(|e| io(&old, e))?;
    }
    Ok(())
}

/// Whether `dir` (or the previous checkpoint beside it) holds a checkpoint.
pub fn exists(dir: &Path) -> bool {
    dir.join("state.json").exists() || previous(dir).join("state.json").exists()
}

/// Removes the checkpoint (after the model was saved).
pub fn remove(dir: &Path) -> Result<(), NnError> {
    for d in [dir.to_path_buf(), staging(dir), previous(dir)] {
        if d.exists() {
            std::fs::remove_dir_all(&d).map_err(|e| io(&d, e))?;
        }
    }
    Ok(())
}

/// Reads the checkpoint in `dir` (or the previous one, when a kill came while it was being
/// replaced) for a training of `mcfg` and `cfg` on `data_id`; builds the modules on
/// `device` (the raw network) and `inner` (the average and the best).
pub(crate) fn load<C: NetConfig>(
    dir: &Path,
    mcfg: &C,
    cfg: &TrainConfig,
    data_id: &str,
    device: &burn::tensor::Device,
    inner: &burn::tensor::Device,
) -> Result<Restored<C::Net>, NnError> {
    let dir = if !dir.join("state.json").exists() && exists(dir) {
        previous(dir)
    } else {
        dir.to_path_buf()
    };
    let path = dir.join("state.json");
    let text = std::fs::read_to_string(&path)
        .map_err(|e| io(&path, format!("{e} (no checkpoint to resume from)")))?;
    let state: State = serde_json::from_str(&text).map_err(|e| io(&path, e))?;
    if state.train_config != *cfg {
        return Err(io(
            &path,
            "written with other training settings than this run's (epochs, window, batch, seed, ...)",
        ));
    }
    let model_json = serde_json::to_value(mcfg).expect("serializable");
    if state.model_config != model_json {
        return Err(io(&path, "written for another model configuration"));
    }
    if state.data_id != data_id {
        return Err(io(
            &path,
            format!(
                "written for other data: {} there, {} now",
                state.data_id, data_id
            ),
        ));
    }
    let module = |name: &str, device: &burn::tensor::Device| -> Result<C::Net, NnError> {
        let p = dir.join(name);
        let record = ModuleRecord::load(&p).map_err(|e| io(&p, e))?;
        Ok(mcfg.build(device).load_record(record))
    };
    let optional = |name: &str| -> Result<Option<C::Net>, NnError> {
        if dir.join(name).exists() {
            module(name, inner).map(Some)
        } else {
            Ok(None)
        }
    };
    let opt = dir.join("optimizer.bpk");
    let optimizer = burn::optim::OptimizerRecord::load(&opt).map_err(|e| io(&opt, e))?;
    Ok(Restored {
        model: module("model.bpk", device)?,
        average: optional("average.bpk")?,
        best: optional("best.bpk")?,
        optimizer,
        state,
    })
}
