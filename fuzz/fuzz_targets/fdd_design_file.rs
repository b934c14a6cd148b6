#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| filmcd_fuzz::fuzz_fdd_design_file(data));
