//! Between the interchange records (SPEC) and the wire: a batch as records, a record as a wire
//! range, a solver pose as a wire pose and back, and the rotation conventions of each side (a
//! unit quaternion (w, x, y, z) on the wire, yaw/pitch/roll `Rz·Ry·Rx` in pose records).

use super::wire::{MeasBatch, WirePose, WireRange};
use crate::model::format::{AnchorRecord, AttitudeRecord, PoseRecord, RangeRecord, Record};
use crate::model::geometry::{ypr_from_rotation, Mat3, Vec3};
use crate::solve::{NodePose, PriorPose};
use nalgebra::{Quaternion, Rotation3, UnitQuaternion};

impl MeasBatch {
    /// The batch as interchange records (SPEC `range`, `attitude`, `anchor`).
    pub fn records(&self) -> Vec<Record> {
        let mut out = Vec::with_capacity(self.ranges.len() + 2);
        if let Some(([x, y, z], std_m)) = self.anchor {
            out.push(Record::Anchor(AnchorRecord { id: self.node.clone(), x, y, z, std_m }));
        }
        if let Some((roll_rad, pitch_rad)) = self.attitude {
            out.push(Record::Attitude(AttitudeRecord {
                t: self.t,
                node: self.node.clone(),
                roll_rad,
                pitch_rad,
                yaw_rad: None,
            }));
        }
        out.extend(self.ranges.iter().map(|r| Record::Range(r.report.record(self.t, &self.node, &r.to))));
        out
    }
}

impl From<&RangeRecord> for WireRange {
    fn from(r: &RangeRecord) -> Self {
        WireRange { to: r.to.clone(), report: r.into() }
    }
}

pub fn quaternion_of(r: &Mat3) -> [f64; 4] {
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r));
    [q.w, q.i, q.j, q.k]
}

pub fn rotation_of(q: &[f64; 4]) -> Mat3 {
    UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3])).to_rotation_matrix().into_inner()
}

impl WirePose {
    pub fn from_node_pose(id: &str, p: &NodePose, subgraph: u32) -> Self {
        WirePose {
            id: id.to_string(),
            position: [p.position.x, p.position.y, p.position.z],
            rotation: p.rotation.as_ref().map(quaternion_of),
            roll_pitch: p.roll_pitch,
            std_m: p.std_m.filter(|s| s.is_finite()),
            subgraph,
            anchored: p.anchored,
        }
    }

    pub fn position(&self) -> Vec3 {
        Vec3::from(self.position)
    }

    pub fn prior(&self) -> PriorPose {
        PriorPose { position: self.position(), rotation: self.rotation.as_ref().map(rotation_of) }
    }

    /// The same node's record at `p`'s position and rotation (the rest kept).
    pub fn set_pose(&mut self, p: &PriorPose) {
        self.position = [p.position.x, p.position.y, p.position.z];
        self.rotation = p.rotation.as_ref().map(quaternion_of);
    }

    /// (yaw, pitch, roll) when known, else (None, pitch, roll) from the IMU.
    pub fn ypr(&self) -> (Option<f64>, Option<f64>, Option<f64>) {
        match (self.rotation, self.roll_pitch) {
            (Some(q), _) => {
                let (y, p, r) = ypr_from_rotation(&rotation_of(&q));
                (Some(y), Some(p), Some(r))
            }
            (None, Some((r, p))) => (None, Some(p), Some(r)),
            (None, None) => (None, None, None),
        }
    }

    pub fn record(&self, t: f64) -> PoseRecord {
        let (yaw_rad, pitch_rad, roll_rad) = self.ypr();
        PoseRecord {
            t,
            id: self.id.clone(),
            x: self.position[0],
            y: self.position[1],
            z: self.position[2],
            roll_rad,
            pitch_rad,
            yaw_rad,
            std_m: self.std_m,
            subgraph: format!("g{}", self.subgraph),
            anchored: self.anchored,
        }
    }
}
