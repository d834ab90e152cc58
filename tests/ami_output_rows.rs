//! The AMI step forms only the output rows from the modal state through the
//! precomputed output map (`flexplant::mechanism::ami::OutputMap`); this
//! checks them against the full reconstruction of δq, δq̇, δq̈ (MDM or MAM)
//! followed by the perturbation fidelity's output formula, at every
//! communication point of the example's closed loop (1 ms steps on the 5 ms
//! grid: most points lie between grid times).

use std::sync::Arc;

use flexplant::ami::Correction;
use flexplant::control::{DecoupledPid, PidGains};
use flexplant::mechanism::ami::{AmiCore, AmiKey, AmiShared};
use flexplant::perturbation::solver::Outputs;

mod example_support;

/// Max |fast − full| / max(|full|) per output column over a 1.5 s closed
/// loop, and the number of steps.
fn run(example: &str, modes: usize, correction: Correction) -> (Vec<(String, f64, f64)>, usize) {
    let (opts, pert) = example_support::perturbation(example);
    let key = AmiKey {
        stiffening: opts.config.stiffening,
        kp: opts.config.kp.clone(),
        internal_excitation: true,
        grid: opts.grid,
        t0: 0.0,
        t_last: pert.tab.t_last(),
    };
    let shared = Arc::new(AmiShared::build(&pert, key).expect("ami"));
    let m = shared.tables.data.m;
    let mut core = AmiCore::new(pert, shared, modes, correction, false).expect("core");
    let n = core.pert.tab.n;
    let act = core.pert.lin.mech.actuated_joints().to_vec();
    let na = act.len();
    let m0 = core.pert.tab.m.at(0);
    let mee: Vec<f64> = act
        .iter()
        .flat_map(|&a| act.iter().map(move |&b| m0[a * n + b]))
        .collect();
    let nj = core.pert.lin.nominal.joints.len();
    let np = (core.pert.output_row_count() - nj) / 3 - 1;
    let (mut fast, mut full) = (Outputs::new(nj, np, 0), Outputs::new(nj, np, 0));
    let h = 1e-3;
    let mut pid = DecoupledPid::new(na, PidGains::from_bandwidth(12.0, 0.8), h);
    let sigma = vec![0.0; m - na];
    let mut du = vec![0.0; na];
    let columns = |o: &Outputs| -> Vec<(String, f64)> {
        let mut c = Vec::new();
        for j in 0..nj {
            c.push((format!("de[{j}]"), o.de[j]));
            c.push((format!("dtau[{j}]"), o.dtau[j]));
            c.push((format!("e[{j}]"), o.e[j]));
            c.push((format!("tau[{j}]"), o.tau[j]));
        }
        for (k, p) in o.points.iter().enumerate() {
            for (f, v) in ["x", "y", "z"].iter().zip(p.r) {
                c.push((format!("point {k} {f}"), v));
            }
            for (f, v) in ["dx", "dy", "dz"].iter().zip(p.dr) {
                c.push((format!("point {k} {f}"), v));
            }
            c.push((format!("point {k} v"), p.v));
        }
        c
    };
    let mut worst: Vec<(String, f64, f64)> = Vec::new();
    let steps = 1500;
    for k in 0..=steps {
        core.sample(&mut fast);
        core.sample_full(&mut full).expect("full reconstruction");
        let (a, b) = (columns(&fast), columns(&full));
        if worst.is_empty() {
            worst = b.iter().map(|(name, _)| (name.clone(), 0.0, 0.0)).collect();
        }
        for ((w, (_, fa)), (_, fu)) in worst.iter_mut().zip(&a).zip(&b) {
            w.1 = w.1.max((fa - fu).abs());
            w.2 = w.2.max(fu.abs());
        }
        if k == steps {
            break;
        }
        if na > 0 {
            pid.update(&fast.de, &mee, &mut du);
        }
        core.set_inputs(&du, &sigma);
        core.step(k as f64 * h, h, h)
            .unwrap_or_else(|e| panic!("step {k}: {e:?}"));
    }
    (worst, steps)
}

/// The planar two-link closed loop (actuated joints: rows of δq only).
const TWO_LINK: &str = "two_link_planar";
/// The spin-up beam (a prescribed joint: its δτ row reads δq, δq̇ and δq̈,
/// so the map's ż and z̈ columns are used).
const ONE_LINK: &str = "one_link";

/// `moving`: an output the run must move (a comparison of zeros would
/// prove nothing).
fn check(example: &str, modes: usize, correction: Correction, moving: &str) {
    let (worst, steps) = run(example, modes, correction);
    assert_eq!(steps, 1500);
    for (name, diff, scale) in &worst {
        assert!(
            *diff <= 1e-12 * scale,
            "{correction:?} n = {modes}, {name}: |fast - full| = {diff:e} against max |full| = {scale:e}"
        );
    }
    let w = worst.iter().find(|w| w.0 == moving).expect("the output");
    assert!(w.2 > 1e-7, "{moving} stays {:e}", w.2);
}

#[test]
fn ami_mam_output_rows_equal_the_full_reconstruction_along_the_closed_loop() {
    check(TWO_LINK, 4, Correction::Acceleration, "de[0]");
}

#[test]
fn ami_mdm_output_rows_equal_the_full_reconstruction_along_the_closed_loop() {
    check(TWO_LINK, 2, Correction::Displacement, "de[0]");
}

#[test]
fn ami_excitation_correction_output_rows_equal_the_full_reconstruction_along_the_closed_loop() {
    check(TWO_LINK, 4, Correction::Excitation, "de[0]");
}

#[test]
fn output_rows_that_read_the_rates_equal_the_full_reconstruction_for_a_prescribed_joint() {
    for correction in [
        Correction::Acceleration,
        Correction::Excitation,
        Correction::Displacement,
    ] {
        check(ONE_LINK, 3, correction, "dtau[0]");
    }
}
