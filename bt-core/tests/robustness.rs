//! Bad input gives a clear error naming the position, never a panic or a stack overflow.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::PathBuf;

use bt_core::Factory;
use proptest::prelude::*;

fn load(xml: &str) -> Result<(), String> {
    let mut f = Factory::new();
    bt_core::trace::register_test_nodes(&mut f);
    f.load_text(xml).map_err(|e| e.message)?;
    f.create_tree(None).map(|_| ()).map_err(|e| e.message)
}

#[test]
fn deep_nesting_is_an_error_not_a_stack_overflow() {
    let depth = 10_000;
    let xml = format!(
        "<root BTCPP_format=\"4\"><BehaviorTree ID=\"M\">{}<AlwaysSuccess/>{}</BehaviorTree></root>",
        "<Inverter>".repeat(depth),
        "</Inverter>".repeat(depth)
    );
    let e = load(&xml).unwrap_err();
    assert!(e.contains("nested deeper"), "{e}");
    assert!(e.starts_with("line 1, column"), "{e}");
}

#[test]
fn huge_attribute_is_an_error() {
    let code = "x".repeat(2 << 20);
    let xml = format!(
        "<root BTCPP_format=\"4\"><BehaviorTree ID=\"M\"><Script code=\"{code}\"/></BehaviorTree></root>"
    );
    let e = load(&xml).unwrap_err();
    assert!(e.contains("longer than"), "{e}");
}

#[test]
fn unknown_entity_is_an_error_with_position() {
    let xml = "<root BTCPP_format=\"4\">\n<BehaviorTree ID=\"M\">\n  <Script code=\"a := &bogus;\"/>\n</BehaviorTree></root>";
    let e = load(xml).unwrap_err();
    assert!(e.starts_with("line 3, column 3"), "{e}");
}

#[test]
fn invalid_utf8_file_is_an_error() {
    let dir = std::env::temp_dir().join(format!("bt-core-utf8-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad.xml");
    let mut bytes = b"<root BTCPP_format=\"4\"><BehaviorTree ID=\"M\"><Script code=\"".to_vec();
    bytes.extend_from_slice(&[0xff, 0xfe]);
    bytes.extend_from_slice(b"\"/></BehaviorTree></root>");
    std::fs::write(&path, bytes).unwrap();
    let e = Factory::new().load_file(&path).unwrap_err().message;
    assert!(e.contains("UTF-8") && e.contains("bad.xml"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn errors_name_file_line_and_column() {
    let dir = std::env::temp_dir().join(format!("bt-core-pos-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("tree.xml");
    std::fs::write(
        &path,
        "<root BTCPP_format=\"4\">\n  <BehaviorTree ID=\"M\">\n    <Sequence>\n      <FlyToMoon/>\n    </Sequence>\n  </BehaviorTree>\n</root>\n",
    )
    .unwrap();
    let e = Factory::new().load_file(&path).unwrap_err().message;
    assert!(e.contains("tree.xml:4:7") && e.contains("FlyToMoon"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// An include cycle (BehaviorTree.CPP 4.10 recurses on it until its stack overflows) is an
/// error at the `<include>` that closes it, naming the chain; a file included along two
/// paths (a diamond) is loaded once and is not a cycle.
#[test]
fn include_cycles_are_errors_naming_the_chain_and_diamonds_load() {
    let dir = std::env::temp_dir().join(format!("bt-core-include-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let tree = |id: &str, includes: &[&str]| {
        let inc: String = includes
            .iter()
            .map(|f| format!("  <include path=\"{f}\"/>\n"))
            .collect();
        format!(
            "<root BTCPP_format=\"4\">\n{inc}  <BehaviorTree ID=\"{id}\">\n    <AlwaysSuccess/>\n  </BehaviorTree>\n</root>\n"
        )
    };
    std::fs::write(dir.join("a.xml"), tree("A", &["b.xml"])).unwrap();
    std::fs::write(dir.join("b.xml"), tree("B", &["c.xml"])).unwrap();
    std::fs::write(dir.join("c.xml"), tree("C", &["a.xml"])).unwrap();
    let e = Factory::new()
        .load_file(&dir.join("a.xml"))
        .unwrap_err()
        .message;
    assert!(e.contains("c.xml:2:3"), "{e}");
    assert!(e.contains("an include cycle"), "{e}");
    let (a, b, c) = (
        e.find("a.xml").unwrap(),
        e.find("b.xml").unwrap(),
        e.rfind("c.xml").unwrap(),
    );
    assert!(a < b && b < c, "the chain in order: {e}");
    // A file that includes itself.
    std::fs::write(dir.join("self.xml"), tree("S", &["self.xml"])).unwrap();
    let e = Factory::new()
        .load_file(&dir.join("self.xml"))
        .unwrap_err()
        .message;
    assert!(
        e.contains("self.xml:2:3") && e.contains("an include cycle"),
        "{e}"
    );
    // A diamond: top includes left and right, both include base.
    std::fs::write(dir.join("base.xml"), tree("Base", &[])).unwrap();
    std::fs::write(dir.join("left.xml"), tree("Left", &["base.xml"])).unwrap();
    std::fs::write(dir.join("right.xml"), tree("Right", &["base.xml"])).unwrap();
    std::fs::write(dir.join("top.xml"), tree("Top", &["left.xml", "right.xml"])).unwrap();
    let mut f = Factory::new();
    f.load_file(&dir.join("top.xml")).unwrap();
    let mut ids: Vec<&str> = f.tree_ids().collect();
    ids.sort_unstable();
    assert_eq!(ids, ["Base", "Left", "Right", "Top"]);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A tree defined twice: the second definition is the one used, in the place of the last
/// loaded (the index that keeps loading linear must not change that).
#[test]
fn a_redefined_tree_replaces_the_first_and_goes_last() {
    let mut f = Factory::new();
    f.load_text(
        r#"<root BTCPP_format="4" main_tree_to_execute="M">
  <BehaviorTree ID="M"><SubTree ID="X"/></BehaviorTree>
  <BehaviorTree ID="X"><AlwaysFailure/></BehaviorTree>
  <BehaviorTree ID="Y"><AlwaysSuccess/></BehaviorTree>
  <BehaviorTree ID="X"><AlwaysSuccess/></BehaviorTree>
</root>"#,
    )
    .unwrap();
    assert_eq!(f.tree_ids().collect::<Vec<_>>(), ["M", "Y", "X"]);
    let mut t = f.create_tree(None).unwrap();
    assert_eq!(
        t.tick(bt_core::TickMode::ExactlyOnce).unwrap(),
        bt_core::NodeStatus::Success
    );
}

/// The conformance trees and the fuzz seeds (`fuzz/seeds/load_xml`: the audit's trees, which
/// `cargo fuzz run load_xml fuzz/corpus/load_xml fuzz/seeds/load_xml` also starts from).
fn case_trees() -> Vec<String> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/conformance/cases");
    let mut v: Vec<String> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(|e| std::fs::read_to_string(e.ok()?.path().join("tree.xml")).ok())
        .collect();
    assert!(v.len() >= 89, "only {} trees in {}", v.len(), dir.display());
    let corpus = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fuzz/seeds/load_xml");
    let n = v.len();
    v.extend(
        std::fs::read_dir(&corpus)
            .unwrap_or_else(|e| panic!("{}: {e}", corpus.display()))
            .filter_map(|e| std::fs::read_to_string(e.ok()?.path()).ok()),
    );
    assert!(
        v.len() >= n + 7,
        "the fuzz corpus in {} is missing",
        corpus.display()
    );
    v.sort();
    v
}

/// Every tree of the corpus, as it is: loads or fails cleanly, and ticks and halts without a
/// panic.
#[test]
fn the_fuzz_corpus_loads_ticks_and_halts_without_a_panic() {
    for text in case_trees() {
        let mut f = Factory::new();
        bt_core::trace::register_test_nodes(&mut f);
        if f.load_text(&text).is_ok()
            && let Ok(mut t) = f.create_tree(None)
        {
            for _ in 0..50 {
                if !matches!(
                    t.tick(bt_core::TickMode::ExactlyOnce),
                    Ok(bt_core::NodeStatus::Running)
                ) {
                    break;
                }
            }
            let _ = t.halt_tree();
        }
    }
}

/// Mutations per run of the property below: 500, or `FUZZ_TREES` (`.ci/run` runs more, in
/// release).
fn fuzz_cases() -> u32 {
    std::env::var("FUZZ_TREES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(500)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(fuzz_cases()))]

    /// Mutated conformance trees (bytes replaced, deleted or inserted) load or fail cleanly,
    /// and a tree that loads can be ticked and halted without a panic.
    #[test]
    fn mutated_trees_never_panic(
        pick in 0usize..1000,
        edits in prop::collection::vec((0usize..10_000, 0u8..3, any::<u8>()), 1..8),
    ) {
        let trees = case_trees();
        let mut bytes = trees[pick % trees.len()].clone().into_bytes();
        for (at, kind, b) in edits {
            if bytes.is_empty() {
                break;
            }
            let i = at % bytes.len();
            match kind {
                0 => bytes[i] = b,
                1 => { bytes.remove(i); }
                _ => bytes.insert(i, b),
            }
        }
        let text = String::from_utf8_lossy(&bytes).into_owned();
        let mut f = Factory::new();
        bt_core::trace::register_test_nodes(&mut f);
        if f.load_text(&text).is_ok()
            && let Ok(mut t) = f.create_tree(None)
        {
            for _ in 0..3 {
                let _ = t.tick(bt_core::TickMode::ExactlyOnce);
            }
            let _ = t.halt_tree();
        }
    }

    /// Random text never panics the loader.
    #[test]
    fn random_text_never_panics(text in ".{0,200}") {
        let _ = load(&text);
        let _ = load(&format!("<root BTCPP_format=\"4\"><BehaviorTree ID=\"M\">{text}</BehaviorTree></root>"));
    }
}

/// A tree "file" that is a device or a FIFO is refused before it is opened (a FIFO would
/// block the load until something writes to it; /dev/zero never ends).
#[test]
fn a_tree_file_that_is_not_a_regular_file_is_refused() {
    let e = Factory::new()
        .load_file(std::path::Path::new("/dev/zero"))
        .unwrap_err()
        .message;
    assert!(
        e.contains("/dev/zero") && e.contains("not a regular file"),
        "{e}"
    );
    let dir = std::env::temp_dir().join(format!("bt-core-fifo-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let fifo = dir.join("tree.xml");
    assert!(
        std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success()
    );
    let e = Factory::new().load_file(&fifo).unwrap_err().message;
    assert!(e.contains("tree.xml") && e.contains("a FIFO"), "{e}");
    let e = Factory::new().load_file(&dir).unwrap_err().message;
    assert!(e.contains("a directory"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Ticks until the tree fails with an error (Repeat yields between its cycles).
fn run_to_error(tree: &mut bt_core::Tree) -> String {
    for _ in 0..100 {
        match tree.tick(bt_core::TickMode::ExactlyOnce) {
            Ok(bt_core::NodeStatus::Running) => {}
            Ok(s) => panic!("the tree ended {s:?}, not with an error"),
            Err(e) => return e.to_string(),
        }
    }
    panic!("still running after 100 ticks")
}

/// The audit's tree: 170 bytes that double a string 40 times (a terabyte) aborted both
/// binaries on memory. Now the Script node fails, naming itself and the limit, and the
/// blackboard keeps its last good value.
#[test]
fn a_script_that_doubles_a_string_fails_at_the_limit_naming_the_node() {
    let xml = r#"<root BTCPP_format="4"><BehaviorTree ID="T"><Sequence>
        <Script code="s := 'ab'"/>
        <Repeat num_cycles="40"><Script name="Double" code="s := s .. s"/></Repeat>
      </Sequence></BehaviorTree></root>"#;
    let mut f = bt_core::Factory::new();
    f.load_text(xml).expect("loads");
    let mut tree = f.create_tree(None).expect("creates");
    let m = run_to_error(&mut tree);
    assert!(m.contains("'Double'"), "names the node: {m}");
    assert!(m.contains("over the limit of 1048576"), "{m}");
    let bbs = tree.shared_blackboards();
    let len = match &bbs.lock().get(0, "s").and_then(|e| e.value.clone()) {
        Some(bt_core::Value::Str(s)) => s.len(),
        v => panic!("{v:?}"),
    };
    assert_eq!(
        len,
        1 << 20,
        "the last value within the limit (1 MiB exactly) stays"
    );
    // `+=` is held to the same limit, and the limit is the factory's to set.
    let xml = r#"<root BTCPP_format="4"><BehaviorTree ID="T"><Sequence>
        <Script code="s := 'abcd'"/>
        <Repeat num_cycles="3"><Script name="Grow" code="s += s"/></Repeat>
      </Sequence></BehaviorTree></root>"#;
    let mut f = bt_core::Factory::new();
    f.set_limits(bt_core::Limits {
        max_string_bytes: 10,
        ..Default::default()
    });
    f.load_text(xml).expect("loads");
    let mut tree = f.create_tree(None).expect("creates");
    let m = run_to_error(&mut tree);
    assert!(m.contains("'Grow'") && m.contains("16 bytes"), "{m}");
}
