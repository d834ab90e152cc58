//! The mechanism FMU (`[plant] kind = "mechanism"`): one interface for every
//! fidelity.
//!
//! Variables (value reference = position in this order):
//!
//! | name | causality | type | meaning |
//! |---|---|---|---|
//! | `fidelity` | parameter (fixed) | Enumeration `Fidelity` | 1 `nonlinear`, 2 `perturbation` (default) |
//! | `stiffening` | parameter (fixed) | Enumeration `Stiffening` | 1 `full`, 2 `quasiStatic`, 3 `noRotation`, 4 `static`, 5 `noGeometric` |
//! | `internalExcitation` | parameter (fixed) | Boolean | apply σεm0(t) (default true) |
//! | `exactNominalOutputs` | parameter (tunable) | Boolean | `Mee`, `u0` by exact inverse dynamics (default true) or from the linearisation tables (perturbation and ami) |
//! | `maxStep` | parameter (tunable) | Real [s] | largest internal step |
//! | `rhoInf` | parameter (fixed) | Real | generalised-α ρ∞ |
//! | `grid` | parameter (fixed) | Real [s] | linearisation grid step |
//! | `Kp[i]` | parameter (fixed) | Real [N m/rad] | proportional gain of actuator i inside the plant |
//! | `du[i]` | input | Real [N.m] | actuator torque perturbation δu_d |
//! | `sigma[j]` | input | Real [N or N.m] | extra internal excitation on flexible DOF j |
//! | `de[i]` | output | Real [rad] | joint deviation e − e0(t) (0 for prescribed joints) |
//! | `dtau[i]` | output | Real [N.m] | torque perturbation: reaction of a prescribed joint, δu_d − Kp δe of an actuated one |
//! | `P.x`, `P.y` | output | Real [m] | absolute position of output point P |
//! | `P.dx`, `P.dy` | output | Real [m] | deviation from the nominal rigid position |
//! | `P.z`, `P.dz` | output | Real [m] | spatial scenes only (after `P.y`, `P.dy`): z position and its deviation |
//! | `P.v` | output | Real [m] | transverse deflection in the frame of the first joint |
//! | `omega[r]` | output | Real [rad/s] | lowest natural frequencies at t (negative: growth rate of an instability) |
//! | `tipTolerance`, `autoBandwidth` | parameter (fixed) | Real [m, rad/s] | `fidelity = auto` ([`crate::perturbation::auto`]) |
//! | `chosenFidelity`, `chosenModes`, `chosenModeCorrection`, `tipErrorEstimate` | output (discrete) | Real [1, 1, 1, m] | the fidelity in use (its item), AMI modes and correction item, and the auto estimate (Reals: importers that read every output as a Real keep working) |
//! | `masses.N.m`, `links.L.EI`, … | parameter (fixed) | Real [kg, N m², …] | tunable physics of `[fmu] parameters` ([`crate::perturbation::tunable`]), after `maxDeviation` |
//!
//! Tunable physics: at initialisation the instance switches to the model of
//! the parameters' values (the scene rebuilt with them, [`crate::perturbation::tunable::Physics::rebuilt_scene`]),
//! taken from the model's cache of value sets (at most
//! [`crate::perturbation::tunable::MAX_VARIANTS`], each with its own set-up and AMI
//! caches) or built and cached there; the saved state carries the values.
//!
//! Initialisation computes the nominal motion and the linearisation tables
//! over the experiment of `fmi2SetupExperiment` ([`PlantInstance::set_experiment`];
//! without a stop time the default experiment's; every fidelity: the nonlinear one uses them
//! for u0(t), the nominal outputs and ω); the time it took is logged
//! (category logSolver) at the first step. Changing a parameter that
//! affects them (grid) recomputes them; changing the variant, Kp or ρ∞ only
//! rebuilds the mode table and the stepper. The nonlinear fidelity applies
//! u = u0(t) + δu_d − Kp (e − e0(t)) to the nonlinear engine.
//!
//! Held inputs: `du[i]` and `sigma[j]` are held over the communication step
//! (zero-order hold) and also count at `fmi2ExitInitializationMode` (the
//! accelerations at t0 are consistent with them). When they differ from the
//! held ones at the start of `fmi2DoStep`, every fidelity re-solves its
//! accelerations for them (the nonlinear one for one rigid inverse dynamics,
//! one mass matrix and one LU more per such step; the quasi-static variants
//! are left as they are: first order at input jumps), so the response is
//! second-order accurate in `maxStep` (`tests/perturbation_held_input.rs`).
//! In the nonlinear fidelity `Kp[i]` is an implicit spring of the joint
//! towards e0(t) ([`Simulator::set_dof_springs`]), second order as well.

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use std::sync::{Arc, Mutex};
use std::time::Instant;

use model_description::{
    Causality, DefaultExperiment, Enumeration, Initial, Kind, ModelDescription, Variability,
    Variable,
};

use crate::engine::dynamics::Evaluator;
use crate::engine::element::ElementModel;
use crate::engine::integrate::{
    MatrixPoint, NewtonOptions, SimError, Simulator, State as SimState,
};
use crate::engine::model::DofKind;
use crate::engine::scene::{MechanismScene, Overrides};
use crate::integrator::GenAlphaParams;
use crate::plant::{substep_plan, PlantError, PlantInstance, PlantModel, SolverLog, StepError};
use crate::scene::{Scene, SceneError};

use crate::perturbation::ami::{AmiCore, AmiKey, AmiShared};
use crate::perturbation::auto;
use crate::perturbation::linearize::{JointRole, Linearizer, Tables};
use crate::perturbation::rigid::{CachedNominal, NominalJointDynamics};
use crate::perturbation::solver::{Config, Outputs, Perturbation, PointOutput};
use crate::perturbation::tunable::{Physics, MAX_VARIANTS};
use crate::perturbation::{Settings, Stiffening};
use crate::ami::Correction;

/// The fidelities (FMI enumeration items 1, 2, 3).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fidelity {
    Nonlinear,
    Perturbation,
    /// Adaptive Modal Integration of the perturbation model ([`crate::perturbation::ami`]).
    Ami,
}

/// The enumeration item of `fidelity = auto` (after the three fidelities).
pub const AUTO_ITEM: f64 = 4.0;

impl Fidelity {
    fn from_item(v: f64) -> Option<Fidelity> {
        match v as i64 {
            1 => Some(Fidelity::Nonlinear),
            2 => Some(Fidelity::Perturbation),
            3 => Some(Fidelity::Ami),
            _ => None,
        }
    }
    /// The FMI enumeration item (1-based).
    pub fn item(self) -> f64 {
        match self {
            Fidelity::Nonlinear => 1.0,
            Fidelity::Perturbation => 2.0,
            Fidelity::Ami => 3.0,
        }
    }
}

/// The AMI settings of a [`Key`] (parameters `modes`, `modeCorrection`,
/// `frozenModes`; ignored by the other fidelities).
#[derive(Clone, Copy, Debug, PartialEq)]
struct AmiChoice {
    modes: usize,
    correction: Correction,
    frozen: bool,
}

fn correction_item(c: Correction) -> f64 {
    match c {
        Correction::Displacement => 1.0,
        Correction::Acceleration => 2.0,
        Correction::Excitation => 3.0,
    }
}

fn correction_from_item(v: f64) -> Option<Correction> {
    match v as i64 {
        1 => Some(Correction::Displacement),
        2 => Some(Correction::Acceleration),
        3 => Some(Correction::Excitation),
        _ => None,
    }
}

/// Default of the `modes` parameter.
pub const DEFAULT_MODES: usize = 4;

/// Value references of the variable table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Layout {
    pub fidelity: usize,
    pub stiffening: usize,
    pub excitation: usize,
    pub max_step: usize,
    pub rho_inf: usize,
    pub grid: usize,
    /// first `Kp[i]`, one per actuator
    pub kp: usize,
    pub du: usize,
    pub sigma: usize,
    pub de: usize,
    pub dtau: usize,
    /// `point_stride` per output point: x, y, dx, dy, v (planar) or x, y,
    /// z, dx, dy, dz, v (a scene with a spatial output point)
    pub points: usize,
    pub point_stride: usize,
    pub omega: usize,
    /// `modes`, `modeCorrection`, `frozenModes` (after the omega outputs, so
    /// that the earlier value references are those of the first release)
    pub modes: usize,
    pub mode_correction: usize,
    pub frozen: usize,
    /// first `Mee[i,j]` (n_act², row-major), first `u0[i]`
    pub mee: usize,
    pub u0: usize,
    /// `exactNominalOutputs` (appended last: earlier value references stay)
    pub exact_nominal: usize,
    /// `maxDeviation` (appended after it)
    pub max_deviation: usize,
    /// `tipTolerance`, `autoBandwidth` (parameters of `fidelity = auto`),
    /// then the outputs `chosenFidelity`, `chosenModes`,
    /// `chosenModeCorrection`, `tipErrorEstimate`
    pub tip_tolerance: usize,
    pub auto_bandwidth: usize,
    pub chosen_fidelity: usize,
    pub chosen_modes: usize,
    pub chosen_correction: usize,
    pub tip_error: usize,
    /// first tunable physical parameter (`[fmu] parameters`, appended last)
    pub physics: usize,
    pub n_physics: usize,
    pub len: usize,
    pub n_act: usize,
    pub n_flex: usize,
    /// number of `sigma[j]` inputs: `n_flex` with `[fmu] sigma_inputs = true`, else 0
    pub n_sigma: usize,
    pub n_joints: usize,
    pub n_points: usize,
    pub n_omega: usize,
}

/// The immutable mechanism plant.
pub struct MechanismModel {
    scene: Arc<MechanismScene>,
    settings: Settings,
    layout: Layout,
    /// Flexible DOF units: "N" (beam deformation) or "N.m" (hinge).
    sigma_units: Vec<&'static str>,
    joint_names: Vec<String>,
    /// AMI tables and modal tracks built so far, shared by the instances.
    ami_cache: AmiCache,
    /// Linearisation and frequency tables built so far, shared likewise.
    set_up: SetUpCache,
    /// The tunable physics and the models built for their values.
    physics: Arc<PhysicsSource>,
}

/// Where a model's tunable physics come from, and the models built so far
/// for the values the instances asked for (one [`Variant`] per value set,
/// the scene's own first).
struct PhysicsSource {
    physics: Physics,
    /// The scene the variants are rebuilt from (None: a model of a loaded
    /// scene without its source, which has no tunable parameters).
    scene: Option<Scene>,
    overrides: Overrides,
    variants: Mutex<Vec<Variant>>,
    /// Models rebuilt from the scene so far (what an instance with values
    /// seen before does not redo).
    rebuilds: std::sync::atomic::AtomicUsize,
}

/// The model of one set of physics values, with its own caches (tables
/// and AMI operators depend on the physics).
#[derive(Clone)]
struct Variant {
    values: Vec<f64>,
    scene: Arc<MechanismScene>,
    set_up: SetUpCache,
    ami_cache: AmiCache,
}

impl PhysicsSource {
    /// The variant of `values` (built from the scene on first use; at most
    /// [`MAX_VARIANTS`] are kept, the oldest after the scene's own dropped).
    fn variant(&self, values: &[f64]) -> Result<Variant, String> {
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

/// The per-model cache of [`AmiShared`] (one per [`crate::perturbation::ami::AmiKey`]).
type AmiCache = Arc<Mutex<Vec<Arc<AmiShared>>>>;

/// The per-model cache of the immutable set-up: linearisation tables per
/// (grid, t0, length) and frequency tables per (tables, stiffening, Kp),
/// and how many tables were built (what a second instance with the same
/// parameters does not redo).
type SetUpCache = Arc<Mutex<SetUp>>;

/// A frequency table and what it was built from: tables, stiffening, Kp.
type ModesEntry = (
    Arc<Tables>,
    Stiffening,
    Vec<f64>,
    Arc<crate::perturbation::modes::ModeTable>,
);

#[derive(Default)]
struct SetUp {
    tables: Vec<Arc<Tables>>,
    modes: Vec<ModesEntry>,
    table_builds: usize,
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
        let kp = 6;
        let du = kp + n_act;
        let sigma = du + n_act;
        let de = sigma + n_sigma;
        let dtau = de + n_joints;
        let points = dtau + n_joints;
        let spatial = crate::engine::output::z_columns(mech).contains(&true);
        let point_stride = if spatial { 7 } else { 5 };
        let omega = points + point_stride * n_points;
        let modes = omega + n_omega;
        let mee = modes + 3;
        let u0 = mee + n_act * n_act;
        let layout = Layout {
            fidelity: 0,
            stiffening: 1,
            excitation: 2,
            max_step: 3,
            rho_inf: 4,
            grid: 5,
            kp,
            du,
            sigma,
            de,
            dtau,
            points,
            point_stride,
            omega,
            modes,
            mode_correction: modes + 1,
            frozen: modes + 2,
            mee,
            u0,
            exact_nominal: u0 + n_act,
            max_deviation: u0 + n_act + 1,
            tip_tolerance: u0 + n_act + 2,
            auto_bandwidth: u0 + n_act + 3,
            chosen_fidelity: u0 + n_act + 4,
            chosen_modes: u0 + n_act + 5,
            chosen_correction: u0 + n_act + 6,
            tip_error: u0 + n_act + 7,
            physics: u0 + n_act + 8,
            n_physics: 0,
            len: u0 + n_act + 8,
            n_act,
            n_flex,
            n_sigma,
            n_joints,
            n_points,
            n_omega,
        };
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
        crate::perturbation::ami::modal_set(mech, &vec![0.0; mech.n_dofs()]).len()
    }

    /// The largest `modes` any Kp allows: every DOF of the mechanism (the
    /// modal set when Kp > 0 on every joint or the joints are prescribed).
    pub fn max_modes(&self) -> usize {
        self.scene.mechanism.n_dofs().max(1)
    }

    /// Start values of every variable (value reference = index).
    pub fn start_values(&self) -> Vec<f64> {
        self.description()
            .variables
            .iter()
            .map(|v| v.start.unwrap_or(0.0))
            .collect()
    }
}

#[allow(clippy::too_many_arguments)]
fn var(
    name: String,
    description: String,
    causality: Causality,
    variability: Variability,
    initial: Option<Initial>,
    kind: Kind,
    unit: Option<&str>,
    start: Option<f64>,
) -> Variable {
    Variable {
        name,
        description,
        causality,
        variability,
        initial,
        kind,
        unit: unit.map(str::to_string),
        start,
        min: None,
        max: None,
        display_unit: None,
        depends_on: None,
        initial_depends_on: None,
    }
}

impl PlantModel for MechanismModel {
    fn description(&self) -> ModelDescription {
        let l = self.layout;
        let sim = &self.scene.simulation;
        let mech = &self.scene.mechanism;
        let mut v = Vec::with_capacity(l.len);
        use Causality::*;
        use Variability::*;
        let par = |name: &str, d: &str, var_: Variability, kind: Kind, unit, start| {
            var(
                name.into(),
                d.into(),
                Parameter,
                var_,
                Some(Initial::Exact),
                kind,
                unit,
                Some(start),
            )
        };
        v.push(par(
            "fidelity",
            "model fidelity (enumeration Fidelity): 1 nonlinear (full flexible multibody engine with u0(t) + du), 2 perturbation (default; linear time-varying model along the nominal rigid motion), 3 ami (adaptive modal integration of the perturbation model with `modes` tracked modes), 4 auto (at initialisation the cheapest of ami 1.. modes MDM/excitation/MAM, perturbation, nonlinear whose output-point error on a representative run of the experiment is within tipTolerance; the choice is in chosenFidelity, chosenModes, chosenModeCorrection, tipErrorEstimate)",
            Fixed,
            Kind::Enumeration("Fidelity".into()),
            None,
            Fidelity::Perturbation.item(),
        ));
        let stiffening = format!(
            "superposition variant of the perturbation model (slides 8-9; enumeration Stiffening): {} (default from the scene's [perturbation] stiffening: {})",
            Stiffening::ALL
                .iter()
                .enumerate()
                .map(|(k, s)| format!("{} {}", k + 1, s.name()))
                .collect::<Vec<_>>()
                .join(", "),
            self.settings.stiffening.name()
        );
        v.push(par(
            "stiffening",
            &stiffening,
            Fixed,
            Kind::Enumeration("Stiffening".into()),
            None,
            (Stiffening::ALL
                .iter()
                .position(|s| *s == self.settings.stiffening)
                .unwrap_or(0)
                + 1) as f64,
        ));
        v.push(par(
            "internalExcitation",
            "apply the nominal stress resultants sigma_em0(t) as internal excitation (default true; false: they must come in through the sigma[j] inputs of a scene with [fmu] sigma_inputs = true, else they are zero)",
            Fixed,
            Kind::Boolean,
            None,
            1.0,
        ));
        v.push(par(
            "maxStep",
            "largest internal integration step [s], > 0 (default: the scene's simulation max_step, else its step); each communication step h is split into ceil(h/maxStep) equal sub-steps",
            Tunable,
            Kind::Real,
            Some("s"),
            sim.max_step,
        )
        .with_range(Some(0.0), None));
        v.push(par(
            "rhoInf",
            "generalised-alpha spectral radius at infinity in [0, 1] (default: the scene's simulation rho_inf; 1: trapezoidal, no numerical damping)",
            Fixed,
            Kind::Real,
            Some("1"),
            sim.rho_inf,
        )
        .with_range(Some(0.0), Some(1.0)));
        v.push(par(
            "grid",
            "time step of the linearisation grid along the nominal trajectory [s], > 0 (default: the scene's [perturbation] grid)",
            Fixed,
            Kind::Real,
            Some("s"),
            self.settings.grid,
        )
        .with_range(Some(0.0), None));
        for a in 0..l.n_act {
            v.push(par(
                &format!("Kp[{}]", a + 1),
                &format!(
                    "proportional gain of actuator {} inside the plant [N m/rad], >= 0 (default 0): dtau = du - Kp de",
                    a + 1
                ),
                Fixed,
                Kind::Real,
                Some("N.m/rad"),
                0.0,
            )
            .with_range(Some(0.0), None));
        }
        for a in 0..l.n_act {
            v.push(var(
                format!("du[{}]", a + 1),
                format!(
                    "torque perturbation of actuator {} (held over a communication step); the nonlinear fidelity applies u0(t) + du",
                    a + 1
                ),
                Input,
                Continuous,
                None,
                Kind::Real,
                Some("N.m"),
                Some(0.0),
            ));
        }
        let flex: Vec<String> = mech
            .dofs()
            .iter()
            .filter(|d| d.kind == DofKind::Flexible)
            .map(|d| {
                format!(
                    "deformation {} of element {}",
                    d.local + 1,
                    mech.elements()[d.element.0].name
                )
            })
            .collect();
        for (j, unit) in self.sigma_units.iter().enumerate().take(l.n_sigma) {
            v.push(var(
                format!("sigma[{}]", j + 1),
                format!(
                    "extra internal excitation (stress resultant) on flexible DOF {} ({}) [{}]{}",
                    j + 1,
                    flex[j],
                    unit,
                    if *unit == "N" {
                        ": conjugate to a length deformation [m]; a beam's bending deformations are l0 x end rotation, so a bending sigma is the end moment / l0"
                    } else {
                        ": a moment, conjugate to an angle deformation [rad]"
                    }
                ),
                Input,
                Continuous,
                None,
                Kind::Real,
                Some(unit),
                Some(0.0),
            ));
        }
        let out = |name: String, d: String, unit: &str| {
            var(
                name,
                d,
                Output,
                Continuous,
                Some(Initial::Calculated),
                Kind::Real,
                Some(unit),
                None,
            )
        };
        for (i, n) in self.joint_names.iter().enumerate() {
            v.push(out(
                format!("de[{}]", i + 1),
                format!("deviation of joint `{n}` from its nominal motion e0(t) (0 if prescribed)"),
                "rad",
            ));
        }
        for (i, n) in self.joint_names.iter().enumerate() {
            v.push(out(
                format!("dtau[{}]", i + 1),
                format!(
                    "torque perturbation of joint `{n}`: reaction perturbation if prescribed, du - Kp de if actuated"
                ),
                "N.m",
            ));
        }
        let columns: &[(&str, &str)] = if l.point_stride == 7 {
            &[
                ("x", "absolute x position"),
                ("y", "absolute y position"),
                ("z", "absolute z position"),
                ("dx", "x deviation from the nominal rigid position"),
                ("dy", "y deviation from the nominal rigid position"),
                ("dz", "z deviation from the nominal rigid position"),
                ("v", "transverse deflection in the frame of the first joint"),
            ]
        } else {
            &[
                ("x", "absolute x position"),
                ("y", "absolute y position"),
                ("dx", "x deviation from the nominal rigid position"),
                ("dy", "y deviation from the nominal rigid position"),
                ("v", "transverse deflection in the frame of the first joint"),
            ]
        };
        for o in mech.outputs() {
            for &(s, d) in columns {
                v.push(out(
                    format!("{}.{s}", o.name),
                    format!("{d} of output point `{}`", o.name),
                    "m",
                ));
            }
        }
        for r in 0..l.n_omega {
            v.push(out(
                format!("omega[{}]", r + 1),
                format!(
                    "natural frequency {} of the linearisation at the current time (constrained joints; negative: growth rate of an instability) [rad/s, displayed in Hz]",
                    r + 1
                ),
                "rad/s",
            )
            .with_display_unit("Hz"));
        }
        let n_modal = self.n_modal();
        let modes = format!(
            "fidelity ami: number of tracked modes, 1 to {} (default {}; the upper bound is the number of modal DOFs: all DOFs with prescribed joints or Kp > 0 on every joint, else the flexible DOFs)",
            self.max_modes(),
            DEFAULT_MODES.min(n_modal)
        );
        v.push(
            par(
                "modes",
                &modes,
                Fixed,
                Kind::Integer,
                None,
                DEFAULT_MODES.min(n_modal) as f64,
            )
            .with_range(Some(1.0), Some(self.max_modes() as f64)),
        );
        v.push(par(
            "modeCorrection",
            "fidelity ami: output of dq (enumeration ModeCorrection): 1 displacement (mode-displacement method, dq = Phi eta, on the plain joints-locked modes: with the joints physical this basis lacks the static correction of the joint coupling, and a sampled closed loop around it can diverge where the full model is stable, e.g. the two-link example at 1 ms with 2-4 modes), 2 acceleration (mode-acceleration method, slide 14: pseudo-static correction of the truncated modes for every load, du included, a direct feed-through du -> de that can destabilise a sampled loop, e.g. the spatial arm with Kp inside the plant), 3 excitation (default; the static correction of the truncated modes for the tabulated excitation sigma0 only: dq = Phi eta + (K0^-1 - Phi (Phi^T K0 Phi)^-1 Phi^T) sigma0, du through the retained modes only, no feed-through; 2 and 3 with the joints physical use the basis with the static correction of the joint coupling: stable there for every mode count)",
            Fixed,
            Kind::Enumeration("ModeCorrection".into()),
            None,
            correction_item(Correction::Excitation),
        ));
        v.push(par(
            "frozenModes",
            "fidelity ami: use the modes of the initial configuration without their time derivatives (default false; shows what the adaptive part buys)",
            Fixed,
            Kind::Boolean,
            None,
            0.0,
        ));
        for i in 0..l.n_act {
            for j in 0..l.n_act {
                v.push(out(
                    format!("Mee[{},{}]", i + 1, j + 1),
                    format!(
                        "nominal joint-space mass matrix of the rigid-link model at e0(t), actuators {} and {} (decoupling of the external controller du = -Mee H(s) de)",
                        i + 1,
                        j + 1
                    ),
                    "kg.m2",
                ));
            }
        }
        for a in 0..l.n_act {
            v.push(out(
                format!("u0[{}]", a + 1),
                format!(
                    "nominal feedforward torque of actuator {} (rigid-link inverse dynamics of the nominal motion at t, applied inside the plant)",
                    a + 1
                ),
                "N.m",
            ));
        }
        v.push(par(
            "exactNominalOutputs",
            "Mee[i,j], u0[i] in the perturbation and ami fidelities: true (default) = exact rigid-link inverse dynamics at every communication point (the rigid bodies of the rigidified model, a fraction of an LTV step); false = the linearisation tables (joint block of M0 and the tabulated u0), exact at grid points, interpolated linearly between. The nonlinear fidelity always uses the exact values (its u0 is the applied feedforward).",
            Tunable,
            Kind::Boolean,
            None,
            1.0,
        ));
        v.push(par(
            "maxDeviation",
            "validity bound of the deviations [1, a factor]: a step ends with fmi2Discard (naming time, DOF and value) when a deviation |dq_k| from the nominal motion exceeds maxDeviation times its bound b_k (pi rad for a joint, 0.5 rad for a flexible hinge, 0.5 l0 m for a beam deformation: bending angle 0.5 rad), in every fidelity; default 1, where the first-order model is meaningless",
            Tunable,
            Kind::Real,
            Some("1"),
            1.0,
        ));
        v.push(
            par(
                "tipTolerance",
                "fidelity auto: largest admissible error of the output-point positions [m], > 0 (default 1e-3): the chosen fidelity is the cheapest whose max over time and output points of |r_P - r_P,nonlinear| on the representative run (the experiment at the default step, feedforward plus the decoupled PID of bandwidth autoBandwidth) is within it",
                Fixed,
                Kind::Real,
                Some("m"),
                1e-3,
            )
            .with_range(Some(0.0), None),
        );
        v.push(
            par(
                "autoBandwidth",
                "fidelity auto: bandwidth omega_b [rad/s] >= 0 of the representative closed loop (decoupled PID du = -Mee (Kp de + Ki int de + Kd de'), Kp = omega_b^2, Kd = 1.6 omega_b, Ki = Kp omega_b/10, sampled at the default step; default 0: feedforward only). Give your controller's bandwidth: the error of a reduced model depends on the loop",
                Fixed,
                Kind::Real,
                Some("rad/s"),
                0.0,
            )
            .with_range(Some(0.0), None),
        );
        // Real outputs set at initialisation (discrete: constant afterwards)
        let disc = |name: &str, d: &str, unit: &str| Variable {
            variability: Discrete,
            ..out(name.into(), d.into(), unit)
        };
        v.push(disc(
            "chosenFidelity",
            "the fidelity in use, an item of enumeration Fidelity as a Real: 1 nonlinear, 2 perturbation, 3 ami (the choice of fidelity = auto, else the fidelity parameter)",
            "1",
        ));
        v.push(disc(
            "chosenModes",
            "AMI modes in use, an integer as a Real (0 unless the fidelity in use is ami)",
            "1",
        ));
        v.push(disc(
            "chosenModeCorrection",
            "AMI output in use, an item of enumeration ModeCorrection as a Real: 1 displacement (MDM), 2 acceleration (MAM); 0 unless the fidelity in use is ami",
            "1",
        ));
        v.push(disc(
            "tipErrorEstimate",
            "fidelity auto: the chosen fidelity's output-point error on the representative run [m] (0 for nonlinear and unless fidelity = auto)",
            "m",
        ));
        for p in &self.physics.physics.params {
            v.push(
                par(
                    &p.name,
                    &format!(
                        "tunable physics ([fmu] parameters): {} [{}], in [{}, {}]{} (default: the scene's {}); fixed: set before fmi2ExitInitializationMode, which rebuilds the model from the scene with the value",
                        p.what,
                        p.unit,
                        p.min,
                        p.max,
                        if p.positive { ", > 0" } else { "" },
                        p.start
                    ),
                    Fixed,
                    Kind::Real,
                    Some(p.unit),
                    p.start,
                )
                .with_range(Some(p.min), Some(p.max)),
            );
        }
        debug_assert_eq!(v.len(), l.len);
        declare_dependencies(&mut v, l);
        ModelDescription {
            model_name: self.scene.name.clone(),
            description: if self.scene.description.is_empty() {
                "flexible mechanism (SPACAR-style planar engine, perturbation method)".into()
            } else {
                self.scene.description.clone()
            },
            variables: v,
            info: Default::default(),
            enumerations: vec![
                Enumeration {
                    name: "Fidelity".into(),
                    items: vec![
                        (
                            "nonlinear".into(),
                            "full nonlinear flexible multibody model".into(),
                        ),
                        (
                            "perturbation".into(),
                            "linear time-varying perturbation of the nominal rigid motion".into(),
                        ),
                        (
                            "ami".into(),
                            "adaptive modal integration of the perturbation model with `modes` tracked modes".into(),
                        ),
                        (
                            "auto".into(),
                            "the cheapest fidelity within tipTolerance on a representative run (chosenFidelity)".into(),
                        ),
                    ],
                },
                Enumeration {
                    name: "ModeCorrection".into(),
                    items: vec![
                        (
                            "displacement".into(),
                            "mode-displacement method: dq = Phi eta".into(),
                        ),
                        (
                            "acceleration".into(),
                            "mode-acceleration method: dq = K0^-1 (r - M0 dq'' - C0 dq') with the modal dq', dq''".into(),
                        ),
                        (
                            "excitation".into(),
                            "static correction of the truncated modes for the tabulated excitation sigma0 only: du and sigma enter through the retained modes only (no direct feed-through du -> de)".into(),
                        ),
                    ],
                },
                Enumeration {
                    name: "Stiffening".into(),
                    items: Stiffening::ALL
                        .iter()
                        .map(|s| (s.name().to_string(), s.description().to_string()))
                        .collect(),
                },
            ],
            log_categories: Vec::new(),
            default_experiment: DefaultExperiment {
                start_time: 0.0,
                stop_time: sim.t_end,
                step_size: Some(sim.step),
            },
        }
    }

    fn check_value(&self, vr: usize, x: f64) -> Result<(), String> {
        let l = self.layout;
        if vr == l.max_step {
            crate::plant::check_max_step(x)
        } else if vr == l.rho_inf {
            GenAlphaParams::from_rho_inf(x).map(|_| ())
        } else if vr == l.max_deviation {
            check_max_deviation(x)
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
             <p><code>fidelity</code> = 4 (<code>auto</code>): at initialisation the FMU runs the experiment \
             (fmi2SetupExperiment's start and stop, at the default step) with the feedforward plus a decoupled PID \
             of bandwidth <code>autoBandwidth</code> [rad/s] (Kp = &omega;<sub>b</sub>&sup2;, Kd = 1.6 &omega;<sub>b</sub>, \
             Ki = Kp &omega;<sub>b</sub>/10; 0: feedforward only), once in the nonlinear fidelity and then in the \
             candidates cheapest first (ami with 1 to 8 modes, MDM then MAM; perturbation; nonlinear), and uses the \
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
fn check_max_deviation(x: f64) -> Result<(), String> {
    if x > 0.0 && x.is_finite() {
        Ok(())
    } else {
        Err(format!(
            "maxDeviation = {x} must be a positive, finite factor of the validity bounds"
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

/// The `ModelStructure` dependencies of the outputs. At a communication
/// point no output depends directly on an input: the outputs are computed
/// by `fmi2DoStep` from the state and the inputs held over the step, and
/// setting an input afterwards does not change them (`dependencies=""`).
/// In Initialization Mode the outputs are computed from the parameters
/// (all listed) and, for `dtau[i]`, also from the inputs (du - Kp de with
/// de = 0 if actuated; the reaction of the accelerations consistent with
/// du, sigma if prescribed).
fn declare_dependencies(v: &mut [Variable], l: Layout) {
    let params: Vec<usize> = (0..v.len())
        .filter(|&i| v[i].causality == Causality::Parameter)
        .collect();
    let mut with_inputs: Vec<usize> = params
        .iter()
        .copied()
        .chain(l.du..l.du + l.n_act)
        .chain(l.sigma..l.sigma + l.n_sigma)
        .collect();
    with_inputs.sort_unstable();
    for (i, x) in v.iter_mut().enumerate() {
        if x.causality == Causality::Output {
            let init = if (l.dtau..l.dtau + l.n_joints).contains(&i) {
                &with_inputs
            } else {
                &params
            };
            x.depends_on = Some(Vec::new());
            x.initial_depends_on = Some(init.clone());
        }
    }
}

/// The configuration a core was built with.
#[derive(Clone, Debug, PartialEq)]
struct Key {
    fidelity: Fidelity,
    config: Config,
    grid: f64,
    ami: AmiChoice,
}

/// The nonlinear fidelity: the engine's simulator plus the nominal tables.
struct Nonlinear {
    sim: Simulator,
    /// The actuator inputs u applied in the last sub-step [N m].
    u: Vec<f64>,
    /// Spring references on the DOFs: e0(t) on the actuated joints (the
    /// simulator's springs carry Kp there).
    spring_ref: Vec<f64>,
    /// Generalised forces on the DOFs: `sigma[j]` on the j-th flexible DOF.
    f_dof: Vec<f64>,
    reactions: Vec<f64>,
    /// Workspace of the deviation check: q0(t), q̇0, q̈0 and δq = q − q0.
    nominal_q: [Vec<f64>; 3],
    dq: Vec<f64>,
    /// The state at the start of the current sub-step.
    good: SimState,
    /// Kinematics of the nominal (ε = 0) configuration at the output time
    /// (the exact nominal positions of the output points).
    ev_nominal: Evaluator<f64>,
}

impl Nonlinear {
    /// Keep the simulator's state as the last good one (no allocation).
    fn keep_good(&mut self) {
        let (g, s) = (&mut self.good, self.sim.state());
        g.t = s.t;
        for (d, v) in [
            (&mut g.q, &s.q),
            (&mut g.qd, &s.qd),
            (&mut g.qdd, &s.qdd),
            (&mut g.a, &s.a),
            (&mut g.x, &s.x),
            (&mut g.xd, &s.xd),
        ] {
            d.copy_from_slice(v);
        }
    }

    /// The deviation δq = q − q0(t) of the simulator's state from the
    /// nominal motion, checked against `maxDeviation` × the validity
    /// bounds ([`Perturbation::deviation_violation`]). No allocation.
    fn deviation_violation(&mut self, p: &Perturbation) -> Option<String> {
        let st = self.sim.state();
        let [q0, qd0, qdd0] = &mut self.nominal_q;
        p.lin.nominal.eval(st.t, q0, qd0, qdd0);
        for ((d, q), q0) in self.dq.iter_mut().zip(&st.q).zip(q0.iter()) {
            *d = q - q0;
        }
        p.deviation_violation(&self.dq)
            .map(|why| format!("nonlinear state at t = {} s: {why}", st.t))
    }
}

impl Nonlinear {
    /// Hold the inputs of time t on the simulator: u = u0(t) + δu [N m] (the
    /// exact feedforward, not the grid's), the Kp springs' reference e0(t)
    /// on the actuated joints, and `sigma[j]` as a generalised force on the
    /// j-th flexible DOF (as in the perturbation model). t is a sub-step's
    /// end (the implicit step's evaluation time) or, before
    /// [`Simulator::reaccelerate`], the current time. No allocation.
    fn hold(
        &mut self,
        p: &Perturbation,
        nd: &mut CachedNominal,
        du: &[f64],
        sigma: &[f64],
        t: f64,
    ) -> Result<(), String> {
        nd.eval(t, &p.lin.nominal)?;
        for (u, (u0, d)) in self.u.iter_mut().zip(nd.u0().iter().zip(du)) {
            *u = u0 + d;
        }
        let mut flex = sigma.iter();
        for (f, dof) in self.f_dof.iter_mut().zip(p.lin.mech.dofs()) {
            *f = match dof.kind {
                DofKind::Flexible => flex.next().copied().unwrap_or(0.0),
                DofKind::Joint { .. } => 0.0,
            };
        }
        for jc in &p.lin.nominal.joints {
            if let JointRole::Actuated { dof, .. } = jc.role {
                self.spring_ref[dof] = jc.motion.eval(t)[0];
            }
        }
        self.sim
            .set_inputs(&self.u)
            .and_then(|_| self.sim.set_dof_forces(&self.f_dof))
            .and_then(|_| self.sim.set_spring_reference(&self.spring_ref))
            .map_err(|e| e.to_string())
    }
}

enum Core {
    Perturbation(Box<Perturbation>),
    Nonlinear(Box<(Perturbation, Nonlinear)>),
    Ami(Box<AmiCore>),
}

impl Core {
    fn pert(&self) -> &Perturbation {
        match self {
            Core::Perturbation(p) => p,
            Core::Nonlinear(b) => &b.0,
            Core::Ami(a) => &a.pert,
        }
    }
    fn pert_mut(&mut self) -> &mut Perturbation {
        match self {
            Core::Perturbation(p) => p,
            Core::Nonlinear(b) => &mut b.0,
            Core::Ami(a) => &mut a.pert,
        }
    }
    fn into_pert(self) -> Perturbation {
        match self {
            Core::Perturbation(p) => *p,
            Core::Nonlinear(b) => b.0,
            Core::Ami(a) => a.pert,
        }
    }
    /// Time of the current state [s].
    fn time(&self) -> f64 {
        match self {
            Core::Perturbation(p) => p.state.t,
            Core::Nonlinear(b) => b.1.sim.state().t,
            Core::Ami(a) => a.pert.state.t,
        }
    }
}

/// One simulation of a [`MechanismModel`].
pub struct MechanismInstance {
    scene: Arc<MechanismScene>,
    layout: Layout,
    /// Newton rtol of the nonlinear fidelity ([`Settings::newton_rtol`]).
    newton_rtol: f64,
    /// End of the tables built at initialisation [s].
    horizon: f64,
    core: Option<Core>,
    /// Tables kept across re-configurations with the same grid.
    tables: Option<(f64, Linearizer, Arc<Tables>)>,
    key: Option<Key>,
    ami_cache: AmiCache,
    set_up: SetUpCache,
    physics: Arc<PhysicsSource>,
    /// The physics values `scene` was built with.
    physics_values: Vec<f64>,
    /// The last choice of `fidelity = auto` and the parameters (and t0,
    /// horizon) it was made for.
    auto: Option<(Vec<f64>, auto::Choice)>,
    /// Exact nominal u0(t), M̄ee0(t) (built with the first core).
    nominal: Option<CachedNominal>,
    pending_log: Option<String>,
    du: Vec<f64>,
    sigma: Vec<f64>,
    out: Outputs,
}

/// A state of a plant core: time [s], q, q̇, q̈ ([`MechanismInstance::core_state`]).
pub type CoreState<'a> = (f64, &'a [f64], &'a [f64], &'a [f64]);

/// Leading tag of a saved mechanism state (format version 2: the physics
/// values after the tag; 1e6 + 5 is the AMI stepper's tag).
const STATE_TAG: f64 = 1.0e6 + 6.0;

/// The most grid points of the tables a restored state may ask for
/// ((table end − t0) / grid; a bound on the allocation of a restore).
const MAX_RESTORED_GRID_POINTS: f64 = 1e6;

impl MechanismInstance {
    /// The result row of `flexplant simulate` (the columns of
    /// [`crate::engine::output::Probe`]: time, e[i], tau[i], P.x, P.y, P.v)
    /// of the outputs last written, at time t [s]; P.z where `has_z`
    /// ([`crate::engine::output::z_columns`]).
    pub fn csv_row(&self, t: f64, has_z: &[bool], row: &mut Vec<f64>) {
        self.out.csv_row(t, has_z, row);
    }

    /// Newton iterations of the nonlinear fidelity so far (None for the
    /// other fidelities).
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

    pub fn newton_iterations(&self) -> Option<usize> {
        match &self.core {
            Some(Core::Nonlinear(b)) => Some(b.1.sim.stats().newton_iterations),
            _ => None,
        }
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

    /// The common end of every saved state: the held inputs du, sigma and
    /// nothing after them; then the core is rebuilt if its configuration
    /// (`key`, t0) differs from the current one.
    fn restore_inputs_and_core(
        &mut self,
        key: &Key,
        t0: f64,
        t_last: f64,
        next: &mut dyn FnMut(&str) -> Result<f64, PlantError>,
        bad: &dyn Fn(&str) -> PlantError,
    ) -> Result<(), PlantError> {
        let mut du = Vec::with_capacity(self.layout.n_act);
        for _ in 0..self.layout.n_act {
            du.push(next("du")?);
        }
        let mut sg = Vec::with_capacity(self.layout.n_flex);
        for _ in 0..self.layout.n_flex {
            sg.push(next("sigma")?);
        }
        if next("end").is_ok() {
            return Err(bad("trailing values"));
        }
        let same = self.key.as_ref() == Some(key)
            && self.core.as_ref().is_some_and(|c| c.pert().tab.t0 == t0);
        if !same {
            self.horizon = self.horizon.max(t_last);
            self.build(key, t0).map_err(PlantError::new)?;
        }
        self.du = du;
        self.sigma = sg;
        Ok(())
    }
    /// Switch to the model of the physics `values` (the tunable parameters
    /// in layout order) if it is not the current one: the variant of the
    /// model's cache (built from the scene on first use); tables, core and
    /// nominal dynamics are rebuilt by the next [`Self::build`].
    fn use_physics(&mut self, values: &[f64]) -> Result<(), String> {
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
    fn at_start(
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
        }
    }

    /// `fidelity = auto` ([`crate::perturbation::auto`]): the representative runs over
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
    fn build(&mut self, key: &Key, t0: f64) -> Result<(), String> {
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
        if !reuse {
            let mut lin = Linearizer::new(&self.scene).map_err(|e| e.0)?;
            let t_end = self.horizon.max(t0 + key.grid);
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
        // the experiment may be longer than the one the tables were built for
        let horizon = self.horizon.max(t0 + key.grid);
        if !tab.covers(horizon) {
            Arc::make_mut(&mut tab)
                .extend(&mut lin, horizon)
                .map_err(|e| e.0)?;
        }
        let n_points = tab.len();
        let same_modes = |m: &&ModesEntry| {
            Arc::ptr_eq(&m.0, &tab) && m.1 == key.config.stiffening && m.2 == key.config.kp
        };
        let modes = {
            let cache = self.set_up.lock().map_err(poisoned)?;
            cache.modes.iter().find(same_modes).map(|m| m.3.clone())
        };
        let known = modes.is_some();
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
            self.nominal = Some(CachedNominal::new(
                pert.lin.rigid.clone(),
                &pert.lin.nominal,
                pert.tab.t0,
                pert.tab.dt,
                n_points,
            )?);
        }
        let mut ami_log = None;
        let core = match key.fidelity {
            Fidelity::Perturbation => Core::Perturbation(Box::new(pert)),
            Fidelity::Ami => {
                let ak = AmiKey {
                    stiffening: key.config.stiffening,
                    kp: key.config.kp.clone(),
                    internal_excitation: key.config.internal_excitation,
                    grid: key.grid,
                    t0: pert.tab.t0,
                    t_last: pert.tab.t_last(),
                };
                let shared = {
                    let mut cache = self
                        .ami_cache
                        .lock()
                        .map_err(|_| "the AMI cache is poisoned".to_string())?;
                    match cache.iter().find(|s| s.key == ak) {
                        Some(s) => {
                            ami_log = Some(format!(
                                "AMI modal analysis reused (shared by the instances of this model): {}",
                                s.report()
                            ));
                            s.clone()
                        }
                        None => {
                            let s = Arc::new(AmiShared::build(&pert, ak)?);
                            ami_log = Some(s.report());
                            cache.push(s.clone());
                            s
                        }
                    }
                };
                let a = &key.ami;
                Core::Ami(Box::new(AmiCore::new(
                    pert,
                    shared,
                    a.modes,
                    a.correction,
                    a.frozen,
                )?))
            }
            Fidelity::Nonlinear => {
                let mech = pert.lin.mech.clone();
                let params =
                    GenAlphaParams::from_rho_inf(key.config.rho_inf).map_err(|m| m.to_string())?;
                // at rest in the initial configuration at t = 0, then at the
                // nominal state of t0 (kinematics continued from t = 0)
                let r = self.newton_rtol;
                let newton = NewtonOptions {
                    rtol: r,
                    atol: r / 10.0,
                    ..NewtonOptions::default()
                };
                let mut sim =
                    Simulator::new(mech.clone(), params, newton, 0.0).map_err(|e| e.to_string())?;
                let n = mech.n_dofs();
                let (mut q, mut qd, mut qdd) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
                pert.lin.nominal.eval(t0, &mut q, &mut qd, &mut qdd);
                sim.seed_coordinates(pert.lin.start_coords());
                sim.set_state(t0, &q, &qd).map_err(|e| e.to_string())?;
                // Kp inside the plant: an implicit joint spring towards e0(t)
                let mut kp_dof = vec![0.0; n];
                for j in &pert.lin.nominal.joints {
                    if let JointRole::Actuated { actuator, dof } = j.role {
                        kp_dof[dof] = key.config.kp[actuator];
                    }
                }
                sim.set_dof_springs(&kp_dof).map_err(|e| e.to_string())?;
                let good = sim.state().clone();
                Core::Nonlinear(Box::new((
                    pert,
                    Nonlinear {
                        sim,
                        u: vec![0.0; mech.n_actuators()],
                        spring_ref: vec![0.0; n],
                        f_dof: vec![0.0; n],
                        reactions: vec![0.0; mech.n_prescribed()],
                        nominal_q: [vec![0.0; n], vec![0.0; n], vec![0.0; n]],
                        dq: vec![0.0; n],
                        good,
                        ev_nominal: Evaluator::new(&mech),
                    },
                )))
            }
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

    /// Hold the inputs du, sigma of `values`; Ok(true) if they differ from
    /// the held ones (a jump at this communication point).
    fn read_inputs(&mut self, values: &[f64]) -> Result<bool, String> {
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
    fn write_outputs(&mut self, values: &mut [f64]) {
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
                sample_nonlinear(p, nl, u0, &mut self.out);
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

/// Outputs of the nonlinear fidelity: totals from the simulator, deviations
/// from the nominal motion (the actuator torques from the exact u0(t) given),
/// frequencies of the linearisation.
fn sample_nonlinear(p: &Perturbation, nl: &mut Nonlinear, u0: &[f64], out: &mut Outputs) {
    let Nonlinear {
        sim,
        reactions,
        ev_nominal,
        nominal_q: [q0, qd0, qdd0],
        ..
    } = nl;
    let st = sim.state();
    let t = st.t;
    let ev = sim.evaluator();
    let mech = sim.mechanism();
    // the nominal configuration at t, its kinematics started from the
    // current one (deterministic in the state)
    p.lin.nominal.eval(t, q0, qd0, qdd0);
    ev_nominal.kin.x.copy_from_slice(&st.x);
    let exact = ev_nominal.kinematics(mech, q0, qd0, qdd0, t).is_ok();
    let tab = &p.tab;
    let (i, w) = tab.locate(t);
    ev.prescribed_reactions(mech, reactions);
    for (c, j) in p.lin.nominal.joints.iter().enumerate() {
        let e0 = j.motion.eval(t)[0];
        let e = ev.e[j.deformation];
        out.e[c] = e;
        out.de[c] = e - e0;
        match j.role {
            JointRole::Prescribed { index } => {
                out.tau[c] = reactions[index];
                out.dtau[c] = reactions[index] - tab.tau0.lerp(i, w, index);
            }
            JointRole::Actuated { actuator, .. } => {
                // u0(t) + δu − Kp δe (the spring of Kp inside the plant)
                out.tau[c] = nl.u[actuator] - p.config().kp[actuator] * (e - e0);
                out.dtau[c] = out.tau[c] - u0[actuator];
            }
        }
    }
    // nominal r_P0: the nominal configuration's (else r_J0 + R(e0_J) l0
    // from the tabulated offsets)
    let np = out.points.len();
    let g = &p.lin.geometry;
    let rj = g.joint_origin(&st.x);
    let angle = p.lin.frame_angle(t);
    let rj0: [f64; 3] = std::array::from_fn(|c| tab.x0.lerp(i, w, 3 * np + c));
    let ej = p.lin.frame_joint().map_or(0.0, |j| out.e[j]);
    for k in 0..np {
        let r = g.point(k, &st.x);
        let r0 = if exact {
            g.point(k, &ev_nominal.kin.x)
        } else {
            let l0: [f64; 3] = std::array::from_fn(|c| tab.x0.lerp(i, w, 3 * k + c));
            let o0 = g.rotate(angle, l0);
            std::array::from_fn(|c| rj0[c] + o0[c])
        };
        let dr = std::array::from_fn(|c| r[c] - r0[c]);
        out.points[k] = PointOutput {
            r,
            dr,
            v: g.transverse(k, r, rj, ej),
        };
    }
    for (r, o) in out.omega.iter_mut().enumerate() {
        let a = p.modes.at(i, r);
        let b = if w > 0.0 { p.modes.at(i + 1, r) } else { a };
        *o = crate::perturbation::modes::signed_frequency(a + w * (b - a));
    }
}

/// The nonlinear fidelity's start q at t0 (at rest): the nominal q0(t0),
/// or, where the static start applies ([`crate::perturbation::statics`]), the static
/// equilibrium from it: the actuated joints held at e0(t0) (`"static"`), or
/// free with u = u0(t0) (exact rigid inverse dynamics) and the Kp springs
/// (gains `kp` per actuator [N m/rad]) towards e0(t0) (`"static_free"`).
/// Allocates (set-up only).
fn nonlinear_start(
    p: &Perturbation,
    nd: &mut CachedNominal,
    kp: &[f64],
    t0: f64,
) -> Result<Vec<f64>, String> {
    let n = p.tab.n;
    let (mut q, mut qd, mut qdd) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    p.lin.nominal.eval(t0, &mut q, &mut qd, &mut qdd);
    if crate::perturbation::statics::applies(p.lin.start, &p.lin.mech, &p.lin.nominal, t0) {
        nd.eval(t0, &p.lin.nominal)?;
        let u0 = nd.u0().to_vec();
        let mut k = vec![0.0; n];
        for j in &p.lin.nominal.joints {
            if let JointRole::Actuated { actuator, dof } = j.role {
                k[dof] = kp[actuator];
            }
        }
        let reference = q.clone();
        let hold = crate::perturbation::statics::held_joints(p.lin.start, &p.lin.nominal, n);
        crate::engine::statics::nonlinear_static(
            &p.lin.mech,
            t0,
            &u0,
            crate::engine::statics::Restraints {
                spring_k: &k,
                spring_ref: &reference,
                hold: &hold,
            },
            &mut q,
            p.lin.start_coords(),
        )?;
    }
    Ok(q)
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

/// One nonlinear step of h with step halving (depth ≤ 6).
fn advance(sim: &mut Simulator, h: f64, depth: u32) -> Result<(), SimError> {
    match sim.step(h) {
        Ok(()) => Ok(()),
        Err(SimError::NoConvergence { .. } | SimError::NonFinite { .. }) if depth > 0 => {
            advance(sim, 0.5 * h, depth - 1)?;
            advance(sim, 0.5 * h, depth - 1)
        }
        Err(e) => Err(e),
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
        let same = self.key.as_ref() == Some(&key)
            && self
                .core
                .as_ref()
                .is_some_and(|c| c.pert().tab.t0 == t0 && c.pert().tab.covers(horizon));
        if !same {
            self.build(&key, t0).map_err(PlantError::new)?;
        }
        if let Some(r) = auto_report {
            self.pending_log = Some(match self.pending_log.take() {
                Some(b) => format!("{r}; {b}"),
                None => r,
            });
        }
        // (re)start the core at t0 at rest on the nominal motion, with
        // accelerations consistent with the held inputs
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
                let q = nonlinear_start(p, nd, kp, t0).map_err(PlantError::new)?;
                nl.hold(p, nd, du, sg, t0).map_err(PlantError::new)?;
                let qd = vec![0.0; q.len()];
                nl.sim.seed_coordinates(p.lin.start_coords());
                nl.sim
                    .set_state(t0, &q, &qd)
                    .map_err(|e| PlantError::new(e.to_string()))?;
            }
            None => return Err(PlantError::new("internal: no plant core after the build")),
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
        let jump = self.read_inputs(values).map_err(StepError::Input)?;
        let t_end = t + h;
        let Some(core) = self.core.as_mut() else {
            return Err(StepError::Input("the plant is not initialised".into()));
        };
        core.pert_mut().set_bound_scale(values[l.max_deviation]);
        if let Core::Ami(a) = core {
            a.set_inputs(&self.du, &self.sigma);
            let r = a.step(t, h, max_step);
            if !matches!(r, Err(StepError::Input(_))) {
                self.write_outputs(values);
            }
            return r;
        }
        core.pert_mut()
            .cover(t_end)
            .map_err(|e| StepError::Diverged {
                time: t,
                message: format!("extending the linearisation tables: {}", e.0),
            })?;
        let result = match core {
            Core::Perturbation(p) => {
                p.set_inputs(&self.du, &self.sigma);
                let mut r = Ok(());
                if jump {
                    r = p.reaccelerate().map_err(|d| StepError::Diverged {
                        time: d.time,
                        message: d.message,
                    });
                }
                for j in (1..=n_sub).take_while(|_| r.is_ok()) {
                    let t_next = if j == n_sub {
                        t_end
                    } else {
                        t + h_sub * j as f64
                    };
                    if let Err(d) = p.step(h_sub, t_next) {
                        r = Err(StepError::Diverged {
                            time: d.time,
                            message: d.message,
                        });
                        break;
                    }
                }
                r
            }
            Core::Ami(_) => Err(StepError::Input("internal: ami core not stepped".into())),
            Core::Nonlinear(b) => {
                let (p, nl) = (&b.0, &mut b.1);
                let Some(nd) = self.nominal.as_mut() else {
                    return Err(StepError::Input("the plant is not initialised".into()));
                };
                let mut r = Ok(());
                // q̈ jumps with the held inputs at the communication point
                // (unchanged inputs: q̈ is consistent already)
                let t_now = nl.sim.state().t;
                if jump {
                    let res = nl
                        .hold(p, nd, &self.du, &self.sigma, t_now)
                        .and_then(|_| nl.sim.reaccelerate().map_err(|e| e.to_string()));
                    if let Err(e) = res {
                        r = Err(StepError::Diverged {
                            time: t_now,
                            message: format!(
                                "re-solving the accelerations for the new inputs: {e}"
                            ),
                        });
                    }
                }
                for j in (1..=n_sub).take_while(|_| r.is_ok()) {
                    let t_now = nl.sim.state().t;
                    let t_next = if j == n_sub {
                        t_end
                    } else {
                        t + h_sub * j as f64
                    };
                    if let Err(e) = nl.hold(p, nd, &self.du, &self.sigma, t_next) {
                        r = Err(StepError::Diverged {
                            time: t_now,
                            message: e,
                        });
                        break;
                    }
                    nl.keep_good();
                    if let Err(e) = advance(&mut nl.sim, t_next - t_now, 6) {
                        r = Err(StepError::Diverged {
                            time: t_now,
                            message: format!("nonlinear step to t = {t_next} s failed: {e}"),
                        });
                        break;
                    }
                    if let Some(why) = nl.deviation_violation(p) {
                        let back = nl.sim.restore(&nl.good);
                        r = Err(StepError::Diverged {
                            time: t_now,
                            message: match back {
                                Ok(()) => why,
                                Err(e) => format!("{why}; going back to t = {t_now} s: {e}"),
                            },
                        });
                        break;
                    }
                }
                r
            }
        };
        self.write_outputs(values);
        result
    }

    fn save_state(&self, out: &mut Vec<f64>) {
        out.push(STATE_TAG);
        out.extend_from_slice(&self.physics_values);
        let Some(core) = &self.core else {
            out.push(0.0);
            return;
        };
        let key = self.key.as_ref().expect("key with core");
        out.push(key.fidelity.item());
        out.push(
            (Stiffening::ALL
                .iter()
                .position(|s| *s == key.config.stiffening)
                .unwrap_or(0)
                + 1) as f64,
        );
        out.push(if key.config.internal_excitation {
            1.0
        } else {
            0.0
        });
        out.push(key.config.rho_inf);
        out.push(key.grid);
        let p = core.pert();
        out.push(p.tab.t0);
        out.push(p.tab.t_last());
        out.push(key.config.kp.len() as f64);
        out.extend_from_slice(&key.config.kp);
        out.push(key.ami.modes as f64);
        out.push(correction_item(key.ami.correction));
        out.push(if key.ami.frozen { 1.0 } else { 0.0 });
        match core {
            Core::Ami(a) => a.integ.save_state(out),
            Core::Perturbation(p) => {
                let s = &p.state;
                out.push(s.q.len() as f64);
                out.push(s.t);
                for v in [&s.q, &s.qd, &s.qdd, &s.a] {
                    out.extend_from_slice(v);
                }
            }
            Core::Nonlinear(b) => {
                let s = b.1.sim.state();
                out.push(s.q.len() as f64);
                out.push(s.t);
                for v in [&s.q, &s.qd, &s.qdd, &s.a] {
                    out.extend_from_slice(v);
                }
                out.push(s.x.len() as f64);
                out.extend_from_slice(&s.x);
                out.extend_from_slice(&s.xd);
                out.extend_from_slice(&b.1.u);
                // the iteration matrix's point: bit-exact continuation
                let mp = b.1.sim.matrix_point();
                out.push(if mp.valid { 1.0 } else { 0.0 });
                // (no matrix yet: t, h are NaN and unused; saved as 0 so
                // that a saved state is all finite)
                out.push(if mp.valid { mp.t } else { 0.0 });
                out.push(if mp.valid { mp.h } else { 0.0 });
                for v in [&mp.q, &mp.qd, &mp.qdd, &mp.x] {
                    out.extend_from_slice(v);
                }
            }
        }
        out.extend_from_slice(&self.du);
        out.extend_from_slice(&self.sigma);
    }

    fn restore_state(&mut self, state: &[f64]) -> Result<(), PlantError> {
        let bad = |why: &str| {
            PlantError::new(format!(
                "not a saved state of this mechanism plant ({why}; {} values)",
                state.len()
            ))
        };
        let mut it = state.iter().copied();
        let mut next = |what: &str| it.next().ok_or_else(|| bad(&format!("missing {what}")));
        if next("tag")? != STATE_TAG {
            return Err(bad("wrong tag"));
        }
        let mut physics = Vec::with_capacity(self.layout.n_physics);
        for k in 0..self.layout.n_physics {
            let x = next("physics")?;
            let p = &self.physics.physics.params[k];
            if !(p.min..=p.max).contains(&x) || self.physics.physics.check(k, x).is_err() {
                return Err(bad(&format!("{} = {x} out of range", p.name)));
            }
            physics.push(x);
        }
        self.use_physics(&physics).map_err(PlantError::new)?;
        let fid = next("fidelity")?;
        if fid == 0.0 {
            self.core = None;
            self.key = None;
            return Ok(());
        }
        let fidelity = Fidelity::from_item(fid).ok_or_else(|| bad("fidelity"))?;
        let si = next("stiffening")? as usize;
        let stiffening = *Stiffening::ALL
            .get(si.wrapping_sub(1))
            .ok_or_else(|| bad("stiffening"))?;
        let internal_excitation = next("internalExcitation")? != 0.0;
        let rho_inf = next("rhoInf")?;
        let grid = next("grid")?;
        let t0 = next("t0")?;
        let t_last = next("table end")?;
        let nk = next("Kp count")? as usize;
        if nk != self.layout.n_act {
            return Err(bad("Kp count"));
        }
        let mut kp = Vec::with_capacity(nk);
        for _ in 0..nk {
            kp.push(next("Kp")?);
        }
        let modes = next("modes")?;
        let correction =
            correction_from_item(next("modeCorrection")?).ok_or_else(|| bad("modeCorrection"))?;
        let frozen = next("frozenModes")? != 0.0;
        if !(modes >= 1.0 && modes.fract() == 0.0 && modes <= 1e6) {
            return Err(bad("modes"));
        }
        // the checks of the parameters where they are set, and a bound on
        // the tables the restore would build (a crafted grid or table end
        // must not allocate without bound)
        if GenAlphaParams::from_rho_inf(rho_inf).is_err()
            || kp.iter().any(|k| !(k.is_finite() && *k >= 0.0))
        {
            return Err(bad("rhoInf or Kp out of range"));
        }
        let points = (t_last - t0) / grid;
        if !(grid > 0.0 && t0.is_finite() && (0.0..=MAX_RESTORED_GRID_POINTS).contains(&points)) {
            return Err(bad(&format!(
                "grid = {grid} s, tables [{t0}, {t_last}] s: expected a positive grid and at most {MAX_RESTORED_GRID_POINTS:.0} grid points"
            )));
        }
        let key = Key {
            fidelity,
            config: Config {
                stiffening,
                kp,
                internal_excitation,
                rho_inf,
                n_omega: self.layout.n_omega,
            },
            grid,
            ami: AmiChoice {
                modes: modes as usize,
                correction,
                frozen,
            },
        };
        if fidelity == Fidelity::Ami {
            let tag = next("AMI tag")?;
            let r = next("AMI size")?;
            if !(r >= 1.0 && r.fract() == 0.0 && r <= 1e6) {
                return Err(bad("AMI size"));
            }
            let mut ami_state = vec![tag, r];
            for _ in 0..1 + 4 * r as usize {
                ami_state.push(next("AMI state")?);
            }
            self.restore_inputs_and_core(&key, t0, t_last, &mut next, &bad)?;
            let Some(Core::Ami(a)) = self.core.as_mut() else {
                return Err(bad("AMI core"));
            };
            a.set_inputs(&self.du, &self.sigma);
            return a.restore(&ami_state).map_err(PlantError::new);
        }
        let n = next("n")? as usize;
        if n != self.scene.mechanism.n_dofs() {
            return Err(bad("DOF count"));
        }
        let t = next("t")?;
        let mut vecs: Vec<Vec<f64>> = Vec::new();
        for _ in 0..4 {
            let mut v = Vec::with_capacity(n);
            for _ in 0..n {
                v.push(next("state")?);
            }
            vecs.push(v);
        }
        let mut nl_extra = None;
        if fidelity == Fidelity::Nonlinear {
            let nc = next("coordinate count")? as usize;
            if nc != self.scene.mechanism.n_coords() {
                return Err(bad("coordinate count"));
            }
            let mut x = Vec::with_capacity(nc);
            let mut xd = Vec::with_capacity(nc);
            for _ in 0..nc {
                x.push(next("x")?);
            }
            for _ in 0..nc {
                xd.push(next("xd")?);
            }
            let mut u = Vec::new();
            for _ in 0..self.layout.n_act {
                u.push(next("u")?);
            }
            let valid = next("matrix flag")? == 1.0;
            let (mt, mh) = (next("matrix t")?, next("matrix h")?);
            let mut mv: Vec<Vec<f64>> = Vec::new();
            for len in [n, n, n, nc] {
                let mut v = Vec::with_capacity(len);
                for _ in 0..len {
                    v.push(next("matrix point")?);
                }
                mv.push(v);
            }
            let mut mv = mv.into_iter();
            let mut take = || mv.next().expect("four vectors");
            let mp = MatrixPoint {
                valid,
                t: mt,
                h: mh,
                q: take(),
                qd: take(),
                qdd: take(),
                x: take(),
            };
            nl_extra = Some((x, xd, u, mp));
        }
        self.restore_inputs_and_core(&key, t0, t_last, &mut next, &bad)?;
        let core = self.core.as_mut().expect("core");
        core.pert_mut()
            .cover(t_last)
            .map_err(|e| PlantError::new(e.0))?;
        let [q, qd, qdd, a]: [Vec<f64>; 4] = vecs.try_into().map_err(|_| bad("state"))?;
        match core {
            Core::Ami(_) => return Err(bad("AMI core")),
            Core::Perturbation(p) => {
                p.set_inputs(&self.du, &self.sigma);
                let s = &mut p.state;
                s.t = t;
                s.q.copy_from_slice(&q);
                s.qd.copy_from_slice(&qd);
                s.qdd.copy_from_slice(&qdd);
                s.a.copy_from_slice(&a);
            }
            Core::Nonlinear(b) => {
                let (x, xd, u, mp) = nl_extra.expect("nonlinear extra");
                let s = SimState {
                    t,
                    q,
                    qd,
                    qdd,
                    a,
                    x,
                    xd,
                };
                b.1.u.copy_from_slice(&u);
                b.1.sim
                    .set_inputs(&u)
                    .and_then(|_| b.1.sim.restore_with_matrix(&s, &mp))
                    .map_err(|e| PlantError::new(e.to_string()))?;
            }
        }
        Ok(())
    }
}
