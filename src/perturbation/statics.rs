//! The static start of every fidelity (scene `[simulation] start`,
//! [`Start`]): when the nominal motion is at rest at the start time t0 and
//! the mechanism carries gravity or constant loads, the plant starts at rest
//! in static equilibrium, not in the undeformed nominal configuration.
//!
//! Two variants (prescribed joints are at e0(t0) in both):
//! - [`Start::Static`] (default): every actuated joint held at its nominal
//!   angle e0(t0) (δe = 0; the [`held_joints`] mask); the flexible DOFs in
//!   equilibrium. The joints then carry the static holding torques τ_s (the
//!   reactions of the held joint rows), which differ from u0(t0) by the
//!   shift of the deflected masses, so that under u0(t0) + δu the joints
//!   start with the acceleration of the unbalance u0(t0) − τ_s;
//! - [`Start::StaticFree`]: the actuated joints free, driven by u0(t0) and
//!   the plant's Kp springs towards e0(t0), so that with δu = 0 the plant
//!   stays put.
//!
//! Per fidelity, with H the held DOFs (held joints and neutral DOFs):
//! - nonlinear: q_s with R_k(q_s, 0, 0, t0; u0(t0)) + Kp_k (q_s − q0(t0))_k
//!   = 0 for k ∉ H and q_s,k = q0,k(t0) for k ∈ H, Newton from q0(t0) with
//!   the stiffness tangent K = ∂R/∂q
//!   ([`crate::engine::statics::nonlinear_static`]);
//! - perturbation: the linearisation of the same problem,
//!   K(t0) δq_s = σεm0(t0) on the rows k ∉ H, δq_s,k = 0 on H, with the
//!   variant's stiffness K = Kεε + N0 + G0 + diag(Kp) (N0 = 0 at rest;
//!   [`crate::engine::statics::linear_static`]);
//! - AMI: the Galerkin static problem (TᵀKT)(t0) z_s = Tᵀσεm0(t0) with the
//!   reconstructed δq_k = 0 for every held joint DOF k: (T z_s)_k = 0, or
//!   with the `excitation` correction and modal joints (Kp inside the
//!   plant) the row k of its output, (T z_s + C̃ (σεm0 − K0,SP (T z_s)_P))_k
//!   = 0 (solved in the constraints' null space; for a physical joint DOF
//!   simply z_k = 0, so with every mode the start is the perturbation's;
//!   the retained modes then start off their own equilibrium, as the
//!   perturbation's joints start off theirs under u0(t0) − τ_s), and
//!   δq̇ = T ż + Ṫ z = 0 at t0 ([`crate::ami::AmiIntegrator::initialize_static`]:
//!   the physical δq is at rest, not z, since Φ̈(t0) ≠ 0 when K depends on the
//!   nominal acceleration); the AMI's δq is then the reconstruction of z_s
//!   (with the `excitation` correction and no held joint exactly
//!   K(t0)⁻¹ σεm0(t0)).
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

use super::linearize::{JointRole, NominalMotion};

/// Whether every nominal joint motion is at rest at t0 [s].
pub fn at_rest(nominal: &NominalMotion, t0: f64) -> bool {
    nominal.joints.iter().all(|j| {
        let [_, ed, edd] = j.motion.eval(t0);
        ed.abs() <= 1e-12 && edd.abs() <= 1e-10
    })
}

/// Whether the static start applies at t0: `start` is [`Start::Static`]
/// or [`Start::StaticFree`], the mechanism has gravity or loads and the
/// nominal motion is at rest.
pub fn applies(start: Start, mech: &Mechanism, nominal: &NominalMotion, t0: f64) -> bool {
    start != Start::Undeformed && mech.has_loads() && at_rest(nominal, t0)
}

/// The DOFs (of n) held at their nominal values by the static start
/// `start`: the actuated joint DOFs for [`Start::Static`], none otherwise.
pub fn held_joints(start: Start, nominal: &NominalMotion, n: usize) -> Vec<bool> {
    let mut held = vec![false; n];
    if start == Start::Static {
        for j in &nominal.joints {
            if let JointRole::Actuated { dof, .. } = j.role {
                held[dof] = true;
            }
        }
    }
    held
}
