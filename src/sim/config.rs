//! The simulator's settings: a scene, its radios and their errors (`configs/presets/*.toml`,
//! embedded), and the errors of a config that cannot be used.

use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    pub nodes: usize,
    pub anchors: usize,
    /// Extent of the deployment (x, y, z) in metres.
    pub area_m: [f64; 3],
    /// Number of floors; nodes sit `node_height_m` above each floor. 0 = free 3D volume.
    pub floors: usize,
    pub floor_height_m: f64,
    pub node_height_m: f64,
    /// Interior wall planes x = c and y = c (building preset).
    pub walls_x_m: Vec<f64>,
    pub walls_y_m: Vec<f64>,
    /// Probability that an unobstructed link is NLOS anyway (foliage, bodies, vehicles).
    pub random_nlos_prob: f64,
    pub radio_range_m: f64,
    pub max_neighbors: usize,
    pub los_range_std_m: f64,
    /// NLOS: bias ~ Exp(mean) per obstruction, plus Gaussian spread.
    pub nlos_bias_mean_m: f64,
    pub nlos_range_std_m: f64,
    pub aoa_std_deg: f64,
    pub nlos_aoa_std_deg: f64,
    pub fov_deg: f64,
    /// Spread of wrong (outside-FOV) angles below the FOV edge where radios pin them
    /// (`wrong_angles = "pinned"`).
    pub wrong_angle_pin_std_deg: f64,
    /// What a radio reports for a peer outside its field of view (see [`WrongAngles`]).
    pub wrong_angles: WrongAngles,
    /// `wrong_angles = "band"`: the band's edges relative to the field of view's edge (degrees
    /// inside it, degrees outside it).
    pub wrong_angle_band_deg: [f64; 2],
    /// Anchors are surveyed to this accuracy (m, per axis): their records say `std_m` and give a
    /// position off the truth by that much; 0: exact, no `std_m`.
    pub anchor_std_m: f64,
    pub packet_loss: f64,
    pub roll_pitch_std_deg: f64,
    /// Fraction of nodes with an IMU (attitude records).
    pub imu_fraction: f64,
    pub imu_std_deg: f64,
    /// Radios report `los` (their own LOS/NLOS classification), right with this probability.
    pub los_detection_accuracy: f64,
    /// Nodes whose position is known (anchors) are spread over the hull when true.
    pub anchors_on_hull: bool,
    /// Floors between two nodes obstruct the link.
    pub slabs_obstruct: bool,
    pub seed: u64,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            nodes: 6,
            anchors: 0,
            area_m: [6.0, 8.0, 2.5],
            floors: 0,
            floor_height_m: 4.0,
            node_height_m: 1.2,
            walls_x_m: Vec::new(),
            walls_y_m: Vec::new(),
            random_nlos_prob: 0.0,
            radio_range_m: 30.0,
            max_neighbors: 8,
            los_range_std_m: 0.10,
            nlos_bias_mean_m: 0.4,
            nlos_range_std_m: 0.3,
            aoa_std_deg: 3.0,
            nlos_aoa_std_deg: 8.0,
            fov_deg: 60.0,
            wrong_angle_pin_std_deg: 2.0,
            wrong_angles: WrongAngles::Pinned,
            wrong_angle_band_deg: [10.0, 6.0],
            anchor_std_m: 0.0,
            packet_loss: 0.05,
            roll_pitch_std_deg: 5.0,
            imu_fraction: 1.0,
            imu_std_deg: 1.0,
            los_detection_accuracy: 0.9,
            anchors_on_hull: true,
            slabs_obstruct: true,
            seed: 1,
        }
    }
}

/// What an array reports for a peer outside its field of view.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WrongAngles {
    /// Pinned just inside the edge, `|N(0, wrong_angle_pin_std_deg)|` in from it.
    #[default]
    Pinned,
    /// Anywhere in a band around the edge (`wrong_angle_band_deg`): inside and outside it.
    Band,
    /// A two-antenna array's front–back fold: a peer behind at azimuth `a` is reported at
    /// `π − a` in front; what is still out of view (elevation, sides) falls in the band.
    Folded,
    /// Uniform garbage over the field of view.
    Uniform,
}

pub const PRESETS: [(&str, &str); 5] = [
    ("room", include_str!("../../configs/presets/room.toml")),
    ("building", include_str!("../../configs/presets/building.toml")),
    ("campus", include_str!("../../configs/presets/campus.toml")),
    ("field50", include_str!("../../configs/presets/field50.toml")),
    ("city", include_str!("../../configs/presets/city.toml")),
];

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("unknown preset '{0}' (known: room, building, campus, field50, city)")]
    UnknownPreset(String),
    #[error("preset '{name}': {source}")]
    BadPreset { name: String, source: toml::de::Error },
    #[error("invalid simulation config: {0}")]
    Invalid(String),
}

/// The city preset at `nodes` (its density kept) with `anchors` anchors and `seed`.
pub fn city(nodes: usize, anchors: usize, seed: u64) -> Result<SimConfig, SimError> {
    let mut cfg = SimConfig::preset("city")?.with_city_density(nodes);
    cfg.anchors = anchors;
    cfg.seed = seed;
    Ok(cfg)
}

impl SimConfig {
    pub fn preset(name: &str) -> Result<Self, SimError> {
        let text = PRESETS.iter().find(|p| p.0 == name).ok_or_else(|| SimError::UnknownPreset(name.into()))?.1;
        toml::from_str(text).map_err(|source| SimError::BadPreset { name: name.into(), source })
    }

    /// City preset scaled to `nodes` at constant density (100,000 per 1,500 m × 1,500 m).
    pub fn with_city_density(mut self, nodes: usize) -> Self {
        let side = 1500.0 * (nodes as f64 / 100_000.0).sqrt();
        self.nodes = nodes;
        self.area_m[0] = side;
        self.area_m[1] = side;
        self
    }

    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |m: &str| Err(SimError::Invalid(m.into()));
        if self.nodes < 2 {
            return bad("nodes must be >= 2");
        }
        if self.anchors > self.nodes {
            return bad("anchors must be <= nodes");
        }
        if self.area_m.iter().any(|a| !a.is_finite() || *a < 0.0) {
            return bad("area_m must be finite and >= 0");
        }
        if !(0.0..=1.0).contains(&self.packet_loss) || !(0.0..=1.0).contains(&self.imu_fraction) {
            return bad("probabilities must be in [0, 1]");
        }
        if self.radio_range_m <= 0.0 || self.los_range_std_m < 0.0 || self.aoa_std_deg < 0.0 {
            return bad("radio_range_m must be > 0 and noise levels >= 0");
        }
        Ok(())
    }
}

impl SimConfig {
    /// The same scenario with Gaussian noise only: no obstructions, no random NLOS.
    pub fn los_only(mut self) -> Self {
        self.walls_x_m.clear();
        self.walls_y_m.clear();
        // keep the floor layout for node heights, but slabs no longer obstruct
        self.slabs_obstruct = false;
        self.random_nlos_prob = 0.0;
        self.los_detection_accuracy = 1.0;
        self
    }
}
