//! Logging through the importer's `fmi2CallbackLogger`, filtered by the
//! declared `<LogCategories>`.
//!
//! Contract: the reason of every fmi2Discard, fmi2Error and fmi2Fatal is
//! always passed to the logger (categories `logStatusDiscard`,
//! `logStatusError`, `logStatusFatal`), whatever `loggingOn` and
//! `fmi2SetDebugLogging` say (the standard allows it; an importer with
//! logging off, fmpy's default, would otherwise see a truncated run without
//! a word). Only the debug categories (`logStatusWarning`, `logSolver`,
//! `logCalls`) depend on `loggingOn` and the enabled categories.

use super::abi::*;
use crate::plant::SolverLog;
use std::ffi::{c_void, CStr, CString};

/// The declared log categories, in `<LogCategories>` order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Category {
    StatusWarning,
    StatusDiscard,
    StatusError,
    StatusFatal,
    Solver,
    Calls,
    All,
}

/// (name, description) of every category, indexed by [`Category`].
pub const LOG_CATEGORIES: [(&str, &str); 7] = [
    ("logStatusWarning", "Messages returned with fmi2Warning"),
    (
        "logStatusDiscard",
        "Messages returned with fmi2Discard (e.g. a diverged step; always logged)",
    ),
    (
        "logStatusError",
        "Messages returned with fmi2Error (always logged)",
    ),
    (
        "logStatusFatal",
        "Messages returned with fmi2Fatal (always logged)",
    ),
    ("logSolver", "Messages of the plant's integrator"),
    ("logCalls", "Every FMI function call (for debugging)"),
    ("logAll", "All of the above"),
];

const C_NAMES: [&CStr; 7] = [
    c"logStatusWarning",
    c"logStatusDiscard",
    c"logStatusError",
    c"logStatusFatal",
    c"logSolver",
    c"logCalls",
    c"logAll",
];

const ALL_CATEGORIES: u32 = (1 << LOG_CATEGORIES.len()) - 1;

impl Category {
    pub const ALL: [Category; 7] = [
        Category::StatusWarning,
        Category::StatusDiscard,
        Category::StatusError,
        Category::StatusFatal,
        Category::Solver,
        Category::Calls,
        Category::All,
    ];

    pub fn from_name(name: &str) -> Option<Category> {
        LOG_CATEGORIES
            .iter()
            .position(|c| c.0 == name)
            .map(|i| Category::ALL[i])
    }

    fn bit(self) -> u32 {
        1 << self as u32
    }
}

/// The logger of one instance: callback, environment, the copied instance
/// name, and the enabled categories.
pub struct Log {
    callback: Option<Fmi2CallbackLogger>,
    env: *mut c_void,
    name: CString,
    enabled: u32,
}

impl Log {
    pub fn new(
        callback: Option<Fmi2CallbackLogger>,
        env: *mut c_void,
        name: &str,
        logging_on: bool,
    ) -> Log {
        Log {
            callback,
            env,
            name: c_string(name),
            enabled: if logging_on { ALL_CATEGORIES } else { 0 },
        }
    }

    /// Whether a message of `cat` is passed on; discards, errors and fatals
    /// always are.
    pub fn wants(&self, cat: Category) -> bool {
        matches!(
            cat,
            Category::StatusDiscard | Category::StatusError | Category::StatusFatal
        ) || self.enabled & (cat.bit() | Category::All.bit()) != 0
    }

    /// Enable or disable categories (`None`: all of them).
    pub fn set_enabled(&mut self, cats: Option<&[Category]>, on: bool) {
        let mask = match cats {
            None => ALL_CATEGORIES,
            Some(list) => list.iter().fold(0, |m, c| {
                m | if *c == Category::All {
                    ALL_CATEGORIES
                } else {
                    c.bit()
                }
            }),
        };
        if on {
            self.enabled |= mask;
        } else {
            self.enabled &= !mask;
        }
    }

    /// Pass `message` to the importer as format `"%s"` plus the text (so a
    /// `%` in the text is never interpreted). No-op without a callback.
    pub fn emit(&self, status: Fmi2Status, cat: Category, message: &str) {
        if !self.wants(cat) {
            return;
        }
        if let Some(cb) = self.callback {
            let msg = c_string(message);
            // SAFETY: the importer promised a valid logger for the instance's
            // lifetime; all strings are NUL-terminated and outlive the call.
            unsafe {
                cb(
                    self.env,
                    self.name.as_ptr(),
                    status,
                    C_NAMES[cat as usize].as_ptr(),
                    c"%s".as_ptr(),
                    msg.as_ptr(),
                )
            };
        }
    }
}

/// A C string from text (interior NULs replaced by `?`).
pub fn c_string(s: &str) -> CString {
    CString::new(s.replace('\0', "?")).unwrap_or_default()
}

/// The plant's solver log, routed to category `logSolver`.
pub struct SolverSink<'a>(pub &'a Log);

impl SolverLog for SolverSink<'_> {
    fn enabled(&self) -> bool {
        self.0.wants(Category::Solver)
    }
    fn log(&mut self, message: &str) {
        self.0.emit(FMI2_OK, Category::Solver, message);
    }
}
