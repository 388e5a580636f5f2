//! The skeleton type, its JSON form and its discovery from a reference mask — not yet implemented (see the project issues).
#![deny(missing_docs)]
