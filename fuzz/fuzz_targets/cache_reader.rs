//! `cargo +nightly fuzz run cache_reader`: skin_fixtures::fuzzing::cache_reader on arbitrary bytes.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    skin_fixtures::fuzzing::cache_reader(data);
});
