//! The files a learning run writes, by name, and the writer that replaces a file whole or not at
//! all ([`write_atomic`]), which every experiment's output goes through.

use std::path::{Path, PathBuf};

use super::records::LearnError;

/// `policy-<seed>.bin` in `dir`.
pub fn policy_path(dir: &Path, seed: u64) -> PathBuf {
    dir.join(format!("policy-{seed}.bin"))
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
