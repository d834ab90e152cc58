//! The planar flexible multibody engine (SPACAR-style).
//!
//! Pipeline stages, each reading the immutable [`model::Mechanism`] and
//! writing data: [`element`] (deformations and derivatives), kinematics
//! (x = F(q, e_p), DF, D²F), dynamics (residual, tangent, stresses), the
//! generalised-α integrator, statics and modes.

pub mod dense;
pub mod dynamics;
pub mod element;
pub mod integrate;
pub mod kinematics;
pub mod model;
pub mod modes;
pub mod output;
pub mod scalar;
pub mod scene;
pub mod spatial;
pub mod statics;
pub mod trajectory;
