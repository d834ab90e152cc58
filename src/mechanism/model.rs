//! The immutable mechanism plant ([`MechanismModel`]): the scene, its
//! settings and variable table, the tunable physics and the caches its
//! instances share (linearisation and frequency tables, AMI operators).

use std::sync::{Arc, Mutex};

use model_description::ModelDescription;

use crate::engine::element::ElementModel;
use crate::engine::model::DofKind;
use crate::engine::scene::{MechanismScene, Overrides};
use crate::integrator::GenAlphaParams;
use crate::perturbation::linearize::{Linearizer, Tables};
use crate::perturbation::{Settings, Stiffening};
use crate::plant::{PlantInstance, PlantModel};
use crate::scene::{Scene, SceneError};

use super::ami::AmiShared;
use super::instance::MechanismInstance;
use super::tunable::{Physics, MAX_VARIANTS};
use super::variables::{Counts, Layout};

/// The immutable mechanism plant.
pub struct MechanismModel {
    pub(super) scene: Arc<MechanismScene>,
    pub(super) settings: Settings,
    pub(super) layout: Layout,
    /// Flexible DOF units: "N" (beam deformation) or "N.m" (hinge).
    pub(super) sigma_units: Vec<&'static str>,
    pub(super) joint_names: Vec<String>,
    /// AMI tables and modal tracks built so far, shared by the instances.
    pub(super) ami_cache: AmiCache,
    /// Linearisation and frequency tables built so far, shared likewise.
    pub(super) set_up: SetUpCache,
    /// The tunable physics and the models built for their values.
    pub(super) physics: Arc<PhysicsSource>,
}

/// Where a model's tunable physics come from, and the models built so far
/// for the values the instances asked for (one [`Variant`] per value set,
/// the scene's own first).
pub(super) struct PhysicsSource {
    pub(super) physics: Physics,
    /// The scene the variants are rebuilt from (None: a model of a loaded
    /// scene without its source, which has no tunable parameters).
    pub(super) scene: Option<Scene>,
    pub(super) overrides: Overrides,
    pub(super) variants: Mutex<Vec<Variant>>,
    /// Models rebuilt from the scene so far (what an instance with values
    /// seen before does not redo).
    pub(super) rebuilds: std::sync::atomic::AtomicUsize,
}

/// The model of one set of physics values, with its own caches (tables
/// and AMI operators depend on the physics).
#[derive(Clone)]
pub(super) struct Variant {
    pub(super) values: Vec<f64>,
    pub(super) scene: Arc<MechanismScene>,
    pub(super) set_up: SetUpCache,
    pub(super) ami_cache: AmiCache,
}

impl PhysicsSource {
    /// The variant of `values` (built from the scene on first use; at most
    /// [`MAX_VARIANTS`] are kept, the oldest after the scene's own dropped).
    pub(super) fn variant(&self, values: &[f64]) -> Result<Variant, String> {
        let poisoned = |_| "the physics cache is poisoned".to_string();
        if let Some(v) = self
            .variants
            .lock()
            .map_err(poisoned)?
            .iter()
            .find(|v| v.values == values)
        {
            return Ok(v.clone());
        }
        let scene = self
            .scene
            .as_ref()
            .ok_or("internal: physical parameters without a source scene")?;
        let rebuilt = self.physics.rebuilt_scene(scene, values)?;
        let ms = crate::engine::scene::load(&rebuilt, &self.overrides).map_err(|e| {
            format!(
                "the scene with these physical parameters is refused: {}{}",
                e.field.map_or(String::new(), |f| format!("field `{f}`: ")),
                e.message
            )
        })?;
        self.rebuilds
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let v = Variant {
            values: values.to_vec(),
            scene: Arc::new(ms),
            set_up: Arc::new(Mutex::new(SetUp::default())),
            ami_cache: Arc::new(Mutex::new(Vec::new())),
        };
        let mut all = self.variants.lock().map_err(poisoned)?;
        if all.len() >= MAX_VARIANTS {
            let oldest = 1.min(all.len() - 1);
            all.remove(oldest);
        }
        all.push(v.clone());
        Ok(v)
    }
}

/// The per-model cache of [`AmiShared`] (one per [`super::ami::AmiKey`]).
pub(super) type AmiCache = Arc<Mutex<Vec<Arc<AmiShared>>>>;

/// The per-model cache of the immutable set-up: linearisation tables per
/// (grid, t0, length), frequency tables per (tables, stiffening, Kp), the
/// nonlinear fidelity's start per (t0, Kp), and how many tables were built
/// (what a second instance with the same parameters does not redo).
pub(super) type SetUpCache = Arc<Mutex<SetUp>>;

/// A frequency table and what it was built from: tables, stiffening, Kp.
pub(super) type ModesEntry = (
    Arc<Tables>,
    Stiffening,
    Vec<f64>,
    Arc<crate::perturbation::modes::ModeTable>,
);

/// The nonlinear fidelity's start q(t0) [m, rad] and what it was computed
/// from: t0 [s], Kp per actuator [N m/rad]
/// ([`super::nonlinear::nonlinear_start`], a function of these and the
/// model's physics alone).
pub(super) type StartEntry = (f64, Vec<f64>, Arc<[f64]>);

/// Most nonlinear starts kept per model (the oldest is dropped).
pub(super) const MAX_STARTS: usize = 8;

#[derive(Default)]
pub(super) struct SetUp {
    pub(super) tables: Vec<Arc<Tables>>,
    pub(super) modes: Vec<ModesEntry>,
    pub(super) starts: Vec<StartEntry>,
    pub(super) table_builds: usize,
}

impl MechanismModel {
    /// Build the plant of a mechanism scene (errors name file, line, field).
    pub fn from_scene(scene: &Scene) -> Result<MechanismModel, SceneError> {
        let settings = Settings::from_scene(scene)?;
        let physics = Physics::from_scene(scene)?;
        let ms = crate::engine::scene::load(scene, &Overrides::default())?;
        let mut m = MechanismModel::from_parts(ms, settings)
            .map_err(|e| SceneError::field(scene, "hinges", e.0))?;
        m.set_physics(physics, scene.clone(), Overrides::default());
        Ok(m)
    }

    /// Expose `physics` as parameters (appended to the variable table),
    /// rebuilt from `scene` loaded with `overrides`.
    fn set_physics(&mut self, physics: Physics, scene: Scene, overrides: Overrides) {
        self.layout.n_physics = physics.params.len();
        self.layout.physics = self.layout.len;
        self.layout.len += physics.params.len();
        let base = Variant {
            values: physics.starts(),
            scene: self.scene.clone(),
            set_up: self.set_up.clone(),
            ami_cache: self.ami_cache.clone(),
        };
        self.physics = Arc::new(PhysicsSource {
            physics,
            scene: Some(scene),
            overrides,
            variants: Mutex::new(vec![base]),
            rebuilds: Default::default(),
        });
    }

    /// The tunable physical parameters (`[fmu] parameters`).
    pub fn physics(&self) -> &Physics {
        &self.physics.physics
    }

    /// Models rebuilt from the scene for physics values other than the
    /// scene's so far (instances with values seen before share them).
    pub fn physics_rebuilds(&self) -> usize {
        self.physics
            .rebuilds
            .load(std::sync::atomic::Ordering::Relaxed)
    }

    /// The plant of a loaded mechanism scene (e.g. with command-line
    /// overrides) and its `[perturbation]` settings. Error: a joint without
    /// a nominal motion (the perturbation method needs e0(t) for every
    /// joint).
    pub fn from_parts(
        ms: MechanismScene,
        settings: Settings,
    ) -> Result<MechanismModel, crate::perturbation::PerturbationError> {
        let lin = Linearizer::new(&ms)?;
        let mech = &ms.mechanism;
        let sigma_units: Vec<&'static str> = mech
            .dofs()
            .iter()
            .filter(|d| d.kind == DofKind::Flexible)
            .map(|d| mech.elements()[d.element.0].kind.stress_unit(d.local))
            .collect();
        let n_act = mech.n_actuators();
        let n_flex = sigma_units.len();
        let n_sigma = if settings.sigma_inputs { n_flex } else { 0 };
        let n_joints = lin.nominal.joints.len();
        let n_points = mech.outputs().len();
        let n_omega = n_flex.min(3);
        let spatial = crate::engine::output::z_columns(mech).contains(&true);
        let layout = Layout::new(Counts {
            n_act,
            n_flex,
            n_sigma,
            n_joints,
            n_points,
            point_stride: if spatial { 7 } else { 5 },
            n_omega,
        });
        let scene = Arc::new(ms);
        let (ami_cache, set_up): (AmiCache, SetUpCache) = Default::default();
        Ok(MechanismModel {
            joint_names: lin.nominal.joints.iter().map(|j| j.name.clone()).collect(),
            physics: Arc::new(PhysicsSource {
                physics: Physics::default(),
                scene: None,
                overrides: Overrides::default(),
                variants: Mutex::new(vec![Variant {
                    values: Vec::new(),
                    scene: scene.clone(),
                    set_up: set_up.clone(),
                    ami_cache: ami_cache.clone(),
                }]),
                rebuilds: Default::default(),
            }),
            scene,
            settings,
            layout,
            sigma_units,
            ami_cache,
            set_up,
        })
    }

    /// Number of linearisation tables built by the instances of this model
    /// so far (instances with the same grid and start share one).
    pub fn table_builds(&self) -> usize {
        self.set_up.lock().map(|s| s.table_builds).unwrap_or(0)
    }

    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// Number of modal DOFs of the `ami` fidelity with Kp = 0 (the upper
    /// bound of `modes` then; all DOFs when Kp > 0 on every joint).
    pub fn n_modal(&self) -> usize {
        let mech = &self.scene.mechanism;
        super::ami::modal_set(mech, &vec![0.0; mech.n_dofs()]).len()
    }

    /// The largest `modes` any Kp allows: every DOF of the mechanism (the
    /// modal set when Kp > 0 on every joint or the joints are prescribed).
    pub fn max_modes(&self) -> usize {
        self.scene.mechanism.n_dofs().max(1)
    }

    /// Start values of every variable (value reference = index).
    pub fn start_values(&self) -> Vec<f64> {
        self.description().start_values()
    }
}

impl PlantModel for MechanismModel {
    fn description(&self) -> ModelDescription {
        self.variables_description()
    }

    fn check_value(&self, vr: usize, x: f64) -> Result<(), String> {
        let l = self.layout;
        if vr == l.max_step {
            crate::plant::check_max_step(x)
        } else if vr == l.rho_inf {
            GenAlphaParams::from_rho_inf(x).map(|_| ())
        } else if vr == l.max_deviation {
            check_max_deviation(x)
        } else if vr == l.newton_tolerance {
            check_newton_tolerance(x)
        } else if vr == l.tip_tolerance && x <= 0.0 {
            Err("tipTolerance must be positive [m]".into())
        } else if (l.kp..l.kp + l.n_act).contains(&vr) && x < 0.0 {
            Err("a gain Kp must not be negative [N m/rad]".into())
        } else if vr == l.grid && x <= 0.0 {
            Err("grid must be positive [s]".into())
        } else if (l.physics..l.physics + l.n_physics).contains(&vr) {
            self.physics.physics.check(vr - l.physics, x)
        } else {
            Ok(())
        }
    }

    fn instantiate(&self) -> Box<dyn PlantInstance> {
        Box::new(self.new_instance())
    }

    fn documentation(&self) -> String {
        format!(
            "<h2>{}: flexible mechanism</h2>\n<p>{}</p>\n\
             <p>Fidelities: <code>nonlinear</code> (the planar SPACAR-style engine, implicit generalised-&alpha;, \
             actuators driven by u0(t) + du) and <code>perturbation</code> (Jonker &amp; Aarts: first-order \
             perturbation of the nominal rigid-link motion, M0 dq'' + (C0 + D0) dq' + (Kee + N0 + G0) dq = [du; sigma_em0], \
             tables on a grid of <code>grid</code> s, linear interpolation, generalised-&alpha;). \
             Variants <code>stiffening</code>: {}.</p>\n\
             <p><code>ami</code>: Adaptive Modal Integration of the perturbation model (slides 11&ndash;14) with              <code>modes</code> modes tracked along the trajectory (modal analysis of K<sub>S0</sub> = &frac12;(K0 + K0<sup>T</sup>)              incl. <code>Kp</code>, mass-normalised, ordered by MAC, built once per configuration over the default              experiment and shared by the instances; its time and any mode crossing or veering are logged, category              logSolver). The modal set is every DOF when the joints are prescribed or every actuated joint has              <code>Kp</code> &gt; 0, else the flexible DOFs with the joints kept physical.              <code>modeCorrection</code>: <code>displacement</code> (dq = &Phi;&eta;), <code>acceleration</code>              (dq = K0<sup>-1</sup>(r &minus; M0 dq'' &minus; C0 dq') with the modal dq', dq'') or <code>excitation</code>              (default: dq = &Phi;&eta; + (K0<sup>-1</sup> &minus; &Phi;(&Phi;<sup>T</sup>K0&Phi;)<sup>-1</sup>&Phi;<sup>T</sup>)&sigma;0, the static              correction of the truncated modes for the tabulated excitation only, du through the retained modes: no direct              feed-through du &rarr; de). <code>frozenModes</code>: the              modes of the initial configuration without d&Phi;/dt, d&sup2;&Phi;/dt&sup2;. The AMI tables end at the stop time              given to fmi2SetupExperiment (without one: the default experiment's) unless the nominal motion comes to rest              before, when they hold its rest values for any later time.</p>\n\
             <p>Limits: at most {} degrees of freedom; linearisation tables of at most {} grid points and {} MiB              over [startTime, stopTime] (a finer <code>grid</code> is refused at initialisation with the reason); the              perturbation and nonlinear fidelities extend their tables lazily beyond stopTime within these limits; once              the nominal motion is at rest nothing more is stored. Any start time is accepted whose nominal configuration              is reached from t = 0 by continuation (at most {} steps of {} rad of joint travel).</p>\n\
             <p>Controller interface (slides 15&ndash;17): outputs <code>Mee[i,j]</code> [kg m&sup2;], the nominal              joint-space mass matrix M&#772;ee0(t) of the rigid-link model at e0(t), and <code>u0[i]</code> [N m], the              nominal feedforward (rigid-link inverse dynamics at t) that the plant applies itself, in every fidelity              (the nonlinear fidelity evaluates u0 exactly at every sub-step, independent of <code>grid</code>). An              external MIMO controller du = &minus;M&#772;ee0 H(s) de decouples the joints. <b>When <code>Kp[i]</code> is              set inside the plant (du = du_d &minus; Kp de), the external controller omits the proportional action              on that joint</b> and supplies only the integral and derivative parts.</p>\n\
             <p>A diverging perturbation state (e.g. <code>noGeometric</code> once the rotation rate exceeds the first \
             bending frequency) ends the simulation with fmi2Discard and fmi2Terminated; the log names the time and \
             the negative stiffness.</p>\n\
             <p><code>maxDeviation</code> [1]: in every fidelity a step ends with fmi2Discard (the message names the \
             time, the DOF and its value) when a deviation |dq_k| from the nominal motion exceeds <code>maxDeviation</code> \
             times its bound b_k: &pi; rad for a joint, 0.5 rad for a flexible hinge, 0.5 l0 m for a beam deformation \
             (a bending angle of 0.5 rad), where the first-order model is meaningless (default 1). The nonlinear \
             fidelity checks dq = q &minus; q0(t) after every sub-step, the perturbation fidelity its state after every \
             sub-step, the ami fidelity at every communication point.</p>\n\
             <p><code>newtonTolerance</code> [1] (tunable; the nonlinear fidelity only, the others ignore it): \
             the relative tolerance R of the Newton iterations of the implicit steps (as <code>flexplant simulate \
             --newton-tol</code>): an iteration ends when every |dq_k| &le; R/10 + R |q_k| [m or rad], dq_k the \
             displacement of the acceleration increment over max(step, 3 ms); in (0, 1e-2] (default 1e-9).</p>\n\
             <p><code>fidelity</code> = 4 (<code>auto</code>): at initialisation the FMU runs the experiment \
             (fmi2SetupExperiment's start and stop, at the default step) with the feedforward plus a decoupled PID \
             of bandwidth <code>autoBandwidth</code> [rad/s] (Kp = &omega;<sub>b</sub>&sup2;, Kd = 1.6 &omega;<sub>b</sub>, \
             Ki = Kp &omega;<sub>b</sub>/10; 0: feedforward only; a proportional action <code>Kp[i]</code> inside the \
             plant is subtracted from the controller's, so the total law stays that PID), once in the nonlinear \
             fidelity and then in the candidates cheapest first (ami with 1 to 8 modes, MDM, excitation, then MAM; \
             perturbation; nonlinear), with the parameters as set (<code>Kp[i]</code>, <code>maxStep</code>, the \
             physics), and uses the \
             first whose output-point error max |r<sub>P</sub> &minus; r<sub>P,nonlinear</sub>| is within \
             <code>tipTolerance</code> [m]. The choice is in <code>chosenFidelity</code>, <code>chosenModes</code>, \
             <code>chosenModeCorrection</code>, its error in <code>tipErrorEstimate</code>; every estimate is logged \
             (logSolver). The estimate is exact for a loop like the representative one and an estimate for another: \
             the error of a reduced model depends on the loop (give your bandwidth). It costs the runs, paid once at \
             initialisation.</p>\n{}",
            self.scene.name,
            self.scene.description,
            Stiffening::ALL
                .iter()
                .map(|s| format!("<code>{}</code> ({})", s.name(), s.description()))
                .collect::<Vec<_>>()
                .join("; "),
            crate::engine::scene::MAX_DOFS,
            crate::perturbation::linearize::MAX_GRID_POINTS,
            crate::perturbation::linearize::MAX_TABLE_BYTES >> 20,
            crate::perturbation::linearize::MAX_CONTINUATION_POINTS,
            crate::perturbation::linearize::CONTINUATION_TRAVEL,
            crate::plant::limits_html()
        ) + &self.physics.physics.documentation_html()
    }
}

/// Check the parameter `maxDeviation` [1]: positive and finite.
pub(super) fn check_max_deviation(x: f64) -> Result<(), String> {
    if x > 0.0 && x.is_finite() {
        Ok(())
    } else {
        Err(format!(
            "maxDeviation = {x} must be a positive, finite factor of the validity bounds"
        ))
    }
}

/// The largest `newtonTolerance` [1] accepted: beyond it the first Newton
/// increment is accepted for any realistic deflection.
pub const NEWTON_TOLERANCE_MAX: f64 = 1e-2;

/// Check the parameter `newtonTolerance` [1]: in (0, [`NEWTON_TOLERANCE_MAX`]].
pub(super) fn check_newton_tolerance(x: f64) -> Result<(), String> {
    if x > 0.0 && x <= NEWTON_TOLERANCE_MAX {
        Ok(())
    } else {
        Err(format!(
            "newtonTolerance = {x} must be a relative Newton tolerance in (0, {NEWTON_TOLERANCE_MAX:e}]"
        ))
    }
}

impl MechanismModel {
    /// A fresh instance at its start values (as [`PlantModel::instantiate`],
    /// with the concrete type).
    pub fn new_instance(&self) -> MechanismInstance {
        MechanismInstance::at_start(
            self.scene.clone(),
            self.layout,
            (self.settings.newton_rtol, self.scene.simulation.t_end),
            (self.ami_cache.clone(), self.set_up.clone()),
            self.physics.clone(),
            self.physics.physics.starts(),
        )
    }
}
