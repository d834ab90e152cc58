//! flexplant: plant models of flexible manipulators, delivered as FMI 2.0
//! co-simulation FMUs.
//!
//! - [`scene`]: the TOML scene and its errors;
//! - [`plant`]: the one interface every fidelity implements;
//! - [`mechanism`]: the mechanism FMU plant (`kind = "mechanism"`), every
//!   fidelity behind one variable table;
//! - [`ltv`]: the tabulated linear time-varying plant (`kind = "ltv"`);
//! - [`integrator`]: generalised-α for M q̈ + C q̇ + K q = f;
//! - [`fmi`]: the FMI 2.0 C ABI, a thin gate over [`plant`];
//! - [`cli`]: the `flexplant` command line;
//! - [`control`]: the discrete decoupled PID the examples close the loop with;
//! - [`freq`]: frozen-time frequency responses, margins, the sampled closed loop;
//! - [`mat`]: a MATLAB level 5 MAT-file writer (the linearisation export).

pub mod ami;
pub mod cli;
pub mod control;
pub mod cputime;
pub mod engine;
pub mod fmi;
pub mod freq;
pub mod integrator;
pub mod ltv;
pub mod mat;
pub mod mechanism;
pub mod npz;
pub mod parallel;
pub mod perturbation;
pub mod plant;
pub mod scene;
