//! The articulated model, losses, optimisation stages, export and evaluation of ARTIC3D — not yet implemented (see the project issues).
#![deny(missing_docs)]
