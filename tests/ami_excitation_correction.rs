//! The excitation-only static correction (`Correction::Excitation`, module
//! doc of `flexplant::ami::mam`) against independent dense solves: no direct
//! feed-through of the input (MAM's is the truncated modes' static
//! flexibility (K⁻¹ − Φ Λ⁻¹ Φᵀ) B), and the exact static response K⁻¹ p to a
//! known load p at a static start with one mode. A held static start holds
//! the reconstructed δq (modal part and correction) at zero on the held
//! DOFs: on a 5-DOF system, and on the spatial arm with Kp inside the plant
//! (joints modal, 4 modes), where δe(0) = 0 and the tip sag is the
//! perturbation fidelity's (its own full linear static solve with the
//! joints held) within 1 %, while MDM-4 misses more than half of it.

mod ami_support;

use std::sync::Arc;

use ami_support::*;
use flexplant::ami::{AmiIntegrator, AmiTables, Correction};
use flexplant::mechanism::MechanismModel;
use flexplant::plant::{PlantInstance, PlantModel};
use flexplant::scene::Scene;
use nalgebra::{DMatrix, DVector};

const N: usize = 5;

/// Time-invariant, symmetric, M = I + small coupling, K SPD, C = 0.01 K,
/// B = e_4 (an input on the stiffest DOF), optional constant known load p.
fn system(load: Option<Vec<f64>>) -> (Arc<AmiTables>, DMatrix<f64>, DMatrix<f64>) {
    let mut rng = Rng(0x00e1_c17e);
    let mut m = random_spd(&mut rng, N, 0.0);
    for v in m.iter_mut() {
        *v /= 8.0 * N as f64;
    }
    for i in 0..N {
        m[i * N + i] += 1.0;
    }
    let mut k = random_spd(&mut rng, N, 1.0);
    for i in 0..N {
        k[i * N + i] += 10.0 * (i * i) as f64;
    }
    let c = k.iter().map(|v| 0.01 * v).collect();
    let mut b = vec![0.0; N];
    b[N - 1] = 1.0;
    let data = constant_tables(N, m.clone(), c, k.clone(), &b);
    let mut tab = AmiTables::all_modal(Arc::new(data));
    if let Some(p) = load {
        tab.load = Some(Arc::new(move |_t: f64, r: &mut [f64]| {
            r.copy_from_slice(&p);
        }));
    }
    (
        Arc::new(tab),
        DMatrix::from_row_slice(N, N, &m),
        DMatrix::from_row_slice(N, N, &k),
    )
}

/// The first `modes` M-orthonormal modes and ω² of (K, M), dense.
fn modes(m: &DMatrix<f64>, k: &DMatrix<f64>, modes: usize) -> (DMatrix<f64>, Vec<f64>) {
    let (w2, phi) =
        flexplant::ami::modal::symmetric_modes(k.as_slice(), m.as_slice(), N).expect("modes");
    // symmetric_modes works on row-major slices; M, K are symmetric
    let phi = DMatrix::from_row_slice(N, N, &phi);
    (phi.columns(0, modes).into_owned(), w2[..modes].to_vec())
}

fn delta_q_at_rest_with_input(tab: &Arc<AmiTables>, corr: Correction, u: f64) -> Vec<f64> {
    let track = tab.analyse().unwrap();
    let mut ami = AmiIntegrator::new(tab.clone(), &track, config(2, corr, false)).unwrap();
    ami.initialize(0.0, &[u]).unwrap();
    let mut dq = vec![0.0; N];
    ami.delta_q(&mut dq).unwrap();
    dq
}

#[test]
fn excitation_correction_has_no_input_feedthrough_while_mam_adds_the_truncated_static_flexibility()
{
    let (tab, m, k) = system(None);
    let (phi, w2) = modes(&m, &k, 2);
    let b = DVector::from_fn(N, |i, _| if i == N - 1 { 1.0 } else { 0.0 });
    let lam_inv = DMatrix::from_diagonal(&DVector::from_iterator(2, w2.iter().map(|w| 1.0 / w)));
    let truncated = (k.clone().lu().solve(&b).unwrap() - &phi * lam_inv * phi.transpose() * &b)
        .iter()
        .copied()
        .collect::<Vec<_>>();
    // at z = ż = 0 with the consistent z̈ for u = 1
    let mam = delta_q_at_rest_with_input(&tab, Correction::Acceleration, 1.0);
    let exc = delta_q_at_rest_with_input(&tab, Correction::Excitation, 1.0);
    let scale = truncated.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    assert!(
        scale > 1e-4,
        "the input must excite the truncated modes statically"
    );
    for i in 0..N {
        assert!(
            (mam[i] - truncated[i]).abs() < 1e-10 * scale.max(1.0),
            "MAM feed-through {} vs (K⁻¹ − ΦΛ⁻¹Φᵀ)B {} on DOF {i}",
            mam[i],
            truncated[i]
        );
        assert_eq!(
            exc[i], 0.0,
            "excitation correction fed the input through on DOF {i}"
        );
    }
}

#[test]
fn excitation_correction_gives_the_exact_static_response_to_the_known_load_at_a_static_start() {
    let p: Vec<f64> = (0..N).map(|i| 1.0 + 0.5 * i as f64).collect();
    let (tab, _m, k) = system(Some(p.clone()));
    let exact = k.lu().solve(&DVector::from_vec(p)).unwrap();
    let track = tab.analyse().unwrap();
    let out = [Correction::Displacement, Correction::Excitation].map(|corr| {
        let mut ami = AmiIntegrator::new(tab.clone(), &track, config(1, corr, false)).unwrap();
        ami.initialize_static(0.0, &[0.0], &[false; N]).unwrap();
        let mut dq = vec![0.0; N];
        ami.delta_q(&mut dq).unwrap();
        dq
    });
    let err = |dq: &[f64]| {
        dq.iter()
            .zip(exact.iter())
            .fold(0.0f64, |a, (x, y)| a.max((x - y).abs()))
    };
    let scale = exact.amax();
    let (e_mdm, e_exc) = (err(&out[0]), err(&out[1]));
    println!(
        "static start, 1 mode of {N}: MDM error {e_mdm:.3e}, excitation {e_exc:.3e} of {scale:.3e}"
    );
    assert!(
        e_mdm > 1e-3 * scale,
        "one mode must miss part of the static deflection"
    );
    assert!(e_exc < 1e-12 * scale.max(1.0), "{e_exc:e}");
}

#[test]
fn held_static_start_with_the_excitation_correction_holds_the_reconstructed_dof_at_zero() {
    let p: Vec<f64> = (0..N).map(|i| 1.0 + 0.5 * i as f64).collect();
    let (tab, m, k) = system(Some(p.clone()));
    let track = tab.analyse().unwrap();
    let mut hold = [false; N];
    hold[1] = true;
    // C̃ p on the held DOF: what a start with only (T z)_1 = 0 would show there
    let (phi, w2) = modes(&m, &k, 2);
    let lam_inv = DMatrix::from_diagonal(&DVector::from_iterator(2, w2.iter().map(|w| 1.0 / w)));
    let pv = DVector::from_vec(p);
    let ct_p = k.clone().lu().solve(&pv).unwrap() - &phi * lam_inv * phi.transpose() * &pv;
    let mut ami = AmiIntegrator::new(
        tab.clone(),
        &track,
        config(2, Correction::Excitation, false),
    )
    .unwrap();
    ami.initialize_static(0.0, &[0.0], &hold).unwrap();
    let mut dq = vec![0.0; N];
    ami.delta_q(&mut dq).unwrap();
    let scale = dq.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    println!(
        "held DOF 1, 2 modes of {N}: δq_1 = {:.3e} (C̃ p on it {:.3e}), max |δq| {scale:.3e}",
        dq[1], ct_p[1]
    );
    assert!(
        ct_p[1].abs() > 1e-3 * scale,
        "the correction must act on the held DOF"
    );
    assert!(dq[1].abs() <= 1e-13 * scale, "δq_1 = {:e}", dq[1]);
}

fn vr(m: &MechanismModel, name: &str) -> usize {
    m.description()
        .value_reference(name)
        .unwrap_or_else(|| panic!("no variable {name}"))
}

/// The spatial arm's start at t = 0 (default `start = "static"`: joints held
/// at e0) in `fidelity` with `params`: (de[1..3] [rad], tip.dx/dy/dz [m]).
fn arm_start(m: &MechanismModel, params: &[(&str, f64)]) -> ([f64; 3], [f64; 3]) {
    let mut values = m.start_values();
    for (name, v) in params {
        values[vr(m, name)] = *v;
    }
    let mut inst = m.new_instance();
    inst.set_experiment(0.0, Some(0.2));
    inst.initialize(0.0, &mut values).expect("initialize");
    (
        ["de[1]", "de[2]", "de[3]"].map(|n| values[vr(m, n)]),
        ["tip.dx", "tip.dy", "tip.dz"].map(|n| values[vr(m, n)]),
    )
}

#[test]
fn arm_held_static_start_with_kp_in_the_plant_and_4_modes_excitation_has_zero_de_and_the_perturbation_sag(
) {
    for (variant, omega_b) in [("scene.toml", 12.0), ("stiff.toml", 60.0)] {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("examples/arm3d")
            .join(variant);
        let m = MechanismModel::from_scene(&Scene::load(&path).expect("scene")).expect("model");
        // the closed loop's Kp[i] = ω_b² M̄ee0,ii(0) [N m/rad]: all DOFs modal
        let mee = {
            let mut values = m.start_values();
            let mut inst = m.new_instance();
            inst.initialize(0.0, &mut values).expect("initialize");
            [1, 2, 3].map(|i| values[vr(&m, &format!("Mee[{i},{i}]"))])
        };
        let kp = mee.map(|x| omega_b * omega_b * x);
        let (dp, tp) = arm_start(&m, &[("fidelity", 2.0)]);
        let ami = |correction: f64| {
            arm_start(
                &m,
                &[
                    ("fidelity", 3.0),
                    ("modes", 4.0),
                    ("modeCorrection", correction),
                    ("Kp[1]", kp[0]),
                    ("Kp[2]", kp[1]),
                    ("Kp[3]", kp[2]),
                ],
            )
        };
        let ((de_exc, tip_exc), (de_mdm, tip_mdm)) = (ami(3.0), ami(1.0));
        let sag = tp.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let err = |t: &[f64; 3]| (0..3).fold(0.0f64, |a, c| a.max((t[c] - tp[c]).abs()));
        let (e_exc, e_mdm) = (err(&tip_exc), err(&tip_mdm));
        println!(
            "{variant}: δe(0) pert {dp:?}, AMI-4 excitation {de_exc:?}, MDM {de_mdm:?} rad; tip sag pert {tp:?} m, \
             AMI-4 excitation − pert {e_exc:.3e} m, MDM − pert {e_mdm:.3e} m"
        );
        assert_eq!(
            dp, [0.0; 3],
            "{variant}: the perturbation's joints are held"
        );
        assert!(sag > 1e-5, "{variant}: the links sag under gravity");
        for c in 0..3 {
            assert!(
                de_exc[c].abs() <= 1e-15,
                "{variant}: AMI-4 δe(0) {de_exc:?}"
            );
        }
        assert!(
            e_exc <= 0.01 * sag,
            "{variant}: AMI-4 excitation sag error {e_exc:e} of {sag:e}"
        );
        assert!(
            e_mdm >= 0.5 * sag,
            "{variant}: MDM-4 sag error {e_mdm:e} of {sag:e}"
        );
    }
}
