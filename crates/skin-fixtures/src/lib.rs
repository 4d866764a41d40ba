//! `skin-fixtures`: the workbench's meshes. Nothing here is part of the product (`skin-prepass`
//! and `skin-frame` never link it); tests, benchmarks, the demo and the report build their
//! inputs from it, so every mesh the project ships or checks against is made by its own code.
//!
//! - [`shapes`]: procedural meshes with known answers (plane, sphere, slab, the demo bust) and
//!   the analytic references that go with them.
//! - [`deform`]: topology-preserving deformations (twist, bend, squash, bulge, rigid).
//! - [`glb`]: writing a mesh as binary glTF, and editing a .glb's JSON.
//! - [`shared`]: the shared fixtures beside the repository, or why a test skips without them.

pub mod deform;
pub mod glb;
pub mod shapes;
pub mod shared;
