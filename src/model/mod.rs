//! What is measured: the interchange records (SPEC), frames and rotations, the fused network of
//! edges the solvers work on, and the robust kernels that weigh its residuals.

pub mod format;
pub mod geometry;
pub mod network;
pub mod robust;
pub mod rules;
