//! One FMU instance: the value vector, the plant instance, the FMI state,
//! the FMU-state registry, and every operation the exported functions call.
//!
//! Error semantics (FMI 2.0 §2.1.3): any fmi2Error moves the instance to the
//! Error state (escalation in [`Instance::call`]), including a
//! `StepError::Input` from the plant (whose state is unchanged, so the
//! importer may recover with `fmi2SetFMUstate` or `fmi2Reset`). A diverged
//! step (`StepError::Diverged`) returns fmi2Discard, moves to StepFailed and
//! reports `fmi2Terminated = true` and `fmi2LastSuccessfulTime` = the last
//! good time.

use super::abi::*;
use super::gate::{escalate, Func, State};
use super::log::{Category, Log, SolverSink, LOG_CATEGORIES};
use super::state::Snapshot;
use crate::plant::{PlantInstance, PlantModel, StepError};
use model_description::{Causality, Initial, Kind, ModelDescription, Variability, Variable};
use std::ffi::c_void;
use std::sync::Arc;

/// The plant's description plus the FMI layer's log categories: the one
/// description both `fmu-build` (XML) and `fmi2Instantiate` (GUID check) use.
pub fn describe(model: &dyn PlantModel) -> ModelDescription {
    let mut d = model.description();
    d.info.version = Some(env!("CARGO_PKG_VERSION").to_string());
    d.info.author = Some("flexplant".to_string());
    d.info.license = Some(env!("CARGO_PKG_LICENSE").to_string());
    d.log_categories = LOG_CATEGORIES
        .iter()
        .map(|(n, s)| (n.to_string(), s.to_string()))
        .collect();
    d
}

/// The fingerprint of the resources an FMU of `scene` is built from: the
/// scene text and every file of [`crate::scene::resource_files`] (by its
/// relative path and bytes), FNV-1a-128 as 16 bytes. Part of the GUID
/// ([`ModelDescription::guid_with_resources`]): FMUs of scenes that differ
/// in anything (physics, trajectory, data) have different GUIDs, and an FMU
/// state of one is refused by the other. Error: a resource file that cannot
/// be read (naming it).
pub fn resource_fingerprint(scene: &crate::scene::Scene) -> Result<[u8; 16], String> {
    let mut bytes = Vec::new();
    let mut add = |name: &str, content: &[u8]| {
        for part in [name.as_bytes(), content] {
            bytes.extend_from_slice(&(part.len() as u64).to_le_bytes());
            bytes.extend_from_slice(part);
        }
    };
    add("scene.toml", scene.text.as_bytes());
    for r in crate::scene::resource_files(scene).map_err(|e| e.to_string())? {
        let path = scene.resolve(&r);
        let content =
            std::fs::read(&path).map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
        add(&r, &content);
    }
    Ok(model_description::fnv1a_128(&bytes).to_le_bytes())
}

/// The GUID and `modelDescription.xml` of the FMU of `scene` with plant
/// `model` ([`describe`] + [`resource_fingerprint`]): what `fmu-build` writes
/// and `fmi2Instantiate` expects.
pub fn guid_and_xml(
    model: &dyn PlantModel,
    scene: &crate::scene::Scene,
) -> Result<(String, String), String> {
    let fp = resource_fingerprint(scene)?;
    describe(model)
        .to_xml_with_resources(&fp)
        .map_err(|e| e.to_string())
}

/// Why `x` is outside the declared `min`/`max` of `v`, if it is (allocates
/// only then: fmi2SetReal of a good value allocates nothing).
fn out_of_range(v: &Variable, x: f64) -> Option<String> {
    let below = v.min.is_some_and(|lo| x < lo);
    let above = v.max.is_some_and(|hi| x > hi);
    if !(below || above) {
        return None;
    }
    let unit = v.unit.as_deref().map_or(String::new(), |u| format!(" {u}"));
    match (v.min, v.max) {
        (Some(lo), _) if x < lo => Some(format!(
            "{} = {x}{unit} is below its minimum {lo}{unit}",
            v.name
        )),
        (_, Some(hi)) if x > hi => Some(format!(
            "{} = {x}{unit} is above its maximum {hi}{unit}",
            v.name
        )),
        _ => None,
    }
}

const INSTANCE_MAGIC: u64 = 0x464c_5850_494e_5354; // "FLXPINST"

/// Base type as seen through the Get/Set functions (Enumeration via Integer).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VarType {
    Real,
    Integer,
    Boolean,
    String,
}

impl VarType {
    fn of(kind: &Kind) -> VarType {
        match kind {
            Kind::Real => VarType::Real,
            Kind::Integer | Kind::Enumeration(_) => VarType::Integer,
            Kind::Boolean => VarType::Boolean,
        }
    }
    fn name(self) -> &'static str {
        match self {
            VarType::Real => "Real",
            VarType::Integer => "Integer",
            VarType::Boolean => "Boolean",
            VarType::String => "String",
        }
    }
}

pub struct Instance {
    magic: u64,
    pub log: Log,
    pub state: State,
    /// The function being executed (for message prefixes).
    current: Func,
    model: Arc<dyn PlantModel>,
    desc: ModelDescription,
    guid: String,
    plant: Box<dyn PlantInstance>,
    /// `values[vr]`, every variable as f64.
    values: Vec<f64>,
    start_values: Vec<f64>,
    /// Next expected communication point [s].
    time: f64,
    start_time: f64,
    stop_time: Option<f64>,
    last_successful_time: f64,
    terminated: bool,
    /// Inputs/parameters changed in initialization mode since the plant last
    /// computed its initial outputs.
    init_dirty: bool,
    /// FMU states handed out; a state pointer is valid iff it points into a
    /// `Some` slot of this registry.
    snapshots: Vec<Option<Box<Snapshot>>>,
    scratch: Vec<f64>,
    /// `values` at the start of the current `fmi2DoStep` (preallocated).
    before: Vec<f64>,
    /// Value references of the Real outputs and locals (what the plant
    /// computes).
    computed: Vec<usize>,
}

impl Instance {
    /// A fresh instance of `model` built from resources with fingerprint
    /// `resources` ([`resource_fingerprint`]; empty for a plant without
    /// files), after checking the importer's GUID against the description's.
    pub fn new(
        log: Log,
        model: Arc<dyn PlantModel>,
        resources: &[u8],
        given_guid: &str,
    ) -> Result<Instance, (Log, String)> {
        let desc = describe(&*model);
        let guid = match desc.guid_with_resources(resources) {
            Ok(g) => g,
            Err(e) => return Err((log, format!("the plant's description is invalid: {e}"))),
        };
        if guid != given_guid {
            return Err((log, format!("expected GUID {guid} but was {given_guid}")));
        }
        let start_values = desc.start_values();
        let plant = model.instantiate();
        let start_time = desc.default_experiment.start_time;
        Ok(Instance {
            magic: INSTANCE_MAGIC,
            log,
            state: State::Instantiated,
            current: Func::Instantiate,
            plant,
            values: start_values.clone(),
            start_values,
            time: start_time,
            start_time,
            stop_time: None,
            last_successful_time: start_time,
            terminated: false,
            init_dirty: true,
            snapshots: Vec::new(),
            scratch: Vec::new(),
            before: vec![0.0; desc.variables.len()],
            computed: desc
                .variables
                .iter()
                .enumerate()
                .filter(|(_, v)| {
                    v.kind == Kind::Real
                        && matches!(v.causality, Causality::Output | Causality::Local)
                })
                .map(|(i, _)| i)
                .collect(),
            desc,
            guid,
            model,
        })
    }

    /// The instance behind a component pointer, if it is non-NULL and carries
    /// the instance magic (best effort against foreign pointers).
    ///
    /// # Safety
    /// `c` must be NULL or a pointer returned by `fmi2Instantiate` that has
    /// not been freed.
    pub unsafe fn from_component<'a>(c: Fmi2Component) -> Option<&'a mut Instance> {
        if c.is_null() || !(c as usize).is_multiple_of(std::mem::align_of::<Instance>()) {
            return None;
        }
        let inst = &mut *(c as *mut Instance);
        (inst.magic == INSTANCE_MAGIC).then_some(inst)
    }

    /// Mark as freed (so a second free of the same pointer is detected
    /// while the memory has not been reused).
    pub fn invalidate(&mut self) {
        self.magic = 0;
    }

    pub fn guid(&self) -> &str {
        &self.guid
    }

    /// Run `body` as function `f`: state guard (illegal calls are logged and
    /// return fmi2Error), call logging, then status escalation.
    pub fn call(&mut self, f: Func, body: impl FnOnce(&mut Instance) -> Fmi2Status) -> Fmi2Status {
        self.current = f;
        if !f.is_allowed_in(self.state) {
            let msg = format!(
                "illegal call in state {} (allowed: {})",
                self.state.name(),
                f.allowed_names()
            );
            return self.error(msg);
        }
        if self.log.wants(Category::Calls) {
            self.log.emit(FMI2_OK, Category::Calls, f.name());
        }
        let status = body(self);
        self.state = escalate(self.state, status);
        status
    }

    /// Log `msg` (always) as an error of the current function; return fmi2Error.
    /// (The caller's status escalation moves the instance to Error.)
    pub fn error(&mut self, msg: impl AsRef<str>) -> Fmi2Status {
        let text = format!("{}: {}", self.current.name(), msg.as_ref());
        self.log.emit(FMI2_ERROR, Category::StatusError, &text);
        self.state = escalate(self.state, FMI2_ERROR);
        FMI2_ERROR
    }

    /// Log and mark fatal (used after a caught panic).
    pub fn fatal(&mut self, f: Func, msg: &str) -> Fmi2Status {
        let text = format!("{}: {}", f.name(), msg);
        self.log.emit(FMI2_FATAL, Category::StatusFatal, &text);
        self.state = State::Fatal;
        FMI2_FATAL
    }

    fn discard(&mut self, msg: impl AsRef<str>) -> Fmi2Status {
        let text = format!("{}: {}", self.current.name(), msg.as_ref());
        self.log.emit(FMI2_DISCARD, Category::StatusDiscard, &text);
        FMI2_DISCARD
    }

    pub fn set_debug_logging(&mut self, on: bool, names: &[String]) -> Fmi2Status {
        let mut cats = Vec::with_capacity(names.len());
        for n in names {
            match Category::from_name(n) {
                Some(c) => cats.push(c),
                None => {
                    let valid: Vec<&str> = LOG_CATEGORIES.iter().map(|c| c.0).collect();
                    return self.error(format!(
                        "unknown log category {n:?} (valid: {})",
                        valid.join(", ")
                    ));
                }
            }
        }
        self.log
            .set_enabled(if names.is_empty() { None } else { Some(&cats) }, on);
        FMI2_OK
    }

    pub fn setup_experiment(&mut self, start: f64, stop: Option<f64>) -> Fmi2Status {
        if !start.is_finite() {
            return self.error(format!("expected a finite startTime but was {start}"));
        }
        if let Some(s) = stop {
            if !(s.is_finite() && s >= start) {
                return self.error(format!(
                    "expected stopTime >= startTime = {start} but was {s}"
                ));
            }
        }
        self.start_time = start;
        self.time = start;
        self.last_successful_time = start;
        self.stop_time = stop;
        FMI2_OK
    }

    pub fn enter_initialization_mode(&mut self) -> Fmi2Status {
        self.state = State::InitializationMode;
        self.init_dirty = true;
        FMI2_OK
    }

    fn initialize_plant(&mut self) -> Fmi2Status {
        self.plant.set_experiment(self.start_time, self.stop_time);
        match self.plant.initialize(self.start_time, &mut self.values) {
            Ok(()) => {
                self.init_dirty = false;
                FMI2_OK
            }
            Err(e) => self.error(format!("the plant could not be initialised: {e}")),
        }
    }

    pub fn exit_initialization_mode(&mut self) -> Fmi2Status {
        let s = self.initialize_plant();
        if s == FMI2_OK {
            self.time = self.start_time;
            self.last_successful_time = self.start_time;
            self.terminated = false;
            self.state = State::StepComplete;
        }
        s
    }

    pub fn terminate(&mut self) -> Fmi2Status {
        self.state = State::Terminated;
        FMI2_OK
    }

    /// Back to just-instantiated: start values, a fresh plant instance, the
    /// default experiment's start time. FMU states stay valid.
    pub fn reset(&mut self) -> Fmi2Status {
        self.values.copy_from_slice(&self.start_values);
        self.plant = self.model.instantiate();
        self.start_time = self.desc.default_experiment.start_time;
        self.time = self.start_time;
        self.last_successful_time = self.start_time;
        self.stop_time = None;
        self.terminated = false;
        self.init_dirty = true;
        self.state = State::Instantiated;
        FMI2_OK
    }

    fn unknown_vr(&mut self, vr: u32) -> Fmi2Status {
        let n = self.values.len();
        let valid = if n == 0 {
            "this FMU has no variables".to_string()
        } else {
            format!("valid: 0..{}", n - 1)
        };
        self.error(format!("unknown value reference {vr} ({valid})"))
    }

    /// Check `vr` exists and has base type `want`; return its index.
    fn lookup(&mut self, vr: u32, want: VarType) -> Result<usize, Fmi2Status> {
        let i = vr as usize;
        let Some(v) = self.desc.variables.get(i) else {
            return Err(self.unknown_vr(vr));
        };
        let have = VarType::of(&v.kind);
        if have != want {
            let msg = format!(
                "variable {} (vr {vr}) is {}, not {}",
                v.name,
                have.name(),
                want.name()
            );
            return Err(self.error(msg));
        }
        Ok(i)
    }

    /// Read `vrs` of type `want` into `out(k, value)`.
    pub fn get(
        &mut self,
        vrs: &[u32],
        want: VarType,
        mut out: impl FnMut(usize, f64),
    ) -> Fmi2Status {
        for &vr in vrs {
            if let Err(s) = self.lookup(vr, want) {
                return s;
            }
        }
        if self.state == State::InitializationMode && self.init_dirty {
            // outputs during initialization are computed from the current
            // parameters and inputs (FMI 2.0 condition 2)
            let s = self.initialize_plant();
            if s != FMI2_OK {
                return s;
            }
        }
        for (k, &vr) in vrs.iter().enumerate() {
            out(k, self.values[vr as usize]);
        }
        FMI2_OK
    }

    /// Why `v` may not be set in the current state, if it may not
    /// (FMI 2.0 §4.2.4 conditions 1, 3, 6; inputs leniently also in Instantiated).
    fn may_not_set(&self, v: &Variable) -> Option<String> {
        let input = v.causality == Causality::Input;
        let non_constant = v.variability != Variability::Constant;
        let init = v.effective_initial();
        let (ok, rule) = match self.state {
            State::Instantiated => (
                input || (non_constant && matches!(init, Some(Initial::Exact | Initial::Approx))),
                "an input, or a non-constant variable with initial exact or approx",
            ),
            State::InitializationMode => (
                input || (non_constant && init == Some(Initial::Exact)),
                "an input, or a non-constant variable with initial exact",
            ),
            State::StepComplete => (
                input
                    || (v.causality == Causality::Parameter
                        && v.variability == Variability::Tunable),
                "an input or a tunable parameter",
            ),
            _ => (false, "nothing may be set"),
        };
        (!ok).then(|| {
            format!(
                "variable {} ({:?}, {:?}) may not be set in state {}: expected {rule}",
                v.name,
                v.causality,
                v.variability,
                self.state.name()
            )
        })
    }

    /// Why `x` is not a valid value of variable `i`, if it is not: a Real
    /// must be finite, an enumeration an item, and a parameter or input must
    /// pass the plant's own check ([`PlantModel::check_value`], e.g. maxStep
    /// > 0). The one rule for `fmi2Set*` and deserialised states.
    fn bad_value(&self, i: usize, x: f64) -> Option<String> {
        let v = &self.desc.variables[i];
        let kind_problem = match &v.kind {
            Kind::Real if !x.is_finite() => Some(format!("{} must be finite but was {x}", v.name)),
            Kind::Enumeration(t) => {
                let n = self
                    .desc
                    .enumerations
                    .iter()
                    .find(|e| &e.name == t)
                    .map_or(0, |e| e.items.len());
                (!(x >= 1.0 && x <= n as f64 && x.fract() == 0.0))
                    .then(|| format!("{} must be an item of {t} (1..={n}) but was {x}", v.name))
            }
            Kind::Integer if !(x.fract() == 0.0 && x.abs() <= i32::MAX as f64) => {
                Some(format!("{} must be an Integer but was {x}", v.name))
            }
            Kind::Boolean if !(x == 0.0 || x == 1.0) => {
                Some(format!("{} must be a Boolean (0 or 1) but was {x}", v.name))
            }
            _ => None,
        };
        if kind_problem.is_some() {
            return kind_problem;
        }
        if matches!(v.causality, Causality::Parameter | Causality::Input) {
            if let Err(m) = self.model.check_value(i, x) {
                return Some(format!("{} = {x} refused: {m}", v.name));
            }
        }
        // the declared min/max (after the plant's own check, whose message
        // is more specific)
        out_of_range(v, x)
    }

    /// Write `vrs` of type `want` from `value(k)`: all-or-nothing (every
    /// reference, permission and value is checked before anything is stored).
    pub fn set(&mut self, vrs: &[u32], want: VarType, value: impl Fn(usize) -> f64) -> Fmi2Status {
        for (k, &vr) in vrs.iter().enumerate() {
            let i = match self.lookup(vr, want) {
                Ok(i) => i,
                Err(s) => return s,
            };
            let v = &self.desc.variables[i];
            if let Some(msg) = self.may_not_set(v) {
                return self.error(msg);
            }
            if let Some(msg) = self.bad_value(i, value(k)) {
                return self.error(msg);
            }
        }
        for (k, &vr) in vrs.iter().enumerate() {
            self.values[vr as usize] = value(k);
        }
        if matches!(self.state, State::Instantiated | State::InitializationMode) {
            self.init_dirty = true;
        }
        FMI2_OK
    }

    /// Integrate from `tc` to `tc + hc` (see the module doc for statuses).
    /// Allocation-free apart from the plant and enabled logging.
    pub fn do_step(&mut self, tc: f64, hc: f64) -> Fmi2Status {
        if !tc.is_finite() {
            return self.error(format!(
                "expected a finite currentCommunicationPoint but was {tc}"
            ));
        }
        if !(hc.is_finite() && hc > 0.0) {
            return self.error(format!("expected communicationStepSize > 0 but was {hc}"));
        }
        let tol = 1e-9 * self.time.abs().max(1.0);
        if (tc - self.time).abs() > tol {
            let t = self.time;
            return self.error(format!(
                "expected currentCommunicationPoint = {t} but was {tc}"
            ));
        }
        let t_end = tc + hc;
        if let Some(stop) = self.stop_time {
            if t_end > stop + 1e-9 * stop.abs().max(1.0) {
                return self.error(format!(
                    "expected the step to end at or before stopTime = {stop} but it ends at {t_end}"
                ));
            }
        }
        if t_end == tc {
            // a legal step too short to move t in floating point: nothing
            // to integrate (the inputs are taken up by the next step)
            return FMI2_OK;
        }
        self.before.copy_from_slice(&self.values);
        let mut sink = SolverSink(&self.log);
        let result = self.plant.do_step(tc, hc, &mut self.values, &mut sink);
        let result = match result {
            Ok(()) => match self.first_non_finite() {
                // the safety net: never a non-finite output with fmi2OK
                Some((i, x)) => Err(StepError::Diverged {
                    time: tc,
                    message: format!(
                        "{} = {x} at t = {t_end} s is not finite",
                        self.desc.variables[i].name
                    ),
                }),
                None => Ok(()),
            },
            Err(e) => Err(e),
        };
        match result {
            Ok(()) => {
                self.time = t_end;
                self.last_successful_time = t_end;
                FMI2_OK
            }
            Err(StepError::Input(m)) => self.error(format!("the plant rejected its inputs: {m}")),
            Err(StepError::Diverged { time, message }) => {
                // non-finite outputs left by the plant: back to tc's; a
                // plant time within the communication-point tolerance of tc
                // is tc (the plant accumulates its own sub-step times)
                let time = if self.first_non_finite().is_some() || (time - tc).abs() <= tol {
                    tc
                } else {
                    time
                };
                self.terminated = true;
                self.last_successful_time = time;
                self.state = State::StepFailed;
                if time == tc {
                    // back at the communication point: the outputs there
                    // are exactly those returned there (not the rolled-back
                    // state combined with the rejected step's inputs)
                    for &i in &self.computed {
                        self.values[i] = self.before[i];
                    }
                }
                self.discard(format!(
                    "the plant diverged: {message}; last good time {time} s, simulation terminated"
                ))
            }
        }
    }

    /// The first output or local (Real) that is not finite, with its value.
    fn first_non_finite(&self) -> Option<(usize, f64)> {
        self.computed
            .iter()
            .map(|&i| (i, self.values[i]))
            .find(|(_, x)| !x.is_finite())
    }

    pub fn real_status(&mut self, kind: i32, value: &mut f64) -> Fmi2Status {
        match kind {
            FMI2_LAST_SUCCESSFUL_TIME => {
                *value = self.last_successful_time;
                FMI2_OK
            }
            FMI2_DO_STEP_STATUS | FMI2_PENDING_STATUS | FMI2_TERMINATED => self.discard(format!(
                "status kind {kind} is not a Real status (only fmi2LastSuccessfulTime = 2)"
            )),
            _ => self.bad_kind(kind),
        }
    }

    pub fn boolean_status(&mut self, kind: i32, value: &mut Fmi2Boolean) -> Fmi2Status {
        match kind {
            FMI2_TERMINATED => {
                *value = if self.terminated {
                    FMI2_TRUE
                } else {
                    FMI2_FALSE
                };
                FMI2_OK
            }
            FMI2_DO_STEP_STATUS | FMI2_PENDING_STATUS | FMI2_LAST_SUCCESSFUL_TIME => self.discard(
                format!("status kind {kind} is not a Boolean status (only fmi2Terminated = 3)"),
            ),
            _ => self.bad_kind(kind),
        }
    }

    /// The status functions with nothing to report.
    pub fn no_status(&mut self, kind: i32, what: &str) -> Fmi2Status {
        if !(FMI2_DO_STEP_STATUS..=FMI2_TERMINATED).contains(&kind) {
            return self.bad_kind(kind);
        }
        self.discard(format!(
            "no {what} status is available for kind {kind} (fmi2DoStep never returns fmi2Pending)"
        ))
    }

    fn bad_kind(&mut self, kind: i32) -> Fmi2Status {
        self.error(format!("expected an fmi2StatusKind 0..3 but was {kind}"))
    }

    pub fn unsupported(&mut self, why: &str) -> Fmi2Status {
        self.error(format!("not supported: {why}"))
    }

    // ---- FMU states ----

    fn snapshot(&mut self) -> Snapshot {
        self.scratch.clear();
        self.plant.save_state(&mut self.scratch);
        Snapshot {
            state: self.state,
            terminated: self.terminated,
            time: self.time,
            start_time: self.start_time,
            stop_time: self.stop_time,
            last_successful_time: self.last_successful_time,
            values: self.values.clone(),
            plant: self.scratch.clone(),
        }
    }

    fn slot_of(&self, p: Fmi2FmuState) -> Option<usize> {
        if p.is_null() {
            return None;
        }
        self.snapshots.iter().position(|s| {
            s.as_deref()
                .is_some_and(|b| std::ptr::eq(b, p as *const Snapshot))
        })
    }

    fn store(&mut self, s: Snapshot) -> Fmi2FmuState {
        let b = Box::new(s);
        let p = &*b as *const Snapshot as *mut c_void;
        match self.snapshots.iter().position(Option::is_none) {
            Some(i) => self.snapshots[i] = Some(b),
            None => self.snapshots.push(Some(b)),
        }
        p
    }

    fn unknown_state(&mut self, p: Fmi2FmuState) -> Fmi2Status {
        self.error(format!(
            "expected an FMU state of this instance but {p:?} is not one (freed, foreign or never created)"
        ))
    }

    /// `*slot`: overwrite the state it points to if it is ours (same
    /// address), else create a new one and write its address.
    pub fn get_fmu_state(&mut self, slot: &mut Fmi2FmuState) -> Fmi2Status {
        let snap = self.snapshot();
        match self.slot_of(*slot) {
            Some(i) => {
                if let Some(b) = self.snapshots[i].as_mut() {
                    **b = snap;
                }
            }
            None => *slot = self.store(snap),
        }
        FMI2_OK
    }

    pub fn set_fmu_state(&mut self, p: Fmi2FmuState) -> Fmi2Status {
        let Some(snap) = self.slot_of(p).and_then(|i| self.snapshots[i].as_deref()) else {
            return self.unknown_state(p);
        };
        if let Err(e) = self.plant.restore_state(&snap.plant) {
            return self.error(format!("the plant could not restore the state: {e}"));
        }
        self.values.copy_from_slice(&snap.values);
        self.state = snap.state;
        self.terminated = snap.terminated;
        self.time = snap.time;
        self.start_time = snap.start_time;
        self.stop_time = snap.stop_time;
        self.last_successful_time = snap.last_successful_time;
        self.init_dirty = true;
        FMI2_OK
    }

    pub fn free_fmu_state(&mut self, slot: &mut Fmi2FmuState) -> Fmi2Status {
        if slot.is_null() {
            return FMI2_OK;
        }
        match self.slot_of(*slot) {
            Some(i) => {
                self.snapshots[i] = None;
                *slot = std::ptr::null_mut();
                FMI2_OK
            }
            None => {
                let p = *slot;
                self.unknown_state(p)
            }
        }
    }

    pub fn serialized_size(&mut self, p: Fmi2FmuState, size: &mut usize) -> Fmi2Status {
        match self.slot_of(p).and_then(|i| self.snapshots[i].as_deref()) {
            Some(s) => {
                *size = s.serialized_size(&self.guid);
                FMI2_OK
            }
            None => self.unknown_state(p),
        }
    }

    pub fn serialize(&mut self, p: Fmi2FmuState, buf: &mut [u8]) -> Fmi2Status {
        let Some(s) = self.slot_of(p).and_then(|i| self.snapshots[i].as_deref()) else {
            return self.unknown_state(p);
        };
        let need = s.serialized_size(&self.guid);
        if buf.len() < need {
            let have = buf.len();
            return self.error(format!(
                "expected a buffer of {need} bytes (fmi2SerializedFMUstateSize) but was {have}"
            ));
        }
        let mut out = Vec::with_capacity(need);
        s.serialize(&self.guid, &mut out);
        buf[..need].copy_from_slice(&out);
        FMI2_OK
    }

    pub fn deserialize(&mut self, bytes: &[u8], slot: &mut Fmi2FmuState) -> Fmi2Status {
        let checked = Snapshot::deserialize(bytes, &self.guid, self.values.len())
            .and_then(|s| self.check_snapshot(&s).map(|()| s));
        match checked {
            Ok(s) => {
                *slot = self.store(s);
                FMI2_OK
            }
            Err(e) => self.error(e),
        }
    }

    /// A deserialised state gets the checks of the values it carries where
    /// they are set: a state code this FMU produces ([`Func::GetFmuState`]'s
    /// states, never Fatal, StepInProgress or StepCanceled), finite times with
    /// start ≤ time and start ≤ stop, every parameter and input as in
    /// `fmi2Set*` ([`Instance::bad_value`]), finite outputs and locals, and a
    /// finite plant state (the plant checks its structure itself when the
    /// state is set).
    fn check_snapshot(&self, s: &Snapshot) -> Result<(), String> {
        let produced = Func::GetFmuState.is_allowed_in(s.state)
            && !matches!(s.state, State::StepCanceled | State::StepInProgress);
        if !produced {
            return Err(format!(
                "the state records the FMI state {}, which this FMU never saves",
                s.state.name()
            ));
        }
        let times = [
            ("time", s.time),
            ("startTime", s.start_time),
            ("lastSuccessfulTime", s.last_successful_time),
            ("stopTime", s.stop_time.unwrap_or(s.start_time)),
        ];
        if let Some((name, x)) = times.iter().find(|(_, x)| !x.is_finite()) {
            return Err(format!("the state's {name} = {x} is not finite"));
        }
        if !(s.time >= s.start_time && s.stop_time.is_none_or(|st| st >= s.start_time)) {
            return Err(format!(
                "the state's times are inconsistent: startTime = {}, time = {}, stopTime = {:?}",
                s.start_time, s.time, s.stop_time
            ));
        }
        for (i, &x) in s.values.iter().enumerate() {
            let v = &self.desc.variables[i];
            let problem = if matches!(v.causality, Causality::Parameter | Causality::Input) {
                self.bad_value(i, x)
            } else {
                (!x.is_finite()).then(|| format!("{} = {x} is not finite", v.name))
            };
            if let Some(m) = problem {
                return Err(format!("in the state: {m}"));
            }
        }
        if let Some(k) = s.plant.iter().position(|x| !x.is_finite()) {
            return Err(format!(
                "the plant state holds a non-finite value ({} at position {k})",
                s.plant[k]
            ));
        }
        Ok(())
    }
}
