//! Every zenoh key expression the runtime uses, in one place.
//!
//! ```text
//! swarmloc/<swarm>/meas/<node>        measurement batches an agent publishes each round
//! swarmloc/<swarm>/meas/host-<node>   ...or, from an agent hosting several nodes, one bundle of
//!                                     all their batches per round (<node>: its first node)
//! swarmloc/<swarm>/meas/<NNNN>/<node> ...once the plan puts a node in subgraph NNNN (its core
//! swarmloc/<swarm>/meas/<NNNN>/host-<node>  or its halo): its batch under that subgraph, once
//!                                     per subgraph it is in, so that each leader subscribes to
//!                                     exactly the subgraphs it serves; the one-chunk keys above
//!                                     carry the nodes no plan names yet (the aggregator's)
//! swarmloc/<swarm>/schedule/<node>    the edges a node is to measure (from its leader)
//! swarmloc/<swarm>/plan               the partition into subgraphs (from the aggregator)
//! swarmloc/<swarm>/subgraph/<NNNN>    a leader's solution of one subgraph
//! swarmloc/<swarm>/poses              the stitched pose table (from the aggregator)
//! swarmloc/<swarm>/pose/<node>        one node's pose (from the aggregator)
//! swarmloc/<swarm>/alive/<role>/<id>  liveliness tokens: role = leader | agent
//! swarmloc/<swarm>/alive/host/<host>/<node>
//!                                     ...and, from an agent that bundles, one per hosted node:
//!                                     the nodes its bundles may carry (with access control,
//!                                     only the nodes its certificate names)
//! ```
//! Subgraph ids are zero-padded so that string order is numeric order. The local
//! shared-memory pose table is the iceoryx2 service `swarmloc/<swarm>/poses/v1`.

use std::fmt;

/// A process role, as it appears in liveliness keys.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Role {
    Leader,
    Agent,
    /// A bundling agent's claim to a node: the id is `<host>/<node>` (see [`Keys::hosted`]).
    Host,
}

impl Role {
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Leader => "leader",
            Role::Agent => "agent",
            Role::Host => "host",
        }
    }
}

/// A name that cannot be one chunk of a key expression.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("'{name}' cannot be used as a {what}: {why} (use letters, digits, '-', '_' or '.')")]
pub struct KeyError {
    pub what: &'static str,
    pub name: String,
    pub why: &'static str,
}

/// Checks that `name` is one valid, literal key chunk.
pub fn check_chunk(what: &'static str, name: &str) -> Result<(), KeyError> {
    let why = if name.is_empty() {
        Some("it is empty")
    } else if name.len() > 128 {
        Some("it is longer than 128 bytes")
    } else if name.starts_with('@') {
        Some("it starts with '@'")
    } else if !name.chars().all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.' | ':')) {
        Some("it contains a character other than letters, digits, '-', '_', '.', ':'")
    } else {
        None
    };
    match why {
        Some(why) => Err(KeyError { what, name: name.into(), why }),
        None => Ok(()),
    }
}

/// Key expressions of one swarm.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Keys {
    root: String,
}

impl Keys {
    pub fn new(swarm: &str) -> Result<Self, KeyError> {
        check_chunk("swarm name", swarm)?;
        Ok(Self { root: format!("swarmloc/{swarm}") })
    }

    pub fn meas(&self, node: &str) -> String {
        format!("{}/meas/{node}", self.root)
    }
    /// The batches of the nodes no plan names yet (one-chunk keys).
    pub fn meas_all(&self) -> String {
        format!("{}/meas/*", self.root)
    }
    /// `sender`'s batches of the nodes subgraph `k` solves (see the table above).
    pub fn meas_part(&self, k: u32, sender: &str) -> String {
        format!("{}/meas/{k:04}/{sender}", self.root)
    }
    /// Every batch subgraph `k` solves.
    pub fn meas_part_all(&self, k: u32) -> String {
        format!("{}/meas/{k:04}/*", self.root)
    }
    /// `sender`'s batches under any subgraph (an access-control rule).
    pub fn meas_part_any(&self, sender: &str) -> String {
        format!("{}/meas/*/{sender}", self.root)
    }
    /// Every measurement key, planned or not.
    pub fn meas_any(&self) -> String {
        format!("{}/meas/**", self.root)
    }
    /// Whether `key` carries measurements.
    pub fn is_meas(&self, key: &str) -> bool {
        key.strip_prefix(self.root.as_str()).is_some_and(|r| r.starts_with("/meas/"))
    }
    pub fn schedule(&self, node: &str) -> String {
        format!("{}/schedule/{node}", self.root)
    }
    pub fn plan(&self) -> String {
        format!("{}/plan", self.root)
    }
    pub fn subgraph(&self, id: u32) -> String {
        format!("{}/subgraph/{id:04}", self.root)
    }
    pub fn subgraph_all(&self) -> String {
        format!("{}/subgraph/*", self.root)
    }
    pub fn poses(&self) -> String {
        format!("{}/poses", self.root)
    }
    pub fn pose(&self, node: &str) -> String {
        format!("{}/pose/{node}", self.root)
    }
    pub fn alive(&self, role: Role, id: &str) -> String {
        format!("{}/alive/{}/{id}", self.root, role.as_str())
    }
    /// The token of a bundling agent `host` for one of its `node`s.
    pub fn hosted(&self, host: &str, node: &str) -> String {
        format!("{}/alive/host/{host}/{node}", self.root)
    }
    pub fn alive_all(&self) -> String {
        format!("{}/alive/**", self.root)
    }

    /// Role and id of a liveliness key of this swarm.
    pub fn parse_alive<'a>(&self, key: &'a str) -> Option<(Role, &'a str)> {
        let rest = key.strip_prefix(self.root.as_str())?.strip_prefix("/alive/")?;
        let (role, id) = rest.split_once('/')?;
        let role = match role {
            "leader" => Role::Leader,
            "agent" => Role::Agent,
            "host" => Role::Host,
            _ => return None,
        };
        let chunks = id.split('/').count();
        (chunks == if role == Role::Host { 2 } else { 1 }).then_some((role, id))
    }

    /// What a key of any swarm carries: the chunk after the swarm (`meas`, `schedule`, `plan`,
    /// `subgraph`, `poses`, `pose`, `alive`); `None` for a key outside `swarmloc/`.
    pub fn topic(key: &str) -> Option<&str> {
        let mut chunks = key.strip_prefix("swarmloc/")?.split('/');
        chunks.next()?;
        chunks.next()
    }

    /// The last chunk of a key (the node or subgraph id).
    pub fn last_chunk(key: &str) -> &str {
        key.rsplit('/').next().unwrap_or(key)
    }

    /// The iceoryx2 service holding this swarm's pose table on the local machine.
    pub fn shm_service(&self) -> String {
        format!("{}/poses/v1", self.root)
    }
}

impl fmt::Display for Keys {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.root)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_valid_and_parse_back() {
        let k = Keys::new("demo").unwrap();
        assert_eq!(k.meas("n07"), "swarmloc/demo/meas/n07");
        assert_eq!(k.subgraph(3), "swarmloc/demo/subgraph/0003");
        assert_eq!(k.meas_part(3, "host-n1"), "swarmloc/demo/meas/0003/host-n1");
        assert!(crate::transport::key_matches(&k.meas_part_all(3), &k.meas_part(3, "n1")));
        assert!(!crate::transport::key_matches(&k.meas_all(), &k.meas_part(3, "n1")));
        assert!(crate::transport::key_matches(&k.meas_any(), &k.meas_part(3, "n1")));
        assert!(k.is_meas(&k.meas_part(3, "n1")) && k.is_meas(&k.meas("n1")) && !k.is_meas(&k.plan()));
        assert_eq!(k.parse_alive(&k.alive(Role::Leader, "l1")), Some((Role::Leader, "l1")));
        assert_eq!(k.parse_alive("swarmloc/other/alive/leader/l1"), None);
        assert_eq!(k.parse_alive(&k.hosted("host-n1", "n2")), Some((Role::Host, "host-n1/n2")));
        assert_eq!(k.parse_alive("swarmloc/demo/alive/leader/l1/x"), None);
        assert_eq!(k.parse_alive("swarmloc/demo/alive/host/host-n1"), None);
        assert_eq!(Keys::topic(&k.meas("n07")), Some("meas"));
        assert_eq!(Keys::topic(&k.plan()), Some("plan"));
        assert_eq!(Keys::topic("elsewhere/demo/meas/n07"), None);
        assert!(Keys::new("a/b").is_err());
        assert!(check_chunk("node id", "n*").is_err());
        assert!(check_chunk("node id", "").is_err());
        assert!(check_chunk("node id", "3f2c9a1e-aa00-4c1b-9d5e-000000000001").is_ok());
    }
}
