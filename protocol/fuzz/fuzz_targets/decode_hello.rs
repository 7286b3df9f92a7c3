#![no_main]
//! Hellos, rejections and control messages: decoding never panics; what decodes round-trips.
use libfuzzer_sys::fuzz_target;
use mag_protocol::codec;
use mag_protocol::message::{Control, Hello, Rejection};

fuzz_target!(|data: &[u8]| {
    if let Ok(msg) = codec::decode::<Hello>(data) {
        assert_eq!(codec::decode::<Hello>(&codec::encode(&msg).expect("encodes")).expect("decodes"), msg);
    }
    if let Ok(msg) = codec::decode::<Rejection>(data) {
        assert_eq!(codec::decode::<Rejection>(&codec::encode(&msg).expect("encodes")).expect("decodes"), msg);
    }
    if let Ok(msg) = codec::decode::<Control>(data) {
        assert_eq!(codec::decode::<Control>(&codec::encode(&msg).expect("encodes")).expect("decodes"), msg);
    }
});
