//! The tabulated linear time-varying plant (`kind = "ltv"`).
//!
//! ```text
//!   M(t) δq̈ + C(t) δq̇ + K(t) δq = B(t) u + s(t)
//!   y = Cy(t) δq + y0(t)
//! ```
//!
//! with the tables of [`data`] (linear interpolation in t, clamped outside
//! the grid), integrated by generalised-α ([`crate::integrator`]).
//!
//! Scene (TOML, paths relative to the scene file):
//!
//! ```toml
//! [plant]
//! kind = "ltv"
//! data = "oscillator.npz"
//! name = "ltv_oscillator"        # optional model name (default "ltv")
//! arrays = { K = "K_alt" }       # optional: array per role; others ignored
//! description = "..."            # optional
//! [integrator]                   # optional
//! max_step = 0.001               # [s] start of parameter maxStep (default 1e-3)
//! rho_inf = 1.0                  # start of parameter rhoInf (default 1)
//! [experiment]                   # optional DefaultExperiment override
//! start_time = 0.0
//! stop_time = 10.0
//! step_size = 0.01
//! [[inputs]]                     # optional, one per column of B
//! name = "force"                 # default u[i]
//! unit = "N"                     # default "1"
//! description = "..."
//! [[outputs]]                    # optional, one per row of Cy, same fields
//! ```
//!
//! Variables (value reference = position): `maxStep` [s] (tunable parameter;
//! every communication step is split into n_sub = ceil(h/maxStep) equal
//! sub-steps landing exactly on t + h), `rhoInf` [1] (fixed parameter, the
//! generalised-α spectral radius ρ∞ ∈ [0, 1]), inputs `u[i]` (start 0), outputs
//! `y[k]`, locals `dq[j]`, `dqd[j]` (δq, δq̇).
//!
//! Inputs are held constant over a communication step (zero-order hold: the
//! value set before `do_step`). At every communication point q̈ is re-solved
//! from the equation of motion with the new held input (q̈ jumps with u) and
//! the generalised-α variable a is shifted by the same jump
//! ([`GenAlpha::reaccelerate`]), so each communication step is a second-order
//! solution of the zero-order-hold problem. (Carrying the old q̈ across the
//! jump instead would make the velocity error O(h_sub) per jump.)

pub mod data;

use std::sync::Arc;

use model_description::{
    unit_definition, Causality, DefaultExperiment, Initial, Kind, ModelDescription, Variability,
    Variable,
};
use serde::Deserialize;

use crate::integrator::{GenAlpha, GenAlphaParams, GenAlphaState, SecondOrderSystem, StepFailure};
use crate::plant::{substep_plan, PlantError, PlantInstance, PlantModel, SolverLog, StepError};
use crate::scene::{Scene, SceneError};
use data::LtvData;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LtvScene {
    plant: PlantTable,
    #[serde(default)]
    integrator: IntegratorTable,
    experiment: Option<ExperimentTable>,
    #[serde(default)]
    inputs: Vec<SignalTable>,
    #[serde(default)]
    outputs: Vec<SignalTable>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PlantTable {
    #[allow(dead_code)]
    kind: String,
    data: String,
    name: Option<String>,
    description: Option<String>,
    /// Which array of the data file plays each role (`M`, `C`, `K`, `B`,
    /// `Cy`, `s`, `y0`, `q0`, `qd0`; unnamed roles keep their own name);
    /// with it, the file's other arrays are ignored (the export of
    /// `flexplant linearize` holds more than the LTV plant reads).
    arrays: Option<std::collections::BTreeMap<String, String>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct IntegratorTable {
    #[serde(default = "default_max_step")]
    max_step: f64,
    #[serde(default = "default_rho_inf")]
    rho_inf: f64,
}

impl Default for IntegratorTable {
    fn default() -> Self {
        IntegratorTable {
            max_step: default_max_step(),
            rho_inf: default_rho_inf(),
        }
    }
}

fn default_max_step() -> f64 {
    1e-3
}

fn default_rho_inf() -> f64 {
    1.0
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ExperimentTable {
    start_time: Option<f64>,
    stop_time: Option<f64>,
    step_size: Option<f64>,
}

#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
struct SignalTable {
    name: Option<String>,
    unit: Option<String>,
    description: Option<String>,
}

/// Name, unit and description of one input or output.
#[derive(Clone, Debug, PartialEq)]
pub struct Signal {
    pub name: String,
    pub unit: String,
    pub description: String,
}

/// Value references of the LTV variable table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Layout {
    pub max_step: usize,
    pub rho_inf: usize,
    /// first `u[i]`, then m of them
    pub u: usize,
    /// first `y[k]`, p of them
    pub y: usize,
    /// first `dq[j]`, n of them
    pub dq: usize,
    /// first `dqd[j]`, n of them
    pub dqd: usize,
    pub len: usize,
}

impl Layout {
    fn new(n: usize, m: usize, p: usize) -> Self {
        let u = 2;
        let y = u + m;
        let dq = y + p;
        let dqd = dq + n;
        Layout {
            max_step: 0,
            rho_inf: 1,
            u,
            y,
            dq,
            dqd,
            len: dqd + n,
        }
    }
}

/// The immutable LTV plant: checked data plus the variable table.
#[derive(Clone, Debug)]
pub struct LtvModel {
    data: Arc<LtvData>,
    name: String,
    description: String,
    data_file: String,
    inputs: Vec<Signal>,
    outputs: Vec<Signal>,
    /// [s] start value of maxStep
    max_step: f64,
    /// [1] start value of rhoInf
    rho_inf: f64,
    experiment: DefaultExperiment,
    layout: Layout,
}

/// A structured FMI name: identifiers with optional `[i]`/`[i,j]` indices,
/// separated by dots.
fn valid_structured_name(name: &str) -> bool {
    name.split('.').all(|part| {
        let (ident, rest) = match part.find('[') {
            Some(i) => (&part[..i], Some(&part[i..])),
            None => (part, None),
        };
        let ident_ok = ident
            .chars()
            .next()
            .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
            && ident.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
        let idx_ok = match rest {
            None => true,
            Some(r) => {
                r.len() > 2
                    && r.ends_with(']')
                    && r[1..r.len() - 1]
                        .split(',')
                        .all(|d| !d.is_empty() && d.chars().all(|c| c.is_ascii_digit()))
            }
        };
        ident_ok && idx_ok
    })
}

impl LtvModel {
    /// Build the plant of an `ltv` scene: parse the scene, read and check the
    /// data (errors name the scene file, the field `plant.data`, and inside the
    /// message the data file, the array and the expected shape).
    pub fn from_scene(scene: &Scene) -> Result<LtvModel, SceneError> {
        let s: LtvScene = scene.parse()?;
        let path = scene.resolve(&s.plant.data);
        let data = LtvData::load_mapped(&path, s.plant.arrays.as_ref())
            .map_err(|m| SceneError::field(scene, "plant.data", m))?;
        let it = &s.integrator;
        if !(it.max_step > 0.0 && it.max_step.is_finite()) {
            return Err(SceneError::field(
                scene,
                "integrator.max_step",
                format!("max_step = {} must be positive and finite [s]", it.max_step),
            ));
        }
        if let Err(m) = GenAlphaParams::from_rho_inf(it.rho_inf) {
            return Err(SceneError::field(scene, "integrator.rho_inf", m));
        }
        let signals = |list: &[SignalTable],
                       count: usize,
                       field: &str,
                       prefix: &str,
                       what: &str| {
            if !list.is_empty() && list.len() != count {
                return Err(SceneError::field(
                    scene,
                    field,
                    format!("{} entries given, the data has {count} {what}", list.len()),
                ));
            }
            (0..count)
                .map(|i| {
                    let t = list.get(i).cloned().unwrap_or(SignalTable {
                        name: None,
                        unit: None,
                        description: None,
                    });
                    let name = t.name.unwrap_or_else(|| format!("{prefix}[{}]", i + 1));
                    if !valid_structured_name(&name) {
                        return Err(SceneError::field(
                            scene,
                            &format!("{field}[{i}].name"),
                            format!("`{name}` is not a structured FMI name (e.g. force, tip.x, u[1])"),
                        ));
                    }
                    let unit = t.unit.unwrap_or_else(|| "1".to_string());
                    if unit_definition(&unit).is_none() {
                        return Err(SceneError::field(
                            scene,
                            &format!("{field}[{i}].unit"),
                            format!("unknown unit `{unit}` (known: 1, s, m, rad, rad/s, m/s, N, N.m, kg, kg.m2)"),
                        ));
                    }
                    let description = t.description.unwrap_or_else(|| match prefix {
                        "u" => format!("input {}: column {} of B(t)", i + 1, i + 1),
                        _ => format!("output {}: row {} of Cy(t) dq + y0(t)", i + 1, i + 1),
                    });
                    Ok(Signal {
                        name,
                        unit,
                        description,
                    })
                })
                .collect::<Result<Vec<_>, _>>()
        };
        let inputs = signals(&s.inputs, data.m, "inputs", "u", "inputs (columns of B)")?;
        let outputs = signals(&s.outputs, data.p, "outputs", "y", "outputs (rows of Cy)")?;
        let mut names: Vec<&str> = inputs
            .iter()
            .chain(&outputs)
            .map(|s| s.name.as_str())
            .collect();
        names.sort_unstable();
        if let Some(w) = names.windows(2).find(|w| w[0] == w[1]) {
            return Err(SceneError::field(
                scene,
                "inputs",
                format!("duplicate variable name `{}`", w[0]),
            ));
        }
        if let Some(clash) = names.iter().find(|n| {
            ["maxStep", "rhoInf"].contains(n) || n.starts_with("dq[") || n.starts_with("dqd[")
        }) {
            return Err(SceneError::field(
                scene,
                "inputs",
                format!("variable name `{clash}` is reserved"),
            ));
        }

        let t0 = data.t[0];
        let t_end = *data.t.last().expect("t has at least one point");
        let (stop, step) = if data.t.len() > 1 {
            (t_end, (t_end - t0) / (data.t.len() - 1) as f64)
        } else {
            (t0 + 1.0, 0.01)
        };
        let mut experiment = DefaultExperiment {
            start_time: t0,
            stop_time: stop,
            step_size: Some(step.min((stop - t0) / 100.0)),
        };
        if let Some(e) = &s.experiment {
            if let Some(v) = e.start_time {
                experiment.start_time = v;
            }
            if let Some(v) = e.stop_time {
                experiment.stop_time = v;
            }
            if let Some(v) = e.step_size {
                experiment.step_size = Some(v);
            }
            let ok = experiment.start_time.is_finite()
                && experiment.stop_time > experiment.start_time
                && experiment.stop_time.is_finite()
                && experiment
                    .step_size
                    .is_some_and(|h| h > 0.0 && h.is_finite());
            if !ok {
                return Err(SceneError::field(
                    scene,
                    "experiment",
                    "need finite start_time < stop_time and a positive step_size [s]",
                ));
            }
        }
        let layout = Layout::new(data.n, data.m, data.p);
        Ok(LtvModel {
            name: s.plant.name.unwrap_or_else(|| "ltv".to_string()),
            description: s.plant.description.unwrap_or_else(|| {
                format!(
                    "Linear time-varying plant M(t) dq'' + C(t) dq' + K(t) dq = B(t) u + s(t), y = Cy(t) dq + y0(t), from {}",
                    s.plant.data
                )
            }),
            data_file: s.plant.data.clone(),
            data: Arc::new(data),
            inputs,
            outputs,
            max_step: it.max_step,
            rho_inf: it.rho_inf,
            experiment,
            layout,
        })
    }

    /// The files an `ltv` scene needs besides itself: its data file (a path
    /// relative to the scene's directory, inside it).
    pub fn resource_files(scene: &Scene) -> Result<Vec<String>, SceneError> {
        let s: LtvScene = scene.parse()?;
        let p = std::path::Path::new(&s.plant.data);
        let inside = p.components().all(|c| {
            matches!(
                c,
                std::path::Component::Normal(_) | std::path::Component::CurDir
            )
        });
        if !inside {
            return Err(SceneError::field(
                scene,
                "plant.data",
                format!(
                    "`{}` must be a relative path inside the scene's directory to be packaged",
                    s.plant.data
                ),
            ));
        }
        Ok(vec![s.plant.data])
    }

    /// The checked data.
    pub fn data(&self) -> &LtvData {
        &self.data
    }

    /// Value references of the variables.
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// The start values of every variable (value reference = index): what an
    /// importer would find before setting anything. Handy for driving the
    /// plant without an FMI layer.
    pub fn start_values(&self) -> Vec<f64> {
        self.description().start_values()
    }
}

impl PlantModel for LtvModel {
    fn description(&self) -> ModelDescription {
        let d = &self.data;
        let mut vars = Vec::with_capacity(self.layout.len);
        let real = |name: String,
                    description: String,
                    causality,
                    variability,
                    initial,
                    unit: Option<&str>,
                    start| Variable {
            name,
            description,
            causality,
            variability,
            initial,
            kind: Kind::Real,
            unit: unit.map(str::to_string),
            start,
            min: None,
            max: None,
            display_unit: None,
            depends_on: None,
            initial_depends_on: None,
        };
        vars.push(real(
            "maxStep".into(),
            "largest internal generalised-alpha step [s], > 0; each communication step h is split into ceil(h/maxStep) equal sub-steps".into(),
            Causality::Parameter,
            Variability::Tunable,
            Some(Initial::Exact),
            Some("s"),
            Some(self.max_step),
        ).with_range(Some(0.0), None));
        vars.push(real(
            "rhoInf".into(),
            "generalised-alpha spectral radius at infinity in [0, 1] (1: trapezoidal, no numerical damping)".into(),
            Causality::Parameter,
            Variability::Fixed,
            Some(Initial::Exact),
            Some("1"),
            Some(self.rho_inf),
        ).with_range(Some(0.0), Some(1.0)));
        for s in &self.inputs {
            vars.push(real(
                s.name.clone(),
                format!(
                    "{} (held constant over each communication step)",
                    s.description
                ),
                Causality::Input,
                Variability::Continuous,
                None,
                Some(&s.unit),
                Some(0.0),
            ));
        }
        // y = Cy(t) dq + y0(t): no direct feedthrough of u, and at t0
        // (dq = 0) y0(t0) depends on no input or parameter
        for s in &self.outputs {
            vars.push(
                real(
                    s.name.clone(),
                    s.description.clone(),
                    Causality::Output,
                    Variability::Continuous,
                    Some(Initial::Calculated),
                    Some(&s.unit),
                    None,
                )
                .with_dependencies(vec![], vec![]),
            );
        }
        for j in 0..d.n {
            vars.push(real(
                format!("dq[{}]", j + 1),
                format!("generalised coordinate perturbation dq[{}]", j + 1),
                Causality::Local,
                Variability::Continuous,
                Some(Initial::Calculated),
                None,
                None,
            ));
        }
        for j in 0..d.n {
            vars.push(real(
                format!("dqd[{}]", j + 1),
                format!("time derivative of dq[{}]", j + 1),
                Causality::Local,
                Variability::Continuous,
                Some(Initial::Calculated),
                None,
                None,
            ));
        }
        debug_assert_eq!(vars.len(), self.layout.len);
        ModelDescription {
            model_name: self.name.clone(),
            description: self.description.clone(),
            variables: vars,
            enumerations: Vec::new(),
            log_categories: Vec::new(),
            default_experiment: self.experiment,
            info: Default::default(),
        }
    }

    fn instantiate(&self) -> Box<dyn PlantInstance> {
        Box::new(LtvInstance::new(self))
    }

    fn check_value(&self, vr: usize, x: f64) -> Result<(), String> {
        if vr == self.layout.max_step {
            crate::plant::check_max_step(x)
        } else if vr == self.layout.rho_inf {
            GenAlphaParams::from_rho_inf(x).map(|_| ())
        } else {
            Ok(())
        }
    }

    fn documentation(&self) -> String {
        let d = &self.data;
        let grid = if d.t.len() > 1 {
            format!(
                "tabulated at {} times from {} s to {} s, interpolated linearly and held constant outside that interval",
                d.t.len(),
                d.t[0],
                d.t[d.t.len() - 1]
            )
        } else {
            "constant in time".to_string()
        };
        let list = |s: &[Signal]| {
            s.iter()
                .map(|s| {
                    format!(
                        "<code>{}</code> [{}]",
                        html_escape(&s.name),
                        html_escape(&s.unit)
                    )
                })
                .collect::<Vec<_>>()
                .join(", ")
        };
        format!(
            "<h2>{name}: linear time-varying plant</h2>\n\
             <p>{desc}</p>\n\
             <p>M(t)&nbsp;dq&#776;&#776; + C(t)&nbsp;dq&#775; + K(t)&nbsp;dq = B(t)&nbsp;u + s(t), \
             y = Cy(t)&nbsp;dq + y0(t), with n = {n} degrees of freedom, m = {m} inputs and p = {p} outputs. \
             The matrices come from <code>{file}</code>, {grid}.</p>\n\
             <p>Inputs: {inputs}. Outputs: {outputs}. Locals <code>dq[j]</code>, <code>dqd[j]</code>: the state.</p>\n\
             <p>Integration: generalised-&alpha; (Chung&ndash;Hulbert parameters from <code>rhoInf</code>, \
             Arnold&ndash;Br&uuml;ls form), A-stable and second order; each communication step is split into \
             ceil(h/<code>maxStep</code>) equal sub-steps. Inputs are held constant over a communication step \
             (zero-order hold). A non-finite input is rejected (fmi2Error); a non-finite state ends the \
             simulation at the last good time (fmi2Discard).</p>\n{limits}",
            name = html_escape(&self.name),
            desc = html_escape(&self.description),
            n = d.n,
            m = d.m,
            p = d.p,
            file = html_escape(&self.data_file),
            inputs = list(&self.inputs),
            outputs = list(&self.outputs),
            limits = crate::plant::limits_html(),
        )
    }
}

fn html_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// The LTV system with a held input, as a [`SecondOrderSystem`].
struct HeldInput<'a> {
    data: &'a LtvData,
    /// u, held over the communication step
    u: &'a [f64],
}

impl SecondOrderSystem for HeldInput<'_> {
    fn dofs(&self) -> usize {
        self.data.n
    }

    fn matrices(&self, t: f64, m: &mut [f64], c: &mut [f64], k: &mut [f64]) {
        let at = self.data.locate(t);
        self.data.mass.interpolate_into(at, m);
        self.data.damping.interpolate_into(at, c);
        self.data.stiffness.interpolate_into(at, k);
    }

    fn force(&self, t: f64, f: &mut [f64]) {
        let d = self.data;
        let at = d.locate(t);
        for (i, fi) in f.iter_mut().enumerate() {
            let mut acc = match &d.excitation {
                Some(s) => s.value(at, i),
                None => 0.0,
            };
            for (j, &uj) in self.u.iter().enumerate() {
                acc += d.input.value(at, i * d.m + j) * uj;
            }
            *fi = acc;
        }
    }

    fn time_invariant(&self) -> bool {
        self.data.matrices_constant()
    }
}

/// One simulation of an [`LtvModel`].
pub struct LtvInstance {
    data: Arc<LtvData>,
    layout: Layout,
    input_names: Vec<String>,
    stepper: GenAlpha,
    /// ρ∞ of `stepper` [1]
    rho_inf: f64,
    state: GenAlphaState,
    /// last good sub-step, for rollback
    good: GenAlphaState,
    /// held input
    u: Vec<f64>,
    /// Cy(t) and y0(t) workspace
    cy: Vec<f64>,
    y0: Vec<f64>,
}

/// Leading tag of a saved LTV state (format version 2: with ρ∞).
const STATE_TAG: f64 = 1.0e6 + 2.0;

impl LtvInstance {
    fn new(model: &LtvModel) -> Self {
        let d = &model.data;
        let params = GenAlphaParams::from_rho_inf(model.rho_inf).expect("checked at load");
        let mut state = GenAlphaState::zeros(d.n);
        state.q.copy_from_slice(&d.q0);
        state.qd.copy_from_slice(&d.qd0);
        LtvInstance {
            data: model.data.clone(),
            layout: model.layout,
            input_names: model.inputs.iter().map(|s| s.name.clone()).collect(),
            stepper: GenAlpha::new(d.n, params),
            rho_inf: model.rho_inf,
            good: state.clone(),
            state,
            u: vec![0.0; d.m],
            cy: vec![0.0; d.p * d.n],
            y0: vec![0.0; d.p],
        }
    }

    /// Read the held input from `values`; names the first non-finite one.
    fn read_inputs(&mut self, values: &[f64]) -> Result<(), String> {
        let src = &values[self.layout.u..self.layout.u + self.u.len()];
        if let Some(i) = src.iter().position(|v| !v.is_finite()) {
            return Err(format!(
                "input {} = {} is not finite",
                self.input_names[i], src[i]
            ));
        }
        self.u.copy_from_slice(src);
        Ok(())
    }

    /// Write y = Cy(t) δq + y0(t), δq, δq̇ at the state's time into `values`.
    fn write_outputs(&mut self, values: &mut [f64]) {
        let d = &*self.data;
        let at = d.locate(self.state.t);
        d.output.interpolate_into(at, &mut self.cy);
        match &d.nominal {
            Some(y0) => y0.interpolate_into(at, &mut self.y0),
            None => self.y0.fill(0.0),
        }
        let l = self.layout;
        for k in 0..d.p {
            let row = &self.cy[k * d.n..(k + 1) * d.n];
            values[l.y + k] = self.y0[k]
                + row
                    .iter()
                    .zip(&self.state.q)
                    .map(|(a, b)| a * b)
                    .sum::<f64>();
        }
        values[l.dq..l.dq + d.n].copy_from_slice(&self.state.q);
        values[l.dqd..l.dqd + d.n].copy_from_slice(&self.state.qd);
    }

    /// The number of equal sub-steps for a communication step `h` with
    /// `max_step`: ceil(h/max_step), not counting a rounding excess of a few
    /// ulps (h = 10·max_step gives 10).
    pub fn substeps(h: f64, max_step: f64) -> f64 {
        let r = h / max_step;
        (r * (1.0 - 4.0 * f64::EPSILON)).ceil().max(1.0)
    }
}

impl PlantInstance for LtvInstance {
    fn initialize(&mut self, t0: f64, values: &mut [f64]) -> Result<(), PlantError> {
        let l = self.layout;
        let max_step = values[l.max_step];
        if !(max_step > 0.0 && max_step.is_finite()) {
            return Err(PlantError::new(format!(
                "parameter maxStep = {max_step} s must be positive and finite"
            )));
        }
        let rho = values[l.rho_inf];
        let params = GenAlphaParams::from_rho_inf(rho)
            .map_err(|m| PlantError::new(format!("parameter rhoInf: {m}")))?;
        if params != self.stepper.params() {
            self.stepper = GenAlpha::new(self.data.n, params);
        }
        self.rho_inf = rho;
        self.stepper.reset_cache();
        self.read_inputs(values).map_err(PlantError::new)?;
        self.state.t = t0;
        self.state.q.copy_from_slice(&self.data.q0);
        self.state.qd.copy_from_slice(&self.data.qd0);
        let sys = HeldInput {
            data: &self.data,
            u: &self.u,
        };
        self.stepper
            .initialize(&sys, &mut self.state)
            .map_err(|e| PlantError::new(format!("initialization: {e}")))?;
        if !self.state.is_finite() {
            return Err(PlantError::new(format!(
                "initialization: non-finite initial acceleration at t = {t0} s"
            )));
        }
        self.good.copy_from(&self.state);
        self.write_outputs(values);
        Ok(())
    }

    fn do_step(
        &mut self,
        t: f64,
        h: f64,
        values: &mut [f64],
        log: &mut dyn SolverLog,
    ) -> Result<(), StepError> {
        let l = self.layout;
        let (n_sub, h_sub) = substep_plan(t, h, values[l.max_step])?;
        self.read_inputs(values).map_err(StepError::Input)?;
        if log.enabled() {
            log.log(&format!(
                "t = {t} s, h = {h} s: {n_sub} generalised-alpha sub-steps of {h_sub} s"
            ));
        }
        self.state.t = t;
        let t_end = t + h;
        let sys = HeldInput {
            data: &self.data,
            u: &self.u,
        };
        // q̈ jumps with the held input at the communication point
        self.good.copy_from(&self.state);
        if let Err(e) = self.stepper.reaccelerate(&sys, &mut self.state) {
            self.state.copy_from(&self.good);
            return Err(StepError::Diverged {
                time: t,
                message: e.to_string(),
            });
        }
        for j in 1..=n_sub {
            let t_next = if j == n_sub {
                t_end
            } else {
                t + h_sub * j as f64
            };
            self.good.copy_from(&self.state);
            let result = self.stepper.step_h(&sys, &mut self.state, h_sub, t_next);
            let failure = match result {
                Err(StepFailure::Singular { time }) => Some(format!(
                    "singular iteration matrix M + γ'C + β'K at t = {time} s"
                )),
                Err(e) => Some(e.to_string()),
                Ok(()) if !self.state.is_finite() => Some(format!(
                    "state became non-finite in the sub-step to t = {t_next} s"
                )),
                Ok(()) => None,
            };
            if let Some(message) = failure {
                self.state.copy_from(&self.good);
                self.write_outputs(values);
                return Err(StepError::Diverged {
                    time: self.good.t,
                    message,
                });
            }
        }
        self.write_outputs(values);
        Ok(())
    }

    fn save_state(&self, out: &mut Vec<f64>) {
        let s = &self.state;
        out.push(STATE_TAG);
        out.push(self.data.n as f64);
        out.push(s.t);
        out.extend_from_slice(&s.q);
        out.extend_from_slice(&s.qd);
        out.extend_from_slice(&s.qdd);
        out.extend_from_slice(&s.a);
        // the integrator's parameter: the state continues with it, also in
        // an instance initialised with another rhoInf
        out.push(self.rho_inf);
    }

    fn restore_state(&mut self, state: &[f64]) -> Result<(), PlantError> {
        let n = self.data.n;
        if state.len() != 4 + 4 * n || state[0] != STATE_TAG || state[1] != n as f64 {
            return Err(PlantError::new(format!(
                "not a saved state of this LTV plant (n = {n}): expected {} values starting with the LTV tag, got {}",
                4 + 4 * n,
                state.len()
            )));
        }
        let rho = state[3 + 4 * n];
        let params = GenAlphaParams::from_rho_inf(rho)
            .map_err(|m| PlantError::new(format!("saved rhoInf: {m}")))?;
        if params != self.stepper.params() {
            self.stepper = GenAlpha::new(n, params);
        }
        self.rho_inf = rho;
        self.stepper.reset_cache();
        let s = &mut self.state;
        s.t = state[2];
        let body = &state[3..3 + 4 * n];
        s.q.copy_from_slice(&body[..n]);
        s.qd.copy_from_slice(&body[n..2 * n]);
        s.qdd.copy_from_slice(&body[2 * n..3 * n]);
        s.a.copy_from_slice(&body[3 * n..]);
        self.good.copy_from(&self.state);
        Ok(())
    }
}
