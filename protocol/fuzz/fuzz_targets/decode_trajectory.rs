#![no_main]
//! Trajectory chunks: decoding arbitrary bytes never panics; what decodes re-encodes to bytes
//! that decode to the same message.
use libfuzzer_sys::fuzz_target;
use mag_protocol::codec;
use mag_protocol::message::TrajectoryChunk;

fuzz_target!(|data: &[u8]| {
    if let Ok(msg) = codec::decode::<TrajectoryChunk>(data) {
        let _ = msg.validate(23, 2, 0);
        let _ = msg.validate(23, 2, 256);
        let bytes = codec::encode(&msg).expect("a decoded message encodes");
        let again: TrajectoryChunk = codec::decode(&bytes).expect("a re-encoded message decodes");
        assert_eq!(codec::encode(&again).expect("encodes"), bytes);
    }
});
