//! A seed's checkpoint: its trial records and the learner's state, written after a trial at most
//! once a second and after the last ([`CheckpointData`], [`CheckpointWriter`]).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Condvar, Mutex};

use super::*;

/// One seed's checkpoint after some trials: its records and its blob, serialised.
#[derive(Debug, Clone)]
pub struct CheckpointData {
    /// The seed.
    pub seed: u64,
    /// Trials it holds.
    pub trials: u32,
    /// `trials-<seed>.json`.
    pub records: Vec<u8>,
    /// `learner-<seed>.bin`: the learner's whole state.
    pub blob: Vec<u8>,
}

impl CheckpointData {
    /// Writes the trial records (`trials-<seed>.json`), then the blob (`learner-<seed>.bin`),
    /// each to a temporary file renamed into place. A run killed between the two leaves records
    /// one trial ahead of the blob, which [`SeedRun::resume`] drops.
    pub fn write(&self, dir: &Path) -> Result<(), LearnError> {
        write_atomic(&records_path(dir, self.seed), &self.records)?;
        write_atomic(&learner_path(dir, self.seed), &self.blob)
    }
}

/// Writes checkpoints off the learning threads. Measured on this machine: a checkpoint takes
/// ~6 ms of CPU to encode (mostly the blob's CRC over 790 KB) and 10–20 ms of disk (two
/// renames), longer than a falling trial (~2 ms). So a seed hands over a checkpoint after a
/// trial at most once a second, and only while none of its own is being written or waiting;
/// on disk it trails the last finished trial by about a second.
pub struct CheckpointWriter {
    dir: PathBuf,
    state: Mutex<WriterState>,
    changed: Condvar,
}

#[derive(Default)]
struct WriterState {
    // The newest checkpoint per seed not yet taken by the writer.
    pending: BTreeMap<u64, CheckpointData>,
    // The seed being written.
    writing: Option<u64>,
    // Trials on disk per seed.
    written: BTreeMap<u64, u32>,
    error: Option<String>,
    closed: bool,
}

impl CheckpointWriter {
    /// A writer into `dir`; run [`CheckpointWriter::run`] on a thread of its own.
    pub fn new(dir: &Path) -> Self {
        CheckpointWriter {
            dir: dir.to_path_buf(),
            state: Mutex::new(WriterState::default()),
            changed: Condvar::new(),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, WriterState> {
        // A panic elsewhere while holding the lock leaves plain data behind: go on with it.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Whether a checkpoint of `seed` is being written or waiting: a newer one can wait too.
    pub fn is_busy(&self, seed: u64) -> bool {
        let state = self.lock();
        state.writing == Some(seed) || state.pending.contains_key(&seed)
    }

    /// Queues `data`, replacing a waiting checkpoint of its seed. Fails if an earlier write did.
    pub fn submit(&self, data: CheckpointData) -> Result<(), LearnError> {
        let mut state = self.lock();
        if let Some(e) = &state.error {
            return Err(LearnError::Checkpoint {
                path: self.dir.clone(),
                reason: e.clone(),
            });
        }
        state.pending.insert(data.seed, data);
        self.changed.notify_all();
        Ok(())
    }

    /// Waits until `trials` trials of `seed` are on disk (or a write failed).
    pub fn flush(&self, seed: u64, trials: u32) -> Result<(), LearnError> {
        let mut state = self.lock();
        loop {
            if let Some(e) = &state.error {
                return Err(LearnError::Checkpoint {
                    path: self.dir.clone(),
                    reason: e.clone(),
                });
            }
            if state.written.get(&seed).is_some_and(|&n| n >= trials) {
                return Ok(());
            }
            state = self.changed.wait(state).unwrap_or_else(|e| e.into_inner());
        }
    }

    /// Lets [`CheckpointWriter::run`] return once nothing is waiting.
    pub fn close(&self) {
        self.lock().closed = true;
        self.changed.notify_all();
    }

    /// Writes what is submitted until closed.
    pub fn run(&self) {
        let mut state = self.lock();
        loop {
            let next = state.pending.keys().next().copied();
            match next {
                Some(seed) => {
                    let Some(data) = state.pending.remove(&seed) else {
                        continue;
                    };
                    state.writing = Some(seed);
                    drop(state);
                    let result = data.write(&self.dir);
                    state = self.lock();
                    state.writing = None;
                    match result {
                        Ok(()) => {
                            state.written.insert(data.seed, data.trials);
                        }
                        Err(e) => {
                            state.error.get_or_insert(e.to_string());
                        }
                    }
                    self.changed.notify_all();
                }
                None if state.closed => return,
                None => state = self.changed.wait(state).unwrap_or_else(|e| e.into_inner()),
            }
        }
    }
}
