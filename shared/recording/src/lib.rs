//! Recordings of an ensemble's bus in MCAP, the format Foxglove and PlotJuggler open.
//!
//! One channel per topic (`/imu`, `/vehicle_state`, ...), each message the sample as JSON
//! (`message_encoding = "json"`) with the channel's JSON Schema derived from the sample type
//! itself (schemars), so schema and layout cannot drift apart. Every message carries the
//! sample's header (sequence, generation, producer, `t_sample_ns`, `t_publish_ns`) and
//! `publisher_pid`, the process iceoryx2 says published it. MCAP log time is `t_publish_ns`,
//! publish time `t_sample_ns` (CLOCK_MONOTONIC in real time, sim time in lockstep; in lockstep
//! the supervisor's table and commands, stamped CLOCK_MONOTONIC, are logged on the sim clock:
//! see `Sink::sim_now_ns`).
//!
//! JSON has no NaN: a non-finite value (a faulty sample, which consumers refuse) is written as
//! `null`. Integers above 2^53 (clock stamps in ns) are exact in the file and in Python, but a
//! JavaScript reader (Foxglove) rounds them to the nearest representable double.
//!
//! Losses are counted, never silent: per publisher (its pid, producer slot and generation) a
//! sequence number that jumps counts the samples between as lost.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use aerograsp_bus::{Bus, Origin, Subscriber, Topic};
use aerograsp_protocol::{ActiveGenerations, Heartbeat, SupervisorCommand};
use aerograsp_samples::*;
use anyhow::{Context, Result};
use serde::Serialize;

pub mod compare;
pub mod rates;
pub mod read;
pub mod views;
pub use read::RecordingFile;

/// What was recorded on one channel.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct ChannelCounts {
    /// Messages taken from the bus for the file (every one of them in it once the recording
    /// is finished, or [`Recorder::sync`] returned).
    pub recorded: u64,
    /// Samples missing between two recorded ones of the same publisher (sequence jumps).
    pub lost: u64,
    /// Samples a publisher sent before its first recorded one (its first sequence was above
    /// 1): sent before the recorder was listening.
    pub before_start: u64,
    /// Samples whose sequence was not above their publisher's last (a replay or a forgery);
    /// recorded all the same.
    pub out_of_order: u64,
}

/// A publisher as sequence numbers count it: (process id, producer slot, generation).
pub(crate) type PublisherKey = (u32, u32, u32);

/// What one sample says of its publisher's sequence.
pub(crate) enum Seen {
    /// The publisher's first sample seen.
    First,
    /// This many samples sent since its previous one seen (1: none missed).
    After(u64),
    /// Not above the publisher's last (a replay or a forgery).
    OutOfOrder,
}

/// Sequence bookkeeping of one channel (the recorder's counts, `top`'s rates).
#[derive(Debug, Default)]
pub(crate) struct Sequences {
    counts: ChannelCounts,
    /// Last sequence per publisher.
    last: BTreeMap<PublisherKey, u64>,
}

impl Sequences {
    pub(crate) fn seen(&mut self, header: &SampleHeader, origin: Origin) -> (PublisherKey, Seen) {
        self.counts.recorded += 1;
        let key = (origin.pid, header.producer, header.generation);
        let seen = match self.last.get(&key).copied() {
            None => {
                self.counts.before_start += header.sequence.saturating_sub(1);
                self.last.insert(key, header.sequence);
                Seen::First
            }
            Some(last) if header.sequence > last => {
                self.counts.lost += header.sequence - last - 1;
                self.last.insert(key, header.sequence);
                Seen::After(header.sequence - last)
            }
            Some(_) => {
                self.counts.out_of_order += 1;
                Seen::OutOfOrder
            }
        };
        (key, seen)
    }
}

/// The writer, a reusable encoding buffer, and the derived view channels.
struct Sink {
    writer: mcap::Writer<BufWriter<File>>,
    buf: Vec<u8>,
    views: views::Views,
    view_out: Vec<(usize, u64, views::ViewMessage)>,
    /// Lockstep: the sim time of the newest clock tick written (0 before the first). The
    /// supervisor stamps its table and commands with CLOCK_MONOTONIC in every mode; written at
    /// that log time, a lockstep file would span hours of uptime and a viewer's timeline would
    /// squeeze the flight into its first pixel. So they are logged at this sim time instead
    /// (their headers keep the supervisor's own stamps). `None`: real time, or not known yet.
    sim_now_ns: Option<u64>,
}

impl Sink {
    /// The view messages `sample` yields (views.rs), written at its log time.
    fn view<T: 'static>(&mut self, sample: &T) -> Result<()> {
        self.view_out.clear();
        self.views.on(sample, &mut self.view_out)?;
        for (i, log_time, msg) in self.view_out.drain(..) {
            self.buf.clear();
            serde_json::to_writer(&mut self.buf, &msg)?;
            self.writer.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: self.views.channels[i],
                    sequence: 0,
                    log_time,
                    publish_time: log_time,
                },
                &self.buf,
            )?;
        }
        Ok(())
    }

    fn write<T: Topic + Serialize>(
        &mut self,
        channel: u16,
        sample: &T,
        origin: Origin,
    ) -> Result<()> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, sample)?;
        // The object's closing brace gives way to the publisher's pid.
        if self.buf.last() == Some(&b'}') {
            self.buf.pop();
            use std::io::Write;
            write!(self.buf, ",\"publisher_pid\":{}}}", origin.pid)?;
        }
        let h = sample.header();
        if T::NAME == <SimClock as Topic>::NAME {
            self.sim_now_ns = Some(h.t_publish_ns);
        }
        let log_time = match self.sim_now_ns {
            Some(sim_now) if compare::SUPERVISOR_TOPICS.contains(&T::NAME) => sim_now,
            _ => h.t_publish_ns,
        };
        self.writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: channel,
                // MCAP sequences are 32 bits; the full one is in the message.
                sequence: h.sequence as u32,
                log_time,
                publish_time: h.t_sample_ns,
            },
            &self.buf,
        )?;
        Ok(())
    }
}

/// One sample on its way to the file: encoded and written by the writer thread.
type Job = Box<dyn FnOnce(&mut Sink) -> Result<()> + Send>;

/// How many samples may wait between the queues' drain and the file (about 0.15 s of a
/// lockstep flight; at most ~25 MB, were they all of the largest sample type, 1.5 kB). When it is full the drain waits,
/// the gate stops advancing and the lockstep clock waits for the recorder: nothing is lost.
pub const WRITE_QUEUE: usize = 16_384;

/// One topic's subscriber and channel.
trait Tap {
    fn topic(&self) -> &'static str;
    fn drain(&mut self, jobs: &crossbeam::channel::Sender<Job>) -> Result<usize>;
    fn counts(&self) -> ChannelCounts;
}

struct TopicTap<T: Topic> {
    subscriber: Subscriber<T>,
    channel: u16,
    sequences: Sequences,
}

impl<T: Topic + Serialize + Send> Tap for TopicTap<T> {
    fn topic(&self) -> &'static str {
        T::NAME
    }

    fn drain(&mut self, jobs: &crossbeam::channel::Sender<Job>) -> Result<usize> {
        let mut writer_gone = false;
        let (channel, sequences) = (self.channel, &mut self.sequences);
        let n = self.subscriber.drain_from(|sample, origin| {
            sequences.seen(sample.header(), origin);
            if !writer_gone {
                let sample = *sample;
                let job: Job = Box::new(move |sink: &mut Sink| {
                    sink.write(channel, &sample, origin)?;
                    sink.view(&sample)
                });
                writer_gone = jobs.send(job).is_err();
            }
        })?;
        if writer_gone {
            anyhow::bail!("the recording's writer stopped");
        }
        Ok(n)
    }

    fn counts(&self) -> ChannelCounts {
        self.sequences.counts
    }
}

/// The JSON Schema of `T`'s messages: its own, plus `publisher_pid`; self-contained (the
/// header inlined, no `$ref`), which every viewer's schema reader understands.
fn schema_of<T: schemars::JsonSchema>() -> Result<Vec<u8>> {
    let generator = schemars::generate::SchemaSettings::draft2020_12()
        .with(|s| s.inline_subschemas = true)
        .into_generator();
    let mut schema = serde_json::to_value(generator.into_root_schema_for::<T>())?;
    if let Some(props) = schema.get_mut("properties").and_then(|p| p.as_object_mut()) {
        props.insert(
            "publisher_pid".into(),
            serde_json::json!({
                "type": "integer",
                "description": "The process that published the sample, as iceoryx2 records it."
            }),
        );
    }
    Ok(serde_json::to_vec(&schema)?)
}

fn tap<T: Topic + Serialize + Send + schemars::JsonSchema>(
    bus: &Bus,
    writer: &mut mcap::Writer<BufWriter<File>>,
) -> Result<Box<dyn Tap>> {
    let type_name = std::any::type_name::<T>()
        .rsplit("::")
        .next()
        .unwrap_or(T::NAME);
    let schema = writer.add_schema(
        &format!("aerograsp.{type_name}"),
        "jsonschema",
        &schema_of::<T>()?,
    )?;
    let metadata = BTreeMap::from([("service".to_string(), bus.service_name(T::NAME))]);
    let channel = writer.add_channel(schema, &format!("/{}", T::NAME), "json", &metadata)?;
    Ok(Box::new(TopicTap {
        subscriber: bus.subscriber_recording::<T>()?,
        channel,
        sequences: Sequences::default(),
    }))
}

/// Every topic of an ensemble, in the order of the bus's topic table: the taps and the list
/// of names from one list. A topic added there must be added here (the end-to-end test
/// compares the channels with the services a flight creates).
macro_rules! recorded_topics {
    ($($t:ty),+ $(,)?) => {
        fn all_taps(bus: &Bus, w: &mut mcap::Writer<BufWriter<File>>) -> Result<Vec<Box<dyn Tap>>> {
            Ok(vec![$(tap::<$t>(bus, w)?),+])
        }

        /// The topic names a recording has a channel for (each as `/NAME`).
        pub const RECORDED_TOPICS: &[&str] = &[$(<$t as Topic>::NAME),+];

        /// Each recorded topic's name and the JSON Schema its channel carries.
        #[cfg(test)]
        fn recorded_schemas() -> Result<Vec<(&'static str, Vec<u8>)>> {
            Ok(vec![$((<$t as Topic>::NAME, schema_of::<$t>()?)),+])
        }

        /// Call `v` once with each recorded sample type (a reader that decodes the JSON back
        /// into samples, as playback does, needs the type behind each channel).
        pub fn visit_recorded_types(v: &mut impl TopicVisitor) -> Result<()> {
            $(v.visit::<$t>()?;)+
            Ok(())
        }
    };
}

/// Something done once per recorded sample type ([`visit_recorded_types`]).
pub trait TopicVisitor {
    fn visit<T: Topic + Serialize + serde::de::DeserializeOwned>(&mut self) -> Result<()>;
}

recorded_topics!(
    SimClock,
    ImuSample,
    MocapPose,
    JointState,
    GroundTruth,
    VehicleState,
    AttitudeSetpoint,
    RotorCommand,
    ControllerHandover,
    ActiveGenerations,
    Heartbeat,
    SupervisorCommand,
    JointCommand,
    TargetPose,
    ArmStatus,
    DisturbanceEstimate,
);

/// A file being recorded. Draining the queues only copies samples: JSON encoding, compression
/// and the file are a writer thread's work behind [`WRITE_QUEUE`], so a chunk being compressed
/// or written never keeps the drain (and in lockstep the clock) waiting.
pub struct Recorder {
    taps: Vec<Box<dyn Tap>>,
    jobs: Option<crossbeam::channel::Sender<Job>>,
    writer: Option<std::thread::JoinHandle<Result<Sink>>>,
    path: PathBuf,
}

/// A recording dropped without [`Recorder::finish`] (an error on the way out) still gets every
/// sample taken: the writer is let finish its queue and the file is closed (mcap's own drop
/// writes its summary), instead of the process exiting under a detached writer.
impl Drop for Recorder {
    fn drop(&mut self) {
        self.jobs = None;
        if let Some(writer) = self.writer.take() {
            let _ = writer.join();
        }
    }
}

/// Something to attach to the recording at its end.
pub struct Attachment {
    pub name: String,
    pub media_type: String,
    pub data: Vec<u8>,
}

impl Recorder {
    /// Start recording every topic of `bus`'s ensemble into `path` (LZ4-compressed chunks:
    /// zstd made the recorder too slow to keep up with lockstep, README "Recordings").
    /// `lockstep`: the run is known to be a lockstep one, so the supervisor's samples are
    /// logged on the sim clock from the first (a recorder attached without knowing finds out
    /// at the first clock tick it reads).
    pub fn create(bus: &Bus, path: &Path, lockstep: bool) -> Result<Self> {
        let file = File::create(path).with_context(|| format!("creating {}", path.display()))?;
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Lz4))
            .profile("")
            .library(format!("aerograsp {}", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .with_context(|| format!("writing {}", path.display()))?;
        let taps = all_taps(bus, &mut writer)?;
        let mut views = views::Views::default();
        for (topic, (name, schema)) in views::VIEW_TOPICS.iter().zip(views::schemas()) {
            let id = writer.add_schema(name, "jsonschema", &serde_json::to_vec(&schema)?)?;
            let channel = writer.add_channel(id, topic, "json", &BTreeMap::new())?;
            views.channels.push(channel);
        }
        let mut sink = Sink {
            writer,
            buf: Vec::with_capacity(4096),
            views,
            view_out: Vec::with_capacity(8),
            sim_now_ns: lockstep.then_some(0),
        };
        let (jobs, queue) = crossbeam::channel::bounded::<Job>(WRITE_QUEUE);
        let writer = std::thread::Builder::new()
            .name("mcap-writer".into())
            .spawn(move || {
                for job in queue {
                    job(&mut sink)?;
                }
                Ok(sink)
            })
            .context("starting the recording's writer thread")?;
        Ok(Self {
            taps,
            jobs: Some(jobs),
            writer: Some(writer),
            path: path.to_path_buf(),
        })
    }

    /// Wait until the writer has written every sample taken so far; the writer's error if it
    /// stopped. What makes counts reported before the file is finished mean "in the file".
    pub fn sync(&mut self) -> Result<()> {
        let Some(jobs) = &self.jobs else {
            anyhow::bail!("the recording is closed");
        };
        let (done, written) = crossbeam::channel::bounded::<()>(1);
        let marker: Job = Box::new(move |_sink: &mut Sink| {
            let _ = done.send(());
            Ok(())
        });
        if jobs.send(marker).is_ok() && written.recv().is_ok() {
            return Ok(());
        }
        Err(self.writer_stopped(anyhow::anyhow!("the recording's writer stopped")))
    }

    /// The writer stopped early: its own error, which says more than `otherwise`.
    fn writer_stopped(&mut self, otherwise: anyhow::Error) -> anyhow::Error {
        match self.join_writer() {
            Err(writer_error) => writer_error,
            Ok(_) => otherwise,
        }
    }

    /// The writer thread's end: its sink, or the error that stopped it.
    fn join_writer(&mut self) -> Result<Sink> {
        self.jobs = None;
        let writer = self
            .writer
            .take()
            .context("the recording's writer is gone")?;
        writer
            .join()
            .map_err(|_| anyhow::anyhow!("the recording's writer panicked"))?
    }

    /// Drain every queue once; returns how many samples were taken (handed to the writer).
    pub fn pass(&mut self) -> Result<usize> {
        let Some(jobs) = &self.jobs else {
            anyhow::bail!("the recording is closed");
        };
        let mut n = 0;
        for tap in &mut self.taps {
            match tap.drain(jobs) {
                Ok(k) => n += k,
                Err(e) => {
                    let topic = tap.topic();
                    return Err(self.writer_stopped(e))
                        .with_context(|| format!("recording /{topic}"));
                }
            }
        }
        Ok(n)
    }

    /// Counts per topic so far.
    pub fn counts(&self) -> BTreeMap<String, ChannelCounts> {
        self.taps
            .iter()
            .map(|t| (t.topic().to_string(), t.counts()))
            .collect()
    }

    /// Write the attachments and metadata records and close the file (its summary section
    /// and index). Returns the file's size, bytes.
    pub fn finish(
        mut self,
        attachments: &[Attachment],
        metadata: &[(String, BTreeMap<String, String>)],
    ) -> Result<u64> {
        let mut sink = self.join_writer()?;
        for a in attachments {
            sink.writer.attach(&mcap::Attachment {
                log_time: 0,
                create_time: 0,
                name: a.name.clone(),
                media_type: a.media_type.clone(),
                data: std::borrow::Cow::Borrowed(&a.data),
            })?;
        }
        for (name, map) in metadata {
            sink.writer.write_metadata(&mcap::records::Metadata {
                name: name.clone(),
                metadata: map.clone(),
            })?;
        }
        sink.writer.finish()?;
        drop(sink);
        Ok(std::fs::metadata(&self.path)?.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(sequence: u64, producer: u32, generation: u32) -> SampleHeader {
        SampleHeader {
            sequence,
            producer,
            generation,
            ..Default::default()
        }
    }

    #[test]
    fn sequence_jumps_count_as_lost_per_publisher_and_generation() {
        let mut s = Sequences::default();
        let a = Origin { pid: 10 };
        let b = Origin { pid: 11 };
        for seq in [1, 2, 3, 6] {
            s.seen(&header(seq, 0, 1), a);
        }
        // Another publisher of the topic interleaved: its own sequence.
        for seq in [1, 2] {
            s.seen(&header(seq, 0, 2), b);
        }
        // A publisher first heard at 5: 4 sent before the recorder listened.
        s.seen(&header(5, 1, 1), a);
        // A replay.
        s.seen(&header(2, 0, 1), a);
        assert_eq!(
            s.counts,
            ChannelCounts {
                recorded: 8,
                lost: 2,
                before_start: 4,
                out_of_order: 1
            }
        );
    }

    /// What the JSON Schema reader of a Foxglove-type viewer takes (Lichtblick's
    /// `parseJsonSchema`, run on our recordings, refused anything else): an object whose
    /// properties each have one `type` (boolean, string, number, integer, object, or an array of
    /// booleans, strings, numbers, integers or objects; never an array of arrays, a `null`, a
    /// list of types or an `anyOf`), or a `oneOf` of numeric constants.
    fn viewer_readable(schema: &serde_json::Value, path: &str) -> std::result::Result<(), String> {
        if schema["type"] != "object" {
            return Err(format!("{path}: not an object ({})", schema["type"]));
        }
        let empty = serde_json::Map::new();
        let props = schema["properties"].as_object().unwrap_or(&empty);
        for (name, field) in props {
            let at = format!("{path}.{name}");
            if let Some(alternatives) = field["oneOf"].as_array() {
                if alternatives.iter().all(|a| a["const"].is_number()) {
                    continue;
                }
                return Err(format!(
                    "{at}: oneOf alternatives must be numeric constants"
                ));
            }
            match field["type"].as_str() {
                Some("boolean" | "number" | "integer") => {}
                Some("string") if field.get("contentEncoding").is_none() => {}
                Some("object") => viewer_readable(field, &at)?,
                Some("array") => match field["items"]["type"].as_str() {
                    Some("boolean" | "number" | "integer" | "string") => {}
                    Some("object") => viewer_readable(&field["items"], &format!("{at}[]"))?,
                    other => return Err(format!("{at}: an array of {other:?}")),
                },
                _ => return Err(format!("{at}: type {}", field["type"])),
            }
        }
        Ok(())
    }

    #[test]
    fn every_channel_schema_is_one_a_viewer_reads() {
        let mut checked = 0;
        for (topic, schema) in recorded_schemas().unwrap() {
            let schema: serde_json::Value = serde_json::from_slice(&schema).unwrap();
            viewer_readable(&schema, topic).unwrap();
            checked += 1;
        }
        for (topic, (_, schema)) in views::VIEW_TOPICS.iter().zip(views::schemas()) {
            viewer_readable(&schema, topic).unwrap();
            checked += 1;
        }
        assert_eq!(checked, RECORDED_TOPICS.len() + views::VIEW_TOPICS.len());
        // The rule bites: the table's per-slot rows as arrays of arrays were refused.
        let nested = serde_json::json!({"type": "object", "properties": {
            "members": {"type": "array", "items": {"type": "array", "items": {"type": "integer"}}}}});
        assert!(viewer_readable(&nested, "t").is_err());
    }

    #[test]
    fn the_table_rows_round_trip_through_their_json_form() {
        let mut t = ActiveGenerations::default();
        t.members[3] = [7, 8, 0, 0];
        t.identities[2][1] = aerograsp_protocol::Identity {
            generation: 5,
            pid: 4242,
        };
        let v = serde_json::to_value(t).unwrap();
        assert_eq!(
            v["members"][3]["generations"],
            serde_json::json!([7, 8, 0, 0])
        );
        assert_eq!(v["identities"][2]["identities"][1]["pid"], 4242);
        let back: ActiveGenerations = serde_json::from_value(v).unwrap();
        assert_eq!(back, t);
    }

    #[test]
    fn every_schema_is_an_object_with_the_header_and_the_publisher() {
        let schema: serde_json::Value =
            serde_json::from_slice(&schema_of::<ImuSample>().unwrap()).unwrap();
        let props = schema["properties"].as_object().unwrap();
        assert!(props.contains_key("header"));
        assert!(props.contains_key("specific_force_mps2"));
        assert_eq!(props["publisher_pid"]["type"], "integer");
        // The header inline, not a reference a viewer would have to resolve.
        assert!(!String::from_utf8(schema_of::<ImuSample>().unwrap())
            .unwrap()
            .contains("$ref"));
        let h = &props["header"];
        for field in [
            "sequence",
            "generation",
            "producer",
            "t_sample_ns",
            "t_publish_ns",
        ] {
            assert!(h["properties"].get(field).is_some(), "{field}");
        }
    }
}
