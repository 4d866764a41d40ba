//! `skin-tools`: the workbench around the product. Its binaries are the demo (`skin-demo`), the
//! deformation-sequence writer (`skin-deform`) and the speed-against-error study
//! (`skin-report`); this library holds what they share.
//!
//! - [`metrics`]: error measures against a converged reference.
//!
//! It links the tracer and the frame pass together, which the product crates never do:
//! `skin-frame` shades without a ray tracer in its dependency tree.

pub mod metrics;
