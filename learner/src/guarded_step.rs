//! One optimiser step guarded against non-finite values, as PPO, SAC and GAIL all take it: the
//! gradients' global norm first; a non-finite loss or norm skips the step (counted, an error after
//! too many in a row: the error policy is in [`crate::error`]); otherwise the gradients are
//! clipped to a global norm and the optimiser steps. The caller ends the streak of skipped steps
//! ([`NonFinite::good`]) once the whole update it belongs to has stepped: SAC's update is three
//! steps, and a critic that steps must not hide an actor that never does.

use burn::module::{Module, ParamId};
use burn::optim::{GradientsParams, ModuleOptimizer};

use crate::error::LearnerError;
use crate::nets;
use crate::nonfinite::NonFinite;

/// What a guarded step checks and clips against.
pub struct Guard<'a> {
    /// The module's float parameters with their ranks ([`nets::float_params`]).
    pub params: &'a [(ParamId, usize)],
    /// Largest global gradient norm; 0 leaves the gradients as they are.
    pub max_grad_norm: f64,
    /// The learner's count of skipped steps.
    pub nonfinite: &'a mut NonFinite,
    /// Skipped steps in a row that end training with an error.
    pub max_nonfinite: u32,
}

/// Steps `module` by `grads` at learning rate `lr` unless `loss` or the gradients are not finite.
/// Returns the gradients' global norm before clipping, or `None` when the step was skipped.
pub fn guarded_step<M: Module>(
    optim: &mut ModuleOptimizer,
    lr: f64,
    module: &mut M,
    mut grads: GradientsParams,
    loss: f64,
    guard: Guard<'_>,
) -> Result<Option<f64>, LearnerError> {
    let norm = nets::grad_norm(&grads, guard.params);
    if !loss.is_finite() || !norm.is_finite() {
        guard.nonfinite.skip(guard.max_nonfinite)?;
        return Ok(None);
    }
    nets::clip_grad_norm(&mut grads, guard.params, norm, guard.max_grad_norm);
    *module = optim.step(lr, module.clone(), grads);
    Ok(Some(norm))
}
