//! The wire format between a vehicle and its controller (`mag drive`), plain enough for any Zenoh
//! client in any language (a ROS 2 bridge, a C program on the vehicle) to speak without mag's
//! codec:
//!
//! - `mag/<run>/vehicle/<id>/observation`: a `u64` sequence number, then the observation as
//!   `f32`s in the layout of [`crate::spaces::AUV_OBS_LAYOUT`], all little-endian
//!   (8 + 4 × obs_dim bytes);
//! - `mag/<run>/vehicle/<id>/command`: the controller's answer, the observation's sequence
//!   number, then the action as `f32`s in the order of [`crate::spaces::AUV_ACT_NAMES`]
//!   (8 + 4 × act_dim bytes);
//! - `mag/<run>/vehicle/<id>/reset`: any payload; the vehicle's episode starts again (a
//!   recurrent controller forgets its memory) and sequence numbers may start again.
//!
//! `<id>` is 1 to 32 of `A-Z a-z 0-9 _ -`. A vehicle's sequence numbers must increase: an
//! observation with one at or below the last answered is refused (a replay, or a reordering).

/// Bytes before the floats of a message: the sequence number.
pub const HEADER: usize = 8;

/// Why a vehicle's message was not answered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, thiserror::Error)]
pub enum Refusal {
    #[error("its size does not fit the policy's observation")]
    Size,
    #[error("it holds a value that is not finite")]
    NonFinite,
    #[error("its sequence number is not above the last one answered")]
    OutOfOrder,
    #[error("its key names no vehicle (1 to 32 of A-Z a-z 0-9 _ -)")]
    BadId,
    #[error("the controller already drives as many vehicles as it may")]
    TooManyVehicles,
}

impl Refusal {
    /// The name it is counted under.
    pub fn name(self) -> &'static str {
        match self {
            Refusal::Size => "size",
            Refusal::NonFinite => "non_finite",
            Refusal::OutOfOrder => "out_of_order",
            Refusal::BadId => "bad_id",
            Refusal::TooManyVehicles => "too_many_vehicles",
        }
    }
}

/// Encodes a sequence number and floats (an observation or a command).
pub fn encode(seq: u64, values: &[f32]) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER + 4 * values.len());
    out.extend_from_slice(&seq.to_le_bytes());
    values.iter().for_each(|v| out.extend_from_slice(&v.to_le_bytes()));
    out
}

/// Decodes a message of exactly `width` floats into `out`; returns its sequence number.
pub fn decode(bytes: &[u8], width: usize, out: &mut Vec<f32>) -> Result<u64, Refusal> {
    if bytes.len() != HEADER + 4 * width {
        return Err(Refusal::Size);
    }
    let (seq, floats) = bytes.split_at(HEADER);
    out.clear();
    out.extend(floats.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])));
    if out.iter().any(|v| !v.is_finite()) {
        return Err(Refusal::NonFinite);
    }
    Ok(u64::from_le_bytes(seq.try_into().expect("HEADER bytes")))
}

/// Whether `id` may name a vehicle.
pub fn valid_id(id: &str) -> bool {
    (1..=32).contains(&id.len()) && id.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_round_trip_and_bad_ones_are_refused_by_reason() {
        let bytes = encode(7, &[1.0, -2.5, 3.25]);
        assert_eq!(bytes.len(), 8 + 12);
        let mut out = Vec::new();
        assert_eq!(decode(&bytes, 3, &mut out), Ok(7));
        assert_eq!(out, [1.0, -2.5, 3.25]);
        assert_eq!(decode(&bytes, 2, &mut out), Err(Refusal::Size));
        assert_eq!(decode(&bytes[..5], 0, &mut out), Err(Refusal::Size));
        assert_eq!(decode(&encode(1, &[f32::NAN]), 1, &mut out), Err(Refusal::NonFinite));
        assert!(valid_id("auv-1") && valid_id("A_9") && !valid_id("") && !valid_id("a/b") && !valid_id("*"));
        assert!(!valid_id(&"x".repeat(33)));
    }
}
