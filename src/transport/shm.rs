//! The swarm's pose table in iceoryx2 shared memory, for readers on the same machine.
//!
//! Service `swarmloc/<swarm>/poses/v1` (publish–subscribe of a `[ShmPose]` slice with a
//! [`ShmHeader`]); history 1, so a reader that opens late sees the current table at once. The
//! `v1` in the name and the `type_name`s version the layout: a changed struct is a new service.
//! iceoryx2 ports are not `Send`: a publisher or reader lives on the thread that made it.

use crate::protocol::wire::{PoseTable, WirePose};
use iceoryx2::prelude::*;

/// Bytes of a node id in shared memory (longer ids are cut, a reader sees `id_truncated`).
pub const ID_BYTES: usize = 48;

#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("swarmloc::ShmHeaderV1")]
#[repr(C)]
pub struct ShmHeader {
    pub round: u64,
    pub epoch: u64,
    /// Earliest publication of the round's measurements (µs since the Unix epoch).
    pub oldest_sent_unix_us: u64,
    pub published_unix_us: u64,
    pub nodes: u64,
    pub lost: u64,
}

#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("swarmloc::ShmPoseV1")]
#[repr(C)]
pub struct ShmPose {
    pub id: [u8; ID_BYTES],
    pub position: [f64; 3],
    /// Yaw, pitch, roll (NaN when unknown).
    pub ypr: [f64; 3],
    /// NaN when unknown.
    pub std_m: f64,
    pub subgraph: u32,
    /// bit 0: anchored; bit 1: id truncated.
    pub flags: u32,
}

impl ShmPose {
    pub fn from_wire(p: &WirePose) -> Self {
        let mut id = [0u8; ID_BYTES];
        let b = p.id.as_bytes();
        let n = b.len().min(ID_BYTES);
        id[..n].copy_from_slice(&b[..n]);
        let (y, pi, r) = p.ypr();
        let nan = f64::NAN;
        ShmPose {
            id,
            position: p.position,
            ypr: [y.unwrap_or(nan), pi.unwrap_or(nan), r.unwrap_or(nan)],
            std_m: p.std_m.unwrap_or(nan),
            subgraph: p.subgraph,
            flags: u32::from(p.anchored) | (u32::from(b.len() > ID_BYTES) << 1),
        }
    }

    pub fn id(&self) -> String {
        let end = self.id.iter().position(|&c| c == 0).unwrap_or(ID_BYTES);
        String::from_utf8_lossy(&self.id[..end]).into_owned()
    }

    pub fn anchored(&self) -> bool {
        self.flags & 1 != 0
    }
}

#[derive(Debug, thiserror::Error)]
#[error("shared memory ({what}): {detail}")]
pub struct ShmError {
    pub what: &'static str,
    pub detail: String,
}

fn err(what: &'static str) -> impl Fn(String) -> ShmError {
    move |detail| ShmError { what, detail }
}

/// An iceoryx2 config; `prefix` isolates tests (a unique prefix per test).
fn config(prefix: Option<&str>) -> Result<Config, ShmError> {
    let mut c = Config::default();
    if let Some(p) = prefix {
        c.global.prefix = FileName::new(p.as_bytes()).map_err(|e| err("prefix")(format!("{e:?}")))?;
    }
    Ok(c)
}

/// Publishers the pose table's service admits: the leader candidates of one machine.
pub const MAX_PUBLISHERS: usize = 64;

type Factory = iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [ShmPose], ShmHeader>;

/// Opens or creates the service (one helper, so creator and openers agree on the QoS).
fn service(node: &Node<ipc::Service>, name: &str) -> Result<Factory, ShmError> {
    let name: ServiceName = name.try_into().map_err(|e| err("service name")(format!("{e:?}")))?;
    let mut last = String::new();
    for _ in 0..5 {
        match node
            .service_builder(&name)
            .publish_subscribe::<[ShmPose]>()
            .user_header::<ShmHeader>()
            .history_size(1)
            .subscriber_max_buffer_size(2)
            // every leader candidate on the machine holds a publisher (the one aggregating writes)
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(16)
            .open_or_create()
        {
            Ok(f) => return Ok(f),
            Err(e) => last = format!("{e:?}"),
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    Err(err("open service")(last))
}

fn node(cfg: &Config) -> Result<Node<ipc::Service>, ShmError> {
    let node = NodeBuilder::new()
        .config(cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| err("node")(format!("{e:?}")))?;
    // ports of killed processes still count against the limits until cleaned up
    let _ = node.try_cleanup_dead_nodes();
    Ok(node)
}

/// Publishes pose tables (the aggregator and leaders).
pub struct PoseTablePublisher {
    node: Node<ipc::Service>,
    _service: Factory,
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, [ShmPose], ShmHeader>,
    published: u64,
}

impl PoseTablePublisher {
    /// Publishes on `service_name` (see `Keys::shm_service`); `prefix` isolates the
    /// shared-memory files of a run (iceoryx2's global prefix; default `iox2_`).
    pub fn new(prefix: Option<&str>, service_name: &str) -> Result<Self, ShmError> {
        let node = node(&config(prefix)?)?;
        let service = service(&node, service_name)?;
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(1024)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(|e| err("publisher")(format!("{e:?}")))?;
        Ok(Self { node, _service: service, publisher, published: 0 })
    }

    pub fn publish(&mut self, t: &PoseTable) -> Result<(), ShmError> {
        let sample = self.publisher.loan_slice_uninit(t.poses.len()).map_err(|e| err("loan")(format!("{e:?}")))?;
        let mut sample = sample.write_from_fn(|i| ShmPose::from_wire(&t.poses[i]));
        *sample.user_header_mut() = ShmHeader {
            round: t.round,
            epoch: t.term.epoch,
            oldest_sent_unix_us: t.oldest_sent_unix_us,
            published_unix_us: crate::transport::now_us(),
            nodes: t.poses.len() as u64,
            lost: t.lost.len() as u64,
        };
        sample.send().map_err(|e| err("send")(format!("{e:?}")))?;
        self.published += 1;
        if self.published.is_multiple_of(100) {
            let _ = self.node.try_cleanup_dead_nodes();
        }
        Ok(())
    }
}

/// One pose table as read from shared memory.
#[derive(Clone, Debug)]
pub struct LocalTable {
    pub header: ShmHeader,
    pub poses: Vec<ShmPose>,
    /// When this reader got it (µs since the Unix epoch).
    pub read_unix_us: u64,
}

impl LocalTable {
    /// The table as SPEC pose records (`t` 0: shared memory carries the round, not its time).
    pub fn records(&self) -> Vec<crate::model::format::PoseRecord> {
        self.poses
            .iter()
            .map(|p| {
                let f = |x: f64| x.is_finite().then_some(x);
                crate::model::format::PoseRecord {
                    t: 0.0,
                    id: p.id(),
                    x: p.position[0],
                    y: p.position[1],
                    z: p.position[2],
                    yaw_rad: f(p.ypr[0]),
                    pitch_rad: f(p.ypr[1]),
                    roll_rad: f(p.ypr[2]),
                    std_m: f(p.std_m),
                    subgraph: format!("g{}", p.subgraph),
                    anchored: p.anchored(),
                }
            })
            .collect()
    }
}

/// Reads the pose table on this machine (`swarmloc watch --local`, or any program).
pub struct PoseTableReader {
    _node: Node<ipc::Service>,
    _service: Factory,
    subscriber: iceoryx2::port::subscriber::Subscriber<ipc::Service, [ShmPose], ShmHeader>,
}

impl PoseTableReader {
    /// Reads `service_name` under `prefix` (as [`PoseTablePublisher::new`]).
    pub fn new(prefix: Option<&str>, service_name: &str) -> Result<Self, ShmError> {
        let node = node(&config(prefix)?)?;
        let service = service(&node, service_name)?;
        let subscriber = service.subscriber_builder().create().map_err(|e| err("subscriber")(format!("{e:?}")))?;
        Ok(Self { _node: node, _service: service, subscriber })
    }

    /// The newest table that arrived since the last call, if any.
    pub fn latest(&self) -> Result<Option<LocalTable>, ShmError> {
        let mut out = None;
        while let Some(s) = self.subscriber.receive().map_err(|e| err("receive")(format!("{e:?}")))? {
            out = Some(LocalTable {
                header: *s.user_header(),
                poses: s.payload().to_vec(),
                read_unix_us: crate::transport::now_us(),
            });
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::wire::Term;

    #[test]
    fn a_reader_sees_the_table() {
        let name = format!("swarmloc/test-{}/poses/v1", std::process::id());
        let mut publisher = PoseTablePublisher::new(None, &name).unwrap();
        let pose = |id: &str, x: f64| WirePose {
            id: id.into(),
            position: [x, 2.0, 3.0],
            rotation: None,
            roll_pitch: Some((0.0, 0.1)),
            std_m: Some(0.2),
            subgraph: 0,
            anchored: false,
        };
        let table = PoseTable {
            term: Term { epoch: 3, leader: "l".into() },
            round: 42,
            t: 2.1,
            oldest_sent_unix_us: 5,
            published_unix_us: 6,
            poses: vec![pose("n00", 1.0), pose("n01", -1.0)],
            lost: vec![],
            round_latency_ms: 0.0,
            edges: 1,
        };
        publisher.publish(&table).unwrap();
        // a late reader gets the last table (history 1) once it connects
        let reader = PoseTableReader::new(None, &name).unwrap();
        publisher.publish(&table).unwrap();
        let got = reader.latest().unwrap().expect("a table");
        assert_eq!(got.header.round, 42);
        assert_eq!(got.poses.len(), 2);
        assert_eq!(got.poses[1].id(), "n01");
        assert_eq!(got.poses[1].position, [-1.0, 2.0, 3.0]);
        assert!(got.poses[0].ypr[0].is_nan() && (got.poses[0].ypr[1] - 0.1).abs() < 1e-12);
    }

    /// Eight leader candidates on one machine each hold a publisher of the swarm's table (a
    /// swarm of more than four once stopped its fifth leader at start).
    #[test]
    fn every_leader_of_a_large_swarm_gets_a_publisher() {
        let name = format!("swarmloc/test-{}-many/poses/v1", std::process::id());
        let publishers: Vec<_> = (0..8).map(|_| PoseTablePublisher::new(None, &name)).collect();
        assert!(publishers.iter().all(Result::is_ok), "{:?}", publishers.iter().find_map(|p| p.as_ref().err()));
    }
}
