//! `aerograsp service KIND ...`: run one built-in service in this process.

use std::path::PathBuf;

use aerograsp_config::ServiceKind;
use aerograsp_runtime::ServiceArgs;
use clap::Args;

use super::{ModeArg, SchedArg};

#[derive(Args, Debug)]
pub struct ServiceCmd {
    /// plant-sim, state-estimator, attitude-ctl, position-ctl, wind-observer or arm-ctl
    pub kind: String,
    #[arg(long)]
    pub config: PathBuf,
    #[arg(long)]
    pub process: String,
    #[arg(long)]
    pub prefix: String,
    #[arg(long, value_enum)]
    pub mode: ModeArg,
    #[arg(long)]
    pub seed: u64,
    #[arg(long)]
    pub duration: f64,
    #[arg(long)]
    pub generation: u32,
    #[arg(long)]
    pub run_dir: PathBuf,
    #[arg(long)]
    pub profile: bool,
    #[arg(long, value_enum)]
    pub sched: Option<SchedArg>,
    /// Run as this `[[variant]]` of the process's role.
    #[arg(long)]
    pub variant: Option<String>,
    /// Take run state and table only from this process (the supervisor, by the pid iceoryx2
    /// records); without it, from any process (a service started by hand).
    #[arg(long)]
    pub supervisor_pid: Option<u32>,
    /// Real time: the SCHED_FIFO priority of the supervisor's placement plan (instead of the
    /// file's).
    #[arg(long)]
    pub priority: Option<i32>,
    /// Real time: the CPUs of the supervisor's placement plan (instead of the file's).
    #[arg(long, value_delimiter = ',')]
    pub cpus: Option<Vec<usize>>,
    /// Play this process's recorded outputs back from this folder of tracks (a recording
    /// split per publisher) instead of running the service (`aerograsp replay` starts the
    /// processes it does not test this way).
    #[arg(long, value_name = "DIR")]
    pub play_back: Option<PathBuf>,
}

/// `aerograsp probe ...`: the reference probe (spawned by `aerograsp profile`).
#[derive(Args, Debug)]
pub struct ProbeCmd {
    #[arg(long)]
    pub rate_hz: f64,
    #[arg(long, value_enum, default_value = "other")]
    pub sched: SchedArg,
    #[arg(long, default_value_t = 50)]
    pub priority: i32,
    #[arg(long = "cpu")]
    pub cpus: Vec<usize>,
    #[arg(long)]
    pub lock_memory: bool,
    #[arg(long = "catch-up", default_value_t = 0)]
    pub catch_up_cycles: u64,
    #[arg(long)]
    pub out: PathBuf,
    /// The ensemble this probe runs beside (so it can be found by its command line).
    #[arg(long)]
    pub prefix: Option<String>,
}

pub fn run_probe(c: ProbeCmd) -> i32 {
    if !(c.rate_hz.is_finite() && c.rate_hz > 0.0) {
        tracing::error!("--rate-hz must be positive");
        return 2;
    }
    let args = aerograsp_runtime::probe::ProbeArgs {
        rate_hz: c.rate_hz,
        sched: c.sched.into(),
        priority: c.priority,
        cpus: c.cpus,
        lock_memory: c.lock_memory,
        catch_up_cycles: c.catch_up_cycles,
        out: c.out,
    };
    match aerograsp_runtime::probe::run(args) {
        Ok(()) => 0,
        Err(e) => {
            tracing::error!("probe: {e:#}");
            1
        }
    }
}

pub fn run(c: ServiceCmd) -> i32 {
    let Some(kind) = ServiceKind::parse(&c.kind) else {
        tracing::error!("unknown service {:?}", c.kind);
        return 2;
    };
    let name = c.process.clone();
    let args = ServiceArgs {
        config: c.config,
        process: c.process,
        prefix: c.prefix,
        mode: c.mode.into(),
        seed: c.seed,
        duration_s: c.duration,
        generation: c.generation,
        run_dir: c.run_dir,
        profile: c.profile,
        sched: c.sched.map(Into::into),
        variant: c.variant,
        supervisor_pid: c.supervisor_pid,
        planned_priority: c.priority,
        planned_cpus: c.cpus,
        play_back: c.play_back,
    };
    let result = match args.play_back.clone() {
        Some(tracks) => aerograsp_playback::run(args, kind, &tracks),
        None => run_kind(kind, args),
    };
    match result {
        Ok(()) => 0,
        Err(e) => {
            tracing::error!("{name}: {e:#}");
            1
        }
    }
}

fn run_kind(kind: ServiceKind, args: ServiceArgs) -> anyhow::Result<()> {
    match kind {
        ServiceKind::PlantSim => plant_sim::run(args),
        ServiceKind::StateEstimator => state_estimator::run(args),
        ServiceKind::AttitudeCtl => attitude_ctl::run(args),
        ServiceKind::PositionCtl => position_ctl::run(args),
        ServiceKind::WindObserver => wind_observer::run(args),
        ServiceKind::ArmCtl => arm_ctl::run(args),
        ServiceKind::MavlinkBridge => mavlink_bridge::run(args),
        ServiceKind::MocapUdp => mocap_udp::run(args),
    }
}
