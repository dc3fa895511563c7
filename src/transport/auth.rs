//! Who may do what on a swarm's zenoh network: a certificate authority per swarm, one
//! certificate per process, the zenoh configurations that use them, and the router's access
//! control derived from the certificates.
//!
//! A certificate's common name is `swarmloc/<swarm>/<role>/<id>`; an agent's certificate also
//! names the nodes it speaks for (URI subject alternative names `swarmloc:node:<node>`). Every
//! process connects to a router as a zenoh client over mutual TLS (peers connected to each other
//! directly would bypass the router's access control); the router denies everything its access
//! control does not allow:
//!
//! | role | may publish | may declare the token | may subscribe to |
//! |---|---|---|---|
//! | agent | `meas/<node>`, `meas/host-<first node>`, `meas/*/<node>`, `meas/*/host-<first node>` for its nodes | `alive/agent/<node>`, `alive/host/host-<first>/<node>` | `schedule/<node>`, `pose/<node>` of its nodes, `plan` |
//! | leader | `plan`, `subgraph/*`, `poses`, `pose/*`, `schedule/*` | `alive/leader/<id>` | everything of the swarm |
//! | reader | nothing | nothing | everything of the swarm |
//! | router | everything of the swarm (what its own clients may) | the same | the same |
//!
//! (keys under `swarmloc/<swarm>/`; see [`crate::protocol::keys`]).

use crate::protocol::keys::{check_chunk, Keys, Role};
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair, KeyUsagePurpose,
    SanType,
};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// What an identity may do (see the module's table); routers listen for the others.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum AuthRole {
    Router,
    Leader,
    Agent,
    Reader,
}

impl AuthRole {
    pub fn as_str(self) -> &'static str {
        match self {
            AuthRole::Router => "router",
            AuthRole::Leader => "leader",
            AuthRole::Agent => "agent",
            AuthRole::Reader => "reader",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "router" => AuthRole::Router,
            "leader" => AuthRole::Leader,
            "agent" => AuthRole::Agent,
            "reader" => AuthRole::Reader,
            _ => return None,
        })
    }
}

/// One process's identity: its role, its id, and for an agent the nodes it speaks for.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Identity {
    pub role: AuthRole,
    pub id: String,
    pub nodes: Vec<String>,
}

impl Identity {
    pub fn new(role: AuthRole, id: &str, nodes: &[String]) -> Self {
        Self { role, id: id.to_string(), nodes: nodes.to_vec() }
    }

    /// The file stem of its certificate, key and configuration (`<role>-<id>`).
    pub fn stem(&self) -> String {
        format!("{}-{}", self.role.as_str(), self.id)
    }
}

/// Something that kept an identity from being made or read.
#[derive(Debug, thiserror::Error)]
pub enum AuthError {
    #[error("{path}: {detail}")]
    File { path: PathBuf, detail: String },
    #[error("{0}")]
    Invalid(String),
    #[error("making a certificate: {0}")]
    Certificate(#[from] rcgen::Error),
}

fn file_error(path: &Path, e: impl std::fmt::Display) -> AuthError {
    AuthError::File { path: path.to_path_buf(), detail: e.to_string() }
}

fn read(path: &Path) -> Result<String, AuthError> {
    std::fs::read_to_string(path).map_err(|e| file_error(path, e))
}

/// Writes `text` to `path`, readable by its owner only when `secret`.
fn write(path: &Path, text: &str, secret: bool) -> Result<(), AuthError> {
    use std::io::Write;
    let mut o = std::fs::OpenOptions::new();
    o.write(true).create(true).truncate(true);
    #[cfg(unix)]
    if secret {
        use std::os::unix::fs::OpenOptionsExt;
        o.mode(0o600);
    }
    let mut f = o.open(path).map_err(|e| file_error(path, e))?;
    f.write_all(text.as_bytes()).and_then(|_| f.sync_all()).map_err(|e| file_error(path, e))
}

const NODE_URI: &str = "swarmloc:node:";

/// The files of one issued identity.
#[derive(Clone, Debug)]
pub struct Issued {
    pub identity: Identity,
    pub certificate: PathBuf,
    pub key: PathBuf,
    /// Its zenoh configuration (a client's, or a router's with the access control).
    pub config: PathBuf,
}

impl Issued {
    /// Where `identity`'s files are in the authority's directory `dir`.
    fn in_dir(dir: &Path, identity: Identity) -> Self {
        let stem = identity.stem();
        Self {
            certificate: dir.join(format!("{stem}.pem")),
            key: dir.join(format!("{stem}.key")),
            config: dir.join(format!("{stem}.json5")),
            identity,
        }
    }
}

/// A swarm's certificate authority: a directory holding `ca.pem`, `ca.key`, `swarm`, and each
/// issued identity's `<role>-<id>.pem`, `.key` and `.json5`.
pub struct Authority {
    dir: PathBuf,
    pub swarm: String,
    ca_pem: String,
    ca_key: KeyPair,
}

impl Authority {
    /// Makes a new authority for `swarm` in `dir` (created if missing); refuses to replace one.
    pub fn init(dir: &Path, swarm: &str) -> Result<Self, AuthError> {
        check_chunk("swarm name", swarm).map_err(|e| AuthError::Invalid(e.to_string()))?;
        std::fs::create_dir_all(dir).map_err(|e| file_error(dir, e))?;
        let ca_path = dir.join("ca.pem");
        if ca_path.exists() {
            return Err(file_error(&ca_path, "an authority exists here already (certs issue adds identities to it)"));
        }
        let mut params = CertificateParams::new(Vec::new())?;
        params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
        params.distinguished_name.push(DnType::CommonName, format!("swarmloc/{swarm} certificate authority"));
        params.key_usages =
            vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign, KeyUsagePurpose::DigitalSignature];
        params.not_before = time::OffsetDateTime::now_utc() - time::Duration::days(1);
        params.not_after = time::OffsetDateTime::now_utc() + time::Duration::days(3650);
        let key = KeyPair::generate()?;
        let cert = params.self_signed(&key)?;
        write(&dir.join("ca.key"), &key.serialize_pem(), true)?;
        write(&dir.join("swarm"), &format!("{swarm}\n"), false)?;
        write(&ca_path, &cert.pem(), false)?;
        Ok(Self { dir: dir.to_path_buf(), swarm: swarm.to_string(), ca_pem: cert.pem(), ca_key: key })
    }

    /// The authority in `dir`.
    pub fn open(dir: &Path) -> Result<Self, AuthError> {
        let swarm = read(&dir.join("swarm"))?.trim().to_string();
        let ca_pem = read(&dir.join("ca.pem"))?;
        let key_path = dir.join("ca.key");
        let ca_key = KeyPair::from_pem(&read(&key_path)?).map_err(|e| file_error(&key_path, e))?;
        Ok(Self { dir: dir.to_path_buf(), swarm, ca_pem, ca_key })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn ca_path(&self) -> PathBuf {
        self.dir.join("ca.pem")
    }

    /// The common name of `identity`'s certificate.
    pub fn common_name(&self, identity: &Identity) -> String {
        format!("swarmloc/{}/{}/{}", self.swarm, identity.role.as_str(), identity.id)
    }

    /// Issues a certificate for `identity`, valid `days`, with `names` (DNS names or IP
    /// addresses the router is reached at; clients need none) and writes its client
    /// configuration connecting to `endpoints` (`quic/<host>:<port>`), or for a router its
    /// configuration listening on them. Every router configuration in the directory is
    /// rewritten with the access control of all identities issued so far.
    pub fn issue(
        &self,
        identity: &Identity,
        names: &[String],
        endpoints: &[String],
        days: u32,
    ) -> Result<Issued, AuthError> {
        check_chunk("identity id", &identity.id).map_err(|e| AuthError::Invalid(e.to_string()))?;
        for n in &identity.nodes {
            check_chunk("node id", n).map_err(|e| AuthError::Invalid(e.to_string()))?;
        }
        if (identity.role == AuthRole::Agent) == identity.nodes.is_empty() {
            return Err(AuthError::Invalid(
                "an agent's identity names its nodes (--nodes), and only an agent's".into(),
            ));
        }
        let mut sans: Vec<SanType> = Vec::new();
        for n in names {
            sans.push(match n.parse::<std::net::IpAddr>() {
                Ok(ip) => SanType::IpAddress(ip),
                Err(_) => SanType::DnsName(n.clone().try_into()?),
            });
        }
        for n in &identity.nodes {
            sans.push(SanType::URI(format!("{NODE_URI}{n}").try_into()?));
        }
        let mut params = CertificateParams::new(Vec::new())?;
        params.subject_alt_names = sans;
        params.distinguished_name.push(DnType::CommonName, self.common_name(identity));
        params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        params.extended_key_usages = vec![ExtendedKeyUsagePurpose::ClientAuth, ExtendedKeyUsagePurpose::ServerAuth];
        params.use_authority_key_identifier_extension = true;
        params.not_before = time::OffsetDateTime::now_utc() - time::Duration::days(1);
        params.not_after = time::OffsetDateTime::now_utc() + time::Duration::days(days.into());
        let key = KeyPair::generate()?;
        let issuer = Issuer::from_ca_cert_pem(&self.ca_pem, &self.ca_key)?;
        let cert = params.signed_by(&key, &issuer)?;
        let stem = identity.stem();
        let issued = Issued::in_dir(&self.dir, identity.clone());
        write(&issued.key, &key.serialize_pem(), true)?;
        write(&issued.certificate, &cert.pem(), false)?;
        if identity.role == AuthRole::Router {
            write(
                &self.dir.join(format!("{stem}.listen")),
                &serde_json::to_string(endpoints).unwrap_or_default(),
                false,
            )?;
        } else {
            let config = client_config(&self.ca_path(), &issued, endpoints);
            write(&issued.config, &serde_json::to_string_pretty(&config).unwrap_or_default(), false)?;
        }
        self.write_router_configs()?;
        Ok(issued)
    }

    /// Every identity whose certificate is in the directory and was signed by this authority
    /// for this swarm, read from the certificates (common name and node names).
    pub fn identities(&self) -> Result<Vec<Identity>, AuthError> {
        let ca_der = pem_der(&self.ca_pem).ok_or_else(|| file_error(&self.ca_path(), "not a PEM certificate"))?;
        let (_, ca) = x509_parser::parse_x509_certificate(&ca_der).map_err(|e| file_error(&self.ca_path(), e))?;
        let mut out = Vec::new();
        let mut paths: Vec<PathBuf> = std::fs::read_dir(&self.dir)
            .map_err(|e| file_error(&self.dir, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "pem") && p.file_name().is_some_and(|f| f != "ca.pem"))
            .collect();
        paths.sort();
        for path in paths {
            let der = pem_der(&read(&path)?).ok_or_else(|| file_error(&path, "not a PEM certificate"))?;
            let (_, cert) = x509_parser::parse_x509_certificate(&der).map_err(|e| file_error(&path, e))?;
            if cert.verify_signature(Some(ca.public_key())).is_err() {
                return Err(file_error(&path, "not signed by this authority's ca.pem"));
            }
            let cn = cert.subject().iter_common_name().next().and_then(|c| c.as_str().ok()).unwrap_or_default();
            let Some(rest) = cn.strip_prefix(&format!("swarmloc/{}/", self.swarm)) else {
                return Err(file_error(&path, format!("common name '{cn}' is not of swarm '{}'", self.swarm)));
            };
            let (role, id) = rest.split_once('/').unwrap_or((rest, ""));
            let role = AuthRole::parse(role).ok_or_else(|| file_error(&path, format!("unknown role in '{cn}'")))?;
            let mut nodes = Vec::new();
            if let Ok(Some(san)) = cert.subject_alternative_name() {
                for name in &san.value.general_names {
                    if let x509_parser::extensions::GeneralName::URI(u) = name {
                        if let Some(n) = u.strip_prefix(NODE_URI) {
                            nodes.push(n.to_string());
                        }
                    }
                }
            }
            out.push(Identity { role, id: id.to_string(), nodes });
        }
        Ok(out)
    }

    /// The router's access control for every identity in the directory (zenoh's
    /// `access_control` section: default deny).
    pub fn access_control(&self) -> Result<Value, AuthError> {
        self.access_control_of(&self.identities()?)
    }

    fn access_control_of(&self, identities: &[Identity]) -> Result<Value, AuthError> {
        let keys = Keys::new(&self.swarm).map_err(|e| AuthError::Invalid(e.to_string()))?;
        Ok(access_control(&keys, identities, |i| self.common_name(i)))
    }

    /// Rewrites each router's configuration (listening where it was issued to) with the
    /// current access control.
    pub fn write_router_configs(&self) -> Result<(), AuthError> {
        let identities = self.identities()?;
        let acl = self.access_control_of(&identities)?;
        for id in identities.into_iter().filter(|i| i.role == AuthRole::Router) {
            let listen_path = self.dir.join(format!("{}.listen", id.stem()));
            let listen: Vec<String> =
                serde_json::from_str(&read(&listen_path)?).map_err(|e| file_error(&listen_path, e))?;
            let issued = Issued::in_dir(&self.dir, id);
            let config = router_config(&self.ca_path(), &issued, &listen, acl.clone());
            write(&issued.config, &serde_json::to_string_pretty(&config).unwrap_or_default(), false)?;
        }
        Ok(())
    }
}

/// The DER bytes of the first PEM block of `pem`.
fn pem_der(pem: &str) -> Option<Vec<u8>> {
    x509_parser::pem::parse_x509_pem(pem.as_bytes()).ok().map(|(_, p)| p.contents)
}

fn path_str(p: &Path) -> String {
    std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf()).display().to_string()
}

/// How long a silent link lives (ms): a hung process is declared gone after 2 s.
const LEASE_MS: u64 = 2000;

/// A leader's link lives shorter: a killed aggregator sends nothing over QUIC (no reset comes
/// from the kernel, as it does over TCP), so the router learns it is gone only when its lease
/// ends, and the next leader takes over at once then. zenoh sends a keep-alive every quarter
/// of the lease on a link that has nothing else to send.
const LEADER_LEASE_MS: u64 = 300;

/// What a client's and a router's configurations share: `mode`, mutual TLS with `issued`'s
/// certificate (on the side its mode uses), QUIC or TLS links, the lease, no multicast.
fn base_config(mode: &str, ca: &Path, issued: &Issued) -> Value {
    // a router listens, and connects to the routers of other sites (see `--connect`)
    let sides: &[&str] = if mode == "router" { &["listen", "connect"] } else { &["connect"] };
    let mut tls = json!({ "root_ca_certificate": path_str(ca), "enable_mtls": true });
    for side in sides {
        tls[format!("{side}_private_key")] = path_str(&issued.key).into();
        tls[format!("{side}_certificate")] = path_str(&issued.certificate).into();
    }
    tls["verify_name_on_connect"] = true.into();
    let lease = if issued.identity.role == AuthRole::Leader { LEADER_LEASE_MS } else { LEASE_MS };
    json!({
        "mode": mode,
        "scouting": { "multicast": { "enabled": false } },
        "timestamping": { "enabled": true },
        "transport": { "link": { "tx": { "lease": lease }, "protocols": ["quic", "tls"], "tls": tls } },
    })
}

/// A client's configuration: mutual TLS to `endpoints`, reconnecting within a second or two
/// of a router's return: an attempt is given up after 1.5 s (a QUIC handshake towards a
/// router that is down gets no answer at all, and zenoh's default waits 10 s before the next
/// try), and tried again after 0.25–1 s.
fn client_config(ca: &Path, issued: &Issued, endpoints: &[String]) -> Value {
    let mut c = base_config("client", ca, issued);
    c["transport"]["unicast"] = json!({ "open_timeout": 1500 });
    c["connect"] = json!({
        "endpoints": endpoints,
        "timeout_ms": 10000,
        "exit_on_failure": true,
        "retry": { "period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2 },
    });
    c
}

/// A router's configuration: mutual TLS on `listen`, access control `acl`.
fn router_config(ca: &Path, issued: &Issued, listen: &[String], acl: Value) -> Value {
    let mut c = base_config("router", ca, issued);
    c["listen"] = json!({ "endpoints": listen });
    c["access_control"] = acl;
    c
}

/// zenoh's access control for `identities` (see the module's table), default deny.
pub fn access_control(keys: &Keys, identities: &[Identity], common_name: impl Fn(&Identity) -> String) -> Value {
    let all = format!("{keys}/**");
    let rule = |id: &str, flows: &[&str], messages: &[&str], key_exprs: Vec<String>| json!({ "id": id, "permission": "allow", "flows": flows, "messages": messages, "key_exprs": key_exprs });
    // what the router tells every client (declarations it must see to publish, and what its
    // own subscriptions match); what a client may subscribe to is limited on ingress
    let mut rules = vec![
        rule(
            "told",
            &["egress"],
            &[
                "declare_subscriber",
                "declare_liveliness_subscriber",
                "liveliness_query",
                "put",
                "delete",
                "liveliness_token",
                "reply",
            ],
            vec![all.clone()],
        ),
        rule(
            "read-all",
            &["ingress"],
            &["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
            vec![all.clone()],
        ),
    ];
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    // routers linked to each other (the sites of one swarm) pass on what their own clients
    // were allowed: everything of the swarm, both ways
    let routers: Vec<String> = identities.iter().filter(|i| i.role == AuthRole::Router).map(&common_name).collect();
    if !routers.is_empty() {
        let all_messages = [
            "put",
            "delete",
            "declare_subscriber",
            "declare_queryable",
            "query",
            "reply",
            "liveliness_token",
            "declare_liveliness_subscriber",
            "liveliness_query",
        ];
        rules.push(rule("routers", &["ingress", "egress"], &all_messages, vec![all.clone()]));
        subjects.push(json!({ "id": "routers", "cert_common_names": routers }));
        policies.push(json!({ "id": "routers", "rules": ["routers"], "subjects": ["routers"] }));
    }
    for i in identities.iter().filter(|i| i.role != AuthRole::Router) {
        let subject = i.stem();
        subjects.push(json!({ "id": subject, "cert_common_names": [common_name(i)] }));
        let mut own = Vec::new();
        let (puts, tokens, reads): (Vec<String>, Vec<String>, Vec<String>) = match i.role {
            AuthRole::Leader => (
                vec![keys.plan(), keys.subgraph_all(), keys.poses(), keys.pose("*"), keys.schedule("*")],
                vec![keys.alive(Role::Leader, &i.id)],
                Vec::new(),
            ),
            AuthRole::Agent => {
                let host = format!("host-{}", i.nodes.first().map_or("", String::as_str));
                let mut puts: Vec<String> = i.nodes.iter().map(|n| keys.meas(n)).collect();
                puts.push(keys.meas(&host));
                // ...and the same under any subgraph the plan puts them in
                puts.extend(i.nodes.iter().map(|n| keys.meas_part_any(n)));
                puts.push(keys.meas_part_any(&host));
                let mut tokens: Vec<String> = i.nodes.iter().map(|n| keys.alive(Role::Agent, n)).collect();
                tokens.extend(i.nodes.iter().map(|n| keys.hosted(&host, n)));
                let mut reads: Vec<String> = i.nodes.iter().flat_map(|n| [keys.schedule(n), keys.pose(n)]).collect();
                // the plan says which subgraphs' keys its nodes' batches go under
                reads.push(keys.plan());
                (puts, tokens, reads)
            }
            AuthRole::Reader | AuthRole::Router => (Vec::new(), Vec::new(), Vec::new()),
        };
        if !puts.is_empty() {
            rules.push(rule(&format!("{subject}-put"), &["ingress"], &["put"], puts));
            own.push(format!("{subject}-put"));
        }
        if !tokens.is_empty() {
            rules.push(rule(&format!("{subject}-token"), &["ingress"], &["liveliness_token"], tokens));
            own.push(format!("{subject}-token"));
        }
        if i.role == AuthRole::Agent {
            rules.push(rule(&format!("{subject}-read"), &["ingress"], &["declare_subscriber"], reads));
            own.push(format!("{subject}-read"));
        } else {
            own.push("read-all".into());
        }
        own.push("told".into());
        policies.push(json!({ "id": subject, "rules": own, "subjects": [subject] }));
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

/// A value of a zenoh configuration as JSON (`Null` when absent).
fn config_value(c: &zenoh::Config, key: &str) -> Value {
    c.get_json(key).ok().and_then(|s| serde_json::from_str::<Value>(&s).ok()).unwrap_or(Value::Null)
}

/// The configuration's mode (zenoh's default: peer).
fn config_mode(c: &zenoh::Config) -> String {
    config_value(c, "mode").as_str().unwrap_or("peer").to_string()
}

/// The endpoints under `key` (`listen/endpoints`, `connect/endpoints`) that apply in the
/// configuration's mode (a list, or one list per mode).
fn config_endpoints(c: &zenoh::Config, key: &str) -> Vec<String> {
    let strings = |a: &Vec<Value>| a.iter().filter_map(|v| v.as_str().map(String::from)).collect();
    match config_value(c, key) {
        Value::Array(a) => strings(&a),
        Value::Object(o) => o.get(&config_mode(c)).and_then(Value::as_array).map(strings).unwrap_or_default(),
        _ => Vec::new(),
    }
}

/// Whether a zenoh configuration is one this module writes for authenticated use: a client
/// over mutual TLS only, or a router over mutual TLS only with access control that denies by
/// default. `Err` says what is missing.
pub fn check_secure(c: &zenoh::Config) -> Result<(), String> {
    let mode = config_mode(c);
    let tls_only = |eps: &[String]| eps.iter().all(|e| e.starts_with("quic/") || e.starts_with("tls/"));
    if !matches!(mode.as_str(), "client" | "router") {
        return Err(format!("{mode} mode: peers connected to each other bypass a router's access control"));
    }
    if config_value(c, "transport/link/tls/enable_mtls") != Value::Bool(true) {
        return Err("mutual TLS is off (transport.link.tls.enable_mtls)".into());
    }
    let connect = config_endpoints(c, "connect/endpoints");
    if mode == "client" {
        if connect.is_empty() || !tls_only(&connect) {
            return Err(format!("a client connects over quic/ or tls/ only (connect: {connect:?})"));
        }
        if config_value(c, "transport/link/tls/connect_certificate").is_null() {
            return Err("no client certificate (transport.link.tls.connect_certificate)".into());
        }
        return Ok(());
    }
    let listen = config_endpoints(c, "listen/endpoints");
    if listen.is_empty() || !tls_only(&listen) || !tls_only(&connect) {
        return Err(format!("a router listens and connects over quic/ or tls/ only (listen: {listen:?})"));
    }
    if config_value(c, "access_control/enabled") != Value::Bool(true)
        || config_value(c, "access_control/default_permission").as_str() != Some("deny")
    {
        return Err("no access control that denies by default (access_control)".into());
    }
    Ok(())
}

/// Whether every endpoint `c` listens on or connects to is on this machine's loopback, and
/// multicast scouting is off (what `--insecure` is allowed for).
pub fn loopback_only(c: &zenoh::Config) -> Result<(), String> {
    if config_value(c, "scouting/multicast/enabled") == Value::Bool(true) {
        return Err("multicast scouting is on".into());
    }
    let mut eps = config_endpoints(c, "connect/endpoints");
    if config_mode(c) != "client" {
        eps.extend(config_endpoints(c, "listen/endpoints"));
    }
    for e in eps {
        let addr = e.split_once('/').map_or(e.as_str(), |(_, a)| a);
        let addr = addr.split('#').next().unwrap_or(addr);
        let host = addr.rsplit_once(':').map_or(addr, |(h, _)| h).trim_start_matches('[').trim_end_matches(']');
        let loopback = host == "localhost" || host.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback());
        if !loopback {
            return Err(format!("endpoint {e} is not on loopback"));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("swarmloc-auth-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn identities_come_back_from_their_certificates_and_make_the_access_control() {
        let dir = temp("ids");
        let ca = Authority::init(&dir, "s1").unwrap();
        assert!(Authority::init(&dir, "s1").is_err(), "an authority is never replaced");
        let nodes = vec!["n1".to_string(), "n2".to_string()];
        ca.issue(
            &Identity::new(AuthRole::Router, "hub", &[]),
            &["localhost".into()],
            &["quic/127.0.0.1:7448".into()],
            30,
        )
        .unwrap();
        ca.issue(&Identity::new(AuthRole::Agent, "a1", &nodes), &[], &["quic/localhost:7448".into()], 30).unwrap();
        ca.issue(&Identity::new(AuthRole::Leader, "l1", &[]), &[], &["quic/localhost:7448".into()], 30).unwrap();
        assert!(
            ca.issue(&Identity::new(AuthRole::Agent, "a2", &[]), &[], &[], 30).is_err(),
            "an agent names its nodes"
        );
        let ca = Authority::open(&dir).unwrap();
        let ids = ca.identities().unwrap();
        assert_eq!(ids.len(), 3);
        assert!(ids.contains(&Identity::new(AuthRole::Agent, "a1", &nodes)));
        let acl = ca.access_control().unwrap();
        let rules = acl["rules"].as_array().unwrap();
        let puts = rules.iter().find(|r| r["id"] == "agent-a1-put").unwrap();
        assert_eq!(
            puts["key_exprs"],
            json!([
                "swarmloc/s1/meas/n1",
                "swarmloc/s1/meas/n2",
                "swarmloc/s1/meas/host-n1",
                "swarmloc/s1/meas/*/n1",
                "swarmloc/s1/meas/*/n2",
                "swarmloc/s1/meas/*/host-n1"
            ])
        );
        // every configuration written is one zenoh accepts, and one `check_secure` passes
        for stem in ["router-hub", "agent-a1", "leader-l1"] {
            let c = zenoh::Config::from_file(dir.join(format!("{stem}.json5"))).unwrap();
            assert_eq!(check_secure(&c), Ok(()), "{stem}: {:?}", c.get_json("connect"));
            assert!(loopback_only(&c).is_ok(), "{stem}");
        }
        // a certificate of another authority is refused
        let other = Authority::init(&temp("other"), "s1").unwrap();
        other.issue(&Identity::new(AuthRole::Reader, "r", &[]), &[], &["quic/localhost:1".into()], 1).unwrap();
        std::fs::copy(other.dir().join("reader-r.pem"), dir.join("reader-r.pem")).unwrap();
        assert!(ca.identities().unwrap_err().to_string().contains("not signed by this authority"));
        let _ = std::fs::remove_dir_all(&dir);
        let _ = std::fs::remove_dir_all(other.dir());
    }

    #[test]
    fn what_is_secure_and_what_is_loopback() {
        let c = |j: &str| {
            let mut c = zenoh::Config::default();
            for (k, v) in serde_json::from_str::<serde_json::Map<String, Value>>(j).unwrap() {
                c.insert_json5(&k, &v.to_string()).unwrap();
            }
            c
        };
        let peer =
            c(r#"{"mode": "peer", "listen/endpoints": ["tcp/127.0.0.1:0"], "scouting/multicast/enabled": false}"#);
        assert!(check_secure(&peer).unwrap_err().contains("peer mode"));
        assert!(loopback_only(&peer).is_ok());
        let lan =
            c(r#"{"mode": "client", "connect/endpoints": ["tcp/10.0.0.2:7447"], "scouting/multicast/enabled": false}"#);
        assert!(loopback_only(&lan).unwrap_err().contains("10.0.0.2"));
        let v6 =
            c(r#"{"mode": "client", "connect/endpoints": ["tcp/[::1]:7447"], "scouting/multicast/enabled": false}"#);
        assert!(loopback_only(&v6).is_ok());
    }
}
