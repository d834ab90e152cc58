//! The `flexplant` command line: argument parsing and the commands. The
//! binary (`src/bin/flexplant.rs`) only forwards `std::env::args` to [`main`].
//!
//! Exit codes: 0 success, 1 the simulation failed or results could not be
//! written, 2 a usage or scene error (scene errors read
//! `file:line: field `name`: message`).

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

pub mod bode;
pub mod chart;
pub mod linearize;
pub mod opts;
pub mod perturbation;
pub mod progress;

use crate::engine::output::{run_nonlinear, CsvWriter, Probe, Progress, RunOptions};
use crate::engine::scene::{self as mscene, MechanismScene, Overrides};
use crate::perturbation::{Settings, Stiffening};
use crate::scene::{PlantKind, Scene};

/// The text of `flexplant --help`.
pub const HELP: &str = "\
flexplant: plant models of flexible manipulators

USAGE:
    flexplant simulate SCENE --out FILE [OPTIONS]
    flexplant modes SCENE --out FREQS.csv [--stiffening CASE] [--kp K1,K2] [--free] [--plot FILE.svg]
    flexplant chart SCENE --out DIR [--t-end T] [--step H] [--max-modes N] [--kp K1,K2]
    flexplant linearize SCENE --out FILE.npz|FILE.mat [--stiffening CASE] [--kp K1,K2]
    flexplant bode SCENE --out DIR [--time T...] [--input I] [--output J] [--controller FILE]
    flexplant COMMAND --help      every option of COMMAND
    flexplant --help | --version

COMMANDS:
    simulate    integrate a mechanism scene ([plant] kind = \"mechanism\") from rest
                and write the result as CSV; the nonlinear run is the FMU's
                nonlinear fidelity: actuators driven by the feedforward u0(t)
                of the nominal motion (held at u = 0 when a joint has none)
    modes       natural frequencies along the nominal trajectory (time, omega[1..k]
                [rad/s]); a negative stiffness is reported as instability
    chart       speed versus accuracy: maximum tip error and CPU time versus the
                number of AMI modes (MDM, MAM, frozen modes), with the perturbation
                and nonlinear runs as references; writes DIR/chart.csv and chart.svg
                (PNG: python3 examples/chart.py DIR)
    linearize   the perturbation model along the trajectory as data (.npz with an
                ltv scene beside it, or MATLAB .mat); `flexplant linearize --help`
    bode        frequency response of the model frozen at times T, with a
                controller: gain and phase margins; CSV + PNG (`flexplant bode --help`)

SIMULATE OPTIONS:
    --out FILE            result CSV (`-`: standard output)         [required]
    --fidelity F          nonlinear (default) | perturbation (the LTV model along
                          the nominal rigid motion, [perturbation] grid; ami runs
                          through the FMU and `chart`); every option below applies
                          to both
    --stiffening CASE     perturbation terms: full (default) | quasiStatic |
                          noRotation | static | noGeometric (perturbation only)
    --t-end T             end time [s]          (default: [simulation] t_end)
    --step H              integrator step [s]   (default: [simulation] step)
    --elements N          elements of every [[links]] entry (default: the scene's)
    --mass M              beam mass model: consistent (linear) | lumped |
                          cubic (configuration-dependent) (default: [model] mass)
    --rho-inf R           generalised-alpha spectral radius in [0, 1]
                          (default: [simulation] rho_inf)
    --joints J            actuated (default: the scene as it is) | prescribed: the
                          constrained application (slide 6, case 1): every
                          actuated joint follows its nominal motion exactly;
                          columns time [s], tau[i] [N.m] (the joint torques),
                          per output point P.x, P.y, P.z, P.dx, P.dy, P.dz [m]
                          (deviation from the rigid nominal position; z in
                          spatial scenes)
    --newton-tol R        Newton convergence of the nonlinear run: every
                          |dq_k| <= R/10 + R |q_k| [m or rad], dq_k the
                          displacement of the acceleration increment over
                          max(step, 3 ms) (default 1e-9, i.e. atol 1e-10,
                          rtol 1e-9; nonlinear only)
    --quiet               no progress lines on standard error
    -h, --help            this text

RESULT COLUMNS (header cells `name [unit]`, e.g. `tau[1] [N.m]`):
    time [s]; per joint hinge i: e[i] [rad] and tau[i] [N.m] (reaction torque of a
    prescribed hinge, input of an actuated one); per output point P: P.x, P.y [m]
    and P.v [m], the transverse deflection in the frame of the first joint.

EXIT CODES:
    0 success; 1 the run failed (the rows up to the failure are written) or the
    result could not be written; 2 a usage or scene error (scene errors read
    `file:line: field `name`: message`). The same in every command.

EXAMPLE:
    flexplant simulate examples/one_link/scene.toml --fidelity nonlinear --out one_link.csv
";

/// Parsed `simulate` arguments.
#[derive(Clone, Debug, PartialEq)]
pub struct SimulateArgs {
    pub scene: PathBuf,
    pub out: PathBuf,
    pub fidelity: Fidelity,
    pub t_end: Option<f64>,
    pub step: Option<f64>,
    pub rho_inf: Option<f64>,
    /// Terms of the perturbation model (`--fidelity perturbation`).
    pub stiffening: Option<Stiffening>,
    /// `--newton-tol R`: Newton rtol = R, atol = R/10 [m or rad] (nonlinear).
    pub newton_tol: Option<f64>,
    /// `--joints prescribed`: every actuated joint prescribed by its
    /// nominal motion ([`mscene::prescribe_actuated_joints`]).
    pub prescribed_joints: bool,
    pub overrides: Overrides,
    pub quiet: bool,
}

/// The plant fidelity a run uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fidelity {
    Nonlinear,
    Perturbation,
    Ami,
}

/// A command line error (exit code 2).
#[derive(Clone, Debug, PartialEq)]
pub struct UsageError(pub String);

/// What the command line asks for.
#[derive(Clone, Debug, PartialEq)]
pub enum Command {
    Help,
    Version,
    Simulate(SimulateArgs),
}

/// Parse the arguments after the program name.
pub fn parse(args: &[String]) -> Result<Command, UsageError> {
    let err = |m: String| Err(UsageError(m));
    let Some(cmd) = args.first() else {
        return err("no command given (expected `simulate`; see `flexplant --help`)".into());
    };
    match cmd.as_str() {
        "-h" | "--help" | "help" => return Ok(Command::Help),
        "-V" | "--version" => return Ok(Command::Version),
        "simulate" => {}
        other => {
            return err(format!(
                "unknown command `{other}` (expected `simulate`; see `flexplant --help`)"
            ))
        }
    }
    let mut scene = None;
    let mut out = None;
    let mut fidelity = Fidelity::Nonlinear;
    let (mut t_end, mut step, mut rho_inf, mut stiffening) = (None, None, None, None);
    let mut newton_tol = None;
    let mut prescribed_joints = false;
    let mut overrides = Overrides::default();
    let mut quiet = false;
    let mut it = args[1..].iter();
    while let Some(a) = it.next() {
        let (flag, inline) = match a.split_once('=') {
            Some((f, v)) if f.starts_with("--") => (f, Some(v.to_string())),
            _ => (a.as_str(), None),
        };
        let mut value = |name: &str| -> Result<String, UsageError> {
            match inline.clone().or_else(|| it.next().cloned()) {
                Some(v) => Ok(v),
                None => Err(UsageError(format!("{name} needs a value"))),
            }
        };
        match flag {
            "-h" | "--help" => return Ok(Command::Help),
            "--out" | "-o" => out = Some(PathBuf::from(value(flag)?)),
            "--fidelity" => {
                fidelity = match value(flag)?.as_str() {
                    "nonlinear" => Fidelity::Nonlinear,
                    "perturbation" => Fidelity::Perturbation,
                    "ami" => Fidelity::Ami,
                    other => {
                        return err(format!(
                            "--fidelity `{other}` (expected nonlinear, perturbation or ami)"
                        ))
                    }
                }
            }
            "--stiffening" => {
                let v = value(flag)?;
                stiffening = Some(Stiffening::from_name(&v).ok_or_else(|| {
                    UsageError(format!(
                        "--stiffening `{v}` (expected one of {})",
                        Stiffening::ALL.map(Stiffening::name).join(", ")
                    ))
                })?)
            }
            "--t-end" => t_end = Some(positive(flag, &value(flag)?)?),
            "--step" => step = Some(positive(flag, &value(flag)?)?),
            "--newton-tol" => newton_tol = Some(positive(flag, &value(flag)?)?),
            "--joints" => {
                prescribed_joints = match value(flag)?.as_str() {
                    "prescribed" => true,
                    "actuated" => false,
                    other => {
                        return err(format!(
                            "--joints `{other}` (expected prescribed or actuated)"
                        ))
                    }
                }
            }
            "--rho-inf" => {
                let v = number(flag, &value(flag)?)?;
                if !(0.0..=1.0).contains(&v) {
                    return err(format!("--rho-inf {v} (expected a value in [0, 1])"));
                }
                rho_inf = Some(v);
            }
            "--elements" => {
                let v = value(flag)?;
                match v.parse::<usize>() {
                    Ok(n) if n >= 1 => overrides.elements = Some(n),
                    _ => return err(format!("--elements `{v}` (expected a whole number ≥ 1)")),
                }
            }
            "--mass" => {
                let v = value(flag)?;
                match mscene::mass_model_named(&v) {
                    Some(m) => overrides.mass = Some(m),
                    None => {
                        return err(format!(
                            "--mass `{v}` (expected consistent, lumped or cubic)"
                        ))
                    }
                }
            }
            "--quiet" | "-q" => quiet = true,
            f if f.starts_with('-') && f != "-" => {
                return err(format!("unknown option `{f}` (see `flexplant --help`)"))
            }
            _ if scene.is_none() => scene = Some(PathBuf::from(a)),
            _ => return err(format!("unexpected argument `{a}` (one scene file only)")),
        }
    }
    let Some(scene) = scene else {
        return err("simulate: no SCENE file given".into());
    };
    let Some(out) = out else {
        return err("simulate: --out FILE is required (use `--out -` for standard output)".into());
    };
    Ok(Command::Simulate(SimulateArgs {
        scene,
        out,
        fidelity,
        t_end,
        step,
        rho_inf,
        stiffening,
        newton_tol,
        prescribed_joints,
        overrides,
        quiet,
    }))
}

fn number(flag: &str, v: &str) -> Result<f64, UsageError> {
    v.parse::<f64>()
        .ok()
        .filter(|x| x.is_finite())
        .ok_or_else(|| UsageError(format!("{flag} `{v}` (expected a number)")))
}

fn positive(flag: &str, v: &str) -> Result<f64, UsageError> {
    let x = number(flag, v)?;
    if x > 0.0 {
        Ok(x)
    } else {
        Err(UsageError(format!(
            "{flag} {x} (expected a positive number)"
        )))
    }
}

/// Run the command line `args` (program name first); returns the exit code.
/// Never panics on bad input: every error is a message on standard error.
pub fn main(args: Vec<String>) -> i32 {
    let rest = args.get(1..).unwrap_or(&[]);
    match rest.first().map(String::as_str) {
        Some("linearize") => return linearize::main(&rest[1..]),
        Some("bode") => return bode::main(&rest[1..]),
        _ => {}
    }
    match parse(rest) {
        Ok(Command::Help) => {
            print!("{HELP}");
            0
        }
        Ok(Command::Version) => {
            println!("flexplant {}", env!("CARGO_PKG_VERSION"));
            0
        }
        Ok(Command::Simulate(a)) => simulate(&a),
        Err(UsageError(m)) => {
            eprintln!("flexplant: {m}");
            2
        }
    }
}

/// The `simulate` command; returns the exit code.
pub fn simulate(a: &SimulateArgs) -> i32 {
    if a.fidelity == Fidelity::Ami {
        eprintln!(
            "flexplant: --fidelity ami is not available in `simulate`: use the FMU (parameter fidelity = ami) or `flexplant chart`"
        );
        return 2;
    }
    if a.newton_tol.is_some() && a.fidelity != Fidelity::Nonlinear {
        eprintln!("flexplant: --newton-tol applies to --fidelity nonlinear only");
        return 2;
    }
    let mut scene = match Scene::load(&a.scene) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{e}");
            return 2;
        }
    };
    if a.prescribed_joints && scene.kind == PlantKind::Mechanism {
        match mscene::prescribe_actuated_joints(&scene.text) {
            Ok(t) => scene.text = t,
            Err(e) => {
                eprintln!("{}: --joints prescribed: {e}", scene.path.display());
                return 2;
            }
        }
    }
    if scene.kind != PlantKind::Mechanism {
        eprintln!(
            "{}: field `plant.kind`: simulate needs kind = \"mechanism\" (an ltv scene is run as an FMU)",
            scene.path.display()
        );
        return 2;
    }
    let ms = match mscene::load(&scene, &a.overrides) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{e}");
            return 2;
        }
    };
    // the documented limits (steps, table points) before anything is built
    let settings = match Settings::from_scene(&scene) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{e}");
            return 2;
        }
    };
    let t_end = a.t_end.unwrap_or(ms.simulation.t_end);
    let step = a.step.unwrap_or(ms.simulation.step);
    if let Err(e) = crate::cli::perturbation::check_run(&scene, &ms, &settings, t_end, step) {
        eprintln!("{e}");
        return 2;
    }
    let sink: Box<dyn Write> = if a.out == Path::new("-") {
        Box::new(io::stdout().lock())
    } else {
        match File::create(&a.out) {
            Ok(f) => Box::new(f),
            Err(e) => {
                eprintln!("flexplant: cannot create {}: {e}", a.out.display());
                return 1;
            }
        }
    };
    if a.prescribed_joints {
        return simulate_constrained(a, &ms, &settings, t_end, step, sink);
    }
    if a.fidelity == Fidelity::Perturbation {
        // a joint without a nominal motion is a scene error of this fidelity
        if let Err(why) = crate::cli::perturbation::feedforward(&ms) {
            eprintln!("{}", crate::scene::SceneError::field(&scene, "hinges", why));
            return 2;
        }
        return simulate_perturbation(a, &scene, &ms, sink);
    }
    if a.stiffening.is_some() {
        eprintln!("flexplant: --stiffening applies to --fidelity perturbation only");
        return 2;
    }
    let mut opts = RunOptions::from_scene(&ms);
    if let Some(r) = a.newton_tol {
        opts.newton.rtol = r;
        opts.newton.atol = r / 10.0;
    }
    opts.t_end = a.t_end.unwrap_or(opts.t_end);
    opts.step = a.step.unwrap_or(opts.step);
    opts.rho_inf = a.rho_inf.unwrap_or(opts.rho_inf);
    let names = Probe::new(&ms).headers();
    let mut csv = match CsvWriter::new(BufWriter::new(sink), &names) {
        Ok(w) => w,
        Err(e) => {
            eprintln!("flexplant: cannot write {}: {e}", a.out.display());
            return 1;
        }
    };
    if !a.quiet {
        eprintln!(
            "flexplant: {} ({} DOFs, {} mass), t_end = {} s, step = {} s, rho_inf = {}, Newton atol = {:e}, rtol = {:e}",
            ms.name,
            ms.mechanism.n_dofs(),
            mscene::mass_model_name(ms.mechanism.mass_model()),
            opts.t_end,
            opts.step,
            opts.rho_inf,
            opts.newton.atol,
            opts.newton.rtol
        );
    }
    let quiet = a.quiet;
    match crate::cli::perturbation::feedforward(&ms) {
        // the FMU's nonlinear fidelity: u = u0(t) + δu, δu = 0
        Ok(()) => return simulate_with_feedforward(a, &ms, &settings, &opts, csv),
        Err(why) if ms.mechanism.n_actuators() > 0 && !quiet => eprintln!(
            "flexplant: note: no feedforward, the actuator inputs are held at u = 0: {why}"
        ),
        Err(_) => {}
    }
    let result = run_nonlinear(&ms, &opts, &mut |row| csv.row(row), &mut |p: &Progress| {
        // Progress only for runs long enough to wait for.
        if !quiet && p.wall.as_secs_f64() > 0.5 {
            eprintln!(
                "flexplant: t = {:.3}/{} s ({:.0} %), wall {:.2} s, {} steps, {} Newton iterations",
                p.t,
                p.t_end,
                100.0 * p.t / p.t_end,
                p.wall.as_secs_f64(),
                p.stats.steps,
                p.stats.newton_iterations
            );
        }
    });
    let finished = csv.finish();
    match (result, finished) {
        (Ok(s), Ok(_)) => {
            if !quiet {
                eprintln!(
                    "flexplant: done in {:.2} s: {} steps ({} subdivided), {} Newton iterations, {} factorisations; wrote {}",
                    s.wall.as_secs_f64(),
                    s.stats.steps,
                    s.halvings,
                    s.stats.newton_iterations,
                    s.stats.factorizations,
                    a.out.display()
                );
            }
            0
        }
        (Err(e), _) => {
            eprintln!("flexplant: {e} (rows up to the failure were written)");
            1
        }
        (Ok(_), Err(e)) => {
            eprintln!("flexplant: cannot write {}: {e}", a.out.display());
            1
        }
    }
}

/// `simulate --fidelity nonlinear` of a scene with a nominal motion for
/// every joint: the FMU's nonlinear fidelity
/// ([`crate::cli::perturbation::run_nonlinear_plant`]).
fn simulate_with_feedforward<W: Write>(
    a: &SimulateArgs,
    ms: &MechanismScene,
    settings: &Settings,
    opts: &RunOptions,
    mut csv: CsvWriter<W>,
) -> i32 {
    let start = std::time::Instant::now();
    let quiet = a.quiet;
    let settings = Settings {
        newton_rtol: opts.newton.rtol,
        ..*settings
    };
    let result = crate::cli::perturbation::run_nonlinear_plant(
        ms,
        &settings,
        opts.t_end,
        opts.step,
        opts.rho_inf,
        &mut |row| csv.row(row),
        &mut |t| {
            if !quiet && start.elapsed().as_secs_f64() > 0.5 {
                eprintln!(
                    "flexplant: t = {t:.3}/{} s ({:.0} %), wall {:.2} s",
                    opts.t_end,
                    100.0 * t / opts.t_end,
                    start.elapsed().as_secs_f64()
                );
            }
        },
    );
    let finished = csv.finish().map(|_| ());
    plant_run_status(a, result, finished, |(steps, newton)| {
        format!(
            "done in {:.2} s: {steps} steps, {newton} Newton iterations, actuators driven by the feedforward u0(t)",
            start.elapsed().as_secs_f64()
        )
    })
}

/// The exit code (and message unless `--quiet`) of a plant run: 0 with
/// `done(result)`, 1 if it failed or the result could not be written.
fn plant_run_status(
    a: &SimulateArgs,
    result: Result<(usize, usize), String>,
    finished: io::Result<()>,
    done: impl FnOnce((usize, usize)) -> String,
) -> i32 {
    match (result, finished) {
        (Ok(r), Ok(())) => {
            if !a.quiet {
                eprintln!("flexplant: {}; wrote {}", done(r), a.out.display());
            }
            0
        }
        (Err(e), _) => {
            eprintln!("flexplant: {e} (rows up to the failure were written)");
            1
        }
        (Ok(_), Err(e)) => {
            eprintln!("flexplant: cannot write {}: {e}", a.out.display());
            1
        }
    }
}

/// `simulate --fidelity perturbation`: the scene's `[perturbation]` settings
/// with the command line's `--stiffening`, `--t-end`, `--step`, `--rho-inf`
/// (`--elements`, `--mass` are in the scene already).
fn simulate_perturbation(
    a: &SimulateArgs,
    scene: &Scene,
    ms: &MechanismScene,
    sink: Box<dyn Write>,
) -> i32 {
    let mut settings = match Settings::from_scene(scene) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{e}");
            return 2;
        }
    };
    if let Some(s) = a.stiffening {
        settings.stiffening = s;
    }
    let mut opts = crate::cli::perturbation::RunOptions::from_scene(ms, &settings);
    opts.t_end = a.t_end.unwrap_or(opts.t_end);
    opts.step = a.step.unwrap_or(opts.step);
    opts.config.rho_inf = a.rho_inf.unwrap_or(opts.config.rho_inf);
    let mut w = BufWriter::new(sink);
    match crate::cli::perturbation::simulate(ms, &opts, &mut w) {
        Ok(summary) => {
            if !a.quiet {
                eprintln!("flexplant: {summary}; wrote {}", a.out.display());
            }
            0
        }
        Err(e) => {
            eprintln!("flexplant: {e} (rows up to the failure were written)");
            1
        }
    }
}

/// `simulate --joints prescribed` (the constrained application, slide 6
/// case 1) in the nonlinear or perturbation fidelity of the FMU plant
/// ([`crate::cli::perturbation::run_plant`]), columns
/// [`crate::cli::perturbation::constrained_names`].
fn simulate_constrained(
    a: &SimulateArgs,
    ms: &MechanismScene,
    settings: &Settings,
    t_end: f64,
    step: f64,
    sink: Box<dyn Write>,
) -> i32 {
    use crate::mechanism::Fidelity as F;
    let mut settings = *settings;
    if let Some(s) = a.stiffening {
        if a.fidelity != Fidelity::Perturbation {
            eprintln!("flexplant: --stiffening applies to --fidelity perturbation only");
            return 2;
        }
        settings.stiffening = s;
    }
    if let Some(r) = a.newton_tol {
        settings.newton_rtol = r;
    }
    let fidelity = if a.fidelity == Fidelity::Perturbation {
        F::Perturbation
    } else {
        F::Nonlinear
    };
    let rho_inf = a.rho_inf.unwrap_or(ms.simulation.rho_inf);
    let names: Vec<String> = crate::cli::perturbation::constrained_names(ms)
        .iter()
        .map(|n| crate::engine::output::column_header(n))
        .collect();
    let mut csv = match CsvWriter::new(BufWriter::new(sink), &names) {
        Ok(w) => w,
        Err(e) => {
            eprintln!("flexplant: cannot write {}: {e}", a.out.display());
            return 1;
        }
    };
    let has_z = crate::engine::output::z_columns(&ms.mechanism);
    let start = std::time::Instant::now();
    // the columns read τ, r and δr: no tables along the experiment
    let needs = crate::mechanism::Needs {
        tables: false,
        nominal_positions: true,
    };
    let result = crate::cli::perturbation::run_plant(
        ms,
        &settings,
        fidelity,
        needs,
        t_end,
        step,
        rho_inf,
        &mut |inst, t, row| crate::cli::perturbation::constrained_row(inst, &has_z, t, row),
        &mut |row| csv.row(row),
        &mut |_| {},
    );
    let finished = csv.finish().map(|_| ());
    plant_run_status(a, result, finished, |(steps, _)| {
        format!(
            "joints prescribed, {fidelity:?}: {steps} steps in {:.2} s",
            start.elapsed().as_secs_f64()
        )
    })
}
