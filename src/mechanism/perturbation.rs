//! The `perturbation` fidelity: the LTV system of the linearisation tables
//! ([`Perturbation`]), stepped by the plant's communication-step loop
//! ([`crate::plant::step`]); a refused state names the time, the DOF and the
//! lowest (negative) stiffness eigenvalue
//! ([`Perturbation::divergence_message`]).

use crate::perturbation::solver::Perturbation;
use crate::plant::StepError;

use crate::plant::step::{Failure, SubStepping};

impl SubStepping for Perturbation {
    fn now(&self) -> f64 {
        self.state.t
    }

    fn reaccelerate(&mut self) -> Result<(), StepError> {
        Perturbation::reaccelerate(self).map_err(|d| StepError::Diverged {
            time: d.time,
            message: d.message,
        })
    }

    fn keep_good(&mut self) {
        Perturbation::keep_good(self)
    }

    fn advance(&mut self, h: f64, t_next: f64) -> Result<(), Failure> {
        self.try_step(h, t_next).map_err(Failure::Refused)
    }

    fn roll_back(&mut self, t_next: f64, why: String) -> String {
        Perturbation::roll_back(self);
        self.divergence_message(t_next, &why)
    }
}
