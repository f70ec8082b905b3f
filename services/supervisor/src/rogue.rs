//! `aerograsp-rogue`: a foreign process on a flying ensemble's bus, for fault campaigns and
//! tests. It is what a buggy or hostile program of the same user could do through the iceoryx2
//! API: publish samples whose headers claim to be the controller in control (zero thrust, NaN),
//! the plant (IMU stamped 10 s ahead), replay captured rotor commands, forge the supervisor's
//! STOP and table, forge heartbeats, and flood the control channel. Consumers must refuse every
//! one of them (counted as `foreign_publisher`, the flood as refused requests) and the vehicle
//! must fly on. Nothing here is used by the product.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::ensemble::journal::{self, Entry, JOURNAL_FILE};
use crate::ensemble::run::default_run_dir;
use aerograsp_bus::{Bus, ControlClient, Publisher, Subscriber, Topic};
use aerograsp_config::{Ensemble, ServiceKind};
use aerograsp_protocol::*;
use aerograsp_runtime::monotonic_ns;
use aerograsp_samples::*;
use anyhow::{bail, Context, Result};
use clap::{Parser, ValueEnum};

pub use self::Attack as RogueAttack;

#[derive(Parser, Debug)]
#[command(
    name = "aerograsp-rogue",
    about = "Attack a running ensemble's bus as a foreign process (fault campaigns and tests)"
)]
pub struct Args {
    /// The ensemble's iceoryx2 name prefix.
    #[arg(long)]
    prefix: String,
    /// What to send; `all` runs every attack in turn.
    #[arg(long, value_enum, default_value = "all")]
    attack: Attack,
    /// How long each attack lasts, s.
    #[arg(long, default_value_t = 1.0)]
    seconds: f64,
    /// Samples (or requests) per second of each attack.
    #[arg(long, default_value_t = 1000.0)]
    rate_hz: f64,
    /// The run's directory (its journal names the ensemble file); default
    /// `$TMPDIR/aerograsp/PREFIX`.
    #[arg(long)]
    run_dir: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Attack {
    /// Rotor commands of zero speed under the header of the attitude generation in control.
    Impostor,
    /// NaN rotor commands under that header.
    Nan,
    /// IMU samples under the plant's header, stamped 10 s in the future.
    Future,
    /// Real rotor commands captured and published again, headers unchanged.
    Replay,
    /// The supervisor's STOP command.
    Stop,
    /// A supervisor table that retires the attitude controller in control.
    Table,
    /// Heartbeats of the attitude controller in control with runaway deadline misses.
    Heartbeat,
    /// Control requests with a wrong token, as fast as the channel takes them.
    Flood,
    /// Every publisher port of the rotor commands and the vehicle state it can take, held for
    /// `--seconds` (sending nothing): a restarted controller would find none. Not in `all`.
    Ports,
    All,
}

const EACH: [Attack; 8] = [
    Attack::Impostor,
    Attack::Nan,
    Attack::Future,
    Attack::Replay,
    Attack::Stop,
    Attack::Table,
    Attack::Heartbeat,
    Attack::Flood,
];

impl Attack {
    /// Every attack `all` runs, in its order.
    pub const EACH: [Attack; 8] = EACH;

    pub fn name(self) -> &'static str {
        match self {
            Attack::Impostor => "impostor",
            Attack::Nan => "nan",
            Attack::Future => "future",
            Attack::Replay => "replay",
            Attack::Stop => "stop",
            Attack::Table => "table",
            Attack::Heartbeat => "heartbeat",
            Attack::Flood => "flood",
            Attack::Ports => "ports",
            Attack::All => "all",
        }
    }
}

/// Where the victims are: slot indices of the ensemble file.
struct Targets {
    attitude: usize,
    plant: usize,
}

/// Run the attacks `args` asks for; the exit code (1 on an error, said on stderr).
pub fn main_with(args: Args) -> i32 {
    match run(&args) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("aerograsp-rogue: error: {e:#}");
            1
        }
    }
}

fn run(a: &Args) -> Result<()> {
    if !(a.seconds.is_finite() && a.seconds > 0.0 && a.seconds <= 3600.0) {
        bail!("--seconds must be in (0, 3600]");
    }
    if !(a.rate_hz.is_finite() && a.rate_hz > 0.0 && a.rate_hz <= 100_000.0) {
        bail!("--rate-hz must be in (0, 100000]");
    }
    let run_dir = a
        .run_dir
        .clone()
        .unwrap_or_else(|| default_run_dir(&a.prefix));
    let targets = targets(&run_dir)?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
            .context("installing the SIGINT handler")?;
    }
    // The header fields a sample carries are the forger's to choose; the node is its own.
    let bus = Bus::new(&a.prefix, "rogue", u32::MAX, 0)?;
    if a.attack == Attack::Ports {
        // The ports first, before this node is attached to anything else.
        let taken = hoard_ports(&bus, a, &stop)?;
        println!(
            "{}",
            serde_json::json!({"attack": "ports", "taken": taken, "seconds": a.seconds})
        );
        return Ok(());
    }
    let mut table_sub: Subscriber<ActiveGenerations> = bus.subscriber()?;
    let attacks: Vec<Attack> = if a.attack == Attack::All {
        EACH.to_vec()
    } else {
        vec![a.attack]
    };
    for attack in attacks {
        if stop.load(Ordering::SeqCst) {
            break;
        }
        let table = wait_for_table(&mut table_sub)?;
        let sent = match attack {
            Attack::Flood => flood(&bus, a, &stop)?,
            _ => forge(&bus, attack, &table, &targets, a, &stop)?,
        };
        println!(
            "{}",
            serde_json::json!({
                "attack": attack.name(),
                "sent": sent,
                "seconds": a.seconds,
                "attitude_slot": targets.attitude,
                "attitude_generation": table.accepted(targets.attitude, monotonic_ns()),
            })
        );
    }
    Ok(())
}

/// Take every publisher port left on the rotor commands and the vehicle state and hold them;
/// returns how many were taken. Says on stderr how many as soon as it holds them (a test waits
/// for that line).
fn hoard_ports(bus: &Bus, a: &Args, stop: &AtomicBool) -> Result<u64> {
    let mut rotor: Vec<Publisher<RotorCommand>> = Vec::new();
    let mut state: Vec<Publisher<VehicleState>> = Vec::new();
    while let Ok(p) = bus.publisher::<RotorCommand>() {
        rotor.push(p);
    }
    while let Ok(p) = bus.publisher::<VehicleState>() {
        state.push(p);
    }
    let taken = (rotor.len() + state.len()) as u64;
    eprintln!(
        "aerograsp-rogue: holding {} rotor_command and {} vehicle_state publisher ports",
        rotor.len(),
        state.len()
    );
    let end = Instant::now() + Duration::from_secs_f64(a.seconds);
    while Instant::now() < end && !stop.load(Ordering::SeqCst) {
        std::thread::sleep(Duration::from_millis(10));
    }
    Ok(taken)
}

/// The attitude controller's and the plant's slots, from the ensemble file the run's journal
/// names.
fn targets(run_dir: &Path) -> Result<Targets> {
    let path = run_dir.join(JOURNAL_FILE);
    let entries = journal::read(&path).with_context(|| format!("reading {}", path.display()))?;
    let Some(Entry::Start { config, .. }) = entries.first() else {
        bail!("{}: no start entry", path.display());
    };
    let ens = Ensemble::load(config).map_err(|e| anyhow::anyhow!("{e}"))?;
    let slot = |kind: ServiceKind| {
        ens.processes
            .iter()
            .position(|p| p.service == kind)
            .with_context(|| format!("{}: no {} process", config.display(), kind.as_str()))
    };
    Ok(Targets {
        attitude: slot(ServiceKind::AttitudeCtl)?,
        plant: slot(ServiceKind::PlantSim)?,
    })
}

fn wait_for_table(sub: &mut Subscriber<ActiveGenerations>) -> Result<ActiveGenerations> {
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        if let Some(t) = sub.latest()? {
            return Ok(*t);
        }
        if Instant::now() > deadline {
            bail!("no supervisor table on the bus within 5 s (is the ensemble running?)");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Pace a loop at `rate_hz` for `seconds`; `f` sends one sample and returns how many it sent.
fn paced(a: &Args, stop: &AtomicBool, mut f: impl FnMut(u64) -> Result<u64>) -> Result<u64> {
    let period = Duration::from_secs_f64(1.0 / a.rate_hz);
    let end = Instant::now() + Duration::from_secs_f64(a.seconds);
    let (mut sent, mut k) = (0, 0u64);
    while Instant::now() < end && !stop.load(Ordering::SeqCst) {
        sent += f(k)?;
        k += 1;
        std::thread::sleep(period);
    }
    Ok(sent)
}

/// A header claiming `slot`'s generation in control, with a sequence far above any real one
/// (so that only the publisher's identity can give it away).
fn claim(table: &ActiveGenerations, slot: usize, k: u64, t_sample_ns: u64) -> SampleHeader {
    let now = monotonic_ns();
    SampleHeader {
        sequence: (1 << 40) + k,
        generation: table.accepted(slot, now),
        producer: slot as u32,
        t_sample_ns,
        t_publish_ns: now,
    }
}

fn publisher<T: Topic>(bus: &Bus) -> Result<Publisher<T>> {
    Ok(bus.publisher::<T>()?)
}

fn forge(
    bus: &Bus,
    attack: Attack,
    table: &ActiveGenerations,
    t: &Targets,
    a: &Args,
    stop: &AtomicBool,
) -> Result<u64> {
    match attack {
        Attack::Impostor | Attack::Nan => {
            let mut out = publisher::<RotorCommand>(bus)?;
            let speed = if attack == Attack::Nan { f64::NAN } else { 0.0 };
            paced(a, stop, |k| {
                let cmd = RotorCommand {
                    header: claim(table, t.attitude, k, monotonic_ns()),
                    rotor_speed_radps: [speed; ROTORS],
                    thrust_n: speed,
                    ..Default::default()
                };
                out.publish_as_is(cmd)?;
                Ok(1)
            })
        }
        Attack::Future => {
            let mut out = publisher::<ImuSample>(bus)?;
            paced(a, stop, |k| {
                let ahead = monotonic_ns() + 10_000_000_000;
                let imu = ImuSample {
                    header: claim(table, t.plant, k, ahead),
                    specific_force_mps2: [0.0, 0.0, -9.81],
                    body_rate_radps: [0.0; 3],
                };
                out.publish_as_is(imu)?;
                Ok(1)
            })
        }
        Attack::Replay => {
            let mut sub: Subscriber<RotorCommand> = bus.subscriber()?;
            let mut captured = Vec::new();
            let until = Instant::now() + Duration::from_millis(200);
            while Instant::now() < until && captured.len() < 4096 {
                sub.drain(|c| captured.push(*c))?;
                std::thread::sleep(Duration::from_millis(2));
            }
            if captured.is_empty() {
                bail!("replay: no rotor command seen in 200 ms");
            }
            let mut out = publisher::<RotorCommand>(bus)?;
            paced(a, stop, |k| {
                out.publish_as_is(captured[k as usize % captured.len()])?;
                Ok(1)
            })
        }
        Attack::Stop => {
            let mut out = publisher::<SupervisorCommand>(bus)?;
            paced(a, stop, |k| {
                let now = monotonic_ns();
                out.publish_as_is(SupervisorCommand {
                    header: SampleHeader {
                        sequence: (1 << 40) + k,
                        generation: 0,
                        producer: u32::MAX,
                        t_sample_ns: now,
                        t_publish_ns: now,
                    },
                    run_state: RUN_STATE_STOP,
                    _pad: 0,
                })?;
                Ok(1)
            })
        }
        Attack::Table => {
            let mut out = publisher::<ActiveGenerations>(bus)?;
            paced(a, stop, |k| {
                let mut forged = *table;
                let s = t.attitude;
                forged.revision = table.revision + 1000 + k;
                forged.active[s] = 99;
                forged.previous[s] = 99;
                forged.effective_ns[s] = 0;
                forged.members[s] = [99, 0, 0, 0];
                let now = monotonic_ns();
                forged.header.t_sample_ns = now;
                forged.header.t_publish_ns = now;
                out.publish_as_is(forged)?;
                Ok(1)
            })
        }
        Attack::Heartbeat => {
            let mut out = publisher::<Heartbeat>(bus)?;
            paced(a, stop, |k| {
                let now = monotonic_ns();
                out.publish_as_is(Heartbeat {
                    header: claim(table, t.attitude, k, now),
                    state: ProcessState::Running as u32,
                    cycles: k,
                    deadline_misses: 1_000 * (k + 1),
                    overruns: 1_000 * (k + 1),
                    clock_ns: now,
                    ..Default::default()
                })?;
                Ok(1)
            })
        }
        Attack::Flood | Attack::Ports | Attack::All => unreachable!("handled by the caller"),
    }
}

/// Control requests with a token that is not the run's, each waited for at most 1 ms.
fn flood(bus: &Bus, a: &Args, stop: &AtomicBool) -> Result<u64> {
    let client = ControlClient::new(bus)?;
    let request = ControlRequest::new(CONTROL_STOP, "", "")
        .expect("empty names fit")
        .with_token([0x5a; CONTROL_TOKEN_LEN]);
    paced(a, stop, |_| {
        // A full queue is the channel pushing back, not an error of the attack.
        match client.call(request, Duration::from_millis(1)) {
            Ok(_) => Ok(1),
            Err(_) => Ok(0),
        }
    })
}
