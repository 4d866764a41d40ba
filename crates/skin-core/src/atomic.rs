//! Atomic file replacement: every file the tools write (caches, images, CSV, JSON, glTF) goes
//! through [`write_atomic`], so a reader, a killed process or a full disk never leaves a
//! half-written file behind.

use crate::SkinError;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

/// Held while a file is being written.
static WRITES: Mutex<()> = Mutex::new(());

/// Wait for the write in flight (if any) to finish and keep any other from starting while the
/// guard lives: what a signal handler takes before it exits.
pub fn block_writes() -> MutexGuard<'static, ()> {
    WRITES.lock().unwrap_or_else(|e| e.into_inner())
}

/// Write `bytes` to `path` atomically: a temporary file in the same directory, fsync, rename over
/// the target, fsync of the directory. A reader that has the old file open or mapped keeps seeing
/// the old bytes; one that opens after the rename sees the new ones; nobody sees a mixture, and a
/// failure leaves the old file (or nothing) in place, never a truncated one.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), SkinError> {
    // A signal handler that takes this lock (see [`crate::cli::exit_on_signals`]) waits for the
    // write in flight, so an interrupted tool never leaves a temporary file behind.
    let _writing = WRITES.lock().unwrap_or_else(|e| e.into_inner());
    let io = |e: std::io::Error| SkinError::Write {
        path: path.to_path_buf(),
        error: e,
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let mut tmp = tempfile::Builder::new()
        .prefix(&format!(
            ".{}.",
            path.file_name().and_then(|n| n.to_str()).unwrap_or("out")
        ))
        .suffix(".tmp")
        .tempfile_in(&dir)
        .map_err(io)?;
    tmp.write_all(bytes).map_err(io)?;
    tmp.as_file().sync_all().map_err(io)?;
    tmp.persist(path).map_err(|e| io(e.error))?;
    if let Ok(d) = std::fs::File::open(&dir) {
        // Makes the rename itself durable; not all filesystems allow fsync on a directory.
        let _ = d.sync_all();
    }
    Ok(())
}
