//! The Groot2 publisher, spoken to by a real ZeroMQ REQ client (and a SUB for breakpoints)
//! from the header up: every reply is decoded (feature `groot2`).
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::time::{Duration, Instant};

use bt_core::groot2::{Groot2Publisher, request};
use bt_core::{Factory, NodeStatus, TickMode, Tree};
use zeromq::{Socket, SocketRecv, SocketSend, ZmqMessage};

const XML: &str = r#"<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence>
      <Script code="x := 42; s := 'hi'"/>
      <SubTree ID="Sub" name="sub1"/>
      <Counter name="C"/>
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="Sub">
    <Script code="y := 1.5"/>
  </BehaviorTree>
</root>"#;

fn tree() -> (Tree, Factory) {
    let mut f = Factory::new();
    bt_core::trace::register_test_nodes(&mut f);
    f.load_text(XML).unwrap();
    let t = f.create_tree(None).unwrap();
    (t, f)
}

/// A publisher on a free pair of loopback ports.
fn publish(tree: &mut Tree, f: &Factory) -> Groot2Publisher {
    for _ in 0..20 {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        if port < u16::MAX
            && let Ok(p) = Groot2Publisher::attach_on(tree, f, "127.0.0.1", port)
        {
            return p;
        }
    }
    panic!("no free port pair");
}

struct Client {
    rt: tokio::runtime::Runtime,
    req: zeromq::ReqSocket,
    next_id: u32,
}

/// A decoded reply: the 22-byte header's fields and the other parts.
#[derive(Debug)]
struct Reply {
    protocol: u8,
    kind: u8,
    id: u32,
    uuid: [u8; 16],
    parts: Vec<Vec<u8>>,
}

impl Client {
    fn new(port: u16) -> Self {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let mut req = zeromq::ReqSocket::new();
        rt.block_on(req.connect(&format!("tcp://127.0.0.1:{port}")))
            .unwrap();
        Self {
            rt,
            req,
            next_id: 1000,
        }
    }

    fn raw(&mut self, parts: Vec<Vec<u8>>) -> Vec<Vec<u8>> {
        let mut msg = ZmqMessage::from(parts[0].clone());
        for p in &parts[1..] {
            msg.push_back(p.clone().into());
        }
        let reply = self.rt.block_on(async {
            self.req.send(msg).await.unwrap();
            tokio::time::timeout(Duration::from_secs(10), self.req.recv())
                .await
                .expect("no reply in 10 s")
                .unwrap()
        });
        reply.into_vec().into_iter().map(|b| b.to_vec()).collect()
    }

    fn ask(&mut self, kind: u8, body: Option<&[u8]>) -> Reply {
        self.next_id += 1;
        let id = self.next_id;
        let mut head = vec![2u8, kind];
        head.extend_from_slice(&id.to_le_bytes());
        let mut parts = vec![head];
        parts.extend(body.map(<[u8]>::to_vec));
        let mut got = self.raw(parts);
        let h = got.remove(0);
        assert_eq!(h.len(), 22, "reply header of {:?}: {:?}", kind as char, h);
        let r = Reply {
            protocol: h[0],
            kind: h[1],
            id: u32::from_le_bytes(h[2..6].try_into().unwrap()),
            uuid: h[6..22].try_into().unwrap(),
            parts: got,
        };
        assert_eq!((r.protocol, r.kind, r.id), (2, kind, id));
        r
    }

    fn ok(&mut self, kind: u8, json: &str) {
        let r = self.ask(kind, Some(json.as_bytes()));
        assert!(r.parts.is_empty(), "{r:?}");
    }
}

/// (uid, status byte) of a STATUS reply.
fn statuses(r: &Reply) -> Vec<(u16, u8)> {
    let b = &r.parts[0];
    assert_eq!(b.len() % 3, 0);
    b.chunks_exact(3)
        .map(|c| (u16::from_le_bytes([c[0], c[1]]), c[2]))
        .collect()
}

fn uid_of(tree: &Tree, path: &str) -> u16 {
    tree.nodes().find(|n| n.path == path).unwrap().uid as u16
}

#[test]
fn fulltree_status_and_blackboard() {
    let (mut tree, f) = tree();
    let p = publish(&mut tree, &f);
    let mut c = Client::new(p.port());

    let t = c.ask(request::FULLTREE, None);
    let xml = String::from_utf8(t.parts[0].clone()).unwrap();
    let counter = uid_of(&tree, "C");
    assert!(xml.contains(&format!(r#"_uid="{counter}""#)), "{xml}");
    assert_eq!(xml.matches("_uid=").count(), tree.node_count());
    assert!(xml.contains("<TreeNodesModel>"));
    assert_ne!(t.uuid, [0; 16]);
    assert_eq!(t.uuid[6] >> 4, 4, "a version-4 UUID");

    let s = c.ask(request::STATUS, None);
    assert_eq!(s.uuid, t.uuid, "one tree, one id");
    let before = statuses(&s);
    assert_eq!(before.len(), tree.node_count());
    // BehaviorTree.CPP's order: the main tree's nodes (Sequence, Script, the SubTree node,
    // C), then the subtree's (its Script), each IDLE.
    let counter = uid_of(&tree, "C");
    assert_eq!(
        before,
        vec![(1, 0), (2, 0), (3, 0), (counter, 0), (4, 0)],
        "uids in BehaviorTree.CPP's order"
    );

    assert_eq!(
        tree.tick(TickMode::ExactlyOnce).unwrap(),
        NodeStatus::Success
    );
    let after = statuses(&c.ask(request::STATUS, None));
    // Every node ran and was reset: IDLE after SUCCESS is 10 + 2.
    assert!(after.iter().all(|&(_, st)| st == 12), "{after:?}");

    let b = c.ask(request::BLACKBOARD, Some(b"Main;sub1;nosuch"));
    let mut rd = &b.parts[0][..];
    let mut boards = std::collections::BTreeMap::new();
    for _ in 0..rmp::decode::read_map_len(&mut rd).unwrap() {
        let name = read_string(&mut rd);
        let mut entries = Vec::new();
        for _ in 0..rmp::decode::read_map_len(&mut rd).unwrap() {
            let k = read_string(&mut rd);
            let v = read_scalar(&mut rd);
            entries.push((k, v));
        }
        boards.insert(name, entries);
    }
    assert!(rd.is_empty());
    assert_eq!(
        boards["Main"],
        vec![
            ("counter".into(), "1".into()),
            ("s".into(), "hi".into()),
            ("x".into(), "42".into())
        ]
    );
    assert_eq!(boards["sub1"], vec![("y".into(), "1.5".into())]);
    // A subtree's blackboard brings its root along, as BehaviorTree.CPP's dump does.
    assert_eq!(boards["ROOT"], boards["Main"]);
    assert_eq!(boards.len(), 3);

    // Anything else is an error reply, not a crash or a hang.
    let head = vec![2u8, b'?', 1, 0, 0, 0];
    assert_eq!(c.raw(vec![head])[0], b"error");
    assert_eq!(c.raw(vec![vec![1, 2, 3]])[0], b"error");
}

fn read_string(rd: &mut &[u8]) -> String {
    let len = rmp::decode::read_str_len(rd).unwrap() as usize;
    let s = String::from_utf8(rd[..len].to_vec()).unwrap();
    *rd = &rd[len..];
    s
}

/// A MessagePack int, float or string, as text.
fn read_scalar(rd: &mut &[u8]) -> String {
    match rmp::decode::read_marker(rd).unwrap() {
        rmp::Marker::FixPos(v) => v.to_string(),
        rmp::Marker::F64 => {
            let v = f64::from_be_bytes(rd[..8].try_into().unwrap());
            *rd = &rd[8..];
            v.to_string()
        }
        rmp::Marker::FixStr(n) => {
            let s = String::from_utf8(rd[..n as usize].to_vec()).unwrap();
            *rd = &rd[n as usize..];
            s
        }
        m => panic!("unexpected marker {m:?}"),
    }
}

#[test]
fn a_breakpoint_pauses_the_node_until_released_with_a_chosen_status() {
    let (mut tree, f) = tree();
    let p = publish(&mut tree, &f);
    let port = p.port();
    let mut c = Client::new(port);
    let counter = uid_of(&tree, "C");

    // The breakpoint announcement comes on the PUB socket.
    let mut sub = zeromq::SubSocket::new();
    c.rt.block_on(async {
        sub.connect(&format!("tcp://127.0.0.1:{}", port + 1))
            .await
            .unwrap();
        sub.subscribe("").await.unwrap();
    });
    std::thread::sleep(Duration::from_millis(300));

    c.ok(
        request::HOOK_INSERT,
        &format!(
            r#"{{"uid":{counter},"position":0,"mode":0,"once":false,"enabled":true,"desired_status":"SUCCESS"}}"#
        ),
    );
    let dump = c.ask(request::HOOKS_DUMP, None);
    let hooks: serde_json::Value = serde_json::from_slice(&dump.parts[0]).unwrap();
    assert_eq!(hooks.as_array().unwrap().len(), 1);
    assert_eq!(hooks[0]["uid"], counter);
    assert_eq!(hooks[0]["mode"], 0);

    let ticking = std::thread::spawn(move || {
        let s = tree.tick(TickMode::ExactlyOnce).unwrap();
        (s, tree)
    });
    let reached = c.rt.block_on(async {
        tokio::time::timeout(Duration::from_secs(10), sub.recv())
            .await
            .expect("no breakpoint announcement")
            .unwrap()
    });
    let parts: Vec<Vec<u8>> = reached.into_vec().into_iter().map(|b| b.to_vec()).collect();
    assert_eq!(parts[0].len(), 6);
    assert_eq!((parts[0][0], parts[0][1]), (2, request::BREAKPOINT_REACHED));
    assert_eq!(parts[1], counter.to_string().into_bytes());

    // Paused: the tick does not return while the breakpoint holds; the node is still IDLE.
    std::thread::sleep(Duration::from_millis(300));
    assert!(!ticking.is_finished(), "the tick went past the breakpoint");
    let st = statuses(&c.ask(request::STATUS, None));
    assert_eq!(st.iter().find(|(u, _)| *u == counter).unwrap().1, 0);

    // Released with FAILURE, once: the Counter does not run, the Sequence fails.
    c.ok(
        request::BREAKPOINT_UNLOCK,
        &format!(
            r#"{{"uid":{counter},"position":0,"desired_status":"FAILURE","remove_when_done":true}}"#
        ),
    );
    let (status, mut tree) = ticking.join().unwrap();
    assert_eq!(status, NodeStatus::Failure);
    assert!(
        tree.blackboards()
            .get(bt_core::BbId::default(), "counter")
            .is_none(),
        "the substituted node did not run"
    );
    let dump = c.ask(request::HOOKS_DUMP, None);
    assert_eq!(dump.parts[0], b"[]", "a once hook is gone after use");

    // Without hooks, the next tick runs the Counter.
    assert_eq!(
        tree.tick(TickMode::ExactlyOnce).unwrap(),
        NodeStatus::Success
    );
    drop(p);
}

#[test]
fn replace_hooks_recording_and_removal() {
    let (mut tree, f) = tree();
    let p = publish(&mut tree, &f);
    let mut c = Client::new(p.port());
    let counter = uid_of(&tree, "C");

    // A replacement (mode 1) returns its status without pausing.
    c.ok(
        request::HOOK_INSERT,
        &format!(
            r#"[{{"uid":{counter},"position":0,"mode":1,"once":false,"enabled":true,"desired_status":"FAILURE"}}]"#
        ),
    );
    let start = c.ask(request::TOGGLE_RECORDING, Some(b"start"));
    let t0: u128 = String::from_utf8(start.parts[0].clone())
        .unwrap()
        .parse()
        .unwrap();
    assert!(t0 > 1_600_000_000_000_000, "µs since 1970: {t0}");
    assert_eq!(
        tree.tick(TickMode::ExactlyOnce).unwrap(),
        NodeStatus::Failure
    );
    assert_eq!(
        tree.tick(TickMode::ExactlyOnce).unwrap(),
        NodeStatus::Failure
    );
    let tr = c.ask(request::GET_TRANSITIONS, None);
    let recs: Vec<(u64, u16, u8)> = tr.parts[0]
        .chunks_exact(9)
        .map(|r| {
            let mut us = [0u8; 8];
            us[..6].copy_from_slice(&r[..6]);
            (
                u64::from_le_bytes(us),
                u16::from_le_bytes([r[6], r[7]]),
                r[8],
            )
        })
        .collect();
    assert_eq!(tr.parts[0].len() % 9, 0);
    assert!(!recs.is_empty());
    assert!(recs.windows(2).all(|w| w[0].0 <= w[1].0), "in time order");
    // The Sequence (uid 1) went RUNNING (1) then FAILURE (3), twice.
    let seq: Vec<u8> = recs.iter().filter(|r| r.1 == 1).map(|r| r.2).collect();
    assert_eq!(seq, vec![1, 3, 0, 1, 3, 0]);
    // Taken: a second fetch is empty.
    assert!(c.ask(request::GET_TRANSITIONS, None).parts[0].is_empty());
    c.ask(request::TOGGLE_RECORDING, Some(b"stop"));

    // Removing it: the Counter runs again.
    c.ok(
        request::HOOK_REMOVE,
        &format!(r#"{{"uid":{counter},"position":0}}"#),
    );
    assert_eq!(
        tree.tick(TickMode::ExactlyOnce).unwrap(),
        NodeStatus::Success
    );
    // Removing a hook that is not there is an error reply.
    let head = vec![2u8, request::HOOK_REMOVE, 9, 0, 0, 0];
    let r = c.raw(vec![
        head,
        format!(r#"{{"uid":{counter},"position":0}}"#).into_bytes(),
    ]);
    assert_eq!(r[0], b"error");
}

#[test]
fn hooks_are_disabled_when_the_client_goes_quiet() {
    let (mut tree, f) = tree();
    let p = publish(&mut tree, &f);
    p.set_max_heartbeat_delay(Duration::from_millis(300));
    let mut c = Client::new(p.port());
    let counter = uid_of(&tree, "C");
    c.ok(
        request::HOOK_INSERT,
        &format!(
            r#"{{"uid":{counter},"position":0,"mode":0,"once":false,"enabled":true,"desired_status":"FAILURE"}}"#
        ),
    );
    // Nobody releases the breakpoint and no request comes: after the heartbeat delay the
    // hook is disabled, the waiting tick goes on, and the Counter really runs.
    let t0 = Instant::now();
    let status = tree.tick(TickMode::ExactlyOnce).unwrap();
    assert_eq!(status, NodeStatus::Success);
    assert!(t0.elapsed() >= Duration::from_millis(250));
    let dump = c.ask(request::HOOKS_DUMP, None);
    let hooks: serde_json::Value = serde_json::from_slice(&dump.parts[0]).unwrap();
    // The request above is a heartbeat again: the hook comes back enabled.
    std::thread::sleep(Duration::from_millis(100));
    let again: serde_json::Value =
        serde_json::from_slice(&c.ask(request::HOOKS_DUMP, None).parts[0]).unwrap();
    assert_eq!(hooks[0]["uid"], counter);
    assert_eq!(again[0]["enabled"], true);
    drop(p);
}

/// `wait_for_client` returns once a client has sent a request, and gives up when asked; a
/// run can wait for Groot2 before its first tick.
#[test]
fn a_run_can_wait_for_groot2_before_its_first_tick() {
    let (mut tree, f) = tree();
    let p = publish(&mut tree, &f);
    assert_eq!(p.requests(), 0);
    let mut checks = 0;
    assert!(
        !p.wait_for_client(|| {
            checks += 1;
            checks > 3
        }),
        "nobody came"
    );
    let port = p.port();
    let client = std::thread::spawn(move || {
        let mut c = Client::new(port);
        c.ask(request::FULLTREE, None);
        c
    });
    // No deadline but a generous cap: the client connects on loopback.
    let mut waited = 0;
    assert!(p.wait_for_client(|| {
        waited += 1;
        waited > 1200
    }));
    assert!(p.requests() >= 1);
    drop(client.join().unwrap());
}
