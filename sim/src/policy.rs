//! What acts in an environment: the expert, a trained policy snapshot, or anything else.

/// Maps an observation to an action in [-1, 1]^act_dim.
pub trait Policy {
    /// A short name for reports ("expert", a file name, ...).
    fn name(&self) -> String;
    /// Called at the start of every episode, for policies with internal state.
    fn reset(&mut self) {}
    /// Writes the action for `obs` into `action`.
    fn act(&mut self, obs: &[f32], action: &mut [f32]);
    /// Told the action the environment really ran when it differs from the one `act` gave
    /// (demonstrations recorded with injected noise), for policies that predict from it.
    fn executed(&mut self, _action: &[f32]) {}
}
