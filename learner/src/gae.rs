//! Generalised advantage estimation over one segment and one reward signal.
//!
//! Terminal steps do not bootstrap (unless the signal asks to: see
//! [`GaeInput::bootstrap_terminals`]); truncated steps bootstrap from the value of their final
//! observation; the segment's last step, when the episode goes on, bootstraps from the value of
//! the observation after it. Advantages never flow across an episode boundary.

use mag_protocol::message::TERMINATED;

/// One segment's inputs for one signal.
pub struct GaeInput<'a> {
    pub rewards: &'a [f32],
    pub values: &'a [f32],
    pub flags: &'a [u8],
    /// Value of the final observation of each step that ended its episode, in order.
    pub final_values: &'a [f32],
    /// Value of the observation after the last step (unused when that step ends its episode).
    pub end_value: f32,
    /// Treat terminal steps like truncated ones (bootstrap from their final observation).
    pub bootstrap_terminals: bool,
}

/// Writes advantages and value targets (advantage + value) for every step.
pub fn gae(input: &GaeInput, gamma: f32, lambda: f32, adv: &mut [f32], ret: &mut [f32]) {
    let n = input.rewards.len();
    let mut next_value = input.end_value;
    let mut next_adv = 0.0f32;
    let mut done_index = input.final_values.len();
    for t in (0..n).rev() {
        let f = input.flags[t];
        let (bootstrap, carry) = if f == 0 {
            (next_value, next_adv)
        } else {
            done_index -= 1;
            let terminal = f & TERMINATED != 0 && !input.bootstrap_terminals;
            (if terminal { 0.0 } else { input.final_values[done_index] }, 0.0)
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
    use mag_protocol::message::TRUNCATED;
    use proptest::prelude::*;

    /// The textbook definition, one episode at a time: A_t = sum_l (gamma lambda)^l delta_{t+l}.
    fn reference(input: &GaeInput, gamma: f32, lambda: f32) -> Vec<f64> {
        let n = input.rewards.len();
        let (g, l) = (f64::from(gamma), f64::from(lambda));
        let mut deltas = vec![0.0f64; n];
        let mut ends = vec![false; n];
        let mut done = 0;
        for t in 0..n {
            let f = input.flags[t];
            if f != 0 {
                done += 1;
            }
            let boot = if f & TERMINATED != 0 && !input.bootstrap_terminals {
                0.0
            } else if f != 0 {
                f64::from(input.final_values[done - 1])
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
            bootstrap_terminals in any::<bool>(),
        ) {
            let rewards: Vec<f32> = steps.iter().map(|s| s.0).collect();
            let values: Vec<f32> = steps.iter().map(|s| s.1).collect();
            // 0..5 -> not done, 5 -> terminated, 6 -> truncated, 7 -> both (terminal wins).
            let flags: Vec<u8> = steps.iter().map(|s| match s.2 { 5 => TERMINATED, 6 => TRUNCATED, 7 => 3, _ => 0 }).collect();
            let final_values: Vec<f32> = flags.iter().zip(&values)
                .filter(|(f, _)| **f != 0).map(|(_, v)| v * 0.5 + 0.25).collect();
            let input = GaeInput { rewards: &rewards, values: &values, flags: &flags, final_values: &final_values, end_value, bootstrap_terminals };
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
        let mut input = GaeInput {
            rewards: &[1.0, 1.0],
            values: &[0.0, 0.0],
            flags: &[TERMINATED, TRUNCATED],
            final_values: &[4.0, 10.0],
            end_value: 100.0,
            bootstrap_terminals: false,
        };
        let (mut adv, mut ret) = ([0.0; 2], [0.0; 2]);
        gae(&input, 0.5, 1.0, &mut adv, &mut ret);
        assert_eq!(adv, [1.0, 6.0]);
        // A signal that bootstraps terminals values the capture like the states after it.
        input.bootstrap_terminals = true;
        gae(&input, 0.5, 1.0, &mut adv, &mut ret);
        assert_eq!(adv, [3.0, 6.0]);
    }
}
