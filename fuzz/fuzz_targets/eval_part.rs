#![no_main]
// The body is strajnet::testing::fuzz::eval_part (docs/fuzzing.md).
libfuzzer_sys::fuzz_target!(|data: &[u8]| strajnet::testing::fuzz::eval_part(data));
