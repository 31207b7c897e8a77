//! Any bytes → MasterSample::decode: refused or decoded, never a panic; whatever decodes
//! re-encodes to the same bytes. The input is sealed (as if it were a datagram in the clear) half the time so that the fuzzer also
//! reaches the field checks behind the tag.
#![no_main]
use libfuzzer_sys::fuzz_target;
use teleop_protocol::{MasterSample, SessionKey, MASTER_LEN};

fuzz_target!(|data: &[u8]| {
    let key = SessionKey::new(&[0x5a; 32]);
    let _ = MasterSample::decode(data, &key);
    if data.len() == MASTER_LEN {
        let mut buf = [0u8; MASTER_LEN];
        buf.copy_from_slice(data);
        teleop_protocol::stream::seal(&mut buf, &key);
        if let Ok(m) = MasterSample::decode(&buf, &key) {
            let mut again = [0u8; MASTER_LEN];
            m.encode(&key, &mut again);
            assert_eq!(again, buf, "decode → encode is not the identity");
        }
    }
});
