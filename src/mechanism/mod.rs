//! The mechanism FMU (`[plant] kind = "mechanism"`): one interface for every
//! fidelity.
//!
//! Variables (value reference = position in this order):
//!
//! | name | causality | type | meaning |
//! |---|---|---|---|
//! | `fidelity` | parameter (fixed) | Enumeration `Fidelity` | 1 `nonlinear`, 2 `perturbation` (default) |
//! | `stiffening` | parameter (fixed) | Enumeration `Stiffening` | 1 `full`, 2 `quasiStatic`, 3 `noRotation`, 4 `static`, 5 `noGeometric` |
//! | `internalExcitation` | parameter (fixed) | Boolean | apply σεm0(t) (default true) |
//! | `exactNominalOutputs` | parameter (tunable) | Boolean | `Mee`, `u0` by exact inverse dynamics (default true) or from the linearisation tables (perturbation and ami) |
//! | `maxStep` | parameter (tunable) | Real [s] | largest internal step |
//! | `rhoInf` | parameter (fixed) | Real | generalised-α ρ∞ |
//! | `grid` | parameter (fixed) | Real [s] | linearisation grid step |
//! | `Kp[i]` | parameter (fixed) | Real [N m/rad] | proportional gain of actuator i inside the plant |
//! | `du[i]` | input | Real [N.m] | actuator torque perturbation δu_d |
//! | `sigma[j]` | input | Real [N or N.m] | extra internal excitation on flexible DOF j |
//! | `de[i]` | output | Real [rad] | joint deviation e − e0(t) (0 for prescribed joints) |
//! | `dtau[i]` | output | Real [N.m] | torque perturbation: reaction of a prescribed joint, δu_d − Kp δe of an actuated one |
//! | `P.x`, `P.y` | output | Real [m] | absolute position of output point P |
//! | `P.dx`, `P.dy` | output | Real [m] | deviation from the nominal rigid position |
//! | `P.z`, `P.dz` | output | Real [m] | spatial scenes only (after `P.y`, `P.dy`): z position and its deviation |
//! | `P.v` | output | Real [m] | transverse deflection in the frame of the first joint |
//! | `omega[r]` | output | Real [rad/s] | lowest natural frequencies at t (negative: growth rate of an instability) |
//! | `tipTolerance`, `autoBandwidth` | parameter (fixed) | Real [m, rad/s] | `fidelity = auto` ([`crate::mechanism::auto`]) |
//! | `chosenFidelity`, `chosenModes`, `chosenModeCorrection`, `tipErrorEstimate` | output (discrete) | Real [1, 1, 1, m] | the fidelity in use (its item), AMI modes and correction item, and the auto estimate (Reals: importers that read every output as a Real keep working) |
//! | `newtonTolerance` | parameter (tunable) | Real [1] | relative Newton tolerance R of the nonlinear fidelity (`flexplant simulate --newton-tol`: every \|Δq_k\| ≤ R/10 + R \|q_k\|), in (0, [`NEWTON_TOLERANCE_MAX`]], default [`Settings::newton_rtol`](crate::perturbation::Settings::newton_rtol); applied at initialisation and at every step (a change between steps only moves the stopping point of the next iterations: the state and the iteration matrix do not depend on it, and the FMU state carries it with the variable values); ignored by the other fidelities |
//! | `masses.N.m`, `links.L.EI`, … | parameter (fixed) | Real [kg, N m², …] | tunable physics of `[fmu] parameters` ([`crate::mechanism::tunable`]), after `newtonTolerance` |
//!
//! Tunable physics: at initialisation the instance switches to the model of
//! the parameters' values (the scene rebuilt with them, [`crate::mechanism::tunable::Physics::rebuilt_scene`]),
//! taken from the model's cache of value sets (at most
//! [`crate::mechanism::tunable::MAX_VARIANTS`], each with its own set-up and AMI
//! caches) or built and cached there; the saved state carries the values.
//!
//! Initialisation computes the nominal motion and the linearisation tables
//! over the experiment of `fmi2SetupExperiment` ([`PlantInstance::set_experiment`];
//! without a stop time the default experiment's; every fidelity: the nonlinear one uses them
//! for the outputs ω, δτ of prescribed joints and the fallback of the nominal positions,
//! and builds only their first grid interval when those outputs are not read,
//! [`Needs`]); the time it took is logged
//! (category logSolver) at the first step. Changing a parameter that
//! affects them (grid) recomputes them; changing the variant, Kp or ρ∞ only
//! rebuilds the mode table and the stepper. The nonlinear fidelity applies
//! u = u0(t) + δu_d − Kp (e − e0(t)) to the nonlinear engine.
//!
//! Held inputs: `du[i]` and `sigma[j]` are held over the communication step
//! (zero-order hold) and also count at `fmi2ExitInitializationMode` (the
//! accelerations at t0 are consistent with them). When they differ from the
//! held ones at the start of `fmi2DoStep`, every fidelity re-solves its
//! accelerations for them (the nonlinear one for one rigid inverse dynamics,
//! one mass matrix and one LU more per such step; the quasi-static variants
//! are left as they are: first order at input jumps), so the response is
//! second-order accurate in `maxStep` (`tests/perturbation_held_input.rs`).
//! In the nonlinear fidelity `Kp[i]` is an implicit spring of the joint
//! towards e0(t) ([`Simulator::set_dof_springs`]), second order as well.

//!
//! Files: [`auto`] (`fidelity = auto`), [`tunable`] (`[fmu] parameters`),
//! [`variables`] (the variable table and its [`Layout`] of value
//! references), [`model`] (the immutable plant, its caches and tunable
//! physics), [`instance`] (one simulation: set-up, initialisation, outputs),
//! one file per fidelity ([`nonlinear`], [`perturbation`], [`ami`]; each
//! steps through the one communication-step loop with rollback,
//! [`crate::plant::step`]) and the one encoding of a saved state
//! ([`state`]).

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

pub mod ami;
pub mod auto;
mod instance;
mod memory;
mod model;
mod nonlinear;
mod perturbation;
mod state;
pub mod tunable;
mod variables;

pub use instance::{CoreState, MechanismInstance, Needs};
pub use memory::TableBytes;
pub use model::{MechanismModel, NEWTON_TOLERANCE_MAX};
pub use variables::Layout;

use crate::ami::Correction;
use crate::perturbation::solver::{Config, Perturbation};
use ami::AmiCore;
use nonlinear::Nonlinear;

/// The fidelities (FMI enumeration items 1, 2, 3).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fidelity {
    Nonlinear,
    Perturbation,
    /// Adaptive Modal Integration of the perturbation model ([`ami`]).
    Ami,
}

/// The enumeration item of `fidelity = auto` (after the three fidelities).
pub const AUTO_ITEM: f64 = 4.0;

impl Fidelity {
    fn from_item(v: f64) -> Option<Fidelity> {
        match v as i64 {
            1 => Some(Fidelity::Nonlinear),
            2 => Some(Fidelity::Perturbation),
            3 => Some(Fidelity::Ami),
            _ => None,
        }
    }
    /// The FMI enumeration item (1-based).
    pub fn item(self) -> f64 {
        match self {
            Fidelity::Nonlinear => 1.0,
            Fidelity::Perturbation => 2.0,
            Fidelity::Ami => 3.0,
        }
    }
}

/// The AMI settings of a [`Key`] (parameters `modes`, `modeCorrection`,
/// `frozenModes`; ignored by the other fidelities).
#[derive(Clone, Copy, Debug, PartialEq)]
struct AmiChoice {
    modes: usize,
    correction: Correction,
    frozen: bool,
}

fn correction_item(c: Correction) -> f64 {
    match c {
        Correction::Displacement => 1.0,
        Correction::Acceleration => 2.0,
        Correction::Excitation => 3.0,
    }
}

fn correction_from_item(v: f64) -> Option<Correction> {
    match v as i64 {
        1 => Some(Correction::Displacement),
        2 => Some(Correction::Acceleration),
        3 => Some(Correction::Excitation),
        _ => None,
    }
}

/// Default of the `modes` parameter.
pub const DEFAULT_MODES: usize = 4;

/// The configuration a core was built with.
#[derive(Clone, Debug, PartialEq)]
struct Key {
    fidelity: Fidelity,
    config: Config,
    grid: f64,
    ami: AmiChoice,
}

enum Core {
    Perturbation(Box<Perturbation>),
    Nonlinear(Box<(Perturbation, Nonlinear)>),
    Ami(Box<AmiCore>),
}

impl Core {
    fn pert(&self) -> &Perturbation {
        match self {
            Core::Perturbation(p) => p,
            Core::Nonlinear(b) => &b.0,
            Core::Ami(a) => &a.pert,
        }
    }
    fn pert_mut(&mut self) -> &mut Perturbation {
        match self {
            Core::Perturbation(p) => p,
            Core::Nonlinear(b) => &mut b.0,
            Core::Ami(a) => &mut a.pert,
        }
    }
    fn into_pert(self) -> Perturbation {
        match self {
            Core::Perturbation(p) => *p,
            Core::Nonlinear(b) => b.0,
            Core::Ami(a) => a.pert,
        }
    }
    /// Time of the current state [s].
    fn time(&self) -> f64 {
        match self {
            Core::Perturbation(p) => p.state.t,
            Core::Nonlinear(b) => b.1.sim.state().t,
            Core::Ami(a) => a.pert.state.t,
        }
    }
}
