//! `swarmloc certs`: a swarm's certificate authority and the identities of its processes, with
//! the zenoh configurations that use them (see `swarmloc::transport::auth`).

use crate::table::table;
use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use std::path::PathBuf;
use swarmloc::transport::auth::{AuthRole, Authority, Identity};

#[derive(Args, Debug)]
pub struct CertsCmd {
    #[command(subcommand)]
    pub command: CertsCommand,
}

#[derive(Subcommand, Debug)]
pub enum CertsCommand {
    /// Make a swarm's certificate authority in DIR (ca.pem, ca.key; never replaces one).
    Init(InitArgs),
    /// Issue one process's certificate, key and zenoh configuration (DIR/<role>-<id>.json5);
    /// every router's configuration in DIR is rewritten with the access control of all
    /// identities issued so far (restart routers to admit a new one).
    Issue(IssueArgs),
    /// The identities issued in DIR, read from their certificates.
    List(ListArgs),
}

#[derive(Args, Debug)]
pub struct InitArgs {
    #[arg(long)]
    pub dir: PathBuf,
    #[arg(long)]
    pub swarm: String,
}

#[derive(Args, Debug)]
pub struct IssueArgs {
    #[arg(long)]
    pub dir: PathBuf,
    /// agent (publishes its nodes' measurements), leader (plans, solutions, poses), reader
    /// (subscribes only), or router
    #[arg(long)]
    pub role: String,
    #[arg(long)]
    pub id: String,
    /// The nodes an agent speaks for (comma-separated)
    #[arg(long, value_delimiter = ',')]
    pub nodes: Vec<String>,
    /// A router's host names or IP addresses (as clients connect to it)
    #[arg(long, value_delimiter = ',', default_value = "localhost,127.0.0.1")]
    pub name: Vec<String>,
    /// Where a client connects, or a router listens (QUIC: mutual TLS 1.3 over UDP) [default:
    /// quic/localhost:7448 for clients, quic/0.0.0.0:7448 for a router]
    #[arg(long)]
    pub endpoint: Vec<String>,
    /// Validity in days
    #[arg(long, default_value_t = 365)]
    pub days: u32,
}

#[derive(Args, Debug)]
pub struct ListArgs {
    #[arg(long)]
    pub dir: PathBuf,
}

pub fn run(c: CertsCmd) -> Result<()> {
    match c.command {
        CertsCommand::Init(a) => {
            let ca = Authority::init(&a.dir, &a.swarm)?;
            println!("certificate authority of swarm '{}': {}", a.swarm, ca.ca_path().display());
            println!("keep {} secret: whoever holds it can issue identities", a.dir.join("ca.key").display());
        }
        CertsCommand::Issue(a) => {
            let ca = Authority::open(&a.dir).with_context(|| format!("no authority in {}", a.dir.display()))?;
            let role = AuthRole::parse(&a.role)
                .with_context(|| format!("--role must be agent, leader, reader or router (got '{}')", a.role))?;
            let endpoints = if a.endpoint.is_empty() {
                vec![if role == AuthRole::Router { "quic/0.0.0.0:7448" } else { "quic/localhost:7448" }.to_string()]
            } else {
                a.endpoint.clone()
            };
            let names = if role == AuthRole::Router { a.name.clone() } else { Vec::new() };
            let issued = ca.issue(&Identity::new(role, &a.id, &a.nodes), &names, &endpoints, a.days)?;
            println!("{} {}: {}", role.as_str(), a.id, issued.certificate.display());
            if role == AuthRole::Router {
                println!("run it with: swarmloc router --zenoh-config {}", issued.config.display());
            } else {
                println!("its zenoh configuration: --zenoh-config {}", issued.config.display());
            }
        }
        CertsCommand::List(a) => {
            let ca = Authority::open(&a.dir)?;
            let rows: Vec<Vec<String>> = ca
                .identities()?
                .into_iter()
                .map(|i| {
                    let nodes = match i.nodes.len() {
                        0 => String::new(),
                        n if n <= 4 => i.nodes.join(","),
                        n => format!("{},… ({n})", i.nodes[..3].join(",")),
                    };
                    vec![i.role.as_str().to_string(), i.id.clone(), nodes]
                })
                .collect();
            println!("swarm '{}' ({})", ca.swarm, a.dir.display());
            print!("{}", table(&["role", "id", "nodes"], &rows));
        }
    }
    Ok(())
}
