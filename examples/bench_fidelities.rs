//! Benchmark (not a test): CPU time of one mechanism FMU plant in every
//! fidelity — nonlinear, perturbation, and AMI with 1–6 modes (MDM, MAM and
//! the excitation correction)
//! — with the FMU defaults (exact Mee/u0 at every communication point), as
//! ratios to the perturbation run, measured in one run, median of 5
//! repetitions each:
//!
//! - per step: thread CPU time of the `do_step` loop over the default
//!   experiment divided by the number of communication steps;
//! - end to end: process CPU time (all threads) of loading the scene,
//!   building the model, instantiating, initialising (nominal motion,
//!   tables, modal analysis), the whole experiment and freeing it — what
//!   one fmi2Instantiate … fmi2FreeInstance costs;
//! - init: the part of end to end before the first step (CPU, and wall
//!   time: the set-up runs on the available cores);
//! - a last table: initialisation of a further instance of the same model
//!   with the same parameters (the set-up is shared by the instances);
//! - the memory of that model's shared set-up after the perturbation and
//!   the default AMI were initialised on it: bytes per grid point of every
//!   table set ([`MechanismModel::table_bytes`]) and as a multiple of
//!   M0, C0, K0 (3 n² doubles per point, what the perturbation integrates);
//! - the ratios for the FMU's default `modes` and `modeCorrection` (from
//!   7 further runs of AMI, perturbation and nonlinear interleaved
//!   round-robin, medians: a drift of the machine's speed moves all three
//!   alike), and with
//!   `--closed-loop` the flop count of that AMI step
//!   ([`flexplant::ami::stepper::step_flops`]) with the rate achieved.
//!
//! `cargo run --release --example bench_fidelities [SCENE] [--kp K1,K2,..]
//! [--closed-loop] [--tabulated]` (default: examples/two_link_planar/scene.toml,
//! open loop δu = 0; `--closed-loop`: the decoupled PID of the example,
//! ω_b = 12 rad/s, ζ = 0.8, [`flexplant::control::DecoupledPid`], in the
//! timed loop: δu jumps at every communication point, so every fidelity
//! also re-solves its accelerations; `--tabulated`: exactNominalOutputs =
//! false, Mee/u0 from the linearisation tables).
use std::path::PathBuf;

use flexplant::control::{PidGains, PidLoop};
use flexplant::cputime::{median_of, process_seconds, thread_seconds};
use flexplant::mechanism::MechanismModel;
use flexplant::plant::{NoLog, PlantModel};
use flexplant::scene::Scene;

/// Per step [s], end to end [s], initialisation [s] of one configuration
/// (None: it failed, e.g. fmi2Discard of a diverging loop).
#[derive(Clone, Copy)]
struct Figures {
    step: f64,
    end_to_end: f64,
    init: f64,
    init_wall: f64,
}

fn main() {
    let mut args = std::env::args().skip(1);
    let mut scene = PathBuf::from("examples/two_link_planar/scene.toml");
    let mut kp: Vec<f64> = Vec::new();
    let (mut closed, mut tabulated) = (false, false);
    while let Some(a) = args.next() {
        if a == "--closed-loop" {
            closed = true;
        } else if a == "--tabulated" {
            tabulated = true;
        } else if a == "--kp" {
            let v = args.next().expect("--kp K1,K2,..");
            kp = v.split(',').map(|x| x.parse().expect("a gain")).collect();
        } else {
            scene = PathBuf::from(a);
        }
    }
    let m = MechanismModel::from_scene(&Scene::load(&scene).unwrap_or_else(|e| panic!("{e}")))
        .unwrap_or_else(|e| panic!("{e}"));
    let d = m.description();
    let exp = d.default_experiment;
    let h = exp.step_size.unwrap_or(0.01);
    let steps = ((exp.stop_time - exp.start_time) / h).round() as usize;
    let vr = |name: &str| d.value_reference(name);
    // the closed loop's wiring, cloned fresh into every run
    let pid_loop = closed.then(|| {
        PidLoop::new(PidGains::from_bandwidth(12.0, 0.8), h, vr).unwrap_or_else(|e| panic!("{e}"))
    });
    // one whole run: scene → model → instance → experiment → free
    let once = |params: &[(&str, f64)]| -> Option<Figures> {
        let start = process_seconds();
        let wall = std::time::Instant::now();
        let s = Scene::load(&scene).ok()?;
        let m = MechanismModel::from_scene(&s).ok()?;
        let mut values = m.start_values();
        for (n, v) in params {
            values[vr(n)?] = *v;
        }
        for (a, k) in kp.iter().enumerate() {
            values[vr(&format!("Kp[{}]", a + 1))?] = *k;
        }
        if tabulated {
            values[vr("exactNominalOutputs")?] = 0.0;
        }
        let mut inst = m.instantiate();
        inst.initialize(exp.start_time, &mut values).ok()?;
        let init = process_seconds() - start;
        let init_wall = wall.elapsed().as_secs_f64();
        let mut pid = pid_loop.clone();
        let step_start = thread_seconds();
        for k in 0..steps {
            if let Some(pid) = &mut pid {
                pid.step(&mut values);
            }
            inst.do_step(exp.start_time + k as f64 * h, h, &mut values, &mut NoLog)
                .ok()?;
        }
        let step = (thread_seconds() - step_start) / steps as f64;
        drop(inst);
        drop(m);
        Some(Figures {
            step,
            end_to_end: process_seconds() - start,
            init,
            init_wall,
        })
    };
    let run = |params: &[(&str, f64)]| -> Option<Figures> {
        let runs: Vec<Figures> = (0..5).map(|_| once(params)).collect::<Option<_>>()?;
        let med = |f: fn(&Figures) -> f64| {
            let mut k = 0;
            median_of(runs.len(), || {
                k += 1;
                f(&runs[k - 1])
            })
        };
        Some(Figures {
            step: med(|f| f.step),
            end_to_end: med(|f| f.end_to_end),
            init: med(|f| f.init),
            init_wall: med(|f| f.init_wall),
        })
    };
    println!(
        "{}: {steps} communication steps of {h} s, Kp = {kp:?}, {}, {} Mee/u0; CPU time, median of 5",
        scene.display(),
        if closed {
            "closed loop (decoupled PID)"
        } else {
            "open loop"
        },
        if tabulated { "tabulated" } else { "exact" }
    );
    println!(
        "{:<20} {:>10} {:>8} {:>12} {:>8} {:>10} {:>10}",
        "", "per step", "ratio", "end to end", "ratio", "init", "init wall"
    );
    let pert = run(&[("fidelity", 2.0)]).expect("perturbation run");
    let row = |name: &str, f: Option<Figures>| match f {
        Some(f) => println!(
            "{name:<20} {:>7.2} µs {:>7.3}x {:>9.1} ms {:>7.3}x {:>7.1} ms {:>7.1} ms",
            1e6 * f.step,
            f.step / pert.step,
            1e3 * f.end_to_end,
            f.end_to_end / pert.end_to_end,
            1e3 * f.init,
            1e3 * f.init_wall
        ),
        None => println!("{name:<20}    (failed or not available)"),
    };
    let nonlinear = run(&[("fidelity", 1.0)]);
    row("nonlinear", nonlinear);
    row("perturbation", Some(pert));
    // the FMU defaults of the ami fidelity: modes and modeCorrection
    let start = m.start_values();
    let (default_modes, default_corr) = (
        start[vr("modes").expect("modes")],
        start[vr("modeCorrection").expect("modeCorrection")],
    );
    let corr_label = |c: f64| match c as i64 {
        1 => "mdm",
        2 => "mam",
        _ => "exc",
    };
    let mut ami_default = None;
    for n in 1..=6 {
        for corr in [1.0, 2.0, 3.0] {
            let p = [
                ("fidelity", 3.0),
                ("modes", n as f64),
                ("modeCorrection", corr),
            ];
            let f = run(&p);
            if n as f64 == default_modes && corr == default_corr {
                ami_default = f;
            }
            row(&format!("ami-{} n = {n}", corr_label(corr)), f);
        }
    }
    println!("second instance of the same model and parameters, initialisation:");
    for (name, p) in [
        ("nonlinear", vec![("fidelity", 1.0)]),
        ("perturbation", vec![("fidelity", 2.0)]),
        ("ami (FMU defaults)", vec![("fidelity", 3.0)]),
    ] {
        let init = |m: &MechanismModel| {
            let mut values = m.start_values();
            for (n, v) in &p {
                values[d.value_reference(n).expect("variable")] = *v;
            }
            let start = process_seconds();
            let mut inst = m.instantiate();
            inst.initialize(exp.start_time, &mut values)
                .expect("initialize");
            process_seconds() - start
        };
        init(&m);
        let t = median_of(5, || init(&m));
        println!("{name:<20} {:>7.3} ms", 1e3 * t);
    }
    // what that model's shared set-up holds now (perturbation and the AMI
    // defaults were initialised on it above)
    let matrices = m.matrix_bytes_per_point();
    println!("memory of the shared set-up, per grid point (M0, C0, K0: {matrices} B per point):");
    let mut total = 0.0;
    for t in m.table_bytes() {
        total += t.per_point();
        println!(
            "  {:<62} {:>9.0} B per point {:>6.2}x  ({} points, {:.2} MB)",
            t.name,
            t.per_point(),
            t.per_point() / matrices as f64,
            t.points,
            t.bytes as f64 / 1e6
        );
    }
    println!(
        "  {:<62} {:>9.0} B per point {:>6.2}x",
        "all",
        total,
        total / matrices as f64
    );
    if let (Some(_), Some(_)) = (ami_default, nonlinear) {
        // the headline ratios from runs interleaved round-robin (AMI,
        // perturbation, nonlinear, AMI, …): a drift of the machine's speed
        // over the seconds of the table above moves all three alike
        let configs = [
            vec![("fidelity", 3.0)],
            vec![("fidelity", 2.0)],
            vec![("fidelity", 1.0)],
        ];
        let rounds = 7;
        let mut figs: Vec<Vec<Figures>> = vec![Vec::new(); 3];
        for _ in 0..rounds {
            for (c, p) in configs.iter().enumerate() {
                if let Some(f) = once(p) {
                    figs[c].push(f);
                }
            }
        }
        if figs.iter().all(|f| f.len() == rounds) {
            let med = |c: usize, f: fn(&Figures) -> f64| {
                let mut k = 0;
                median_of(rounds, || {
                    k += 1;
                    f(&figs[c][k - 1])
                })
            };
            let (a, p, nl) = (0, 1, 2);
            let step = |c| med(c, |f| f.step);
            let e2e = |c| med(c, |f| f.end_to_end);
            println!(
                "AMI-{default_modes} ({}, the FMU default) : perturbation : nonlinear = 1 : {:.1} : {:.0} per step, 1 : {:.2} : {:.2} end to end (interleaved runs, median of {rounds}: {:.2} / {:.2} / {:.1} µs per step, {:.1} / {:.1} / {:.1} ms end to end, {:.1} / {:.1} / {:.1} ms init)",
                corr_label(default_corr),
                step(p) / step(a),
                step(nl) / step(a),
                e2e(p) / e2e(a),
                e2e(nl) / e2e(a),
                1e6 * step(a),
                1e6 * step(p),
                1e6 * step(nl),
                1e3 * e2e(a),
                1e3 * e2e(p),
                1e3 * e2e(nl),
                1e3 * med(a, |f| f.init),
                1e3 * med(p, |f| f.init),
                1e3 * med(nl, |f| f.init),
            );
        }
    }
    if let (Some(a), true) = (ami_default, closed) {
        // the arithmetic of that step, counted from the algorithm
        // (flexplant::ami::stepper::step_flops): the reduced size r = the
        // physical joint DOFs + modes (+ one static-correction vector per
        // joint DOF with modeCorrection 2 or 3) when the joints stay
        // physical (Kp = 0), else r = modes
        let na = kp.len().max(pid_loop.as_ref().map_or(0, PidLoop::joints));
        let n = m.max_modes();
        let n_flex = m.n_modal();
        let np = if kp.iter().all(|&k| k == 0.0) {
            n - n_flex
        } else {
            0
        };
        let r = np + default_modes as usize + if default_corr != 1.0 { np } else { 0 };
        let points = d
            .variables
            .iter()
            .filter(|v| v.name.ends_with(".dx"))
            .count();
        // the output map's columns the step visits (the loop's rows read δq
        // only): MAM with the joints physical all of (z, ż, z̈, δu, 1), MDM z,
        // the excitation-type outputs z and the excitation
        let output_columns = match (default_corr as i32, np > 0) {
            (1, _) => r,
            (2, true) => 3 * r + na + 1,
            _ => r + 1,
        };
        let flops = flexplant::ami::stepper::step_flops(flexplant::ami::stepper::StepSize {
            r,
            inputs: na + n_flex,
            held_nonzero: na,
            rows: na + 3 * (points + 1),
            output_columns,
            n,
        });
        println!(
            "AMI-{default_modes} step arithmetic (a new held input every step): {} flop (r = {r}; {flops:?}); achieved {:.2} Gflop/s at {:.3} µs per step",
            flops.total(),
            flops.total() as f64 / a.step * 1e-9,
            a.step * 1e6
        );
    }
}
