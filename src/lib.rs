//! swarmloc — localization of UWB swarms from peer-to-peer ranges and angles of arrival.
//!
//! Data flow: [`model`] (interchange records, frames, the fused network and its angle filter)
//! → [`solve`] (orientation from reciprocal angles, start, joint refinement; the range-only
//! baseline) → poses, scored by [`analysis`] against [`sim`] truth and bounded by its
//! Cramér–Rao bound. [`rounds`] measures in rounds (edge selection, angle filtering, rigidity);
//! [`selfloc`] localises anchors from their own ranging, [`tracking`] follows a tag. The
//! runtime's processes speak [`protocol`] over a [`transport`]. The math modules are pure: no
//! files ([`io`] is the one place for them), clocks or network.

// Numeric kernels index several parallel arrays by node; iterator chains would hide that.
#![allow(clippy::needless_range_loop)]

pub mod analysis;
pub mod io;
pub mod model;
pub mod protocol;
pub mod rounds;
pub mod selfloc;
pub mod sim;
pub mod solve;
pub mod sparse;
pub mod tracking;
pub mod transport;
