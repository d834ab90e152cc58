//! Slides 21 and 23 for the spatial two-link arm (issue 10): the closed loop
//! of `examples/arm3d/closed_loop.py` (the same discrete decoupled PID,
//! [`flexplant::control::DecoupledPid`]) run in one process directly through
//! the plant behind the FMU, for the nonlinear fidelity (the reference), the
//! perturbation fidelity and the AMI with n = 1 … all modes by MDM and MAM.
//!
//! Law: δu_k = −M̄ee0(t_k) v_k (v: unit-inertia PID, Kp = ω_b², Kd = 1.6 ω_b,
//! Ki = ω_b³/10) in every run; the AMI runs carry the proportional action
//! inside the plant, Kp[i] = ω_b² M̄ee0,ii(0) [N m/rad], and the controller
//! adds diag(Kp[i]) δe_k back (closed_loop.py's kp_split), so every run sees
//! the same total law. maxStep = h/4 (closed_loop.py's default).
//!
//! Per run: max over the communication times of |tip.d{x,y,z} − the
//! nonlinear run's| [m] (the maximum error of each tip coordinate) and of
//! |δe_i − the nonlinear run's| [rad]; the thread CPU time [s] of the
//! stepping loop (controller included) and of the initialisation (tables,
//! modal analysis); a run that fails (fmi2Discard: a diverging loop) is
//! written with the time it stopped.
//!
//!   cargo run --release --example arm3d_chart -- SCENE --omega-b W --step H [--t-end T]
//!       [--max-modes N] [--max-step S] [--grid G] [--no-ami] [--tabulated] [--out CSV]
//!
//! (`--grid`: the FMU's linearisation grid [s]; `--no-ami`: the nonlinear and perturbation runs only; `--tabulated`:
//! exactNominalOutputs = false, Mee and u0 from the linearisation tables.)
//!
//! CSV columns: method (nonlinear, perturbation, ami-mdm, ami-mam, ami-exc), modes,
//! err_x_m, err_y_m, err_z_m, err_de1_rad, err_de2_rad, err_de3_rad,
//! max_dx_m, max_dy_m, max_dz_m, cpu_step_s, cpu_init_s, failed_at_s (empty
//! when the run completed).
use std::fmt::Write as _;
use std::path::PathBuf;

use flexplant::control::{PidGains, PidLoop};
use flexplant::cputime::thread_seconds;
use flexplant::mechanism::MechanismModel;
use flexplant::plant::{NoLog, PlantModel};
use flexplant::scene::Scene;

/// Tip deviations [m] and joint deviations [rad] at the communication times.
struct Run {
    tip: Vec<[f64; 3]>,
    de: Vec<Vec<f64>>,
    cpu_step: f64,
    cpu_init: f64,
    failed_at: Option<f64>,
}

struct Setup {
    /// FMU `grid` [s] (None: the scene's).
    grid: Option<f64>,
    /// exactNominalOutputs = false (Mee, u0 from the tables).
    tabulated: bool,
    omega_b: f64,
    h: f64,
    max_step: f64,
    t_end: f64,
}

fn vr(m: &MechanismModel, name: &str) -> usize {
    m.description()
        .value_reference(name)
        .unwrap_or_else(|| panic!("no variable {name}"))
}

/// Number of actuated joints (inputs du[i]).
fn joints(m: &MechanismModel) -> usize {
    let d = m.description();
    (1..)
        .take_while(|i| d.value_reference(&format!("du[{i}]")).is_some())
        .count()
}

/// One closed loop; `kp` inside the plant (added back by the controller).
fn run(m: &MechanismModel, s: &Setup, params: &[(&str, f64)], kp: &[f64]) -> Run {
    let mut values = m.start_values();
    for (name, v) in params {
        values[vr(m, name)] = *v;
    }
    values[vr(m, "maxStep")] = s.max_step;
    if s.tabulated {
        values[vr(m, "exactNominalOutputs")] = 0.0;
    }
    if let Some(g) = s.grid {
        values[vr(m, "grid")] = g;
    }
    for (i, k) in kp.iter().enumerate() {
        values[vr(m, &format!("Kp[{}]", i + 1))] = *k;
    }
    let tip_i = ["tip.dx", "tip.dy", "tip.dz"].map(|n| vr(m, n));
    let d = m.description();
    let mut pid = PidLoop::new(PidGains::from_bandwidth(s.omega_b, 0.8), s.h, |n| {
        d.value_reference(n)
    })
    .unwrap_or_else(|e| panic!("{e}"))
    .with_kp(kp);
    let c0 = thread_seconds();
    let mut inst = m.instantiate();
    let mut r = Run {
        tip: Vec::new(),
        de: Vec::new(),
        cpu_step: 0.0,
        cpu_init: 0.0,
        failed_at: None,
    };
    if inst.initialize(0.0, &mut values).is_err() {
        r.failed_at = Some(0.0);
        return r;
    }
    r.cpu_init = thread_seconds() - c0;
    let steps = (s.t_end / s.h).round() as usize;
    let c1 = thread_seconds();
    for k in 0..=steps {
        r.de.push(pid.de_references().iter().map(|&i| values[i]).collect());
        r.tip.push(tip_i.map(|i| values[i]));
        if k == steps {
            break;
        }
        pid.step(&mut values);
        let t = k as f64 * s.h;
        if inst.do_step(t, s.h, &mut values, &mut NoLog).is_err() {
            r.failed_at = Some(t);
            break;
        }
    }
    r.cpu_step = thread_seconds() - c1;
    r
}

/// (max |Δtip| per coordinate [m], max |Δδe| per joint [rad]) over the common times.
fn errors(a: &Run, b: &Run) -> ([f64; 3], Vec<f64>) {
    let mut tip = [0.0f64; 3];
    for (x, y) in a.tip.iter().zip(&b.tip) {
        for c in 0..3 {
            tip[c] = tip[c].max((x[c] - y[c]).abs());
        }
    }
    let mut de = vec![0.0f64; b.de.first().map_or(0, Vec::len)];
    for (x, y) in a.de.iter().zip(&b.de) {
        for (i, d) in de.iter_mut().enumerate() {
            *d = d.max((x[i] - y[i]).abs());
        }
    }
    (tip, de)
}

fn main() {
    let mut args = std::env::args().skip(1);
    let mut scene = PathBuf::from("examples/arm3d/scene.toml");
    let (mut omega_b, mut h) = (12.0, 1e-3);
    let (mut t_end, mut max_modes, mut max_step) = (None, usize::MAX, None);
    let mut out = PathBuf::from("arm3d_chart.csv");
    let mut tabulated = false;
    let mut grid = None;
    let num = |a: Option<String>, what: &str| -> f64 {
        a.and_then(|s| s.parse().ok())
            .unwrap_or_else(|| panic!("{what} needs a number"))
    };
    while let Some(a) = args.next() {
        match a.as_str() {
            "--omega-b" => omega_b = num(args.next(), "--omega-b"),
            "--step" => h = num(args.next(), "--step"),
            "--t-end" => t_end = Some(num(args.next(), "--t-end")),
            "--max-modes" => max_modes = num(args.next(), "--max-modes") as usize,
            "--max-step" => max_step = Some(num(args.next(), "--max-step")),
            "--out" => out = PathBuf::from(args.next().expect("--out CSV")),
            "--no-ami" => max_modes = 0,
            "--tabulated" => tabulated = true,
            "--grid" => grid = Some(num(args.next(), "--grid")),
            _ => scene = PathBuf::from(a),
        }
    }
    let m = MechanismModel::from_scene(&Scene::load(&scene).unwrap_or_else(|e| panic!("{e}")))
        .unwrap_or_else(|e| panic!("{e}"));
    let t_end = t_end.unwrap_or(m.description().default_experiment.stop_time);
    let s = Setup {
        grid,
        tabulated,
        omega_b,
        h,
        max_step: max_step.unwrap_or(h / 4.0),
        t_end,
    };
    // M̄ee0(0) for the plant's Kp
    let mut values = m.start_values();
    let mut inst = m.instantiate();
    inst.initialize(0.0, &mut values).expect("initialize");
    let na = joints(&m);
    let kp: Vec<f64> = (1..=na)
        .map(|i| omega_b * omega_b * values[vr(&m, &format!("Mee[{i},{i}]"))])
        .collect();
    drop(inst);
    let d = m.description();
    let ndof = d
        .value_reference("modes")
        .and_then(|r| d.variables[r].max)
        .map_or(12, |x| x as usize);
    println!(
        "{}: ω_b = {omega_b} rad/s, h = {h} s, maxStep = {} s, t_end = {t_end} s, Kp in the AMI plant = {kp:.2?} N m/rad, {ndof} modes at most",
        scene.display(),
        s.max_step
    );
    let nl = run(&m, &s, &[("fidelity", 1.0)], &[]);
    let mut csv = String::from(
        "method,modes,err_x_m,err_y_m,err_z_m,err_de1_rad,err_de2_rad,err_de3_rad,max_dx_m,max_dy_m,max_dz_m,cpu_step_s,cpu_init_s,failed_at_s\n",
    );
    let mut row = |method: &str, modes: usize, r: &Run| {
        let (tip, de) = errors(r, &nl);
        let mut mx = [0.0f64; 3];
        for x in &r.tip {
            for c in 0..3 {
                mx[c] = mx[c].max(x[c].abs());
            }
        }
        let fail = r.failed_at.map_or(String::new(), |t| format!("{t}"));
        let d = |i: usize| de.get(i).copied().unwrap_or(f64::NAN);
        writeln!(
            csv,
            "{method},{modes},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{fail}",
            tip[0],
            tip[1],
            tip[2],
            d(0),
            d(1),
            d(2),
            mx[0],
            mx[1],
            mx[2],
            r.cpu_step,
            r.cpu_init
        )
        .expect("write");
        println!(
            "{method:<13} n = {modes:2}: max tip error [{:.3e}, {:.3e}, {:.3e}] m, max δe error [{:.3e}, {:.3e}, {:.3e}] rad, CPU step {:.3} s, init {:.3} s{}",
            tip[0],
            tip[1],
            tip[2],
            d(0),
            d(1),
            d(2),
            r.cpu_step,
            r.cpu_init,
            r.failed_at.map_or(String::new(), |t| format!(", FAILED at t = {t} s"))
        );
    };
    row("nonlinear", ndof, &nl);
    let pm = run(&m, &s, &[("fidelity", 2.0)], &[]);
    row("perturbation", ndof, &pm);
    for n in 1..=ndof.min(max_modes) {
        for (label, corr) in [("ami-mdm", 1.0), ("ami-mam", 2.0), ("ami-exc", 3.0)] {
            let p = [
                ("fidelity", 3.0),
                ("modes", n as f64),
                ("modeCorrection", corr),
            ];
            let r = run(&m, &s, &p, &kp);
            row(label, n, &r);
        }
    }
    std::fs::write(&out, csv).unwrap_or_else(|e| panic!("{}: {e}", out.display()));
    println!("wrote {}", out.display());
}
