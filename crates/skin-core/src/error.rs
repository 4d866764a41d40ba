//! The one error type of the core library. Every message names the file and the item, and says
//! what to do next; binaries add context with `anyhow` and exit with the status [`crate::cli::exit_status`] gives.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum SkinError {
    #[error("{}: {error}", path.display())]
    // `error`, not `source`: the message already says it (a `source` would print twice under
    // `{:#}`: "x.glb: No such file or directory (os error 2): No such file or directory").
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    /// An output could not be written (disk full, no permission, no such folder). The previous
    /// file, if any, is untouched (see [`crate::atomic`]).
    // `error`, not `source`: the message already says it, so it is not a separate cause that
    // `{:#}` would print twice.
    #[error("writing {}: {error}; free space or fix the folder's permissions and run again (any previous file there is untouched)", path.display())]
    Write {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("scene file {}: {message}", path.display())]
    Scene { path: PathBuf, message: String },
    #[error("glTF {}: {message}", path.display())]
    Gltf { path: PathBuf, message: String },
    #[error("{primitive}, vertex {vertex}: {what}; fix or remove it in the source mesh")]
    BadVertex {
        primitive: String,
        vertex: usize,
        what: String,
    },
    #[error("mesh: {0}")]
    Mesh(String),
    #[error("cache {}: {message}", path.display())]
    Cache { path: PathBuf, message: String },
    #[error("cache {} does not fit mesh {}: {detail}; re-run skin-prepass on this character's rest pose", cache.display(), mesh.display())]
    LayoutMismatch {
        cache: PathBuf,
        mesh: PathBuf,
        detail: String,
    },
}

impl SkinError {
    /// Name the file an error without one came from.
    pub fn in_file(self, path: &std::path::Path) -> SkinError {
        match self {
            SkinError::BadVertex {
                primitive,
                vertex,
                what,
            } => SkinError::Gltf {
                path: path.to_path_buf(),
                message: format!(
                    "{primitive}, vertex {vertex}: {what}; fix or remove it in the source mesh"
                ),
            },
            SkinError::Mesh(m) => SkinError::Gltf {
                path: path.to_path_buf(),
                message: m,
            },
            SkinError::Cache { path: p, message } if p.as_os_str().is_empty() => SkinError::Cache {
                path: path.to_path_buf(),
                message,
            },
            other => other,
        }
    }
}
