//! The `.btlog` writer against BehaviorTree.CPP's own FileLogger2 output, and the registry.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::PathBuf;

use bt_core::xml::parse::parse_document;
use bt_core::{Factory, NodeKind};

/// The repository's copy of `shared/conformance/bt`.
fn conformance() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/conformance")
}

/// (header XML, records as (offset µs, uid, status byte)).
fn decode(bytes: &[u8]) -> (String, Vec<(u64, u16, u8)>) {
    assert_eq!(&bytes[..18], b"BTCPP4-FileLogger2");
    assert_eq!(bytes[18], 1);
    let n = u32::from_le_bytes(bytes[19..23].try_into().unwrap()) as usize;
    let xml = String::from_utf8(bytes[23..23 + n].to_vec()).unwrap();
    let rest = &bytes[23 + n + 8..];
    assert_eq!(rest.len() % 9, 0);
    let recs = rest
        .chunks(9)
        .map(|r| {
            let mut off = [0u8; 8];
            off[..6].copy_from_slice(&r[..6]);
            (
                u64::from_le_bytes(off),
                u16::from_le_bytes([r[6], r[7]]),
                r[8],
            )
        })
        .collect();
    (xml, recs)
}

#[test]
fn btlog_records_match_the_reference_sample() {
    let dir = conformance().join("btlog");
    let out = std::env::temp_dir().join(format!("bt-core-{}.btlog", std::process::id()));
    let args: Vec<String> = ["--bb", "ok=true", "--set", "3:ok=false", "--btlog"]
        .iter()
        .map(|s| (*s).to_owned())
        .chain([out.display().to_string()])
        .collect();
    let (_, code) = bt_core::trace::run(&dir.join("tree.xml"), &args);
    assert_eq!(code, 0);
    let (xml, ours) = decode(&std::fs::read(&out).unwrap());
    let (_, theirs) = decode(&std::fs::read(dir.join("sample.btlog")).unwrap());
    let strip = |r: &[(u64, u16, u8)]| r.iter().map(|(_, u, s)| (*u, *s)).collect::<Vec<_>>();
    assert_eq!(strip(&ours), strip(&theirs));
    assert!(
        ours.windows(2).all(|w| w[0].0 <= w[1].0),
        "offsets never go back"
    );
    // The header is well-formed XML carrying the uids and the node models.
    let root = parse_document(&xml, std::path::Path::new("header")).unwrap();
    let tree = &root.children[0];
    assert_eq!(tree.name, "BehaviorTree");
    assert_eq!(tree.children[0].attr("_uid"), Some("1"));
    assert!(root.children.iter().any(|c| c.name == "TreeNodesModel"));
    std::fs::remove_file(&out).unwrap();
}

/// Every built-in of BehaviorTree.CPP 4.10 is registered, with its kind; nothing else is.
#[test]
fn registry_holds_exactly_the_built_ins() {
    let controls = [
        "AsyncFallback",
        "AsyncSequence",
        "Fallback",
        "IfThenElse",
        "Parallel",
        "ParallelAll",
        "ReactiveFallback",
        "ReactiveSequence",
        "Sequence",
        "SequenceWithMemory",
        "Switch2",
        "Switch3",
        "Switch4",
        "Switch5",
        "Switch6",
        "TryCatch",
        "WhileDoElse",
    ];
    let decorators = [
        "Delay",
        "ForceFailure",
        "ForceSuccess",
        "Inverter",
        "KeepRunningUntilFailure",
        "LoopBool",
        "LoopDouble",
        "LoopInt",
        "LoopString",
        "Precondition",
        "Repeat",
        "RetryUntilSuccessful",
        "RunOnce",
        "SkipUnlessUpdated",
        "Timeout",
        "WaitValueUpdate",
    ];
    let actions = [
        "AlwaysFailure",
        "AlwaysSuccess",
        "Script",
        "SetBlackboard",
        "Sleep",
        "UnsetBlackboard",
        // An Action in BehaviorTree.CPP, whatever its name suggests.
        "WasEntryUpdated",
    ];
    let conditions = ["ScriptCondition"];
    let f = Factory::new();
    let mut got: Vec<(String, NodeKind)> = f.manifests().map(|m| (m.id.clone(), m.kind)).collect();
    got.sort_by(|a, b| a.0.cmp(&b.0));
    let mut want: Vec<(String, NodeKind)> = controls
        .iter()
        .map(|i| (i.to_string(), NodeKind::Control))
        .chain(
            decorators
                .iter()
                .map(|i| (i.to_string(), NodeKind::Decorator)),
        )
        .chain(actions.iter().map(|i| (i.to_string(), NodeKind::Action)))
        .chain(
            conditions
                .iter()
                .map(|i| (i.to_string(), NodeKind::Condition)),
        )
        .collect();
    want.sort_by(|a, b| a.0.cmp(&b.0));
    assert_eq!(got, want);
    // With SubTree, handled by the XML layer, that is the 42 built-in types.
    assert_eq!(got.len() + 1, 42);
    let model = f.tree_nodes_model_document();
    let root = parse_document(&model, std::path::Path::new("model")).unwrap();
    // The model lists SubTree too, with its `_autoremap` port, as BehaviorTree.CPP's does.
    assert_eq!(root.children[0].children.len(), 42);
}

/// The log reaches the file while the tree runs, not only at the end: with the logger and the
/// tree still alive (a process killed now would leave this file), the file is a valid,
/// truncated log whose records are whole.
#[test]
fn the_btlog_is_on_disk_while_the_tree_runs() {
    let out = std::env::temp_dir().join(format!("bt-core-live-{}.btlog", std::process::id()));
    let mut f = Factory::new();
    f.load_text(
        r#"<root BTCPP_format="4"><BehaviorTree ID="M">
  <Repeat num_cycles="-1"><Sequence><AlwaysSuccess/><AlwaysSuccess/></Sequence></Repeat>
</BehaviorTree></root>"#,
    )
    .unwrap();
    let mut tree = f.create_tree(None).unwrap();
    let logger = bt_core::log::FileLogger2::attach(&out, &mut tree, &f).unwrap();
    // The header and its epoch are there before the first tick.
    let (xml, recs) = decode(&std::fs::read(&out).unwrap());
    assert!(xml.contains("AlwaysSuccess") && recs.is_empty());
    for _ in 0..20 {
        tree.tick(bt_core::TickMode::ExactlyOnce).unwrap();
    }
    // The flusher's next round (every 100 ms), however long it takes on a loaded machine.
    let mut polls = 0;
    let recs = loop {
        let (_, recs) = decode(&std::fs::read(&out).unwrap());
        if !recs.is_empty() {
            break recs;
        }
        polls += 1;
        assert!(polls < 3000, "no record reached the file in 5 minutes");
        std::thread::sleep(std::time::Duration::from_millis(100));
    };
    assert!(recs.iter().all(|r| r.2 <= 4), "{recs:?}");
    drop(logger);
    drop(tree);
    std::fs::remove_file(&out).unwrap();
}
