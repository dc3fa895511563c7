//! A simulated scenario as the command line names it: a preset and its overrides. Every process
//! of a live run given the same arguments builds the same world.

use super::config::SimConfig;
use std::path::PathBuf;

#[derive(Clone, Debug, Default)]
#[cfg_attr(feature = "clap", derive(clap::Args))]
pub struct ScenarioArgs {
    /// room | building | campus | field50 | city
    #[cfg_attr(feature = "clap", arg(long, default_value = "building"))]
    pub preset: String,
    /// TOML file overriding preset fields (see configs/presets/*.toml).
    #[cfg_attr(feature = "clap", arg(long))]
    pub config: Option<PathBuf>,
    #[cfg_attr(feature = "clap", arg(long))]
    pub nodes: Option<usize>,
    #[cfg_attr(feature = "clap", arg(long))]
    pub anchors: Option<usize>,
    #[cfg_attr(feature = "clap", arg(long))]
    pub seed: Option<u64>,
    #[cfg_attr(feature = "clap", arg(long))]
    pub max_neighbors: Option<usize>,
    /// No NLOS links (Gaussian noise only), e.g. for the Cramér–Rao comparison.
    #[cfg_attr(feature = "clap", arg(long))]
    pub los_only: bool,
}

impl ScenarioArgs {
    /// The flags' overrides over `cfg` (the preset, with its file's fields already applied:
    /// `crate::io::scenario_config`).
    pub fn apply(&self, mut cfg: SimConfig) -> SimConfig {
        if let Some(n) = self.nodes {
            cfg = if self.preset == "city" { cfg.with_city_density(n) } else { SimConfig { nodes: n, ..cfg } };
        }
        if let Some(k) = self.anchors {
            cfg.anchors = k;
        }
        if let Some(s) = self.seed {
            cfg.seed = s;
        }
        if let Some(k) = self.max_neighbors {
            cfg.max_neighbors = k;
        }
        if self.los_only {
            cfg = cfg.los_only();
        }
        cfg
    }

    /// The same scenario as arguments for a child process.
    pub fn to_args(&self) -> Vec<String> {
        let mut v = vec!["--preset".to_string(), self.preset.clone()];
        let mut opt = |k: &str, x: Option<String>| {
            if let Some(x) = x {
                v.push(k.to_string());
                v.push(x);
            }
        };
        opt("--config", self.config.as_ref().map(|p| p.display().to_string()));
        opt("--nodes", self.nodes.map(|x| x.to_string()));
        opt("--anchors", self.anchors.map(|x| x.to_string()));
        opt("--seed", self.seed.map(|x| x.to_string()));
        opt("--max-neighbors", self.max_neighbors.map(|x| x.to_string()));
        if self.los_only {
            v.push("--los-only".into());
        }
        v
    }
}
