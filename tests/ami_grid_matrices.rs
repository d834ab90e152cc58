//! The `ami` fidelity reads M0, C0, K0 from the linearisation tables on
//! demand (`flexplant::mechanism::ami::VariantMatrices` behind
//! `AmiTables::matrices`) instead of a copy in the LTV data. Checked on the
//! planar two-link arm for the stiffening variants with dynamic inertia, with
//! and without Kp: every grid matrix equals, bit for bit, the sum of the
//! table records in the order the copy was formed (M = M0, C = D0 + C0 or
//! D0 + 0.0, K = ((Kεε + N0) + G0) + Kp), every interpolation equals
//! `Table::interpolate_into` of the full copy (`AmiTables::materialized`),
//! and the whole pipeline (modal analysis, static augmentation, reduced
//! model, MAM and excitation operators, integrator start, steps and every δq
//! output) gives the same results on the source as on the copy.

use std::sync::Arc;

use flexplant::ami::mam::MamOperator;
use flexplant::ami::{AmiConfig, AmiIntegrator, Correction, Matrix, ReducedModel};
use flexplant::integrator::GenAlphaParams;
use flexplant::ltv::data::GridPoint;
use flexplant::mechanism::ami::{ami_tables, augment_static, StaticShapes};
use flexplant::perturbation::solver::Perturbation;
use flexplant::perturbation::Stiffening;

mod example_support;

fn planar() -> Perturbation {
    example_support::perturbation("two_link_planar").1
}

/// The first entry where `a` and `b` differ in a bit, or differ in length.
fn first_difference(a: &[f64], b: &[f64]) -> Option<usize> {
    if a.len() != b.len() {
        return Some(a.len().min(b.len()));
    }
    a.iter()
        .zip(b)
        .position(|(x, y)| x.to_bits() != y.to_bits())
}

#[test]
fn grid_matrices_from_the_tables_equal_the_copy_bit_for_bit_through_the_whole_pipeline() {
    let pert = planar();
    let mech = &pert.lin.mech;
    let tab = &pert.tab;
    let (n, nt) = (tab.n, tab.len());
    let nn = n * n;
    let na = mech.n_actuators();
    let mut quasi = pert.config().clone();
    quasi.stiffening = Stiffening::QuasiStatic;
    assert!(
        ami_tables(mech, tab, &quasi).is_err(),
        "no inertia to reduce"
    );
    for stiffening in [
        Stiffening::Full,
        Stiffening::NoRotation,
        Stiffening::NoGeometric,
    ] {
        for kp in [vec![0.0; na], vec![400.0; na]] {
            let mut cfg = pert.config().clone();
            cfg.stiffening = stiffening;
            cfg.kp = kp.clone();
            let case = format!("{stiffening:?}, Kp = {kp:?}");
            let terms = stiffening.terms();
            let tables = ami_tables(mech, tab, &cfg).expect("ami tables");
            assert!(tables.matrices.is_some(), "{case}");
            assert!(tables.data.mass.data.is_empty(), "{case}: no copy of M0");
            assert!(
                tables.data.stiffness.data.is_empty(),
                "{case}: no copy of K0"
            );
            let full = tables.materialized();
            assert!(full.matrices.is_none());
            let mut kp_dof = vec![0.0; n];
            for (a, &k) in mech.actuated_joints().iter().enumerate() {
                kp_dof[k] = kp[a];
            }
            // every grid matrix: the records summed in the copy's order
            let mut buf = vec![0.0; nn];
            for k in 0..nt {
                let (m0, c0, g0, n0) = (tab.m.at(k), tab.c.at(k), tab.g.at(k), tab.n0.at(k));
                let c: Vec<f64> = (0..nn)
                    .map(|j| tab.d[j] + if terms.velocity { c0[j] } else { 0.0 })
                    .collect();
                let kk: Vec<f64> = (0..nn)
                    .map(|j| {
                        let mut v = tab.kee[j];
                        if terms.dynamic {
                            v += n0[j];
                        }
                        if terms.geometric {
                            v += g0[j];
                        }
                        if j % (n + 1) == 0 {
                            v += kp_dof[j / (n + 1)];
                        }
                        v
                    })
                    .collect();
                assert_eq!(
                    first_difference(tables.mass_at(k), &m0[..nn]),
                    None,
                    "{case}: M0 at {k}"
                );
                let got = tables.matrix_at(Matrix::Damping, k, &mut buf);
                assert_eq!(first_difference(got, &c), None, "{case}: C0 at {k}");
                let got = tables.matrix_at(Matrix::Stiffness, k, &mut buf);
                assert_eq!(first_difference(got, &kk), None, "{case}: K0 at {k}");
            }
            // beyond the last grid point: clamped, as `Table::slice`
            let got = tables
                .matrix_at(Matrix::Stiffness, nt + 3, &mut buf)
                .to_vec();
            assert_eq!(
                first_difference(&got, full.data.stiffness.slice(nt - 1)),
                None
            );
            // interpolation: on and between grid points, clamped at the end
            let (mut a, mut b) = (vec![0.0; nn], vec![0.0; nn]);
            tables.mass_interpolated(GridPoint { i: 1, w: 0.25 }, &mut a);
            full.mass_interpolated(GridPoint { i: 1, w: 0.25 }, &mut b);
            assert_eq!(
                first_difference(&a, &b),
                None,
                "{case}: M0 between grid points"
            );
            let points = [
                (0, 0.0),
                (0, 0.37),
                (nt / 2, 0.5),
                (nt - 2, 0.999),
                (nt - 1, 0.0),
            ];
            for (i, w) in points {
                let at = GridPoint { i, w };
                for which in [Matrix::Mass, Matrix::Damping, Matrix::Stiffness] {
                    // (the workspace is not read)
                    let mut scratch = vec![f64::NAN; nn];
                    tables.interpolate_into(which, at, &mut a, &mut scratch);
                    full.interpolate_into(which, at, &mut b, &mut scratch);
                    assert_eq!(
                        first_difference(&a, &b),
                        None,
                        "{case}: {which:?} at {at:?}"
                    );
                }
            }
            assert_eq!(tables.matrices_constant(), full.matrices_constant());
            // the pipeline on the source and on the copy
            let track = tables.analyse().expect("modes");
            assert_eq!(track, full.analyse().expect("modes"), "{case}: modal track");
            let joints_physical = tables.modal.len() < n;
            let (aug, extra) =
                match StaticShapes::select(Correction::Acceleration, joints_physical, na > 0) {
                    Some((shapes, _)) => {
                        let on_source =
                            augment_static(&tables, &track, 2, shapes, na).expect("aug");
                        let on_copy = augment_static(&full, &track, 2, shapes, na).expect("aug");
                        assert_eq!(on_source, on_copy, "{case}: augmented track");
                        on_source
                    }
                    None => (track.clone(), 0),
                };
            let modes = 2 + extra;
            let model = ReducedModel::build(&tables, &aug, modes, false).expect("model");
            assert_eq!(
                model,
                ReducedModel::build(&full, &aug, modes, false).expect("model"),
                "{case}: reduced model"
            );
            for correction in [Correction::Acceleration, Correction::Excitation] {
                assert_eq!(
                    MamOperator::build_for(&tables, &model, correction).expect("operator"),
                    MamOperator::build_for(&full, &model, correction).expect("operator"),
                    "{case}: {correction:?} operator"
                );
            }
            let config = AmiConfig {
                modes,
                correction: Correction::Acceleration,
                frozen: false,
                params: GenAlphaParams::from_rho_inf(0.8).expect("ρ∞"),
            };
            let (src, copy) = (Arc::new(tables), Arc::new(full));
            let mut integ = [&src, &copy]
                .map(|t| AmiIntegrator::new(t.clone(), &aug, config).expect("integrator"));
            let m_in = src.data.m;
            let mut u = vec![0.0; m_in];
            let hold: Vec<bool> = (0..n)
                .map(|k| mech.actuated_joints().contains(&k))
                .collect();
            for it in integ.iter_mut() {
                it.initialize_static(0.0, &u, &hold).expect("static start");
            }
            let outputs = |it: &mut AmiIntegrator| -> Vec<f64> {
                let mut out = vec![0.0; 3 * n];
                let (q, rest) = out.split_at_mut(n);
                let (q_mam, q_sc) = rest.split_at_mut(n);
                it.delta_q(q).expect("δq");
                it.delta_q_mam(q_mam).expect("MAM");
                it.delta_q_static_correction(q_sc)
                    .expect("static correction");
                out.extend_from_slice(&it.state().q);
                out.extend_from_slice(&it.state().qdd);
                out
            };
            let [a0, a1] = &mut integ;
            assert_eq!(
                first_difference(&outputs(a0), &outputs(a1)),
                None,
                "{case}: static start"
            );
            // steps between grid points (1.3 ms on the 5 ms grid), an input
            for s in 0..40 {
                u[0] = 1e-3 * (s as f64 * 0.3).sin();
                let t = s as f64 * 1.3e-3;
                for it in [&mut *a0, &mut *a1] {
                    it.step(t, 1.3e-3, 1e-3, &u).expect("step");
                }
                assert_eq!(
                    first_difference(&outputs(a0), &outputs(a1)),
                    None,
                    "{case}: step {s}"
                );
            }
            a0.initialize(0.0, &u).expect("start");
            a1.initialize(0.0, &u).expect("start");
            assert_eq!(
                first_difference(&outputs(a0), &outputs(a1)),
                None,
                "{case}: start at rest"
            );
        }
    }
}
