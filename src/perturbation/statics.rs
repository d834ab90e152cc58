//! The static start of every fidelity (scene `[simulation] start`,
//! [`Start`]): when the nominal motion is at rest at the start time t0 and
//! the mechanism carries gravity or constant loads, the plant starts at rest
//! in static equilibrium with the actuators at their feedforward u0(t0)
//! (joints free, held by u0(t0); prescribed joints at e0(t0); the Kp springs
//! of the plant towards e0(t0)), not in the undeformed nominal
//! configuration, so that with δu = 0 it stays put.
//!
//! - nonlinear: q_s with R(q_s, 0, 0, t0; u0(t0)) + Kp (q_s − q0(t0)) = 0,
//!   Newton from q0(t0) with the stiffness tangent K = ∂R/∂q
//!   ([`crate::engine::statics::nonlinear_static`]);
//! - perturbation: the linearisation of the same problem,
//!   K(t0) δq_s = σεm0(t0) with the variant's stiffness
//!   K = Kεε + N0 + G0 + diag(Kp) (N0 = 0 at rest; [`crate::engine::statics::linear_static`]);
//! - AMI: the Galerkin static problem (TᵀKT)(t0) z_s = Tᵀσεm0(t0) with
//!   δq̇ = T ż + Ṫ z = 0 at t0 ([`crate::ami::AmiIntegrator::initialize_static`]:
//!   the physical δq is at rest, not z, since Φ̈(t0) ≠ 0 when K depends on the
//!   nominal acceleration); the AMI's δq is then the reconstruction of z_s
//!   (with the `excitation` correction exactly K(t0)⁻¹ σεm0(t0)).
//!
//! Neutral DOFs: a DOF whose column of the stiffness vanishes
//! (max |K_·k| ≤ [`crate::engine::statics::NEUTRAL_RATIO`] · max |K|; e.g. a base yaw joint
//! about the gravity axis, with any angle an equilibrium) is held at its
//! nominal value (δq_k = 0) in every fidelity.
//!
//! At rest: |ė0_j(t0)| ≤ 1e-12 rad/s and |ë0_j(t0)| ≤ 1e-10 rad/s² for
//! every nominal joint motion; otherwise every fidelity keeps the undeformed
//! nominal start.

use crate::engine::model::Mechanism;
use crate::engine::scene::Start;

use super::linearize::NominalMotion;

/// Whether every nominal joint motion is at rest at t0 [s].
pub fn at_rest(nominal: &NominalMotion, t0: f64) -> bool {
    nominal.joints.iter().all(|j| {
        let [_, ed, edd] = j.motion.eval(t0);
        ed.abs() <= 1e-12 && edd.abs() <= 1e-10
    })
}

/// Whether the static start applies at t0: `start` is [`Start::Static`],
/// the mechanism has gravity or loads and the nominal motion is at rest.
pub fn applies(start: Start, mech: &Mechanism, nominal: &NominalMotion, t0: f64) -> bool {
    start == Start::Static && mech.has_loads() && at_rest(nominal, t0)
}
