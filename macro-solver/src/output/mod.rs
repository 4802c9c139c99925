//! Run outputs: run directory, log, VTK time series, CSV profiles, figures.

pub mod figures;
pub mod log;
pub mod plot;
pub mod profiles;
pub mod si;
pub mod units;
pub mod vtk;
