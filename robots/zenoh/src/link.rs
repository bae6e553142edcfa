//! What crosses the link, apart from the transport: joint states checked and mapped to the
//! model's joints, velocity commands handed from the control thread to a sender thread
//! without a lock or an allocation, and commands checked on the robot's side.
//!
//! The transport ([`crate::ZenohRobot`], [`crate::serve`]) only moves bytes; every decision
//! (drop, reject, stale) is made here, so it is tested without a network.
//!
//! ```
//! use std::time::{Duration, Instant};
//! use sot_zenoh::cdr::{JointState, Header, Time, Message};
//! use sot_zenoh::link::StateInbox;
//! use sot_core::driver::Health;
//!
//! let names = vec!["j1".to_string(), "j2".to_string()];
//! let inbox = StateInbox::new(&names, 0.02, false, "joint_states");
//! let t0 = Instant::now();
//! assert_eq!(inbox.health(t0), Health::NoState);
//! let msg = JointState {
//!     header: Header { stamp: Time { sec: 10, nanosec: 0 }, frame_id: String::new() },
//!     // the robot's order need not be the model's: states are mapped by name
//!     name: vec!["j2".into(), "j1".into()],
//!     position: vec![0.2, 0.1],
//!     ..Default::default()
//! };
//! inbox.accept(&msg.to_cdr(), 10.0, t0).unwrap();
//! let mut q = [0.0; 2];
//! assert!(inbox.read_q(&mut q));
//! assert_eq!(q, [0.1, 0.2]);
//! assert!(inbox.health(t0 + Duration::from_millis(5)).is_ok());
//! assert!(matches!(inbox.health(t0 + Duration::from_millis(30)), Health::Stale { .. }));
//! ```

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use arc_swap::ArcSwapOption;
use sot_core::driver::Health;

use crate::cdr::{Float64MultiArray, JointState, Message, Time};

/// This machine's clock, seconds since the Unix epoch (what ROS 2 stamps with).
pub fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// A ROS 2 stamp for `secs` since the epoch.
pub fn stamp(secs: f64) -> Time {
    let s = secs.max(0.0);
    let sec = s.floor();
    Time {
        sec: sec.min(f64::from(i32::MAX)) as i32,
        nanosec: (((s - sec) * 1e9) as u32).min(999_999_999),
    }
}

/// Decodes one message that arrived on `key`; a payload that is not one is `Malformed`.
fn decode<M: Message>(payload: &[u8], key: &str) -> Result<M, Dropped> {
    M::from_cdr(payload).map_err(|e| Dropped::Malformed {
        key: key.to_owned(),
        ty: M::TYPE,
        reason: e.to_string(),
    })
}

/// One accepted joint state, in the model's joint order.
#[derive(Debug, Clone, PartialEq)]
pub struct StateSample {
    /// Positions.
    pub q: Vec<f64>,
    /// Velocities (zeros when the message had none).
    pub qd: Vec<f64>,
    /// The header stamp, seconds since the epoch.
    pub stamp: f64,
    /// When it arrived here.
    pub received: Instant,
    /// When it arrived here, by this machine's clock (seconds since the epoch): minus
    /// `stamp`, the one-way latency when both ends share a clock.
    pub received_unix: f64,
}

/// Why a message was not used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Dropped {
    /// Not a valid message of its type (CDR).
    #[error("{key}: not a valid {ty}: {reason}")]
    Malformed {
        /// The key expression.
        key: String,
        /// The ROS 2 type.
        ty: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A joint state that does not name exactly the model's joints; the robot stops until a
    /// good one arrives.
    #[error("{key}: {reason}")]
    Rejected {
        /// The key expression.
        key: String,
        /// Which joints are unknown, missing or repeated.
        reason: String,
    },
    /// Older than, or as old as, one already used.
    #[error("out of order")]
    OutOfOrder,
    /// Older than the limit when it arrived.
    #[error("stale: {age_ms:.1} ms old")]
    Stale {
        /// Its age, ms.
        age_ms: f64,
    },
    /// Stamped further ahead than the clock tolerance allows: of this machine's clock (when
    /// stamps are checked), or of the stream's own progress.
    #[error("stamped {ahead_ms:.1} ms in the future")]
    Future {
        /// How far ahead, ms.
        ahead_ms: f64,
    },
    /// A sequence number too far ahead of the source's last one to be a lost stretch of
    /// messages: forged or corrupt, so it does not move the source's window.
    #[error("sequence number {seq} is more than {window} past the last one ({last})")]
    OutOfWindow {
        /// The number it carried.
        seq: i64,
        /// The source's last one.
        last: i64,
        /// The window.
        window: u64,
    },
    /// From another source than the one the link serves, while that one is live.
    #[error("from {sender}, while {owner} owns the link")]
    Foreign {
        /// The sender.
        sender: Source,
        /// The source being served.
        owner: Source,
    },
}

/// Who sent a message: the 16-byte id of its [`Attachment`] (a Zenoh session id for
/// sot-bt and rmw_zenoh publishers), or none (a publisher that attaches nothing, such as
/// zenoh-bridge-ros2dds): all of those count as one source.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Source {
    /// The attachment's id.
    Id([u8; 16]),
    /// No attachment.
    Unattributed,
}

impl std::fmt::Display for Source {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Source::Id(id) => {
                f.write_str("source ")?;
                for b in id {
                    write!(f, "{b:02x}")?;
                }
                Ok(())
            }
            Source::Unattributed => f.write_str("a source with no attachment"),
        }
    }
}

/// Counts of what arrived.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Counts {
    /// Used.
    pub accepted: u64,
    /// Dropped as out of order.
    pub out_of_order: u64,
    /// Dropped as stale.
    pub stale: u64,
    /// Rejected or malformed.
    pub rejected: u64,
    /// Dropped as stamped in the future.
    pub future: u64,
    /// Dropped for a sequence number beyond the window.
    pub out_of_window: u64,
    /// Dropped as sent by another source than the owner.
    pub foreign: u64,
    /// Times a new source took the link over from a silent one.
    pub takeovers: u64,
}

/// The counts as `key=value` words, the form every summary line prints them in.
///
/// ```
/// let c = sot_zenoh::link::Counts { accepted: 3, foreign: 1, ..Default::default() };
/// assert_eq!(
///     c.to_string(),
///     "accepted=3 out_of_order=0 out_of_window=0 stale=0 future=0 rejected=0 foreign=1 takeovers=0"
/// );
/// ```
impl std::fmt::Display for Counts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "accepted={} out_of_order={} out_of_window={} stale={} future={} rejected={} foreign={} takeovers={}",
            self.accepted,
            self.out_of_order,
            self.out_of_window,
            self.stale,
            self.future,
            self.rejected,
            self.foreign,
            self.takeovers
        )
    }
}

/// What an inbox saw: counts by outcome, the last rejection in words, and notices (a new
/// foreign source, a takeover, a forged-looking number) for whoever reports them.
#[derive(Default)]
struct Tally {
    accepted: AtomicU64,
    out_of_order: AtomicU64,
    stale: AtomicU64,
    rejected: AtomicU64,
    future: AtomicU64,
    out_of_window: AtomicU64,
    foreign: AtomicU64,
    takeovers: AtomicU64,
    last_error: Mutex<Option<String>>,
    notices: Mutex<std::collections::VecDeque<String>>,
}

/// Notices kept until someone drains them: a reporter that never does keeps only the
/// latest, so memory stays bounded.
const NOTICES_KEPT: usize = 64;

/// Whether the `n`-th drop of a kind (1-based) is worth a notice: the first, then 10, 100,
/// … so a flood is reported in a few lines that still give its size.
fn worth_noticing(mut n: u64) -> bool {
    while n >= 10 && n.is_multiple_of(10) {
        n /= 10;
    }
    n == 1
}

impl Tally {
    /// Counts `r`; a rejection is also kept in words. Returns whether `r` is one.
    fn record(&self, r: &Result<(), Dropped>, key: &str) -> bool {
        let n = self.count(r);
        match r {
            Err(e @ (Dropped::Rejected { .. } | Dropped::Malformed { .. })) => {
                *self
                    .last_error
                    .lock()
                    .unwrap_or_else(PoisonError::into_inner) = Some(e.to_string());
                true
            }
            Err(e @ (Dropped::Future { .. } | Dropped::OutOfWindow { .. })) => {
                if worth_noticing(n) {
                    self.notice(format!("{key}: dropped ({n} so far): {e}"));
                }
                false
            }
            _ => false,
        }
    }
    fn notice(&self, text: String) {
        let mut q = self.notices.lock().unwrap_or_else(PoisonError::into_inner);
        if q.len() == NOTICES_KEPT {
            q.pop_front();
        }
        q.push_back(text);
    }
    fn drain_notices(&self) -> Vec<String> {
        self.notices
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .drain(..)
            .collect()
    }
    fn last_error(&self) -> Option<String> {
        self.last_error
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }
    fn counts(&self) -> Counts {
        Counts {
            accepted: self.accepted.load(Ordering::Relaxed),
            out_of_order: self.out_of_order.load(Ordering::Relaxed),
            stale: self.stale.load(Ordering::Relaxed),
            rejected: self.rejected.load(Ordering::Relaxed),
            future: self.future.load(Ordering::Relaxed),
            out_of_window: self.out_of_window.load(Ordering::Relaxed),
            foreign: self.foreign.load(Ordering::Relaxed),
            takeovers: self.takeovers.load(Ordering::Relaxed),
        }
    }
    /// Counts `r`; returns the new count of its kind.
    fn count(&self, r: &Result<(), Dropped>) -> u64 {
        let c = match r {
            Ok(()) => &self.accepted,
            Err(Dropped::OutOfOrder) => &self.out_of_order,
            Err(Dropped::Stale { .. }) => &self.stale,
            Err(Dropped::Future { .. }) => &self.future,
            Err(Dropped::OutOfWindow { .. }) => &self.out_of_window,
            Err(Dropped::Foreign { .. }) => &self.foreign,
            Err(_) => &self.rejected,
        };
        c.fetch_add(1, Ordering::Relaxed) + 1
    }
}

/// How a link judges who may send and what counts as in order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Admission {
    /// A source silent this long (s) loses the link: the next source to send takes it over,
    /// and the same source starts a fresh sequence (a restarted peer, or one back after an
    /// outage).
    pub silence_s: f64,
    /// How far past a source's last sequence number the next may be; further is
    /// [`Dropped::OutOfWindow`] and moves nothing.
    pub seq_window: u64,
    /// How far ahead a stamp may be (s): of this machine's clock when stamps are checked,
    /// of the stream's own progress since its first message otherwise.
    pub clock_tolerance_s: f64,
}

/// The stream being served: its source, where its numbers and stamps are, and when it
/// last sent.
#[derive(Debug, Clone, Copy)]
struct Owner {
    source: Source,
    last_seq: Option<i64>,
    last_stamp: Option<f64>,
    /// A stamp and its arrival, as the reference for how far stamps may run ahead.
    base: Option<(f64, Instant)>,
    last_accepted: Instant,
}

/// Stamps may run ahead of arrivals by this rate at most (100 ppm: a free-running quartz
/// clock) beyond the tolerance, so that a slow drift between unsynchronised clocks is not
/// taken for the future.
const DRIFT_ALLOWANCE: f64 = 1e-4;

/// One source at a time, sequence numbers in a window, stamps in order and not from the
/// future: the rules that both inboxes apply, in the order that makes a drop leave the
/// served stream untouched.
#[derive(Debug, Default)]
struct Gate {
    owner: Option<Owner>,
}

/// One message as the gate sees it.
struct Incoming {
    source: Source,
    seq: Option<i64>,
    stamp: Option<f64>,
    received: Instant,
}

impl Gate {
    /// Admits `m` or says why not; returns the source it took the link from, if any.
    fn admit(
        &mut self,
        m: &Incoming,
        rules: &Admission,
        tally: &Tally,
        key: &str,
    ) -> Result<(), Dropped> {
        let fresh = Owner {
            source: m.source,
            last_seq: None,
            last_stamp: None,
            base: None,
            last_accepted: m.received,
        };
        let mut o = match self.owner {
            None => fresh,
            Some(o) => {
                let silent = m
                    .received
                    .saturating_duration_since(o.last_accepted)
                    .as_secs_f64()
                    > rules.silence_s;
                if o.source != m.source {
                    if !silent {
                        let n = tally.foreign.load(Ordering::Relaxed) + 1;
                        let e = Dropped::Foreign {
                            sender: m.source,
                            owner: o.source,
                        };
                        if worth_noticing(n) {
                            tally.notice(format!("{key}: dropped ({n} so far): {e}"));
                        }
                        return Err(e);
                    }
                    tally.takeovers.fetch_add(1, Ordering::Relaxed);
                    tally.notice(format!(
                        "{key}: {} takes the link over from {}, silent for {:.1} ms",
                        m.source,
                        o.source,
                        m.received
                            .saturating_duration_since(o.last_accepted)
                            .as_secs_f64()
                            * 1e3
                    ));
                    fresh
                } else if silent {
                    fresh
                } else {
                    o
                }
            }
        };
        if let (Some(seq), Some(last)) = (m.seq, o.last_seq) {
            if seq <= last {
                return Err(Dropped::OutOfOrder);
            }
            if seq.abs_diff(last) > rules.seq_window {
                return Err(Dropped::OutOfWindow {
                    seq,
                    last,
                    window: rules.seq_window,
                });
            }
        }
        if let Some(stamp) = m.stamp {
            if o.last_stamp.is_some_and(|l| stamp <= l) {
                return Err(Dropped::OutOfOrder);
            }
            if let Some((s0, r0)) = o.base {
                let elapsed = m.received.saturating_duration_since(r0).as_secs_f64();
                let ahead = (stamp - s0) - elapsed;
                if ahead > rules.clock_tolerance_s + DRIFT_ALLOWANCE * elapsed {
                    return Err(Dropped::Future {
                        ahead_ms: ahead * 1e3,
                    });
                }
                // A stamp behind the reference (a slower clock, or a reference that came
                // late) becomes the reference: stricter, never looser.
                if ahead < 0.0 {
                    o.base = Some((stamp, m.received));
                }
            } else {
                o.base = Some((stamp, m.received));
            }
            o.last_stamp = Some(stamp);
        }
        if m.seq.is_some() {
            o.last_seq = m.seq;
        }
        o.last_accepted = m.received;
        self.owner = Some(o);
        Ok(())
    }
}

/// The controller's side of the joint states: the subscriber's callback
/// [`accept`](Self::accept)s messages, the control thread reads the latest
/// ([`read_q`](Self::read_q), [`health`](Self::health)) wait-free and without allocating.
pub struct StateInbox {
    key: String,
    names: Vec<String>,
    index: HashMap<String, usize>,
    limit_s: f64,
    check_stamp_age: bool,
    rules: Admission,
    latest: ArcSwapOption<StateSample>,
    gate: Mutex<Gate>,
    rejected: AtomicBool,
    tally: Tally,
}

/// The default [`Admission::seq_window`]: 2^16 messages, a minute at 1 kHz, far more than
/// any outage shorter than the silence that resets a source.
pub const SEQ_WINDOW: u64 = 1 << 16;
/// The default [`Admission::clock_tolerance_s`], 0.25 s.
pub const CLOCK_TOLERANCE_S: f64 = 0.25;

impl StateInbox {
    /// An inbox for the joints `names` (the model's order), states at most `limit_s` old,
    /// arriving on `key` (named in errors).
    pub fn new(names: &[String], limit_s: f64, check_stamp_age: bool, key: &str) -> Self {
        Self {
            key: key.to_owned(),
            names: names.to_vec(),
            index: names
                .iter()
                .enumerate()
                .map(|(i, n)| (n.clone(), i))
                .collect(),
            limit_s,
            check_stamp_age,
            rules: Admission {
                silence_s: limit_s,
                seq_window: SEQ_WINDOW,
                clock_tolerance_s: CLOCK_TOLERANCE_S,
            },
            latest: ArcSwapOption::empty(),
            gate: Mutex::new(Gate::default()),
            rejected: AtomicBool::new(false),
            tally: Tally::default(),
        }
    }

    /// With these rules for sources, sequence numbers and stamps (by default: silence is
    /// the state limit, [`SEQ_WINDOW`], [`CLOCK_TOLERANCE_S`]).
    pub fn with_admission(mut self, rules: Admission) -> Self {
        self.rules = rules;
        self
    }

    /// Takes one message with no attachment that arrived at `received` (`now_unix` by this
    /// machine's clock).
    pub fn accept(&self, payload: &[u8], now_unix: f64, received: Instant) -> Result<(), Dropped> {
        self.accept_from(payload, None, now_unix, received)
    }

    /// Takes one message with its attachment, if any ([`Attachment`]: who sent it, and its
    /// sequence number). One source is served at a time: the first, until it has been
    /// silent for longer than the state limit.
    pub fn accept_from(
        &self,
        payload: &[u8],
        attachment: Option<&[u8]>,
        now_unix: f64,
        received: Instant,
    ) -> Result<(), Dropped> {
        let r = self.accept_inner(payload, attachment, now_unix, received);
        if self.tally.record(&r, &self.key) {
            self.rejected.store(true, Ordering::Release);
        } else if r.is_ok() {
            self.rejected.store(false, Ordering::Release);
        }
        r
    }

    fn accept_inner(
        &self,
        payload: &[u8],
        attachment: Option<&[u8]>,
        now_unix: f64,
        received: Instant,
    ) -> Result<(), Dropped> {
        let m: JointState = decode(payload, &self.key)?;
        let a = parse_attachment(attachment, &self.key)?;
        let (q, qd) = self.map(&m)?;
        let stamp = m.header.stamp.as_secs_f64();
        if self.check_stamp_age {
            check_stamp(now_unix - stamp, self.limit_s, self.rules.clock_tolerance_s)?;
        }
        self.gate
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .admit(
                &Incoming {
                    source: a.map_or(Source::Unattributed, |a| Source::Id(a.source)),
                    seq: a.map(|a| a.seq),
                    stamp: Some(stamp),
                    received,
                },
                &self.rules,
                &self.tally,
                &self.key,
            )?;
        self.latest.store(Some(Arc::new(StateSample {
            q,
            qd,
            stamp,
            received,
            received_unix: now_unix,
        })));
        Ok(())
    }

    fn map(&self, m: &JointState) -> Result<(Vec<f64>, Vec<f64>), Dropped> {
        let reject = |reason: String| Dropped::Rejected {
            key: self.key.clone(),
            reason,
        };
        if m.position.len() != m.name.len() {
            return Err(reject(format!(
                "{} joint names but {} positions",
                m.name.len(),
                m.position.len()
            )));
        }
        if !m.velocity.is_empty() && m.velocity.len() != m.name.len() {
            return Err(reject(format!(
                "{} joint names but {} velocities",
                m.name.len(),
                m.velocity.len()
            )));
        }
        let n = self.names.len();
        let mut q = vec![f64::NAN; n];
        let mut qd = vec![0.0; n];
        let mut seen = vec![false; n];
        let mut unknown = Vec::new();
        let mut twice = Vec::new();
        for (k, name) in m.name.iter().enumerate() {
            match self.index.get(name) {
                Some(&i) if seen[i] => twice.push(name.as_str()),
                Some(&i) => {
                    seen[i] = true;
                    q[i] = m.position[k];
                    if let Some(v) = m.velocity.get(k) {
                        qd[i] = *v;
                    }
                }
                None => unknown.push(name.as_str()),
            }
        }
        let missing: Vec<&str> = (0..n)
            .filter(|i| !seen[*i])
            .map(|i| self.names[i].as_str())
            .collect();
        let mut why = Vec::new();
        if !unknown.is_empty() {
            why.push(format!("unknown joints {}", unknown.join(", ")));
        }
        if !missing.is_empty() {
            why.push(format!("missing joints {}", missing.join(", ")));
        }
        if !twice.is_empty() {
            why.push(format!("joints named twice {}", twice.join(", ")));
        }
        if !why.is_empty() {
            return Err(reject(format!(
                "JointState with {} (the model's joints: {})",
                why.join("; "),
                self.names.join(", ")
            )));
        }
        if let Some(i) = q.iter().position(|v| !v.is_finite()) {
            return Err(reject(format!(
                "JointState with a position of {} that is not finite",
                self.names[i]
            )));
        }
        Ok((q, qd))
    }

    /// Control thread: the latest positions into `q`; false (and `q` untouched) if none.
    pub fn read_q(&self, q: &mut [f64]) -> bool {
        let g = self.latest.load();
        match &*g {
            Some(s) if s.q.len() == q.len() => {
                q.copy_from_slice(&s.q);
                true
            }
            _ => false,
        }
    }

    /// Control thread: the latest positions and velocities; false if none.
    pub fn read(&self, q: &mut [f64], qd: &mut [f64]) -> bool {
        let g = self.latest.load();
        match &*g {
            Some(s) if s.q.len() == q.len() && s.qd.len() == qd.len() => {
                q.copy_from_slice(&s.q);
                qd.copy_from_slice(&s.qd);
                true
            }
            _ => false,
        }
    }

    /// The latest accepted sample.
    pub fn latest(&self) -> Option<Arc<StateSample>> {
        self.latest.load_full()
    }

    /// Control thread: whether the latest state can be controlled from at `now`.
    pub fn health(&self, now: Instant) -> Health {
        if self.rejected.load(Ordering::Acquire) {
            return Health::Rejected;
        }
        let g = self.latest.load();
        match &*g {
            None => Health::NoState,
            Some(s) => {
                let age_s = now.saturating_duration_since(s.received).as_secs_f64();
                if age_s > self.limit_s {
                    Health::Stale {
                        age_s,
                        limit_s: self.limit_s,
                    }
                } else {
                    Health::Ok
                }
            }
        }
    }

    /// The last rejection, in words (which joints, on which key).
    pub fn last_error(&self) -> Option<String> {
        self.tally.last_error()
    }

    /// What arrived so far.
    pub fn counts(&self) -> Counts {
        self.tally.counts()
    }

    /// What happened since the last call that a person should hear of (a foreign source, a
    /// takeover, stamps from the future, forged-looking numbers), each with its count.
    pub fn drain_notices(&self) -> Vec<String> {
        self.tally.drain_notices()
    }
}

/// The attachment, if there is one: one that is there but not rmw_zenoh's layout is a
/// rejection, not a message from nobody.
fn parse_attachment(a: Option<&[u8]>, key: &str) -> Result<Option<Attachment>, Dropped> {
    match a {
        None => Ok(None),
        Some(b) => Attachment::from_bytes(b).map(Some).ok_or_else(|| Dropped::Rejected {
            key: key.to_owned(),
            reason: format!(
                "an attachment of {} bytes, not rmw_zenoh's 33 (sequence number, stamp, 16-byte id)",
                b.len()
            ),
        }),
    }
}

/// A message `age_s` old by this machine's clock: stale past `limit_s`, from the future
/// past `tolerance_s`.
fn check_stamp(age_s: f64, limit_s: f64, tolerance_s: f64) -> Result<(), Dropped> {
    if age_s > limit_s {
        return Err(Dropped::Stale {
            age_ms: age_s * 1e3,
        });
    }
    if -age_s > tolerance_s {
        return Err(Dropped::Future {
            ahead_ms: -age_s * 1e3,
        });
    }
    Ok(())
}

/// What `sotbt serve` reports of the link on its status topic (as JSON in a
/// `std_msgs/String`), so that the controller hears of every stop and every drop on the
/// robot's side.
///
/// ```
/// use sot_zenoh::link::LinkStatus;
/// let s = LinkStatus { report: 3, watchdog_stops: 1, ..Default::default() };
/// let back = LinkStatus::from_json(&s.to_json()).unwrap();
/// assert_eq!(back, s);
/// ```
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct LinkStatus {
    /// 1, 2, … per report.
    pub report: u64,
    /// The command source served ([`Source`], in words), if any has sent.
    pub owner: Option<String>,
    /// Whether the robot is moving on a live command (false: stopped at zero velocity).
    pub commanded: bool,
    /// Times the watchdog stopped the robot.
    pub watchdog_stops: u64,
    /// Commands received, by outcome.
    pub commands: Counts,
    /// What happened since the previous report (a foreign source, a takeover, a watchdog
    /// stop, a rejected command), in words.
    pub notices: Vec<String>,
}

impl LinkStatus {
    /// As JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }
    /// From JSON.
    pub fn from_json(text: &str) -> Result<Self, String> {
        serde_json::from_str(text).map_err(|e| e.to_string())
    }
}

/// The velocity command, from the control thread to the sender thread: a sequence lock over
/// atomics, so that the control thread never waits and never allocates.
pub struct CommandSlot {
    seq: AtomicU64,
    vals: Box<[AtomicU64]>,
}

impl CommandSlot {
    /// A slot for `n` joints.
    pub fn new(n: usize) -> Self {
        Self {
            seq: AtomicU64::new(0),
            vals: (0..n).map(|_| AtomicU64::new(0)).collect(),
        }
    }

    /// Control thread: the next command. Returns its sequence number (1, 2, …).
    pub fn write(&self, qdot: &[f64]) -> u64 {
        let s = self.seq.load(Ordering::Relaxed);
        self.seq.store(s + 1, Ordering::Relaxed);
        std::sync::atomic::fence(Ordering::Release);
        for (slot, v) in self.vals.iter().zip(qdot) {
            slot.store(v.to_bits(), Ordering::Relaxed);
        }
        self.seq.store(s + 2, Ordering::Release);
        (s + 2) / 2
    }

    /// Sender thread: the latest command into `out`, with its sequence number (0: none yet).
    pub fn read(&self, out: &mut [f64]) -> u64 {
        loop {
            let s1 = self.seq.load(Ordering::Acquire);
            if s1 % 2 == 1 {
                std::hint::spin_loop();
                continue;
            }
            for (o, slot) in out.iter_mut().zip(self.vals.iter()) {
                *o = f64::from_bits(slot.load(Ordering::Relaxed));
            }
            std::sync::atomic::fence(Ordering::Acquire);
            if self.seq.load(Ordering::Relaxed) == s1 {
                return s1 / 2;
            }
        }
    }
}

/// The metadata a command carries, as a Zenoh attachment: a sequence number, the source's
/// timestamp (ns since the epoch), and a 16-byte id of the source, in rmw_zenoh's layout as
/// two independent rmw_zenoh-compatible implementations document it (33 bytes: i64 LE, i64
/// LE, the id's length 16 as one byte, the id). Not checked against a running rmw_zenoh.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Attachment {
    /// 1, 2, … per source.
    pub seq: i64,
    /// When it was sent, ns since the epoch.
    pub stamp_ns: i64,
    /// The sender.
    pub source: [u8; 16],
}

impl Attachment {
    /// 33 bytes.
    pub fn to_bytes(&self) -> [u8; 33] {
        let mut b = [0u8; 33];
        b[..8].copy_from_slice(&self.seq.to_le_bytes());
        b[8..16].copy_from_slice(&self.stamp_ns.to_le_bytes());
        b[16] = 16;
        b[17..].copy_from_slice(&self.source);
        b
    }
    /// `None` unless it is 33 bytes with an id of length 16.
    pub fn from_bytes(b: &[u8]) -> Option<Self> {
        if b.len() != 33 || b[16] != 16 {
            return None;
        }
        let mut seq = [0u8; 8];
        seq.copy_from_slice(&b[..8]);
        let mut st = [0u8; 8];
        st.copy_from_slice(&b[8..16]);
        let mut source = [0u8; 16];
        source.copy_from_slice(&b[17..]);
        Some(Self {
            seq: i64::from_le_bytes(seq),
            stamp_ns: i64::from_le_bytes(st),
            source,
        })
    }
}

/// One accepted command on the robot's side.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandSample {
    /// Joint velocities, the robot's joint order.
    pub qdot: Vec<f64>,
    /// When it arrived.
    pub received: Instant,
}

/// The robot's side of the commands: the subscriber's callback [`accept`](Self::accept)s
/// them; the robot's loop takes the latest, or zero once it is older than the limit.
///
/// One command source at a time, as one ros2_control controller owns a command interface:
/// the first to send, until it has been silent past the watchdog (then the next source
/// takes over: a restarted controller). Commands from anyone else are dropped and counted
/// ([`Dropped::Foreign`]), and each new sender is a notice naming it. Within a source,
/// sequence numbers must rise by at most [`Admission::seq_window`].
///
/// ```
/// use std::time::{Duration, Instant};
/// use sot_zenoh::cdr::{Float64MultiArray, Message};
/// use sot_zenoh::link::{Attachment, CommandInbox, Dropped};
/// let inbox = CommandInbox::new(1, 0.05, "commands");
/// let cmd = Float64MultiArray { data: vec![0.1], ..Default::default() }.to_cdr();
/// let from = |source, seq| Attachment { seq, stamp_ns: 0, source }.to_bytes();
/// let t0 = Instant::now();
/// inbox.accept(&cmd, Some(&from([1; 16], 1)), 0.0, t0).unwrap();
/// // Another source while the owner is live: dropped.
/// let e = inbox.accept(&cmd, Some(&from([2; 16], 1)), 0.0, t0).unwrap_err();
/// assert!(matches!(e, Dropped::Foreign { .. }));
/// // A forged huge sequence number from the owner's id: dropped, and the owner goes on.
/// let e = inbox.accept(&cmd, Some(&from([1; 16], i64::MAX)), 0.0, t0).unwrap_err();
/// assert!(matches!(e, Dropped::OutOfWindow { .. }));
/// inbox.accept(&cmd, Some(&from([1; 16], 2)), 0.0, t0).unwrap();
/// // Once the owner is silent past the watchdog, a new source takes over.
/// inbox.accept(&cmd, Some(&from([2; 16], 1)), 0.0, t0 + Duration::from_millis(60)).unwrap();
/// assert_eq!(inbox.counts().takeovers, 1);
/// ```
pub struct CommandInbox {
    key: String,
    n: usize,
    limit_s: f64,
    latest: ArcSwapOption<CommandSample>,
    gate: Mutex<Gate>,
    rules: Admission,
    tally: Tally,
    check_stamp_age: bool,
}

impl CommandInbox {
    /// An inbox for `n` joints, commands at most `limit_s` old, arriving on `key`.
    pub fn new(n: usize, limit_s: f64, key: &str) -> Self {
        Self {
            key: key.to_owned(),
            n,
            limit_s,
            latest: ArcSwapOption::empty(),
            gate: Mutex::new(Gate::default()),
            rules: Admission {
                silence_s: limit_s,
                seq_window: SEQ_WINDOW,
                clock_tolerance_s: CLOCK_TOLERANCE_S,
            },
            tally: Tally::default(),
            check_stamp_age: false,
        }
    }

    /// Also drop commands whose attachment's stamp is older than the limit, or ahead of
    /// this machine's clock by more than the tolerance (the clocks must be synchronised;
    /// see [`LinkConfig::check_stamp_age`](crate::config::LinkConfig::check_stamp_age)).
    pub fn with_stamp_check(mut self, on: bool) -> Self {
        self.check_stamp_age = on;
        self
    }

    /// With these rules (by default: silence is the watchdog's limit, [`SEQ_WINDOW`],
    /// [`CLOCK_TOLERANCE_S`]).
    pub fn with_admission(mut self, rules: Admission) -> Self {
        self.rules = rules;
        self
    }

    /// Takes one command (CDR `Float64MultiArray`, with an optional [`Attachment`]) that
    /// arrived at `received`, `now_unix` by this machine's clock.
    pub fn accept(
        &self,
        payload: &[u8],
        attachment: Option<&[u8]>,
        now_unix: f64,
        received: Instant,
    ) -> Result<(), Dropped> {
        let r = self.accept_inner(payload, attachment, now_unix, received);
        self.tally.record(&r, &self.key);
        r
    }

    fn accept_inner(
        &self,
        payload: &[u8],
        attachment: Option<&[u8]>,
        now_unix: f64,
        received: Instant,
    ) -> Result<(), Dropped> {
        let m: Float64MultiArray = decode(payload, &self.key)?;
        if m.data.len() != self.n {
            return Err(Dropped::Rejected {
                key: self.key.clone(),
                reason: format!(
                    "a command of {} velocities for a robot with {} joints",
                    m.data.len(),
                    self.n
                ),
            });
        }
        if let Some(v) = m.data.iter().find(|v| !v.is_finite()) {
            return Err(Dropped::Rejected {
                key: self.key.clone(),
                reason: format!("a command with a velocity of {v}"),
            });
        }
        let a = parse_attachment(attachment, &self.key)?;
        if let Some(a) = a
            && self.check_stamp_age
        {
            check_stamp(
                now_unix - a.stamp_ns as f64 * 1e-9,
                self.limit_s,
                self.rules.clock_tolerance_s,
            )?;
        }
        self.gate
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .admit(
                &Incoming {
                    source: a.map_or(Source::Unattributed, |a| Source::Id(a.source)),
                    seq: a.map(|a| a.seq),
                    stamp: None,
                    received,
                },
                &self.rules,
                &self.tally,
                &self.key,
            )?;
        self.latest.store(Some(Arc::new(CommandSample {
            qdot: m.data,
            received,
        })));
        Ok(())
    }

    /// The source being served, if any has sent.
    pub fn owner(&self) -> Option<Source> {
        self.gate
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .owner
            .map(|o| o.source)
    }

    /// What happened since the last call that a person should hear of (a foreign source, a
    /// takeover, forged-looking numbers), each with its count.
    pub fn drain_notices(&self) -> Vec<String> {
        self.tally.drain_notices()
    }

    /// The command to apply at `now` into `qdot`: the latest, or zeros when there is none
    /// or it is older than the limit. Returns whether it was a live command.
    pub fn take(&self, now: Instant, qdot: &mut [f64]) -> bool {
        let g = self.latest.load();
        match &*g {
            Some(c)
                if now.saturating_duration_since(c.received).as_secs_f64() <= self.limit_s
                    && c.qdot.len() == qdot.len() =>
            {
                qdot.copy_from_slice(&c.qdot);
                true
            }
            _ => {
                qdot.fill(0.0);
                false
            }
        }
    }

    /// How long before `now` the latest command arrived (`None`: none yet).
    pub fn age(&self, now: Instant) -> Option<f64> {
        let g = self.latest.load();
        (*g).as_ref()
            .map(|c| now.saturating_duration_since(c.received).as_secs_f64())
    }

    /// The last rejection, in words.
    pub fn last_error(&self) -> Option<String> {
        self.tally.last_error()
    }

    /// What arrived so far.
    pub fn counts(&self) -> Counts {
        self.tally.counts()
    }
}

/// A CDR `Float64MultiArray` of `qdot`, written into `buf` (cleared first): the sender thread
/// reuses one buffer.
pub fn encode_command(qdot: &[f64], buf: &mut Vec<u8>) {
    // Encapsulation header (CDR, little-endian), layout.dim (empty), data_offset, data.
    buf.clear();
    buf.extend_from_slice(&[0, 1, 0, 0]);
    buf.extend_from_slice(&0u32.to_le_bytes());
    buf.extend_from_slice(&0u32.to_le_bytes());
    buf.extend_from_slice(&(qdot.len() as u32).to_le_bytes());
    // The doubles are 8-aligned relative to the body (after the 4-byte header): the body is
    // 12 bytes so far, so 4 bytes of padding before the first one (none if there is none).
    if !qdot.is_empty() {
        buf.extend_from_slice(&[0; 4]);
    }
    for v in qdot {
        buf.extend_from_slice(&v.to_le_bytes());
    }
}

/// A gripper command: open, or close with a force (N per finger).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GripperCommand {
    /// Open to the full width.
    Open,
    /// Close until the fingers stop, pressing with at most this force.
    Close(f64),
}

impl GripperCommand {
    /// As sent: `[0]` or `[1, force]`.
    pub fn to_cdr(self) -> Vec<u8> {
        let data = match self {
            GripperCommand::Open => vec![0.0],
            GripperCommand::Close(f) => vec![1.0, f],
        };
        Float64MultiArray {
            data,
            ..Default::default()
        }
        .to_cdr()
    }
    /// Parses one; the key names it in errors.
    pub fn from_cdr(payload: &[u8], key: &str) -> Result<Self, Dropped> {
        let m: Float64MultiArray = decode(payload, key)?;
        let reject = |reason: String| Dropped::Rejected {
            key: key.to_owned(),
            reason,
        };
        match m.data.as_slice() {
            [k] if *k == 0.0 => Ok(GripperCommand::Open),
            [k, f] if *k == 1.0 && f.is_finite() && *f >= 0.0 => Ok(GripperCommand::Close(*f)),
            d => Err(reject(format!(
                "a gripper command {d:?}: expected [0] (open) or [1, force ≥ 0] (close)"
            ))),
        }
    }
}

/// Gripper commands from the control thread to the sender thread (atomics; the control
/// thread never waits).
#[derive(Debug, Default)]
pub struct GripperSlot {
    seq: AtomicU64,
    kind: AtomicU64,
    force: AtomicU64,
}

impl GripperSlot {
    /// Control thread: posts a command; returns its sequence number.
    pub fn post(&self, c: GripperCommand) -> u64 {
        let (kind, force) = match c {
            GripperCommand::Open => (0, 0.0),
            GripperCommand::Close(f) => (1, f),
        };
        self.kind.store(kind, Ordering::Relaxed);
        self.force.store(f64::to_bits(force), Ordering::Relaxed);
        self.seq.fetch_add(1, Ordering::Release) + 1
    }
    /// Sender thread: the latest command and its sequence number (0: none yet).
    pub fn latest(&self) -> (u64, GripperCommand) {
        let seq = self.seq.load(Ordering::Acquire);
        let c = if self.kind.load(Ordering::Relaxed) == 1 {
            GripperCommand::Close(f64::from_bits(self.force.load(Ordering::Relaxed)))
        } else {
            GripperCommand::Open
        };
        (seq, c)
    }
}
