//! Full versus reduced on a realistic size: 30 DOFs, random SPD mass
//! matrix, time-varying stiffness with a spread spectrum, light damping,
//! slowly varying load. Reference: the full LTV on the same tables.

mod ami_support;

use std::sync::Arc;

use ami_support::*;
use flexplant::ami::{AmiTables, Correction, TrackEventKind};
use flexplant::integrator::GenAlphaParams;

const N: usize = 30;
const T: f64 = 4.0;

fn system(nt: usize, joints: bool) -> Arc<AmiTables> {
    random_system(N, T, nt, joints)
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
