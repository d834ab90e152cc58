//! The perturbation linearisation of a genuinely 3-D scene (issue 9, "What
//! must be shown"): M0, C0 + D0, K0 = Kee + G0 + N0 and the reactions'
//! derivatives against central differences of the engine's nonlinear
//! residual along the nominal motion, as for the planar arm
//! (tests/perturbation_linearisation.rs, same helpers), and the Euler
//! normalisation multipliers σ_n as a necessary part of G0 (spatial.md
//! §1.2: σ_n I4 on the λ block of every Euler node).

mod linearisation_support;

use std::path::Path;

use flexplant::engine::dynamics::geometric_stiffness_hessian_form;
use flexplant::engine::element::ElementKind;
use flexplant::engine::scene::{load, MechanismScene, Overrides};
use flexplant::scene::Scene;
use linearisation_support::{
    assert_linearisation_matches_finite_differences, at_times, finite_differences, max_abs,
};

/// Yaw about z + pitch about y, a 2-element link with torsion and both
/// bendings flexible, gravity −z, a tip mass with an inertia tensor.
fn yaw_pitch() -> MechanismScene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/yaw_pitch_spatial.toml");
    load(&Scene::load(&path).unwrap(), &Overrides::default()).unwrap()
}

/// Times [s] on the move (accelerating, cruising, braking) and after it.
const TIMES: [f64; 4] = [0.2, 0.5, 0.85, 1.2];

#[test]
fn spatial_linearisation_matches_finite_differences_of_the_nonlinear_residual() {
    let s = yaw_pitch();
    // 2 joints + 2 × (torsion + 4 bendings)
    assert_eq!(s.mechanism.n_dofs(), 12);
    at_times(&s, &TIMES, 0.01, |lin, p| {
        // the tip leaves the yaw plane and the link twists and bends in
        // both planes: every DOF is excited
        let (q, _, _) = lin.nominal_state();
        println!("t = {}: q0 = {q:.3?}", p.t);
        assert_linearisation_matches_finite_differences(lin, p);
    });
}

#[test]
fn spatial_linearisation_without_euler_normalisation_multipliers_in_g0_fails_the_fd_check() {
    // The FD check of G0: G0 = K_fd − Kεε − N0, the part of the central-
    // difference stiffness of the residual that is neither elastic nor
    // dynamic (the first test: relative 1e-6 of max |G0| or better). G0
    // recomputed from the same nominal state with the normalisation
    // pseudo-elements' σ_n set to 0 must miss it by far more, at every time
    // on the move (σ_n comes from the rotary inertia of the turning Euler
    // nodes: 0 at rest)
    let s = yaw_pitch();
    at_times(&s, &TIMES, 0.01, |lin, p| {
        let mech = lin.mech.clone();
        let [k_fd, ..] = finite_differences(lin, p);
        let mut ev = lin.evaluator().clone();
        let full = geometric_stiffness_hessian_form(&mech, &ev);
        let mut sigma_n = Vec::new();
        for el in mech.elements() {
            if let ElementKind::EulerNorm(_) = el.kind {
                sigma_n.push(ev.lambda[el.def_start]);
                ev.lambda[el.def_start] = 0.0;
            }
        }
        assert_eq!(sigma_n.len(), 4, "one normalisation per free Euler node");
        let ablated = geometric_stiffness_hessian_form(&mech, &ev);
        let g_fd: Vec<f64> = (0..k_fd.len())
            .map(|i| k_fd[i] - p.kee[i] - p.n0[i])
            .collect();
        let err = |g: &[f64]| {
            g.iter()
                .zip(&g_fd)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
                / max_abs(&g_fd)
        };
        let (e_full, e_ablated) = (err(&full), err(&ablated));
        println!(
            "t = {}: σ_n = {sigma_n:.3?}; G0 vs K_fd − Kεε − N0: with σ_n {e_full:.2e}, without {e_ablated:.2e}",
            p.t
        );
        assert!(e_full <= 1e-6, "full G0: {e_full:e}");
        if p.t < 1.0 {
            assert!(
                e_ablated > 1e-4,
                "G0 without σ_n passes the FD check: {e_ablated:e}"
            );
        }
    });
}
