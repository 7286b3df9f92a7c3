#![no_main]
//! Ledgers, credits and control messages, the small messages actors and the learner trust for
//! their books and windows: decoding arbitrary bytes never panics; what decodes re-encodes to
//! bytes that decode to the same message.
use libfuzzer_sys::fuzz_target;
use mag_protocol::codec::{self, Message};
use mag_protocol::message::{Control, Credit, Ledger};

fn round_trip<M: Message + PartialEq + std::fmt::Debug>(data: &[u8]) {
    if let Ok(msg) = codec::decode::<M>(data) {
        let bytes = codec::encode(&msg).expect("a decoded message encodes");
        let again: M = codec::decode(&bytes).expect("a re-encoded message decodes");
        assert_eq!(again, msg);
    }
}

fuzz_target!(|data: &[u8]| {
    round_trip::<Ledger>(data);
    round_trip::<Credit>(data);
    round_trip::<Control>(data);
});
