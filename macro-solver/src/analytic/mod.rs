//! Analytic solutions the solver is checked against (SPEC §6 rungs 1 and 2).

pub mod waters_king;

pub use waters_king::Startup;
