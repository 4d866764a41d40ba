//! `skin-core`: the practical skin shader (Dudley-Ryder, "Implementing a Practical Renderman Skin
//! Shader") as plain Rust, shared by the pre-pass and the frame pass.
//!
//! - [`model`]: the shading maths (reflection, front and back scatter, composition), pure functions.
//! - [`scene`]: the TOML scene file (material, lights, camera).
//! - [`mesh`]: the triangle mesh and its glTF loading.
//! - [`uv`]: the UV layout: charts, overlaps, fingerprint.
//! - [`shapes`]: procedural meshes with known answers (tests, fixtures, the demo).
//! - [`deform`]: topology-preserving deformations (twist, bend, squash, bulge, rigid).
//! - [`cache`]: the `.skc` UV sample cache, byte for byte as `cache-format.md` specifies.
//!
//! No ray tracing and no rasterising happen here: those belong to the two binaries' crates.

pub mod cache;
pub mod deform;
mod error;
pub mod glb;
pub mod mesh;
pub mod model;
pub mod scene;
pub mod shapes;
pub mod uv;

pub use error::SkinError;
