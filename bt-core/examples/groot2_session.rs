//! A scripted Groot2 client: plays one session of requests against a Groot2 publisher (REP on
//! PORT, PUB on PORT + 1) whose tree is `bt-core/tests/recorded/groot2/session.xml`, ticking,
//! and prints every reply in a form that does not depend on timing (the tree's uuid, clock
//! readings and how many transitions were recorded are left out; blackboards and hook dumps
//! are printed with sorted keys).
//!
//! The same script ran against BehaviorTree.CPP 4.10.0's own `Groot2Publisher` (the
//! conformance tracer `bt_harness run session.xml --groot2 PORT --sleep-ms 5 --keep-going
//! --max-ticks 1000000`) gave `bt-core/tests/recorded/groot2/session.txt`; the test
//! `groot2_recorded` plays it against bt-core's publisher and compares.
//!
//! ```sh
//! cargo run -p bt-core --features groot2 --example groot2_session -- 1667
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used)] // a tool: a failed step ends it

use std::fmt::Write as _;
use std::time::{Duration, Instant};

use zeromq::{Socket, SocketRecv, SocketSend, ZmqMessage};

/// The uid of `A`, the `AlwaysSuccess` the breakpoints stop at (creation order: Sequence 1,
/// Script 2, A 3, SubTree 4, its Script 5, Sleep 6).
const A: u16 = 3;
/// The uid of the `Sleep`.
const SLEEP: u16 = 6;

/// The session's client: a REQ socket for requests and a SUB for breakpoint notices.
pub struct Session {
    rt: tokio::runtime::Runtime,
    req: zeromq::ReqSocket,
    sub: zeromq::SubSocket,
    next_id: u32,
    uuid: Option<Vec<u8>>,
    uuid_stable: bool,
    out: String,
    step: usize,
}

impl Session {
    /// Connects to the publisher at 127.0.0.1:`port`.
    pub fn connect(port: u16) -> Self {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let mut req = zeromq::ReqSocket::new();
        let mut sub = zeromq::SubSocket::new();
        rt.block_on(async {
            req.connect(&format!("tcp://127.0.0.1:{port}"))
                .await
                .unwrap();
            sub.connect(&format!("tcp://127.0.0.1:{}", port + 1))
                .await
                .unwrap();
            sub.subscribe("").await.unwrap();
        });
        Self {
            rt,
            req,
            sub,
            next_id: 100,
            uuid: None,
            uuid_stable: true,
            out: String::new(),
            step: 0,
        }
    }

    fn send(&mut self, parts: Vec<Vec<u8>>) -> Vec<Vec<u8>> {
        let mut msg = ZmqMessage::from(parts[0].clone());
        for p in &parts[1..] {
            msg.push_back(p.clone().into());
        }
        let reply = self.rt.block_on(async {
            self.req.send(msg).await.unwrap();
            tokio::time::timeout(Duration::from_secs(20), self.req.recv())
                .await
                .expect("no reply in 20 s")
                .unwrap()
        });
        reply.into_vec().into_iter().map(|b| b.to_vec()).collect()
    }

    /// Sends request `kind` (with a JSON or text body) and returns its reply parts after the
    /// header, or the error text; the header is checked and its uuid compared with the
    /// first one's.
    fn ask_raw(&mut self, head: Vec<u8>, body: Option<&[u8]>) -> Result<Vec<Vec<u8>>, String> {
        let mut parts = vec![head.clone()];
        parts.extend(body.map(<[u8]>::to_vec));
        let mut got = self.send(parts);
        if got.first().map(Vec::as_slice) == Some(b"error".as_slice()) {
            return Err(got
                .get(1)
                .map(|m| String::from_utf8_lossy(m).into_owned())
                .unwrap_or_default());
        }
        let h = got.remove(0);
        assert_eq!(h.len(), 22, "reply header {h:?}");
        assert_eq!(h[0], 2, "protocol of the reply");
        if head.len() == 6 {
            assert_eq!(&h[1..6], &head[1..6], "type and id echoed");
        }
        let uuid = h[6..22].to_vec();
        match &self.uuid {
            None => self.uuid = Some(uuid),
            Some(u) => self.uuid_stable &= *u == uuid,
        }
        Ok(got)
    }

    fn head(&mut self, kind: u8) -> Vec<u8> {
        self.next_id += 1;
        let mut head = vec![2u8, kind];
        head.extend_from_slice(&self.next_id.to_le_bytes());
        head
    }

    fn ask(&mut self, kind: u8, body: Option<&str>) -> Result<Vec<Vec<u8>>, String> {
        let head = self.head(kind);
        self.ask_raw(head, body.map(str::as_bytes))
    }

    fn line(&mut self, what: &str, reply: &str) {
        self.step += 1;
        let _ = writeln!(self.out, "{:02} {what} -> {reply}", self.step);
    }

    /// A request whose reply is printed by `show`.
    fn request(
        &mut self,
        kind: u8,
        body: Option<&str>,
        show: fn(&[Vec<u8>]) -> String,
    ) -> Result<Vec<Vec<u8>>, String> {
        let what = match body {
            Some(b) => format!("{} {b}", kind as char),
            None => format!("{}", kind as char),
        };
        let r = self.ask(kind, body);
        let text = match &r {
            Ok(parts) => show(parts),
            Err(e) => format!("error: {e}"),
        };
        self.line(&what, &text);
        r
    }

    /// Waits for a breakpoint notice on the SUB socket and prints its uid.
    fn reached(&mut self) {
        let msg = self.rt.block_on(async {
            tokio::time::timeout(Duration::from_secs(20), self.sub.recv())
                .await
                .expect("no breakpoint reached in 20 s")
                .unwrap()
        });
        let parts: Vec<Vec<u8>> = msg.into_vec().into_iter().map(|b| b.to_vec()).collect();
        let kind = parts.first().and_then(|h| h.get(1)).copied().unwrap_or(0);
        let uid = parts
            .get(1)
            .map(|p| String::from_utf8_lossy(p).into_owned())
            .unwrap_or_default();
        self.line("(SUB)", &format!("{} uid={uid}", kind as char));
    }

    /// Asks for the hooks until there are none (the tree's thread removes a one-shot hook
    /// after it ran), then prints that last reply: how many asks it took depends on timing.
    fn dump_until_empty(&mut self) {
        let t0 = Instant::now();
        loop {
            let r = self.ask(b'D', None).unwrap();
            let text = show_json(&r);
            if text == "[]" || t0.elapsed() > Duration::from_secs(20) {
                self.line("D (until empty)", &text);
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The whole script; returns the transcript.
    pub fn play(mut self) -> String {
        self.request(b'T', None, show_text).unwrap();
        let hook = |mode: u8, desired: &str, once: bool, uid: u16| {
            format!(
                r#"{{"uid":{uid},"mode":{mode},"once":{once},"desired_status":"{desired}","position":0,"enabled":true}}"#
            )
        };
        let unlock = |desired: &str, remove: bool, uid: u16| {
            format!(
                r#"{{"uid":{uid},"position":0,"desired_status":"{desired}","remove_when_done":{remove}}}"#
            )
        };
        // A breakpoint before A: the tree stops there, in whichever cycle it is. Released
        // with SUCCESS and kept, it lets that cycle end (every node has run once) and stops
        // the next one: what the statuses say from then on does not depend on timing.
        let _ = self.request(b'I', Some(&hook(0, "SUCCESS", false, A)), show_parts);
        self.reached();
        let _ = self.request(b'U', Some(&unlock("SUCCESS", false, A)), show_parts);
        self.reached();
        let _ = self.request(b'S', None, show_status);
        let _ = self.request(b'B', Some("Main"), show_blackboards);
        let _ = self.request(b'D', None, show_json);
        // Released with FAILURE and kept: A fails, the tree starts again and stops again.
        let _ = self.request(b'U', Some(&unlock("FAILURE", false, A)), show_parts);
        self.reached();
        let _ = self.request(b'S', None, show_status);
        // Released with SUCCESS and removed when done: once the tree has gone on, the hook
        // is gone, and unlocking or removing it again is an error.
        let _ = self.request(b'U', Some(&unlock("SUCCESS", true, A)), show_parts);
        self.dump_until_empty();
        let _ = self.request(b'U', Some(&unlock("SUCCESS", true, A)), show_parts);
        let _ = self.request(
            b'R',
            Some(&format!(r#"{{"uid":{A},"position":0}}"#)),
            show_parts,
        );
        // A replacement hook: listed, disabled, removed with the others.
        let _ = self.request(b'I', Some(&hook(1, "SUCCESS", false, SLEEP)), show_parts);
        let _ = self.request(b'D', None, show_json);
        let _ = self.request(b'X', None, show_parts);
        let _ = self.request(b'D', None, show_json);
        let _ = self.request(b'A', None, show_parts);
        let _ = self.request(b'D', None, show_json);
        // Recording.
        let _ = self.request(b'r', Some("start"), show_clock);
        let _ = self.request(b't', None, show_transitions);
        let _ = self.request(b'r', Some("stop"), show_parts);
        let _ = self.request(b'r', Some("pause"), show_parts);
        // Bad requests.
        let _ = self.request(b'Z', None, show_parts);
        let r = self.ask_raw(vec![2, b'T', 0], None);
        self.line("(3-byte header)", &result_text(&r, show_parts));
        let mut head = self.head(b'T');
        head[0] = 1;
        let r = self.ask_raw(head, None);
        self.line("(protocol 1) T", &result_text(&r, show_len));
        let _ = self.request(b'I', None, show_parts);
        let _ = self.request(b'I', Some("not json"), show_parts);
        let _ = self.request(b'I', Some(r#"{"position":0}"#), show_parts);
        let _ = self.request(b'I', Some(r#"{"uid":"x","position":0}"#), show_parts);
        let _ = self.request(b'I', Some(&hook(0, "SUCCESS", false, 999)), show_parts);
        let _ = self.request(b'U', Some(&unlock("SUCCESS", true, 999)), show_parts);
        let _ = self.request(b'U', Some(r#"{"uid":3,"position":0}"#), show_parts);
        let _ = self.request(b'R', Some(r#"{"uid":999,"position":0}"#), show_parts);
        let _ = self.request(b'R', Some(r#"{"uid":3}"#), show_parts);
        let _ = self.request(
            b'I',
            Some(&format!(
                "[{},{}]",
                hook(1, "FAILURE", false, 2).replace("true}", "false}"),
                hook(1, "SUCCESS", true, SLEEP).replace("true}", "false}")
            )),
            show_parts,
        );
        let _ = self.request(b'D', None, show_json);
        let _ = self.request(b'A', None, show_parts);
        let _ = self.request(b'I', Some(&hook(1, "MAYBE", false, SLEEP)), show_parts);
        let _ = self.request(
            b'I',
            Some(&hook(1, "SUCCESS", false, SLEEP).replace("\"enabled\":true", "\"enabled\":1")),
            show_parts,
        );
        let _ = self.request(
            b'U',
            Some(r#"{"uid":true,"position":0,"desired_status":"SUCCESS","remove_when_done":true}"#),
            show_parts,
        );
        let _ = self.request(b'I', Some("[1,2]"), show_parts);
        let _ = self.request(b'I', Some(""), show_parts);
        let _ = self.request(b'I', Some(r#"{"uid":3"#), show_parts);
        let _ = self.request(b'I', Some("  tru"), show_parts);
        let _ = self.request(b'I', Some("{} x"), show_parts);
        for bad in [
            "[1,2",
            r#"{"a" 1}"#,
            "{1:2}",
            "]",
            r#""abc"#,
            "  ",
            r#"{"a":}"#,
            "[1 2]",
            "nul",
            "\n\n x",
            r#"{"a":1,}"#,
            "[,]",
            "{\"a\":[1,{\"b\":tru}]}",
        ] {
            let _ = self.request(b'I', Some(bad), show_parts);
        }
        let _ = self.request(b'B', Some("Nope"), show_blackboards);
        let _ = self.request(b'B', Some("Main;sub1;Nope"), show_blackboard_names);
        let _ = self.request(b'B', None, show_parts);
        let _ = self.request(b'D', None, show_json);
        let stable = self.uuid_stable;
        self.line(
            "(uuid)",
            if stable {
                "the same in every reply"
            } else {
                "changed"
            },
        );
        self.out
    }
}

fn result_text(r: &Result<Vec<Vec<u8>>, String>, show: fn(&[Vec<u8>]) -> String) -> String {
    match r {
        Ok(p) => show(p),
        Err(e) => format!("error: {e}"),
    }
}

fn show_parts(p: &[Vec<u8>]) -> String {
    if p.is_empty() {
        "ok".into()
    } else {
        let texts: Vec<String> = p
            .iter()
            .map(|b| format!("{:?}", String::from_utf8_lossy(b)))
            .collect();
        format!("ok {}", texts.join(" "))
    }
}

fn show_len(p: &[Vec<u8>]) -> String {
    format!("ok, {} part(s)", p.len())
}

/// The tree reply, line by line; in its `<TreeNodesModel>`, each model's ports are sorted
/// and printed without their descriptions (the order of BehaviorTree.CPP's is its hash map's,
/// and the descriptions are each implementation's own words).
fn show_text(p: &[Vec<u8>]) -> String {
    let mut s = format!("ok, {} part(s)", p.len());
    for part in p {
        let text = String::from_utf8_lossy(part);
        let mut in_models = false;
        let mut ports: Vec<String> = Vec::new();
        let emit = |s: &mut String, l: &str| {
            s.push_str("\n   | ");
            s.push_str(l);
        };
        for l in text.lines() {
            if l.trim_start().starts_with("<TreeNodesModel") {
                in_models = true;
            }
            let port = in_models && l.trim_start().contains("_port ");
            if port {
                // `<input_port name=".." type=".." default="..">text</input_port>` or `/>`.
                let open_end = l.find('>').unwrap_or(l.len());
                let head = l[..open_end].trim_end_matches('/');
                ports.push(format!("{head}/>"));
                continue;
            }
            ports.sort();
            for q in ports.drain(..) {
                emit(&mut s, &q);
            }
            emit(&mut s, l);
        }
    }
    s
}

fn show_status(p: &[Vec<u8>]) -> String {
    let Some(b) = p.first() else {
        return "ok, no parts".into();
    };
    let list: Vec<String> = b
        .chunks(3)
        .map(|c| match c {
            [lo, hi, s] => format!("{}:{s}", u16::from_le_bytes([*lo, *hi])),
            other => format!("{other:?}"),
        })
        .collect();
    format!("ok {}", list.join(" "))
}

fn show_clock(p: &[Vec<u8>]) -> String {
    match p {
        [t] if !t.is_empty() && t.iter().all(u8::is_ascii_digit) => "ok <µs since 1970>".into(),
        _ => show_parts(p),
    }
}

fn show_transitions(p: &[Vec<u8>]) -> String {
    match p {
        [t] if t.len() % 9 == 0 => "ok <9 bytes per transition>".into(),
        _ => format!("ok {p:?}"),
    }
}

/// JSON with every object's keys sorted, and arrays of hooks in (position, uid) order.
fn show_json(p: &[Vec<u8>]) -> String {
    let Some(b) = p.first() else {
        return "ok, no parts".into();
    };
    match serde_json::from_slice::<serde_json::Value>(b) {
        Ok(v) => sorted_json(&v),
        Err(e) => format!("not JSON ({e}): {:?}", String::from_utf8_lossy(b)),
    }
}

fn sorted_json(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Object(m) => {
            let mut keys: Vec<&String> = m.keys().collect();
            keys.sort();
            let items: Vec<String> = keys
                .iter()
                .map(|k| format!("{k:?}:{}", sorted_json(&m[*k])))
                .collect();
            format!("{{{}}}", items.join(","))
        }
        serde_json::Value::Array(a) => {
            let mut items: Vec<String> = a.iter().map(sorted_json).collect();
            items.sort();
            format!("[{}]", items.join(","))
        }
        other => other.to_string(),
    }
}

fn show_blackboards(p: &[Vec<u8>]) -> String {
    let Some(b) = p.first() else {
        return "ok, no parts".into();
    };
    let mut rd = b.as_slice();
    match msgpack(&mut rd) {
        Some(v) if rd.is_empty() => format!("ok {v}"),
        _ => format!("ok, not MessagePack: {b:?}"),
    }
}

/// Only the names of the blackboards in the reply (their entries depend on how far the tree
/// has run).
fn show_blackboard_names(p: &[Vec<u8>]) -> String {
    let text = show_blackboards(p);
    let mut names = Vec::new();
    let mut depth = 0;
    let mut key = true;
    let mut cur = String::new();
    let mut in_str = false;
    for c in text.chars().skip_while(|c| *c != '{') {
        match c {
            '"' => {
                in_str = !in_str;
                if !in_str && depth == 1 && key {
                    names.push(cur.clone());
                }
                cur.clear();
            }
            _ if in_str => cur.push(c),
            '{' => depth += 1,
            '}' => depth -= 1,
            ':' if depth == 1 => key = false,
            ',' if depth == 1 => key = true,
            _ => {}
        }
    }
    format!("ok blackboards {names:?}")
}

/// MessagePack as sorted JSON-like text, integers and floats told apart (`2.5f`).
fn msgpack(rd: &mut &[u8]) -> Option<String> {
    fn take<'a>(rd: &mut &'a [u8], n: usize) -> Option<&'a [u8]> {
        if rd.len() < n {
            return None;
        }
        let (a, b) = rd.split_at(n);
        *rd = b;
        Some(a)
    }
    fn be(b: &[u8]) -> u64 {
        b.iter().fold(0, |a, x| (a << 8) | u64::from(*x))
    }
    let t = take(rd, 1)?[0];
    let len = |rd: &mut &[u8], n: usize| take(rd, n).map(be);
    let str_of = |rd: &mut &[u8], n: u64| {
        take(rd, n as usize).map(|s| format!("{:?}", String::from_utf8_lossy(s)))
    };
    let map = |rd: &mut &[u8], n: u64| -> Option<String> {
        let mut items = Vec::new();
        for _ in 0..n {
            let k = msgpack(rd)?;
            let v = msgpack(rd)?;
            items.push(format!("{k}:{v}"));
        }
        items.sort();
        Some(format!("{{{}}}", items.join(",")))
    };
    let array = |rd: &mut &[u8], n: u64| -> Option<String> {
        let items: Option<Vec<String>> = (0..n).map(|_| msgpack(rd)).collect();
        Some(format!("[{}]", items?.join(",")))
    };
    Some(match t {
        0x00..=0x7f => t.to_string(),
        0x80..=0x8f => map(rd, u64::from(t & 0x0f))?,
        0x90..=0x9f => array(rd, u64::from(t & 0x0f))?,
        0xa0..=0xbf => str_of(rd, u64::from(t & 0x1f))?,
        0xc0 => "null".into(),
        0xc2 => "false".into(),
        0xc3 => "true".into(),
        0xc4..=0xc6 => {
            let n = len(rd, 1 << (t - 0xc4))?;
            format!("<{n} bytes>")
        }
        0xca => format!("{}f", f32::from_bits(be(take(rd, 4)?) as u32)),
        0xcb => format!("{}f", f64::from_bits(be(take(rd, 8)?))),
        0xcc..=0xcf => be(take(rd, 1 << (t - 0xcc))?).to_string(),
        0xd0..=0xd3 => {
            let n = 1usize << (t - 0xd0);
            let raw = be(take(rd, n)?);
            let shift = 64 - 8 * n as u32;
            (((raw << shift) as i64) >> shift).to_string()
        }
        0xd9..=0xdb => {
            let n = len(rd, 1 << (t - 0xd9))?;
            str_of(rd, n)?
        }
        0xdc | 0xdd => {
            let n = len(rd, 2 << (t - 0xdc))?;
            array(rd, n)?
        }
        0xde | 0xdf => {
            let n = len(rd, 2 << (t - 0xde))?;
            map(rd, n)?
        }
        0xe0..=0xff => (t as i8).to_string(),
        _ => return None,
    })
}

#[allow(dead_code)] // the test includes this file for `Session` only
fn main() {
    let port: u16 = std::env::args()
        .nth(1)
        .and_then(|p| p.parse().ok())
        .expect("usage: groot2_session PORT");
    print!("{}", Session::connect(port).play());
}
