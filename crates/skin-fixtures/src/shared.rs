//! The shared test meshes (`../shared/fixtures` beside the repository: the scanned head, the
//! Fox, the morph sphere). They are read in place, never copied into the repository.
//!
//! A user's fresh clone has no `../shared`: there a test that needs it prints why it skips.
//! CI sets `SKIN_REQUIRE_SHARED=1`, and then a missing fixture fails the test instead, so a
//! broken checkout can never pass by skipping.

use std::path::PathBuf;

/// The shared fixture at `rel` (e.g. `LeePerrySmith/LeePerrySmith.glb`), or None after printing
/// `SKIPPED` and why. Panics when absent and `SKIN_REQUIRE_SHARED=1`.
pub fn fixture(rel: &str) -> Option<PathBuf> {
    let path = shared_dir().join("fixtures").join(rel);
    if path.exists() {
        return Some(path);
    }
    if required() {
        panic!(
            "{} is absent and SKIN_REQUIRE_SHARED=1 (CI): the shared fixtures must be beside the repository at ../shared",
            path.display()
        );
    }
    println!(
        "SKIPPED: {} is absent (a fresh clone has no ../shared); nothing checked",
        path.display()
    );
    None
}

/// `../shared`, beside the repository root.
pub fn shared_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared")
}

/// Whether a missing shared fixture is a failure (CI) rather than a skip.
pub fn required() -> bool {
    std::env::var("SKIN_REQUIRE_SHARED").is_ok_and(|v| v == "1")
}
