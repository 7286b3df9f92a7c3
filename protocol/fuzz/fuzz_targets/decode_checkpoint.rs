#![no_main]
//! Checkpoint files of every kind: reading arbitrary bytes never panics (a damaged checkpoint
//! is an error, and the previous one is resumed from).
use std::path::Path;

use libfuzzer_sys::fuzz_target;
use mag_protocol::checkpoint::{self, CheckpointKind};

fuzz_target!(|data: &[u8]| {
    for kind in [CheckpointKind::Ppo, CheckpointKind::Sac, CheckpointKind::Discriminator] {
        let _ = checkpoint::decode(Path::new("fuzz.ckpt"), kind, data);
    }
});
