//! skin-prepass's integration tests, one module per file, one binary.

mod cli;
mod estimator;
mod farm;
mod mass;
