//! arm-ctl (100 Hz): flies the 7-DoF arm. Holds the pre-grasp posture until the hover has
//! settled, then runs the grasp sequence (approach, reach only while the target is inside the
//! operational space Ω, close, lift, retreat) with an end-effector PID, inverse velocity
//! kinematics compensating the estimated body motion (30) and redundancy resolution (31).
//! Publishes joint velocity / gripper commands and r_oc(q) with the grasp status.

use aerograsp_bus::Publisher;
use aerograsp_control::quaternion_from_wxyz;
use aerograsp_manipulation::{ArmController, ArmInput, GraspPhase, GripperState};
use aerograsp_models::arm::{com_offset, tool_pose_body, JointVector};
use aerograsp_models::VehicleParams;
use aerograsp_runtime::{Counting, Cycle, Input, Service, ServiceArgs, ServiceContext};
use aerograsp_samples::*;
use anyhow::{anyhow, Result};
use nalgebra::Vector3;

/// ArmStatus.phase code of a grasp phase.
pub fn phase_code(p: GraspPhase) -> u32 {
    match p {
        GraspPhase::Approach => arm_phase::APPROACH,
        GraspPhase::Reach => arm_phase::REACH,
        GraspPhase::Close => arm_phase::CLOSE,
        GraspPhase::Lift => arm_phase::LIFT,
        GraspPhase::Retreat => arm_phase::RETREAT,
        GraspPhase::Done => arm_phase::DONE,
        GraspPhase::Failed(_) => arm_phase::FAILED,
        GraspPhase::Refused => arm_phase::REFUSED,
    }
}

/// ArmStatus.fail_reason code of a phase (0 unless it failed).
pub fn fail_code(p: GraspPhase) -> u32 {
    match p {
        GraspPhase::Failed(r) => r.code(),
        _ => arm_fail::NONE,
    }
}

pub fn run(args: ServiceArgs) -> Result<()> {
    aerograsp_runtime::run::<ArmCtl>(args)
}

pub struct ArmCtl {
    /// The arm's own joints: without a usable joint state the cycle publishes nothing.
    joints: Input<JointState>,
    /// Vehicle state and target are optional: without them the arm holds its posture, and
    /// their refusals are not counted (only the joints' are).
    state: Input<VehicleState>,
    target: Input<TargetPose>,
    cmd_pub: Publisher<JointCommand>,
    status_pub: Publisher<ArmStatus>,
    controller: ArmController,
    params: VehicleParams,
    /// `target.sensed`: the hold is judged from what arm-ctl senses, not the plant's flag.
    sensed_target: bool,
    dt_s: f64,
    /// Mission time at which the grasp sequence starts.
    start_s: f64,
    epoch_ns: Option<u64>,
}

impl Service for ArmCtl {
    fn start(ctx: &mut ServiceContext) -> Result<Self> {
        let ens = ctx.ensemble.clone();
        let controller = ArmController::new(ens.arm_ctl, ens.vehicle.clone())
            .map_err(|e| anyhow!("arm_ctl: {e}"))?;
        let max_age = ctx.max_input_age_ns();
        let start_s = ens.scenario.grasp_start_s();
        Ok(Self {
            state: Input::new(ctx, max_age)?.counting(Counting::Never),
            joints: Input::new(ctx, max_age)?,
            // The target moves slowly; an older pose still says where it is.
            target: Input::new(ctx, 10 * max_age)?.counting(Counting::Never),
            cmd_pub: ctx.bus.publisher()?,
            status_pub: ctx.bus.publisher()?,
            controller,
            sensed_target: ens.target.sensed,
            params: ens.vehicle,
            dt_s: 1.0 / ctx.process.timing.rate_hz,
            start_s,
            epoch_ns: None,
        })
    }

    fn step(&mut self, ctx: &mut ServiceContext, cycle: &Cycle) -> Result<()> {
        let now = cycle.now_ns;
        let t0 = *self.epoch_ns.get_or_insert(cycle.scheduled_ns);
        let t_s = (cycle.scheduled_ns - t0) as f64 / 1e9;
        let Some(js) = ctx.fresh(&mut self.joints, now)? else {
            return Ok(());
        };
        let q = JointVector::from(js.position_rad);
        let state = ctx.fresh(&mut self.state, now)?;
        let target = ctx.fresh(&mut self.target, now)?;
        let (velocity, gripper_close, phase, fail_reason, inside, r_oc) = match (state, target) {
            (Some(st), Some(tp)) if t_s >= self.start_s => {
                let attitude = quaternion_from_wxyz(&st.attitude_wxyz);
                let target_world = Vector3::from(tp.position_m);
                let target_body = attitude
                    .inverse_transform_vector(&(target_world - Vector3::from(st.position_m)));
                let held = if self.sensed_target {
                    let ee = tool_pose_body(&q, &self.params.arm).position_body_m;
                    self.controller.config().grasp.sensed_hold(
                        js.gripper_opening_m,
                        &target_body,
                        &ee,
                    )
                } else {
                    tp.held != 0
                };
                let cmd = self.controller.step(
                    self.dt_s,
                    &ArmInput {
                        q,
                        q_dot_meas: JointVector::from(js.velocity_radps),
                        body_velocity_world: Vector3::from(st.velocity_mps),
                        body_rate_body: Vector3::from(st.body_rate_radps),
                        attitude,
                        target_world,
                        target_body,
                        gripper: GripperState {
                            opening_m: js.gripper_opening_m,
                            closed: js.gripper_opening_m < 0.002,
                        },
                        held,
                    },
                );
                (
                    cmd.joint_velocity_radps,
                    cmd.gripper_close,
                    phase_code(cmd.phase),
                    fail_code(cmd.phase),
                    cmd.target_inside,
                    cmd.r_oc_body,
                )
            }
            // Before the sequence (or without state/target): hold the posture, gripper open.
            _ => (
                [0.0; 7],
                false,
                arm_phase::IDLE,
                arm_fail::NONE,
                false,
                com_offset(&q, &self.params),
            ),
        };
        let stamp = js.header.t_sample_ns;
        self.cmd_pub.publish(
            JointCommand {
                velocity_radps: velocity,
                gripper_close: gripper_close as u32,
                ..Default::default()
            },
            stamp,
            ctx.now_ns(),
        )?;
        self.status_pub.publish(
            ArmStatus {
                com_offset_m: r_oc.into(),
                phase,
                target_in_workspace: inside as u32,
                workspace_exits: self.controller.grasp().workspace_exits() as u64,
                fail_reason,
                grasp_policy: self.controller.grasp().policy().code(),
                ..Default::default()
            },
            stamp,
            ctx.now_ns(),
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use aerograsp_manipulation::FailReason;

    #[test]
    fn every_fail_reason_has_a_telemetry_name() {
        for (r, name) in [
            (FailReason::TargetLeftWorkspace, "target_left_workspace"),
            (FailReason::ReachTimeout, "reach_timeout"),
            (FailReason::GraspMissed, "grasp_missed"),
            (FailReason::GripperTimeout, "gripper_timeout"),
            (FailReason::ObjectDropped, "object_dropped"),
            (FailReason::LiftTimeout, "lift_timeout"),
            (FailReason::RetreatTimeout, "retreat_timeout"),
        ] {
            assert_eq!(arm_fail::name(fail_code(GraspPhase::Failed(r))), name);
        }
        assert_eq!(fail_code(GraspPhase::Done), arm_fail::NONE);
        assert_eq!(arm_fail::name(arm_fail::NONE), "");
    }
}
