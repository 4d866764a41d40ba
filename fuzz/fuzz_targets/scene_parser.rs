//! `cargo +nightly fuzz run scene_parser`: skin_fixtures::fuzzing::scene_parser on arbitrary bytes.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    skin_fixtures::fuzzing::scene_parser(data);
});
