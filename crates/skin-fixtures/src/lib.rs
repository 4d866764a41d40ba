//! `skin-fixtures`: the workbench's meshes. Nothing here is part of the product (`skin-prepass`
//! and `skin-frame` never link it); tests, benchmarks, the demo and the report build their
//! inputs from it, so every mesh the project ships or checks against is made by its own code.
//!
//! - [`shapes`]: procedural meshes with known answers (plane, sphere, slab, the demo bust) and
//!   the analytic references that go with them.
//! - [`deform`]: topology-preserving deformations (twist, bend, squash, bulge, rigid).
//! - [`glb`]: writing a mesh as binary glTF, and editing a .glb's JSON.
//! - [`rig`]: rigged characters (skeleton, skin weights, morph targets, animations) as glTF,
//!   plain, quantised or meshopt-compressed.
//! - [`subdivide`]: linear and Loop subdivision and vertex renumbering, all keeping the UV layout.
//! - [`shared`]: the shared fixtures beside the repository, or why a test skips without them.
//! - [`disk`]: a small tmpfs for full-disk tests.
//! - [`fuzzing`]: the fuzz harnesses (`fuzz/` and the corpus replay call the same functions).

pub mod deform;
pub mod disk;
pub mod fuzzing;
pub mod glb;
pub mod rig;
pub mod shapes;
pub mod shared;
pub mod subdivide;
