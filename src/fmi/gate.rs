//! The FMI 2.0 co-simulation state machine as data: the states as bit flags,
//! one allowed-state mask per function (one table, transcribed from the
//! standard's §4.2.4 table, see fmi2-cs-notes.md §1.6), and the status
//! escalation rule.

/// States of a co-simulation slave (FMI 2.0 §4.2.4).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum State {
    StartAndEnd,
    Instantiated,
    InitializationMode,
    StepComplete,
    StepInProgress,
    StepFailed,
    StepCanceled,
    Terminated,
    Error,
    Fatal,
}

impl State {
    pub const ALL: [State; 10] = [
        State::StartAndEnd,
        State::Instantiated,
        State::InitializationMode,
        State::StepComplete,
        State::StepInProgress,
        State::StepFailed,
        State::StepCanceled,
        State::Terminated,
        State::Error,
        State::Fatal,
    ];

    pub const fn bit(self) -> u32 {
        1 << self as u32
    }

    pub fn name(self) -> &'static str {
        match self {
            State::StartAndEnd => "StartAndEnd",
            State::Instantiated => "Instantiated",
            State::InitializationMode => "InitializationMode",
            State::StepComplete => "StepComplete",
            State::StepInProgress => "StepInProgress",
            State::StepFailed => "StepFailed",
            State::StepCanceled => "StepCanceled",
            State::Terminated => "Terminated",
            State::Error => "Error",
            State::Fatal => "Fatal",
        }
    }

    /// Stable code for serialised states.
    pub fn code(self) -> u8 {
        self as u8
    }

    pub fn from_code(code: u8) -> Option<State> {
        State::ALL.get(code as usize).copied()
    }
}

const SE: u32 = State::StartAndEnd.bit();
const INST: u32 = State::Instantiated.bit();
const INIT: u32 = State::InitializationMode.bit();
const CMPL: u32 = State::StepComplete.bit();
const PROG: u32 = State::StepInProgress.bit();
const FAIL: u32 = State::StepFailed.bit();
const CANC: u32 = State::StepCanceled.bit();
const TERM: u32 = State::Terminated.bit();
const ERR: u32 = State::Error.bit();
const FATAL: u32 = State::Fatal.bit();

/// Every exported function that takes an instance (plus the two that do not).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Func {
    GetTypesPlatform,
    GetVersion,
    SetDebugLogging,
    Instantiate,
    FreeInstance,
    SetupExperiment,
    EnterInitializationMode,
    ExitInitializationMode,
    Terminate,
    Reset,
    GetReal,
    GetInteger,
    GetBoolean,
    GetString,
    SetReal,
    SetInteger,
    SetBoolean,
    SetString,
    GetFmuState,
    SetFmuState,
    FreeFmuState,
    SerializedFmuStateSize,
    SerializeFmuState,
    DeSerializeFmuState,
    GetDirectionalDerivative,
    SetRealInputDerivatives,
    GetRealOutputDerivatives,
    DoStep,
    CancelStep,
    GetStatus,
    GetRealStatus,
    GetIntegerStatus,
    GetBooleanStatus,
    GetStringStatus,
}

/// (C name, allowed states) per [`Func`], in declaration order.
///
/// Deviations from the standard's table, all lenient and documented:
/// - `SetReal/Integer/Boolean` are allowed in Instantiated for inputs too
///   (fmpy PR #491, fmuChecker); the per-variable rule is in `instance.rs`.
/// - `FreeInstance` is also allowed in Fatal (to release memory; nothing else is).
const TABLE: [(&str, u32); 34] = [
    (
        "fmi2GetTypesPlatform",
        SE | INST | INIT | CMPL | PROG | FAIL | CANC | TERM | ERR,
    ),
    (
        "fmi2GetVersion",
        SE | INST | INIT | CMPL | PROG | FAIL | CANC | TERM | ERR,
    ),
    (
        "fmi2SetDebugLogging",
        INST | INIT | CMPL | PROG | FAIL | CANC | TERM | ERR,
    ),
    ("fmi2Instantiate", SE),
    (
        "fmi2FreeInstance",
        INST | INIT | CMPL | FAIL | CANC | TERM | ERR | FATAL,
    ),
    ("fmi2SetupExperiment", INST),
    ("fmi2EnterInitializationMode", INST),
    ("fmi2ExitInitializationMode", INIT),
    ("fmi2Terminate", CMPL | FAIL),
    ("fmi2Reset", INST | INIT | CMPL | FAIL | CANC | TERM | ERR),
    ("fmi2GetReal", INIT | CMPL | FAIL | CANC | TERM | ERR),
    ("fmi2GetInteger", INIT | CMPL | FAIL | CANC | TERM | ERR),
    ("fmi2GetBoolean", INIT | CMPL | FAIL | CANC | TERM | ERR),
    ("fmi2GetString", INIT | CMPL | FAIL | CANC | TERM | ERR),
    ("fmi2SetReal", INST | INIT | CMPL),
    ("fmi2SetInteger", INST | INIT | CMPL),
    ("fmi2SetBoolean", INST | INIT | CMPL),
    ("fmi2SetString", INST | INIT | CMPL),
    (
        "fmi2GetFMUstate",
        INST | INIT | CMPL | FAIL | CANC | TERM | ERR,
    ),
    (
        "fmi2SetFMUstate",
        INST | INIT | CMPL | FAIL | CANC | TERM | ERR,
    ),
    (
        "fmi2FreeFMUstate",
        INST | INIT | CMPL | FAIL | CANC | TERM | ERR,
    ),
    (
        "fmi2SerializedFMUstateSize",
        INST | INIT | CMPL | FAIL | CANC | TERM | ERR,
    ),
    (
        "fmi2SerializeFMUstate",
        INST | INIT | CMPL | FAIL | CANC | TERM | ERR,
    ),
    (
        "fmi2DeSerializeFMUstate",
        INST | INIT | CMPL | FAIL | CANC | TERM | ERR,
    ),
    (
        "fmi2GetDirectionalDerivative",
        INIT | CMPL | FAIL | CANC | TERM | ERR,
    ),
    ("fmi2SetRealInputDerivatives", INST | INIT | CMPL),
    (
        "fmi2GetRealOutputDerivatives",
        CMPL | FAIL | CANC | TERM | ERR,
    ),
    ("fmi2DoStep", CMPL),
    ("fmi2CancelStep", PROG),
    ("fmi2GetStatus", CMPL | PROG | FAIL | TERM),
    ("fmi2GetRealStatus", CMPL | PROG | FAIL | TERM),
    ("fmi2GetIntegerStatus", CMPL | PROG | FAIL | TERM),
    ("fmi2GetBooleanStatus", CMPL | PROG | FAIL | TERM),
    ("fmi2GetStringStatus", CMPL | PROG | FAIL | TERM),
];

impl Func {
    /// The exported C name, e.g. `fmi2DoStep`.
    pub fn name(self) -> &'static str {
        TABLE[self as usize].0
    }

    /// Bit mask of the states in which the function may be called.
    pub fn allowed(self) -> u32 {
        TABLE[self as usize].1
    }

    pub fn is_allowed_in(self, s: State) -> bool {
        self.allowed() & s.bit() != 0
    }

    /// "StepComplete, StepFailed" for messages.
    pub fn allowed_names(self) -> String {
        let names: Vec<&str> = State::ALL
            .iter()
            .filter(|s| self.is_allowed_in(**s))
            .map(|s| s.name())
            .collect();
        names.join(", ")
    }
}

/// The state after a function returned `status` in state `s` (the one
/// escalation path): fmi2Error -> Error, fmi2Fatal -> Fatal, else unchanged.
pub fn escalate(s: State, status: super::abi::Fmi2Status) -> State {
    use super::abi::{FMI2_ERROR, FMI2_FATAL};
    match status {
        FMI2_FATAL => State::Fatal,
        FMI2_ERROR if s != State::Fatal => State::Error,
        _ => s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_names_match_enum_order() {
        // spot-check: the table is indexed by the enum discriminant
        assert_eq!(Func::DoStep.name(), "fmi2DoStep");
        assert_eq!(Func::GetStringStatus.name(), "fmi2GetStringStatus");
        assert_eq!(Func::DeSerializeFmuState.name(), "fmi2DeSerializeFMUstate");
        assert_eq!(Func::SetString.name(), "fmi2SetString");
        let mut names: Vec<&str> = TABLE.iter().map(|t| t.0).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), 34);
    }

    #[test]
    fn do_step_only_in_step_complete_and_nothing_but_free_in_fatal() {
        assert_eq!(Func::DoStep.allowed_names(), "StepComplete");
        for (name, mask) in TABLE {
            if name != "fmi2FreeInstance" {
                assert_eq!(mask & FATAL, 0, "{name} allowed in Fatal");
            }
        }
    }

    #[test]
    fn error_escalates_and_fatal_is_final() {
        use crate::fmi::abi::*;
        assert_eq!(escalate(State::StepComplete, FMI2_ERROR), State::Error);
        assert_eq!(escalate(State::StepComplete, FMI2_FATAL), State::Fatal);
        assert_eq!(escalate(State::Fatal, FMI2_ERROR), State::Fatal);
        assert_eq!(
            escalate(State::StepComplete, FMI2_DISCARD),
            State::StepComplete
        );
    }
}
