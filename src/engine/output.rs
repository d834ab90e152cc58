//! Results of a nonlinear run: what is sampled ([`Probe`]), how a run is
//! driven ([`run_nonlinear`]) and how rows are written ([`CsvWriter`],
//! [`Record`]).
//!
//! Columns, in order:
//! - `time` [s];
//! - per joint hinge i (class `joint` or `prescribed`, file order, 1-based):
//!   `e[i]` [rad], the relative rotation of the hinge, and `tau[i]` [N m]: for
//!   a prescribed hinge the reaction torque the drive applies, for an actuated
//!   joint the actuator input u, for a passive joint the torque of its spring
//!   and damper;
//! - per output point P: `P.x`, `P.y` [m] (global position) and `P.v` [m],
//!   the transverse deflection in the frame of the first joint:
//!   v = (r_P − r_J)·n(θ0 + e), n(θ) = (−sin θ, cos θ), r_J the position of
//!   the first joint's node, e its rotation and θ0 the initial direction from
//!   the joint to P (so v = 0 initially). For the spin-up beam (hub at the
//!   origin, tip on the x axis) this is v = −sin e · x_tip + cos e · y_tip.

use std::io::{self, Write};
use std::sync::Arc;
use std::time::{Duration, Instant};

use super::integrate::{NewtonOptions, SimError, Simulator, Stats};
use super::model::{DefKind, Mechanism};
use super::scene::{JointDrive, MechanismScene};
use crate::integrator::GenAlphaParams;

/// What one joint column pair reads.
#[derive(Clone, Copy, Debug)]
enum Torque {
    /// Index into the prescribed reactions.
    Reaction(usize),
    /// Actuator index (the input u).
    Input(usize),
    /// Spring/damper torque of deformation d.
    Spring(usize),
}

#[derive(Clone, Copy, Debug)]
struct JointProbe {
    deformation: usize,
    torque: Torque,
}

/// The frame of the first joint: rotation deformation, joint node coordinates,
/// and per output the initial angle θ0 of r_P − r_J.
#[derive(Clone, Debug)]
struct Frame {
    deformation: usize,
    node: [usize; 2],
    theta0: Vec<f64>,
}

/// Samples one result row from a simulator; owns its scratch buffers so
/// sampling does not allocate.
#[derive(Clone, Debug)]
pub struct Probe {
    names: Vec<String>,
    joints: Vec<JointProbe>,
    outputs: Vec<[usize; 2]>,
    frame: Option<Frame>,
    reactions: Vec<f64>,
}

impl Probe {
    /// The columns of `scene` (see the module documentation).
    pub fn new(scene: &MechanismScene) -> Probe {
        let mech = &scene.mechanism;
        let mut names = vec!["time".to_string()];
        let mut joints = Vec::new();
        for (i, j) in scene.joints.iter().enumerate() {
            let d = mech.elements()[j.element.0].def_start;
            let torque = match &j.drive {
                JointDrive::Prescribed(_) => Torque::Reaction(prescribed_index(mech, d)),
                JointDrive::Actuated { actuator, .. } => Torque::Input(*actuator),
                JointDrive::Passive => Torque::Spring(d),
            };
            joints.push(JointProbe {
                deformation: d,
                torque,
            });
            names.push(format!("e[{}]", i + 1));
            names.push(format!("tau[{}]", i + 1));
        }
        let x0 = mech.initial_coords();
        let outputs: Vec<[usize; 2]> = mech
            .outputs()
            .iter()
            .map(|o| {
                let c = mech.node_xy(o.node);
                [c[0], c[1]]
            })
            .collect();
        let frame = mech.first_joint().map(|fj| {
            let c = mech.node_xy(fj.p);
            let node = [c[0], c[1]];
            let theta0 = outputs
                .iter()
                .map(|o| {
                    let (dx, dy) = (x0[o[0]] - x0[node[0]], x0[o[1]] - x0[node[1]]);
                    if dx == 0.0 && dy == 0.0 {
                        0.0
                    } else {
                        dy.atan2(dx)
                    }
                })
                .collect();
            Frame {
                deformation: fj.deformation,
                node,
                theta0,
            }
        });
        for o in mech.outputs() {
            for s in ["x", "y", "v"] {
                names.push(format!("{}.{s}", o.name));
            }
        }
        Probe {
            names,
            joints,
            outputs,
            frame,
            reactions: vec![0.0; mech.n_prescribed()],
        }
    }

    /// Column names, `time` first.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Write the row of the simulator's current (converged) state into `row`
    /// (`row.len() == names().len()`); `u` are the actuator inputs in force.
    pub fn sample(&mut self, sim: &Simulator, u: &[f64], row: &mut [f64]) {
        let mech = sim.mechanism();
        let ev = sim.evaluator();
        let st = sim.state();
        ev.prescribed_reactions(mech, &mut self.reactions);
        row[0] = st.t;
        let mut k = 1;
        for j in &self.joints {
            row[k] = ev.e[j.deformation];
            row[k + 1] = match j.torque {
                Torque::Reaction(r) => self.reactions[r],
                Torque::Input(a) => u.get(a).copied().unwrap_or(0.0),
                Torque::Spring(d) => ev.elastic_stress(mech, d),
            };
            k += 2;
        }
        for (i, o) in self.outputs.iter().enumerate() {
            let (x, y) = (st.x[o[0]], st.x[o[1]]);
            let v = match &self.frame {
                Some(f) => {
                    let th = f.theta0[i] + ev.e[f.deformation];
                    let (s, c) = th.sin_cos();
                    -s * (x - st.x[f.node[0]]) + c * (y - st.x[f.node[1]])
                }
                None => f64::NAN,
            };
            row[k] = x;
            row[k + 1] = y;
            row[k + 2] = v;
            k += 3;
        }
    }
}

/// Position of deformation `d` among the prescribed deformations.
fn prescribed_index(mech: &Mechanism, d: usize) -> usize {
    mech.deformations()[..d]
        .iter()
        .filter(|x| matches!(x.kind, DefKind::Prescribed { .. }))
        .count()
}

/// Settings of a nonlinear run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunOptions {
    /// End time [s]; the run starts at rest at t = 0.
    pub t_end: f64,
    /// Step h [s]; the last step is shortened to end exactly at `t_end`.
    pub step: f64,
    /// Generalised-α ρ∞ ∈ [0, 1].
    pub rho_inf: f64,
    pub newton: NewtonOptions,
    /// A step whose Newton iteration fails is retried as two half steps, down
    /// to `step / 2^max_halvings`.
    pub max_halvings: u32,
}

impl RunOptions {
    /// The scene's `[simulation]` settings with default Newton controls.
    pub fn from_scene(scene: &MechanismScene) -> RunOptions {
        RunOptions {
            t_end: scene.simulation.t_end,
            step: scene.simulation.step,
            rho_inf: scene.simulation.rho_inf,
            newton: NewtonOptions::default(),
            max_halvings: 6,
        }
    }
}

/// Progress of a run, reported about every 10 % of the steps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Progress {
    /// Simulated time [s].
    pub t: f64,
    pub t_end: f64,
    pub wall: Duration,
    pub stats: Stats,
}

/// Counters and wall time of a finished run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunSummary {
    pub stats: Stats,
    /// Steps that had to be subdivided.
    pub halvings: usize,
    pub wall: Duration,
}

/// Why a run stopped.
#[derive(Debug)]
pub enum RunError {
    Options(String),
    Sim(SimError),
    Io(io::Error),
}

impl std::fmt::Display for RunError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RunError::Options(m) => f.write_str(m),
            RunError::Sim(e) => write!(f, "simulation failed: {e}"),
            RunError::Io(e) => write!(f, "cannot write results: {e}"),
        }
    }
}

impl std::error::Error for RunError {}

/// Integrate the scene's mechanism from rest over [0, t_end] with the
/// nonlinear generalised-α integrator, calling `sink` with every row
/// (including t = 0) and `progress` about every 10 % of the steps.
///
/// Contract: rows are sampled at the converged end of each step of size
/// `opts.step`; a failing step is retried in halves (at most
/// `opts.max_halvings` levels) and the failure is returned when that does
/// not help. Actuator inputs are held at 0 (open loop).
pub fn run_nonlinear(
    scene: &MechanismScene,
    opts: &RunOptions,
    sink: &mut dyn FnMut(&[f64]) -> io::Result<()>,
    progress: &mut dyn FnMut(&Progress),
) -> Result<RunSummary, RunError> {
    if !(opts.t_end.is_finite() && opts.t_end > 0.0) {
        return Err(RunError::Options(format!(
            "end time {} s (expected > 0)",
            opts.t_end
        )));
    }
    if !(opts.step.is_finite() && opts.step > 0.0) {
        return Err(RunError::Options(format!(
            "step {} s (expected > 0)",
            opts.step
        )));
    }
    let params = GenAlphaParams::from_rho_inf(opts.rho_inf).map_err(RunError::Options)?;
    let start = Instant::now();
    let mech = Arc::new(scene.mechanism.clone());
    let mut sim = Simulator::new(mech.clone(), params, opts.newton, 0.0).map_err(RunError::Sim)?;
    let u = vec![0.0; mech.n_actuators()];
    let mut probe = Probe::new(scene);
    let mut row = vec![0.0; probe.names().len()];
    probe.sample(&sim, &u, &mut row);
    sink(&row).map_err(RunError::Io)?;
    let n = ((opts.t_end / opts.step) - 1e-9).ceil().max(1.0) as usize;
    let every = n.div_ceil(10).max(1);
    let mut halvings = 0;
    for k in 1..=n {
        // The same h every step (the factorised iteration matrix is reused
        // while h is unchanged); only the last step may be shorter.
        let rest = opts.t_end - sim.state().t;
        let h = if k < n || (rest - opts.step).abs() <= 1e-12 * opts.step {
            opts.step
        } else {
            rest
        };
        advance(&mut sim, h, opts.max_halvings, &mut halvings).map_err(RunError::Sim)?;
        probe.sample(&sim, &u, &mut row);
        // the time column is the output time k·step (the simulator sums the
        // steps: 6.7699999… instead of 6.77)
        row[0] = if k == n {
            opts.t_end
        } else {
            k as f64 * opts.step
        };
        sink(&row).map_err(RunError::Io)?;
        if k % every == 0 || k == n {
            progress(&Progress {
                t: sim.state().t,
                t_end: opts.t_end,
                wall: start.elapsed(),
                stats: sim.stats(),
            });
        }
    }
    Ok(RunSummary {
        stats: sim.stats(),
        halvings,
        wall: start.elapsed(),
    })
}

/// One step of `h`, or two halves (recursively) if it fails.
fn advance(sim: &mut Simulator, h: f64, depth: u32, halvings: &mut usize) -> Result<(), SimError> {
    match sim.step(h) {
        Ok(()) => Ok(()),
        Err(SimError::NoConvergence { .. } | SimError::NonFinite { .. }) if depth > 0 => {
            *halvings += 1;
            advance(sim, 0.5 * h, depth - 1, halvings)?;
            advance(sim, 0.5 * h, depth - 1, halvings)
        }
        Err(e) => Err(e),
    }
}

/// Writes rows as CSV: a header line, then one line per row with every
/// number in Rust's shortest round-trip form (no precision lost; scientific
/// notation below 1e-4 and from 1e7).
pub struct CsvWriter<W: Write> {
    out: W,
    line: String,
}

impl<W: Write> CsvWriter<W> {
    /// Write the header `names` joined by commas.
    pub fn new(mut out: W, names: &[String]) -> io::Result<Self> {
        writeln!(out, "{}", names.join(","))?;
        Ok(CsvWriter {
            out,
            line: String::with_capacity(32 * names.len()),
        })
    }

    pub fn row(&mut self, row: &[f64]) -> io::Result<()> {
        use std::fmt::Write as _;
        self.line.clear();
        for (i, v) in row.iter().enumerate() {
            if i > 0 {
                self.line.push(',');
            }
            // Both forms are shortest round-trip; exponents only where the
            // plain form would be long.
            let a = v.abs();
            let _ = if a == 0.0 || (1e-4..1e7).contains(&a) || !a.is_finite() {
                write!(self.line, "{v}")
            } else {
                write!(self.line, "{v:e}")
            };
        }
        self.line.push('\n');
        self.out.write_all(self.line.as_bytes())
    }

    pub fn finish(mut self) -> io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

/// Rows kept in memory (for tests and studies).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Record {
    pub names: Vec<String>,
    pub rows: Vec<Vec<f64>>,
}

impl Record {
    /// Values of the column called `name`, if there is one.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let i = self.names.iter().position(|n| n == name)?;
        Some(self.rows.iter().map(|r| r[i]).collect())
    }
}

/// Run as [`run_nonlinear`] and keep every row in memory.
pub fn record_nonlinear(
    scene: &MechanismScene,
    opts: &RunOptions,
) -> Result<(Record, RunSummary), RunError> {
    let mut rec = Record {
        names: Probe::new(scene).names().to_vec(),
        rows: Vec::new(),
    };
    let summary = run_nonlinear(
        scene,
        opts,
        &mut |r| {
            rec.rows.push(r.to_vec());
            Ok(())
        },
        &mut |_| {},
    )?;
    Ok((rec, summary))
}
