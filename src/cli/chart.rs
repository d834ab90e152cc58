//! `flexplant chart SCENE --out DIR`: the speed-versus-accuracy chart of
//! slide 21 for a mechanism scene.
//!
//! Every run goes through the mechanism plant ([`MechanismModel`], the code
//! behind the FMU) from rest with δu = 0 and σ_in = 0: the **open-loop
//! feedforward response** (the plant applies u0(t) itself), optionally with
//! `Kp` inside the plant (`--kp K1,K2,…`, modal set = all DOFs then). Runs:
//! `nonlinear` (the reference), `perturbation`, and `ami` with n = 1 …
//! min(`--max-modes` (12), |S|) modes by MDM, MAM and frozen-mode MAM.
//!
//! Errors of a run, each against the nonlinear run and against the
//! perturbation run, max over the communication times, of the first output
//! point P: the **position error** |(P.dx, P.dy)_run − (P.dx, P.dy)_ref| [m]
//! and the **transverse error** |P.v_run − P.v_ref| [m] (P.v: the component
//! across the line from the first joint to P, in a frame turning with the
//! first joint, [`crate::mechanism`]). Against the nonlinear run the position
//! error of every first-order model includes the second-order radial
//! foreshortening of the deflected link (≈ v²/L: 19 mm on the one-link
//! spin-up, where tip.v agrees to 0.5 mm), which no number of modes removes;
//! there the transverse error shows the modal convergence. With an actuated
//! first joint P.v also turns with that joint's deviation (|ΔP.v| up to
//! |ΔP| + L |Δe1|), so there the position error is the meaningful one. The
//! error panel plots the transverse error when the perturbation run's
//! position error against the nonlinear run is more than 5× its transverse
//! error (foreshortening dominates), else the position error
//! ([`plotted_error`]; `examples/chart.py` applies the same rule). CPU time
//! [s]: the stepping loop only (the initialisation — tables, modal analysis,
//! shared by the AMI runs — is reported separately in the summary).
//!
//! Files in DIR: `chart.csv` (columns `method,modes,err_vs_nonlinear_m,
//! err_vs_perturbation_m,err_v_vs_nonlinear_m,err_v_vs_perturbation_m,
//! cpu_s`), `chart.svg` (two panels: the plotted error vs nonlinear against
//! n on a log axis, CPU time vs n). A PNG: `python3 examples/chart.py DIR`
//! (matplotlib, reads chart.csv).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::plant::{NoLog, PlantModel};
use crate::scene::Scene;

use crate::mechanism::MechanismModel;

/// Options of the chart command.
#[derive(Clone, Debug, PartialEq)]
pub struct ChartOptions {
    pub scene: PathBuf,
    pub out: PathBuf,
    /// End time [s] (default: the scene's `[simulation] t_end`).
    pub t_end: Option<f64>,
    /// Communication step [s] (default: the scene's `[simulation] step`).
    pub step: Option<f64>,
    /// Largest mode count (default 12).
    pub max_modes: usize,
    /// Kp per actuator inside the plant (default 0).
    pub kp: Vec<f64>,
    /// `--progress`: a progress line on stderr also when it is not a
    /// terminal ([`crate::cli::progress`]).
    pub progress: bool,
}

/// One row of the chart.
#[derive(Clone, Debug, PartialEq)]
pub struct ChartRow {
    /// `nonlinear`, `perturbation`, `ami-mdm`, `ami-mam`, `ami-frozen-mam`.
    pub method: String,
    /// Mode count (the number of DOFs for the non-modal methods).
    pub modes: usize,
    /// Max position error [m] against the nonlinear / perturbation run.
    pub err_vs_nonlinear: f64,
    pub err_vs_perturbation: f64,
    /// Max transverse (P.v) error [m] against the nonlinear / perturbation run.
    pub err_v_vs_nonlinear: f64,
    pub err_v_vs_perturbation: f64,
    /// CPU time of the stepping [s].
    pub cpu: f64,
}

/// Result of one run: tip deviations (P.dx, P.dy) [m] and transverse
/// deflection P.v [m] per communication time, and CPU time [s].
struct Trace {
    tip: Vec<(f64, f64)>,
    v: Vec<f64>,
    cpu: f64,
}

/// Value references of the first output point's P.dx, P.dy, P.v.
#[derive(Clone, Copy)]
struct Point {
    dx: usize,
    dy: usize,
    v: usize,
}

fn set(values: &mut [f64], d: &model_description::ModelDescription, name: &str, v: f64) {
    if let Some(i) = d.value_reference(name) {
        values[i] = v;
    }
}

fn simulate(
    m: &MechanismModel,
    params: &[(&str, f64)],
    kp: &[f64],
    h: f64,
    steps: usize,
    tip: Point,
) -> Result<Trace, String> {
    let d = m.description();
    let mut values = m.start_values();
    for (n, v) in params {
        set(&mut values, &d, n, *v);
    }
    for (a, k) in kp.iter().enumerate() {
        set(&mut values, &d, &format!("Kp[{}]", a + 1), *k);
    }
    // time the plant, not the exact inverse dynamics of the Mee/u0 outputs
    // (the nonlinear fidelity computes them anyway: its u0 is applied)
    set(&mut values, &d, "exactNominalOutputs", 0.0);
    let mut inst = m.instantiate();
    inst.initialize(0.0, &mut values)
        .map_err(|e| e.to_string())?;
    let mut trace = Trace {
        tip: Vec::with_capacity(steps + 1),
        v: Vec::with_capacity(steps + 1),
        cpu: 0.0,
    };
    let record = |trace: &mut Trace, values: &[f64]| {
        trace.tip.push((values[tip.dx], values[tip.dy]));
        trace.v.push(values[tip.v]);
    };
    record(&mut trace, &values);
    let start = Instant::now();
    for k in 0..steps {
        inst.do_step(k as f64 * h, h, &mut values, &mut NoLog)
            .map_err(|e| format!("{e:?}"))?;
        record(&mut trace, &values);
    }
    trace.cpu = start.elapsed().as_secs_f64();
    Ok(trace)
}

fn max_distance(a: &Trace, b: &Trace) -> f64 {
    a.tip
        .iter()
        .zip(&b.tip)
        .map(|(p, q)| ((p.0 - q.0).powi(2) + (p.1 - q.1).powi(2)).sqrt())
        .fold(0.0, f64::max)
}

fn max_transverse(a: &Trace, b: &Trace) -> f64 {
    a.v.iter()
        .zip(&b.v)
        .map(|(p, q)| (p - q).abs())
        .fold(0.0, f64::max)
}

/// The chart row of run `a` against the nonlinear and perturbation runs.
fn row(method: &str, modes: usize, a: &Trace, nl: &Trace, pm: &Trace) -> ChartRow {
    ChartRow {
        method: method.into(),
        modes,
        err_vs_nonlinear: max_distance(a, nl),
        err_vs_perturbation: max_distance(a, pm),
        err_v_vs_nonlinear: max_transverse(a, nl),
        err_v_vs_perturbation: max_transverse(a, pm),
        cpu: a.cpu,
    }
}

/// Run every configuration of the chart (module doc) and return its rows.
pub fn compute(o: &ChartOptions) -> Result<Vec<ChartRow>, String> {
    let mut scene = Scene::load(&o.scene).map_err(|e| e.to_string())?;
    let mut doc: toml::Table = toml::from_str(&scene.text).map_err(|e| e.to_string())?;
    let sim = doc
        .entry("simulation")
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    if let (Some(t), Some(tab)) = (o.t_end, sim.as_table_mut()) {
        tab.insert("t_end".into(), toml::Value::Float(t));
    }
    scene.text = toml::to_string(&doc).map_err(|e| e.to_string())?;
    let m = MechanismModel::from_scene(&scene).map_err(|e| e.to_string())?;
    let d = m.description();
    let exp = d.default_experiment;
    let h = o.step.or(exp.step_size).unwrap_or(0.01);
    let steps = ((exp.stop_time - exp.start_time) / h).round() as usize;
    let find = |suffix: &str| {
        d.variables
            .iter()
            .position(|v| v.name.ends_with(suffix))
            .ok_or_else(|| format!("the scene has no output point ({suffix})"))
    };
    let tip = Point {
        dx: find(".dx")?,
        dy: find(".dy")?,
        v: find(".v")?,
    };
    let l = m.layout();
    if !o.kp.is_empty() && o.kp.len() != l.n_act {
        return Err(format!(
            "--kp: {} gains given, the scene has {} actuators",
            o.kp.len(),
            l.n_act
        ));
    }
    let kp = if o.kp.is_empty() {
        vec![0.0; l.n_act]
    } else {
        o.kp.clone()
    };
    let n_modal = if kp.iter().all(|&k| k > 0.0) {
        m.layout().n_flex + l.n_act
    } else {
        m.n_modal()
    };
    let n_dofs = l.n_flex + l.n_act;
    let n_ami = o.max_modes.min(n_modal);
    let mut progress = crate::cli::progress::Progress::new("chart", 2 + 3 * n_ami, o.progress);
    progress.next("nonlinear");
    let nl = simulate(&m, &[("fidelity", 1.0)], &kp, h, steps, tip)?;
    progress.next("perturbation");
    let pm = simulate(&m, &[("fidelity", 2.0)], &kp, h, steps, tip)?;
    let mut rows = vec![
        row("nonlinear", n_dofs, &nl, &nl, &pm),
        row("perturbation", n_dofs, &pm, &nl, &pm),
    ];
    for n in 1..=n_ami {
        for (method, corr, frozen) in [
            ("ami-mdm", 1.0, 0.0),
            ("ami-mam", 2.0, 0.0),
            ("ami-frozen-mam", 2.0, 1.0),
        ] {
            let p = [
                ("fidelity", 3.0),
                ("modes", n as f64),
                ("modeCorrection", corr),
                ("frozenModes", frozen),
            ];
            progress.next(&format!("{method}, {n} modes"));
            let a = simulate(&m, &p, &kp, h, steps, tip)?;
            rows.push(row(method, n, &a, &nl, &pm));
        }
    }
    progress.finish();
    Ok(rows)
}

/// The CSV text of the rows.
pub fn csv(rows: &[ChartRow]) -> String {
    let mut s = String::from(
        "method,modes,err_vs_nonlinear_m,err_vs_perturbation_m,err_v_vs_nonlinear_m,err_v_vs_perturbation_m,cpu_s\n",
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{},{},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e}",
            r.method,
            r.modes,
            r.err_vs_nonlinear,
            r.err_vs_perturbation,
            r.err_v_vs_nonlinear,
            r.err_v_vs_perturbation,
            r.cpu
        );
    }
    s
}

/// Which error the chart plots (module doc): `true` = the transverse error,
/// when the perturbation row's position error against the nonlinear run is
/// more than 5× its transverse error; else the position error.
pub fn plotted_error(rows: &[ChartRow]) -> bool {
    rows.iter()
        .find(|r| r.method == "perturbation")
        .is_some_and(|r| r.err_vs_nonlinear > 5.0 * r.err_v_vs_nonlinear)
}

/// A two-panel SVG (error vs modes on a log axis, CPU time vs modes) of the
/// rows; the non-modal methods are horizontal dashed lines.
pub fn svg(rows: &[ChartRow], title: &str) -> String {
    let transverse = plotted_error(rows);
    let err = |r: &ChartRow| {
        if transverse {
            r.err_v_vs_nonlinear
        } else {
            r.err_vs_nonlinear
        }
    };
    let (w, h) = (900.0, 380.0);
    let (x0, y0, pw, ph) = (70.0, 40.0, 330.0, 280.0);
    let nmax = rows
        .iter()
        .filter(|r| r.method.starts_with("ami"))
        .map(|r| r.modes)
        .max()
        .unwrap_or(1)
        .max(2) as f64;
    let colors = [
        ("ami-mdm", "#1f77b4"),
        ("ami-mam", "#d62728"),
        ("ami-frozen-mam", "#2ca02c"),
        ("perturbation", "#9467bd"),
        ("nonlinear", "#555555"),
    ];
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" font-family=\"sans-serif\" font-size=\"11\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n<text x=\"{}\" y=\"20\" font-size=\"14\" text-anchor=\"middle\">{title}</text>\n",
        w / 2.0
    );
    for panel in 0..2 {
        let px = x0 + panel as f64 * (pw + 110.0);
        let vals: Vec<f64> = rows
            .iter()
            .map(|r| if panel == 0 { err(r) } else { r.cpu })
            .filter(|v| *v > 0.0)
            .collect();
        let (lo, hi) = vals
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(a, b), &v| (a.min(v), b.max(v)));
        let (lo, hi) = if lo.is_finite() {
            (lo, hi)
        } else {
            (1e-9, 1.0)
        };
        let (llo, lhi) = (
            lo.log10().floor(),
            hi.log10().ceil().max(lo.log10().floor() + 1.0),
        );
        let ymap = |v: f64| {
            let lv = v.max(lo).log10();
            y0 + ph - (lv - llo) / (lhi - llo) * ph
        };
        let xmap = |n: f64| px + (n - 1.0) / (nmax - 1.0) * pw;
        let _ = writeln!(
            s,
            "<rect x=\"{px}\" y=\"{y0}\" width=\"{pw}\" height=\"{ph}\" fill=\"none\" stroke=\"black\"/>"
        );
        let mut e = llo;
        while e <= lhi {
            let y = ymap(10f64.powf(e));
            let _ = writeln!(
                s,
                "<line x1=\"{px}\" x2=\"{}\" y1=\"{y:.1}\" y2=\"{y:.1}\" stroke=\"#ddd\"/><text x=\"{}\" y=\"{:.1}\" text-anchor=\"end\">1e{e}</text>",
                px + pw,
                px - 4.0,
                y + 4.0
            );
            e += 1.0;
        }
        for n in 1..=nmax as usize {
            let x = xmap(n as f64);
            let _ = writeln!(
                s,
                "<text x=\"{x:.1}\" y=\"{}\" text-anchor=\"middle\">{n}</text>",
                y0 + ph + 14.0
            );
        }
        let _ = writeln!(
            s,
            "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">number of modes n</text><text x=\"{}\" y=\"{}\" text-anchor=\"middle\" transform=\"rotate(-90 {} {})\">{}</text>",
            px + pw / 2.0,
            y0 + ph + 30.0,
            px - 45.0,
            y0 + ph / 2.0,
            px - 45.0,
            y0 + ph / 2.0,
            if panel == 0 {
                if transverse {
                    "max tip transverse error vs nonlinear [m]"
                } else {
                    "max tip position error vs nonlinear [m]"
                }
            } else {
                "CPU time of the run [s]"
            }
        );
        for (k, (method, color)) in colors.iter().enumerate() {
            let pts: Vec<&ChartRow> = rows.iter().filter(|r| r.method == *method).collect();
            let val = |r: &ChartRow| {
                if panel == 0 {
                    err(r)
                } else {
                    r.cpu
                }
            };
            if pts.is_empty() || (panel == 0 && *method == "nonlinear") {
                continue;
            }
            if method.starts_with("ami") {
                let path: Vec<String> = pts
                    .iter()
                    .map(|r| format!("{:.1},{:.1}", xmap(r.modes as f64), ymap(val(r))))
                    .collect();
                let _ = writeln!(
                    s,
                    "<polyline points=\"{}\" fill=\"none\" stroke=\"{color}\" stroke-width=\"1.5\"/>",
                    path.join(" ")
                );
                for r in &pts {
                    let _ = writeln!(
                        s,
                        "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"3\" fill=\"{color}\"/>",
                        xmap(r.modes as f64),
                        ymap(val(r))
                    );
                }
            } else {
                let y = ymap(val(pts[0]));
                let _ = writeln!(
                    s,
                    "<line x1=\"{px}\" x2=\"{}\" y1=\"{y:.1}\" y2=\"{y:.1}\" stroke=\"{color}\" stroke-dasharray=\"6 3\"/>",
                    px + pw
                );
            }
            if panel == 1 {
                let ly = y0 + 14.0 * k as f64 + 10.0;
                let _ = writeln!(
                    s,
                    "<line x1=\"{}\" x2=\"{}\" y1=\"{ly}\" y2=\"{ly}\" stroke=\"{color}\" stroke-width=\"2\"/><text x=\"{}\" y=\"{}\">{method}</text>",
                    px + pw + 8.0,
                    px + pw + 24.0,
                    px + pw + 28.0,
                    ly + 4.0
                );
            }
        }
    }
    s.push_str("</svg>\n");
    s
}

/// Run the chart and write `chart.csv`, `chart.svg` into `o.out`; returns a
/// summary line.
pub fn run(o: &ChartOptions) -> Result<String, String> {
    let rows = compute(o)?;
    std::fs::create_dir_all(&o.out).map_err(|e| format!("{}: {e}", o.out.display()))?;
    let write = |name: &str, text: String| {
        let p: PathBuf = o.out.join(name);
        std::fs::write(&p, text).map_err(|e| format!("{}: {e}", p.display()))
    };
    write("chart.csv", csv(&rows))?;
    let title = format!(
        "{}: max tip error and CPU time vs number of modes",
        o.scene
            .file_stem()
            .map(|_| o
                .scene
                .parent()
                .and_then(Path::file_name)
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default())
            .unwrap_or_default()
    );
    write("chart.svg", svg(&rows, &title))?;
    Ok(format!(
        "chart: {} runs written to {}/chart.csv and chart.svg",
        rows.len(),
        o.out.display()
    ))
}

/// Parse `chart SCENE --out DIR [--t-end T] [--step H] [--max-modes N] [--kp K1,K2] [--progress]`.
pub fn parse(args: &[String]) -> Result<ChartOptions, String> {
    let mut it = args.iter();
    let scene: PathBuf = it.next().ok_or("chart: expected a scene file")?.into();
    let mut o = ChartOptions {
        scene,
        out: PathBuf::new(),
        t_end: None,
        step: None,
        max_modes: 12,
        kp: Vec::new(),
        progress: false,
    };
    let mut have_out = false;
    while let Some(flag) = it.next() {
        if flag == "--progress" {
            o.progress = true;
            continue;
        }
        let v = it
            .next()
            .ok_or_else(|| format!("chart: {flag}: expected a value"))?;
        let num = |v: &str| {
            v.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite() && *x > 0.0)
                .ok_or_else(|| format!("chart: {flag} {v}: expected a positive number"))
        };
        match flag.as_str() {
            "--out" => {
                o.out = v.into();
                have_out = true
            }
            "--t-end" => o.t_end = Some(num(v)?),
            "--step" => o.step = Some(num(v)?),
            "--max-modes" => {
                o.max_modes =
                    v.parse().ok().filter(|n| *n >= 1).ok_or_else(|| {
                        format!("chart: --max-modes {v}: expected an integer >= 1")
                    })?
            }
            "--kp" => {
                o.kp = v
                    .split(',')
                    .map(|x| {
                        x.trim()
                            .parse::<f64>()
                            .ok()
                            .filter(|k| k.is_finite() && *k >= 0.0)
                            .ok_or_else(|| format!("chart: --kp {v}: expected gains >= 0"))
                    })
                    .collect::<Result<_, _>>()?
            }
            other => return Err(format!("chart: unknown option `{other}`")),
        }
    }
    if !have_out {
        return Err("chart: --out DIR is required".into());
    }
    Ok(o)
}

/// The text of `flexplant chart --help`.
pub const CHART_HELP: &str = "\
flexplant chart: speed versus accuracy of the AMI fidelity

USAGE:
    flexplant chart SCENE --out DIR [--t-end T] [--step H] [--max-modes N] [--kp K1,K2,...]
                    [--progress]

Runs the FMU plant of the scene from rest with du = 0 (the open-loop feedforward
response) in the nonlinear fidelity (the reference), the perturbation fidelity and
the ami fidelity with 1..N modes by MDM, MAM and frozen-mode MAM; writes
DIR/chart.csv (columns method, modes, err_vs_nonlinear_m, err_vs_perturbation_m,
err_v_vs_nonlinear_m, err_v_vs_perturbation_m: max position and transverse error
of the first output point [m]; cpu_s: CPU time of the stepping [s]) and
DIR/chart.svg (PNG: python3 examples/chart.py DIR).

OPTIONS:
    --out DIR         directory for chart.csv and chart.svg (created)   [required]
    --t-end T         end time [s] (default: the scene's [simulation] t_end)
    --step H          communication step [s] (default: the scene's default
                      experiment step, else 0.01 s)
    --max-modes N     largest number of AMI modes, N >= 1 (default 12; capped at
                      the number of modal DOFs)
    --kp K1,K2,...    proportional gains [N m/rad], one per actuator, >= 0 (default:
                      none; with Kp > 0 on every joint all DOFs are modal)
    --progress        a progress line per run on stderr also when it is not a
                      terminal (on a terminal it is always shown, rewritten in place)
    -h, --help        this text

Exit codes: 0 success, 1 a run failed or the files could not be written,
2 a usage or scene error.
";

/// Entry point for the binary: `Some(exit code)` for `chart …`, else `None`.
pub fn main(args: &[String]) -> Option<i32> {
    if args.first().map(String::as_str) != Some("chart") {
        return None;
    }
    if args[1..].iter().any(|a| a == "--help" || a == "-h") {
        print!("{CHART_HELP}");
        return Some(0);
    }
    // usage and scene errors exit 2, a failed run 1
    let checked = parse(&args[1..]).and_then(|o| {
        let kp = (!o.kp.is_empty()).then_some(o.kp.as_slice());
        crate::cli::opts::check_scene(&o.scene, &Default::default(), kp).map(|_| o)
    });
    let o = match checked {
        Ok(o) => o,
        Err(e) => {
            eprintln!("flexplant: {e}");
            return Some(2);
        }
    };
    Some(match run(&o) {
        Ok(s) => {
            eprintln!("flexplant: {s}");
            0
        }
        Err(e) => {
            eprintln!("flexplant: {e}");
            1
        }
    })
}
