//! The files a learning run writes, by name, and the writer that replaces a file whole or not at
//! all ([`write_atomic`]), which every experiment's output goes through.
//!
//! Per seed: `learner-<seed>.bin` ([`learner_path`]), the learner's whole state (every model, the
//! oscillator, the trial count) to go on learning from; `policy-<seed>.fflp`
//! ([`board_policy_path`]), the policy alone, for a board or a robot; `trials-<seed>.json`
//! ([`records_path`]), the trial records.
//!
//! `policy-<seed>.bin`, the old name of the learner's state, is still read, with a warning
//! ([`existing_learner_path`], [`warn_if_old_learner_name`]): a run goes on from such a file and
//! writes `learner-<seed>.bin`.

use std::path::{Path, PathBuf};

use super::records::LearnError;

/// `learner-<seed>.bin` in `dir`: the learner's whole state (every model, the oscillator, the
/// trial count), which `learn` goes on from and `footfall-controller --learn --policy` takes.
pub fn learner_path(dir: &Path, seed: u64) -> PathBuf {
    dir.join(format!("learner-{seed}.bin"))
}

/// [`learner_path`], by the name this function had: the learner's state is not the policy
/// ([`board_policy_path`] is).
#[deprecated(
    note = "the learner's whole state is `learner_path`; the policy alone is `board_policy_path`"
)]
pub fn policy_path(dir: &Path, seed: u64) -> PathBuf {
    learner_path(dir, seed)
}

/// The old name of [`learner_path`]: `policy-<seed>.bin` in `dir`. Read, never written.
pub fn old_learner_path(dir: &Path, seed: u64) -> PathBuf {
    dir.join(format!("policy-{seed}.bin"))
}

/// The learner's state of `seed` in `dir` to read: `learner-<seed>.bin`, or, where only the old
/// name `policy-<seed>.bin` is there, that file, with a warning on stderr. Neither there:
/// `learner-<seed>.bin`.
pub fn existing_learner_path(dir: &Path, seed: u64) -> PathBuf {
    let path = learner_path(dir, seed);
    let old = old_learner_path(dir, seed);
    if !path.exists() && old.exists() {
        warn_if_old_learner_name(&old);
        return old;
    }
    path
}

/// Whether `path` has the old name of the learner's state, `policy-<N>.bin`.
pub fn is_old_learner_name(path: &Path) -> bool {
    path.file_name()
        .and_then(|n| n.to_str())
        .and_then(|n| n.strip_prefix("policy-"))
        .and_then(|n| n.strip_suffix(".bin"))
        .is_some_and(|seed| !seed.is_empty() && seed.bytes().all(|b| b.is_ascii_digit()))
}

/// Prints a warning on stderr if `path` has the old name of the learner's state
/// ([`is_old_learner_name`]); the file is read as it is.
pub fn warn_if_old_learner_name(path: &Path) {
    if is_old_learner_name(path) {
        eprintln!(
            "footfall-sim: warning: {}: `policy-<seed>.bin` is the old name of the learner's state; \
             `learn` writes it as `learner-<seed>.bin` (`policy-<seed>.fflp` is the policy alone). \
             Read as it is",
            path.display()
        );
    }
}

/// `policy-<seed>.fflp` in `dir`: the learned policy alone, for a board
/// (`FOOTFALL_POLICY=… cargo run` in `firmware/boards/nucleo-f446re/`).
pub fn board_policy_path(dir: &Path, seed: u64) -> PathBuf {
    dir.join(format!("policy-{seed}.fflp"))
}

/// `trials-<seed>.json` in `dir`.
pub fn records_path(dir: &Path, seed: u64) -> PathBuf {
    dir.join(format!("trials-{seed}.json"))
}

/// Writes `bytes` to `path` whole or not at all ([`atomic_write_file`]: a temporary file in the
/// same folder, synced, renamed over `path`, the folder synced): a reader, a killed writer or a
/// power cut never leaves a half-written `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), LearnError> {
    use std::io::Write as _;
    let write = || -> std::io::Result<()> {
        let mut file = atomic_write_file::AtomicWriteFile::open(path)?;
        file.write_all(bytes)?;
        file.commit()
    };
    write().map_err(|source| LearnError::Io {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_old_name_is_policy_seed_bin_only() {
        assert!(is_old_learner_name(Path::new("out/learn/policy-1.bin")));
        assert!(is_old_learner_name(Path::new("policy-20.bin")));
        assert!(!is_old_learner_name(Path::new("out/learn/learner-1.bin")));
        assert!(!is_old_learner_name(Path::new("policy-1.fflp")));
        assert!(!is_old_learner_name(Path::new("policy.bin")));
        assert!(!is_old_learner_name(Path::new("policy-only.bin")));
    }

    #[test]
    fn a_folder_with_only_the_old_name_is_read_by_it() {
        let dir = std::env::temp_dir().join(format!("footfall-files-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        assert_eq!(existing_learner_path(&dir, 3), learner_path(&dir, 3));
        std::fs::write(old_learner_path(&dir, 3), b"x").unwrap();
        assert_eq!(existing_learner_path(&dir, 3), old_learner_path(&dir, 3));
        std::fs::write(learner_path(&dir, 3), b"y").unwrap();
        assert_eq!(existing_learner_path(&dir, 3), learner_path(&dir, 3));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
