//! Benchmark (not a test): CPU time of stepping one mechanism FMU plant over
//! its default experiment in every fidelity — nonlinear, perturbation, and
//! AMI with 1–6 modes (MDM and MAM) — as ratios to the perturbation run,
//! measured in one run (minimum of 3 repetitions each; initialisation, i.e.
//! nominal motion, tables and modal analysis, is not timed). Runs with
//! `exactNominalOutputs = false` (Mee/u0 from the tables, the plant's own
//! cost); the last rows repeat perturbation and AMI-4 with the exact
//! per-step inverse dynamics of those outputs.
//!
//! `cargo run --release --example bench_fidelities [SCENE] [--kp K1,K2,..] [--closed-loop]`
//! (default: examples/two_link_planar/scene.toml, open loop δu = 0;
//! `--closed-loop`: the decoupled PID of the example, ω_b = 12 rad/s, ζ = 0.8,
//! [`flexplant::control::DecoupledPid`], in the timed loop: δu jumps at every
//! communication point, so every fidelity also re-solves its accelerations).
use std::path::PathBuf;
use std::time::Instant;

use flexplant::control::{DecoupledPid, PidGains};
use flexplant::perturbation::plant::MechanismModel;
use flexplant::plant::{NoLog, PlantModel};
use flexplant::scene::Scene;

fn main() {
    let mut args = std::env::args().skip(1);
    let mut scene = PathBuf::from("examples/two_link_planar/scene.toml");
    let mut kp: Vec<f64> = Vec::new();
    let mut closed = false;
    while let Some(a) = args.next() {
        if a == "--closed-loop" {
            closed = true;
        } else if a == "--kp" {
            let v = args.next().expect("--kp K1,K2,..");
            kp = v.split(',').map(|x| x.parse().expect("a gain")).collect();
        } else {
            scene = PathBuf::from(a);
        }
    }
    let s = Scene::load(&scene).unwrap_or_else(|e| panic!("{e}"));
    let m = MechanismModel::from_scene(&s).unwrap_or_else(|e| panic!("{e}"));
    let d = m.description();
    let exp = d.default_experiment;
    let h = exp.step_size.unwrap_or(0.01);
    let steps = ((exp.stop_time - exp.start_time) / h).round() as usize;
    let vr = |name: &str| d.value_reference(name);
    let na = kp.len().max(
        (1..)
            .take_while(|i| vr(&format!("du[{i}]")).is_some())
            .count(),
    );
    let de_i: Vec<usize> = (1..=na).filter_map(|i| vr(&format!("de[{i}]"))).collect();
    let du_i: Vec<usize> = (1..=na).filter_map(|i| vr(&format!("du[{i}]"))).collect();
    let mee_i: Vec<usize> = (1..=na)
        .flat_map(|i| (1..=na).map(move |j| (i, j)))
        .filter_map(|(i, j)| vr(&format!("Mee[{i},{j}]")))
        .collect();
    let run = |params: &[(&str, f64)]| -> Option<f64> {
        let mut best = f64::INFINITY;
        for _ in 0..3 {
            let mut values = m.start_values();
            for (n, v) in params {
                values[vr(n)?] = *v;
            }
            for (a, k) in kp.iter().enumerate() {
                values[vr(&format!("Kp[{}]", a + 1))?] = *k;
            }
            if !params.iter().any(|(n, _)| *n == "exactNominalOutputs") {
                values[vr("exactNominalOutputs")?] = 0.0;
            }
            let mut inst = m.instantiate();
            inst.initialize(exp.start_time, &mut values).ok()?;
            let mut pid = DecoupledPid::new(na, PidGains::from_bandwidth(12.0, 0.8), h);
            let (mut de, mut mee, mut du) = (vec![0.0; na], vec![0.0; na * na], vec![0.0; na]);
            let start = Instant::now();
            for k in 0..steps {
                if closed {
                    for (x, &i) in de.iter_mut().zip(&de_i) {
                        *x = values[i];
                    }
                    for (x, &i) in mee.iter_mut().zip(&mee_i) {
                        *x = values[i];
                    }
                    pid.update(&de, &mee, &mut du);
                    for (&x, &i) in du.iter().zip(&du_i) {
                        values[i] = x;
                    }
                }
                inst.do_step(exp.start_time + k as f64 * h, h, &mut values, &mut NoLog)
                    .ok()?;
            }
            best = best.min(start.elapsed().as_secs_f64());
        }
        Some(best)
    };
    println!(
        "{}: {} communication steps of {h} s, Kp = {kp:?}, {}",
        scene.display(),
        steps,
        if closed {
            "closed loop (decoupled PID)"
        } else {
            "open loop"
        }
    );
    let pert = run(&[("fidelity", 2.0)]).expect("perturbation run");
    let row = |name: &str, t: Option<f64>| match t {
        Some(t) => println!(
            "{name:<22} {:>9.2} ms  {:>6.2} x perturbation",
            1e3 * t,
            t / pert
        ),
        None => println!("{name:<22}    (failed or not available)"),
    };
    row("nonlinear", run(&[("fidelity", 1.0)]));
    row("perturbation", Some(pert));
    for n in 1..=6 {
        for (label, corr) in [("mdm", 1.0), ("mam", 2.0)] {
            let p = [
                ("fidelity", 3.0),
                ("modes", n as f64),
                ("modeCorrection", corr),
            ];
            row(&format!("ami-{label} n = {n}"), run(&p));
        }
    }
    let exact = ("exactNominalOutputs", 1.0);
    row(
        "perturbation, exact Mee/u0",
        run(&[("fidelity", 2.0), exact]),
    );
    row(
        "ami-mam n = 4, exact Mee/u0",
        run(&[
            ("fidelity", 3.0),
            ("modes", 4.0),
            ("modeCorrection", 2.0),
            exact,
        ]),
    );
}
