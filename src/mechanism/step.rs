//! The communication step of the fidelities the plant sub-steps itself
//! (`perturbation`, `nonlinear`; the `ami` fidelity sub-steps inside its
//! modal integrator, [`super::ami::AmiCore::step`]), one loop
//! for both:
//!
//! 1. held inputs that changed at the communication point re-solve the
//!    accelerations at t (second order at input jumps);
//! 2. `n_sub` sub-steps of `h_sub` to t + h (the last one ends exactly at
//!    t + h), each from a state kept as the last good one;
//! 3. a sub-step whose state is refused (diverged: non-finite or beyond the
//!    validity bounds × `maxDeviation`) goes back to the last good state and
//!    ends the step with [`StepError::Diverged`] at the last good time; a
//!    sub-step that cannot be taken ends it likewise, the state as the
//!    fidelity left it.
//!
//! No allocation unless a step fails (then: the message).

use crate::plant::StepError;

/// Why a sub-step failed.
pub(super) enum Failure {
    /// The state reached is refused (why): go back to the last good one.
    Refused(String),
    /// The sub-step could not be taken.
    Failed(StepError),
}

/// A fidelity's state as the communication-step loop sees it.
pub(super) trait SubStepping {
    /// Time of the current state [s].
    fn now(&self) -> f64;
    /// Re-solve the accelerations at the current time for the held inputs
    /// (they changed at the communication point).
    fn reaccelerate(&mut self) -> Result<(), StepError>;
    /// Keep the current state as the last good one (no allocation).
    fn keep_good(&mut self);
    /// One sub-step of (planned) length `h` [s] to `t_next` [s].
    fn advance(&mut self, h: f64, t_next: f64) -> Result<(), Failure>;
    /// Go back to the last good state; the message of the refusal `why` of
    /// the sub-step to `t_next` [s].
    fn roll_back(&mut self, t_next: f64, why: String) -> String;
}

/// One communication step t → t + h [s] in `n_sub` sub-steps of `h_sub`
/// [s] ([`crate::plant::substep_plan`]); `jump`: the held inputs changed.
pub(super) fn communication_step(
    s: &mut dyn SubStepping,
    t: f64,
    h: f64,
    (n_sub, h_sub): (usize, f64),
    jump: bool,
) -> Result<(), StepError> {
    if jump {
        s.reaccelerate()?;
    }
    let t_end = t + h;
    for j in 1..=n_sub {
        let t_now = s.now();
        let t_next = if j == n_sub {
            t_end
        } else {
            t + h_sub * j as f64
        };
        s.keep_good();
        match s.advance(h_sub, t_next) {
            Ok(()) => {}
            Err(Failure::Failed(e)) => return Err(e),
            Err(Failure::Refused(why)) => {
                let message = s.roll_back(t_next, why);
                return Err(StepError::Diverged {
                    time: t_now,
                    message,
                });
            }
        }
    }
    Ok(())
}
