//! The planar flexible multibody engine (SPACAR-style).
//!
//! Pipeline stages, each reading the immutable [`model::Mechanism`] and
//! writing data: [`element`] (deformations and derivatives), kinematics
//! (x = F(q, e_p), DF, D²F), dynamics (residual, tangent, stresses), the
//! generalised-α integrator, statics and modes.

pub mod element;
pub mod model;
pub mod scalar;
pub mod scene;
pub mod trajectory;
