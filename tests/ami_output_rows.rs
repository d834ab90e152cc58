//! The AMI step forms only the output rows from the modal state through the
//! precomputed output map (`flexplant::mechanism::ami::OutputMap`); this
//! checks them against the full reconstruction of δq, δq̇, δq̈ (MDM or MAM)
//! followed by the perturbation fidelity's output formula, at every
//! communication point of the example's closed loop (1 ms steps on the 5 ms
//! grid: most points lie between grid times).

use std::sync::Arc;

use flexplant::ami::Correction;
use flexplant::cli::perturbation::{prepare, RunOptions};
use flexplant::control::{DecoupledPid, PidGains};
use flexplant::mechanism::ami::{AmiCore, AmiKey, AmiShared};
use flexplant::perturbation::solver::Outputs;
use flexplant::perturbation::Settings;
use flexplant::scene::Scene;

/// Max |fast − full| / max(|full|) per output column over a 1.5 s closed
/// loop, and the number of steps.
fn run(modes: usize, correction: Correction) -> (Vec<(String, f64, f64)>, usize) {
    let s =
        Scene::load(std::path::Path::new("examples/two_link_planar/scene.toml")).expect("scene");
    let settings = Settings::from_scene(&s).expect("settings");
    let ms = flexplant::engine::scene::load(&s, &Default::default()).expect("scene");
    let opts = RunOptions::from_scene(&ms, &settings);
    let pert = prepare(&ms, &opts).expect("tables");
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
        pid.update(&fast.de, &mee, &mut du);
        core.set_inputs(&du, &sigma);
        core.step(k as f64 * h, h, h)
            .unwrap_or_else(|e| panic!("step {k}: {e:?}"));
    }
    (worst, steps)
}

fn check(modes: usize, correction: Correction) {
    let (worst, steps) = run(modes, correction);
    assert_eq!(steps, 1500);
    for (name, diff, scale) in &worst {
        assert!(
            *diff <= 1e-12 * scale,
            "{correction:?} n = {modes}, {name}: |fast - full| = {diff:e} against max |full| = {scale:e}"
        );
    }
    // the closed loop moves the joints: a comparison of zeros would prove nothing
    let de = worst.iter().find(|w| w.0 == "de[0]").expect("de[0]");
    assert!(de.2 > 1e-7, "de[0] stays {:e}", de.2);
}

#[test]
fn ami_mam_output_rows_equal_the_full_reconstruction_along_the_closed_loop() {
    check(4, Correction::Acceleration);
}

#[test]
fn ami_mdm_output_rows_equal_the_full_reconstruction_along_the_closed_loop() {
    check(2, Correction::Displacement);
}
