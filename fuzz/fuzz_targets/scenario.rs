#![no_main]
// The body is strajnet::testing::fuzz::scenario (docs/fuzzing.md).
libfuzzer_sys::fuzz_target!(|data: &[u8]| strajnet::testing::fuzz::scenario(data));
