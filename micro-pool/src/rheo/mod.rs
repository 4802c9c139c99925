//! Bulk rheology drivers (SPEC §4): homogeneous flow of independent slip-link ensembles,
//! run in-process through the same [`MicroModel`](crate::MicroModel) code as a coupled run.

pub mod equilibrium;
pub mod stats;
