//! Comparing a replay's recording with the recording it replayed: per publisher (process slot
//! and generation) and topic, message by message in sequence order, every field but the
//! publisher's process id. This is what makes a recorded flight a regression test.

use std::collections::{BTreeMap, VecDeque};

use anyhow::{Context, Result};
use serde::Serialize;
use serde_json::Value;

use aerograsp_bus::Topic;
use aerograsp_protocol::{ActiveGenerations, Heartbeat, SupervisorCommand};

use crate::RecordingFile;

/// Topics that are nobody's output under test: the replay's own clock, the supervisor's table
/// and commands, and heartbeats (whose counters are wall-clock measurements).
pub const NOT_COMPARED: &[&str] = &[
    <aerograsp_samples::SimClock as Topic>::NAME,
    <Heartbeat as Topic>::NAME,
    SUPERVISOR_TOPICS[0],
    SUPERVISOR_TOPICS[1],
];

/// The supervisor's own topics (its table and its commands), which every generation
/// subscribes to.
pub const SUPERVISOR_TOPICS: [&str; 2] = [
    <ActiveGenerations as Topic>::NAME,
    <SupervisorCommand as Topic>::NAME,
];

/// The first message where the two recordings part.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Difference {
    /// `/TOPIC`.
    pub topic: String,
    /// The process that published it (its name in the ensemble file).
    pub process: String,
    pub generation: u32,
    pub sequence: u64,
    /// When the recorded message was published (the replayed one's when it is extra).
    pub t_publish_ns: u64,
    /// `value`: both have the message, a field differs; `missing`: the replay never published
    /// it; `extra`: only the replay did.
    pub kind: &'static str,
    /// The differing field's path (`rotor_speed_radps[3]`); empty when a whole message is
    /// missing or extra.
    pub field: String,
    pub recorded: Value,
    pub replayed: Value,
    /// The publisher's place in the ensemble file: at equal times the earlier process (the
    /// one woken first in the tick) is the likelier cause.
    #[serde(skip)]
    pub slot: u32,
}

/// One topic's count of compared messages.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct TopicComparison {
    pub compared: u64,
    pub recorded: u64,
    pub replayed: u64,
    pub identical: bool,
}

/// What `aerograsp replay --json` prints.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Comparison {
    pub identical: bool,
    /// Messages compared (those both recordings have).
    pub compared: u64,
    pub first_difference: Option<Difference>,
    pub topics: BTreeMap<String, TopicComparison>,
}

/// One message reduced to what is compared.
struct Message {
    sequence: u64,
    t_publish_ns: u64,
    value: Value,
}

/// (topic, process slot, generation).
type Key = (String, u32, u32);

/// `m` reduced to its publisher and compared content, or None when it is not compared (a
/// topic in [`NOT_COMPARED`], a publisher not under test).
fn reduce(
    file: &RecordingFile,
    m: crate::read::RecordedMessage,
    producers: &BTreeMap<u32, String>,
) -> Result<Option<(Key, Message)>> {
    // The view channels (views.rs) are no process's output: derived by the recorder.
    if NOT_COMPARED.contains(&m.topic.as_str())
        || !crate::RECORDED_TOPICS.contains(&m.topic.as_str())
    {
        return Ok(None);
    }
    let mut value: Value = serde_json::from_slice(&m.data).with_context(|| {
        format!(
            "{}: a message on /{} is not JSON",
            file.path.display(),
            m.topic
        )
    })?;
    let header = &value["header"];
    let (Some(producer), Some(generation), Some(sequence)) = (
        header["producer"].as_u64(),
        header["generation"].as_u64(),
        header["sequence"].as_u64(),
    ) else {
        anyhow::bail!(
            "{}: a message on /{} has no sample header",
            file.path.display(),
            m.topic
        );
    };
    let (Ok(producer), Ok(generation)) = (u32::try_from(producer), u32::try_from(generation))
    else {
        anyhow::bail!(
            "{}: a message on /{} has a header out of range",
            file.path.display(),
            m.topic
        );
    };
    if !producers.contains_key(&producer) {
        return Ok(None);
    }
    // The one field that names the process, not what it computed.
    if let Some(obj) = value.as_object_mut() {
        obj.remove("publisher_pid");
    }
    Ok(Some((
        (m.topic, producer, generation),
        Message {
            sequence,
            t_publish_ns: m.log_time,
            value,
        },
    )))
}

/// The path of the first field where `a` and `b` differ, if any.
pub fn first_field_difference(a: &Value, b: &Value) -> Option<(String, Value, Value)> {
    fn walk(path: &str, a: &Value, b: &Value) -> Option<(String, Value, Value)> {
        match (a, b) {
            (Value::Object(x), Value::Object(y)) => {
                for (k, va) in x {
                    let p = if path.is_empty() {
                        k.clone()
                    } else {
                        format!("{path}.{k}")
                    };
                    match y.get(k) {
                        Some(vb) => {
                            if let Some(d) = walk(&p, va, vb) {
                                return Some(d);
                            }
                        }
                        None => return Some((p, va.clone(), Value::Null)),
                    }
                }
                y.iter()
                    .find(|(k, _)| !x.contains_key(*k))
                    .map(|(k, vb)| (format!("{path}.{k}"), Value::Null, vb.clone()))
            }
            (Value::Array(x), Value::Array(y)) if x.len() == y.len() => x
                .iter()
                .zip(y)
                .enumerate()
                .find_map(|(i, (va, vb))| walk(&format!("{path}[{i}]"), va, vb)),
            // Numbers compare exactly: the recorder writes the shortest form that parses back
            // to the same bits, so equal JSON numbers are equal doubles.
            _ if a == b => None,
            _ => Some((path.to_string(), a.clone(), b.clone())),
        }
    }
    walk("", a, b)
}

/// How far behind the merge a message may still find its counterpart, sim ns: the recorder
/// writes within 16 ticks of publication, so a counterpart a whole second late is none.
const HORIZON_NS: u64 = 1_000_000_000;

/// Compare what the processes in `producers` (slot → name) published in `recorded` and in
/// `replayed`. Both files are streamed side by side in sim time, and a message whose
/// counterpart has not come within [`HORIZON_NS`] is reported and dropped, so memory stays
/// small even when the two flights part early in a long recording.
pub fn compare(
    recorded: &RecordingFile,
    replayed: &RecordingFile,
    producers: &BTreeMap<u32, String>,
) -> Result<Comparison> {
    let files = [recorded, replayed];
    let mut streams = [recorded.messages()?, replayed.messages()?];
    // The next compared message of each side, and whether that side is at its end.
    let mut heads: [Option<(Key, Message)>; 2] = [None, None];
    let mut ended = [false; 2];
    // Messages of one side its counterpart has not reached yet, per publisher and topic.
    let mut pending: [BTreeMap<Key, VecDeque<Message>>; 2] = [BTreeMap::new(), BTreeMap::new()];
    let mut topics: BTreeMap<String, TopicComparison> = BTreeMap::new();
    let mut compared = 0;
    let mut taken = 0u64;
    let mut first: Option<Difference> = None;
    let mut note = |d: Difference, topics: &mut BTreeMap<String, TopicComparison>| {
        if let Some(t) = topics.get_mut(&d.topic) {
            t.identical = false;
        }
        // The earliest difference in time is the one the others follow from.
        if first
            .as_ref()
            .is_none_or(|f| (d.t_publish_ns, d.slot) < (f.t_publish_ns, f.slot))
        {
            first = Some(d);
        }
    };
    let unmatched = |side: usize, key: &Key, m: &Message| Difference {
        topic: format!("/{}", key.0),
        process: producers.get(&key.1).cloned().unwrap_or_default(),
        generation: key.2,
        sequence: m.sequence,
        t_publish_ns: m.t_publish_ns,
        kind: if side == 0 { "missing" } else { "extra" },
        field: String::new(),
        recorded: if side == 0 {
            m.value.clone()
        } else {
            Value::Null
        },
        replayed: if side == 1 {
            m.value.clone()
        } else {
            Value::Null
        },
        slot: key.1,
    };
    loop {
        for side in 0..2 {
            while heads[side].is_none() && !ended[side] {
                match streams[side].next() {
                    None => ended[side] = true,
                    Some(m) => heads[side] = reduce(files[side], m?, producers)?,
                }
            }
        }
        let side = match (&heads[0], &heads[1]) {
            (None, None) => break,
            (Some(_), None) => 0,
            (None, Some(_)) => 1,
            (Some(a), Some(b)) => usize::from(b.1.t_publish_ns < a.1.t_publish_ns),
        };
        let (key, m) = heads[side].take().expect("chosen side has a head");
        let now = m.t_publish_ns;
        let t = topics
            .entry(format!("/{}", key.0))
            .or_insert(TopicComparison {
                identical: true,
                ..Default::default()
            });
        if side == 0 {
            t.recorded += 1;
        } else {
            t.replayed += 1;
        }
        let other = 1 - side;
        // Each side's messages of one publisher come in sequence order: whatever the other
        // side holds below this one's sequence, this side will never have.
        let mut passed = Vec::new();
        let matched = match pending[other].get_mut(&key) {
            Some(queue) => {
                while queue.front().is_some_and(|f| f.sequence < m.sequence) {
                    passed.push(queue.pop_front().expect("front"));
                }
                if queue.front().is_some_and(|f| f.sequence == m.sequence) {
                    queue.pop_front()
                } else {
                    None
                }
            }
            None => None,
        };
        for p in &passed {
            note(unmatched(other, &key, p), &mut topics);
        }
        match matched {
            Some(o) => {
                compared += 1;
                if let Some(t) = topics.get_mut(&format!("/{}", key.0)) {
                    t.compared += 1;
                }
                let (rec, rep) = if side == 0 { (&m, &o) } else { (&o, &m) };
                if let Some((field, x, y)) = first_field_difference(&rec.value, &rep.value) {
                    let d = Difference {
                        kind: "value",
                        field,
                        recorded: x,
                        replayed: y,
                        ..unmatched(0, &key, rec)
                    };
                    note(d, &mut topics);
                }
            }
            None => pending[side].entry(key).or_default().push_back(m),
        }
        taken += 1;
        if taken & 1023 == 0 {
            for (s, queues) in pending.iter_mut().enumerate() {
                for (key, queue) in queues.iter_mut() {
                    while queue
                        .front()
                        .is_some_and(|f| f.t_publish_ns + HORIZON_NS < now)
                    {
                        let f = queue.pop_front().expect("front");
                        note(unmatched(s, key, &f), &mut topics);
                    }
                }
            }
        }
    }
    for (side, left) in pending.iter().enumerate() {
        for (key, queue) in left {
            for m in queue {
                note(unmatched(side, key, m), &mut topics);
            }
        }
    }
    Ok(Comparison {
        identical: first.is_none(),
        compared,
        first_difference: first,
        topics,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn the_first_differing_field_is_named_by_its_path() {
        let a = json!({"header": {"sequence": 3}, "rotor": [1.0, 2.0, 3.0]});
        let b = json!({"header": {"sequence": 3}, "rotor": [1.0, 2.5, 3.0]});
        let (field, x, y) = first_field_difference(&a, &b).unwrap();
        assert_eq!(field, "rotor[1]");
        assert_eq!((x, y), (json!(2.0), json!(2.5)));
        assert_eq!(first_field_difference(&a, &a), None);
    }

    /// A file with `values` as /vehicle_state messages of slot 1 g1 (sequence i + 1, t = i
    /// ms), interleaved with a supervisor sample stamped in wall-clock time.
    fn file(dir: &std::path::Path, name: &str, values: &[(u64, f64)]) -> RecordingFile {
        let path = dir.join(name);
        let mut w = mcap::Writer::new(std::io::BufWriter::new(
            std::fs::File::create(&path).unwrap(),
        ))
        .unwrap();
        let state = w
            .add_channel(0, "/vehicle_state", "json", &Default::default())
            .unwrap();
        let table = w
            .add_channel(0, "/active_generations", "json", &Default::default())
            .unwrap();
        for (i, (seq, v)) in values.iter().enumerate() {
            let t = i as u64 * 1_000_000;
            let msg = json!({"header": {"sequence": seq, "producer": 1, "generation": 1,
                "t_sample_ns": t, "t_publish_ns": t}, "v": v, "publisher_pid": 100 + i});
            let header = |channel_id, log_time| mcap::records::MessageHeader {
                channel_id,
                sequence: 0,
                log_time,
                publish_time: log_time,
            };
            w.write_to_known_channel(&header(state, t), msg.to_string().as_bytes())
                .unwrap();
            let sup = json!({"header": {"sequence": i + 1, "producer": 1, "generation": 0,
                "t_sample_ns": 0, "t_publish_ns": u64::MAX / 2}});
            w.write_to_known_channel(&header(table, u64::MAX / 2), sup.to_string().as_bytes())
                .unwrap();
        }
        w.finish().unwrap();
        RecordingFile::open(&path).unwrap()
    }

    #[test]
    fn messages_are_matched_by_publisher_and_sequence_and_the_earliest_difference_wins() {
        let dir = std::env::temp_dir().join(format!("aerograsp-compare-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let producers = BTreeMap::from([(1, "state-estimator".to_string())]);
        let base: Vec<(u64, f64)> = (1..=50).map(|s| (s, s as f64 * 0.1)).collect();
        let a = file(&dir, "a.mcap", &base);
        let same = compare(&a, &file(&dir, "b.mcap", &base), &producers).unwrap();
        // The pid differs in every message and is not compared; the supervisor's table is
        // nobody's output under test.
        assert!(same.identical, "{same:?}");
        assert_eq!(same.compared, 50);
        assert_eq!(same.topics.len(), 1);

        let mut changed = base.clone();
        changed[30].1 += 1e-12;
        changed[40].1 += 1.0;
        let c = compare(&a, &file(&dir, "c.mcap", &changed), &producers).unwrap();
        let d = c.first_difference.unwrap();
        assert_eq!((d.kind, d.sequence, d.field.as_str()), ("value", 31, "v"));
        assert_eq!(d.process, "state-estimator");
        assert_eq!(c.compared, 50);

        let mut short = base.clone();
        short.remove(10);
        let c = compare(&a, &file(&dir, "d.mcap", &short), &producers).unwrap();
        let d = c.first_difference.unwrap();
        assert_eq!((d.kind, d.sequence), ("missing", 11));
        assert_eq!(c.compared, 49);
        let c = compare(&file(&dir, "e.mcap", &short), &a, &producers).unwrap();
        assert_eq!(c.first_difference.unwrap().kind, "extra");
        // Nobody under test: nothing compared, nothing different.
        let none = compare(&a, &a, &BTreeMap::new()).unwrap();
        assert_eq!((none.compared, none.identical), (0, true));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn one_ulp_is_a_difference() {
        let x = 0.1f64;
        let y = f64::from_bits(x.to_bits() + 1);
        let a: Value =
            serde_json::from_str(&serde_json::to_string(&json!({"v": x})).unwrap()).unwrap();
        let b: Value =
            serde_json::from_str(&serde_json::to_string(&json!({"v": y})).unwrap()).unwrap();
        assert!(first_field_difference(&a, &b).is_some());
    }
}
