//! Limits on what an input may make the tools allocate, checked before the allocation: a file
//! from another hand (a corrupt export, a hostile asset on a farm) gets an error that names the
//! limit and the flag that raises it, never an out-of-memory kill.
//!
//! The defaults are far above any character a studio renders (a 16-million-vertex mesh, a 4 GiB
//! file) and far below what would exhaust a render node.

/// Upper bounds on input sizes. Every binary exposes them as `--max-*` flags.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Bytes of a glTF file, a buffer, an image file, a cache (`--max-file-mb`).
    pub max_file_bytes: u64,
    /// Vertices of the whole mesh (`--max-vertices`).
    pub max_vertices: u64,
    /// Triangles of the whole mesh (`--max-triangles`).
    pub max_triangles: u64,
    /// Elements of one glTF accessor (also bounded by `max_file_bytes` through its buffer).
    pub max_accessor_elements: u64,
    /// Pixels of one texture image (`--max-image-pixels`).
    pub max_image_pixels: u64,
    /// Front probes or back rays per shading point (`--max-samples`).
    pub max_samples_per_point: u64,
    /// N of `--points texels:N` (`--max-texels`).
    pub max_texels_per_side: u64,
    /// Bytes of a cache, to write or to map (`--max-cache-mb`).
    pub max_cache_bytes: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_file_bytes: 4 << 30,
            max_vertices: 16 << 20,
            max_triangles: 32 << 20,
            max_accessor_elements: 64 << 20,
            max_image_pixels: 1 << 28,
            max_samples_per_point: 1 << 16,
            max_texels_per_side: 16384,
            max_cache_bytes: 16 << 30,
        }
    }
}

impl Limits {
    /// `Err` naming `what`, the limit and the flag that raises it when `value` exceeds `limit`.
    pub fn check(value: u64, limit: u64, what: &str, flag: &str) -> Result<(), String> {
        if value > limit {
            Err(format!(
                "{what}: {value}, more than the limit of {limit}; raise it with {flag} if this is intended"
            ))
        } else {
            Ok(())
        }
    }
}
