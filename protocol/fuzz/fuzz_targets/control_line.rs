//! Any bytes as a control line → parse: a message or a named refusal, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;
use teleop_protocol::control::{parse_client, parse_nonce, parse_server};

fuzz_target!(|data: &[u8]| {
    if let Ok(line) = std::str::from_utf8(data) {
        let _ = parse_client(line);
        let _ = parse_server(line);
        let _ = parse_nonce("fuzz", line);
    }
});
