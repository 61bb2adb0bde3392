//! Fuzz the keyed stream decoder: arbitrary bytes in, properties of
//! `protocol::fuzz_check::check_auth_decoder`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    protocol::fuzz_check::check_auth_decoder(data);
});
