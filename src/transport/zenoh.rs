//! The zenoh [`Transport`]: one zenoh session per process, peer mode on loopback by default.
//!
//! Subscriber and liveliness callbacks decode what arrives on zenoh's receive threads
//! ([`Decoded::of`]) and queue it; [`Transport::recv`] hands the queue to the process's own
//! thread. Publishers are declared once per key and kept: a declared publisher's key goes on the
//! wire once and is routed by id from then on, where a bare `put` sends the key with every
//! sample and every receiver matches it against its subscriptions again (at 1,000 nodes and
//! 20 Hz that matching alone took a fifth of a core in each receiving process).

use super::{Event, Transport, TransportError};
use crate::protocol::wire::Decoded;
use std::any::Any;
use std::collections::hash_map::Entry;
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;
use zenoh::Wait;

/// How to open the zenoh session (shared by every process; the binaries take these as flags).
#[derive(Clone, Debug, Default)]
#[cfg_attr(feature = "clap", derive(clap::Args))]
pub struct ZenohArgs {
    /// peer (no router needed), client (through routers) or router [default: the
    /// --zenoh-config file's mode, else peer]
    #[cfg_attr(feature = "clap", arg(long))]
    pub mode: Option<String>,
    /// Endpoints to listen on [default in peer/router mode: tcp/127.0.0.1:0]
    #[cfg_attr(feature = "clap", arg(long))]
    pub listen: Vec<String>,
    /// Endpoints to connect to (peers or routers), e.g. tcp/127.0.0.1:7447
    #[cfg_attr(feature = "clap", arg(long))]
    pub connect: Vec<String>,
    /// A zenoh JSON5 config (configs/zenoh-client.json5, configs/zenoh-tls.json5); the flags
    /// above override it
    #[cfg_attr(feature = "clap", arg(long))]
    pub zenoh_config: Option<PathBuf>,
    /// Discover peers by UDP multicast (off: loopback runs stay on loopback)
    #[cfg_attr(feature = "clap", arg(long))]
    pub multicast: bool,
    /// Run without TLS and access control (a configuration from `swarmloc certs issue`);
    /// allowed only where every endpoint is on loopback
    #[cfg_attr(feature = "clap", arg(long))]
    pub insecure: bool,
}

fn json_list(v: &[String]) -> String {
    serde_json::to_string(v).unwrap_or_else(|_| "[]".into())
}

/// The zenoh config `args` describe; lease 2 s (a hung peer is declared gone in ~2 s).
fn config(args: &ZenohArgs) -> Result<zenoh::Config, TransportError> {
    let open = |e: String| TransportError::Open(e);
    let mut c = match &args.zenoh_config {
        Some(p) => zenoh::Config::from_file(p).map_err(|e| open(format!("{}: {e}", p.display())))?,
        None => zenoh::Config::default(),
    };
    let set = |c: &mut zenoh::Config, k: &str, v: &str| {
        c.insert_json5(k, v).map_err(|e| TransportError::Open(format!("zenoh config {k} = {v}: {e}")))
    };
    // the flag, else the file's mode (a TLS client config stays a client), else peer
    if let Some(m) = &args.mode {
        if !matches!(m.as_str(), "peer" | "client" | "router") {
            return Err(open(format!("--mode must be peer, client or router (got '{m}')")));
        }
        set(&mut c, "mode", &format!("\"{m}\""))?;
    } else if args.zenoh_config.is_none() {
        set(&mut c, "mode", "\"peer\"")?;
    }
    let mode = c.get_json("mode").unwrap_or_default().trim_matches('"').to_string();
    if args.zenoh_config.is_none() || args.multicast {
        set(&mut c, "scouting/multicast/enabled", if args.multicast { "true" } else { "false" })?;
    }
    let listen = if args.listen.is_empty() && mode != "client" && args.zenoh_config.is_none() {
        vec!["tcp/127.0.0.1:0".to_string()]
    } else {
        args.listen.clone()
    };
    if !listen.is_empty() {
        set(&mut c, "listen/endpoints", &json_list(&listen))?;
    }
    if !args.connect.is_empty() {
        set(&mut c, "connect/endpoints", &json_list(&args.connect))?;
    }
    if args.zenoh_config.is_none() {
        set(&mut c, "transport/link/tx/lease", "2000")?;
        set(&mut c, "timestamping/enabled", "true")?;
    }
    // no message larger than a receiver accepts is reassembled
    set(&mut c, "transport/link/rx/max_message_size", &crate::protocol::wire::MAX_MESSAGE_BYTES.to_string())?;
    if let Err(why) = super::auth::check_secure(&c) {
        if !args.insecure {
            return Err(open(format!(
                "refusing to run without authentication: {why}. Give the --zenoh-config `swarmloc certs issue` \
                 wrote for this process, or --insecure on loopback"
            )));
        }
        super::auth::loopback_only(&c).map_err(|e| open(format!("--insecure is allowed on loopback only: {e}")))?;
    }
    Ok(c)
}

/// Checks that `path` is a zenoh JSON5 config that zenoh accepts.
pub fn check_config_file(path: &std::path::Path) -> Result<(), TransportError> {
    zenoh::Config::from_file(path).map(|_| ()).map_err(|e| TransportError::Open(format!("{}: {e}", path.display())))
}

/// Messages a process's receive queue holds; beyond, new ones are dropped and counted.
pub const QUEUE_MESSAGES: usize = 16_384;

/// One process's zenoh session as a [`Transport`].
pub struct ZenohTransport {
    session: Option<zenoh::Session>,
    /// Messages, bounded (see [`QUEUE_MESSAGES`]); tokens, on their own channel, are never
    /// dropped.
    tx: mpsc::SyncSender<Event>,
    rx: mpsc::Receiver<Event>,
    tokens_tx: mpsc::Sender<Event>,
    tokens_rx: mpsc::Receiver<Event>,
    drops: Arc<AtomicU64>,
    /// Subscribers and liveliness watchers by pattern; dropping one undeclares it.
    subscribers: HashMap<String, Box<dyn Any + Send>>,
    watchers: HashMap<String, Box<dyn Any + Send>>,
    tokens: HashMap<String, Box<dyn Any + Send>>,
    publishers: HashMap<String, zenoh::pubsub::Publisher<'static>>,
}

impl ZenohTransport {
    /// Opens a session as `args` say.
    pub fn open(args: &ZenohArgs) -> Result<Self, TransportError> {
        let session = zenoh::open(config(args)?).wait().map_err(|e| {
            TransportError::Open(format!("zenoh session ({} mode): {e}", args.mode.as_deref().unwrap_or("configured")))
        })?;
        let (tx, rx) = mpsc::sync_channel(QUEUE_MESSAGES);
        let (tokens_tx, tokens_rx) = mpsc::channel();
        Ok(Self {
            session: Some(session),
            tx,
            rx,
            tokens_tx,
            tokens_rx,
            drops: Arc::new(AtomicU64::new(0)),
            subscribers: HashMap::new(),
            watchers: HashMap::new(),
            tokens: HashMap::new(),
            publishers: HashMap::new(),
        })
    }

    fn session(&self) -> &zenoh::Session {
        self.session.as_ref().expect("the session is only taken on drop")
    }

    /// The endpoints the session listens on (after port 0 was resolved).
    pub fn locators(&self) -> Vec<String> {
        self.session().info().locators().wait().iter().map(|l| l.to_string()).collect()
    }

    /// The session's zenoh id.
    pub fn id(&self) -> String {
        self.session().zid().to_string()
    }
}

impl Transport for ZenohTransport {
    fn subscribe(&mut self, pattern: &str) -> Result<(), TransportError> {
        self.subscribe_gated(pattern, Arc::new(|_: &str| true))
    }

    fn subscribe_gated(&mut self, pattern: &str, admit: super::Gate) -> Result<(), TransportError> {
        if self.subscribers.contains_key(pattern) {
            return Ok(());
        }
        let tx = self.tx.clone();
        let drops = self.drops.clone();
        let sub = self
            .session()
            .declare_subscriber(pattern.to_string())
            .callback(move |s| {
                let key = s.key_expr().as_str();
                let message = if admit(key) {
                    Decoded::of(&s.payload().to_bytes())
                } else {
                    Decoded::not_admitted(s.payload().len())
                };
                let event = Event::Message { key: key.to_string(), message };
                if let Err(mpsc::TrySendError::Full(_)) = tx.try_send(event) {
                    let n = drops.fetch_add(1, Ordering::Relaxed);
                    if n.is_power_of_two() {
                        tracing::warn!(dropped = n + 1, "receive queue full: messages dropped");
                    }
                }
            })
            .wait()
            .map_err(|e| TransportError::Subscribe { pattern: pattern.into(), detail: e.to_string() })?;
        self.subscribers.insert(pattern.to_string(), Box::new(sub));
        Ok(())
    }

    fn unsubscribe(&mut self, pattern: &str) {
        self.subscribers.remove(pattern);
    }

    fn watch_tokens(&mut self, pattern: &str) -> Result<(), TransportError> {
        let tx = self.tokens_tx.clone();
        let w = self
            .session()
            .liveliness()
            .declare_subscriber(pattern.to_string())
            .history(true)
            .callback(move |s| {
                let alive = s.kind() == zenoh::sample::SampleKind::Put;
                let _ = tx.send(Event::Token { key: s.key_expr().as_str().to_string(), alive });
            })
            .wait()
            .map_err(|e| TransportError::Liveliness { key: pattern.into(), detail: e.to_string() })?;
        self.watchers.insert(pattern.to_string(), Box::new(w));
        Ok(())
    }

    fn declare_token(&mut self, key: &str) -> Result<(), TransportError> {
        let t = self
            .session()
            .liveliness()
            .declare_token(key.to_string())
            .wait()
            .map_err(|e| TransportError::Liveliness { key: key.into(), detail: e.to_string() })?;
        self.tokens.insert(key.to_string(), Box::new(t));
        Ok(())
    }

    fn undeclare_token(&mut self, key: &str) {
        self.tokens.remove(key);
    }

    fn publish(&mut self, key: &str, payload: Vec<u8>) {
        let publisher = match self.publishers.entry(key.to_string()) {
            Entry::Occupied(o) => o.into_mut(),
            Entry::Vacant(v) => {
                let declared = self
                    .session
                    .as_ref()
                    .expect("the session is only taken on drop")
                    .declare_publisher(v.key().clone())
                    // a slow or stopped reader loses samples; it never blocks this process
                    .congestion_control(zenoh::qos::CongestionControl::Drop)
                    .wait();
                match declared {
                    Ok(p) => v.insert(p),
                    Err(e) => {
                        tracing::warn!(key, error = %e, "publisher could not be declared");
                        return;
                    }
                }
            }
        };
        if let Err(e) = publisher.put(payload).wait() {
            tracing::warn!(key, error = %e, "publish failed");
        }
    }

    fn recv(&mut self, timeout: Duration) -> Vec<Event> {
        let mut out: Vec<Event> = self.tokens_rx.try_iter().collect();
        if !out.is_empty() {
            out.extend(self.rx.try_iter());
            return out;
        }
        if let Ok(e) = self.rx.recv_timeout(timeout) {
            out.push(e);
            out.extend(self.tokens_rx.try_iter());
            out.extend(self.rx.try_iter());
        }
        out
    }

    fn queue_drops(&self) -> u64 {
        self.drops.load(Ordering::Relaxed)
    }
}

impl Drop for ZenohTransport {
    /// Undeclares everything, then closes the session under a timeout (close can block under
    /// loss).
    fn drop(&mut self) {
        self.publishers.clear();
        self.subscribers.clear();
        self.watchers.clear();
        self.tokens.clear();
        if let Some(session) = self.session.take() {
            let (tx, rx) = mpsc::channel();
            std::thread::spawn(move || {
                let _ = session.close().wait();
                let _ = tx.send(());
            });
            let _ = rx.recv_timeout(Duration::from_secs(3));
        }
    }
}
