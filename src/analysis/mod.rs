//! What a map is worth: its errors against the truth, the Cramér–Rao bound of the measurements,
//! and the rigidity of the measurement graph.

pub mod crlb;
pub mod eval;
pub mod rigidity;
