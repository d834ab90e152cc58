//! Time integrators (to be written).
