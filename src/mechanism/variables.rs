//! The variable table of the mechanism FMU (module doc of [`super`]): the
//! variables in value-reference order, the [`Layout`] of their value
//! references, and the `ModelStructure` dependencies.

use model_description::{
    Causality, DefaultExperiment, Enumeration, Initial, Kind, ModelDescription, Variability,
    Variable,
};

use crate::engine::model::DofKind;
use crate::perturbation::Stiffening;

use super::model::{MechanismModel, NEWTON_TOLERANCE_MAX};
use super::{correction_item, Fidelity, DEFAULT_MODES};
use crate::ami::Correction;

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
    /// `newtonTolerance` (after them, before the tunable physics)
    pub newton_tolerance: usize,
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

/// The sizes of the variable arrays of one plant.
#[derive(Clone, Copy, Debug)]
pub(super) struct Counts {
    pub n_act: usize,
    pub n_flex: usize,
    /// `sigma[j]` inputs: `n_flex` or 0
    pub n_sigma: usize,
    pub n_joints: usize,
    pub n_points: usize,
    /// 5 (planar output points) or 7 (spatial)
    pub point_stride: usize,
    pub n_omega: usize,
}

impl Layout {
    /// The value references of the variables in the order the variable
    /// table lists them ([`MechanismModel::variables_description`]), each
    /// array after the one before (no tunable physics: `n_physics` = 0).
    pub(super) fn new(c: Counts) -> Layout {
        let mut len = 0;
        let mut at = |count: usize| {
            let first = len;
            len += count;
            first
        };
        let fidelity = at(1);
        let stiffening = at(1);
        let excitation = at(1);
        let max_step = at(1);
        let rho_inf = at(1);
        let grid = at(1);
        let kp = at(c.n_act);
        let du = at(c.n_act);
        let sigma = at(c.n_sigma);
        let de = at(c.n_joints);
        let dtau = at(c.n_joints);
        let points = at(c.point_stride * c.n_points);
        let omega = at(c.n_omega);
        let modes = at(1);
        let mode_correction = at(1);
        let frozen = at(1);
        let mee = at(c.n_act * c.n_act);
        let u0 = at(c.n_act);
        let exact_nominal = at(1);
        let max_deviation = at(1);
        let tip_tolerance = at(1);
        let auto_bandwidth = at(1);
        let chosen_fidelity = at(1);
        let chosen_modes = at(1);
        let chosen_correction = at(1);
        let tip_error = at(1);
        let newton_tolerance = at(1);
        let physics = at(0);
        Layout {
            fidelity,
            stiffening,
            excitation,
            max_step,
            rho_inf,
            grid,
            kp,
            du,
            sigma,
            de,
            dtau,
            points,
            point_stride: c.point_stride,
            omega,
            modes,
            mode_correction,
            frozen,
            mee,
            u0,
            exact_nominal,
            max_deviation,
            tip_tolerance,
            auto_bandwidth,
            chosen_fidelity,
            chosen_modes,
            chosen_correction,
            tip_error,
            newton_tolerance,
            physics,
            n_physics: 0,
            len,
            n_act: c.n_act,
            n_flex: c.n_flex,
            n_sigma: c.n_sigma,
            n_joints: c.n_joints,
            n_points: c.n_points,
            n_omega: c.n_omega,
        }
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

impl MechanismModel {
    /// The model description: the variable table in value-reference order
    /// ([`Layout`]), the enumerations, the default experiment.
    pub(super) fn variables_description(&self) -> ModelDescription {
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
            "fidelity ami: output of dq (enumeration ModeCorrection): 1 displacement (mode-displacement method, dq = Phi eta, on the plain joints-locked modes: with the joints physical this basis lacks the static correction of the joint coupling, and a sampled closed loop around it can diverge where the full model is stable, e.g. the two-link example at 1 ms with 2-4 modes), 2 acceleration (mode-acceleration method, slide 14: the truncated modes' response to every load, du included; with Kp inside the plant (every DOF modal) integrated in the basis of the modes plus the actuators' load-dependent Ritz vectors (K0^-1 M0)^j K0^-1 B, j = 0, 1, 2, with the output of 3, so no direct feed-through du -> de, stable in the spatial arm's sampled loop for every mode count), 3 excitation (default; the static correction of the truncated modes for the tabulated excitation sigma0 only: dq = Phi eta + (K0^-1 - Phi (Phi^T K0 Phi)^-1 Phi^T) sigma0, du through the retained modes only, no feed-through; 2 and 3 with the joints physical use the basis with the static correction of the joint coupling: stable there for every mode count)",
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
                "fidelity auto: bandwidth omega_b [rad/s] >= 0 of the representative closed loop (decoupled PID du = -Mee (Kp de + Ki int de + Kd de'), Kp = omega_b^2, Kd = 1.6 omega_b, Ki = Kp omega_b/10, sampled at the default step, minus diag(Kp[i]) de when the plant holds a proportional action Kp[i]; default 0: feedforward only). Give your controller's bandwidth: the error of a reduced model depends on the loop",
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
        v.push(
            par(
                "newtonTolerance",
                &format!(
                    "fidelity nonlinear: relative Newton tolerance R [1] in (0, {NEWTON_TOLERANCE_MAX:e}] (as flexplant simulate --newton-tol): an implicit step's iteration ends when every |dq_k| <= R/10 + R |q_k| [m or rad], dq_k the displacement of the acceleration increment over max(step, 3 ms); default: the scene's ({:e}); tunable: applies from the next step; the other fidelities ignore it",
                    self.settings.newton_rtol
                ),
                Tunable,
                Kind::Real,
                Some("1"),
                self.settings.newton_rtol,
            )
            .with_range(Some(0.0), Some(NEWTON_TOLERANCE_MAX)),
        );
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
