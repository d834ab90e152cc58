//! Shared helpers of the linearisation tests: walking a [`Linearizer`] along
//! the nominal trajectory and central differences of the engine's nonlinear
//! residual R(q, q̇, q̈) (and of the prescribed reactions) to compare the
//! tabulated M0, C0 + D0, K0 + G0 + N0 and ∂τ/∂(q, q̇, q̈) against.
#![allow(dead_code)]

use flexplant::engine::dynamics::{Evaluator, Inputs};
use flexplant::engine::scene::MechanismScene;
use flexplant::perturbation::{LinearPoint, Linearizer};

pub fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |a, b| a.max(b.abs()))
}

/// Walk the linearizer along the trajectory (small steps keep the
/// kinematics on its branch) and call `check` at each of `times` while the
/// linearizer's evaluator holds that point.
pub fn at_times(
    scene: &MechanismScene,
    times: &[f64],
    dt: f64,
    mut check: impl FnMut(&Linearizer, &LinearPoint),
) {
    let mut lin = Linearizer::new(scene).unwrap();
    let mut t = 0.0;
    for &target in times {
        while t + dt < target {
            t += dt;
            lin.at(t).unwrap();
        }
        t = target;
        let p = lin.at(t).unwrap().clone();
        check(&lin, &p);
    }
}

/// Central differences of R (and of the prescribed reactions) in q, q̇, q̈ at
/// the nominal point of `lin`: (K, C, M, Rk, Rc, Rm).
pub fn finite_differences(lin: &Linearizer, p: &LinearPoint) -> [Vec<f64>; 6] {
    let mech = lin.mech.clone();
    let n = mech.n_dofs();
    let np = mech.n_prescribed();
    let (q0, qd0, qdd0) = lin.nominal_state();
    let mut ev: Evaluator<f64> = lin.evaluator().clone();
    let mut out: [Vec<f64>; 6] =
        std::array::from_fn(|k| vec![0.0; if k < 3 { n * n } else { np * n }]);
    let inp = Inputs {
        t: p.t,
        u: &p.u0,
        load_scale: 1.0,
    };
    let mut r = vec![0.0; n];
    let mut react = vec![0.0; np];
    for which in 0..3 {
        // q: small against element lengths; q̇, q̈: R is polynomial in them
        let h = [1e-5, 1e-3, 1e-3][which];
        for j in 0..n {
            let mut col = vec![0.0; n];
            let mut rcol = vec![0.0; np];
            for sgn in [1.0, -1.0] {
                let (mut q, mut qd, mut qdd) = (q0.to_vec(), qd0.to_vec(), qdd0.to_vec());
                [&mut q, &mut qd, &mut qdd][which][j] += sgn * h;
                ev.residual(&mech, &q, &qd, &qdd, inp, &mut r).unwrap();
                ev.prescribed_reactions(&mech, &mut react);
                for i in 0..n {
                    col[i] += sgn * r[i] / (2.0 * h);
                }
                for i in 0..np {
                    rcol[i] += sgn * react[i] / (2.0 * h);
                }
            }
            for i in 0..n {
                out[which][i * n + j] = col[i];
            }
            for i in 0..np {
                out[3 + which][i * n + j] = rcol[i];
            }
        }
    }
    out
}

pub fn assert_close(name: &str, t: f64, a: &[f64], b: &[f64], rel: f64) {
    let scale = max_abs(b).max(1e-300);
    let err = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    println!(
        "t = {t:5.2} {name}: max |Δ| / max |·| = {:.2e}",
        err / scale
    );
    assert!(
        err <= rel * scale,
        "{name} at t = {t}: error {err:e} vs scale {scale:e}"
    );
}

/// M0, C0 + D0, the total stiffness K and its split Kee + G0 + N0, and the
/// prescribed reactions' derivatives of the point `p` held by `lin` against
/// [`finite_differences`] (relative 1e-6 of each matrix's largest entry).
pub fn assert_linearisation_matches_finite_differences(lin: &Linearizer, p: &LinearPoint) {
    let [k, c, m, rk, rc, rm] = finite_differences(lin, p);
    let cd: Vec<f64> = p.c.iter().zip(&p.d).map(|(a, b)| a + b).collect();
    assert_close("M0", p.t, &p.m, &m, 1e-6);
    assert_close("C0 + D0", p.t, &cd, &c, 1e-6);
    assert_close("K", p.t, &p.k_total, &k, 1e-6);
    let split: Vec<f64> = (0..p.kee.len())
        .map(|i| p.kee[i] + p.g[i] + p.n0[i])
        .collect();
    assert_close("Kee + G0 + N0", p.t, &split, &k, 1e-6);
    if !rk.is_empty() {
        // at steady rotation ∂τ/∂q vanishes (≈ 4e-7 N): compare
        // against the reaction's own scale, |∂τ/∂q̈| ~ 10² kg m
        let floor = max_abs(&rm);
        let err =
            p.rk.iter()
                .zip(&rk)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
        assert!(
            err <= 1e-6 * max_abs(&rk).max(floor),
            "dtau/dq at t = {}: {err:e}",
            p.t
        );
        assert_close("dtau/dqd", p.t, &p.rc, &rc, 1e-6);
        assert_close("dtau/dqdd", p.t, &p.rm, &rm, 1e-6);
    }
}
