//! AMI on a system with analytic time-varying modes: M = I,
//! K(t) = R(θ(t)) diag(k1, k2) R(θ(t))ᵀ, so Φ(t) = R(θ(t)) and
//! Φ̇ = θ̇ R'(θ), Φ̈ = θ̈ R'(θ) − θ̇² R(θ) exactly.

mod ami_support;

use std::f64::consts::PI;
use std::sync::Arc;

use ami_support::*;
use flexplant::ami::{AmiTables, Correction};
use flexplant::integrator::GenAlphaParams;

/// Rotation time T [s]; θ goes smoothly from 0.3 to 0.3 + π/2 (θ̇ = 0 at
/// both ends).
const T: f64 = 10.0;
/// Stiffnesses [N/m] (unit masses: ω1 = 2, ω2 = 20 rad/s).
const K1: f64 = 4.0;
const K2: f64 = 400.0;

fn theta(t: f64) -> (f64, f64, f64) {
    let a = PI / 2.0;
    let w = 2.0 * PI / T;
    (
        0.3 + a * (t / T - (w * t).sin() / (2.0 * PI)),
        a * (1.0 - (w * t).cos()) / T,
        a * w * (w * t).sin() / T,
    )
}

fn rot(th: f64) -> [f64; 4] {
    [th.cos(), -th.sin(), th.sin(), th.cos()]
}

/// Tables on a uniform grid of `nt` points over [0, T], light Rayleigh-free
/// damping C = 0.02 I; load r(t) = (1, 1)·(1 − cos 1.5t) N.
fn rotating(nt: usize) -> Arc<AmiTables> {
    let t = grid(T, nt);
    let data = tables(
        &t,
        2,
        |tk| {
            let r = rot(theta(tk).0);
            let d = [K1, 0.0, 0.0, K2];
            let k = matmul(&matmul(&r, &d, 2, 2, 2), &transpose(&r, 2, 2), 2, 2, 2);
            (vec![1.0, 0.0, 0.0, 1.0], vec![0.02, 0.0, 0.0, 0.02], k)
        },
        &[0.0, 0.0],
    );
    let mut tab = AmiTables::all_modal(Arc::new(data));
    tab.load = Some(Arc::new(|t: f64, r: &mut [f64]| {
        let f = 1.0 - (1.5 * t).cos();
        r[0] = f;
        r[1] = f;
    }));
    Arc::new(tab)
}

/// Max over grid and entries of |tracked − analytic| for Φ, Φ̇, Φ̈ (each mode
/// compared with the sign it has at t0).
fn derivative_errors(nt: usize) -> [f64; 3] {
    let tab = rotating(nt);
    let analysis = tab.analyse().unwrap();
    assert!(analysis.events.is_empty(), "{:?}", analysis.events);
    // (a modal analysis holds Φ only; its derivatives, every column)
    let track = analysis.leading(analysis.size()).unwrap();
    let p0 = track.phi_at(0);
    let sign = [p0[0].signum(), p0[3].signum()];
    let mut err = [0.0f64; 3];
    for (k, &tk) in track.t.iter().enumerate() {
        let (th, thd, thdd) = theta(tk);
        let r = rot(th);
        let dr = [-th.sin(), -th.cos(), th.cos(), -th.sin()];
        for i in 0..2 {
            for (j, &s) in sign.iter().enumerate() {
                let e = i * 2 + j;
                let exact = [
                    s * r[e],
                    s * thd * dr[e],
                    s * (thdd * dr[e] - thd * thd * r[e]),
                ];
                let got = [
                    track.phi_at(k)[e],
                    track.phid_at(k)[e],
                    track.phidd_at(k)[e],
                ];
                for q in 0..3 {
                    err[q] = err[q].max((got[q] - exact[q]).abs());
                }
            }
        }
    }
    err
}

#[test]
fn tracked_mode_derivatives_match_rotating_analytic_modes_to_second_order() {
    let coarse = derivative_errors(51);
    let fine = derivative_errors(101);
    println!(
        "grid 51: |ΔΦ| {:.2e} |ΔΦ̇| {:.2e} |ΔΦ̈| {:.2e}",
        coarse[0], coarse[1], coarse[2]
    );
    println!(
        "grid 101: |ΔΦ| {:.2e} |ΔΦ̇| {:.2e} |ΔΦ̈| {:.2e}",
        fine[0], fine[1], fine[2]
    );
    assert!(fine[0] < 1e-12, "Φ itself is exact: {}", fine[0]);
    // Φ̇: second order everywhere; Φ̈: first order at the two end points
    assert!(coarse[1] / fine[1] > 3.5, "Φ̇ order: {coarse:?} {fine:?}");
    assert!(coarse[2] / fine[2] > 1.8, "Φ̈ order: {coarse:?} {fine:?}");
    assert!(fine[1] < 1e-3 && fine[2] < 1e-2, "{fine:?}");
}

const RUN: Run = Run {
    h: 0.01,
    steps: 1000,
    max_step: 0.01,
    u: 0.0,
};

/// The smooth system's solution: the full LTV on a 4001-point grid with
/// h = 1 ms (table interpolation error ~1e-5 of the peak).
fn reference() -> Vec<Vec<f64>> {
    let tab = rotating(4001);
    let run = Run {
        h: 0.001,
        steps: 10_000,
        max_step: 0.001,
        ..RUN
    };
    run_full(&tab, GenAlphaParams::trapezoidal(), run)
}

#[test]
fn all_adaptive_modes_converge_to_the_smooth_solution_no_worse_than_the_full_tables() {
    let reference = reference();
    let mut errs = Vec::new();
    println!("grid   h      full-table error   AMI (2 modes) error");
    for (nt, h) in [(51, 0.02), (101, 0.01), (201, 0.005)] {
        let steps = (T / h).round() as usize;
        let run = Run {
            h,
            steps,
            max_step: h,
            ..RUN
        };
        // reference sampled at the same communication points
        let stride = (h / 0.001).round() as usize;
        let refs: Vec<Vec<f64>> = (1..=steps)
            .map(|j| reference[j * stride - 1].clone())
            .collect();
        let tab = rotating(nt);
        let track = tab.analyse().unwrap();
        let full = rel_error(&run_full(&tab, GenAlphaParams::trapezoidal(), run), &refs);
        let ami = rel_error(
            &run_ami(
                &tab,
                &track,
                config(2, Correction::Displacement, false),
                run,
                false,
            ),
            &refs,
        );
        println!("{nt:4} {h:6} {full:12.3e} {ami:18.3e}");
        assert!(
            ami <= 1.5 * full,
            "grid {nt}: AMI {ami} vs full tables {full}"
        );
        errs.push(ami);
    }
    assert!(errs[2] < 2e-3, "{errs:?}");
    assert!(
        errs[0] / errs[1] > 3.0 && errs[1] / errs[2] > 3.0,
        "second-order convergence: {errs:?}"
    );
}

#[test]
fn frozen_modes_are_measurably_worse_than_adaptive_ones() {
    let tab = rotating(201);
    let track = tab.analyse().unwrap();
    let full = run_full(&tab, GenAlphaParams::trapezoidal(), RUN);
    for corr in [Correction::Displacement, Correction::Acceleration] {
        let adaptive = rel_error(
            &run_ami(&tab, &track, config(1, corr, false), RUN, false),
            &full,
        );
        let frozen = rel_error(
            &run_ami(&tab, &track, config(1, corr, true), RUN, false),
            &full,
        );
        println!("1 mode, {corr:?}: adaptive {adaptive:.3e}, frozen {frozen:.3e}");
        assert!(
            frozen > 10.0 * adaptive,
            "{corr:?}: frozen {frozen} vs adaptive {adaptive}"
        );
    }
    // with both modes the frozen basis is just a constant change of
    // coordinates: exact again (to round-off)
    let frozen_all = rel_error(
        &run_ami(
            &tab,
            &track,
            config(2, Correction::Displacement, true),
            RUN,
            false,
        ),
        &full,
    );
    println!("2 frozen modes: {frozen_all:.2e}");
    assert!(frozen_all < 1e-10, "{frozen_all}");
}
