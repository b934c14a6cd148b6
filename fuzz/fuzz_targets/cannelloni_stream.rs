#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| filmcd_fuzz::fuzz_cannelloni_stream(data));
