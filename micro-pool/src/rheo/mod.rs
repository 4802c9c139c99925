//! Bulk rheology drivers (SPEC §4): homogeneous flow of independent slip-link ensembles,
//! run in-process through the same [`MicroModel`](crate::MicroModel) code as a coupled run.

pub mod bulk;
pub mod correlator;
pub mod elongation;
pub mod equilibrium;
pub mod lve;
pub mod maxwell;
pub mod rp_fit;
pub mod shear;
pub mod stats;
