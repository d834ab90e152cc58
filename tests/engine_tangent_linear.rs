//! The tangent-linear stage (`Directional`: f64 LU of the point, element-local
//! duals) against its independent twin, the whole residual run in dual
//! numbers (dual kinematics, dual LU), along random directions of (q, q̇, q̈)
//! on a flexible chain with a hinge spring, a point mass, gravity and a load.

// Rows of several arrays are compared by the same index.
#![allow(clippy::needless_range_loop)]

use flexplant::engine::dynamics::{Directional, Evaluator, Inputs};
use flexplant::engine::model::{BeamProps, DefClass, MassModel, Mechanism, MechanismBuilder};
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

fn chain(mass: MassModel) -> Mechanism {
    let mut b = MechanismBuilder::new();
    let base = b.node("base", 0.0, 0.0, 0.0);
    b.fix(base, true, true, true);
    let n0 = b.node("n0", 0.0, 0.0, 0.0);
    b.hinge("shoulder", base, n0, DefClass::Joint { actuator: Some(0) });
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
    let el = b.hinge("elbow", prev, e0, DefClass::Joint { actuator: Some(1) });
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
    b.mass_model(mass);
    b.build().expect("valid chain")
}

fn check(mass: MassModel) {
    let mech = chain(mass);
    let n = mech.n_dofs();
    let mut rng = Lcg(7);
    let u = [0.4, -0.2];
    let mut ev = Evaluator::<f64>::new(&mech);
    let mut dual = Evaluator::<Dual>::new(&mech);
    let mut dir = Directional::new(&mech);
    let mut r = vec![0.0; n];
    let mut rd = vec![Dual::default(); n];
    for trial in 0..6 {
        let v = |rng: &mut Lcg, s: f64| (0..n).map(|_| s * rng.next()).collect::<Vec<_>>();
        let (q, qd, qdd) = (v(&mut rng, 0.05), v(&mut rng, 0.5), v(&mut rng, 2.0));
        let (dq, dqd, dqdd) = (v(&mut rng, 1.0), v(&mut rng, 1.0), v(&mut rng, 1.0));
        let load_scale = if trial % 2 == 0 { 1.0 } else { 0.6 };
        let inp = Inputs {
            t: 0.0,
            u: &u,
            load_scale,
        };
        ev.residual(&mech, &q, &qd, &qdd, inp, &mut r).unwrap();
        dir.eval(&mech, &ev, &dq, &dqd, &dqdd, load_scale, trial % 3 == 0);
        let d = |a: &[f64], b: &[f64]| -> Vec<Dual> {
            a.iter().zip(b).map(|(&x, &y)| Dual::new(x, y)).collect()
        };
        for (x, &v) in dual.kin.x.iter_mut().zip(&ev.kin.x) {
            *x = Dual::constant(v);
        }
        dual.residual(
            &mech,
            &d(&q, &dq),
            &d(&qd, &dqd),
            &d(&qdd, &dqdd),
            inp,
            &mut rd,
        )
        .unwrap();
        let scale = rd.iter().fold(1.0f64, |m, x| m.max(x.du.abs()));
        for k in 0..n {
            assert!(
                (dir.dr[k] - rd[k].du).abs() <= 1e-9 * scale,
                "{mass:?} trial {trial} row {k}: {} vs dual {}",
                dir.dr[k],
                rd[k].du
            );
        }
        let lscale = dual.lambda.iter().fold(1.0f64, |m, x| m.max(x.du.abs()));
        for (a, b) in dir.dlambda.iter().zip(&dual.lambda) {
            assert!(
                (a - b.du).abs() <= 1e-9 * lscale,
                "{mass:?} λ: {a} vs {}",
                b.du
            );
        }
    }
}

#[test]
fn tangent_linear_stage_matches_the_full_dual_residual_consistent_mass() {
    check(MassModel::Consistent);
}

#[test]
fn tangent_linear_stage_matches_the_full_dual_residual_cubic_mass() {
    check(MassModel::Cubic);
}

/// The chain converged at a pseudo-random (q, q̇, q̈) (`seed`) with inputs u.
fn converged_chain(mass: MassModel, seed: u64, u: [f64; 2]) -> (Mechanism, Evaluator<f64>) {
    let mech = chain(mass);
    let n = mech.n_dofs();
    let mut rng = Lcg(seed);
    let v = |rng: &mut Lcg, s: f64| (0..n).map(|_| s * rng.next()).collect::<Vec<_>>();
    let (q, qd, qdd) = (v(&mut rng, 0.05), v(&mut rng, 0.5), v(&mut rng, 2.0));
    let inp = Inputs {
        t: 0.0,
        u: &u,
        load_scale: 1.0,
    };
    let mut ev = Evaluator::<f64>::new(&mech);
    let mut r = vec![0.0; n];
    ev.residual(&mech, &q, &qd, &qdd, inp, &mut r).unwrap();
    (mech, ev)
}

/// The unit-direction path (tabulated transfer columns DD_f⁻¹ e_d, first
/// solve skipped) gives the general stage's derivative along each unit seed.
fn check_units(mass: MassModel) {
    let (mech, ev) = converged_chain(mass, 11, [0.4, -0.2]);
    let n = mech.n_dofs();
    let mut general = Directional::new(&mech);
    let mut unit = Directional::new(&mech);
    unit.prepare_units(&mech, &ev, 1.0);
    let zero = vec![0.0; n];
    for which in 0..3 {
        for j in 0..n {
            let mut s = zero.clone();
            s[j] = 1.0;
            let (dq, dqd, dqdd) = match which {
                0 => (&s, &zero, &zero),
                1 => (&zero, &s, &zero),
                _ => (&zero, &zero, &s),
            };
            general.eval(&mech, &ev, dq, dqd, dqdd, 1.0, true);
            unit.eval_unit(&mech, &ev, which, j, true);
            let scale = general.dr.iter().fold(1.0f64, |m, x| m.max(x.abs()));
            for (a, b) in unit.dr.iter().zip(&general.dr) {
                assert!(
                    (a - b).abs() <= 1e-12 * scale,
                    "{mass:?} {which} {j}: {a} vs {b}"
                );
            }
            for (a, b) in unit
                .dlambda_geometric
                .iter()
                .zip(&general.dlambda_geometric)
            {
                assert!(
                    (a - b).abs() <= 1e-12 * scale,
                    "{mass:?} G {which} {j}: {a} vs {b}"
                );
            }
        }
    }
}

/// `eval_units` (all n directions at once, multi-right-hand-side solves)
/// gives `eval_unit`'s results bit for bit, with and without the split.
fn check_batched_units(mass: MassModel) {
    let (mech, ev) = converged_chain(mass, 23, [0.3, 0.1]);
    let n = mech.n_dofs();
    let mut single = Directional::new(&mech);
    let mut batch = Directional::new(&mech);
    single.prepare_units(&mech, &ev, 1.0);
    batch.prepare_units(&mech, &ev, 1.0);
    let bits = |a: &[f64]| a.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    for which in 0..3 {
        for split in [false, true] {
            let mut seen = 0;
            batch.eval_units(&mech, &ev, which, split, |j, d| {
                single.eval_unit(&mech, &ev, which, j, split);
                let s = &single;
                let what = format!("{mass:?} which {which} split {split} j {j}");
                assert_eq!(bits(&d.dr), bits(&s.dr), "δR {what}");
                assert_eq!(bits(&d.dlambda), bits(&s.dlambda), "δλ {what}");
                assert_eq!(bits(&d.delastic), bits(&s.delastic), "δσ {what}");
                assert_eq!(bits(&d.dx), bits(&s.dx), "δx {what}");
                assert_eq!(bits(&d.dxd), bits(&s.dxd), "δẋ {what}");
                assert_eq!(bits(&d.dxdd), bits(&s.dxdd), "δẍ {what}");
                if split {
                    assert_eq!(
                        bits(&d.dlambda_geometric),
                        bits(&s.dlambda_geometric),
                        "δλ_G {what}"
                    );
                    assert_eq!(
                        bits(&d.dlambda_dynamic),
                        bits(&s.dlambda_dynamic),
                        "δλ_N {what}"
                    );
                }
                assert_eq!(j, seen);
                seen += 1;
            });
            assert_eq!(seen, n);
        }
    }
}

#[test]
fn batched_unit_directions_equal_the_single_ones_bit_for_bit_consistent_mass() {
    check_batched_units(MassModel::Consistent);
}

#[test]
fn batched_unit_directions_equal_the_single_ones_bit_for_bit_cubic_mass() {
    check_batched_units(MassModel::Cubic);
}

#[test]
fn unit_direction_path_equals_the_general_stage_consistent_mass() {
    check_units(MassModel::Consistent);
}

#[test]
fn unit_direction_path_equals_the_general_stage_cubic_mass() {
    check_units(MassModel::Cubic);
}
