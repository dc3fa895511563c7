//! One module per command, each owning its arguments and its `run`.

pub mod bench;
pub mod calibrate;
pub mod certs;
pub mod crlb;
pub mod demo;
pub mod eval;
pub mod launch;
pub mod rogue;
pub mod router;
pub mod selfloc;
pub mod sim;
pub mod solve;
pub mod track;
pub mod watch;
