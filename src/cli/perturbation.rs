//! The perturbation commands of the `flexplant` CLI, as library functions:
//! [`simulate`] (`flexplant simulate SCENE --fidelity perturbation …`, its
//! options parsed by [`crate::cli`] like the nonlinear run's) and [`modes`]
//! (`flexplant modes SCENE --out FREQS.csv [--stiffening CASE] [--kp K1,K2]
//! [--free] [--plot FILE.svg]`: joints locked, closed loop with Kp, joints
//! free, [`frequencies_with`]).
//!
//! The CSV columns of `simulate` are those of the nonlinear run
//! ([`crate::engine::output::Probe`]): time, e[i], tau[i] per joint, P.x,
//! P.y, P.v per output point.

use std::io::{self, Write};
use std::path::Path;
use std::time::{Duration, Instant};

use crate::engine::output::{CsvWriter, Probe, Record};
use crate::engine::scene::{MechanismScene, Overrides};
use crate::scene::Scene;

use crate::perturbation::linearize::{Linearizer, PerturbationError, Tables};
use crate::perturbation::modes::{active_dofs, eigenvalues_at, signed_frequency};
use crate::perturbation::solver::{Config, Outputs, Perturbation};
use crate::perturbation::{Settings, Stiffening};

/// Settings of a perturbation run.
#[derive(Clone, Debug, PartialEq)]
pub struct RunOptions {
    /// End time [s] (start at rest at 0).
    pub t_end: f64,
    /// Integration step [s] (also the output interval).
    pub step: f64,
    /// Linearisation grid step [s].
    pub grid: f64,
    pub config: Config,
}

impl RunOptions {
    /// From the scene's `[simulation]` and `[perturbation]` settings.
    pub fn from_scene(scene: &MechanismScene, settings: &Settings) -> RunOptions {
        RunOptions {
            t_end: scene.simulation.t_end,
            step: scene.simulation.step,
            grid: settings.grid,
            config: Config {
                stiffening: settings.stiffening,
                kp: vec![0.0; scene.mechanism.n_actuators()],
                internal_excitation: true,
                rho_inf: scene.simulation.rho_inf,
                n_omega: 3,
            },
        }
    }
}

/// Timing of a perturbation run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Summary {
    /// Nominal motion + linearisation tables + modes.
    pub setup: Duration,
    /// Time integration and output.
    pub integration: Duration,
    pub grid_points: usize,
    pub steps: usize,
}

/// Why a perturbation run stopped.
#[derive(Debug)]
pub enum RunError {
    Setup(PerturbationError),
    /// The LTV state diverged (message names the time and the negative
    /// stiffness).
    Diverged {
        time: f64,
        message: String,
    },
    Io(io::Error),
}

impl std::fmt::Display for RunError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RunError::Setup(e) => write!(f, "perturbation set-up failed: {e}"),
            RunError::Diverged { message, .. } => f.write_str(message),
            RunError::Io(e) => write!(f, "cannot write results: {e}"),
        }
    }
}

impl std::error::Error for RunError {}

/// Build the linearisation tables and the simulation of `opts`.
pub fn prepare(
    scene: &MechanismScene,
    opts: &RunOptions,
) -> Result<Perturbation, PerturbationError> {
    let mut lin = Linearizer::new(scene)?;
    let tab = Tables::build(&mut lin, 0.0, opts.grid, opts.t_end)?;
    Perturbation::new(lin, tab, opts.config.clone())
}

/// Integrate the perturbation model over [0, t_end] with constant step,
/// calling `sink` with every CSV row (t = 0 included).
///
/// Contract: rows are those of [`Outputs::csv_row`]; inputs δu = 0, σ_in = 0;
/// a diverging state stops the run with [`RunError::Diverged`] after the
/// rows up to the last good time have been written.
pub fn run_perturbation(
    scene: &MechanismScene,
    opts: &RunOptions,
    sink: &mut dyn FnMut(&[f64]) -> io::Result<()>,
) -> Result<Summary, RunError> {
    let start = Instant::now();
    let mut p = prepare(scene, opts).map_err(RunError::Setup)?;
    let setup = start.elapsed();
    let mech = &scene.mechanism;
    let mut out = Outputs::new(
        p.lin.nominal.joints.len(),
        mech.outputs().len(),
        opts.config.n_omega,
    );
    let mut row = Vec::new();
    let has_z = crate::engine::output::z_columns(mech);
    p.sample(&mut out);
    out.csv_row(0.0, &has_z, &mut row);
    sink(&row).map_err(RunError::Io)?;
    let n = ((opts.t_end / opts.step) - 1e-9).ceil().max(1.0) as usize;
    for k in 1..=n {
        let t_next = if k == n {
            opts.t_end
        } else {
            k as f64 * opts.step
        };
        let h = t_next - p.state.t;
        p.step(h, t_next).map_err(|d| RunError::Diverged {
            time: d.time,
            message: d.message,
        })?;
        p.sample(&mut out);
        out.csv_row(p.state.t, &has_z, &mut row);
        sink(&row).map_err(RunError::Io)?;
    }
    Ok(Summary {
        setup,
        integration: start.elapsed() - setup,
        grid_points: p.tab.len(),
        steps: n,
    })
}

/// As [`run_perturbation`], keeping the rows in memory; a divergence
/// returns the rows so far with the error.
pub fn record_perturbation(
    scene: &MechanismScene,
    opts: &RunOptions,
) -> (Record, Result<Summary, RunError>) {
    let mut rec = Record {
        names: Probe::new(scene).names().to_vec(),
        rows: Vec::new(),
    };
    let res = run_perturbation(scene, opts, &mut |r| {
        rec.rows.push(r.to_vec());
        Ok(())
    });
    (rec, res)
}

/// Most steps of one `flexplant simulate` run (a documented limit:
/// `t_end / step` ≤ 10⁶).
pub const MAX_RUN_STEPS: f64 = 1e6;

/// Check a run of `t_end` [s] in steps of `step` [s] against the documented
/// limits before anything is built: at most [`MAX_RUN_STEPS`] steps and, if
/// the scene has a nominal motion for every joint (the perturbation run
/// builds its tables on this grid; the nonlinear run, which builds none,
/// keeps its nominal dynamics' Newton starts on it), at most
/// [`Tables::point_limit`] grid points of `[perturbation] grid`. Errors name
/// the scene file, the line and the field (`simulation.t_end`,
/// `perturbation.grid`; the values may come from the command line).
pub fn check_run(
    scene: &Scene,
    ms: &MechanismScene,
    settings: &Settings,
    t_end: f64,
    step: f64,
) -> Result<(), crate::scene::SceneError> {
    let steps = (t_end / step).ceil();
    if steps.is_nan() || steps > MAX_RUN_STEPS {
        return Err(crate::scene::SceneError::field(
            scene,
            "simulation.t_end",
            format!(
                "t_end = {t_end} s in steps of {step} s is {steps:e} steps, more than the limit of {MAX_RUN_STEPS:e} (choose a larger step or a shorter run)"
            ),
        ));
    }
    if let Ok(lin) = Linearizer::new(ms) {
        let points = Tables::planned_points(&lin.nominal, 0.0, settings.grid, t_end);
        let limit = Tables::point_limit(lin.bytes_per_point());
        if points.is_nan() || points > limit as f64 {
            return Err(crate::scene::SceneError::field(
                scene,
                "perturbation.grid",
                format!(
                    "grid = {} s over t_end = {t_end} s needs {points:.4e} grid points of the linearisation tables ({} bytes each), more than the limit of {limit} (choose a coarser grid or a shorter run)",
                    settings.grid,
                    lin.bytes_per_point()
                ),
            ));
        }
    }
    Ok(())
}

/// Whether the nonlinear run can apply the feedforward: every joint has a
/// nominal motion (else the reason: the scene is then run with the
/// actuator inputs held at 0).
pub fn feedforward(ms: &MechanismScene) -> Result<(), String> {
    crate::perturbation::linearize::NominalMotion::from_scene(ms)
        .map(|_| ())
        .map_err(|e| e.0)
}

/// `flexplant simulate --fidelity nonlinear` of a scene with a nominal
/// motion for every joint: the FMU's `nonlinear` fidelity
/// ([`crate::mechanism::MechanismModel`], Kp = 0), u = u0(t) + δu with δu = 0
/// on the actuated joints (u0 the exact rigid-link inverse dynamics of the
/// nominal motion), prescribed joints prescribed, started on the nominal
/// motion at t = 0, stepped from t to t + h with communication step =
/// internal step h = `step` [s] (t accumulated; the last step ends at
/// `t_end`), ρ∞ = `rho_inf`; the time column is k·step.
/// Calls `sink` with every CSV row (t = 0 included) and `progress` with
/// the simulated time about every 10 % of the steps. Returns the number of
/// steps; errors (with the rows up to the last good time written): the
/// set-up, a failed step. The row reads e, τ, the positions and v only: the
/// plant builds no linearisation or frequency tables and solves no nominal
/// kinematics ([`crate::mechanism::Needs`]).
pub fn run_nonlinear_plant(
    ms: &MechanismScene,
    settings: &Settings,
    t_end: f64,
    step: f64,
    rho_inf: f64,
    sink: &mut dyn FnMut(&[f64]) -> io::Result<()>,
    progress: &mut dyn FnMut(f64),
) -> Result<(usize, usize), String> {
    let has_z = crate::engine::output::z_columns(&ms.mechanism);
    run_plant(
        ms,
        settings,
        crate::mechanism::Fidelity::Nonlinear,
        crate::mechanism::Needs {
            tables: false,
            nominal_positions: false,
        },
        t_end,
        step,
        rho_inf,
        &mut |inst, t, row| inst.csv_row(t, &has_z, row),
        sink,
        progress,
    )
}

/// A mechanism FMU plant ([`crate::mechanism::MechanismModel`], Kp = 0, δu = 0,
/// started at t = 0 as the FMU starts) in `fidelity`, stepped from t to
/// t + h with communication step = internal step h = `step` [s] (t
/// accumulated; the last step ends at `t_end`), ρ∞ = `rho_inf`, doing the
/// work of the outputs `needs` names only; `row`
/// writes the CSV row of the instance at output time k·step, `sink` takes
/// it (t = 0 included), `progress` gets the simulated time about every
/// 10 % of the steps. Returns the steps and the Newton iterations (0
/// outside the nonlinear fidelity); errors (with the rows up to the last
/// good time written): the set-up, a failed step.
#[allow(clippy::too_many_arguments)]
pub fn run_plant(
    ms: &MechanismScene,
    settings: &Settings,
    fidelity: crate::mechanism::Fidelity,
    needs: crate::mechanism::Needs,
    t_end: f64,
    step: f64,
    rho_inf: f64,
    row_of: &mut dyn FnMut(&crate::mechanism::MechanismInstance, f64, &mut Vec<f64>),
    sink: &mut dyn FnMut(&[f64]) -> io::Result<()>,
    progress: &mut dyn FnMut(f64),
) -> Result<(usize, usize), String> {
    use crate::plant::{NoLog, PlantInstance, PlantModel};
    let what = format!("{fidelity:?}").to_lowercase();
    let model = crate::mechanism::MechanismModel::from_parts(ms.clone(), *settings)
        .map_err(|e| format!("{what} set-up failed: {e}"))?;
    let d = model.description();
    let vr = |name: &str| {
        d.value_reference(name)
            .ok_or_else(|| format!("internal: no variable {name}"))
    };
    let mut values = model.start_values();
    values[vr("fidelity")?] = fidelity.item();
    values[vr("maxStep")?] = step;
    values[vr("rhoInf")?] = rho_inf;
    let mut inst = model.new_instance();
    inst.set_needs(needs);
    inst.set_experiment(0.0, Some(t_end));
    inst.initialize(0.0, &mut values)
        .map_err(|e| format!("{what} set-up failed: {e}"))?;
    let mut row = Vec::new();
    row_of(&inst, 0.0, &mut row);
    sink(&row).map_err(|e| format!("cannot write results: {e}"))?;
    let n = ((t_end / step) - 1e-9).ceil().max(1.0) as usize;
    let every = n.div_ceil(10).max(1);
    let mut t = 0.0;
    for k in 1..=n {
        // the same h every step (the iteration matrix is reused while h is
        // unchanged; an importer stepping t += h takes the same steps), the
        // last one to t_end
        let h = if k < n { step } else { t_end - t };
        let t_next = t + h;
        inst.do_step(t, h, &mut values, &mut NoLog)
            .map_err(|e| match e {
                crate::plant::StepError::Input(m) => m,
                crate::plant::StepError::Diverged { time, message } => {
                    format!("simulation failed at t = {time} s: {message}")
                }
            })?;
        t = t_next;
        // the time column is the output time k·step
        row_of(
            &inst,
            if k == n { t_end } else { k as f64 * step },
            &mut row,
        );
        sink(&row).map_err(|e| format!("cannot write results: {e}"))?;
        if k % every == 0 || k == n {
            progress(t);
        }
    }
    Ok((n, inst.newton_iterations().unwrap_or(0)))
}

/// The columns of a constrained run (`simulate --joints prescribed`):
/// time [s], tau[i] per joint hinge [N m] (the reactions of the prescribed
/// joints), per output point P: P.x, P.y, (P.z), P.dx, P.dy, (P.dz) [m]
/// (position and its deviation from the rigid nominal position; z where
/// [`crate::engine::output::z_columns`]).
pub fn constrained_names(ms: &MechanismScene) -> Vec<String> {
    let has_z = crate::engine::output::z_columns(&ms.mechanism);
    let mut names = vec!["time".to_string()];
    names.extend((1..=ms.joints.len()).map(|i| format!("tau[{i}]")));
    for (p, &z) in ms.mechanism.outputs().iter().zip(&has_z) {
        let axes: &[&str] = if z { &["x", "y", "z"] } else { &["x", "y"] };
        for pre in ["", "d"] {
            names.extend(axes.iter().map(|a| format!("{}.{pre}{a}", p.name)));
        }
    }
    names
}

/// The row of [`constrained_names`] from the outputs of `inst` at t [s].
pub fn constrained_row(
    inst: &crate::mechanism::MechanismInstance,
    has_z: &[bool],
    t: f64,
    row: &mut Vec<f64>,
) {
    let out = inst.outputs();
    row.clear();
    row.push(t);
    row.extend_from_slice(&out.tau);
    for (p, &z) in out.points.iter().zip(has_z) {
        let k = if z { 3 } else { 2 };
        row.extend_from_slice(&p.r[..k]);
        row.extend_from_slice(&p.dr[..k]);
    }
}

/// Load a mechanism scene with overrides and its `[perturbation]` settings.
pub fn load(path: &Path, overrides: &Overrides) -> Result<(MechanismScene, Settings), String> {
    let scene = Scene::load(path).map_err(|e| e.to_string())?;
    let settings = Settings::from_scene(&scene).map_err(|e| e.to_string())?;
    let mech = crate::engine::scene::load(&scene, overrides).map_err(|e| e.to_string())?;
    Ok((mech, settings))
}

/// `flexplant simulate SCENE --fidelity perturbation …` ([`crate::cli`]
/// parses the options into `opts`): write the CSV to `out`; returns a
/// one-line summary for stderr.
///
/// Errors (message for the user): set-up failures and divergence (naming
/// the time and the negative stiffness; the rows up to it are written).
pub fn simulate(
    scene: &MechanismScene,
    opts: &RunOptions,
    out: &mut dyn Write,
) -> Result<String, String> {
    let names = Probe::new(scene).headers();
    let mut w = CsvWriter::new(out, &names).map_err(|e| e.to_string())?;
    let res = run_perturbation(scene, opts, &mut |r| w.row(r));
    w.finish().map_err(|e| e.to_string())?;
    let s = res.map_err(|e| e.to_string())?;
    Ok(format!(
        "perturbation ({}): nominal motion and {} linearisation points in {:.3} s, {} steps in {:.3} s",
        opts.config.stiffening.name(),
        s.grid_points,
        s.setup.as_secs_f64(),
        s.steps,
        s.integration.as_secs_f64()
    ))
}

/// Natural frequencies along the trajectory: one row per grid time with
/// the lowest `k` signed frequencies (negative = growth rate of an
/// instability) [rad/s].
#[derive(Clone, Debug, PartialEq)]
pub struct FrequencyTable {
    pub stiffening: Stiffening,
    pub times: Vec<f64>,
    /// k per row.
    pub omega: Vec<Vec<f64>>,
    /// First time with a negative eigenvalue and that ω² [rad²/s²].
    pub first_unstable: Option<(f64, f64)>,
}

/// Frequencies of `stiffening` along the scene's nominal trajectory on the
/// grid (joints locked: constrained modes; Kp = 0).
pub fn frequencies(
    scene: &MechanismScene,
    grid: f64,
    stiffening: Stiffening,
    k: usize,
) -> Result<FrequencyTable, PerturbationError> {
    let na = scene.mechanism.n_actuators();
    frequencies_with(scene, grid, stiffening, k, &vec![0.0; na], false)
}

/// Which DOFs the frequencies of [`frequencies_with`] move (slide 18).
pub fn mode_case(kp: &[f64], free: bool) -> &'static str {
    if free {
        "joints free"
    } else if kp.iter().any(|k| *k > 0.0) {
        "closed loop (Kp inside K)"
    } else {
        "joints locked"
    }
}

/// Frequencies along the trajectory for the cases of slide 18: joints
/// locked (`kp` = 0, `free` = false), closed loop (the symmetric K_S0 with
/// diag(Kp) on the actuated joints, `kp` [N m/rad] per actuator: those
/// joints move, joints without Kp stay locked), or joints free (`free`:
/// every DOF moves, rigid-body joint modes included; |ω²| below 1e-9 of the
/// largest is reported as 0).
pub fn frequencies_with(
    scene: &MechanismScene,
    grid: f64,
    stiffening: Stiffening,
    k: usize,
    kp_act: &[f64],
    free: bool,
) -> Result<FrequencyTable, PerturbationError> {
    let mut lin = Linearizer::new(scene)?;
    let tab = Tables::build(&mut lin, 0.0, grid, scene.simulation.t_end)?;
    let mech = &scene.mechanism;
    let flexible: Vec<bool> = mech
        .dofs()
        .iter()
        .map(|d| d.kind == crate::engine::model::DofKind::Flexible)
        .collect();
    if kp_act.len() != mech.n_actuators() {
        return Err(PerturbationError(format!(
            "{} gains Kp given (expected one per actuator: {})",
            kp_act.len(),
            mech.n_actuators()
        )));
    }
    let mut kp = vec![0.0; flexible.len()];
    for (a, &d) in mech.actuated_joints().iter().enumerate() {
        kp[d] = kp_act[a];
    }
    let active = if free {
        (0..flexible.len()).collect()
    } else {
        active_dofs(&flexible, &kp)
    };
    let k = k.min(active.len());
    let mut times = Vec::new();
    let mut omega = Vec::new();
    let mut first_unstable = None;
    for i in 0..tab.len() {
        let mut ev = eigenvalues_at(&tab, i, stiffening.terms(), &kp, &active)?;
        if free {
            let big = ev.iter().fold(0.0f64, |a, b| a.max(b.abs()));
            for l in ev.iter_mut().filter(|l| l.abs() <= 1e-9 * big) {
                *l = 0.0;
            }
        }
        if first_unstable.is_none() && ev[0] < 0.0 {
            first_unstable = Some((tab.time(i), ev[0]));
        }
        times.push(tab.time(i));
        omega.push(ev[..k].iter().map(|&l| signed_frequency(l)).collect());
    }
    Ok(FrequencyTable {
        stiffening,
        times,
        omega,
        first_unstable,
    })
}

impl FrequencyTable {
    pub fn write_csv(&self, out: &mut dyn Write) -> io::Result<()> {
        let k = self.omega.first().map_or(0, Vec::len);
        let mut names = vec!["time".to_string()];
        names.extend((1..=k).map(|i| format!("omega[{i}]")));
        let mut w = CsvWriter::new(out, &names)?;
        let mut row = Vec::with_capacity(k + 1);
        for (t, o) in self.times.iter().zip(&self.omega) {
            row.clear();
            row.push(*t);
            row.extend_from_slice(o);
            w.row(&row)?;
        }
        w.finish().map(|_| ())
    }
}

/// An SVG line plot of ω1 along the trajectory for several tables (one
/// curve each; negative values are drawn at 0 with the unstable stretch
/// marked red).
pub fn plot_svg(tables: &[FrequencyTable], title: &str) -> String {
    let (w, h, m) = (720.0, 420.0, 60.0);
    let t_max = tables
        .iter()
        .flat_map(|t| t.times.last().copied())
        .fold(1e-9, f64::max);
    let w_max = tables
        .iter()
        .flat_map(|t| t.omega.iter().map(|o| o[0]))
        .fold(1e-9, f64::max)
        * 1.1;
    let sx = |t: f64| m + (w - 2.0 * m) * t / t_max;
    let sy = |v: f64| h - m - (h - 2.0 * m) * v.max(0.0) / w_max;
    let colors = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b"];
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" font-family=\"sans-serif\" font-size=\"12\">\n\
         <rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n\
         <text x=\"{}\" y=\"20\" text-anchor=\"middle\" font-size=\"14\">{}</text>\n\
         <line x1=\"{m}\" y1=\"{}\" x2=\"{}\" y2=\"{}\" stroke=\"black\"/>\n\
         <line x1=\"{m}\" y1=\"{m}\" x2=\"{m}\" y2=\"{}\" stroke=\"black\"/>\n\
         <text x=\"{}\" y=\"{}\" text-anchor=\"middle\">t [s]</text>\n\
         <text x=\"15\" y=\"{}\" transform=\"rotate(-90 15 {})\" text-anchor=\"middle\">omega1 [rad/s]</text>\n",
        w / 2.0,
        title,
        h - m,
        w - m,
        h - m,
        h - m,
        w / 2.0,
        h - 15.0,
        h / 2.0,
        h / 2.0
    );
    for i in 0..=5 {
        let t = t_max * i as f64 / 5.0;
        let v = w_max * i as f64 / 5.0;
        s += &format!(
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{:.1}</text>\n<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{:.2}</text>\n",
            sx(t),
            h - m + 16.0,
            t,
            m - 5.0,
            sy(v) + 4.0,
            v
        );
    }
    for (c, tab) in tables.iter().enumerate() {
        let color = colors[c % colors.len()];
        let pts: Vec<String> = tab
            .times
            .iter()
            .zip(&tab.omega)
            .map(|(t, o)| format!("{:.2},{:.2}", sx(*t), sy(o[0])))
            .collect();
        s += &format!(
            "<polyline fill=\"none\" stroke=\"{color}\" stroke-width=\"2\" points=\"{}\"/>\n",
            pts.join(" ")
        );
        for (t, o) in tab.times.iter().zip(&tab.omega) {
            if o[0] < 0.0 {
                s += &format!(
                    "<circle cx=\"{:.2}\" cy=\"{:.2}\" r=\"1.5\" fill=\"red\"/>\n",
                    sx(*t),
                    sy(0.0)
                );
            }
        }
        let label = match tab.first_unstable {
            Some((t, l)) => format!(
                "{} (unstable from t = {t:.2} s, omega^2 = {l:.2})",
                tab.stiffening.name()
            ),
            None => tab.stiffening.name().to_string(),
        };
        s += &format!(
            "<text x=\"{:.1}\" y=\"{:.1}\" fill=\"{color}\">{label}</text>\n",
            m + 10.0,
            m + 16.0 * (c as f64 + 1.0)
        );
    }
    s += "</svg>\n";
    s
}

/// `flexplant modes SCENE --out FREQS.csv [--stiffening CASE] [--plot
/// FILE.svg]`: write the frequency table (and a plot of ω1 for the chosen
/// variant and, for comparison, `noGeometric`); returns a summary line
/// (naming the first unstable time, if any).
pub fn modes(
    path: &Path,
    overrides: &Overrides,
    stiffening: Option<Stiffening>,
    out: &mut dyn Write,
    plot: Option<&Path>,
) -> Result<String, String> {
    modes_with(path, overrides, stiffening, None, false, out, plot, false)
}

/// [`modes`] for the cases of [`frequencies_with`] (`kp` per actuator
/// [N m/rad], `free`); `progress`: `--progress`.
#[allow(clippy::too_many_arguments)]
pub fn modes_with(
    path: &Path,
    overrides: &Overrides,
    stiffening: Option<Stiffening>,
    kp: Option<&[f64]>,
    free: bool,
    out: &mut dyn Write,
    plot: Option<&Path>,
    progress: bool,
) -> Result<String, String> {
    let (scene, settings) = load(path, overrides)?;
    let st = stiffening.unwrap_or(settings.stiffening);
    let zeros = vec![0.0; scene.mechanism.n_actuators()];
    let kp = kp.unwrap_or(&zeros);
    let case = mode_case(kp, free);
    let extra = plot.is_some() && st != Stiffening::NoGeometric;
    let mut bar = crate::cli::progress::Progress::new("modes", 1 + extra as usize, progress);
    bar.next(&format!(
        "nominal motion, linearisation and frequency tables ({}, grid {} s)",
        st.name(),
        settings.grid
    ));
    let tab =
        frequencies_with(&scene, settings.grid, st, 6, kp, free).map_err(|e| e.to_string())?;
    tab.write_csv(out).map_err(|e| e.to_string())?;
    if let Some(p) = plot {
        let mut curves = vec![tab.clone()];
        if st != Stiffening::NoGeometric {
            bar.next("the noGeometric curve of the plot");
            curves.push(
                frequencies_with(&scene, settings.grid, Stiffening::NoGeometric, 1, kp, free)
                    .map_err(|e| e.to_string())?,
            );
        }
        let title = format!("{}: first natural frequency, {case}", scene.name);
        std::fs::write(p, plot_svg(&curves, &title))
            .map_err(|e| format!("{}: {e}", p.display()))?;
    }
    bar.finish();
    Ok(match tab.first_unstable {
        Some((t, l)) => format!(
            "modes ({}, {case}): {} times; unstable from t = {t:.3} s (negative stiffness omega^2 = {l:.4} rad^2/s^2)",
            st.name(),
            tab.times.len()
        ),
        None => format!(
            "modes ({}, {case}): {} times, all stable",
            st.name(),
            tab.times.len()
        ),
    })
}

/// Options of `modes`: `--elements N`, `--stiffening CASE`, `--kp K1,K2`,
/// `--free`, `--out FILE`, `--plot FILE`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Args {
    pub command: String,
    pub scene: std::path::PathBuf,
    pub stiffening: Option<Stiffening>,
    pub out: Option<std::path::PathBuf>,
    pub plot: Option<std::path::PathBuf>,
    pub overrides: Overrides,
    /// `--kp K1,K2`: closed-loop frequencies [N m/rad per actuator].
    pub kp: Option<Vec<f64>>,
    /// `--free`: joints-free frequencies.
    pub free: bool,
    /// `--progress`: a progress line on stderr also when it is not a
    /// terminal ([`crate::cli::progress`]).
    pub progress: bool,
}

/// Parse `COMMAND SCENE [--option value]...`.
pub fn parse_args(args: &[String]) -> Result<Args, String> {
    let mut it = args.iter();
    let command = it
        .next()
        .ok_or("expected a command (simulate, modes)")?
        .clone();
    let scene = it
        .next()
        .ok_or(format!("{command}: expected a scene file"))?
        .into();
    let mut a = Args {
        command,
        scene,
        ..Args::default()
    };
    while let Some(flag) = it.next() {
        let mut value = || {
            it.next()
                .cloned()
                .ok_or_else(|| format!("{flag}: expected a value"))
        };
        match flag.as_str() {
            "--stiffening" => {
                let v = value()?;
                a.stiffening = Some(Stiffening::from_name(&v).ok_or_else(|| {
                    format!(
                        "--stiffening {v}: expected one of {}",
                        Stiffening::ALL.map(Stiffening::name).join(", ")
                    )
                })?)
            }
            "--out" => a.out = Some(value()?.into()),
            "--plot" => a.plot = Some(value()?.into()),
            "--kp" => {
                let v = value()?;
                a.kp = Some(
                    v.split(',')
                        .map(|x| {
                            x.trim()
                                .parse::<f64>()
                                .ok()
                                .filter(|k| *k >= 0.0 && k.is_finite())
                        })
                        .collect::<Option<Vec<f64>>>()
                        .ok_or_else(|| {
                            format!("--kp {v}: expected non-negative gains K1,K2,... [N m/rad]")
                        })?,
                )
            }
            "--free" => a.free = true,
            "--progress" => a.progress = true,
            "--elements" => {
                let v = value()?;
                a.overrides.elements = Some(
                    v.parse()
                        .map_err(|_| format!("--elements {v}: expected a positive integer"))?,
                )
            }
            other => return Err(format!("unknown option `{other}`")),
        }
    }
    Ok(a)
}

/// Run `modes`; `None` for another command (`simulate` is [`crate::cli`]'s).
/// The message is the summary (Ok) or the error (Err, exit non-zero).
pub fn run_command(a: &Args) -> Option<Result<String, String>> {
    let open = |p: &Option<std::path::PathBuf>| -> Result<Box<dyn Write>, String> {
        Ok(match p {
            Some(p) => Box::new(io::BufWriter::new(
                std::fs::File::create(p).map_err(|e| format!("{}: {e}", p.display()))?,
            )),
            None => Box::new(io::stdout().lock()),
        })
    };
    match a.command.as_str() {
        "modes" => Some(open(&a.out).and_then(|mut w| {
            modes_with(
                &a.scene,
                &a.overrides,
                a.stiffening,
                a.kp.as_deref(),
                a.free,
                &mut w,
                a.plot.as_deref(),
                a.progress,
            )
        })),
        _ => None,
    }
}

/// The text of `flexplant modes --help`.
pub const MODES_HELP: &str = "\
flexplant modes: natural frequencies along the nominal trajectory (slides 10, 18)

USAGE:
    flexplant modes SCENE --out FREQS.csv [--stiffening CASE] [--kp K1,K2] [--free]
                    [--plot FILE.svg] [--elements N] [--progress]

One row per grid time: time, omega[1..6] [rad/s] of det(-w^2 M0 + K_S) = 0 with
K_S the symmetric part of the variant's stiffness (a negative value is the growth
rate of an instability, negative stiffness). Cases (slide 18):
    (default)             joints locked: constrained modes of the flexible DOFs
    --kp K1,K2,...        closed loop: Kp [N m/rad] per actuator added to K_S on the
                          actuated joints, which then move (joints without Kp stay locked)
    --free                joints free: every DOF moves (rigid joint modes at 0)

OPTIONS:
    --out FILE            CSV (default: standard output)
    --stiffening CASE     full | quasiStatic | noRotation | static | noGeometric
    --plot FILE.svg       omega1 along the trajectory (and noGeometric for comparison)
    --elements N          elements of every [[links]] entry
    --progress            a progress line per table on stderr also when it is not a
                          terminal (on a terminal it is always shown, rewritten in place)
";

/// Entry point for the `flexplant` binary: handles `modes` (returns the exit
/// code), `None` for every other command line (left to [`crate::cli`]).
pub fn main(args: &[String]) -> Option<i32> {
    if args.first().map(String::as_str) != Some("modes") {
        return None;
    }
    if args.iter().any(|a| a == "--help" || a == "-h") {
        print!("{MODES_HELP}");
        return Some(0);
    }
    let normalised: Vec<String> = args
        .iter()
        .flat_map(|a| match a.split_once('=') {
            Some((f, v)) if f.starts_with("--") => vec![f.to_string(), v.to_string()],
            _ => vec![a.clone()],
        })
        .collect();
    // usage and scene errors exit 2, a failed run 1
    let checked = parse_args(&normalised).and_then(|a| {
        crate::cli::opts::check_scene(&a.scene, &a.overrides, a.kp.as_deref()).map(|_| a)
    });
    let a = match checked {
        Ok(a) => a,
        Err(e) => {
            eprintln!("flexplant: {e}");
            return Some(2);
        }
    };
    let result = run_command(&a).unwrap_or_else(|| Err(format!("unknown command `{}`", a.command)));
    Some(match result {
        Ok(summary) => {
            eprintln!("flexplant: {summary}");
            0
        }
        Err(e) => {
            eprintln!("flexplant: {e}");
            1
        }
    })
}
