//! End-to-end tests across the crates live beside this crate's Cargo.toml.
