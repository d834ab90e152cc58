//! The planar flexible multibody engine (SPACAR-style), to be written.
