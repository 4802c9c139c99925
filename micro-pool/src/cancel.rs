//! A process-wide request to abandon a long model build (slip-link equilibration): the
//! worker's watch sets it when its macro is gone or a termination signal came, the
//! equilibration loops see it and return at once (their result is then discarded), and
//! the worker ends through its normal path, releasing its iceoryx2 node and the dead
//! macro's resources instead of leaving them to the next run.

use std::sync::atomic::{AtomicBool, Ordering};

static REQUESTED: AtomicBool = AtomicBool::new(false);

/// Ask the running build to stop.
pub fn request() {
    REQUESTED.store(true, Ordering::Relaxed);
}

/// Whether a stop was asked for.
pub fn requested() -> bool {
    REQUESTED.load(Ordering::Relaxed)
}
