//! Generalised advantage estimation over one segment and one reward signal.
//!
//! Terminal steps do not bootstrap; truncated steps bootstrap from the value of their final
//! observation; the segment's last step, when the episode goes on, bootstraps from the value of
//! the observation after it. Advantages never flow across an episode boundary.

use mag_protocol::message::{TERMINATED, TRUNCATED};

/// One segment's inputs for one signal.
pub struct GaeInput<'a> {
    pub rewards: &'a [f32],
    pub values: &'a [f32],
    pub flags: &'a [u8],
    /// Value of the final observation of each step with the truncated bit, in order (a step with
    /// both bits has one too, unused).
    pub truncated_values: &'a [f32],
    /// Value of the observation after the last step (unused when that step ends its episode).
    pub end_value: f32,
}

/// Writes advantages and value targets (advantage + value) for every step.
pub fn gae(input: &GaeInput, gamma: f32, lambda: f32, adv: &mut [f32], ret: &mut [f32]) {
    let n = input.rewards.len();
    let mut next_value = input.end_value;
    let mut next_adv = 0.0f32;
    let mut trunc = input.truncated_values.len();
    for t in (0..n).rev() {
        let f = input.flags[t];
        // Every step with the truncated bit has a final observation, even a terminal one.
        if f & TRUNCATED != 0 {
            trunc -= 1;
        }
        let (bootstrap, carry) = if f & TERMINATED != 0 {
            (0.0, 0.0)
        } else if f & TRUNCATED != 0 {
            (input.truncated_values[trunc], 0.0)
        } else {
            (next_value, next_adv)
        };
        let delta = input.rewards[t] + gamma * bootstrap - input.values[t];
        adv[t] = delta + gamma * lambda * carry;
        ret[t] = adv[t] + input.values[t];
        next_adv = adv[t];
        next_value = input.values[t];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The textbook definition, one episode at a time: A_t = sum_l (gamma lambda)^l delta_{t+l}.
    fn reference(input: &GaeInput, gamma: f32, lambda: f32) -> Vec<f64> {
        let n = input.rewards.len();
        let (g, l) = (f64::from(gamma), f64::from(lambda));
        let mut deltas = vec![0.0f64; n];
        let mut ends = vec![false; n];
        let mut trunc = 0;
        for t in 0..n {
            let f = input.flags[t];
            if f & TRUNCATED != 0 {
                trunc += 1;
            }
            let boot = if f & TERMINATED != 0 {
                0.0
            } else if f & TRUNCATED != 0 {
                f64::from(input.truncated_values[trunc - 1])
            } else if t + 1 < n {
                f64::from(input.values[t + 1])
            } else {
                f64::from(input.end_value)
            };
            ends[t] = f != 0;
            deltas[t] = f64::from(input.rewards[t]) + g * boot - f64::from(input.values[t]);
        }
        (0..n)
            .map(|t| {
                let mut sum = 0.0;
                let mut k = t;
                loop {
                    sum += (g * l).powi((k - t) as i32) * deltas[k];
                    if ends[k] || k + 1 == n {
                        break sum;
                    }
                    k += 1;
                }
            })
            .collect()
    }

    proptest! {
        #[test]
        fn matches_the_reference_loop(
            steps in prop::collection::vec((-1.0f32..1.0, -2.0f32..2.0, 0u8..8), 1..60),
            end_value in -2.0f32..2.0,
            gamma in 0.5f32..1.0,
            lambda in 0.0f32..1.0,
        ) {
            let rewards: Vec<f32> = steps.iter().map(|s| s.0).collect();
            let values: Vec<f32> = steps.iter().map(|s| s.1).collect();
            // 0..5 -> not done, 5 -> terminated, 6 -> truncated, 7 -> both (terminal wins).
            let flags: Vec<u8> = steps.iter().map(|s| match s.2 { 5 => TERMINATED, 6 => TRUNCATED, 7 => 3, _ => 0 }).collect();
            let truncated_values: Vec<f32> = flags.iter().zip(&values)
                .filter(|(f, _)| **f & TRUNCATED != 0).map(|(_, v)| v * 0.5 + 0.25).collect();
            let input = GaeInput { rewards: &rewards, values: &values, flags: &flags, truncated_values: &truncated_values, end_value };
            let n = rewards.len();
            let (mut adv, mut ret) = (vec![0.0; n], vec![0.0; n]);
            gae(&input, gamma, lambda, &mut adv, &mut ret);
            let want = reference(&input, gamma, lambda);
            for t in 0..n {
                prop_assert!((f64::from(adv[t]) - want[t]).abs() < 1e-4, "step {t}: {} vs {}", adv[t], want[t]);
                prop_assert!((ret[t] - adv[t] - values[t]).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn terminal_steps_do_not_bootstrap_and_truncated_ones_do() {
        let input = GaeInput {
            rewards: &[1.0, 1.0],
            values: &[0.0, 0.0],
            flags: &[TERMINATED, TRUNCATED],
            truncated_values: &[10.0],
            end_value: 100.0,
        };
        let (mut adv, mut ret) = ([0.0; 2], [0.0; 2]);
        gae(&input, 0.5, 1.0, &mut adv, &mut ret);
        assert_eq!(adv, [1.0, 6.0]);
    }
}
