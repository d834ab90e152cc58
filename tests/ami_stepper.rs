//! The plant-like AMI stepper: sub-stepping, save/restore, bad input and
//! divergence handling.

mod ami_support;

use std::sync::Arc;

use ami_support::*;
use flexplant::ami::{AmiIntegrator, AmiTables, Correction};
use flexplant::plant::StepError;

/// 3 DOFs, M = I, K(t) = diag(4, 9, 100)·(1 + 0.2 t) plus a coupling,
/// C = 0.01 K, B = e_0; optional load that turns NaN after `nan_after` s.
fn small(nan_after: f64) -> Arc<AmiTables> {
    let data = tables(
        &grid(2.0, 41),
        3,
        |t| {
            let s = 1.0 + 0.2 * t;
            let k = vec![4.0 * s, 0.5, 0.0, 0.5, 9.0 * s, 1.0, 0.0, 1.0, 100.0 * s];
            let c = k.iter().map(|v| 0.01 * v).collect();
            (vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], c, k)
        },
        &[1.0, 0.0, 0.0],
    );
    let mut tab = AmiTables::all_modal(Arc::new(data));
    tab.load = Some(Arc::new(move |t: f64, r: &mut [f64]| {
        r.fill(0.0);
        r[2] = if t > nan_after { f64::NAN } else { t.sin() };
    }));
    Arc::new(tab)
}

fn integrator(tab: &Arc<AmiTables>) -> AmiIntegrator {
    let track = tab.analyse().unwrap();
    let mut ami = AmiIntegrator::new(
        tab.clone(),
        &track,
        config(2, Correction::Acceleration, false),
    )
    .unwrap();
    ami.initialize(0.0, &[1.0]).unwrap();
    ami
}

#[test]
fn save_restore_continues_bit_identically() {
    let tab = small(f64::INFINITY);
    let mut ami = integrator(&tab);
    for j in 0..20 {
        ami.step(j as f64 * 0.02, 0.02, 0.005, &[1.0]).unwrap();
    }
    let mut saved = Vec::new();
    ami.save_state(&mut saved);
    let run = |ami: &mut AmiIntegrator| -> Vec<u64> {
        let mut out = Vec::new();
        let mut dq = [0.0; 3];
        for j in 20..40 {
            ami.step(j as f64 * 0.02, 0.02, 0.005, &[1.0]).unwrap();
            ami.delta_q(&mut dq).unwrap();
            out.extend(dq.iter().map(|v| v.to_bits()));
        }
        out
    };
    let first = run(&mut ami);
    // a fresh integrator restored from the saved state
    let mut other = integrator(&tab);
    other.restore_state(&saved).unwrap();
    assert_eq!(run(&mut other), first);
    assert!(other.restore_state(&saved[..saved.len() - 1]).is_err());
}

#[test]
fn sub_steps_equal_communication_steps_of_the_same_size() {
    let tab = small(f64::INFINITY);
    let mut a = integrator(&tab);
    let mut b = integrator(&tab);
    // one communication step of 0.1 s in 4 sub-steps vs four of 0.025 s
    a.step(0.0, 0.1, 0.03, &[1.0]).unwrap();
    for j in 0..4 {
        b.step(j as f64 * 0.025, 0.025, 0.03, &[1.0]).unwrap();
    }
    assert_eq!(a.time(), 0.1);
    let (mut qa, mut qb) = ([0.0; 3], [0.0; 3]);
    a.delta_q(&mut qa).unwrap();
    b.delta_q(&mut qb).unwrap();
    let scale = qa.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(scale > 1e-4);
    for (x, y) in qa.iter().zip(&qb) {
        assert!((x - y).abs() < 1e-12 * scale, "{qa:?} {qb:?}");
    }
}

#[test]
fn non_finite_input_is_rejected_without_integrating() {
    let tab = small(f64::INFINITY);
    let mut ami = integrator(&tab);
    let mut before = Vec::new();
    ami.save_state(&mut before);
    for (u, h) in [(f64::NAN, 0.01), (1.0, 0.0), (1.0, f64::INFINITY)] {
        match ami.step(0.0, h, 0.005, &[u]) {
            Err(StepError::Input(_)) => {}
            other => panic!("u = {u}, h = {h}: {other:?}"),
        }
    }
    let mut after = Vec::new();
    ami.save_state(&mut after);
    assert_eq!(before, after);
}

#[test]
fn non_finite_state_rolls_back_to_the_last_good_sub_step() {
    let tab = small(0.0525);
    let mut ami = integrator(&tab);
    ami.step(0.0, 0.05, 0.01, &[1.0]).unwrap();
    match ami.step(0.05, 0.05, 0.01, &[1.0]) {
        Err(StepError::Diverged { time, .. }) => {
            assert!((time - 0.05).abs() < 1e-15, "last good time {time}")
        }
        other => panic!("{other:?}"),
    }
    assert!((ami.time() - 0.05).abs() < 1e-15);
    assert!(ami.state().is_finite());
}

#[test]
fn precomputed_mode_acceleration_equals_the_direct_formula_on_the_grid() {
    // grid step 0.05 s; communication step 0.025 s alternates grid points
    // and mid-points
    let tab = small(f64::INFINITY);
    let mut ami = integrator(&tab);
    let (mut op, mut direct) = ([0.0; 3], [0.0; 3]);
    let (mut on_grid, mut between) = (0.0f64, 0.0f64);
    let mut scale = 0.0f64;
    for j in 0..60 {
        ami.step(j as f64 * 0.025, 0.025, 0.005, &[1.0]).unwrap();
        ami.delta_q(&mut op).unwrap();
        ami.delta_q_mam(&mut direct).unwrap();
        let diff = op
            .iter()
            .zip(&direct)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        scale = direct.iter().fold(scale, |m, v| m.max(v.abs()));
        if j % 2 == 1 {
            on_grid = on_grid.max(diff);
        } else {
            between = between.max(diff);
        }
    }
    println!(
        "|operator − direct|: on grid {on_grid:.2e}, between {between:.2e}, scale {scale:.2e}"
    );
    assert!(on_grid < 1e-12 * scale, "{on_grid}");
    assert!(between < 1e-3 * scale, "{between}");
}
