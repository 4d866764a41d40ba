//! What the command-line tools share about how they end: the exit status of an error, and the
//! exit on SIGINT or SIGTERM. Farm scripts read the status to tell a bad asset (resubmitting
//! will not help) from a full disk (another node might do) and from a killed task.
//!
//! | status | meaning |
//! | --- | --- |
//! | 0 | done |
//! | 1 | bad input: a file given to the tool is missing, malformed or does not fit |
//! | 2 | usage: the command line is wrong (unknown flag, bad value, incompatible flags) |
//! | 3 | I/O: an output could not be written (disk full, permissions) |
//! | 130 / 143 | interrupted by SIGINT / SIGTERM: finished outputs kept, nothing half-written |

use crate::limits::Limits;
use crate::SkinError;

/// The `--max-*` flags both commands take: what an input may make them allocate (see
/// [`crate::limits`]). Every limit error names the flag that raises it.
#[derive(Debug, Clone, clap::Args)]
pub struct LimitFlags {
    /// Largest glTF, buffer or image file read, in MiB.
    #[arg(long, default_value_t = Limits::default().max_file_bytes >> 20)]
    pub max_file_mb: u64,
    /// Most vertices of a mesh.
    #[arg(long, default_value_t = Limits::default().max_vertices)]
    pub max_vertices: u64,
    /// Most triangles of a mesh.
    #[arg(long, default_value_t = Limits::default().max_triangles)]
    pub max_triangles: u64,
    /// Most pixels of a texture image.
    #[arg(long, default_value_t = Limits::default().max_image_pixels)]
    pub max_image_pixels: u64,
    /// Most front probes or back rays per shading point.
    #[arg(long, default_value_t = Limits::default().max_samples_per_point)]
    pub max_samples: u64,
    /// Largest N of `--points texels:N`.
    #[arg(long, default_value_t = Limits::default().max_texels_per_side)]
    pub max_texels: u64,
    /// Largest cache written or mapped, in MiB.
    #[arg(long, default_value_t = Limits::default().max_cache_bytes >> 20)]
    pub max_cache_mb: u64,
}

impl LimitFlags {
    pub fn limits(&self) -> Limits {
        Limits {
            max_file_bytes: self.max_file_mb.saturating_mul(1 << 20),
            max_vertices: self.max_vertices,
            max_triangles: self.max_triangles,
            max_image_pixels: self.max_image_pixels,
            max_samples_per_point: self.max_samples,
            max_texels_per_side: self.max_texels,
            max_cache_bytes: self.max_cache_mb.saturating_mul(1 << 20),
            // An accessor holds at most a few elements per vertex (or per index of a triangle).
            max_accessor_elements: self.max_vertices.max(self.max_triangles).saturating_mul(4),
        }
    }
}

pub const EXIT_BAD_INPUT: i32 = 1;
pub const EXIT_USAGE: i32 = 2;
pub const EXIT_IO: i32 = 3;

/// A command-line error (exit status 2): the message says which flag and what it expects.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

/// The exit status of a core error: 3 for an output that could not be written, else 1.
pub fn skin_error_status(e: &SkinError) -> i32 {
    match e {
        SkinError::Write { .. } => EXIT_IO,
        _ => EXIT_BAD_INPUT,
    }
}

/// The exit status for an error, from the first cause that tells (see the module comment).
/// `wrapped` finds a [`SkinError`] inside a crate's own error type (one that wraps it
/// transparently, so the chain does not show it).
pub fn exit_status<'a>(
    chain: impl IntoIterator<Item = &'a (dyn std::error::Error + 'static)>,
    wrapped: impl Fn(&'a (dyn std::error::Error + 'static)) -> Option<&'a SkinError>,
) -> i32 {
    for cause in chain {
        if cause.downcast_ref::<UsageError>().is_some() {
            return EXIT_USAGE;
        }
        if let Some(e) = cause.downcast_ref::<SkinError>().or_else(|| wrapped(cause)) {
            return skin_error_status(e);
        }
    }
    EXIT_BAD_INPUT
}

/// On SIGINT or SIGTERM: wait for the file being written (if any) to be renamed into place,
/// then exit with 128 + the signal's number. Every output is written whole through
/// [`crate::atomic::write_atomic`], so what exists afterwards is complete, and no temporary file
/// is left. A second signal while waiting is ignored (the write finishes in milliseconds).
pub fn exit_on_signals(tool: &'static str) -> std::io::Result<()> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM])?;
    std::thread::Builder::new()
        .name("signals".into())
        .spawn(move || {
            if let Some(sig) = signals.forever().next() {
                let _held = crate::atomic::block_writes();
                let name = if sig == SIGINT { "SIGINT" } else { "SIGTERM" };
                eprintln!("{tool}: interrupted by {name}: finished outputs are kept, nothing is half-written");
                std::process::exit(128 + sig);
            }
        })?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statuses_follow_the_first_telling_cause() {
        fn none<'a>(_: &'a (dyn std::error::Error + 'static)) -> Option<&'a SkinError> {
            None
        }
        fn status(e: &(dyn std::error::Error + 'static)) -> i32 {
            exit_status([e], none)
        }
        let usage = UsageError("--x".into());
        assert_eq!(status(&usage), EXIT_USAGE);
        let write = SkinError::Write {
            path: "o.png".into(),
            error: std::io::Error::other("No space left on device"),
        };
        assert_eq!(status(&write), EXIT_IO);
        let read = SkinError::Io {
            path: "in.glb".into(),
            error: std::io::Error::other("missing"),
        };
        assert_eq!(status(&read), EXIT_BAD_INPUT);
        assert_eq!(exit_status(std::iter::empty(), none), EXIT_BAD_INPUT);
    }
}
