//! Bounded loading: inputs that used to overflow the stack or exhaust memory are load errors
//! naming where they are, and each limit sits exactly where it says.

use bt_core::script::{MAX_SCRIPT_DEPTH, Script};
use bt_core::{Factory, Limits, NodeStatus, TickMode};
use proptest::prelude::*;

fn doc(body: &str) -> String {
    format!(r#"<root BTCPP_format="4" main_tree_to_execute="T0">{body}</root>"#)
}

fn script_tree(code: &str) -> String {
    // The script is an attribute: escape what XML needs.
    let code = code.replace('&', "&amp;").replace('<', "&lt;");
    doc(&format!(
        "<BehaviorTree ID=\"T0\">\n  <Script code=\"{code}\"/>\n</BehaviorTree>"
    ))
}

/// Loads and creates; the error text, if any.
fn load(xml: &str, limits: Limits) -> Result<bt_core::Tree, String> {
    let mut f = Factory::new();
    f.set_limits(limits);
    f.load_text(xml).map_err(|e| e.to_string())?;
    f.create_tree(None).map_err(|e| e.to_string())
}

#[test]
fn deeply_nested_scripts_are_errors_with_a_position() {
    let cases = [
        format!("a := {}1{}", "(".repeat(3200), ")".repeat(3200)),
        format!("a := {}1", "-".repeat(15_000)),
        format!("a := {}1", "!".repeat(15_000)),
        format!("a := 0; {}1", "a = ".repeat(15_000)),
        format!("a := 1{}", " + 1".repeat(15_000)),
        format!("a := 1{}", " ? 1 : 1".repeat(15_000)),
    ];
    for code in &cases {
        let e = load(&script_tree(code), Limits::default())
            .err()
            .unwrap_or_else(|| panic!("{}… loaded", &code[..20]));
        assert!(
            e.contains("deeper than 64 levels") && e.contains("line 2, column 3"),
            "{e}"
        );
    }
}

#[test]
fn subtree_chains_stop_at_the_subtree_depth() {
    let chain = |k: usize| {
        let mut body = String::new();
        for i in 0..k {
            body.push_str(&format!(
                "<BehaviorTree ID=\"T{i}\"><SubTree ID=\"T{}\"/></BehaviorTree>\n",
                i + 1
            ));
        }
        body.push_str(&format!(
            "<BehaviorTree ID=\"T{k}\"><AlwaysSuccess/></BehaviorTree>"
        ));
        doc(&body)
    };
    let e = load(&chain(8000), Limits::default()).err().unwrap();
    assert!(e.contains("SubTrees nest deeper than 64 levels"), "{e}");
    let mut t = load(&chain(64), Limits::default()).unwrap();
    assert_eq!(t.tick(TickMode::ExactlyOnce).unwrap(), NodeStatus::Success);
}

/// SubTrees that each use the next one twice, `levels` deep: 2^(levels + 1) nodes in full.
fn doubling(levels: usize) -> String {
    let mut body = String::new();
    for i in 0..levels {
        body.push_str(&format!(
            "<BehaviorTree ID=\"T{i}\"><Sequence><SubTree ID=\"T{j}\"/><SubTree ID=\"T{j}\"/></Sequence></BehaviorTree>\n",
            j = i + 1
        ));
    }
    body.push_str(&format!(
        "<BehaviorTree ID=\"T{levels}\"><AlwaysSuccess/></BehaviorTree>"
    ));
    doc(&body)
}

#[test]
fn exponential_subtrees_stop_at_the_memory_limit() {
    // 4 KB of XML that would make 4 million nodes: bounded by what the nodes take (a small
    // bound here, so that the test does not fill a gigabyte first; the default is 1 GiB).
    let xml = doubling(20);
    assert!(xml.len() < 4096, "{} bytes", xml.len());
    let small = Limits {
        max_node_bytes: 16 << 20,
        ..Limits::default()
    };
    let e = load(&xml, small).err().unwrap();
    assert!(e.contains("more than 16 MiB"), "{e}");
    // A count bound still applies when one is set (`--max-nodes`).
    let counted = Limits {
        max_nodes: 100_000,
        ..Limits::default()
    };
    let e = load(&xml, counted).err().unwrap();
    assert!(e.contains("more than 100000 nodes"), "{e}");
    let mut t = load(&doubling(8), Limits::default()).unwrap();
    // N(k) = 3 + 2·N(k + 1) with N(8) = 1: 2^10 − 3.
    assert_eq!(t.node_count(), (1 << 10) - 3);
    assert_eq!(t.tick(TickMode::ExactlyOnce).unwrap(), NodeStatus::Success);
}

#[test]
fn the_combined_depth_counts_through_subtrees() {
    // Each SubTree adds its own nesting: 45 levels of 5 nested Sequences each.
    let mut body = String::new();
    for i in 0..45 {
        body.push_str(&format!(
            "<BehaviorTree ID=\"T{i}\">{}<SubTree ID=\"T{}\"/>{}</BehaviorTree>\n",
            "<Sequence>".repeat(5),
            i + 1,
            "</Sequence>".repeat(5)
        ));
    }
    body.push_str("<BehaviorTree ID=\"T45\"><AlwaysSuccess/></BehaviorTree>");
    let e = load(&doc(&body), Limits::default()).err().unwrap();
    assert!(e.contains("nests deeper than 256 levels"), "{e}");
    let wide = Limits {
        max_depth: 1000,
        ..Limits::default()
    };
    let mut t = load(&doc(&body), wide).unwrap();
    assert_eq!(t.tick(TickMode::ExactlyOnce).unwrap(), NodeStatus::Success);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Parentheses: a script nested k deep parses iff k ≤ the limit, and nesting changes no
    /// value.
    #[test]
    fn paren_nesting_limit_is_exact(k in 0usize..100, limit in 1usize..=64) {
        let code = format!("{}7{}", "(".repeat(k), ")".repeat(k));
        let r = Script::parse_with_depth(&code, limit);
        prop_assert_eq!(r.is_ok(), k <= limit);
    }

    /// Operator chains: `1 + 1 + … + 1` with k operators is k + 1 deep.
    #[test]
    fn chain_depth_limit_is_exact(k in 0usize..100, limit in 1usize..=64) {
        let code = format!("1{}", " + 1".repeat(k));
        prop_assert_eq!(Script::parse_with_depth(&code, limit).is_ok(), k < limit);
    }

    /// A SubTree chain k deep is created iff k ≤ max_subtree_depth.
    #[test]
    fn subtree_depth_limit_is_exact(k in 0usize..40, limit in 0usize..40) {
        let mut body = String::new();
        for i in 0..k {
            body.push_str(&format!("<BehaviorTree ID=\"T{i}\"><SubTree ID=\"T{}\"/></BehaviorTree>", i + 1));
        }
        body.push_str(&format!("<BehaviorTree ID=\"T{k}\"><AlwaysSuccess/></BehaviorTree>"));
        let limits = Limits { max_subtree_depth: limit, ..Limits::default() };
        prop_assert_eq!(load(&doc(&body), limits).is_ok(), k <= limit);
    }

    /// A tree of n nodes is created iff n ≤ max_nodes.
    #[test]
    fn node_limit_is_exact(leaves in 1usize..60, limit in 1usize..64) {
        let body = format!(
            "<BehaviorTree ID=\"T0\"><Sequence>{}</Sequence></BehaviorTree>",
            "<AlwaysSuccess/>".repeat(leaves)
        );
        let limits = Limits { max_nodes: limit, ..Limits::default() };
        let r = load(&doc(&body), limits);
        prop_assert_eq!(r.is_ok(), leaves < limit);
        if let Ok(t) = r {
            prop_assert_eq!(t.node_count(), leaves + 1);
        }
    }
}

#[test]
fn the_default_script_limit_is_the_documented_one() {
    let ok = format!(
        "{}1{}",
        "(".repeat(MAX_SCRIPT_DEPTH),
        ")".repeat(MAX_SCRIPT_DEPTH)
    );
    assert!(Script::parse(&ok).is_ok());
    let deep = format!("({ok})");
    assert!(Script::parse(&deep).is_err());
}

/// BehaviorTree.CPP loads and ticks a tree of 111,111 nodes (10-ary, 5 levels of
/// Sequences); with the default limits bt-core does too.
#[test]
fn a_tree_the_reference_runs_is_not_refused_by_default() {
    fn level(depth: usize, out: &mut String) {
        if depth == 0 {
            out.push_str("<AlwaysSuccess/>");
            return;
        }
        out.push_str("<Sequence>");
        for _ in 0..10 {
            level(depth - 1, out);
        }
        out.push_str("</Sequence>");
    }
    let mut body = String::from("<BehaviorTree ID=\"T0\">");
    level(5, &mut body);
    body.push_str("</BehaviorTree>");
    let mut t = load(&doc(&body), Limits::default()).unwrap();
    assert_eq!(t.node_count(), 111_111);
    assert_eq!(t.tick(TickMode::ExactlyOnce).unwrap(), NodeStatus::Success);
}
