//! The one interface every plant fidelity implements.
//!
//! A [`PlantModel`] is immutable and shared (the scene, its data, precomputed
//! tables); a [`PlantInstance`] is the mutable state of one simulation. The FMI
//! layer (`crate::fmi`) owns a value vector indexed by value reference (the
//! position in [`PlantModel::description`]'s variable table) and passes it to
//! the instance; the physics never sees an FMI type.

use model_description::ModelDescription;

pub(crate) mod step;

/// An error of the plant: what was expected and what was found.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantError {
    pub message: String,
}

impl PlantError {
    pub fn new(message: impl Into<String>) -> Self {
        PlantError {
            message: message.into(),
        }
    }
}

impl std::fmt::Display for PlantError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for PlantError {}

/// Why a step did not complete.
#[derive(Debug, Clone, PartialEq)]
pub enum StepError {
    /// Bad input (e.g. a non-finite input value): nothing was integrated; the
    /// state is unchanged (FMI: fmi2Error).
    Input(String),
    /// The state became non-finite or diverged at `time`; the instance cannot
    /// continue (FMI: fmi2Discard, terminated). `time` is the last time at which
    /// the state was still good.
    Diverged { time: f64, message: String },
}

/// The most sub-steps one communication step may take: the bound on the work
/// of one `fmi2DoStep` (h / maxStep ≤ 1e5). A longer step or a smaller
/// `maxStep` is refused before anything is integrated.
pub const MAX_SUBSTEPS: f64 = 1e5;

/// Check a `maxStep` [s] value where it is set (`fmi2SetReal`, the scene):
/// positive and finite. (Its size relative to the communication step is
/// checked per step by [`substep_plan`]: at most [`MAX_SUBSTEPS`].)
pub fn check_max_step(max_step: f64) -> Result<(), String> {
    if max_step > 0.0 && max_step.is_finite() {
        Ok(())
    } else {
        Err(format!(
            "maxStep = {max_step} s must be positive and finite"
        ))
    }
}

/// The sub-step plan of one communication step: `n = ceil(h / max_step)`
/// equal sub-steps of `h / n` (so the last lands exactly on t + h).
///
/// Errors (`StepError::Input`, nothing integrated): `max_step` [s] or `h` [s]
/// not positive and finite, `t` not finite, or more than [`MAX_SUBSTEPS`]
/// sub-steps.
pub fn substep_plan(t: f64, h: f64, max_step: f64) -> Result<(usize, f64), StepError> {
    check_max_step(max_step).map_err(|m| StepError::Input(format!("parameter {m}")))?;
    if !(h > 0.0 && h.is_finite() && t.is_finite()) {
        return Err(StepError::Input(format!(
            "communication step h = {h} s at t = {t} s must be positive and finite"
        )));
    }
    let n_sub = crate::ltv::LtvInstance::substeps(h, max_step);
    if n_sub > MAX_SUBSTEPS {
        return Err(StepError::Input(format!(
            "communication step h = {h} s needs {n_sub:.0} sub-steps of maxStep = {max_step} s, \
             more than the limit of {MAX_SUBSTEPS:.0} sub-steps per fmi2DoStep \
             (use a shorter communication step or a larger maxStep)"
        )));
    }
    let n = n_sub as usize;
    Ok((n, h / n as f64))
}

/// The limits every FMU states in its `documentation/index.html` (an HTML
/// fragment appended to [`PlantModel::documentation`] by the plants).
pub fn limits_html() -> String {
    format!(
        "<h3>Limits and failure reporting</h3>\n<ul>\n\
         <li>At most {MAX_SUBSTEPS:.0} internal sub-steps per fmi2DoStep (ceil(h/<code>maxStep</code>)); \
         a longer communication step or a smaller <code>maxStep</code> is refused with fmi2Error before \
         anything is integrated.</li>\n\
         <li><code>maxStep</code> &gt; 0 and the other parameter ranges are checked by fmi2SetReal itself \
         (fmi2Error with the reason).</li>\n\
         <li>A step of legal size that does not move the time in floating point is a no-op (fmi2OK).</li>\n\
         <li>The reason of every fmi2Discard, fmi2Error and fmi2Fatal is passed to the logger also with \
         loggingOn = false; fmi2GetRealStatus(fmi2LastSuccessfulTime) gives the last good time. \
         No output is returned non-finite with fmi2OK.</li>\n\
         <li>FMU states: a deserialised state is checked like parameters and inputs (finite times, \
         admissible parameters, a finite plant state, a state code this FMU saves) and must carry this \
         FMU's GUID, which fingerprints the model description and the resources (scene and data files).</li>\n\
         </ul>\n"
    )
}

/// Sink for solver log lines (FMI category `logSolver`); cheap when disabled.
pub trait SolverLog {
    /// Whether solver messages are wanted (check before formatting).
    fn enabled(&self) -> bool;
    fn log(&mut self, message: &str);
}

/// A log that discards everything.
pub struct NoLog;

impl SolverLog for NoLog {
    fn enabled(&self) -> bool {
        false
    }
    fn log(&mut self, _message: &str) {}
}

/// The immutable part of a plant, built once from a scene.
pub trait PlantModel: Send + Sync {
    /// The variable table (value reference = index), default experiment, enums.
    /// The FMI layer appends nothing: log categories are filled in by
    /// `crate::fmi::describe`.
    fn description(&self) -> ModelDescription;

    /// A fresh instance at its start values.
    fn instantiate(&self) -> Box<dyn PlantInstance>;

    /// A short HTML fragment for documentation/index.html: what the FMU models.
    fn documentation(&self) -> String {
        String::new()
    }

    /// Why `value` is not acceptable for the parameter or input at value
    /// reference `vr`, if it is not (beyond the FMI layer's own checks:
    /// finite Reals, enumeration items). Called where the value is set
    /// (`fmi2SetReal`/`fmi2SetInteger`/`fmi2SetBoolean`, all-or-nothing) and
    /// on every parameter and input of a deserialised FMU state.
    fn check_value(&self, _vr: usize, _value: f64) -> Result<(), String> {
        Ok(())
    }
}

/// The mutable state of one simulation of a plant.
///
/// `values[vr]` holds every variable (Integer/Boolean/Enumeration as exact
/// f64). Parameters and inputs are written by the importer; the instance writes
/// outputs and locals.
pub trait PlantInstance: Send {
    /// Called on leaving initialization mode: read parameters and inputs, set
    /// the initial state at `t0`, write outputs and locals into `values`.
    /// Also the place to (re)compute anything that depends on parameters.
    fn initialize(&mut self, t0: f64, values: &mut [f64]) -> Result<(), PlantError>;

    /// The experiment (`fmi2SetupExperiment`), told before
    /// [`PlantInstance::initialize`]: start time [s] and stop time [s], None
    /// for an open-ended experiment. A plant that tabulates along time up
    /// front builds for it. Default: ignored.
    fn set_experiment(&mut self, _start: f64, _stop: Option<f64>) {}

    /// Integrate from `t` to exactly `t + h` with the inputs in `values`, then
    /// write outputs and locals. Must not allocate.
    fn do_step(
        &mut self,
        t: f64,
        h: f64,
        values: &mut [f64],
        log: &mut dyn SolverLog,
    ) -> Result<(), StepError>;

    /// Append the complete dynamic state (pointer-free) to `out`.
    fn save_state(&self, out: &mut Vec<f64>);

    /// Restore a state written by [`PlantInstance::save_state`] of an instance
    /// of the same model; `state` has exactly the length that was written.
    fn restore_state(&mut self, state: &[f64]) -> Result<(), PlantError>;
}
