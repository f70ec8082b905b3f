//! arm-ctl (100 Hz): flies the 7-DoF arm. Holds the pre-grasp posture until the hover has
//! settled, then runs the grasp sequence (approach, reach only while the target is inside the
//! operational space Ω, close, lift, retreat) with an end-effector PID, inverse velocity
//! kinematics compensating the estimated body motion (30) and redundancy resolution (31).
//! Publishes joint velocity / gripper commands and r_oc(q) with the grasp status.

use aerograsp_bus::Topic;
use aerograsp_control::quaternion_from_wxyz;
use aerograsp_manipulation::{ArmController, ArmInput, GraspPhase, GripperState};
use aerograsp_models::arm::{com_offset, JointVector};
use aerograsp_runtime::{Cycle, ServiceArgs, ServiceContext};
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

pub fn run(args: ServiceArgs) -> Result<()> {
    let mut ctx = ServiceContext::start(args)?;
    let ens = ctx.ensemble.clone();
    let mut controller = ArmController::new(ens.arm_ctl, ens.vehicle.clone())
        .map_err(|e| anyhow!("arm_ctl: {e}"))?;
    let params = ens.vehicle.clone();
    let max_age = (ens.control.max_input_age_ms * 1e6) as u64;
    let dt = 1.0 / ctx.process.timing.rate_hz;
    // The grasp sequence starts once the take-off trajectory has ended.
    let start_s = ens
        .scenario
        .grasp_start_s
        .unwrap_or(ens.scenario.takeoff_start_s + ens.scenario.takeoff_duration_s + 2.0);
    let mut state_sub = ctx.bus.subscriber::<VehicleState>()?;
    let mut joints_sub = ctx.bus.subscriber::<JointState>()?;
    let mut target_sub = ctx.bus.subscriber::<TargetPose>()?;
    let mut cmd_pub = ctx.bus.publisher::<JointCommand>()?;
    let mut status_pub = ctx.bus.publisher::<ArmStatus>()?;
    let hop_state = ctx.register_hop(VehicleState::NAME);
    let hop_joints = ctx.register_hop(JointState::NAME);
    let hop_target = ctx.register_hop(TargetPose::NAME);
    let mut rejects = RejectCounters::default();
    let mut epoch: Option<u64> = None;

    ctx.run_loop(|ctx, cycle: &Cycle| {
        let now = cycle.now_ns;
        let t0 = *epoch.get_or_insert(cycle.scheduled_ns);
        let t_s = (cycle.scheduled_ns - t0) as f64 / 1e9;
        let Some(js) = ctx.latest(&mut joints_sub, hop_joints)? else {
            return Ok(());
        };
        if let Err(r) = js.validate(now, max_age) {
            rejects.count(r);
            ctx.rejected_samples = rejects.total();
            return Ok(());
        }
        let q = JointVector::from(js.position_rad);
        let state = ctx
            .latest(&mut state_sub, hop_state)?
            .filter(|s| s.validate(now, max_age).is_ok());
        let target = ctx
            .latest(&mut target_sub, hop_target)?
            .filter(|t| t.validate(now, 10 * max_age).is_ok());
        let (velocity, gripper_close, phase, inside, r_oc) = match (state, target) {
            (Some(st), Some(tp)) if t_s >= start_s => {
                let attitude = quaternion_from_wxyz(&st.attitude_wxyz);
                let target_world = Vector3::from(tp.position_m);
                let target_body = attitude
                    .inverse_transform_vector(&(target_world - Vector3::from(st.position_m)));
                let cmd = controller.step(
                    dt,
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
                        held: tp.held != 0,
                    },
                );
                (
                    cmd.joint_velocity_radps,
                    cmd.gripper_close,
                    phase_code(cmd.phase),
                    cmd.target_inside,
                    cmd.r_oc_body,
                )
            }
            // Before the sequence (or without state/target): hold the posture, gripper open.
            _ => (
                [0.0; 7],
                false,
                arm_phase::IDLE,
                false,
                com_offset(&q, &params),
            ),
        };
        let stamp = js.header.t_sample_ns;
        cmd_pub.publish(
            JointCommand {
                velocity_radps: velocity,
                gripper_close: gripper_close as u32,
                ..Default::default()
            },
            stamp,
            ctx.now_ns(),
        )?;
        status_pub.publish(
            ArmStatus {
                com_offset_m: r_oc.into(),
                phase,
                target_in_workspace: inside as u32,
                workspace_exits: controller.grasp().workspace_exits() as u64,
                ..Default::default()
            },
            stamp,
            ctx.now_ns(),
        )?;
        ctx.rejected_samples = rejects.total();
        Ok(())
    })
}
