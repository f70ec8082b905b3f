//! Channels derived for viewers, written beside the topics: the vehicle's pose and frames in
//! Foxglove's well-known schemas (its 3-D panel draws them), and the paper's evaluation
//! figures as the plots of Figures 8–10 show them (position and yaw error, the target seen
//! from the vehicle against the operational space Ω). They are not topics of the bus: no
//! process publishes them, they carry no sample header, and nothing counts, compares or plays
//! them back. The layout in deploy/foxglove-layout.json opens them.

use aerograsp_samples::{AttitudeSetpoint, GroundTruth, TargetPose};
use anyhow::Result;
use serde::Serialize;
use serde_json::{json, Value};

/// `/view/...` channel names (VIEW_TOPICS[i] is channel `i` of [`Views`]).
pub const VIEW_TOPICS: &[&str] = &[
    "/view/tf",
    "/view/pose",
    "/view/target",
    "/view/error",
    "/view/omega",
];

/// A point in NED as world (z up) sees it: [`NED_IN_WORLD_XYZW`] applied, x and y swapped and z
/// flipped.
fn ned_to_world(p: &[f64; 3]) -> [f64; 3] {
    [p[1], p[0], -p[2]]
}

/// NED (the ensemble's world, z down) as seen from Foxglove's z-up "world": a half turn about
/// the axis (1, 1, 0)/√2, which swaps x and y and flips z.
const NED_IN_WORLD_XYZW: [f64; 4] = [
    std::f64::consts::FRAC_1_SQRT_2,
    std::f64::consts::FRAC_1_SQRT_2,
    0.0,
    0.0,
];

#[derive(Serialize)]
pub struct Stamp {
    sec: u64,
    nsec: u64,
}

fn stamp(ns: u64) -> Stamp {
    Stamp {
        sec: ns / 1_000_000_000,
        nsec: ns % 1_000_000_000,
    }
}

#[derive(Serialize)]
pub struct V3 {
    x: f64,
    y: f64,
    z: f64,
}

fn vec3(v: &[f64; 3]) -> V3 {
    V3 {
        x: v[0],
        y: v[1],
        z: v[2],
    }
}

#[derive(Serialize)]
pub struct Q {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}

/// (w, x, y, z) → Foxglove's {x, y, z, w}.
fn quat(q: &[f64; 4]) -> Q {
    Q {
        x: q[1],
        y: q[2],
        z: q[3],
        w: q[0],
    }
}

#[derive(Serialize)]
pub struct Transform {
    timestamp: Stamp,
    parent_frame_id: &'static str,
    child_frame_id: &'static str,
    translation: V3,
    rotation: Q,
}

#[derive(Serialize)]
pub struct Pose {
    position: V3,
    orientation: Q,
}

/// A `foxglove.PoseInFrame` in the `ned` frame at `t_ns`.
fn pose_in_ned(t_ns: u64, position: &[f64; 3], attitude_wxyz: &[f64; 4]) -> ViewMessage {
    ViewMessage::Pose {
        timestamp: stamp(t_ns),
        frame_id: "ned",
        pose: Pose {
            position: vec3(position),
            orientation: quat(attitude_wxyz),
        },
    }
}

/// One view message, typed (serialized straight into the writer's buffer: the recorder must
/// keep up with a lockstep run ~25× faster than real time).
#[derive(Serialize)]
#[serde(untagged)]
pub enum ViewMessage {
    Transforms {
        // Boxed: the other messages are a third its size (the writer thread's, not a loop's).
        transforms: Box<[Transform; 3]>,
    },
    Pose {
        timestamp: Stamp,
        frame_id: &'static str,
        pose: Pose,
    },
    Error {
        t_s: f64,
        position_error_cm: [f64; 3],
        position_error_norm_cm: f64,
        yaw_error_deg: f64,
        wind_mps: [f64; 3],
        wind_speed_mps: f64,
    },
    Omega {
        t_s: f64,
        distance_m: f64,
        yaw_deg: f64,
        pitch_deg: f64,
        held: u32,
        l_min_m: f64,
        l_max_m: f64,
        yaw_max_deg: f64,
        pitch_min_deg: f64,
        pitch_max_deg: f64,
    },
}

/// `v` (NED) in the body axes of the attitude (w, x, y, z), body → NED.
fn to_body(q: &[f64; 4], v: [f64; 3]) -> nalgebra::Vector3<f64> {
    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        q[0], q[1], q[2], q[3],
    ));
    q.inverse_transform_vector(&nalgebra::Vector3::from(v))
}

fn yaw_of(q: &[f64; 4]) -> f64 {
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

fn wrap(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    (a + std::f64::consts::PI).rem_euclid(t) - std::f64::consts::PI
}

/// Schema name, encoding-free JSON Schema of each view channel, in VIEW_TOPICS order.
pub fn schemas() -> Vec<(&'static str, Value)> {
    let number = json!({"type": "number"});
    let time = json!({"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}});
    let v3 = json!({"type": "object", "properties": {"x": number, "y": number, "z": number}});
    let q = json!({"type": "object", "properties": {"x": number, "y": number, "z": number, "w": number}});
    let transform = json!({"type": "object", "properties": {
        "timestamp": time, "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
        "translation": v3, "rotation": q}});
    let pose = json!({"type": "object", "properties": {
        "timestamp": time, "frame_id": {"type": "string"},
        "pose": {"type": "object", "properties": {"position": v3, "orientation": q}}}});
    let arr = |n: usize, what: &str| json!({"type": "array", "items": number, "minItems": n, "maxItems": n, "description": what});
    vec![
        (
            "foxglove.FrameTransforms",
            json!({"type": "object", "properties": {"transforms": {"type": "array", "items": transform}}}),
        ),
        ("foxglove.PoseInFrame", pose.clone()),
        ("foxglove.PoseInFrame", pose),
        (
            "aerograsp.view.Error",
            json!({"type": "object", "properties": {
            "t_s": number,
            "position_error_cm": arr(3, "ground truth − the position setpoint, NED, cm (Figure 8)"),
            "position_error_norm_cm": number,
            "yaw_error_deg": number,
            "wind_mps": arr(3, "the wind at the vehicle, NED (Figure 7)"),
            "wind_speed_mps": number}}),
        ),
        (
            "aerograsp.view.Omega",
            json!({"type": "object", "properties": {
            "t_s": number,
            "distance_m": {"type": "number", "description": "l: the target's distance from O (Figure 10)"},
            "yaw_deg": {"type": "number", "description": "the target's yaw seen from O, body axes"},
            "pitch_deg": {"type": "number", "description": "the target's pitch below the body x-axis (X-Z projection)"},
            "held": {"type": "integer"},
            "l_min_m": number, "l_max_m": number, "yaw_max_deg": number,
            "pitch_min_deg": number, "pitch_max_deg": number}}),
        ),
    ]
}

/// The newest samples a view needs, and the view channels' ids.
#[derive(Default)]
pub struct Views {
    pub channels: Vec<u16>,
    setpoint: Option<AttitudeSetpoint>,
    target: Option<TargetPose>,
}

impl Views {
    /// Messages to write for `sample` (a ground-truth sample yields the pose, frames, error
    /// and Ω views; others are only remembered): (channel index, log time, JSON).
    pub fn on<T: 'static>(
        &mut self,
        sample: &T,
        out: &mut Vec<(usize, u64, ViewMessage)>,
    ) -> Result<()> {
        let any = sample as &dyn std::any::Any;
        if let Some(s) = any.downcast_ref::<AttitudeSetpoint>() {
            self.setpoint = Some(*s);
        } else if let Some(t) = any.downcast_ref::<TargetPose>() {
            self.target = Some(*t);
            let t_ns = t.header.t_publish_ns;
            out.push((
                2,
                t_ns,
                pose_in_ned(t_ns, &t.position_m, &[1.0, 0.0, 0.0, 0.0]),
            ));
        } else if let Some(g) = any.downcast_ref::<GroundTruth>() {
            let t_ns = g.header.t_publish_ns;
            let t_s = t_ns as f64 * 1e-9;
            let [x, y, z, w] = NED_IN_WORLD_XYZW;
            out.push((
                0,
                t_ns,
                ViewMessage::Transforms {
                    transforms: Box::new([
                        Transform {
                            timestamp: stamp(t_ns),
                            parent_frame_id: "world",
                            child_frame_id: "ned",
                            translation: vec3(&[0.0; 3]),
                            rotation: Q { x, y, z, w },
                        },
                        Transform {
                            timestamp: stamp(t_ns),
                            parent_frame_id: "ned",
                            child_frame_id: "base_link",
                            translation: vec3(&g.position_m),
                            rotation: quat(&g.attitude_wxyz),
                        },
                        // The vehicle's position with world's axes (z up): the frame a 3-D view
                        // follows. Following base_link (FRD, z down) itself drew the scene
                        // upside down in Lichtblick, the ground above the vehicle.
                        Transform {
                            timestamp: stamp(t_ns),
                            parent_frame_id: "world",
                            child_frame_id: "base_level",
                            translation: vec3(&ned_to_world(&g.position_m)),
                            rotation: Q {
                                x: 0.0,
                                y: 0.0,
                                z: 0.0,
                                w: 1.0,
                            },
                        },
                    ]),
                },
            ));
            out.push((1, t_ns, pose_in_ned(t_ns, &g.position_m, &g.attitude_wxyz)));
            if let Some(sp) = &self.setpoint {
                let e = [0, 1, 2].map(|k| (g.position_m[k] - sp.position_setpoint_m[k]) * 100.0);
                let w = g.wind_mps;
                out.push((
                    3,
                    t_ns,
                    ViewMessage::Error {
                        t_s,
                        position_error_cm: e,
                        position_error_norm_cm: (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt(),
                        yaw_error_deg: wrap(yaw_of(&g.attitude_wxyz) - sp.euler_d_rad[2])
                            .to_degrees(),
                        wind_mps: w,
                        wind_speed_mps: (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt(),
                    },
                ));
            }
            if let Some(t) = &self.target {
                let rel = [0, 1, 2].map(|k| t.position_m[k] - g.position_m[k]);
                // Ω's own coordinates (arm-ctl's check), and its bounds beside them, so a plot
                // draws them as lines (Figure 10).
                let omega = aerograsp_manipulation::OperationalSpace::default();
                let c = omega.coordinates(&to_body(&g.attitude_wxyz, rel));
                out.push((
                    4,
                    t_ns,
                    ViewMessage::Omega {
                        t_s,
                        distance_m: c.distance_m,
                        yaw_deg: c.yaw_rad.to_degrees(),
                        pitch_deg: c.pitch_rad.to_degrees(),
                        held: t.held,
                        l_min_m: omega.l_min_m,
                        l_max_m: omega.l_max_m,
                        yaw_max_deg: omega.yaw_range_deg / 2.0,
                        pitch_min_deg: omega.pitch_min_deg,
                        pitch_max_deg: omega.pitch_max_deg,
                    },
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_level_frame_sits_where_the_frame_chain_puts_the_vehicle() {
        // world → ned rotates by NED_IN_WORLD_XYZW; base_link's origin in world is that
        // rotation of its NED position, which base_level must equal.
        let [x, y, z, w] = NED_IN_WORLD_XYZW;
        let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        let p = [0.21, -0.4, -1.5];
        let rotated = q * nalgebra::Vector3::from(p);
        let level = ned_to_world(&p);
        for k in 0..3 {
            assert!(
                (rotated[k] - level[k]).abs() < 1e-12,
                "{rotated} vs {level:?}"
            );
        }
        assert!(level[2] > 0.0, "1.5 m up in NED is z = +1.5 in world");
    }

    #[test]
    fn a_target_ahead_and_below_is_seen_at_its_pitch_whatever_the_yaw() {
        // Yawed 90° (nose east): a target 0.4 m east and 0.3 m below is straight ahead.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let yawed = [h, 0.0, 0.0, h];
        let b = to_body(&yawed, [0.0, 0.4, 0.3]);
        assert!((b.x - 0.4).abs() < 1e-12 && b.y.abs() < 1e-12 && (b.z - 0.3).abs() < 1e-12);
        assert!((yaw_of(&yawed) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((wrap(3.5 * std::f64::consts::PI) + 0.5 * std::f64::consts::PI).abs() < 1e-12);
    }
}
