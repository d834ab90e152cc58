//! One simulation of the mechanism plant ([`MechanismInstance`]): the
//! set-up of its core for a configuration, initialisation, the
//! communication step ([`crate::plant::step`]) and the outputs.

use std::sync::Arc;
use std::time::Instant;

use crate::engine::scene::MechanismScene;
use crate::integrator::GenAlphaParams;
use crate::perturbation::linearize::{JointRole, Linearizer, Tables};
use crate::perturbation::modes::{active_dofs, flexible_flags};
use crate::perturbation::rigid::{CachedNominal, NominalJointDynamics};
use crate::perturbation::solver::{Config, Outputs, Perturbation};
use crate::perturbation::Stiffening;
use crate::plant::{substep_plan, PlantError, PlantInstance, SolverLog, StepError};

use super::auto;
use super::model::{check_max_deviation, check_newton_tolerance};
use super::model::{AmiCache, ModesEntry, PhysicsSource, SetUpCache, StartEntry, MAX_STARTS};
use super::nonlinear::{nonlinear_start, sample_nonlinear, Stepping};
use super::variables::Layout;
use super::{correction_from_item, correction_item, AmiChoice, Core, Fidelity, Key, AUTO_ITEM};
use crate::plant::step::communication_step;

/// Which outputs of an instance are read, so that it does only the work
/// they need ([`MechanismInstance::set_needs`]; the FMU: [`Needs::ALL`]).
/// Only the nonlinear fidelity has work to leave out (the perturbation and
/// AMI cores are built on the tables); an output it is told not to need is
/// written as NaN.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Needs {
    /// The linearisation tables along the experiment and their frequency
    /// table: the outputs `omega[r]`, `dtau[i]` of prescribed joints (the
    /// reaction minus the tabulated τ0) and the tabulated nominal output
    /// positions where the exact nominal kinematics fails. Without them the
    /// tables hold the first grid interval only (what the perturbation
    /// object under the nonlinear core is built on) and are never extended.
    pub tables: bool,
    /// The nominal (ε = 0) positions of the output points, i.e. `P.dx`,
    /// `P.dy` (`P.dz`): one Newton solve of the nominal kinematics per output
    /// time.
    pub nominal_positions: bool,
}

impl Needs {
    /// Every output (the FMU's).
    pub const ALL: Needs = Needs {
        tables: true,
        nominal_positions: true,
    };
}

/// One simulation of a [`MechanismModel`].
pub struct MechanismInstance {
    pub(super) scene: Arc<MechanismScene>,
    pub(super) layout: Layout,
    /// Relative Newton tolerance [1] of the nonlinear fidelity's next
    /// build: [`Settings::newton_rtol`] until an initialisation reads the
    /// parameter `newtonTolerance` (which every step applies again).
    pub(super) newton_rtol: f64,
    /// End of the tables built at initialisation [s].
    pub(super) horizon: f64,
    pub(super) core: Option<Core>,
    /// Tables kept across re-configurations with the same grid.
    pub(super) tables: Option<(f64, Linearizer, Arc<Tables>)>,
    pub(super) key: Option<Key>,
    pub(super) ami_cache: AmiCache,
    pub(super) set_up: SetUpCache,
    pub(super) physics: Arc<PhysicsSource>,
    /// The physics values `scene` was built with.
    pub(super) physics_values: Vec<f64>,
    /// The last choice of `fidelity = auto` and the parameters (and t0,
    /// horizon) it was made for.
    pub(super) auto: Option<(Vec<f64>, auto::Choice)>,
    /// Exact nominal u0(t), M̄ee0(t) (built with the first core).
    pub(super) nominal: Option<CachedNominal>,
    pub(super) pending_log: Option<String>,
    pub(super) du: Vec<f64>,
    pub(super) sigma: Vec<f64>,
    pub(super) out: Outputs,
    /// The outputs that are read ([`Needs`]).
    pub(super) needs: Needs,
}

/// A state of a plant core: time [s], q, q̇, q̈ ([`MechanismInstance::core_state`]).
pub type CoreState<'a> = (f64, &'a [f64], &'a [f64], &'a [f64]);

impl MechanismInstance {
    /// The result row of `flexplant simulate` (the columns of
    /// [`crate::engine::output::Probe`]: time, e[i], tau[i], P.x, P.y, P.v)
    /// of the outputs last written, at time t [s]; P.z where `has_z`
    /// ([`crate::engine::output::z_columns`]).
    pub fn csv_row(&self, t: f64, has_z: &[bool], row: &mut Vec<f64>) {
        self.out.csv_row(t, has_z, row);
    }

    /// The current state of the core (diagnostics, tests): time [s] and
    /// q, q̇, q̈ of the nonlinear fidelity (absolute), δq, δq̇, δq̈ of the
    /// others (the AMI's reconstructed by its mode correction); None before
    /// initialisation.
    pub fn core_state(&self) -> Option<CoreState<'_>> {
        Some(match self.core.as_ref()? {
            Core::Nonlinear(b) => {
                let s = b.1.sim.state();
                (s.t, &s.q[..], &s.qd[..], &s.qdd[..])
            }
            Core::Perturbation(p) => (p.state.t, &p.state.q[..], &p.state.qd[..], &p.state.qdd[..]),
            Core::Ami(a) => {
                let s = &a.pert.state;
                (s.t, &s.q[..], &s.qd[..], &s.qdd[..])
            }
        })
    }

    /// The outputs last written (every joint's e, τ, δe, δτ; every output
    /// point's position and deviation; the frequencies).
    pub fn outputs(&self) -> &Outputs {
        &self.out
    }

    /// Newton iterations of the nonlinear fidelity so far (None for the
    /// other fidelities).
    pub fn newton_iterations(&self) -> Option<usize> {
        match &self.core {
            Some(Core::Nonlinear(b)) => Some(b.1.sim.stats().newton_iterations),
            _ => None,
        }
    }

    /// Tell the instance which outputs are read ([`Needs`]; before
    /// initialisation: a change drops the core and tables, rebuilt by the
    /// next initialisation).
    pub fn set_needs(&mut self, needs: Needs) {
        if needs != self.needs {
            self.needs = needs;
            self.core = None;
            self.tables = None;
            self.key = None;
        }
    }

    /// Whether the core of `key` leaves out the tables along the experiment
    /// ([`Needs::tables`]).
    fn lean(&self, key: &Key) -> bool {
        key.fidelity == Fidelity::Nonlinear && !self.needs.tables
    }

    /// What the instance has stored along time: the grid points of its
    /// linearisation tables and of its nominal dynamics' Newton starts (0
    /// before initialisation).
    pub fn stored_points(&self) -> (usize, usize) {
        (
            self.core.as_ref().map_or(0, |c| c.pert().tab.len()),
            match self.nominal.as_ref().map(|n| &n.dynamics) {
                Some(NominalJointDynamics::FiniteElement(nd)) => nd.grid_points(),
                _ => 0,
            },
        )
    }
    /// Switch to the model of the physics `values` (the tunable parameters
    /// in layout order) if it is not the current one: the variant of the
    /// model's cache (built from the scene on first use); tables, core and
    /// nominal dynamics are rebuilt by the next [`Self::build`].
    pub(super) fn use_physics(&mut self, values: &[f64]) -> Result<(), String> {
        if self.physics_values == values {
            return Ok(());
        }
        let v = self.physics.variant(values)?;
        self.scene = v.scene;
        self.set_up = v.set_up;
        self.ami_cache = v.ami_cache;
        self.physics_values = v.values;
        self.core = None;
        self.tables = None;
        self.key = None;
        self.nominal = None;
        Ok(())
    }

    /// An instance of the same model and physics at its start, sharing the
    /// caches (the runs of `fidelity = auto`).
    fn sibling(&self) -> MechanismInstance {
        MechanismInstance::at_start(
            self.scene.clone(),
            self.layout,
            (self.newton_rtol, self.horizon),
            (self.ami_cache.clone(), self.set_up.clone()),
            self.physics.clone(),
            self.physics_values.clone(),
        )
    }

    /// An instance before initialisation: the scene and physics values it
    /// is built for, (Newton rtol, horizon [s]), the caches it shares.
    pub(super) fn at_start(
        scene: Arc<MechanismScene>,
        l: Layout,
        (newton_rtol, horizon): (f64, f64),
        (ami_cache, set_up): (AmiCache, SetUpCache),
        physics: Arc<PhysicsSource>,
        physics_values: Vec<f64>,
    ) -> MechanismInstance {
        MechanismInstance {
            scene,
            layout: l,
            newton_rtol,
            horizon,
            core: None,
            tables: None,
            key: None,
            ami_cache,
            set_up,
            physics,
            physics_values,
            nominal: None,
            pending_log: None,
            auto: None,
            du: vec![0.0; l.n_act],
            sigma: vec![0.0; l.n_flex],
            out: Outputs::new(l.n_joints, l.n_points, l.n_omega),
            needs: Needs::ALL,
        }
    }

    /// `fidelity = auto` ([`crate::mechanism::auto`]): the representative runs over
    /// [t0, horizon] at the scene's step with the parameters of `values`,
    /// the choice logged at the first step; the same parameters, t0 and
    /// horizon again reuse the last choice.
    fn choose_auto(&mut self, t0: f64, values: &[f64]) -> Result<auto::Choice, String> {
        let l = self.layout;
        let (tol, wb) = (values[l.tip_tolerance], values[l.auto_bandwidth]);
        if !(tol > 0.0 && tol.is_finite() && wb >= 0.0 && wb.is_finite()) {
            return Err(format!(
                "fidelity auto: tipTolerance = {tol} m must be positive, autoBandwidth = {wb} rad/s non-negative"
            ));
        }
        // every parameter (what the runs depend on), t0 and the horizon
        let params: Vec<f64> = (0..l.du)
            .chain(l.modes..l.modes + 3)
            .chain([
                l.exact_nominal,
                l.max_deviation,
                l.newton_tolerance,
                l.tip_tolerance,
                l.auto_bandwidth,
            ])
            .chain(l.physics..l.physics + l.n_physics)
            .map(|i| values[i])
            .chain([t0, self.horizon])
            .collect();
        if let Some((p, c)) = &self.auto {
            if *p == params {
                return Ok(c.clone());
            }
        }
        let start = Instant::now();
        let h = self.scene.simulation.step;
        let t_end = self.horizon;
        let steps = ((t_end - t0) / h).round();
        if !(1.0..=1e6).contains(&steps) {
            return Err(format!(
                "fidelity auto: the representative run over [{t0}, {t_end}] s at the step {h} s would take {steps} steps (expected 1 to 1e6)"
            ));
        }
        let steps = steps as usize;
        let dims = if l.point_stride == 7 { 3 } else { 2 };
        let gains = crate::control::PidGains::from_bandwidth(wb, 0.8);
        let cands = auto::candidates(self.scene.mechanism.n_dofs());
        let run = |c: &auto::Candidate| -> Result<Vec<f64>, String> {
            let mut sib = self.sibling();
            let mut v = values.to_vec();
            v[l.fidelity] = c.fidelity.item();
            if let Some(k) = c.correction {
                v[l.modes] = c.modes as f64;
                v[l.mode_correction] = correction_item(k);
            }
            for x in &mut v[l.du..l.du + l.n_act] {
                *x = 0.0;
            }
            sib.set_experiment(t0, Some(t_end));
            sib.initialize(t0, &mut v).map_err(|e| e.message)?;
            let joints: Vec<usize> = sib
                .core
                .as_ref()
                .map(|c| {
                    let js = &c.pert().lin.nominal.joints;
                    (0..l.n_act)
                        .map(|a| {
                            js.iter()
                                .position(|j| matches!(j.role, JointRole::Actuated { actuator, .. } if actuator == a))
                                .unwrap_or(0)
                        })
                        .collect()
                })
                .unwrap_or_default();
            let mut pid = crate::control::DecoupledPid::new(l.n_act, gains, h);
            let (mut de, mut du) = (vec![0.0; l.n_act], vec![0.0; l.n_act]);
            let mut rows = Vec::with_capacity(steps * l.n_points * dims);
            // t = t0 + k h, as an importer computes it (closed_loop.py)
            for k in 0..steps {
                let t = t0 + k as f64 * h;
                if wb > 0.0 && l.n_act > 0 {
                    for (d, &j) in de.iter_mut().zip(&joints) {
                        *d = v[l.de + j];
                    }
                    pid.update(&de, &v[l.mee..l.mee + l.n_act * l.n_act], &mut du);
                    // a proportional action Kp[a] inside the plant is taken
                    // off the controller's (the examples' kp_split): the loop's
                    // total law is the same with or without it
                    for ((u, d), k) in du.iter_mut().zip(&de).zip(&v[l.kp..l.kp + l.n_act]) {
                        *u += k * d;
                    }
                    v[l.du..l.du + l.n_act].copy_from_slice(&du);
                }
                sib.do_step(t, h, &mut v, &mut crate::plant::NoLog)
                    .map_err(|e| match e {
                        StepError::Input(m) => m,
                        StepError::Diverged { time, message } => {
                            format!("diverged at t = {time} s: {message}")
                        }
                    })?;
                for p in 0..l.n_points {
                    let at = l.points + l.point_stride * p + dims;
                    rows.extend_from_slice(&v[at..at + dims]);
                }
            }
            Ok(rows)
        };
        let mut c = auto::choose(&cands, tol, dims, run)?;
        c.report = format!(
            "fidelity auto (tipTolerance {tol} m, autoBandwidth {wb} rad/s, {steps} steps of {h} s): {}: {}, estimate {:.3e} m; selection took {:.3} s",
            c.report,
            c.candidate.name(),
            c.estimate,
            start.elapsed().as_secs_f64()
        );
        self.auto = Some((params, c.clone()));
        Ok(c)
    }

    fn read_key(&self, values: &[f64]) -> Result<Key, String> {
        let l = self.layout;
        let fidelity = Fidelity::from_item(values[l.fidelity]).ok_or_else(|| {
            format!(
                "fidelity = {} (expected 1 nonlinear, 2 perturbation or 3 ami)",
                values[l.fidelity]
            )
        })?;
        let mv = values[l.modes];
        if !(mv >= 1.0 && mv.fract() == 0.0 && mv <= 1e6) {
            return Err(format!(
                "parameter modes = {mv} (expected a positive integer, at most the number of modal DOFs)"
            ));
        }
        let correction = correction_from_item(values[l.mode_correction]).ok_or_else(|| {
            format!(
                "parameter modeCorrection = {} (expected 1 displacement, 2 acceleration or 3 excitation)",
                values[l.mode_correction]
            )
        })?;
        let ami = AmiChoice {
            modes: mv as usize,
            correction,
            frozen: values[l.frozen] != 0.0,
        };
        let si = values[l.stiffening] as i64;
        let stiffening = *Stiffening::ALL
            .get((si - 1).max(0) as usize)
            .filter(|_| si >= 1)
            .ok_or_else(|| format!("stiffening = {si} (expected 1..=5)"))?;
        let rho = values[l.rho_inf];
        GenAlphaParams::from_rho_inf(rho).map_err(|m| format!("parameter rhoInf: {m}"))?;
        let grid = values[l.grid];
        if !(grid > 0.0 && grid.is_finite()) {
            return Err(format!("parameter grid = {grid} s (expected > 0)"));
        }
        let kp = values[l.kp..l.kp + l.n_act].to_vec();
        if let Some(k) = kp.iter().find(|k| !(k.is_finite() && **k >= 0.0)) {
            return Err(format!("Kp = {k} (expected a finite, non-negative gain)"));
        }
        Ok(Key {
            fidelity,
            config: Config {
                stiffening,
                kp,
                internal_excitation: values[l.excitation] != 0.0,
                rho_inf: rho,
                n_omega: l.n_omega,
            },
            grid,
            ami,
        })
    }

    /// Build (or reuse) the core for `key` starting at t0.
    pub(super) fn build(&mut self, key: &Key, t0: f64) -> Result<(), String> {
        let start = Instant::now();
        let mut recomputed = false;
        // recover tables from an existing core or the cache
        if let Some(core) = self.core.take() {
            let p = core.into_pert();
            let grid = p.tab.dt;
            let (lin, tab) = p.into_parts();
            self.tables = Some((grid, lin, tab));
        }
        let reuse = matches!(&self.tables, Some((g, _, tab)) if *g == key.grid && tab.t0 == t0);
        let poisoned = |_| "the set-up cache is poisoned".to_string();
        // the experiment may be longer than the one the tables were built for
        let horizon = self.horizon.max(t0 + key.grid);
        // without the tables: the first grid interval only
        let t_end = if self.lean(key) {
            t0 + key.grid
        } else {
            horizon
        };
        if !reuse {
            let mut lin = Linearizer::new(&self.scene).map_err(|e| e.0)?;
            // (as f64: a tiny grid is refused by Tables::build, not here)
            let count = Tables::planned_points(&lin.nominal, t0, key.grid, t_end);
            let cached = {
                let cache = self.set_up.lock().map_err(poisoned)?;
                cache
                    .tables
                    .iter()
                    .find(|t| t.dt == key.grid && t.t0 == t0 && t.len() as f64 == count)
                    .cloned()
            };
            let tab = match cached {
                Some(tab) => {
                    // this linearizer's own start (the nonlinear fidelity's
                    // Newton start at t0, continued from t = 0)
                    lin.start_at(t0).map_err(|e| e.0)?;
                    tab
                }
                None => {
                    let tab =
                        Arc::new(Tables::build(&mut lin, t0, key.grid, t_end).map_err(|e| e.0)?);
                    let mut cache = self.set_up.lock().map_err(poisoned)?;
                    cache.table_builds += 1;
                    cache.tables.push(tab.clone());
                    recomputed = true;
                    tab
                }
            };
            self.tables = Some((key.grid, lin, tab));
        }
        let (_, mut lin, mut tab) = self.tables.take().expect("tables");
        if !tab.covers(t_end) {
            Arc::make_mut(&mut tab)
                .extend(&mut lin, t_end)
                .map_err(|e| e.0)?;
        }
        let n_points = tab.len();
        // the grid of the tables over the horizon, built or not
        let nominal_points = if t_end == horizon {
            n_points
        } else {
            Tables::planned_points(&lin.nominal, t0, key.grid, horizon) as usize
        };
        let same_modes = |m: &&ModesEntry| {
            Arc::ptr_eq(&m.0, &tab) && m.1 == key.config.stiffening && m.2 == key.config.kp
        };
        let modes = {
            let cache = self.set_up.lock().map_err(poisoned)?;
            cache.modes.iter().find(same_modes).map(|m| m.3.clone())
        };
        let known = modes.is_some();
        // the AMI's modal analysis first: its eigenvalues are the frequency
        // table's when the modal set is the active DOFs (not computed twice).
        // If it fails, the order of before: the perturbation's checks, then
        // the analysis again with its error
        let ami_shared = match key.fidelity {
            Fidelity::Ami if lin.mech.n_actuators() == key.config.kp.len() => {
                super::ami::shared(&self.ami_cache, &lin.mech, &tab, &key.config, key.grid).ok()
            }
            _ => None,
        };
        let modes = match (modes, &ami_shared) {
            (None, Some((s, _))) => {
                let mech = &lin.mech;
                let kp_dof = super::ami::kp_on_dofs(mech, &key.config.kp);
                let active = active_dofs(&flexible_flags(mech), &kp_dof);
                s.mode_table(&active, tab.len(), key.config.n_omega)
                    .map(Arc::new)
            }
            (m, _) => m,
        };
        let pert =
            Perturbation::with_modes(lin, tab, key.config.clone(), modes).map_err(|e| e.0)?;
        if !known {
            let mut cache = self.set_up.lock().map_err(poisoned)?;
            cache.modes.push((
                pert.tab.clone(),
                key.config.stiffening,
                key.config.kp.clone(),
                pert.modes.clone(),
            ));
        }
        if !reuse || self.nominal.is_none() {
            // Newton starts on the grid of the tables (module doc of
            // NominalDynamics: the same for an instance restored elsewhere)
            self.nominal = Some(CachedNominal::with_reduction(
                pert.lin.rigid.clone(),
                pert.lin.reduction().cloned(),
                &pert.lin.nominal,
                pert.tab.t0,
                pert.tab.dt,
                nominal_points,
            )?);
        }
        let mut ami_log = None;
        let core = match key.fidelity {
            Fidelity::Perturbation => Core::Perturbation(Box::new(pert)),
            Fidelity::Ami => {
                let (core, log) = match ami_shared {
                    Some((shared, log)) => super::ami::core_with(shared, log, pert, key)?,
                    None => super::ami::core(&self.ami_cache, pert, key)?,
                };
                ami_log = log;
                core
            }
            Fidelity::Nonlinear => super::nonlinear::core(pert, key, self.newton_rtol)?,
        };
        self.core = Some(core);
        let head = format!(
            "initialisation ({:?}, {}): {} in {:.3} s",
            key.fidelity,
            key.config.stiffening.name(),
            if recomputed {
                format!("nominal motion and linearisation tables at {n_points} grid points (grid {} s) computed", key.grid)
            } else {
                "tables reused, modes and stepper rebuilt".to_string()
            },
            start.elapsed().as_secs_f64()
        );
        self.pending_log = Some(match ami_log {
            Some(a) => format!("{head}; {a}"),
            None => head,
        });
        self.key = Some(key.clone());
        Ok(())
    }

    /// (Re)start the core at t0 at rest on the nominal motion, with
    /// accelerations consistent with the held inputs (the nonlinear
    /// fidelity from its start q(t0), kept in the model's set-up cache per
    /// (t0, Kp)); `nt` the relative Newton tolerance of the nonlinear
    /// fidelity.
    fn start_core(&mut self, t0: f64, nt: f64) -> Result<(), PlantError> {
        let (du, sg) = (&self.du, &self.sigma);
        match self.core.as_mut() {
            Some(Core::Perturbation(p)) => {
                p.set_inputs(du, sg);
                p.reset(t0).map_err(|e| PlantError::new(e.0))?;
            }
            Some(Core::Ami(a)) => {
                a.set_inputs(du, sg);
                a.reset(t0).map_err(PlantError::new)?;
            }
            Some(Core::Nonlinear(b)) => {
                let (p, nl) = (&b.0, &mut b.1);
                let nd = self
                    .nominal
                    .as_mut()
                    .ok_or_else(|| PlantError::new("internal: no nominal dynamics"))?;
                let kp = &self
                    .key
                    .as_ref()
                    .ok_or_else(|| PlantError::new("internal: no key after the build"))?
                    .config
                    .kp;
                let poisoned = |_| PlantError::new("the set-up cache is poisoned");
                let known = {
                    let cache = self.set_up.lock().map_err(poisoned)?;
                    let same = |s: &&StartEntry| s.0 == t0 && s.1 == *kp;
                    cache.starts.iter().find(same).map(|s| s.2.clone())
                };
                let q = match known {
                    Some(q) => q,
                    None => {
                        let q: Arc<[f64]> = nonlinear_start(p, nd, kp, t0)
                            .map_err(PlantError::new)?
                            .into();
                        let mut cache = self.set_up.lock().map_err(poisoned)?;
                        if cache.starts.len() == MAX_STARTS {
                            cache.starts.remove(0);
                        }
                        cache.starts.push((t0, kp.clone(), q.clone()));
                        q
                    }
                };
                nl.set_newton_tolerance(nt);
                nl.hold(p, nd, du, sg, t0).map_err(PlantError::new)?;
                let qd = vec![0.0; q.len()];
                nl.sim.seed_coordinates(p.lin.start_coords());
                nl.sim
                    .set_state(t0, &q, &qd)
                    .map_err(|e| PlantError::new(e.to_string()))?;
            }
            None => return Err(PlantError::new("internal: no plant core after the build")),
        }
        Ok(())
    }

    /// Hold the inputs du, sigma of `values`; Ok(true) if they differ from
    /// the held ones (a jump at this communication point).
    pub(super) fn read_inputs(&mut self, values: &[f64]) -> Result<bool, String> {
        let l = self.layout;
        let du = &values[l.du..l.du + l.n_act];
        // without sigma inputs the held sigma stays zero
        let sg = &values[l.sigma..l.sigma + l.n_sigma];
        if let Some(i) = du.iter().position(|v| !v.is_finite()) {
            return Err(format!("input du[{}] = {} is not finite", i + 1, du[i]));
        }
        if let Some(i) = sg.iter().position(|v| !v.is_finite()) {
            return Err(format!("input sigma[{}] = {} is not finite", i + 1, sg[i]));
        }
        let changed = self.du != du || self.sigma[..l.n_sigma] != *sg;
        self.du.copy_from_slice(du);
        self.sigma[..l.n_sigma].copy_from_slice(sg);
        Ok(changed)
    }

    /// Outputs of the current state into `values`.
    pub(super) fn write_outputs(&mut self, values: &mut [f64]) {
        let Some(core) = self.core.as_mut() else {
            return;
        };
        let l = self.layout;
        let t = core.time();
        let exact = values[l.exact_nominal] != 0.0 || matches!(core, Core::Nonlinear(_));
        if exact {
            let nominal_ok = match &mut self.nominal {
                Some(nd) => nd.eval(t, &core.pert().lin.nominal).is_ok(),
                None => false,
            };
            match (&self.nominal, nominal_ok) {
                (Some(nd), true) => {
                    values[l.mee..l.mee + l.n_act * l.n_act].copy_from_slice(nd.mee());
                    values[l.u0..l.u0 + l.n_act].copy_from_slice(nd.u0());
                }
                _ => values[l.mee..l.u0 + l.n_act].fill(f64::NAN),
            }
        } else {
            // the linearisation tables: M̄ee0 is the joint block of M0 at the
            // nominal (ε = 0) configuration, u0 the tabulated feedforward
            let p = core.pert();
            let (tab, joints) = (&p.tab, &p.lin.nominal.joints);
            let (i, w) = tab.locate(t);
            for ja in joints {
                let JointRole::Actuated {
                    actuator: a,
                    dof: da,
                } = ja.role
                else {
                    continue;
                };
                values[l.u0 + a] = tab.u0.lerp(i, w, a);
                for jb in joints {
                    if let JointRole::Actuated {
                        actuator: b,
                        dof: db,
                    } = jb.role
                    {
                        values[l.mee + a * l.n_act + b] = tab.m.lerp(i, w, da * tab.n + db);
                    }
                }
            }
        }
        match core {
            Core::Perturbation(p) => p.sample(&mut self.out),
            Core::Ami(a) => a.sample(&mut self.out),
            Core::Nonlinear(b) => {
                let (p, nl) = (&b.0, &mut b.1);
                let u0 = &values[l.u0..l.u0 + l.n_act];
                sample_nonlinear(p, nl, u0, self.needs, &mut self.out);
            }
        }
        values[l.de..l.de + l.n_joints].copy_from_slice(&self.out.de);
        values[l.dtau..l.dtau + l.n_joints].copy_from_slice(&self.out.dtau);
        for (k, p) in self.out.points.iter().enumerate() {
            let at = l.points + l.point_stride * k;
            if l.point_stride == 7 {
                values[at..at + 3].copy_from_slice(&p.r);
                values[at + 3..at + 6].copy_from_slice(&p.dr);
                values[at + 6] = p.v;
            } else {
                values[at..at + 5].copy_from_slice(&p.planar());
            }
        }
        values[l.omega..l.omega + l.n_omega].copy_from_slice(&self.out.omega);
    }
}

/// The log line of the start state at t0 ([`crate::perturbation::statics`]).
fn start_note(p: &Perturbation, t0: f64) -> String {
    use crate::engine::scene::Start;
    let l = &p.lin;
    if crate::perturbation::statics::applies(l.start, &l.mech, &l.nominal, t0) {
        if l.start == Start::Static {
            format!("start at t0 = {t0} s: at rest in static equilibrium under the loads with the actuated joints held at e0(t0) (driven by u0(t) + du from t0)")
        } else {
            format!(
                "start at t0 = {t0} s: at rest in static equilibrium under the loads with the joints free under u = u0(t0)"
            )
        }
    } else if l.start != Start::Undeformed && l.mech.has_loads() {
        format!("start at t0 = {t0} s: the nominal motion is not at rest, so the start is the undeformed nominal state (not the static equilibrium)")
    } else {
        format!("start at t0 = {t0} s: the undeformed nominal state")
    }
}

impl PlantInstance for MechanismInstance {
    fn initialize(&mut self, t0: f64, values: &mut [f64]) -> Result<(), PlantError> {
        let l = self.layout;
        let ms = values[l.max_step];
        if !(ms > 0.0 && ms.is_finite()) {
            return Err(PlantError::new(format!(
                "parameter maxStep = {ms} s must be positive and finite"
            )));
        }
        let nt = values[l.newton_tolerance];
        check_newton_tolerance(nt).map_err(|m| PlantError::new(format!("parameter {m}")))?;
        self.newton_rtol = nt;
        self.use_physics(&values[l.physics..l.physics + l.n_physics])
            .map_err(PlantError::new)?;
        let mut auto_report = None;
        let key = if values[l.fidelity] == AUTO_ITEM {
            let c = self.choose_auto(t0, values).map_err(PlantError::new)?;
            auto_report = Some(c.report.clone());
            let mut chosen = values.to_vec();
            chosen[l.fidelity] = c.candidate.fidelity.item();
            if let Some(k) = c.candidate.correction {
                chosen[l.modes] = c.candidate.modes as f64;
                chosen[l.mode_correction] = correction_item(k);
            }
            values[l.tip_error] = c.estimate;
            self.read_key(&chosen).map_err(PlantError::new)?
        } else {
            values[l.tip_error] = 0.0;
            self.read_key(values).map_err(PlantError::new)?
        };
        values[l.chosen_fidelity] = key.fidelity.item();
        let ami = key.fidelity == Fidelity::Ami;
        values[l.chosen_modes] = if ami { key.ami.modes as f64 } else { 0.0 };
        values[l.chosen_correction] = if ami {
            correction_item(key.ami.correction)
        } else {
            0.0
        };
        let _ = self.read_inputs(values).map_err(PlantError::new)?;
        let horizon = self.horizon;
        let lean = self.lean(&key);
        let same = self.key.as_ref() == Some(&key)
            && self
                .core
                .as_ref()
                .is_some_and(|c| c.pert().tab.t0 == t0 && (lean || c.pert().tab.covers(horizon)));
        if !same {
            self.build(&key, t0).map_err(PlantError::new)?;
        }
        if let Some(r) = auto_report {
            self.pending_log = Some(match self.pending_log.take() {
                Some(b) => format!("{r}; {b}"),
                None => r,
            });
        }
        // (re)start the core at t0; a core that did not start holds no
        // valid state (nothing to step or to save): it goes
        if let Err(e) = self.start_core(t0, nt) {
            self.core = None;
            return Err(e);
        }
        if let Some(why) = self.core.as_ref().map(|c| start_note(c.pert(), t0)) {
            self.pending_log = Some(match self.pending_log.take() {
                Some(l) => format!("{l}; {why}"),
                None => why,
            });
        }
        self.write_outputs(values);
        Ok(())
    }

    /// The tables are built over [start, stop] (the AMI's up front; the
    /// other fidelities extend theirs lazily beyond); without a stop time
    /// over the default experiment's, the AMI then refusing to step beyond
    /// it unless the nominal motion has come to rest.
    fn set_experiment(&mut self, _start: f64, stop: Option<f64>) {
        self.horizon = stop.unwrap_or(self.scene.simulation.t_end);
    }

    fn do_step(
        &mut self,
        t: f64,
        h: f64,
        values: &mut [f64],
        log: &mut dyn SolverLog,
    ) -> Result<(), StepError> {
        let l = self.layout;
        if let Some(m) = self.pending_log.take() {
            if log.enabled() {
                log.log(&m);
            }
        }
        let max_step = values[l.max_step];
        let (n_sub, h_sub) = substep_plan(t, h, max_step)?;
        check_max_deviation(values[l.max_deviation]).map_err(StepError::Input)?;
        let nt = values[l.newton_tolerance];
        check_newton_tolerance(nt).map_err(|m| StepError::Input(format!("parameter {m}")))?;
        let jump = self.read_inputs(values).map_err(StepError::Input)?;
        let t_end = t + h;
        let lean = self.key.as_ref().is_some_and(|k| self.lean(k));
        let Some(core) = self.core.as_mut() else {
            return Err(StepError::Input("the plant is not initialised".into()));
        };
        core.pert_mut().set_bound_scale(values[l.max_deviation]);
        if let Core::Ami(a) = core {
            a.set_inputs(&self.du, &self.sigma);
            let r = a.step_planned(t, h, (n_sub, h_sub));
            if !matches!(r, Err(StepError::Input(_))) {
                self.write_outputs(values);
            }
            return r;
        }
        // (a nonlinear core without tables keeps its first grid interval)
        if !lean {
            core.pert_mut()
                .cover(t_end)
                .map_err(|e| StepError::Diverged {
                    time: t,
                    message: format!("extending the linearisation tables: {}", e.0),
                })?;
        }
        let plan = (n_sub, h_sub);
        let result = match core {
            Core::Perturbation(p) => {
                p.set_inputs(&self.du, &self.sigma);
                communication_step(&mut **p, t, h, plan, jump)
            }
            Core::Ami(_) => Err(StepError::Input("internal: ami core not stepped".into())),
            Core::Nonlinear(b) => {
                let (p, nl) = (&b.0, &mut b.1);
                nl.set_newton_tolerance(nt);
                let Some(nd) = self.nominal.as_mut() else {
                    return Err(StepError::Input("the plant is not initialised".into()));
                };
                let mut s = Stepping {
                    p,
                    nl,
                    nd,
                    du: &self.du,
                    sigma: &self.sigma,
                };
                communication_step(&mut s, t, h, plan, jump)
            }
        };
        self.write_outputs(values);
        result
    }

    fn save_state(&self, out: &mut Vec<f64>) {
        self.save(out)
    }

    fn restore_state(&mut self, state: &[f64]) -> Result<(), PlantError> {
        self.restore(state)
    }
}
