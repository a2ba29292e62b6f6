#![no_main]
// The body is strajnet::testing::fuzz::frame (docs/fuzzing.md).
libfuzzer_sys::fuzz_target!(|data: &[u8]| strajnet::testing::fuzz::frame(data));
