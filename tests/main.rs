//! The cross-crate tests, one module per file, one binary.

mod fuzz_corpus;
mod independent_reader;
mod playback;
mod properties;
