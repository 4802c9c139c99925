//! The macro scale: 2D weakly compressible SPH for channel flows of polymer melts
//! (SPEC §2), coupled to micro models through [`coupling::Coupling`].
#![warn(missing_docs)]

pub mod bench_coupling;
pub mod coupling;
pub mod services;
