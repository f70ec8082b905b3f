//! `aerograsp`: the supervisor. `aerograsp up` (the default) starts an ensemble, monitors its
//! deadlines and stops it cleanly; `aerograsp service KIND` is how it runs each built-in service
//! as a child process of itself, so one `cargo run` builds everything.

use aerograsp_supervisor::cli;

/// Counts the heap allocations each service makes inside its cycles (reported per process as
/// `cycle_allocations` and `transport_allocations`); otherwise the system allocator, unchanged.
#[global_allocator]
static ALLOCATOR: aerograsp_alloc::CountingAllocator = aerograsp_alloc::CountingAllocator;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "aerograsp",
    version,
    about = "Real-time multi-process flight control for an aerial manipulator",
    long_about = "Starts and supervises the aerograsp ensemble: plant simulator, state estimator, \
                  H-infinity position and attitude loops, each its own process talking over \
                  iceoryx2 shared memory. With no command, runs `aerograsp up` on the default \
                  ensemble in real time until Ctrl-C.",
    after_help = cli::EXIT_CODES
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Start an ensemble, monitor it, and stop it on Ctrl-C or after --duration.
    Up(cli::up::UpArgs),
    /// Run one built-in service (used by the supervisor to spawn its children).
    #[command(hide = true)]
    Service(cli::service::ServiceCmd),
    /// Run an experiment: `wind-grasp` is the paper's comparison with and without AF.
    Experiment(cli::experiment::ExperimentArgs),
    /// Fly an experiment over many seeds (lockstep, in parallel) and report means, spreads and
    /// 95 % intervals per arm: sweep.json, sweep.csv. --emit-jobs/--collect for a cluster.
    Sweep(cli::sweep::SweepArgs),
    /// Record every topic of a running ensemble into an MCAP file (Foxglove, PlotJuggler):
    /// one channel per topic, JSON with its schema, losses counted. `up --record FILE` records
    /// a run from its first sample.
    Record(cli::record::RecordArgs),
    /// Publish a running ensemble over Zenoh for a ground station (status, vehicle state,
    /// swaps, fail-overs, summary; JSON on aerograsp/PREFIX/...) and answer status and
    /// token-checked swap queries. A `[zenoh]` section in the ensemble file starts it with the run.
    ZenohBridge(cli::zenoh_bridge::ZenohBridgeArgs),
    /// Fly a recorded lockstep flight again through the processes under test, fed the
    /// recorded sensors, and compare their outputs with the recorded ones message by message
    /// (bit for bit): a recorded flight as a regression test.
    Replay(cli::replay::ReplayArgs),
    /// Profile latency and jitter of every loop and hop in real time, beside a reference probe.
    Profile(cli::profile::ProfileArgs),
    /// Run the reference probe (used by `aerograsp profile`).
    #[command(hide = true)]
    Probe(cli::service::ProbeCmd),
    /// One node of the raw iceoryx2 chain (used by `aerograsp profile`).
    #[command(hide = true)]
    RawChainNode(ipc_bench::chain::NodeArgs),
    /// Show a running ensemble: processes, generations, roles and their variants, deadline
    /// figures, restarts, swaps and fail-overs.
    Status(cli::status::StatusArgs),
    /// A live terminal view of a running ensemble: per process rate, wake-up and execution
    /// p99 over the last second, misses, overruns, refused samples, generation, role, part and
    /// restarts; per topic rate; recent swaps and fail-overs. `s` sorts, `q` quits.
    Top(cli::top::TopArgs),
    /// Hot-swap a role's controller in a running ensemble to another variant, without a bump:
    /// the new process starts beside the old one and takes over at one cycle boundary, or the
    /// swap is aborted and the old one keeps control (exit 1).
    Swap(cli::swap::SwapArgs),
    /// End a running ensemble cleanly over its control channel (as Ctrl-C in its terminal).
    Stop(cli::stop::StopArgs),
    /// Arm, disarm or change the mode of an autopilot over MAVLink, as a ground station would:
    /// the only way aerograsp does any of these (mavlink-bridge never does).
    Vehicle(cli::vehicle::VehicleArgs),
    /// A foreign process attacking a running ensemble's bus (what `aerograsp-rogue` runs;
    /// used by `aerograsp chaos`).
    #[command(hide = true)]
    Rogue(aerograsp_supervisor::rogue::Args),
    /// Inject seeded faults into flying ensembles and report what each did (chaos.json).
    Chaos(cli::chaos::ChaosArgs),
    /// List what iceoryx2 still holds for an ensemble prefix (nodes, services); --clean removes
    /// what dead processes left.
    Resources(cli::resources::ResourcesArgs),
    /// Print a shell completion script (bash, zsh, fish, elvish, powershell), e.g.
    /// `aerograsp completions bash > ~/.local/share/bash-completion/completions/aerograsp`.
    Completions {
        #[arg(value_enum)]
        shell: clap_complete::Shell,
    },
    /// Write the man pages (aerograsp.1 and one per command, aerograsp-up.1, ...) into DIR;
    /// read one with `man -l DIR/aerograsp-up.1`.
    Man {
        /// Directory to write the pages into (created if missing).
        #[arg(long, default_value = "man")]
        out: std::path::PathBuf,
    },
}

/// `aerograsp man`: the page of the binary and one per visible command, from the same
/// definitions as `--help`, so they cannot disagree.
fn write_man_pages(dir: &std::path::Path) -> std::io::Result<usize> {
    use clap::CommandFactory;
    std::fs::create_dir_all(dir)?;
    let root = Cli::command();
    let mut n = 0;
    let mut write = |name: String, cmd: clap::Command| -> std::io::Result<()> {
        let mut page = Vec::new();
        clap_mangen::Man::new(cmd.name(name.clone())).render(&mut page)?;
        std::fs::write(dir.join(format!("{name}.1")), page)?;
        n += 1;
        Ok(())
    };
    for sub in root.get_subcommands().filter(|c| !c.is_hide_set()) {
        write(format!("aerograsp-{}", sub.get_name()), sub.clone())?;
    }
    write("aerograsp".into(), root.clone())?;
    Ok(n)
}

fn main() {
    // Levels from RUST_LOG for this process and every service it runs as a child (each is this
    // binary: `aerograsp service KIND`), iceoryx2's messages included.
    aerograsp_runtime::log::init();
    let cli = Cli::parse();
    let code = match cli
        .command
        .unwrap_or(Command::Up(cli::up::UpArgs::default()))
    {
        Command::Up(a) => cli::up::run(a),
        Command::Service(s) => cli::service::run(s),
        Command::Resources(r) => cli::resources::run(r),
        Command::Profile(p) => cli::profile::run(p),
        Command::Record(r) => cli::record::run(r),
        Command::ZenohBridge(z) => cli::zenoh_bridge::run(z),
        Command::Replay(r) => cli::replay::run(r),
        Command::Experiment(e) => cli::experiment::run(e),
        Command::Sweep(s) => cli::sweep::run(s),
        Command::Probe(p) => cli::service::run_probe(p),
        Command::RawChainNode(n) => match ipc_bench::chain::node_main(n) {
            Ok(()) => 0,
            Err(e) => {
                eprintln!("error: raw chain node: {e:#}");
                1
            }
        },
        Command::Status(s) => cli::status::status(s),
        Command::Top(t) => cli::top::run(t),
        Command::Swap(s) => cli::swap::swap(s),
        Command::Stop(s) => cli::stop::stop(s),
        Command::Vehicle(v) => cli::vehicle::run(v),
        Command::Rogue(r) => aerograsp_supervisor::rogue::main_with(r),
        Command::Chaos(c) => cli::chaos::run(c),
        Command::Completions { shell } => {
            use clap::CommandFactory;
            clap_complete::generate(
                shell,
                &mut Cli::command(),
                "aerograsp",
                &mut std::io::stdout(),
            );
            0
        }
        Command::Man { out } => match write_man_pages(&out) {
            Ok(n) => {
                eprintln!("aerograsp: {n} man pages in {}", out.display());
                0
            }
            Err(e) => {
                eprintln!("error: writing man pages into {}: {e}", out.display());
                1
            }
        },
    };
    std::process::exit(code);
}
