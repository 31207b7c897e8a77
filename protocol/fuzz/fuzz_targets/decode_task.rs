//! Any bytes → TaskSample::decode: refused or decoded, never a panic; whatever decodes
//! re-encodes to the same bytes. Re-signed half the time to reach the field checks.
#![no_main]
use libfuzzer_sys::fuzz_target;
use teleop_protocol::{SessionKey, TaskSample, TASK_LEN};

fuzz_target!(|data: &[u8]| {
    let key = SessionKey::new(&[0x5a; 32]);
    let _ = TaskSample::decode(data, &key);
    if data.len() == TASK_LEN {
        let mut buf = [0u8; TASK_LEN];
        buf.copy_from_slice(data);
        teleop_protocol::stream::seal(&mut buf, &key);
        if let Ok(m) = TaskSample::decode(&buf, &key) {
            let mut again = [0u8; TASK_LEN];
            m.encode(&key, &mut again);
            assert_eq!(again, buf, "decode → encode is not the identity");
        }
    }
});
