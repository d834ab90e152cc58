//! The static correction of the joint coupling (modal truncation
//! augmentation, `ModalTrack::augmented` via `augment_joint_coupling`):
//! checked against an independent dense solve on random time-varying tables.

mod ami_support;

use std::sync::Arc;

use ami_support::{grid, random_spd, tables, Rng};
use flexplant::ami::AmiTables;
use flexplant::mechanism::ami::augment_joint_coupling;
use nalgebra::DMatrix;

#[test]
fn augmented_basis_is_mass_orthonormal_and_spans_the_static_joint_response() {
    let n = 8;
    let mut rng = Rng(0x5eed_0005);
    let (m0, m1) = (random_spd(&mut rng, n, 2.0), random_spd(&mut rng, n, 0.5));
    let (k0, k1) = (random_spd(&mut rng, n, 5.0), random_spd(&mut rng, n, 1.0));
    let t = grid(1.0, 6);
    let data = tables(
        &t,
        n,
        |tk| {
            let mix = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x + tk * y).collect();
            (mix(&m0, &m1), vec![0.0; n * n], mix(&k0, &k1))
        },
        &vec![1.0; n],
    );
    let tb = AmiTables::new(Arc::new(data), (2..n).collect());
    let track = tb.analyse().expect("modes");
    let ns = n - 2;
    for modes in 1..=ns {
        let (aug, extra) = augment_joint_coupling(&tb, &track, modes).expect("augment");
        assert_eq!(extra, 2.min(ns - modes));
        let r = modes + extra;
        for k in 0..t.len() {
            let (mf, kf) = (tb.data.mass.slice(k), tb.data.stiffness.slice(k));
            let mss = DMatrix::from_fn(ns, ns, |i, j| mf[(i + 2) * n + j + 2]);
            let kss = DMatrix::from_fn(ns, ns, |i, j| kf[(i + 2) * n + j + 2]);
            let msp = DMatrix::from_fn(ns, 2, |i, j| mf[(i + 2) * n + j]);
            assert_eq!(aug.width, r, "the augmented track holds its basis only");
            let v = DMatrix::from_fn(ns, r, |a, j| aug.phi_at(k)[a * r + j]);
            let orth = v.transpose() * &mss * &v - DMatrix::identity(r, r);
            assert!(
                orth.amax() < 1e-10,
                "VᵀMV − I = {:e} at k = {k}",
                orth.amax()
            );
            // the kept modes are unchanged
            for a in 0..ns {
                for j in 0..modes {
                    assert_eq!(aug.phi_at(k)[a * r + j], track.phi_at(k)[a * ns + j]);
                }
            }
            // K_SS⁻¹ M_SP lies in span V (unless the basis is already complete
            // enough to hold only part of it: then only the residual shrinks)
            let x = kss.lu().solve(&msp).expect("K_SS");
            let resid = &x - &v * (v.transpose() * &mss * &x);
            if extra == 2 {
                assert!(
                    resid.amax() < 1e-10 * x.amax(),
                    "static response outside the span: {:e} of {:e}",
                    resid.amax(),
                    x.amax()
                );
            }
        }
    }
}

#[test]
fn krylov_augmentation_is_mass_orthonormal_and_spans_the_load_dependent_ritz_vectors() {
    // every DOF modal (Kp inside the plant), two load shapes (actuators),
    // depth 3: the span of the kept modes and the added vectors holds
    // (K⁻¹M)^j K⁻¹ L for j = 0, 1, 2, checked by an independent dense solve
    let n = 10;
    let (nl, depth) = (2, 3);
    let mut rng = Rng(0x5eed_0006);
    let (m0, m1) = (random_spd(&mut rng, n, 2.0), random_spd(&mut rng, n, 0.5));
    let (k0, k1) = (random_spd(&mut rng, n, 5.0), random_spd(&mut rng, n, 1.0));
    let t = grid(1.0, 6);
    let data = tables(
        &t,
        n,
        |tk| {
            let mix = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x + tk * y).collect();
            (mix(&m0, &m1), vec![0.0; n * n], mix(&k0, &k1))
        },
        &vec![1.0; n],
    );
    let tb = AmiTables::new(Arc::new(data), (0..n).collect());
    let track = tb.analyse().expect("modes");
    // load shapes: unit loads on DOFs 0 and 3
    let load = |_k: usize, l: &mut [f64]| {
        l.fill(0.0);
        l[0] = 1.0;
        l[3 * nl + 1] = 1.0;
    };
    for modes in 1..=n {
        let (aug, extra) = track
            .augmented(&tb, modes, nl, depth, &load)
            .expect("augment");
        assert_eq!(extra, (depth * nl).min(n - modes));
        let r = modes + extra;
        for k in 0..t.len() {
            let (mf, kf) = (tb.data.mass.slice(k), tb.data.stiffness.slice(k));
            let mm = DMatrix::from_row_slice(n, n, mf);
            let km = DMatrix::from_row_slice(n, n, kf);
            assert_eq!(aug.width, r, "the augmented track holds its basis only");
            let v = DMatrix::from_fn(n, r, |a, j| aug.phi_at(k)[a * r + j]);
            let orth = v.transpose() * &mm * &v - DMatrix::identity(r, r);
            assert!(
                orth.amax() < 1e-10,
                "VᵀMV − I = {:e} at k = {k}",
                orth.amax()
            );
            for a in 0..n {
                for j in 0..modes {
                    assert_eq!(aug.phi_at(k)[a * r + j], track.phi_at(k)[a * n + j]);
                }
            }
            if r < n && extra == depth * nl {
                let lu = km.clone().lu();
                let mut l = DMatrix::zeros(n, nl);
                l[(0, 0)] = 1.0;
                l[(3, 1)] = 1.0;
                let mut x = lu.solve(&l).expect("K");
                for j in 0..depth {
                    let resid = &x - &v * (v.transpose() * &mm * &x);
                    assert!(
                        resid.amax() < 1e-9 * x.amax(),
                        "modes {modes}, block {j} outside the span: {:e} of {:e}",
                        resid.amax(),
                        x.amax()
                    );
                    x = lu.solve(&(&mm * &x)).expect("K");
                }
            }
        }
    }
}
