//! The mode-acceleration and excitation-correction operators
//! (`MamOperator::build_for`) and the augmented track
//! (`ModalTrack::augmented`), formed from one factorisation per grid point
//! on flat slices, against the dense formulas evaluated independently
//! (nalgebra LU and products with the full n×r basis) on random
//! time-varying tables with an unsymmetric K0.

mod ami_support;

use std::collections::BTreeMap;
use std::sync::Arc;

use ami_support::{grid, random_spd, Rng};
use flexplant::ami::mam::MamOperator;
use flexplant::ami::{AmiTables, Correction, ModalTrack, ReducedModel};
use flexplant::ltv::data::{LtvData, Table};
use flexplant::npz::NpyArray;
use nalgebra::{DMatrix, DVector};

/// n = 9 DOFs, DOFs 0 and 1 physical (the joints), 2 inputs, s(t); M0, C0
/// SPD, K0 SPD plus an unsymmetric part (geometric and convective terms),
/// all varying in t on 7 grid points; and its modal track.
fn random_tables() -> (AmiTables, ModalTrack) {
    let (n, m_in) = (9, 2);
    let t = grid(0.6, 7);
    let mut rng = Rng(0x6d61_6d21);
    let (m0, m1) = (random_spd(&mut rng, n, 3.0), random_spd(&mut rng, n, 0.3));
    let (k0, k1) = (random_spd(&mut rng, n, 8.0), random_spd(&mut rng, n, 1.0));
    let skew: Vec<f64> = (0..n * n).map(|_| 0.4 * rng.next()).collect();
    let c0 = random_spd(&mut rng, n, 0.1);
    let b: Vec<f64> = (0..n * m_in).map(|_| rng.next()).collect();
    let s0: Vec<f64> = (0..n).map(|_| rng.next()).collect();
    let (mut m, mut c, mut k, mut s) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for &tk in &t {
        let w = (3.0 * tk).sin();
        m.extend(m0.iter().zip(&m1).map(|(a, b)| a + w * b));
        c.extend(c0.iter().map(|a| a * (1.0 + tk)));
        k.extend(
            k0.iter()
                .zip(&k1)
                .zip(&skew)
                .map(|((a, b), q)| a + tk * b + (1.0 + w) * q),
        );
        s.extend(s0.iter().map(|a| a * (1.0 + tk * tk)));
    }
    let nt = t.len();
    let mut arrays = BTreeMap::new();
    arrays.insert("t".to_string(), NpyArray::new(vec![nt], t));
    arrays.insert("M".to_string(), NpyArray::new(vec![nt, n, n], m));
    arrays.insert("C".to_string(), NpyArray::new(vec![nt, n, n], c));
    arrays.insert("K".to_string(), NpyArray::new(vec![nt, n, n], k));
    arrays.insert("B".to_string(), NpyArray::new(vec![n, m_in], b));
    arrays.insert("s".to_string(), NpyArray::new(vec![nt, n], s));
    let mut eye = vec![0.0; n * n];
    for i in 0..n {
        eye[i * n + i] = 1.0;
    }
    arrays.insert("Cy".to_string(), NpyArray::new(vec![n, n], eye));
    let data = LtvData::from_arrays("random", arrays).expect("valid tables");
    let tb = AmiTables::new(Arc::new(data), (2..n).collect());
    let track = tb.analyse().expect("modes");
    (tb, track)
}

/// max |got − want| over max |want| of two equally long slices.
fn rel_diff(got: &[f64], want: &[f64]) -> f64 {
    assert_eq!(got.len(), want.len());
    let scale = want.iter().fold(0.0f64, |a, b| a.max(b.abs()));
    let diff = got
        .iter()
        .zip(want)
        .fold(0.0f64, |a, (x, y)| a.max((x - y).abs()));
    diff / scale.max(f64::MIN_POSITIVE)
}

fn row_major(a: &DMatrix<f64>) -> Vec<f64> {
    (0..a.nrows())
        .flat_map(|i| (0..a.ncols()).map(move |j| a[(i, j)]))
        .collect()
}

#[test]
fn mam_and_excitation_operators_equal_the_dense_formulas_with_an_independent_inverse_of_k0_ss() {
    let (plain, track) = random_tables();
    // with a load callback the compliance table is formed, else (the
    // excitation correction) the compliance enters through solves only
    let loaded = AmiTables {
        load: Some(Arc::new(|_, r: &mut [f64]| r.fill(0.0))),
        ..plain.clone()
    };
    let (d, modal) = (&*plain.data, &plain.modal);
    let (n, ns) = (d.n, modal.len());
    for (tb, correction, modes) in [&plain, &loaded].into_iter().flat_map(|tb| {
        [Correction::Acceleration, Correction::Excitation]
            .into_iter()
            .flat_map(move |c| [2, 4].map(|m| (tb, c, m)))
    }) {
        let with_load = tb.load.is_some();
        let model = ReducedModel::build(tb, &track, modes, false).expect("reduced model");
        let lead = track.leading(modes).expect("leading modes");
        let r = model.r;
        let np = r - modes;
        let op = MamOperator::build_for(tb, &model, correction).expect("operator");
        assert_eq!((op.ns, op.r, op.m), (ns, r, d.m));
        let acc = correction == Correction::Acceleration;
        assert_eq!(op.state_cols, if acc { 3 * r } else { r });
        assert_eq!(op.compliance.is_some(), acc || with_load);
        let mut worst = 0.0f64;
        for k in 0..d.t.len() {
            let full = |tab: &Table| DMatrix::from_row_slice(n, n, tab.slice(k));
            // T = [unit columns on P | Φ on S], Ṫ, T̈ from the track's
            // leading columns (not from the model)
            let bas = |which: usize| {
                let src = match which {
                    0 => lead.phi_at(k),
                    1 => lead.phid_at(k),
                    _ => lead.phidd_at(k),
                };
                DMatrix::from_fn(n, r, |a, j| match (j < np, modal.binary_search(&a)) {
                    (true, _) => f64::from(u8::from(which == 0 && a == j)),
                    (false, Ok(s)) => src[s * modes + j - np],
                    (false, Err(_)) => 0.0,
                })
            };
            let (mm, cm, km) = (full(&d.mass), full(&d.damping), full(&d.stiffness));
            let (t0, t1, t2) = (bas(0), bas(1), bas(2));
            let rows = |a: &DMatrix<f64>| DMatrix::from_fn(ns, a.ncols(), |i, j| a[(modal[i], j)]);
            let kss = DMatrix::from_fn(ns, ns, |i, j| km[(modal[i], modal[j])]);
            assert!(
                (&kss - kss.transpose()).amax() > 1e-3,
                "the test wants an unsymmetric K0,SS"
            );
            let g = kss.clone().lu().try_inverse().expect("K0,SS invertible");
            // K0,SP T_P with the full basis (all its rows on P)
            let mut tp = t0.clone();
            for &s in modal {
                tp.row_mut(s).fill(0.0);
            }
            let kp_tp = rows(&(&km * &tp));
            let (comp, a_z, a_zd, a_zdd, gb) = if correction == Correction::Acceleration {
                let a_z = -(&g * (rows(&(&mm * &t2 + &cm * &t1)) + &kp_tp));
                let a_zd = -(&g * rows(&(2.0 * (&mm * &t1) + &cm * &t0)));
                let a_zdd = -(&g * rows(&(&mm * &t0)));
                let b = DMatrix::from_row_slice(n, d.m, d.input.slice(k));
                let gb = &g * rows(&b);
                (g, a_z, a_zd, a_zdd, gb)
            } else {
                let t_s = rows(&t0);
                let phi = t_s.columns(np, r - np).into_owned();
                let khat = phi.transpose() * &kss * &phi;
                let ct = &g - &phi * khat.lu().try_inverse().expect("K̂") * phi.transpose();
                let a_z = &t_s - &ct * &kp_tp;
                let z = DMatrix::zeros(ns, r);
                (ct, a_z, z.clone(), z, DMatrix::zeros(ns, d.m))
            };
            let sk = d.excitation.as_ref().expect("s").slice(k);
            let gs = &comp * DVector::from_fn(ns, |i, _| sk[modal[i]]);
            let mut state = Vec::new();
            for i in 0..ns {
                for a in [&a_z, &a_zd, &a_zdd]
                    .into_iter()
                    .take(if acc { 3 } else { 1 })
                {
                    state.extend((0..r).map(|j| a[(i, j)]));
                }
            }
            let comp_got = op.compliance.as_ref().map(|c| c.slice(k));
            for (what, got, want) in [
                ("state map", op.state_map.slice(k), state),
                (
                    "excitation",
                    op.excitation.as_ref().unwrap().slice(k),
                    gs.as_slice().to_vec(),
                ),
            ] {
                let e = rel_diff(got, &want);
                assert!(
                    e < 1e-12,
                    "{correction:?}, {modes} modes, t[{k}]: {what} off by {e:e}"
                );
                worst = worst.max(e);
            }
            if let Some(got) = comp_got {
                let e = rel_diff(got, &row_major(&comp));
                assert!(
                    e < 1e-12,
                    "{correction:?}, {modes} modes, t[{k}]: compliance off by {e:e}"
                );
                worst = worst.max(e);
            }
            let gb_got = op.input.slice(k);
            if correction == Correction::Acceleration {
                let e = rel_diff(gb_got, &row_major(&gb));
                assert!(e < 1e-12, "{modes} modes, t[{k}]: G B_S off by {e:e}");
            } else {
                assert!(gb_got.iter().all(|&x| x == 0.0));
            }
        }
        eprintln!("{correction:?}, {modes} modes, load {with_load}: worst {worst:e}");
    }
}

#[test]
fn augmented_track_equals_two_pass_gram_schmidt_of_independent_solves_and_drops_dependent_vectors()
{
    let (tb, track) = random_tables();
    let (d, modal) = (&*tb.data, &tb.modal);
    let (n, ns) = (d.n, modal.len());
    // load shapes: the two input columns on S, and a third one repeating the
    // first (its static vector is in the span: dropped at every time)
    let m_load = 3;
    let load = |k: usize, l: &mut [f64]| {
        let b = d.input.slice(k);
        for (i, &s) in modal.iter().enumerate() {
            l[i * m_load] = b[s * d.m];
            l[i * m_load + 1] = b[s * d.m + 1];
            l[i * m_load + 2] = 2.0 * b[s * d.m];
        }
    };
    for (modes, depth) in [(1, 1), (2, 2)] {
        let (aug, extra) = track
            .augmented(&tb, modes, m_load, depth, &load)
            .expect("augment");
        let m = (depth * m_load).min(ns - modes);
        let mut kept_ref = vec![true; m];
        let mut psi_ref = Vec::new();
        for k in 0..track.t.len() {
            let (kf, mf) = (d.stiffness.slice(k), d.mass.slice(k));
            let sym = |f: &[f64]| {
                DMatrix::from_fn(ns, ns, |i, j| {
                    0.5 * (f[modal[i] * n + modal[j]] + f[modal[j] * n + modal[i]])
                })
            };
            let (ks, ms) = (sym(kf), sym(mf));
            let lu = ks.clone().lu();
            let mut l = vec![0.0; ns * m_load];
            load(k, &mut l);
            let phi = DMatrix::from_row_slice(ns, ns, track.phi_at(k));
            let mut basis: Vec<DVector<f64>> =
                (0..modes).map(|j| phi.column(j).into_owned()).collect();
            let mut x = lu
                .solve(&DMatrix::from_fn(ns, m_load.min(m), |i, c| {
                    l[i * m_load + c]
                }))
                .expect("K_S");
            let mut psi_k = Vec::new();
            for c in 0..m {
                if c > 0 && c % m_load == 0 {
                    let prev = DMatrix::from_fn(ns, m_load.min(m - c), |i, b| {
                        basis[modes + c - m_load + b][i]
                    });
                    x = lu.solve(&(&ms * prev)).expect("K_S");
                }
                let mut v = x.column(c % m_load).into_owned();
                let mnorm = |v: &DVector<f64>| v.dot(&(&ms * v)).max(0.0).sqrt();
                let norm0 = mnorm(&v);
                for _ in 0..2 {
                    for b in &basis {
                        let dd = b.dot(&(&ms * &v));
                        v -= dd * b;
                    }
                }
                let norm = mnorm(&v);
                if norm <= 1e-8 * norm0 {
                    kept_ref[c] = false;
                    v.fill(0.0);
                } else {
                    v /= norm;
                }
                basis.push(v.clone());
                psi_k.push(v);
            }
            psi_ref.push((psi_k, ks));
        }
        let kept: Vec<usize> = (0..m).filter(|&c| kept_ref[c]).collect();
        assert_eq!(extra, kept.len(), "{modes} modes, depth {depth}");
        assert!(!kept_ref[2], "the repeated load shape is dropped");
        for (k, (psi_k, ks)) in psi_ref.iter().enumerate() {
            let phi = aug.phi_at(k);
            for (e, &c) in kept.iter().enumerate() {
                let j = modes + e;
                let got: Vec<f64> = (0..ns).map(|a| phi[a * aug.width + j]).collect();
                let err = rel_diff(&got, psi_k[c].as_slice());
                assert!(err < 1e-12, "t[{k}], vector {c}: off by {err:e}");
                let rq = psi_k[c].dot(&(ks * &psi_k[c]));
                let w2 = aug.omega2_at(k)[j];
                assert!(
                    (w2 - rq).abs() < 1e-12 * rq.abs(),
                    "t[{k}]: ω² {w2} vs {rq}"
                );
            }
            // the kept modes before the vectors, and nothing after them
            assert_eq!(aug.width, modes + extra);
            assert_eq!(phi.len(), ns * (modes + extra));
            for a in 0..ns {
                for j in 0..modes {
                    assert_eq!(phi[a * aug.width + j], track.phi_at(k)[a * ns + j]);
                }
            }
        }
    }
}
