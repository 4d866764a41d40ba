//! `skin-core`: the practical skin shader (Dudley-Ryder, "Implementing a Practical Renderman Skin
//! Shader") as plain Rust, shared by the pre-pass and the frame pass.
//!
//! - [`kernel`]: the front-scatter kernel R with its radius sampler and density, in one type.
//! - [`fastmath`]: `exp` of three values in one SIMD register, for the per-sample kernel.
//! - [`model`]: the shading maths (reflection, front and back scatter, composition), pure functions.
//! - [`scene`]: the TOML scene file (material, lights, camera).
//! - [`mesh`]: the triangle mesh every pass shades.
//! - [`asset`]: glTF characters: loading (quantised and meshopt-compressed too), materials, and
//!   playback of their animations (nodes, skins, morph targets).
//! - [`limits`]: what an input may make the tools allocate.
//! - [`uv`]: the UV layout: charts, overlaps, fingerprint.
//! - [`cache`]: the `.skc` UV sample cache, byte for byte as `cache-format.md` specifies.
//! - [`frames`]: frame lists and `####` frame-number patterns.
//! - [`spatial`]: Morton orders, for memory locality in both passes.
//! - [`atomic`]: atomic file replacement, for every file the tools write.
//! - [`cli`]: the tools' exit statuses (bad input, usage, I/O, signalled) and their signal exit.
//!
//! No ray tracing and no rasterising happen here: those belong to the two binaries' crates.
//! Procedural shapes, deformations and the glTF writer are workbench code (`skin-fixtures`).

pub mod asset;
pub mod atomic;
pub mod cache;
pub mod cli;
mod error;
pub mod fastmath;
pub mod frames;
pub mod kernel;
pub mod limits;
pub mod mesh;
pub mod model;
pub mod scene;
pub mod spatial;
pub mod uv;

pub use error::SkinError;
