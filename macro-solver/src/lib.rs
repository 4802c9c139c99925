//! The macro scale: 2D weakly compressible SPH for channel flows of polymer melts
//! (SPEC §2), coupled to micro models through [`coupling::Coupling`].
#![warn(missing_docs)]

pub mod analysis;
pub mod analytic;
pub mod bench;
pub mod bench_coupling;
pub mod checkpoint;
pub mod cli_bench_micro;
pub mod cli_rheo;
pub mod config;
pub mod control;
pub mod coupling;
pub mod figures;
pub mod geometry;
pub mod nprofile;
pub mod output;
pub mod pareto;
pub mod plot;
pub mod project;
pub mod report;
pub mod run;
pub mod services;
pub mod signals;
pub mod solver;
pub mod sph;
pub mod stability;
pub mod status;
pub mod study;
