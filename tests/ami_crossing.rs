//! Mode tracking through an eigenvalue crossing and through veering.

mod ami_support;

use std::sync::Arc;

use ami_support::*;
use flexplant::ami::{AmiTables, TrackEventKind};

/// 3 DOFs, constant random SPD M, constant M-orthonormal shapes Ψ and
/// K(t) = M Ψ diag(1 + t, 2 − t, 5) Ψᵀ M: modes 0 and 1 cross at t = 0.5
/// with unchanged shapes. Grid step 0.03 (no grid point on the crossing).
fn crossing() -> (Arc<AmiTables>, Vec<f64>, Vec<f64>) {
    let n = 3;
    let mut rng = Rng(0xc055);
    let m = random_spd(&mut rng, n, 1.0);
    let kref = random_spd(&mut rng, n, 1.0);
    let psi = reference_modes(&kref, &m, n);
    let t: Vec<f64> = (0..34).map(|k| 0.03 * k as f64).collect();
    let mm = m.clone();
    let ps = psi.clone();
    let data = tables(
        &t,
        n,
        move |tk| {
            let lam = [1.0 + tk, 0.0, 0.0, 0.0, 2.0 - tk, 0.0, 0.0, 0.0, 5.0];
            let mp = matmul(&mm, &ps, n, n, n);
            let k = matmul(&matmul(&mp, &lam, n, n, n), &transpose(&mp, n, n), n, n, n);
            (mm.clone(), vec![0.0; n * n], k)
        },
        &[0.0; 3],
    );
    (Arc::new(AmiTables::all_modal(Arc::new(data))), psi, m)
}

#[test]
fn tracking_keeps_mode_identity_through_a_crossing_and_reports_it() {
    let (tab, psi, m) = crossing();
    let n = 3;
    // (a modal analysis holds Φ only: its derivatives, every column)
    let track = tab.analyse().unwrap().leading(n).unwrap();
    for (k, &tk) in track.t.iter().enumerate() {
        let om = track.omega2_at(k);
        assert!(
            (om[0] - (1.0 + tk)).abs() < 1e-9,
            "t = {tk}: ω0² = {}",
            om[0]
        );
        assert!(
            (om[1] - (2.0 - tk)).abs() < 1e-9,
            "t = {tk}: ω1² = {}",
            om[1]
        );
        // tracked shape j is ±ψ_j, with the sign of t0, and Φ̇ ≈ 0
        let phi = track.phi_at(k);
        for j in 0..2 {
            let mac: f64 = (0..n)
                .map(|a| {
                    phi[a * n + j] * (0..n).map(|b| m[a * n + b] * psi[b * n + j]).sum::<f64>()
                })
                .sum();
            let mac0: f64 = (0..n)
                .map(|a| {
                    track.phi_at(0)[a * n + j]
                        * (0..n).map(|b| m[a * n + b] * psi[b * n + j]).sum::<f64>()
                })
                .sum();
            assert!(
                (mac - mac0).abs() < 1e-9 && mac.abs() > 1.0 - 1e-9,
                "t = {tk}, mode {j}: {mac}"
            );
        }
        let phid = track.phid_at(k).iter().fold(0.0f64, |a, v| a.max(v.abs()));
        assert!(phid < 1e-6, "t = {tk}: |Φ̇| = {phid}");
    }
    let crossings: Vec<_> = track
        .events
        .iter()
        .filter(|e| e.kind == TrackEventKind::Crossing)
        .collect();
    println!("events: {:?}", track.events);
    assert_eq!(crossings.len(), 1, "{:?}", track.events);
    let c = crossings[0];
    assert_eq!(c.modes, (0, 1));
    assert!((c.time - 0.51).abs() < 1e-12 && c.mac > 0.999, "{c:?}");
}

/// K(t) = [[1 + t, c], [c, 2 − t]], M = I, c = 0.01: the eigenvalues veer
/// (closest approach 2c at t = 0.5) while the shapes turn by 90° within
/// |t − 0.5| ≲ 0.02.
fn veering(dt: f64) -> Arc<AmiTables> {
    let nt = (1.0 / dt).round() as usize + 1;
    let t = grid(1.0, nt);
    let data = tables(
        &t,
        2,
        |tk| {
            (
                vec![1.0, 0.0, 0.0, 1.0],
                vec![0.0; 4],
                vec![1.0 + tk, 0.01, 0.01, 2.0 - tk],
            )
        },
        &[0.0; 2],
    );
    Arc::new(AmiTables::all_modal(Arc::new(data)))
}

#[test]
fn veering_is_followed_on_a_fine_grid_and_reported_on_a_coarse_one() {
    let fine = veering(1e-3).analyse().unwrap();
    println!("fine grid events: {:?}", fine.events);
    assert!(
        fine.events
            .iter()
            .all(|e| e.kind != TrackEventKind::Crossing),
        "{:?}",
        fine.events
    );
    // the lower mode turned from ≈ e1 to ≈ e2 along the branch
    let last = fine.t.len() - 1;
    assert!(fine.phi_at(0)[0].abs() > 0.99 && fine.phi_at(last)[2].abs() > 0.99);
    assert!(fine.omega2_at(last)[0] < fine.omega2_at(last)[1]);
    let coarse = veering(0.05).analyse().unwrap();
    println!("coarse grid events: {:?}", coarse.events);
    assert!(
        coarse
            .events
            .iter()
            .any(|e| (e.time - 0.5).abs() <= 0.05 && e.mac < 0.9),
        "{:?}",
        coarse.events
    );
}
