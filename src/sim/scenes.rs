//! Scenes drawn at random from wide ranges of layout, radio and error model, so that the
//! solver is measured on data it was not tuned to (`swarmloc bench robustness`).
//!
//! Each scene is a [`SimConfig`] drawn from its own seeded stream: a layout (floors of a
//! building, an open 3D volume, or a city block), 30–2,000 nodes, 6–16 peers, an array field
//! of view of 45–90°, angle σ 1–8° (NLOS 8–40°: multipath), a behaviour out of view (pinned in
//! a band from FOV − 10° to FOV + 6°, folded front–back, or uniform garbage), an NLOS share of
//! 0–90 %, a bias mean of 0.2–1 m, LOS flags right 50–100 % of the time, roll/pitch up to 10°
//! with IMU noise 0.5–2°, packet loss 0–20 %, and 0–15 anchors, hard or soft (σ up to 0.1 m).

use super::config::{SimConfig, WrongAngles};
use rand::{RngExt, SeedableRng};
use serde::Serialize;

/// The kind of space a scene fills.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Layout {
    /// Floors of a building: walls and slabs make links NLOS.
    Floors,
    /// An open volume: nodes anywhere in a box, NLOS at random (bodies, vehicles, foliage).
    Volume,
    /// A city block at the city preset's density.
    City,
}

/// One drawn scene: its simulation config and what was drawn, for the tables.
#[derive(Clone, Debug, Serialize)]
pub struct DrawnScene {
    pub index: usize,
    pub layout: Layout,
    pub nodes: usize,
    pub anchors: usize,
    /// The anchors' survey σ (m); 0: hard.
    pub anchor_std_m: f64,
    pub max_neighbors: usize,
    pub fov_deg: f64,
    pub aoa_std_deg: f64,
    pub nlos_aoa_std_deg: f64,
    pub wrong_angles: WrongAngles,
    pub random_nlos_prob: f64,
    pub nlos_bias_mean_m: f64,
    pub los_flag_accuracy: f64,
    pub roll_pitch_std_deg: f64,
    pub imu_std_deg: f64,
    pub packet_loss: f64,
    #[serde(skip)]
    pub sim: SimConfig,
}

/// Scene `index` of the set drawn from `seed`: the same pair always gives the same scene.
pub fn draw_scene(seed: u64, index: usize) -> DrawnScene {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ index as u64);
    let mut u = |lo: f64, hi: f64| lo + (hi - lo) * rng.random::<f64>();
    let layout = match (u(0.0, 3.0)) as usize {
        0 => Layout::Floors,
        1 => Layout::Volume,
        _ => Layout::City,
    };
    // log-uniform sizes: as many small scenes as large ones
    let nodes = (30f64.ln() + (2000f64 / 30.0).ln() * u(0.0, 1.0)).exp().round() as usize;
    let max_neighbors = u(6.0, 16.99) as usize;
    let fov_deg = u(45.0, 90.0);
    let aoa_std_deg = u(1.0, 8.0);
    let nlos_aoa_std_deg = u(8.0, 40.0);
    let wrong_angles = match (u(0.0, 3.0)) as usize {
        0 => WrongAngles::Band,
        1 => WrongAngles::Folded,
        _ => WrongAngles::Uniform,
    };
    let random_nlos_prob = u(0.0, 0.9);
    let nlos_bias_mean_m = u(0.2, 1.0);
    let los_flag_accuracy = u(0.5, 1.0);
    let roll_pitch_std_deg = u(0.0, 10.0);
    let imu_std_deg = u(0.5, 2.0);
    let packet_loss = u(0.0, 0.2);
    let anchors = (u(0.0, 15.99) as usize).min(nodes / 3);
    let anchor_std_m = if anchors > 0 && u(0.0, 1.0) < 0.5 { u(0.005, 0.1) } else { 0.0 };
    let base = SimConfig {
        nodes,
        anchors,
        max_neighbors,
        fov_deg,
        aoa_std_deg,
        nlos_aoa_std_deg,
        wrong_angles,
        wrong_angle_band_deg: [10.0, 6.0],
        random_nlos_prob,
        nlos_bias_mean_m,
        nlos_range_std_m: u(0.1, 0.4),
        los_detection_accuracy: los_flag_accuracy,
        roll_pitch_std_deg,
        imu_std_deg,
        imu_fraction: 1.0,
        packet_loss,
        anchor_std_m,
        seed: seed ^ (index as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F),
        ..SimConfig::default()
    };
    let sim = match layout {
        Layout::Floors => {
            // 2–5 floors of halls 15–25 m long; about 150 m² of floor per node on each floor
            let floors = u(2.0, 5.99) as usize;
            let per_floor = (nodes as f64 / floors as f64).max(1.0);
            let area = 150.0 * per_floor;
            let aspect = u(1.5, 3.0);
            let (ax, ay) = ((area * aspect).sqrt(), (area / aspect).sqrt());
            let hall = u(15.0, 25.0);
            let walls_x_m = (1..).map(|k| k as f64 * hall).take_while(|&w| w < ax - 1.0).collect();
            let floor_height_m = u(3.5, 4.5);
            SimConfig {
                area_m: [ax, ay, floors as f64 * floor_height_m],
                floors,
                floor_height_m,
                node_height_m: 1.2,
                walls_x_m,
                radio_range_m: 30.0,
                // walls and slabs make most links NLOS already
                random_nlos_prob: 0.3 * random_nlos_prob,
                ..base
            }
        }
        Layout::Volume => {
            // a box 10–50 m tall, about 2,000 m³ per node (the campus preset's density)
            let height = u(10.0, 50.0);
            let side = (2000.0 * nodes as f64 / height).sqrt();
            SimConfig { area_m: [side, side, height], floors: 0, radio_range_m: 40.0, ..base }
        }
        Layout::City => {
            let city = super::city(nodes, anchors, base.seed).unwrap_or_default();
            SimConfig { area_m: city.area_m, floors: 0, radio_range_m: city.radio_range_m, ..base }
        }
    };
    DrawnScene {
        index,
        layout,
        nodes,
        anchors,
        anchor_std_m,
        max_neighbors,
        fov_deg,
        aoa_std_deg,
        nlos_aoa_std_deg,
        wrong_angles,
        random_nlos_prob: sim.random_nlos_prob,
        nlos_bias_mean_m,
        los_flag_accuracy,
        roll_pitch_std_deg,
        imu_std_deg,
        packet_loss,
        sim,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scenes_are_repeatable_and_span_the_ranges() {
        let a = draw_scene(1, 7);
        let b = draw_scene(1, 7);
        assert_eq!(a.sim, b.sim);
        let scenes: Vec<DrawnScene> = (0..100).map(|k| draw_scene(1, k)).collect();
        assert!(scenes.iter().all(|s| (30..=2000).contains(&s.nodes) && s.sim.validate().is_ok()));
        for layout in [Layout::Floors, Layout::Volume, Layout::City] {
            assert!(scenes.iter().any(|s| s.layout == layout), "{layout:?} never drawn");
        }
        for w in [WrongAngles::Band, WrongAngles::Folded, WrongAngles::Uniform] {
            assert!(scenes.iter().any(|s| s.wrong_angles == w), "{w:?} never drawn");
        }
        assert!(scenes.iter().any(|s| s.anchor_std_m > 0.0) && scenes.iter().any(|s| s.anchors == 0));
        assert!(scenes.iter().any(|s| s.nodes < 60) && scenes.iter().any(|s| s.nodes > 1000));
    }
}
