//! skin-frame's integration tests, one module per file, one binary.

mod cli;
mod culling;
mod farm;
mod frame;
mod hard_cases;
mod materials;
mod optimised;
mod playback_cli;
mod ratio;
mod tessellation;
