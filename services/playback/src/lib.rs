//! Playback: one process's recorded outputs, published again in its place.
//!
//! `aerograsp replay` starts every process it does not test this way: the process's slot and
//! generation in the ensemble, its ports, its heartbeats, its turn in each lockstep tick, but
//! instead of a law it publishes, at each cycle, the samples the recording says that slot and
//! generation published up to that sim time, header and all (sequence, generation, times),
//! exactly as recorded. plant-sim's playback is also the clock master, so the processes under
//! test see the recorded sensors at the recorded ticks, whatever they command: the vehicle
//! does not answer (it is a recording), which is what makes their outputs comparable.

use std::path::{Path, PathBuf};

use aerograsp_bus::{Publisher, Topic};
use aerograsp_config::{Mode, ServiceKind};
use aerograsp_recording::compare::NOT_COMPARED;
use aerograsp_recording::read::track_dir;
use aerograsp_recording::TopicVisitor;
use aerograsp_runtime::{Cycle, LoopExit, ServiceArgs, ServiceContext};
use anyhow::{bail, Context, Result};

/// One topic's recorded samples of this slot and generation, and the port they go out on.
trait Track {
    /// Publish every sample recorded at or before `now_ns` not yet published.
    fn publish_due(&mut self, now_ns: u64) -> Result<usize>;
}

struct TopicTrack<T: Topic> {
    publisher: Publisher<T>,
    samples: Vec<T>,
    next: usize,
}

impl<T: Topic> Track for TopicTrack<T> {
    fn publish_due(&mut self, now_ns: u64) -> Result<usize> {
        let start = self.next;
        while let Some(s) = self.samples.get(self.next) {
            if s.header().t_publish_ns > now_ns {
                break;
            }
            self.publisher.publish_as_is(*s)?;
            self.next += 1;
        }
        Ok(self.next - start)
    }
}

/// Builds the tracks of one slot and generation from its files (`aerograsp_recording::
/// read::write_tracks`).
struct Loader<'a> {
    ctx: &'a ServiceContext,
    dir: PathBuf,
    tracks: Vec<Box<dyn Track>>,
    samples: usize,
}

impl TopicVisitor for Loader<'_> {
    fn visit<T: Topic + serde::Serialize + serde::de::DeserializeOwned>(&mut self) -> Result<()> {
        // The clock and heartbeats are this process's own (its runtime publishes them); the
        // supervisor's topics are the replay supervisor's.
        if NOT_COMPARED.contains(&T::NAME) {
            return Ok(());
        }
        let path = self.dir.join(format!("{}.jsonl", T::NAME));
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
            Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
        };
        let (slot, generation) = (self.ctx.index as u32, self.ctx.args.generation);
        let mut samples = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let sample: T = serde_json::from_str(line).with_context(|| {
                format!(
                    "{} line {}: cannot be played back (a non-finite value is recorded as null)",
                    path.display(),
                    i + 1
                )
            })?;
            let h = sample.header();
            if h.producer != slot || h.generation != generation {
                bail!(
                    "{} line {}: another publisher's sample",
                    path.display(),
                    i + 1
                );
            }
            samples.push(sample);
        }
        samples.sort_by_key(|s| (s.header().t_publish_ns, s.header().sequence));
        self.samples += samples.len();
        self.tracks.push(Box::new(TopicTrack {
            publisher: self.ctx.bus.publisher::<T>()?,
            samples,
            next: 0,
        }));
        Ok(())
    }
}

/// Run process `args.process` (of service `kind`) as a playback of the tracks in `tracks` (a
/// recording split by `aerograsp_recording::read::write_tracks`).
pub fn run(args: ServiceArgs, kind: ServiceKind, tracks_dir: &Path) -> Result<()> {
    if args.mode != Mode::Lockstep {
        bail!("playback runs in lockstep only (the recorded times are sim ticks)");
    }
    let mut ctx = ServiceContext::start(args)?;
    let dir = track_dir(tracks_dir, ctx.index as u32, ctx.args.generation);
    if !dir.is_dir() {
        bail!(
            "the recorded flight has no generation {} of {} (a restart or fail-over it did not \
             have): nothing to play back in its place",
            ctx.args.generation,
            ctx.process.name
        );
    }
    let mut loader = Loader {
        ctx: &ctx,
        dir,
        tracks: Vec::new(),
        samples: 0,
    };
    aerograsp_recording::visit_recorded_types(&mut loader)?;
    let (mut tracks, samples) = (loader.tracks, loader.samples);
    tracing::info!(
        "playing back {samples} recorded samples of generation {} on {} topics from {}",
        ctx.args.generation,
        tracks.len(),
        tracks_dir.display()
    );
    let mut last_ns = 0;
    let mut step = |_: &mut ServiceContext, cycle: &Cycle| -> Result<()> {
        for t in tracks.iter_mut() {
            t.publish_due(cycle.now_ns)?;
        }
        last_ns = cycle.now_ns;
        Ok(())
    };
    if kind == ServiceKind::PlantSim {
        let exit = ctx.run_lockstep_master(&mut step)?;
        // What the summary reads of plant-sim: the sim time; no evaluation (the vehicle was a
        // recording, its figures are the recording's own summary's).
        let eval = serde_json::json!({
            "sim_seconds": last_ns as f64 / 1e9,
            "played_back": tracks_dir.display().to_string(),
        });
        let path = ctx.args.run_dir.join("evaluation.json");
        std::fs::write(&path, serde_json::to_string_pretty(&eval)?)
            .with_context(|| format!("writing {}", path.display()))?;
        if exit == LoopExit::Finished {
            ctx.idle_until_stopped(last_ns)?;
            ctx.finish()?;
        }
        Ok(())
    } else {
        ctx.run_loop(&mut step)
    }
}
