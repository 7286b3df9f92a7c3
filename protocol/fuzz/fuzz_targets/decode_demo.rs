#![no_main]
//! Demonstration files: decoding never panics; a file that decodes re-encodes to bytes that
//! decode to the same demonstrations.
use libfuzzer_sys::fuzz_target;
use mag_protocol::demo::Demonstrations;

fuzz_target!(|data: &[u8]| {
    if let Ok(d) = Demonstrations::decode(data) {
        let bytes = d.encode().expect("a decoded file encodes");
        let again = Demonstrations::decode(&bytes).expect("a re-encoded file decodes");
        assert_eq!(again.encode().expect("encodes"), bytes);
    }
});
