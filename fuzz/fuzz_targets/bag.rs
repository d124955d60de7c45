#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| evox_fuzz::bag(data));
