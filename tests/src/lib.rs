//! Nothing here: this crate only holds the cross-crate tests beside it (`tests/*.rs`).
