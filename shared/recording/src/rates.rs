//! Per-topic publish rates of a running ensemble, from the publishers' own sequence numbers
//! (what `aerograsp top` shows): a subscriber that reads a few samples now and then still
//! counts every sample sent, since each carries its publisher's count.

use std::collections::{BTreeMap, BTreeSet};

use aerograsp_bus::{Bus, Subscriber, Topic};
use anyhow::Result;
use serde::Serialize;

use crate::{Seen, Sequences, TopicVisitor};

/// One topic's rate over the last poll.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct TopicRate {
    /// Samples per second, summed over publishers.
    pub rate_hz: f64,
    /// Publishers whose sequence moved since the poll before.
    pub publishers: usize,
}

trait RateTap {
    fn topic(&self) -> &'static str;
    /// Samples sent since the last poll (from sequence numbers), and by how many publishers.
    fn poll(&mut self) -> Result<(u64, usize)>;
}

struct Tap<T: Topic> {
    subscriber: Subscriber<T>,
    sequences: Sequences,
}

impl<T: Topic> RateTap for Tap<T> {
    fn topic(&self) -> &'static str {
        T::NAME
    }

    fn poll(&mut self) -> Result<(u64, usize)> {
        let (mut sent, mut moved) = (0u64, BTreeSet::new());
        let sequences = &mut self.sequences;
        self.subscriber
            .drain_from(|s, origin| match sequences.seen(s.header(), origin) {
                // A publisher first seen: its count so far is not this poll's.
                (key, Seen::First) => {
                    moved.insert(key);
                }
                (key, Seen::After(n)) => {
                    sent += n;
                    moved.insert(key);
                }
                (_, Seen::OutOfOrder) => {}
            })?;
        Ok((sent, moved.len()))
    }
}

struct Builder<'a> {
    bus: &'a Bus,
    taps: Vec<Box<dyn RateTap>>,
    skip: &'a [&'a str],
}

impl TopicVisitor for Builder<'_> {
    fn visit<T: Topic + Serialize + serde::de::DeserializeOwned>(&mut self) -> Result<()> {
        // Not the supervisor's own topics: every generation must subscribe to them, within
        // a service's subscriber limit, and a viewer must never take the place a restart or a
        // swap's new process needs.
        if crate::compare::SUPERVISOR_TOPICS.contains(&T::NAME) || self.skip.contains(&T::NAME) {
            return Ok(());
        }
        self.taps.push(Box::new(Tap::<T> {
            subscriber: self.bus.subscriber::<T>()?,
            sequences: Sequences::default(),
        }));
        Ok(())
    }
}

/// A subscriber on every recorded topic, polled for rates.
pub struct TopicRates {
    taps: Vec<Box<dyn RateTap>>,
    last_poll_ns: Option<u64>,
}

impl TopicRates {
    pub fn new(bus: &Bus) -> Result<Self> {
        Self::new_except(bus, &[])
    }

    /// Every topic but `skip` (a caller that already subscribes to those counts them itself:
    /// a viewer takes one of a topic's places, never two).
    pub fn new_except(bus: &Bus, skip: &[&str]) -> Result<Self> {
        let mut b = Builder {
            bus,
            taps: Vec::new(),
            skip,
        };
        crate::visit_recorded_types(&mut b)?;
        Ok(Self {
            taps: b.taps,
            last_poll_ns: None,
        })
    }

    /// Read every queue at `now_ns` (CLOCK_MONOTONIC); the rates since the last poll (None at
    /// the first, which only learns each publisher's count).
    pub fn poll(&mut self, now_ns: u64) -> Result<Option<BTreeMap<String, TopicRate>>> {
        let since = self.last_poll_ns.replace(now_ns);
        let mut out = BTreeMap::new();
        for tap in &mut self.taps {
            let (sent, publishers) = tap.poll()?;
            if let Some(t0) = since {
                let dt = now_ns.saturating_sub(t0).max(1) as f64 * 1e-9;
                out.insert(
                    tap.topic().to_string(),
                    TopicRate {
                        rate_hz: sent as f64 / dt,
                        publishers,
                    },
                );
            }
        }
        Ok(since.map(|_| out))
    }
}
