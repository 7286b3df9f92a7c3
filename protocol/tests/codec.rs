//! The codec's contract: every message round-trips, and no bytes make a decoder panic or
//! allocate without bound; each failure has the right typed error.

use mag_protocol::codec::{self, CodecError, HEADER_LEN, Message, PROTOCOL_VERSION};
use mag_protocol::floats::Floats;
use mag_protocol::keys::Role;
use mag_protocol::message::*;
use mag_protocol::snapshot::{Activation, Head, PolicySnapshot};
use proptest::prelude::*;

fn floats(max: usize) -> impl Strategy<Value = Floats> {
    proptest::collection::vec(any::<f32>(), 0..max).prop_map(Floats)
}

fn chunk() -> impl Strategy<Value = TrajectoryChunk> {
    (
        any::<u32>(),
        any::<u64>(),
        any::<u32>(),
        any::<u64>(),
        any::<u64>(),
        floats(64),
        floats(16),
        proptest::collection::vec(0u8..4, 0..8),
    )
        .prop_map(|(actor, incarnation, env, seq, policy_version, obs, actions, flags)| {
            TrajectoryChunk {
                run: "run".into(),
                actor,
                incarnation,
                env,
                seq,
                first_step: seq.wrapping_mul(64),
                first_episode: seq / 3,
                policy_version,
                obs_dim: 23,
                act_dim: 2,
                obs: obs.clone(),
                actions,
                log_probs: Floats(vec![0.5; flags.len()]),
                rewards: Floats(vec![-0.001; flags.len()]),
                flags,
                final_obs: obs,
                next_obs: Floats(vec![1.0; 23]),
                memory: Floats::default(),
            }
        })
}

fn snapshot(version: u64) -> PolicySnapshot {
    let mut s = PolicySnapshot {
        version,
        obs_dim: 3,
        act_dim: 2,
        hidden: vec![4],
        activation: Activation::Tanh,
        memory: None,
        head: Head::Gaussian,
        obs_mean: Floats(vec![0.0; 3]),
        obs_std: Floats(vec![1.0; 3]),
        obs_clip: 5.0,
        weights: Floats(vec![]),
        log_std: Floats(vec![-0.5, 0.1]),
    };
    s.weights = Floats((0..s.parameter_count()).map(|i| (i as f32 * 0.37).sin()).collect());
    s
}

/// NaN != NaN, so compare encodings.
fn same_bytes<M: Message>(a: &M, b: &M) -> bool {
    codec::encode(a).unwrap() == codec::encode(b).unwrap()
}

proptest! {
    #[test]
    fn trajectory_chunks_round_trip(c in chunk()) {
        let bytes = codec::encode(&c).unwrap();
        let back: TrajectoryChunk = codec::decode(&bytes).unwrap();
        prop_assert!(same_bytes(&back, &c));
    }

    #[test]
    fn every_other_message_round_trips(version in any::<u64>(), id in any::<u32>(), rewards in floats(32), hash in any::<u64>()) {
        let update = PolicyUpdate { run: "r".into(), snapshot: snapshot(version) };
        prop_assert_eq!(codec::decode::<PolicyUpdate>(&codec::encode(&update).unwrap()).unwrap(), update);
        let req = ScoreRequest { run: "r".into(), request_id: version, obs_dim: 3, act_dim: 2, obs: rewards.clone(), actions: rewards.clone() };
        prop_assert!(same_bytes(&codec::decode::<ScoreRequest>(&codec::encode(&req).unwrap()).unwrap(), &req));
        let reply = ScoreReply { request_id: version, discriminator_version: 7, rewards };
        prop_assert!(same_bytes(&codec::decode::<ScoreReply>(&codec::encode(&reply).unwrap()).unwrap(), &reply));
        let hello = Hello { protocol_version: PROTOCOL_VERSION, run: "r".into(), role: Role::Actor, id, incarnation: version, obs_dim: 23, act_dim: 2, config_hash: hash };
        prop_assert_eq!(codec::decode::<Hello>(&codec::encode(&hello).unwrap()).unwrap(), hello);
        let rej = Rejection { field: "obs_dim".into(), ours: "23".into(), theirs: "24".into() };
        prop_assert_eq!(codec::decode::<Rejection>(&codec::encode(&rej).unwrap()).unwrap(), rej);
        let stop = Control::Stop { reason: "done".into() };
        prop_assert_eq!(codec::decode::<Control>(&codec::encode(&stop).unwrap()).unwrap(), stop);
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
        let _ = codec::decode::<TrajectoryChunk>(&bytes);
        let _ = codec::decode::<PolicyUpdate>(&bytes);
        let _ = codec::decode::<Hello>(&bytes);
    }

    #[test]
    fn arbitrary_bodies_in_a_valid_envelope_never_panic(body in proptest::collection::vec(any::<u8>(), 0..2048)) {
        // A well-formed header with a correct checksum around random bytes reaches bincode.
        let mut bytes = codec::encode(&Control::Stop { reason: String::new() }).unwrap();
        bytes.truncate(HEADER_LEN);
        bytes[6] = 3; // trajectory
        bytes[8..12].copy_from_slice(&(body.len() as u32).to_le_bytes());
        bytes[12..16].copy_from_slice(&crc32fast::hash(&body).to_le_bytes());
        bytes.extend_from_slice(&body);
        let _ = codec::decode::<TrajectoryChunk>(&bytes);
    }

    #[test]
    fn every_truncation_is_a_truncation_error(c in chunk(), cut in 0usize..10_000) {
        let bytes = codec::encode(&c).unwrap();
        let cut = cut % bytes.len();
        let err = codec::decode::<TrajectoryChunk>(&bytes[..cut]).unwrap_err();
        prop_assert!(matches!(err, CodecError::Truncated { .. }), "{err:?}");
    }

    /// No flipped bit yields another message: the checksum covers the body, and a flip in the
    /// header's protocol version that lands on another version this build reads the message's
    /// layout in (a chunk reads the same since version 2) decodes to the same message.
    #[test]
    fn every_bit_flip_is_detected_or_changes_nothing(c in chunk(), byte in 0usize..10_000, bit in 0u8..8) {
        let mut bytes = codec::encode(&c).unwrap();
        let i = byte % bytes.len();
        bytes[i] ^= 1 << bit;
        match codec::decode::<TrajectoryChunk>(&bytes) {
            Err(_) => {}
            Ok(d) => prop_assert!((4..6).contains(&i) && same_bytes(&d, &c), "flip at byte {i} decoded"),
        }
    }
}

#[test]
fn a_huge_length_prefix_is_refused_before_reading() {
    let mut bytes = codec::encode(&Control::Stop { reason: "x".into() }).unwrap();
    bytes[8..12].copy_from_slice(&u32::MAX.to_le_bytes());
    assert!(matches!(codec::decode::<Control>(&bytes), Err(CodecError::TooLarge { .. })));
    bytes[8..12].copy_from_slice(&1000u32.to_le_bytes());
    assert!(matches!(codec::decode::<Control>(&bytes), Err(CodecError::Truncated { .. })));
    assert!(matches!(
        codec::decode_with_limit::<Control>(&bytes, 10),
        Err(CodecError::TooLarge { len: 1000, limit: 10 })
    ));
}

#[test]
fn a_huge_length_inside_the_body_is_a_body_error_not_an_allocation() {
    // A chunk whose run string claims 2^62 bytes: bincode must refuse it, not allocate.
    let mut body = vec![0xffu8]; // varint marker for u64
    body.extend_from_slice(&(1u64 << 62).to_le_bytes());
    let mut bytes = codec::encode(&Control::Stop { reason: String::new() }).unwrap();
    bytes.truncate(HEADER_LEN);
    bytes[6] = 3;
    bytes[8..12].copy_from_slice(&(body.len() as u32).to_le_bytes());
    bytes[12..16].copy_from_slice(&crc32fast::hash(&body).to_le_bytes());
    bytes.extend_from_slice(&body);
    assert!(matches!(codec::decode::<TrajectoryChunk>(&bytes), Err(CodecError::Body(_))));
}

#[test]
fn an_older_protocol_version_is_refused_with_both_versions_named() {
    // Credits changed in version 3: one written by version 2 is refused, naming both.
    let credit =
        Credit { run: "r".into(), actor: 1, incarnation: 2, env: 0, until_seq: 9, policy_version: 4 };
    let mut bytes = codec::encode(&credit).unwrap();
    bytes[4..6].copy_from_slice(&2u16.to_le_bytes());
    let err = codec::decode::<Credit>(&bytes).unwrap_err();
    assert_eq!(err, CodecError::UnsupportedVersion { found: 2, supported: PROTOCOL_VERSION });
    let text = err.to_string();
    assert!(text.contains('2') && text.contains(&PROTOCOL_VERSION.to_string()));
    // A stop has read the same since version 2; version 1 and a newer build's are refused.
    let mut bytes = codec::encode(&Control::Stop { reason: "x".into() }).unwrap();
    bytes[4..6].copy_from_slice(&2u16.to_le_bytes());
    assert_eq!(codec::decode::<Control>(&bytes).unwrap(), Control::Stop { reason: "x".into() });
    for v in [1, PROTOCOL_VERSION + 1] {
        bytes[4..6].copy_from_slice(&v.to_le_bytes());
        assert!(matches!(codec::decode::<Control>(&bytes), Err(CodecError::UnsupportedVersion { .. })));
    }
}

#[test]
fn a_message_of_another_kind_is_refused() {
    let bytes = codec::encode(&Control::Stop { reason: "x".into() }).unwrap();
    assert!(matches!(codec::decode::<TrajectoryChunk>(&bytes), Err(CodecError::WrongKind { .. })));
    assert!(matches!(
        codec::decode::<TrajectoryChunk>(b"GARBAGE GARBAGE GARBAGE"),
        Err(CodecError::BadMagic)
    ));
}

#[test]
fn validation_reports_shape_and_non_finite_values() {
    let mut c = TrajectoryChunk {
        run: "r".into(),
        actor: 0,
        incarnation: 1,
        env: 0,
        seq: 0,
        first_step: 0,
        first_episode: 0,
        policy_version: 3,
        obs_dim: 2,
        act_dim: 1,
        obs: Floats(vec![0.0; 4]),
        actions: Floats(vec![0.0; 2]),
        log_probs: Floats(vec![0.0; 2]),
        rewards: Floats(vec![0.0; 2]),
        flags: vec![0, TRUNCATED],
        final_obs: Floats(vec![0.0; 2]),
        next_obs: Floats(vec![0.0; 2]),
        memory: Floats::default(),
    };
    assert_eq!(c.validate(2, 1, 0), Ok(()));
    assert!(matches!(c.validate(3, 1, 0), Err(InvalidChunk::ObsDim { found: 2, expected: 3 })));
    c.rewards.0[1] = f32::NAN;
    assert_eq!(c.validate(2, 1, 0), Err(InvalidChunk::NonFinite { field: "rewards", index: 1 }));
    assert_eq!(c.validate(2, 1, 0).unwrap_err().reason(), "non_finite");
    c.rewards.0[1] = 0.0;
    // Actions and log-probabilities are checked as well: an actor's broken policy or sampler.
    c.actions.0[0] = f32::INFINITY;
    assert_eq!(c.validate(2, 1, 0), Err(InvalidChunk::NonFinite { field: "actions", index: 0 }));
    c.actions.0[0] = 0.0;
    c.log_probs.0[1] = f32::NEG_INFINITY;
    assert_eq!(c.validate(2, 1, 0), Err(InvalidChunk::NonFinite { field: "log_probs", index: 1 }));
    c.log_probs.0[1] = 0.0;
    c.final_obs.0.pop();
    assert!(matches!(c.validate(2, 1, 0), Err(InvalidChunk::Length { field: "final_obs", .. })));
}

#[test]
fn a_hello_mismatch_names_the_field_and_both_values() {
    let ours = Hello {
        protocol_version: 1,
        run: "r".into(),
        role: Role::Learner,
        id: 0,
        incarnation: 1,
        obs_dim: 23,
        act_dim: 2,
        config_hash: 5,
    };
    let theirs = Hello { obs_dim: 24, role: Role::Actor, ..ours.clone() };
    let rej = ours.check(&theirs).unwrap_err();
    assert_eq!(rej, Rejection { field: "obs_dim".into(), ours: "23".into(), theirs: "24".into() });
    assert!(ours.check(&Hello { role: Role::Actor, id: 9, ..ours.clone() }).is_ok());
}
