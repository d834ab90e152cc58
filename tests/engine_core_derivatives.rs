//! Finite-difference twins of every analytic derivative of the engine:
//! element DD, Σσ D²D, vᵀD²Dv; kinematic DF and D²F; the dual-number tangent
//! (M0, C0, K) of the residual; and the split K = Kεε + G0 + N0; what the
//! planar elements say about themselves (units, bounds, joint axis,
//! configuration-dependent mass).

use std::sync::Arc;

mod engine_support;

use flexplant::engine::dynamics::{
    geometric_stiffness_hessian_form, tangent, Evaluator, Inputs, Tangent, TangentWork,
};
use flexplant::engine::element::{ad_directional_second, ElementModel, PlanarBeam, PlanarHinge};
use flexplant::engine::kinematics::KinematicsWork;
use flexplant::engine::model::{
    BeamProps, DefClass, MassModel, Mechanism, MechanismBuilder, Motion,
};
use flexplant::engine::scalar::Dual;

/// Deterministic pseudo-random numbers in [-1, 1).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

fn beam() -> PlanarBeam {
    PlanarBeam {
        l0: 0.8,
        psi_p: 0.3,
        psi_q: 0.3,
        props: BeamProps::new(1e6, 50.0, 2.0),
    }
}

fn random_config(rng: &mut Lcg) -> [f64; 6] {
    // a beam of length ~0.8 at angle 0.3 with perturbations
    let (c, s) = (0.3f64.cos(), 0.3f64.sin());
    [
        0.1 * rng.next(),
        0.1 * rng.next(),
        0.4 * rng.next(),
        0.8 * c + 0.1 * rng.next(),
        0.8 * s + 0.1 * rng.next(),
        0.4 * rng.next(),
    ]
}

fn rel_err(a: &[f64], b: &[f64]) -> f64 {
    let scale = a.iter().chain(b).fold(1e-300f64, |m, v| m.max(v.abs()));
    a.iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
        / scale
}

fn check_element<E: ElementModel>(el: &E, rng: &mut Lcg) {
    let h = 1e-6;
    for _ in 0..20 {
        let x = random_config(rng);
        let v: Vec<f64> = (0..6).map(|_| rng.next()).collect();
        let sigma: Vec<f64> = (0..3).map(|_| rng.next() * 10.0).collect();
        // DD against central differences of D
        let mut dd = [0.0; 18];
        el.jacobian(&x, &mut dd);
        let mut fd = [0.0; 18];
        for k in 0..6 {
            let (mut xp, mut xm) = (x, x);
            xp[k] += h;
            xm[k] -= h;
            let (mut ep, mut em) = ([0.0; 3], [0.0; 3]);
            el.deformations(&xp, &mut ep);
            el.deformations(&xm, &mut em);
            for i in 0..3 {
                fd[i * 6 + k] = (ep[i] - em[i]) / (2.0 * h);
            }
        }
        assert!(rel_err(&dd, &fd) < 1e-7, "DD {dd:?} vs FD {fd:?}");
        // Σσ D²D against central differences of σᵀ DD
        let mut hc = [0.0; 36];
        el.hessian_contract(&x, &sigma, &mut hc);
        let mut fdh = [0.0; 36];
        for k in 0..6 {
            let (mut xp, mut xm) = (x, x);
            xp[k] += h;
            xm[k] -= h;
            let (mut dp, mut dm) = ([0.0; 18], [0.0; 18]);
            el.jacobian(&xp, &mut dp);
            el.jacobian(&xm, &mut dm);
            for a in 0..6 {
                let s: f64 = (0..3)
                    .map(|i| sigma[i] * (dp[i * 6 + a] - dm[i * 6 + a]))
                    .sum();
                fdh[a * 6 + k] = s / (2.0 * h);
            }
        }
        assert!(rel_err(&hc, &fdh) < 1e-6, "hess {hc:?} vs FD {fdh:?}");
        // vᵀD²Dᵢv against central differences of DD·v along v
        let mut ds = [0.0; 3];
        el.directional_second(&x, &v, &mut ds);
        let (mut xp, mut xm) = (x, x);
        for k in 0..6 {
            xp[k] += h * v[k];
            xm[k] -= h * v[k];
        }
        let (mut dp, mut dm) = ([0.0; 18], [0.0; 18]);
        el.jacobian(&xp, &mut dp);
        el.jacobian(&xm, &mut dm);
        let fdd: Vec<f64> = (0..3)
            .map(|i| {
                (0..6)
                    .map(|k| (dp[i * 6 + k] - dm[i * 6 + k]) * v[k])
                    .sum::<f64>()
                    / (2.0 * h)
            })
            .collect();
        if ds.iter().chain(&fdd).any(|v| v.abs() > 1e-9) {
            assert!(rel_err(&ds, &fdd) < 1e-6, "vHv {ds:?} vs FD {fdd:?}");
        }
        // the dual-number evaluation of D reproduces DD exactly
        for k in 0..6 {
            let xd: Vec<Dual> = (0..6)
                .map(|j| Dual::new(x[j], if j == k { 1.0 } else { 0.0 }))
                .collect();
            let mut e = [Dual::default(); 3];
            el.deformations(&xd, &mut e);
            for i in 0..3 {
                assert!((e[i].du - dd[i * 6 + k]).abs() < 1e-12 * (1.0 + dd[i * 6 + k].abs()));
            }
        }
    }
}

#[test]
fn beam_derivatives_match_central_differences() {
    check_element(&beam(), &mut Lcg(7));
}

/// The beam's closed-form convective term vᵀ∂²εᵢ/∂x²v equals the
/// second-order jet evaluation of its deformations (an independent
/// derivation: automatic differentiation of ε) to round-off, also far from
/// the undeformed state and for a dual-number argument.
#[test]
fn beam_convective_term_in_closed_form_equals_the_jet_evaluation() {
    let mut rng = Lcg(19);
    let skew = PlanarBeam {
        l0: 0.7,
        psi_p: 0.4,
        psi_q: -1.1,
        props: BeamProps::new(1.0, 1.0, 1.0),
    };
    for el in [beam(), skew] {
        for _ in 0..50 {
            let mut x = random_config(&mut rng);
            x[2] += 3.0 * rng.next();
            let v: Vec<f64> = (0..6).map(|_| 10.0 * rng.next()).collect();
            let (mut a, mut b) = ([0.0; 3], [0.0; 3]);
            el.directional_second(&x, &v, &mut a);
            ad_directional_second(&el, &x, &v, &mut b);
            let scale = 1.0 + b.iter().fold(0.0f64, |m, y| m.max(y.abs()));
            for i in 0..3 {
                assert!((a[i] - b[i]).abs() < 1e-13 * scale, "{a:?} vs {b:?}");
            }
            // Dual arguments (the linearisation's ∂h/∂x) along a seed
            let k = (rng.next().abs() * 6.0) as usize % 6;
            let xd: Vec<Dual> = (0..6).map(|j| Dual::new(x[j], f64::from(j == k))).collect();
            let vd: Vec<Dual> = v.iter().map(|&y| Dual::new(y, 0.0)).collect();
            let (mut ad, mut bd) = ([Dual::default(); 3], [Dual::default(); 3]);
            el.directional_second(&xd, &vd, &mut ad);
            ad_directional_second(&el, &xd, &vd, &mut bd);
            let dscale = 1.0 + bd.iter().fold(0.0f64, |m, y| m.max(y.du.abs()));
            for i in 0..3 {
                assert!((ad[i].re - bd[i].re).abs() < 1e-13 * scale);
                assert!(
                    (ad[i].du - bd[i].du).abs() < 1e-12 * dscale,
                    "{ad:?} vs {bd:?}"
                );
            }
        }
    }
}

#[test]
fn hinge_derivatives_match_central_differences() {
    let h = PlanarHinge {
        dphi0: 0.2,
        spring: 0.0,
        damping: 0.0,
    };
    check_element(&h, &mut Lcg(11));
}

#[test]
fn planar_elements_state_units_bounds_joint_axis_and_configuration_mass() {
    let b = beam();
    assert!((0..3).all(|i| b.deformation_unit(i) == "m"));
    assert_eq!(b.stress_unit(0), "N");
    assert_eq!(b.validity_bound(1), 0.4);
    assert_eq!(b.joint_rotation(), None);
    assert!(b.has_configuration_mass(MassModel::Cubic));
    assert!(!b.has_configuration_mass(MassModel::Consistent));
    // gravity on the constant masses only: none for the cubic mass
    let mut f = [1.0; 6];
    b.gravity_load(MassModel::Cubic, [0.0, -9.81, 0.0], &mut f);
    assert_eq!(f, [0.0; 6]);
    b.gravity_load(MassModel::Lumped, [0.0, -9.81, 0.0], &mut f);
    assert_eq!(f[1], -0.8 * 2.0 * 9.81 / 2.0);
    let h = PlanarHinge {
        dphi0: 0.0,
        spring: 1.0,
        damping: 0.0,
    };
    assert_eq!(h.deformation_unit(0), "rad");
    assert_eq!(h.stress_unit(0), "N.m");
    assert_eq!(h.deformation_unit(2), "m");
    assert_eq!(h.joint_rotation(), Some((0, [0.0, 0.0, 1.0])));
    assert!(!h.has_configuration_mass(MassModel::Cubic));
}

#[test]
fn beam_deformations_vanish_initially_and_measure_pure_bending() {
    let b = beam();
    let (c, s) = (0.3f64.cos(), 0.3f64.sin());
    let x0 = [0.0, 0.0, 0.0, 0.8 * c, 0.8 * s, 0.0];
    let mut e = [1.0; 3];
    b.deformations(&x0, &mut e);
    assert!(e.iter().all(|v| v.abs() < 1e-15), "{e:?}");
    // circular arc of angle θ through both nodes: nodal rotations ±θ/2 with
    // respect to the chord → ε2 = ε3 = l0 sin(θ/2) (first order l0 θ/2)
    let th = 1e-3;
    let x = [0.0, 0.0, -th / 2.0, 0.8 * c, 0.8 * s, th / 2.0];
    b.deformations(&x, &mut e);
    assert!((e[1] - 0.8 * (th / 2.0).sin()).abs() < 1e-15);
    assert!((e[2] - e[1]).abs() < 1e-15);
}

struct Wave;
impl Motion for Wave {
    fn eval(&self, t: f64) -> [f64; 3] {
        [
            0.3 * (2.0 * t).sin(),
            0.6 * (2.0 * t).cos(),
            -1.2 * (2.0 * t).sin(),
        ]
    }
}

/// Base → hinge (joint with actuator 0, or prescribed) → 3 flexible beams →
/// hinge (joint) → 1 flexible beam, with gravity and a tip load.
fn chain(prescribed: bool) -> Mechanism {
    chain_with(prescribed, MassModel::Consistent)
}

fn chain_with(prescribed: bool, mass: MassModel) -> Mechanism {
    let mut b = MechanismBuilder::new();
    let base = b.node("base", 0.0, 0.0, 0.0);
    b.fix(base, true, true, true);
    let n0 = b.node("n0", 0.0, 0.0, 0.0);
    let class = if prescribed {
        DefClass::Prescribed(Arc::new(Wave))
    } else {
        DefClass::Joint { actuator: Some(0) }
    };
    b.hinge("shoulder", base, n0, class);
    let mut props = BeamProps::new(2e4, 30.0, 1.5);
    props.rho_i = 1e-3;
    props.damping = 1e-3;
    let mut prev = n0;
    for k in 1..=3 {
        let n = b.node(&format!("n{k}"), 0.3 * k as f64, 0.0, 0.0);
        b.beam(
            &format!("b{k}"),
            prev,
            n,
            props,
            [DefClass::Flexible, DefClass::Flexible, DefClass::Flexible],
        );
        prev = n;
    }
    let e0 = b.node("elbow", 0.9, 0.0, 0.0);
    let el = b.hinge(
        "elbow",
        prev,
        e0,
        DefClass::Joint {
            actuator: if prescribed { Some(0) } else { Some(1) },
        },
    );
    b.hinge_spring(el, 3.0, 0.1);
    let tip = b.node("tip", 0.9, 0.4, 0.0);
    b.beam(
        "b4",
        e0,
        tip,
        props,
        [DefClass::Rigid, DefClass::Flexible, DefClass::Flexible],
    );
    b.point_mass(tip, 0.5, 0.01);
    b.gravity([0.0, -9.81]);
    b.load(tip, 1.0, -2.0, 0.3);
    b.output("tip", tip);
    b.mass_model(mass);
    b.build().expect("valid chain")
}

fn random_point(mech: &Mechanism, rng: &mut Lcg) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let n = mech.n_dofs();
    let amp = |k: usize| match mech.dofs()[k].kind {
        flexplant::engine::model::DofKind::Joint { .. } => 0.8,
        flexplant::engine::model::DofKind::Flexible => 0.02,
    };
    let q = (0..n).map(|k| amp(k) * rng.next()).collect();
    let qd = (0..n).map(|k| 5.0 * amp(k) * rng.next()).collect();
    let qdd = (0..n).map(|k| 20.0 * amp(k) * rng.next()).collect();
    (q, qd, qdd)
}

fn positions(mech: &Mechanism, kin: &mut KinematicsWork<f64>, q: &[f64], t: f64) -> Vec<f64> {
    let mut ev = Evaluator::<f64>::new(mech);
    ev.kin.x.copy_from_slice(&kin.x);
    let z = vec![0.0; q.len()];
    ev.kinematics(mech, q, &z, &z, t).expect("kinematics");
    ev.kin.x.clone()
}

#[test]
fn transfer_functions_df_and_d2f_match_differences_of_newton_kinematics() {
    for prescribed in [false, true] {
        let mech = chain(prescribed);
        let mut rng = Lcg(3);
        let (q, qd, _) = random_point(&mech, &mut rng);
        let n = mech.n_dofs();
        let t = 0.4;
        let mut ev = Evaluator::<f64>::new(&mech);
        let z = vec![0.0; n];
        ev.kinematics(&mech, &q, &qd, &z, t).unwrap();
        let nc = mech.n_coords();
        let ncol = n + mech.n_prescribed();
        let mut df = vec![0.0; nc * ncol];
        ev.kin.transfer(&mech, &mut df);
        let h = 1e-6;
        let mut kin = ev.kin.clone();
        let mut fd = vec![0.0; nc * ncol];
        for k in 0..n {
            let (mut qp, mut qm) = (q.clone(), q.clone());
            qp[k] += h;
            qm[k] -= h;
            let xp = positions(&mech, &mut kin, &qp, t);
            let xm = positions(&mech, &mut kin, &qm, t);
            for c in 0..nc {
                fd[c * ncol + k] = (xp[c] - xm[c]) / (2.0 * h);
            }
        }
        if prescribed {
            // the prescribed column: difference in time scaled by ė_p
            let ep = Wave.eval(t);
            let xp = positions(&mech, &mut kin, &q, t + h / ep[1]);
            let xm = positions(&mech, &mut kin, &q, t - h / ep[1]);
            for c in 0..nc {
                fd[c * ncol + n] = (xp[c] - xm[c]) / (2.0 * h);
            }
        }
        assert!(rel_err(&df, &fd) < 1e-6, "DF err {}", rel_err(&df, &fd));
        // D²F(ė,ė) = ẍ at q̈ = 0, ë_p = 0 against d/ds [DF(q + s q̇) q̇]
        // (no prescribed motion here: use the joint chain)
        if !prescribed {
            let xdd = ev.kin.xdd.clone();
            let dfv = |qq: &[f64]| -> Vec<f64> {
                let mut e2 = Evaluator::<f64>::new(&mech);
                e2.kinematics(&mech, qq, &qd, &z, t).unwrap();
                e2.kin.xd.clone()
            };
            let (mut qp, mut qm) = (q.clone(), q.clone());
            for k in 0..n {
                qp[k] += h * qd[k];
                qm[k] -= h * qd[k];
            }
            let (vp, vm) = (dfv(&qp), dfv(&qm));
            let fd2: Vec<f64> = (0..nc).map(|c| (vp[c] - vm[c]) / (2.0 * h)).collect();
            assert!(
                rel_err(&xdd, &fd2) < 1e-6,
                "D2F err {}",
                rel_err(&xdd, &fd2)
            );
        }
    }
}

fn residual_at(mech: &Mechanism, q: &[f64], qd: &[f64], qdd: &[f64], inp: Inputs<'_>) -> Vec<f64> {
    let mut ev = Evaluator::<f64>::new(mech);
    let mut r = vec![0.0; q.len()];
    ev.residual(mech, q, qd, qdd, inp, &mut r).unwrap();
    r
}

#[test]
fn dual_number_tangent_matches_central_differences_of_the_residual() {
    for (prescribed, mass) in [
        (false, MassModel::Consistent),
        (true, MassModel::Consistent),
        (false, MassModel::Cubic),
        (true, MassModel::Cubic),
    ] {
        let mech = chain_with(prescribed, mass);
        let mut rng = Lcg(5);
        let (q, qd, qdd) = random_point(&mech, &mut rng);
        let n = q.len();
        let u = vec![0.7; mech.n_actuators()];
        let inp = Inputs {
            t: 0.3,
            u: &u,
            load_scale: 1.0,
        };
        let mut ev = Evaluator::<f64>::new(&mech);
        let mut r = vec![0.0; n];
        ev.residual(&mech, &q, &qd, &qdd, inp, &mut r).unwrap();
        let mut tw = TangentWork::new(&mech);
        let mut tan = Tangent::new(n);
        tangent(&mech, &ev, &mut tw, &q, &qd, &qdd, inp, &mut tan).unwrap();
        let h = 1e-6;
        for (which, mat) in [(0, &tan.k), (1, &tan.c), (2, &tan.m)] {
            let mut fd = vec![0.0; n * n];
            for j in 0..n {
                let mut v = [q.clone(), qd.clone(), qdd.clone()];
                let mut w = v.clone();
                v[which][j] += h;
                w[which][j] -= h;
                let rp = residual_at(&mech, &v[0], &v[1], &v[2], inp);
                let rm = residual_at(&mech, &w[0], &w[1], &w[2], inp);
                for i in 0..n {
                    fd[i * n + j] = (rp[i] - rm[i]) / (2.0 * h);
                }
            }
            let e = rel_err(mat, &fd);
            assert!(e < 1e-6, "part {which}: relative error {e}");
        }
        // M0 is symmetric positive definite (DF_qᵀ M DF_q)
        for i in 0..n {
            assert!(tan.m[i * n + i] > 0.0);
            for j in 0..n {
                assert!((tan.m[i * n + j] - tan.m[j * n + i]).abs() < 1e-12 * tan.m[i * n + i]);
            }
        }
    }
}

#[test]
fn stiffness_split_sums_to_the_tangent_with_the_cubic_mass_and_gravity() {
    // the cubic centre line's configuration-dependent inertia forces belong
    // to N0 and its gravity load stiffness to G0 (when the split dropped
    // both, the perturbation spin-up with the cubic mass was 42 % off)
    let mech = chain_with(false, MassModel::Cubic);
    let mut rng = Lcg(11);
    let (q, qd, qdd) = random_point(&mech, &mut rng);
    let n = q.len();
    let u = vec![0.0; mech.n_actuators()];
    let (_, tan, split) = engine_support::tangent_and_split(&mech, &q, &qd, &qdd, &u);
    let sum: Vec<f64> = (0..n * n)
        .map(|i| split.elastic[i] + split.geometric[i] + split.dynamic[i])
        .collect();
    let dn: Vec<f64> = (0..n * n).map(|i| sum[i] - tan.k[i]).collect();
    let max = |v: &[f64]| v.iter().fold(0.0f64, |a, b| a.max(b.abs()));
    let e = max(&dn) / max(&split.dynamic);
    println!("cubic: |Kεε + G0 + N0 − K| / |N0| = {e:.2e}");
    assert!(max(&split.dynamic) > 1.0);
    assert!(e < 1e-12, "{e:e}");
}

#[test]
fn stiffness_splits_into_elastic_geometric_and_dynamic_parts() {
    let mech = chain(false);
    let mut rng = Lcg(9);
    let (q, qd, qdd) = random_point(&mech, &mut rng);
    let n = q.len();
    let u = vec![0.0; mech.n_actuators()];
    let (ev, tan, split) = engine_support::tangent_and_split(&mech, &q, &qd, &qdd, &u);
    let sum: Vec<f64> = (0..n * n)
        .map(|i| split.elastic[i] + split.geometric[i] + split.dynamic[i])
        .collect();
    assert!(rel_err(&tan.k, &sum) < 1e-10, "{}", rel_err(&tan.k, &sum));
    // G0 in its first form DF_qᵀ [Σ σ0ᵢ D²Dᵢ] DF_q
    let g_h = geometric_stiffness_hessian_form(&mech, &ev);
    let e = rel_err(&split.geometric, &g_h);
    assert!(e < 1e-9, "G0 forms differ: {e}");
    // G0 is not trivially zero here, and it is symmetric
    assert!(split.geometric.iter().any(|v| v.abs() > 1e-3));
    for i in 0..n {
        for j in 0..n {
            let (a, b) = (split.geometric[i * n + j], split.geometric[j * n + i]);
            assert!((a - b).abs() <= 1e-9 * (1.0 + a.abs()), "G0 not symmetric");
        }
    }
}

/// The position solve keeps the LU of DD_f when it starts where it ended
/// (DD_f is a function of x alone) and factors again when x was moved: the
/// rates of both equal those of a fresh solve, bit for bit.
#[test]
fn kinematics_reuse_the_factors_only_at_the_same_configuration() {
    let mech = chain(false);
    let mut rng = Lcg(11);
    let (q1, qd, _) = random_point(&mech, &mut rng);
    let (q2, _, _) = random_point(&mech, &mut rng);
    let z = vec![0.0; mech.n_dofs()];
    let t = 0.2;
    let fresh = |q: &[f64]| {
        let mut e = Evaluator::<f64>::new(&mech);
        e.kinematics(&mech, q, &qd, &z, t).unwrap();
        e
    };
    let (f1, f2) = (fresh(&q1), fresh(&q2));
    let mut ev = Evaluator::<f64>::new(&mech);
    ev.kinematics(&mech, &q1, &z, &z, t).unwrap();
    // the same configuration again: the factors of the last solve serve
    ev.kinematics(&mech, &q1, &qd, &z, t).unwrap();
    assert_eq!(ev.kin.x, f1.kin.x);
    assert_eq!(ev.kin.xd, f1.kin.xd);
    assert_eq!(ev.kin.xdd, f1.kin.xdd);
    // x moved by hand to the (converged) configuration of q2: a stale LU
    // would give the rates of q1's Jacobian
    ev.kin.x.copy_from_slice(&f2.kin.x);
    ev.kinematics(&mech, &q2, &qd, &z, t).unwrap();
    assert_eq!(ev.kin.iterations, 0, "starts converged");
    assert_eq!(ev.kin.xd, f2.kin.xd);
    assert_eq!(ev.kin.xdd, f2.kin.xdd);
    let moved = f1
        .kin
        .xd
        .iter()
        .zip(&f2.kin.xd)
        .any(|(a, b)| (a - b).abs() > 1e-3);
    assert!(moved, "the two configurations have different rates");
}
