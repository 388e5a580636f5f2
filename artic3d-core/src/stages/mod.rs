//! The staged optimisation of spec §9 as data: a stage is a table ([`StageConfig`]: variables,
//! iterations, learning rate, mesh level, σ schedule, loss terms with weights) and one runner,
//! [`run_stage`], runs every table — the joint stages G…A, the instance stages I1…I3 and the
//! initial pose search — on a [`Subject`]. A loss term is a named unit ([`Loss`]) that
//! evaluates on one iteration's [`Step`].
//!
//! [`StageConfig`]: crate::StageConfig
//! [`Loss`]: crate::Loss

pub(crate) mod consensus;
mod instance;
mod report;
mod revisit;
mod runner;
pub(crate) mod search;
pub(crate) mod step;
mod subject;
mod terms;

pub use instance::refine_instance;
pub use report::{Hooks, Progress, StageReport};
pub(crate) use revisit::revisit_poses;
pub use runner::{recentre_rest_pose, run_stage};
pub use step::Step;
pub use subject::{InstanceDetail, RunContext, Subject};
