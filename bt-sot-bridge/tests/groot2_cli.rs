//! `sotbt run --groot2 PORT`: the running tree answers a Groot2 client (feature `groot2`).
#![cfg(feature = "groot2")]
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::process::{Command, Stdio};
use std::time::Duration;

use zeromq::{Socket, SocketRecv, SocketSend, ZmqMessage};

#[test]
fn a_running_sotbt_answers_groot2() {
    // A port whose next one is free too (the PUB socket's), as far as we can tell now.
    let port = (0..50)
        .find_map(|_| {
            let a = std::net::TcpListener::bind("0.0.0.0:0").ok()?;
            let p = a.local_addr().ok()?.port();
            let b = std::net::TcpListener::bind(("0.0.0.0", p.checked_add(1)?)).ok()?;
            drop((a, b));
            Some(p)
        })
        .expect("no free pair of ports");
    let out = std::env::temp_dir().join(format!("sotbt-groot2-{}", std::process::id()));
    let mut child = Command::new(env!("CARGO_BIN_EXE_sotbt"))
        .args(["run", "--threaded", "--duration", "4", "--groot2"])
        .arg(port.to_string())
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let mut req = zeromq::ReqSocket::new();
    let ask = |req: &mut zeromq::ReqSocket, kind: u8| {
        rt.block_on(async {
            req.send(ZmqMessage::from(vec![2u8, kind, 7, 0, 0, 0]))
                .await
                .unwrap();
            tokio::time::timeout(Duration::from_secs(10), req.recv())
                .await
                .expect("no reply")
                .unwrap()
                .into_vec()
                .into_iter()
                .map(|b| b.to_vec())
                .collect::<Vec<_>>()
        })
    };
    // The client may start before the server: ZeroMQ reconnects until it is there.
    rt.block_on(req.connect(&format!("tcp://127.0.0.1:{port}")))
        .unwrap();
    let tree = ask(&mut req, b'T');
    assert_eq!(&tree[0][..2], &[2, b'T']);
    let xml = String::from_utf8(tree[1].clone()).unwrap();
    assert!(
        xml.contains("_uid=\"1\"") && xml.contains("PositionBlocking"),
        "{xml}"
    );
    let status = ask(&mut req, b'S');
    assert_eq!(status[1].len(), 3 * xml.matches("_uid=").count());
    // The framework example is under way: some node is RUNNING (1).
    assert!(status[1].chunks_exact(3).any(|c| c[2] == 1));
    let code = child.wait().unwrap().code();
    std::fs::remove_dir_all(&out).ok();
    // The example's end (0) or still running at --duration (3): a normal end either way.
    assert!(matches!(code, Some(0 | 3)), "exit {code:?}");
}

/// `--groot2-wait`: the run waits for Groot2 before its first tick (a lockstep run is over in
/// a fraction of a second, before any client could attach), then runs as usual.
#[test]
fn groot2_wait_holds_the_first_tick_until_a_client_comes() {
    use std::io::BufRead;
    let port = (0..50)
        .find_map(|_| {
            let a = std::net::TcpListener::bind("0.0.0.0:0").ok()?;
            let p = a.local_addr().ok()?.port();
            let b = std::net::TcpListener::bind(("0.0.0.0", p.checked_add(1)?)).ok()?;
            drop((a, b));
            Some(p)
        })
        .expect("no free pair of ports");
    let out = std::env::temp_dir().join(format!("sotbt-groot2-wait-{}", std::process::id()));
    let mut child = Command::new(env!("CARGO_BIN_EXE_sotbt"))
        .args(["run", "--groot2"])
        .arg(port.to_string())
        .args(["--groot2-wait", "--out"])
        .arg(&out)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut lines = std::io::BufReader::new(child.stdout.take().unwrap()).lines();
    let waiting = lines
        .by_ref()
        .map(Result::unwrap)
        .find(|l| l.contains("waiting for a client"))
        .expect("the run says it waits");
    assert!(waiting.contains(&port.to_string()), "{waiting}");
    // Nobody has connected: the run has not started.
    std::thread::sleep(Duration::from_millis(300));
    assert!(child.try_wait().unwrap().is_none(), "it did not wait");
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let mut req = zeromq::ReqSocket::new();
    rt.block_on(req.connect(&format!("tcp://127.0.0.1:{port}")))
        .unwrap();
    rt.block_on(async {
        req.send(ZmqMessage::from(vec![2u8, b'T', 7, 0, 0, 0]))
            .await
            .unwrap();
        tokio::time::timeout(Duration::from_secs(30), req.recv())
            .await
            .expect("no reply")
            .unwrap()
    });
    let rest: Vec<String> = lines.map(Result::unwrap).collect();
    let connected = rest.iter().position(|l| l.contains("Groot2: connected"));
    let first = rest.iter().position(|l| l.starts_with("== phase 1"));
    assert!(
        matches!((connected, first), (Some(c), Some(f)) if c < f),
        "connected, then the first phase: {rest:?}"
    );
    assert_eq!(child.wait().unwrap().code(), Some(0));
    std::fs::remove_dir_all(&out).ok();
}
