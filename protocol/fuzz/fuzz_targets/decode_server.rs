//! Any bytes → ServerSample::decode (and the header peek): never a panic; round trip of
//! whatever decodes after re-signing.
#![no_main]
use libfuzzer_sys::fuzz_target;
use teleop_protocol::{stream::peek, ServerSample, SessionKey, SERVER_LEN};

fuzz_target!(|data: &[u8]| {
    let key = SessionKey::new(&[0xa5; 32]);
    let _ = peek(data);
    let _ = ServerSample::decode(data, &key);
    if data.len() == SERVER_LEN {
        let mut buf = [0u8; SERVER_LEN];
        buf.copy_from_slice(data);
        teleop_protocol::stream::seal(&mut buf, &key);
        if let Ok(s) = ServerSample::decode(&buf, &key) {
            let mut again = [0u8; SERVER_LEN];
            s.encode(&key, &mut again);
            assert_eq!(again, buf, "decode → encode is not the identity");
        }
    }
});
