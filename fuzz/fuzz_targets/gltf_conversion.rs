//! `cargo +nightly fuzz run gltf_conversion`: skin_fixtures::fuzzing::gltf_conversion on arbitrary bytes.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    skin_fixtures::fuzzing::gltf_conversion(data);
});
