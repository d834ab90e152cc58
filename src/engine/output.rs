//! Results of a nonlinear run: what is sampled ([`Probe`]), how a run is
//! driven ([`run_nonlinear`]) and how rows are written ([`CsvWriter`],
//! [`Record`]); and the output geometry every fidelity uses
//! ([`OutputGeometry`]).
//!
//! Columns, in order:
//! - `time` [s];
//! - per joint hinge i (class `joint` or `prescribed`, file order, 1-based):
//!   `e[i]` [rad], the relative rotation of the hinge, and `tau[i]` [N m]: for
//!   a prescribed hinge the reaction torque the drive applies, for an actuated
//!   joint the actuator input u, for a passive joint the torque of its spring
//!   and damper;
//! - per output point P: `P.x`, `P.y` [m] (global position; `P.z` [m] too
//!   if P is a spatial node) and `P.v` [m],
//!   the transverse deflection in the frame of the first joint:
//!   v = (r_P − r_J)·n(θ0 + e), n(θ) = (−sin θ, cos θ), r_J the position of
//!   the first joint's node, e its rotation and θ0 the initial direction from
//!   the joint to P (so v = 0 initially). For the spin-up beam (hub at the
//!   origin, tip on the x axis) this is v = −sin e · x_tip + cos e · y_tip.
//!
//! A CSV header ([`column_header`]: [`Probe::headers`] and the constrained
//! run's columns of `flexplant simulate --joints prescribed`) names each
//! column with its unit: `time [s]`, `e[1] [rad]`, `tau[1] [N.m]`,
//! `tip.x [m]` (the unit symbols of the FMU's variables). A reader that
//! wants the bare name takes the text before ` [`.

use std::io::{self, Write};
use std::sync::Arc;
use std::time::{Duration, Instant};

use super::integrate::{NewtonOptions, SimError, Simulator, Stats};
use super::model::{DefKind, Mechanism};
use super::scene::{JointDrive, MechanismScene};
use super::spatial::{cross, dot, orthonormal, smallest_axis};
use crate::integrator::GenAlphaParams;

/// A unit vector normal to the unit vector a (the smallest-component rule
/// of spatial.md §2.1: planar a = z gives x).
fn normal_to(a: [f64; 3]) -> [f64; 3] {
    orthonormal(a, smallest_axis(a)).unwrap_or_else(|| smallest_axis(a))
}

/// Value of a coordinate (0 if absent, as z of planar nodes).
fn coord(x: &[f64], c: Option<usize>) -> f64 {
    c.map_or(0.0, |c| x[c])
}

/// The output geometry of a mechanism, written once for every fidelity:
/// output point positions r_P (3-vectors; planar nodes have z = 0), the
/// frame of the first joint (its node r_J, its rotation e about the unit
/// axis a, global in the initial configuration) and the transverse
/// deflection v (module documentation). Without a first joint the frame is
/// the origin with a = z and e ≡ 0.
#[derive(Clone, Debug, PartialEq)]
pub struct OutputGeometry {
    /// Global coordinates (x, y, z) of each output point (None: 0).
    points: Vec<[Option<usize>; 3]>,
    /// Global coordinates of the first joint's node (None: the origin).
    joint: [Option<usize>; 3],
    /// Global deformation index of the first joint's rotation.
    deformation: Option<usize>,
    /// The joint axis a and the basis (u1, u2 = a × u1) of its normal plane.
    axis: [f64; 3],
    u1: [f64; 3],
    u2: [f64; 3],
    /// Initial angle θ0 [rad] of r_P − r_J in (u1, u2) per point.
    theta0: Vec<f64>,
}

impl OutputGeometry {
    pub fn new(mech: &Mechanism) -> OutputGeometry {
        let points: Vec<[Option<usize>; 3]> = mech
            .outputs()
            .iter()
            .map(|o| mech.node_position(o.node))
            .collect();
        let fj = mech.first_joint();
        let joint = fj.map_or([None; 3], |fj| mech.node_position(fj.p));
        let axis = fj.map_or([0.0, 0.0, 1.0], |fj| fj.axis);
        let u1 = normal_to(axis);
        let u2 = cross(axis, u1);
        let x0 = mech.initial_coords();
        let rj = joint.map(|c| coord(x0, c));
        let theta0 = points
            .iter()
            .map(|p| {
                let d = [0, 1, 2].map(|i| coord(x0, p[i]) - rj[i]);
                let (a, b) = (dot(d, u1), dot(d, u2));
                if a == 0.0 && b == 0.0 {
                    0.0
                } else {
                    b.atan2(a)
                }
            })
            .collect();
        OutputGeometry {
            points,
            joint,
            deformation: fj.map(|fj| fj.deformation),
            axis,
            u1,
            u2,
            theta0,
        }
    }

    pub fn n_points(&self) -> usize {
        self.points.len()
    }
    /// Global deformation index of the first joint's rotation (None: no
    /// first joint).
    pub fn joint_deformation(&self) -> Option<usize> {
        self.deformation
    }
    /// Global coordinates (x, y, z) of output point k (None: identically 0).
    pub fn point_coords(&self, k: usize) -> [Option<usize>; 3] {
        self.points[k]
    }
    /// Global coordinates (x, y, z) of the first joint's node (None: 0).
    pub fn joint_coords(&self) -> [Option<usize>; 3] {
        self.joint
    }
    /// Position r_P [m] of output point k in the global coordinates x.
    pub fn point(&self, k: usize, x: &[f64]) -> [f64; 3] {
        self.points[k].map(|c| coord(x, c))
    }
    /// Position r_J [m] of the first joint's node (the origin if none).
    pub fn joint_origin(&self, x: &[f64]) -> [f64; 3] {
        self.joint.map(|c| coord(x, c))
    }
    /// R(θ) v: v rotated by θ [rad] about the joint axis (Rodrigues:
    /// v cos θ + (a × v) sin θ + a (a·v)(1 − cos θ)).
    pub fn rotate(&self, theta: f64, v: [f64; 3]) -> [f64; 3] {
        self.rotate_sin_cos(theta.sin_cos(), v)
    }
    /// [`OutputGeometry::rotate`] with (sin θ, cos θ) given (one evaluation for
    /// several vectors; the same bits).
    pub fn rotate_sin_cos(&self, (s, c): (f64, f64), v: [f64; 3]) -> [f64; 3] {
        let a = self.axis;
        let w = cross(a, v);
        let av = dot(a, v) * (1.0 - c);
        [0, 1, 2].map(|i| v[i] * c + w[i] * s + a[i] * av)
    }
    /// Transverse deflection v [m] of point k at r (joint node at rj, joint
    /// rotation e [rad]): (r − r_J)·n(θ0 + e), n(θ) = −sin θ u1 + cos θ u2.
    pub fn transverse(&self, k: usize, r: [f64; 3], rj: [f64; 3], e: f64) -> f64 {
        let d = [0, 1, 2].map(|i| r[i] - rj[i]);
        let (s, c) = (self.theta0[k] + e).sin_cos();
        -s * dot(d, self.u1) + c * dot(d, self.u2)
    }
}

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

/// Samples one result row from a simulator; owns its scratch buffers so
/// sampling does not allocate.
#[derive(Clone, Debug)]
pub struct Probe {
    names: Vec<String>,
    joints: Vec<JointProbe>,
    geometry: OutputGeometry,
    /// Per output point: it has a z column (a spatial node).
    has_z: Vec<bool>,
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
        let has_z = z_columns(mech);
        for (o, &z) in mech.outputs().iter().zip(&has_z) {
            let cols: &[&str] = if z {
                &["x", "y", "z", "v"]
            } else {
                &["x", "y", "v"]
            };
            for s in cols {
                names.push(format!("{}.{s}", o.name));
            }
        }
        Probe {
            names,
            joints,
            has_z,
            geometry: OutputGeometry::new(mech),
            reactions: vec![0.0; mech.n_prescribed()],
        }
    }

    /// Column names, `time` first.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// The CSV header: each name with its unit, `name [unit]` (module doc).
    pub fn headers(&self) -> Vec<String> {
        self.names.iter().map(|n| column_header(n)).collect()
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
        let g = &self.geometry;
        let rj = g.joint_origin(&st.x);
        for i in 0..g.n_points() {
            let r = g.point(i, &st.x);
            let v = match g.joint_deformation() {
                Some(d) => g.transverse(i, r, rj, ev.e[d]),
                None => f64::NAN,
            };
            row[k] = r[0];
            row[k + 1] = r[1];
            k += 2;
            if self.has_z[i] {
                row[k] = r[2];
                k += 1;
            }
            row[k] = v;
            k += 1;
        }
    }
}

/// Per output point: whether its result columns include `P.z` (its node is
/// spatial).
pub fn z_columns(mech: &Mechanism) -> Vec<bool> {
    mech.outputs()
        .iter()
        .map(|o| mech.node_position(o.node)[2].is_some())
        .collect()
}

/// A result column's CSV header cell, `name [unit]` (module doc): `time`
/// [s], `e[i]` [rad], `tau[i]` [N.m], every other column (output-point
/// positions and deviations, `P.x` … `P.dz`) [m]. Every `flexplant
/// simulate` CSV names its columns with this.
pub fn column_header(name: &str) -> String {
    let unit = if name == "time" {
        "s"
    } else if name.starts_with("e[") {
        "rad"
    } else if name.starts_with("tau[") {
        "N.m"
    } else {
        "m"
    };
    format!("{name} [{unit}]")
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A geometry with joint axis `a` and one output point (no mechanism).
    fn geometry(a: [f64; 3]) -> OutputGeometry {
        let u1 = normal_to(a);
        OutputGeometry {
            points: vec![[Some(0), Some(1), Some(2)]],
            joint: [None; 3],
            deformation: Some(0),
            axis: a,
            u1,
            u2: cross(a, u1),
            theta0: vec![0.3],
        }
    }

    #[test]
    fn rotation_about_the_joint_axis_is_proper_and_planar_about_z() {
        let n = (1.0f64 + 4.0 + 0.25).sqrt();
        let a = [1.0 / n, -2.0 / n, 0.5 / n];
        let g = geometry(a);
        let v = [0.3, -1.1, 0.7];
        let th = 0.9;
        let r = g.rotate(th, v);
        // the axis is fixed, lengths and the angle to the axis are kept
        let ra = g.rotate(th, a);
        assert!((0..3).all(|i| (ra[i] - a[i]).abs() < 1e-15));
        assert!((dot(r, r) - dot(v, v)).abs() < 1e-14);
        assert!((dot(r, a) - dot(v, a)).abs() < 1e-15);
        // the turn of the normal part is θ, right-handed about a
        let vn = [0, 1, 2].map(|i| v[i] - dot(v, a) * a[i]);
        let rn = [0, 1, 2].map(|i| r[i] - dot(r, a) * a[i]);
        let c = dot(vn, rn) / dot(vn, vn);
        let s = dot(cross(vn, rn), a) / dot(vn, vn);
        assert!((s.atan2(c) - th).abs() < 1e-14);
        // the inverse is the rotation by −θ
        let back = g.rotate(-th, r);
        assert!((0..3).all(|i| (back[i] - v[i]).abs() < 1e-15));
        // the basis is orthonormal and right-handed
        assert!(dot(g.u1, a).abs() < 1e-16 && (dot(g.u1, g.u1) - 1.0).abs() < 1e-15);
        // about z: the planar formulas, to the bit
        let z = geometry([0.0, 0.0, 1.0]);
        assert_eq!((z.u1, z.u2), ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0]));
        let (s, c) = th.sin_cos();
        let (x, y) = (0.37, -1.3);
        assert_eq!(
            z.rotate(th, [x, y, 0.0]),
            [c * x - s * y, s * x + c * y, 0.0]
        );
        let (s, c) = (0.3 + th).sin_cos();
        assert_eq!(z.transverse(0, [x, y, 0.0], [0.0; 3], th), -s * x + c * y);
    }

    #[test]
    fn transverse_deflection_is_the_normal_offset_in_the_joint_plane() {
        // a point at angle θ0 + e in the plane normal to a, plus an offset
        // δ along n(θ0 + e) and an offset along a: v = δ (a-part ignored)
        let n = (1.0f64 + 1.0 + 1.0).sqrt();
        let g = geometry([1.0 / n, 1.0 / n, 1.0 / n]);
        let (e, rho, delta, h): (f64, f64, f64, f64) = (0.7, 1.4, 0.02, 0.5);
        let th = 0.3 + e;
        let radial = [0, 1, 2].map(|i| th.cos() * g.u1[i] + th.sin() * g.u2[i]);
        let normal = [0, 1, 2].map(|i| -th.sin() * g.u1[i] + th.cos() * g.u2[i]);
        let rj = [0.1, -0.2, 0.3];
        let r = [0, 1, 2].map(|i| rj[i] + rho * radial[i] + delta * normal[i] + h * g.axis[i]);
        assert!((g.transverse(0, r, rj, e) - delta).abs() < 1e-15);
    }
}
