//! The FMI 2.0 co-simulation C ABI: a thin gate over [`crate::plant`].
//!
//! - [`abi`]: the C types;
//! - [`gate`]: the state machine as one table of allowed-state masks and the
//!   status escalation rule;
//! - `instance`: the instance (values, plant, FMU-state registry) and the
//!   operations;
//! - [`state`]: the serialised FMU-state format;
//! - [`uri`]: `fmuResourceLocation` parsing;
//! - `exports`: the 34 `#[no_mangle]` functions.
//!
//! The layer is generic over `dyn PlantModel` and never knows the plant kind.
//! No global state: everything lives in the `fmi2Component`
//! (`canBeInstantiatedOnlyOncePerProcess=false`).

pub mod abi;
pub mod exports;
pub mod gate;
mod instance;
mod log;
pub mod state;
pub mod uri;

pub use instance::{describe, guid_and_xml, resource_fingerprint, Instance};
pub use log::{Category, Log, LOG_CATEGORIES};

#[cfg(test)]
mod tests;
