//! Optimiser steps skipped for a non-finite loss or gradient, counted in total and in a row
//! (the error policy is in [`crate::error`]).

use serde::{Deserialize, Serialize};

use crate::error::LearnerError;

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct NonFinite {
    /// Steps skipped since the start.
    pub skipped: u64,
    /// Steps skipped since the last good one.
    pub streak: u32,
}

impl NonFinite {
    /// Counts one skipped step; an error once `max` have been skipped in a row.
    pub fn skip(&mut self, max: u32) -> Result<(), LearnerError> {
        self.skipped += 1;
        self.streak += 1;
        if self.streak >= max { Err(LearnerError::NonFinite(self.streak)) } else { Ok(()) }
    }

    /// A good step ends the streak.
    pub fn good(&mut self) {
        self.streak = 0;
    }
}
