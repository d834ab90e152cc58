//! The communication step of every fidelity that sub-steps (the mechanism
//! FMU's `perturbation`, `nonlinear` and `ami`, and the bare
//! [`crate::ami::AmiIntegrator`]), one loop for all:
//!
//! 1. held inputs that changed at the communication point re-solve the
//!    accelerations at t (second order at input jumps);
//! 2. the state at t so reached is kept as the start of the step
//!    ([`SubStepping::keep_start`], for a fidelity that can undo a whole
//!    step);
//! 3. `n_sub` sub-steps of `h_sub` to t + h (the last one ends exactly at
//!    t + h), each from a state kept as the last good one;
//! 4. a sub-step whose state is refused (diverged: non-finite, a singular
//!    iteration matrix, or beyond the validity bounds × `maxDeviation`) goes
//!    back to the last good state and ends the step with
//!    [`StepError::Diverged`] at the last good time, the message from
//!    [`SubStepping::roll_back`]; a sub-step that cannot be taken ends it
//!    likewise, the state as the fidelity left it.
//!
//! What a fidelity checks beyond its sub-steps (the `ami` fidelity's
//! validity bounds at the communication point, undone to the start of the
//! step) is its own, after the loop. No allocation unless a step fails
//! (then: the message).

use super::StepError;

/// Why a sub-step failed.
pub(crate) enum Failure {
    /// The state reached is refused (why): go back to the last good one.
    Refused(String),
    /// The sub-step could not be taken.
    Failed(StepError),
}

/// A fidelity's state as the communication-step loop sees it.
pub(crate) trait SubStepping {
    /// Time of the current state [s].
    fn now(&self) -> f64;
    /// Re-solve the accelerations at the current time for the held inputs
    /// (they changed at the communication point).
    fn reaccelerate(&mut self) -> Result<(), StepError>;
    /// Keep the current state, at the communication point t with
    /// accelerations consistent with the held inputs, as the start of the
    /// step (no allocation; default: nothing to keep).
    fn keep_start(&mut self) {}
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
pub(crate) fn communication_step<S: SubStepping + ?Sized>(
    s: &mut S,
    t: f64,
    h: f64,
    (n_sub, h_sub): (usize, f64),
    jump: bool,
) -> Result<(), StepError> {
    if jump {
        s.reaccelerate()?;
    }
    s.keep_start();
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A scalar "fidelity" x' = 1 that records the loop's calls and refuses
    /// the sub-step that would reach `refuse_at` [s].
    struct Probe {
        t: f64,
        good: f64,
        start: Option<f64>,
        refuse_at: f64,
        calls: Vec<&'static str>,
    }

    impl SubStepping for Probe {
        fn now(&self) -> f64 {
            self.t
        }
        fn reaccelerate(&mut self) -> Result<(), StepError> {
            self.calls.push("reaccelerate");
            Ok(())
        }
        fn keep_start(&mut self) {
            self.calls.push("start");
            self.start = Some(self.t);
        }
        fn keep_good(&mut self) {
            self.good = self.t;
        }
        fn advance(&mut self, _h: f64, t_next: f64) -> Result<(), Failure> {
            self.calls.push("advance");
            self.t = t_next;
            if t_next >= self.refuse_at {
                Err(Failure::Refused(format!("refused at {t_next}")))
            } else {
                Ok(())
            }
        }
        fn roll_back(&mut self, t_next: f64, why: String) -> String {
            self.t = self.good;
            format!("{why} (to {t_next})")
        }
    }

    fn probe(refuse_at: f64) -> Probe {
        Probe {
            t: 1.0,
            good: f64::NAN,
            start: None,
            refuse_at,
            calls: Vec::new(),
        }
    }

    #[test]
    fn a_jump_reaccelerates_before_the_start_is_kept_and_the_last_sub_step_ends_at_t_plus_h() {
        let mut p = probe(f64::INFINITY);
        let h = 0.3;
        communication_step(&mut p, 1.0, h, (3, h / 3.0), true).unwrap();
        assert_eq!(
            p.calls,
            ["reaccelerate", "start", "advance", "advance", "advance"]
        );
        assert_eq!(p.start, Some(1.0));
        assert_eq!(p.t, 1.0 + h);
        let mut q = probe(f64::INFINITY);
        communication_step(&mut q, 1.0, h, (3, h / 3.0), false).unwrap();
        assert_eq!(q.calls[..2], ["start", "advance"]);
    }

    #[test]
    fn a_refused_sub_step_goes_back_to_the_last_good_state_and_is_diverged_at_its_time() {
        // sub-steps to 1.1, 1.2 (refused), 1.3
        let mut p = probe(1.15);
        let r = communication_step(&mut p, 1.0, 0.3, (3, 0.1), false);
        let Err(StepError::Diverged { time, message }) = r else {
            panic!("expected Diverged, got {r:?}");
        };
        assert_eq!(time, 1.1);
        assert_eq!(p.t, 1.1);
        assert!(message.starts_with("refused at 1.2"), "{message}");
        assert!(message.ends_with("(to 1.2)"), "{message}");
        assert_eq!(p.calls.iter().filter(|c| **c == "advance").count(), 2);
    }
}
