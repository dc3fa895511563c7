//! What the runtime's processes say to each other: the key expressions ([`keys`]), the wire
//! messages in files named by who sends them to whom ([`agent_to_leader`], [`leader_to_agent`],
//! [`leader_to_leader`], [`poses`]), their encoding ([`wire`]: versioned bincode, checked on
//! receipt by [`validate`]), conversions to and from the interchange records ([`convert`]), and membership
//! ([`Liveliness`]).

pub mod agent_to_leader;
pub mod convert;
pub mod keys;
pub mod leader_to_agent;
pub mod leader_to_leader;
pub mod poses;
pub mod term;
pub mod validate;
pub mod wire;

/// A liveliness change seen by a process: a leader candidate or an agent's node came or went.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Liveliness {
    pub role: keys::Role,
    pub id: String,
    pub alive: bool,
}
