//! Atomic file replacement: every file the tools write (caches, images, CSV, JSON, glTF) goes
//! through [`write_atomic`], so a reader, a killed process or a full disk never leaves a
//! half-written file behind.

use crate::SkinError;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Write `bytes` to `path` atomically: a temporary file in the same directory, fsync, rename over
/// the target, fsync of the directory. A reader that has the old file open or mapped keeps seeing
/// the old bytes; one that opens after the rename sees the new ones; nobody sees a mixture, and a
/// failure leaves the old file (or nothing) in place, never a truncated one.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), SkinError> {
    let io = |e: std::io::Error| SkinError::Io {
        path: path.to_path_buf(),
        source: e,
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
