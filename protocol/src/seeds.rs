//! Every seed a run derives from its run seed, in one place, so that no two streams of
//! randomness share one by accident. The salts are fixed: changing one changes every result made
//! with that seed (the committed reports included).

/// The in-process run's action sampling (`mag learn`).
pub fn sampling(run: u64) -> u64 {
    run ^ 0x4143_5400
}

/// PPO's own generator (minibatch order).
pub fn ppo(run: u64) -> u64 {
    run ^ 0x5050_4f00
}

/// SAC's own generator (replay sampling, action noise in the update).
pub fn sac(run: u64) -> u64 {
    run ^ 0x5341_4300
}

/// The discriminator's initial weights.
pub fn discriminator(run: u64) -> u64 {
    run ^ 0xd15c
}

/// The discriminator's own generator (batch order, expert rows, mixing), from its init seed.
pub fn discriminator_batches(init: u64) -> u64 {
    init ^ 0x4741_494c
}

/// The expert demonstrations a run records for itself.
pub fn demonstrations(run: u64) -> u64 {
    run ^ 0xde70
}

/// The exploration noise added to the expert's actions while recording, from the recording seed.
pub fn demonstration_noise(recording: u64) -> u64 {
    recording ^ 0x6e6f_6973
}

/// The final tracking test of a trained run (and of the expert beside it).
pub fn evaluation(run: u64) -> u64 {
    run + 1000
}

/// The periodic evaluations during training (`[eval] every`): apart from the final test's, so
/// that the policy kept as best is not chosen on the starts that then judge it.
pub fn validation(run: u64) -> u64 {
    run ^ 0x7661_6c00
}

/// One actor process start: its environments' episodes and its action sampling. The
/// incarnation (random per start) keeps a restarted actor from repeating its episodes.
pub fn actor(run: u64, id: u32, incarnation: u64) -> u64 {
    run ^ (u64::from(id) << 40) ^ incarnation
}
