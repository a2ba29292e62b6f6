#![no_main]
// The body is strajnet::testing::fuzz::safetensors (docs/fuzzing.md).
libfuzzer_sys::fuzz_target!(|data: &[u8]| strajnet::testing::fuzz::safetensors(data));
