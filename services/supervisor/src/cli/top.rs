//! `aerograsp top`: a live terminal view of a running ensemble (PX4's `uorb top`, `dora inspect
//! top`): per process its rate, wake-up and execution p99 over the last second, deadline
//! misses, overruns, refused samples, generation, role, part and restarts, from the
//! supervisor's status (its members' heartbeats) over the control channel; per topic its rate,
//! from the publishers' own sequence numbers; the recent swaps and fail-overs. Keys: `s` sorts
//! by the next column, `q` (or Esc, Ctrl-C) quits.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use aerograsp_protocol::{ControlReply, ControlRequest, StatusReport, CONTROL_STATUS};
use aerograsp_recording::rates::{TopicRate, TopicRates};
use anyhow::{Context, Result};
use clap::Args;
use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
use ratatui::layout::{Constraint, Layout};
use ratatui::style::{Modifier, Style};
use ratatui::text::Line;
use ratatui::widgets::{Block, Paragraph, Row, Table};

use super::control_client::Session;

#[derive(Args, Debug)]
pub struct TopArgs {
    /// The ensemble's iceoryx2 prefix; needed when several ensembles run.
    #[arg(long, visible_alias = "ensemble")]
    pub prefix: Option<String>,
    /// The run's directory, where its control token is (default: found from the prefix).
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Watch over Zenoh instead, from any machine that reaches ENDPOINT (the vehicle's
    /// `[zenoh] endpoint`, e.g. `tcp/192.168.1.20:7447`): the same view, from the bridge.
    #[arg(long, value_name = "ENDPOINT")]
    pub zenoh: Option<String>,
    /// Refresh period, ms.
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(100..=10_000))]
    pub interval_ms: u64,
}

/// The columns `s` sorts the process table by, in turn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SortBy {
    Name,
    Rate,
    WakeP99,
    ExecP99,
    Misses,
}

impl SortBy {
    fn next(self) -> Self {
        match self {
            Self::Name => Self::Rate,
            Self::Rate => Self::WakeP99,
            Self::WakeP99 => Self::ExecP99,
            Self::ExecP99 => Self::Misses,
            Self::Misses => Self::Name,
        }
    }

    fn label(self) -> &'static str {
        match self {
            Self::Name => "process",
            Self::Rate => "rate",
            Self::WakeP99 => "wake p99",
            Self::ExecP99 => "exec p99",
            Self::Misses => "misses",
        }
    }
}

/// What the screen shows.
struct View {
    prefix: String,
    status: Option<StatusReport>,
    /// Why the newest status is missing (the supervisor silent or gone).
    trouble: Option<String>,
    topics: std::collections::BTreeMap<String, TopicRate>,
    sort: SortBy,
}

pub fn run(a: TopArgs) -> i32 {
    match top(&a) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("error: top: {e:#}");
            1
        }
    }
}

/// What `top` holds of a running ensemble. Fields drop in order: the subscribers before the
/// node that made them.
struct Live {
    source: Source,
    /// Status requests in a row that got no answer.
    silent: u32,
}

enum Source {
    /// On this machine: the control channel and a subscriber per topic.
    Local {
        rates: TopicRates,
        _bus: aerograsp_bus::Bus,
        session: Session,
    },
    /// From another: the bridge's status (with its topic rates) over Zenoh.
    Zenoh {
        session: zenoh::Session,
        prefix: String,
    },
}

/// Unanswered status requests after which the ensemble counts as ended and `top` lets go of
/// its ports (they would keep the ensemble's shared memory alive after its supervisor's
/// clean-up).
const GIVE_UP_AFTER: u32 = 3;

/// The local source: the control channel and the topics of the ensemble on this machine.
fn local(a: &TopArgs) -> Result<(String, Source)> {
    let session =
        Session::open(a.prefix.as_deref(), a.run_dir.as_deref()).map_err(anyhow::Error::msg)?;
    let prefix = session.prefix.clone();
    // Before any port is open: a process on the ensemble's topics that the supervisor does not
    // know is evicted as an intruder.
    session.observe().context("registering as an observer")?;
    let bus =
        aerograsp_bus::Bus::new(&prefix, &format!("top-{}", std::process::id()), u32::MAX, 0)?;
    let rates = TopicRates::new(&bus)?;
    Ok((
        prefix,
        Source::Local {
            rates,
            _bus: bus,
            session,
        },
    ))
}

/// The Zenoh source: the one ensemble (or `--prefix`) the bridge at `endpoint` answers for.
fn over_zenoh(a: &TopArgs, endpoint: &str) -> Result<(String, Source)> {
    let session = super::status::ground_session(endpoint)?;
    let (prefix, _) = aerograsp_zenoh::status_of(
        &session,
        endpoint,
        a.prefix.as_deref(),
        Duration::from_secs(3),
    )?;
    Ok((prefix.clone(), Source::Zenoh { session, prefix }))
}

fn top(a: &TopArgs) -> Result<()> {
    let (prefix, source) = match &a.zenoh {
        Some(e) => over_zenoh(a, e)?,
        None => local(a)?,
    };
    let mut live = Some(Live { source, silent: 0 });
    let mut view = View {
        prefix,
        status: None,
        trouble: None,
        topics: Default::default(),
        sort: SortBy::Name,
    };
    let interval = Duration::from_millis(a.interval_ms);
    {
        use std::io::IsTerminal;
        if !std::io::stdout().is_terminal() {
            anyhow::bail!("top draws on a terminal; for a script use `aerograsp status --json`");
        }
    }
    // SIGTERM or SIGHUP must not leave the terminal raw: the loop ends on the flag.
    let stop = crate::ensemble::run::stop_flag()?;
    // Nothing may write over the screen: iceoryx2's messages (when the ensemble's clean-up
    // removes what top still holds, say) are silenced while it is up.
    aerograsp_bus::set_iceoryx_log_level(5);
    let mut terminal = ratatui::try_init().context("setting up the terminal")?;
    let result = (|| -> Result<()> {
        let mut next = Instant::now();
        loop {
            if stop.load(std::sync::atomic::Ordering::SeqCst) {
                return Ok(());
            }
            if Instant::now() >= next {
                next = Instant::now() + interval;
                if let Some(l) = live.as_mut() {
                    refresh(l, &mut view);
                    if l.silent >= GIVE_UP_AFTER {
                        live = None;
                        view.trouble = Some(
                            "the ensemble ended (its supervisor stopped answering); top let go \
                             of its topics"
                                .into(),
                        );
                    }
                }
                terminal.draw(|f| draw(f, &view))?;
            }
            let wait = next
                .saturating_duration_since(Instant::now())
                .min(Duration::from_millis(100));
            if event::poll(wait)? {
                if let Event::Key(k) = event::read()? {
                    if k.kind != KeyEventKind::Press {
                        continue;
                    }
                    match k.code {
                        KeyCode::Char('q') | KeyCode::Esc => return Ok(()),
                        KeyCode::Char('c') if k.modifiers.contains(KeyModifiers::CONTROL) => {
                            return Ok(())
                        }
                        KeyCode::Char('s') => {
                            view.sort = view.sort.next();
                            terminal.draw(|f| draw(f, &view))?;
                        }
                        _ => {}
                    }
                }
            }
        }
    })();
    ratatui::restore();
    result
}

fn refresh(live: &mut Live, view: &mut View) {
    match &mut live.source {
        Source::Local { rates, session, .. } => {
            let req = ControlRequest::new(CONTROL_STATUS, "", "").expect("empty names fit");
            match session.call(req, Duration::from_secs(1)) {
                Ok(ControlReply::Status(s)) => {
                    view.status = Some(*s);
                    view.trouble = None;
                    live.silent = 0;
                }
                Ok(other) => view.trouble = Some(format!("unexpected reply {}", other.to_json())),
                Err(e) => {
                    live.silent += 1;
                    view.trouble = Some(format!("{e} (showing the last answer)"));
                }
            }
            match rates.poll(aerograsp_runtime::clock::monotonic_ns()) {
                Ok(Some(t)) => view.topics = t,
                Ok(None) => {}
                Err(e) => view.trouble = Some(format!("reading the topics: {e:#}")),
            }
        }
        Source::Zenoh { session, prefix } => {
            let got = aerograsp_zenoh::status_of(
                session,
                "the bridge",
                Some(prefix),
                Duration::from_secs(1),
            );
            match got {
                Ok((_, mut v)) => {
                    let topics = v
                        .get_mut("topic_rates")
                        .map(serde_json::Value::take)
                        .and_then(|t| serde_json::from_value(t).ok());
                    match serde_json::from_value::<StatusReport>(v) {
                        Ok(s) => {
                            view.status = Some(s);
                            view.trouble = None;
                            live.silent = 0;
                        }
                        Err(e) => view.trouble = Some(format!("unreadable status: {e}")),
                    }
                    if let Some(t) = topics {
                        view.topics = t;
                    }
                }
                Err(e) => {
                    // The bridge goes with the run: silence is its end, as on this machine.
                    live.silent += 1;
                    view.trouble = Some(format!("{e:#} (showing the last answer)"));
                }
            }
        }
    }
}

fn draw(f: &mut ratatui::Frame, v: &View) {
    let empty = Vec::new();
    let procs = v.status.as_ref().map_or(&empty, |s| &s.processes);
    let events = v
        .status
        .as_ref()
        .map_or(0, |s| (s.swaps.len() + s.failovers.len()).min(6));
    let [head, table, topics, recent, keys] = Layout::vertical([
        Constraint::Length(2),
        Constraint::Length(procs.len() as u16 + 3),
        Constraint::Min(4),
        Constraint::Length(events as u16 + 2),
        Constraint::Length(1),
    ])
    .areas(f.area());

    let headline = match &v.status {
        Some(s) => format!(
            "aerograsp top: ensemble {} (prefix {}, {}), mission time {:.1} s",
            s.ensemble, s.prefix, s.mode, s.mission_time_s
        ),
        None => format!("aerograsp top: prefix {}", v.prefix),
    };
    let trouble = v
        .trouble
        .as_ref()
        .map(|t| format!("supervisor: {t}"))
        .unwrap_or_default();
    f.render_widget(
        Paragraph::new(vec![Line::from(headline), Line::from(trouble)]),
        head,
    );

    let mut rows: Vec<&aerograsp_protocol::ProcessStatus> = procs.iter().collect();
    match v.sort {
        SortBy::Name => rows.sort_by(|a, b| (&a.name, a.generation).cmp(&(&b.name, b.generation))),
        SortBy::Rate => rows.sort_by(|a, b| b.measured_rate_hz.total_cmp(&a.measured_rate_hz)),
        SortBy::WakeP99 => rows.sort_by(|a, b| b.wake_p99_us.total_cmp(&a.wake_p99_us)),
        SortBy::ExecP99 => rows.sort_by(|a, b| b.exec_p99_us.total_cmp(&a.exec_p99_us)),
        SortBy::Misses => rows.sort_by_key(|p| std::cmp::Reverse(p.deadline_misses)),
    }
    let columns = [
        "process", "role", "part", "gen", "pid", "rate", "wake p99", "exec p99", "misses",
        "overruns", "rejected", "restarts",
    ];
    let header = Row::new(columns.iter().map(|c| {
        if *c == v.sort.label() {
            format!("{c}▼")
        } else {
            c.to_string()
        }
    }))
    .style(Style::default().add_modifier(Modifier::BOLD));
    let us = |x: f64| {
        if x > 0.0 {
            format!("{x:.0} µs")
        } else {
            "-".into()
        }
    };
    let body = rows.iter().map(|p| {
        Row::new(vec![
            p.name.clone(),
            p.role.clone().unwrap_or_else(|| "-".into()),
            p.state.clone(),
            p.generation.to_string(),
            p.pid.to_string(),
            if p.measured_rate_hz > 0.0 {
                format!("{:.0} Hz", p.measured_rate_hz)
            } else {
                "-".into()
            },
            us(p.wake_p99_us),
            us(p.exec_p99_us),
            p.deadline_misses.to_string(),
            p.overruns.to_string(),
            p.rejected_samples.to_string(),
            p.restarts.to_string(),
        ])
    });
    let widths = [
        Constraint::Length(17),
        Constraint::Length(9),
        Constraint::Length(9),
        Constraint::Length(4),
        Constraint::Length(8),
        Constraint::Length(8),
        Constraint::Length(10),
        Constraint::Length(10),
        Constraint::Length(7),
        Constraint::Length(9),
        Constraint::Length(9),
        Constraint::Length(9),
    ];
    f.render_widget(
        Table::new(body, widths)
            .header(header)
            .block(Block::bordered().title(" processes (p99 over the last second) ")),
        table,
    );

    let topic_rows = v.topics.iter().map(|(name, r)| {
        Row::new(vec![
            format!("/{name}"),
            format!("{:.0} Hz", r.rate_hz),
            r.publishers.to_string(),
        ])
    });
    f.render_widget(
        Table::new(
            topic_rows,
            [
                Constraint::Length(24),
                Constraint::Length(10),
                Constraint::Length(10),
            ],
        )
        .header(
            Row::new(["topic", "rate", "publishers"])
                .style(Style::default().add_modifier(Modifier::BOLD)),
        )
        .block(Block::bordered().title(" topics ")),
        topics,
    );

    let mut lines: Vec<Line> = Vec::new();
    if let Some(s) = &v.status {
        for r in s.swaps.iter().rev().take(3) {
            lines.push(Line::from(format!(
                "swap {} g{} → g{} ({}): {:?} at {}",
                r.role,
                r.from_generation.map_or("-".into(), |g| g.to_string()),
                r.to_generation.map_or("-".into(), |g| g.to_string()),
                r.to_variant,
                r.result,
                r.committed_s.map_or("-".into(), |t| format!("{t:.3} s")),
            )));
        }
        for r in s.failovers.iter().rev().take(3) {
            lines.push(Line::from(format!(
                "fail-over {} g{} → g{} at {:.3} s: {}",
                r.role, r.from_generation, r.to_generation, r.committed_s, r.cause
            )));
        }
    }
    f.render_widget(
        Paragraph::new(lines).block(Block::bordered().title(" swaps and fail-overs ")),
        recent,
    );
    f.render_widget(
        Paragraph::new(format!(
            "q quit · s sort (by {}) · refresh as --interval-ms",
            v.sort.label()
        )),
        keys,
    );
}
