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
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_file_bytes: 4 << 30,
            max_vertices: 16 << 20,
            max_triangles: 32 << 20,
            max_accessor_elements: 64 << 20,
            max_image_pixels: 1 << 28,
        }
    }
}
