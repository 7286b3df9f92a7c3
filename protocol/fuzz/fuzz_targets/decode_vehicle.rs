#![no_main]
//! A vehicle's observations to `mag drive`: decoding arbitrary bytes never panics, and what
//! decodes is finite, of the asked width, and encodes back to the same bytes.
use libfuzzer_sys::fuzz_target;
use mag_protocol::vehicle;

fuzz_target!(|data: &[u8]| {
    let mut out = Vec::new();
    for width in [0, 2, 23] {
        if let Ok(seq) = vehicle::decode(data, width, &mut out) {
            assert_eq!(out.len(), width);
            assert!(out.iter().all(|v| v.is_finite()));
            assert_eq!(vehicle::encode(seq, &out), data);
        }
    }
});
