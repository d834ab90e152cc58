//! AMI on a time-invariant system: a fixed–free spring–mass chain with a
//! random SPD mass coupling and Rayleigh damping, loaded at the tip.
//! Reference: the full LTV integrated by the same generalised-α stepper.

mod ami_support;

use std::sync::Arc;

use ami_support::*;
use flexplant::ami::{AmiTables, Correction};
use flexplant::integrator::GenAlphaParams;

const N: usize = 8;

/// Chain: K tridiagonal (k_i = 100·(1 + i/N) N/m), M = I + 0.05·(random
/// SPD), C = 0.01 M + 0.001 K; load r(t) = e_tip·(1 − cos Ω t) N with
/// Ω = 1 rad/s (below ω₁ ≈ 2.6 rad/s, so the high modes respond
/// quasi-statically) plus B u with B = e_0, u = 0.5 N held.
fn chain() -> Arc<AmiTables> {
    let mut rng = Rng(0x5eed_0001);
    let mut m = random_spd(&mut rng, N, 0.0);
    for v in m.iter_mut() {
        *v *= 0.05 / N as f64;
    }
    for i in 0..N {
        m[i * N + i] += 1.0;
    }
    let mut k = vec![0.0; N * N];
    for i in 0..N {
        let ki = 100.0 * (1.0 + i as f64 / N as f64);
        k[i * N + i] += ki;
        if i > 0 {
            k[(i - 1) * N + (i - 1)] += ki;
            k[i * N + i - 1] -= ki;
            k[(i - 1) * N + i] -= ki;
        }
    }
    let c: Vec<f64> = m
        .iter()
        .zip(&k)
        .map(|(a, b)| 0.01 * a + 0.001 * b)
        .collect();
    let mut b = vec![0.0; N];
    b[0] = 1.0;
    let data = Arc::new(constant_tables(N, m, c, k, &b));
    let mut tables = AmiTables::all_modal(data);
    tables.load = Some(Arc::new(|t: f64, r: &mut [f64]| {
        r.fill(0.0);
        r[N - 1] = 1.0 - t.cos();
    }));
    Arc::new(tables)
}

const RUN: Run = Run {
    h: 0.01,
    steps: 1000,
    max_step: 0.01,
    u: 0.5,
};

#[test]
fn all_modes_reproduce_full_integration_to_roundoff() {
    let tables = chain();
    let track = tables.analyse().unwrap();
    assert_eq!(track.t.len(), 1, "constant tables: one modal analysis");
    let full = run_full(&tables, GenAlphaParams::trapezoidal(), RUN);
    for corr in [Correction::Displacement, Correction::Acceleration] {
        let ami = run_ami(&tables, &track, config(N, corr, false), RUN, false);
        let e = rel_error(&ami, &full);
        println!("all {N} modes, {corr:?}: relative error {e:.2e}");
        assert!(e < 1e-10, "{corr:?}: {e}");
    }
}

#[test]
fn mode_acceleration_beats_mode_displacement_and_error_falls_with_modes() {
    let tables = chain();
    let track = tables.analyse().unwrap();
    let full = run_full(&tables, GenAlphaParams::trapezoidal(), RUN);
    let mut prev_mam = f64::INFINITY;
    let mut first = (0.0, 0.0);
    println!("modes   MDM error   MAM error");
    for n in 1..N {
        let mdm = rel_error(
            &run_ami(
                &tables,
                &track,
                config(n, Correction::Displacement, false),
                RUN,
                false,
            ),
            &full,
        );
        let mam = rel_error(
            &run_ami(
                &tables,
                &track,
                config(n, Correction::Acceleration, false),
                RUN,
                false,
            ),
            &full,
        );
        println!("{n:5} {mdm:11.3e} {mam:11.3e}");
        if n == 1 {
            first = (mdm, mam);
        }
        assert!(mam < mdm, "n = {n}: MAM {mam} not below MDM {mdm}");
        assert!(
            mam <= prev_mam,
            "n = {n}: MAM error {mam} rose from {prev_mam}"
        );
        prev_mam = mam;
    }
    assert!(
        prev_mam < 0.01 * first.1,
        "MAM error fell only from {} to {prev_mam}",
        first.1
    );
}

#[test]
fn mode_acceleration_equals_static_correction_when_time_invariant() {
    // Rayleigh damping keeps the modes decoupled, so the two forms coincide.
    let tables = chain();
    let track = tables.analyse().unwrap();
    for n in [2, 5] {
        let mam = run_ami(
            &tables,
            &track,
            config(n, Correction::Acceleration, false),
            Run { steps: 300, ..RUN },
            false,
        );
        let stat = run_ami(
            &tables,
            &track,
            config(n, Correction::Acceleration, false),
            Run { steps: 300, ..RUN },
            true,
        );
        let mdm = run_ami(
            &tables,
            &track,
            config(n, Correction::Displacement, false),
            Run { steps: 300, ..RUN },
            false,
        );
        let e = rel_error(&mam, &stat);
        println!(
            "n = {n}: |MAM − static correction| / max = {e:.2e}, MDM differs by {:.2e}",
            rel_error(&mdm, &stat)
        );
        assert!(e < 1e-10, "n = {n}: {e}");
        assert!(
            rel_error(&mdm, &stat) > 1e-4,
            "the comparison must be able to fail"
        );
    }
}
