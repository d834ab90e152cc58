//! Shared helpers of the engine tests.

use flexplant::engine::dynamics::{
    stiffness_split, tangent, Evaluator, Inputs, StiffnessSplit, Tangent, TangentWork,
};
use flexplant::engine::model::Mechanism;

/// The evaluator converged at (q, q̇, q̈) at t = 0 with actuator inputs `u`
/// and load scale 1, the tangent (M0, C0, K = ∂R/∂q) there and the
/// stiffness split K = Kεε + G0 + N0 of the same point.
pub fn tangent_and_split(
    mech: &Mechanism,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
    u: &[f64],
) -> (Evaluator<f64>, Tangent, StiffnessSplit) {
    let n = q.len();
    let inp = Inputs {
        t: 0.0,
        u,
        load_scale: 1.0,
    };
    let mut ev = Evaluator::<f64>::new(mech);
    let mut r = vec![0.0; n];
    ev.residual(mech, q, qd, qdd, inp, &mut r).unwrap();
    let mut tw = TangentWork::new(mech);
    let mut tan = Tangent::new(n);
    tangent(mech, &ev, &mut tw, q, qd, qdd, inp, &mut tan).unwrap();
    let split = stiffness_split(mech, &ev, &mut tw, q, qd, qdd, 0.0).unwrap();
    (ev, tan, split)
}
