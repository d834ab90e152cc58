//! Full versus reduced on a realistic size: 30 DOFs, random SPD mass
//! matrix, time-varying stiffness with a spread spectrum, light damping,
//! slowly varying load. Reference: the full LTV on the same tables.

mod ami_support;

use std::f64::consts::PI;
use std::sync::Arc;

use ami_support::*;
use flexplant::ami::{AmiTables, Correction, TrackEventKind};
use flexplant::integrator::GenAlphaParams;

const N: usize = 30;
const T: f64 = 4.0;

/// M = I + A Aᵀ/(4N) (random A); K(t) = M Ψ (Λ + s(t) B) Ψᵀ M with Ψ the
/// M-orthonormal modes of a random SPD matrix, Λ = diag((2 + 3i)²) [rad²/s²]
/// and B symmetric random with |B_ij| ≤ 0.03 ω_i ω_j, s(t) = sin²(πt/T);
/// C = 0.05 M + 0.001 K. With `joints` the DOFs 0 and 1 get zero stiffness
/// (free joints, singular K) and stay physical. Load
/// r(t) = p (1 − cos t) with a random p, plus u = 1 on DOF 0.
fn system(nt: usize, joints: bool) -> Arc<AmiTables> {
    let mut rng = Rng(0x0030_d0f5);
    let mut m = random_spd(&mut rng, N, 0.0);
    for v in m.iter_mut() {
        *v /= 4.0 * N as f64;
    }
    for i in 0..N {
        m[i * N + i] += 1.0;
    }
    let kref = random_spd(&mut rng, N, 1.0);
    let (_, psi) = flexplant::ami::modal::symmetric_modes(&kref, &m, N).unwrap();
    let omega: Vec<f64> = (0..N).map(|i| 2.0 + 3.0 * i as f64).collect();
    let mut b = vec![0.0; N * N];
    for i in 0..N {
        for j in 0..=i {
            let v = 0.03 * rng.next() * omega[i] * omega[j];
            b[i * N + j] = v;
            b[j * N + i] = v;
        }
    }
    let p: Vec<f64> = (0..N).map(|_| 20.0 * rng.next()).collect();
    let mp = matmul(&m, &psi, N, N, N);
    let mpt = transpose(&mp, N, N);
    let mm = m.clone();
    let data = tables(
        &grid(T, nt),
        N,
        move |tk| {
            let s = (PI * tk / T).sin().powi(2);
            let mut lam = b.clone();
            for v in lam.iter_mut() {
                *v *= s;
            }
            for i in 0..N {
                lam[i * N + i] += omega[i] * omega[i];
            }
            let mut k = matmul(&matmul(&mp, &lam, N, N, N), &mpt, N, N, N);
            if joints {
                for i in 0..N {
                    for j in 0..2 {
                        k[i * N + j] = 0.0;
                        k[j * N + i] = 0.0;
                    }
                }
            }
            let c: Vec<f64> = mm
                .iter()
                .zip(&k)
                .map(|(a, b)| 0.05 * a + 0.001 * b)
                .collect();
            (mm.clone(), c, k)
        },
        &{
            let mut e0 = vec![0.0; N];
            e0[0] = 1.0;
            e0
        },
    );
    let mut tab = AmiTables::all_modal(Arc::new(data));
    if joints {
        tab.modal = (2..N).collect();
    }
    tab.load = Some(Arc::new(move |t: f64, r: &mut [f64]| {
        let f = 1.0 - t.cos();
        for (ri, pi) in r.iter_mut().zip(&p) {
            *ri = pi * f;
        }
    }));
    Arc::new(tab)
}

const RUN: Run = Run {
    h: 0.005,
    steps: 800,
    max_step: 0.005,
    u: 1.0,
};

/// (modes, MDM error, MAM error) relative to the full solution, measured on
/// the modal DOFs.
fn errors_vs_modes(joints: bool, counts: &[usize]) -> Vec<(usize, f64, f64)> {
    let tab = system(201, joints);
    let track = tab.analyse().unwrap();
    println!("tracking events: {:?}", track.events);
    assert!(
        track
            .events
            .iter()
            .all(|e| e.kind != TrackEventKind::LowMac),
        "the grid must follow every mode: {:?}",
        track.events
    );
    let full = run_full(&tab, GenAlphaParams::trapezoidal(), RUN);
    counts
        .iter()
        .map(|&n| {
            // errors on the modal (flexible) DOFs: free joints drift
            let mdm = rel_error_on(
                &run_ami(
                    &tab,
                    &track,
                    config(n, Correction::Displacement, false),
                    RUN,
                    false,
                ),
                &full,
                &tab.modal,
            );
            let mam = rel_error_on(
                &run_ami(
                    &tab,
                    &track,
                    config(n, Correction::Acceleration, false),
                    RUN,
                    false,
                ),
                &full,
                &tab.modal,
            );
            println!("{n:3} modes: MDM {mdm:.3e}  MAM {mam:.3e}");
            (n, mdm, mam)
        })
        .collect()
}

fn check_falls(errs: &[(usize, f64, f64)], all_tol: f64) {
    for w in errs.windows(2) {
        assert!(w[1].1 < w[0].1, "MDM error did not fall: {w:?}");
        assert!(w[1].2 < w[0].2, "MAM error did not fall: {w:?}");
    }
    for &(n, mdm, mam) in &errs[..errs.len() - 1] {
        assert!(mam < mdm, "{n} modes: MAM {mam} not below MDM {mdm}");
    }
    let (_, mdm_all, mam_all) = errs[errs.len() - 1];
    assert!(
        mdm_all < all_tol && mam_all < all_tol,
        "all modes: {mdm_all} {mam_all}"
    );
}

#[test]
fn thirty_dofs_error_falls_with_modes_and_all_modes_match_full() {
    let errs = errors_vs_modes(false, &[2, 5, 10, 20, N]);
    check_falls(&errs, 2e-3);
}

#[test]
fn free_joints_kept_physical_error_falls_and_mam_works_on_the_flexible_partition() {
    let errs = errors_vs_modes(true, &[2, 5, 10, 20, N - 2]);
    check_falls(&errs, 2e-3);
}
