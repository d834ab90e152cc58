//! Benchmark (not a test): CPU time of stepping one mechanism FMU plant over
//! its default experiment in every fidelity — nonlinear, perturbation, and
//! AMI with 1–6 modes (MDM and MAM) — as ratios to the perturbation run,
//! measured in one run (minimum of 3 repetitions each; initialisation, i.e.
//! nominal motion, tables and modal analysis, is not timed). Runs with
//! `exactNominalOutputs = false` (Mee/u0 from the tables, the plant's own
//! cost); the last rows repeat perturbation and AMI-4 with the exact
//! per-step inverse dynamics of those outputs.
//!
//! `cargo run --release --example bench_fidelities [SCENE] [--kp K1,K2,..]`
//! (default: examples/two_link_planar/scene.toml, open loop δu = 0).
use std::path::PathBuf;
use std::time::Instant;

use flexplant::perturbation::plant::MechanismModel;
use flexplant::plant::{NoLog, PlantModel};
use flexplant::scene::Scene;

fn main() {
    let mut args = std::env::args().skip(1);
    let mut scene = PathBuf::from("examples/two_link_planar/scene.toml");
    let mut kp: Vec<f64> = Vec::new();
    while let Some(a) = args.next() {
        if a == "--kp" {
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
    let vr = |name: &str| d.variables.iter().position(|v| v.name == name);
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
            let start = Instant::now();
            for k in 0..steps {
                inst.do_step(exp.start_time + k as f64 * h, h, &mut values, &mut NoLog)
                    .ok()?;
            }
            best = best.min(start.elapsed().as_secs_f64());
        }
        Some(best)
    };
    println!(
        "{}: {} communication steps of {h} s, Kp = {kp:?}",
        scene.display(),
        steps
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
