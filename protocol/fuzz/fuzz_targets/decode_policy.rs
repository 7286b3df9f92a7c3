#![no_main]
//! Policy updates and the snapshots inside: decoding never panics; a snapshot that decodes and
//! validates runs its forward pass without panicking.
use libfuzzer_sys::fuzz_target;
use mag_protocol::codec;
use mag_protocol::message::PolicyUpdate;
use mag_protocol::snapshot::{PolicySnapshot, Scratch};

fuzz_target!(|data: &[u8]| {
    if let Ok(msg) = codec::decode::<PolicyUpdate>(data) {
        let bytes = codec::encode(&msg).expect("a decoded message encodes");
        let again: PolicyUpdate = codec::decode(&bytes).expect("a re-encoded message decodes");
        assert_eq!(codec::encode(&again).expect("encodes"), bytes);
        if msg.snapshot.validate().is_ok() && msg.snapshot.parameter_count() < 1 << 20 {
            let obs = vec![0.5; msg.snapshot.obs_dim as usize];
            let mut out = vec![0.0; msg.snapshot.act_dim as usize];
            let mut memory = vec![0.0; msg.snapshot.memory_size()];
            msg.snapshot.mean_action(&obs, &mut memory, &mut out, &mut Scratch::default());
        }
    }
    let _ = codec::decode::<PolicySnapshot>(data);
});
