#![no_main]
//! Score requests and replies: decoding never panics; what decodes re-encodes consistently.
use libfuzzer_sys::fuzz_target;
use mag_protocol::codec;
use mag_protocol::message::{ScoreReply, ScoreRequest};

fuzz_target!(|data: &[u8]| {
    if let Ok(msg) = codec::decode::<ScoreRequest>(data) {
        let bytes = codec::encode(&msg).expect("encodes");
        assert_eq!(
            codec::encode(&codec::decode::<ScoreRequest>(&bytes).expect("decodes")).expect("encodes"),
            bytes
        );
    }
    if let Ok(msg) = codec::decode::<ScoreReply>(data) {
        let bytes = codec::encode(&msg).expect("encodes");
        assert_eq!(
            codec::encode(&codec::decode::<ScoreReply>(&bytes).expect("decodes")).expect("encodes"),
            bytes
        );
    }
});
