//! Run outputs: run directory, log, VTK time series, CSV profiles, summary.

pub mod log;
pub mod profiles;
pub mod summary;
pub mod vtk;
