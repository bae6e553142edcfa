//! Behavioural laws of the engine, checked with proptest on generated trees and scripts.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use bt_core::blackboard::Blackboards;
use bt_core::script::Script;
use bt_core::{Factory, NodeStatus, TickMode, Tree, Value};
use proptest::prelude::*;

/// A random tree of built-in nodes and `RunningN` / `StatusFromBB` leaves, as XML.
fn node_xml() -> impl Strategy<Value = String> {
    let leaf = prop_oneof![
        Just("<AlwaysSuccess/>".to_owned()),
        Just("<AlwaysFailure/>".to_owned()),
        (0u8..4, prop_oneof![Just("SUCCESS"), Just("FAILURE")])
            .prop_map(|(n, r)| format!("<RunningN n=\"{n}\" result=\"{r}\"/>")),
        Just("<Script code=\"k := 1\"/>".to_owned()),
    ];
    leaf.prop_recursive(4, 40, 4, |inner| {
        prop_oneof![
            (
                prop_oneof![
                    Just("Sequence"),
                    Just("Fallback"),
                    Just("ReactiveSequence"),
                    Just("ReactiveFallback"),
                    Just("SequenceWithMemory"),
                    Just("AsyncSequence"),
                    Just("Parallel"),
                ],
                prop::collection::vec(inner.clone(), 1..4)
            )
                .prop_map(|(t, kids)| format!("<{t}>{}</{t}>", kids.concat())),
            (
                prop_oneof![
                    Just("Inverter".to_owned()),
                    Just("ForceSuccess".to_owned()),
                    Just("ForceFailure".to_owned()),
                    Just("KeepRunningUntilFailure".to_owned()),
                    (1u8..3).prop_map(|n| format!("Repeat num_cycles=\"{n}\"")),
                    (1u8..3).prop_map(|n| format!("RetryUntilSuccessful num_attempts=\"{n}\"")),
                ],
                inner
            )
                .prop_map(|(t, kid)| {
                    let tag = t.split(' ').next().unwrap_or(&t).to_owned();
                    format!("<{t}>{kid}</{tag}>")
                }),
        ]
    })
}

/// The generated trees BehaviorTree.CPP would load: its load-time checks reject some shapes
/// the generator can build (a ReactiveSequence with more than one asynchronous child), and
/// the laws below are about trees that exist.
fn valid_node_xml() -> impl Strategy<Value = String> {
    node_xml().prop_filter("rejected at load, as BehaviorTree.CPP rejects it", |b| {
        let mut f = Factory::new();
        bt_core::trace::register_test_nodes(&mut f);
        f.load_text(&doc(b)).is_ok()
    })
}

fn doc(body: &str) -> String {
    format!("<root BTCPP_format=\"4\"><BehaviorTree ID=\"Main\">{body}</BehaviorTree></root>")
}

fn tree(xml: &str) -> Tree {
    let mut f = Factory::new();
    bt_core::trace::register_test_nodes(&mut f);
    f.load_text(xml).unwrap();
    f.create_tree(None).unwrap()
}

fn statuses(t: &mut Tree, ticks: usize) -> Vec<Result<NodeStatus, String>> {
    (0..ticks)
        .map(|_| t.tick(TickMode::ExactlyOnce).map_err(|e| e.0))
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    /// Halting the whole tree, whatever state it is in, leaves every node IDLE.
    #[test]
    fn halt_leaves_every_node_idle(body in valid_node_xml(), ticks in 0usize..6) {
        let mut t = tree(&doc(&body));
        let _ = statuses(&mut t, ticks);
        t.halt_tree().unwrap();
        for n in t.nodes() {
            prop_assert_eq!(n.status, NodeStatus::Idle, "{} is {}", n.path, n.status);
        }
    }

    /// Any generated tree either loads, or is refused with an error that says where (line
    /// and column); loading never panics.
    #[test]
    fn loading_succeeds_or_says_where(body in node_xml()) {
        let mut f = Factory::new();
        bt_core::trace::register_test_nodes(&mut f);
        if let Err(e) = f.load_text(&doc(&body)) {
            prop_assert!(e.message.starts_with("line 1, column "), "{}", e.message);
        }
    }

    /// `Inverter(Inverter(x))` returns what `x` returns, tick after tick.
    #[test]
    fn double_inversion_is_identity(body in valid_node_xml()) {
        let mut plain = tree(&doc(&body));
        let mut wrapped = tree(&doc(&format!("<Inverter><Inverter>{body}</Inverter></Inverter>")));
        prop_assert_eq!(statuses(&mut plain, 8), statuses(&mut wrapped, 8));
    }

    /// Loading is deterministic: the same XML gives the same uids and paths.
    #[test]
    fn loading_is_deterministic(body in valid_node_xml()) {
        let xml = doc(&body);
        let (a, b) = (tree(&xml), tree(&xml));
        let ids = |t: &Tree| t.nodes().map(|n| (n.uid, n.path.to_owned())).collect::<Vec<_>>();
        let ia = ids(&a);
        prop_assert_eq!(&ia, &ids(&b));
        let uids: Vec<u32> = ia.iter().map(|(u, _)| *u).collect();
        prop_assert_eq!(uids, (1..=a.node_count() as u32).collect::<Vec<_>>());
    }
}

/// A random arithmetic expression over small integers: `+ - * /`, unary minus, parentheses.
#[derive(Debug, Clone)]
enum E {
    Num(i64),
    Neg(Box<E>),
    Bin(char, Box<E>, Box<E>),
    Paren(Box<E>),
}

fn expr() -> impl Strategy<Value = E> {
    (0i64..20)
        .prop_map(E::Num)
        .prop_recursive(5, 40, 2, |inner| {
            prop_oneof![
                inner.clone().prop_map(|e| E::Neg(Box::new(e))),
                inner.clone().prop_map(|e| E::Paren(Box::new(e))),
                (
                    prop_oneof![Just('+'), Just('-'), Just('*'), Just('/')],
                    inner.clone(),
                    inner
                )
                    .prop_map(|(o, a, b)| E::Bin(o, Box::new(a), Box::new(b))),
            ]
        })
}

fn text(e: &E) -> String {
    match e {
        E::Num(n) => n.to_string(),
        E::Neg(x) => format!("-{}", text(x)),
        E::Bin(o, a, b) => format!("{} {o} {}", text(a), text(b)),
        E::Paren(x) => format!("({})", text(x)),
    }
}

/// The reference: tokens re-parsed by precedence climbing (`* /` over `+ -`, unary minus
/// tightest, left associative), evaluated in doubles.
fn reference(src: &str) -> f64 {
    // Character tokenizer: a '-' is unary at the start, after an operator or after '('.
    let mut toks: Vec<String> = Vec::new();
    let chars: Vec<char> = src.chars().collect();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        if c.is_ascii_digit() {
            let s0 = i;
            while i < chars.len() && chars[i].is_ascii_digit() {
                i += 1;
            }
            toks.push(chars[s0..i].iter().collect());
            continue;
        }
        if c == '-' {
            let unary = toks
                .last()
                .is_none_or(|t| matches!(t.as_str(), "+" | "-" | "*" | "/" | "(" | "neg"));
            toks.push(if unary { "neg".into() } else { "-".into() });
        } else if !c.is_whitespace() {
            toks.push(c.to_string());
        }
        i += 1;
    }
    fn primary(t: &[String], i: &mut usize) -> f64 {
        let tok = t[*i].clone();
        *i += 1;
        match tok.as_str() {
            "neg" => -primary(t, i),
            "(" => {
                let v = sum(t, i);
                *i += 1;
                v
            }
            n => n.parse().unwrap(),
        }
    }
    fn product(t: &[String], i: &mut usize) -> f64 {
        let mut v = primary(t, i);
        while *i < t.len() && (t[*i] == "*" || t[*i] == "/") {
            let op = t[*i].clone();
            *i += 1;
            let r = primary(t, i);
            v = if op == "*" { v * r } else { v / r };
        }
        v
    }
    fn sum(t: &[String], i: &mut usize) -> f64 {
        let mut v = product(t, i);
        while *i < t.len() && (t[*i] == "+" || t[*i] == "-") {
            let op = t[*i].clone();
            *i += 1;
            let r = product(t, i);
            v = if op == "+" { v + r } else { v - r };
        }
        v
    }
    let mut i = 0;
    sum(&toks, &mut i)
}

proptest! {
    /// The script engine and the reference evaluator agree on random expressions.
    #[test]
    fn script_agrees_with_reference_evaluator(e in expr()) {
        let src = text(&e);
        let want = reference(&src);
        let mut bbs = Blackboards::default();
        let bb = bbs.add("Main", None, false);
        let got = Script::parse(&src).unwrap().eval(&mut bbs, bb).unwrap().unwrap();
        let got = match got {
            Value::Int(i) => i as f64,
            Value::Double(d) => d,
            Value::Str(s) => panic!("string result {s}"),
        };
        prop_assert!(
            (got.is_nan() && want.is_nan()) || got == want || (got - want).abs() <= 1e-9 * want.abs(),
            "{}: script {} vs reference {}", src, got, want
        );
    }
}

#[test]
fn tree_is_send_and_its_blackboard_is_readable_while_it_ticks() {
    fn assert_send<T: Send>() {}
    assert_send::<Tree>();
    let mut t = tree(&doc("<Counter key=\"n\"/>"));
    let bb = t.shared_blackboards();
    let reader = std::thread::spawn(move || {
        let mut seen = Vec::new();
        while seen.last() != Some(&2000) {
            let value = bb.lock().get(0, "n").and_then(|e| e.value.clone());
            if let Some(Value::Int(v)) = value
                && seen.last() != Some(&v)
            {
                seen.push(v);
            }
            std::thread::yield_now();
        }
        seen
    });
    for _ in 0..2000 {
        assert_eq!(t.tick(TickMode::ExactlyOnce).unwrap(), NodeStatus::Success);
    }
    let seen = reader.join().unwrap();
    assert!(
        seen.windows(2).all(|w| w[0] < w[1]),
        "values only grow: {seen:?}"
    );
    assert_eq!(seen.last(), Some(&2000));
}

/// An attribute value's pieces: plain text, the characters XML 1.0 normalises (tab, line
/// breaks), entities and character references, and non-ASCII text.
fn attr_value() -> impl Strategy<Value = String> {
    prop::collection::vec(
        prop_oneof![
            Just("a"),
            Just(" "),
            Just("\t"),
            Just("\n"),
            Just("\r\n"),
            Just("\r"),
            Just("&amp;"),
            Just("&lt;"),
            Just("&quot;"),
            Just("&#65;"),
            Just("&#x3b1;"),
            Just("é"),
            Just(">"),
            Just("{key}"),
        ],
        0..12,
    )
    .prop_map(|v| v.concat())
}

proptest! {
    /// Reading an attribute gives quick-xml's XML 1.0 normalisation of it (entities replaced,
    /// tabs and line breaks made spaces), whether or not the value needed any.
    #[test]
    fn attribute_values_read_as_xml_normalises_them(v in attr_value(), w in attr_value()) {
        let text = format!("<root><X k=\"{v}\" other='{w}'/></root>");
        let doc = bt_core::xml::parse::Document::parse(&text, std::path::Path::new("")).unwrap();
        let el = doc.root().children().next().unwrap();
        let mut reader = quick_xml::Reader::from_str(&text);
        let mut expected = Vec::new();
        loop {
            match reader.read_event().unwrap() {
                quick_xml::events::Event::Empty(e) => {
                    for a in e.attributes() {
                        let a = a.unwrap();
                        let n = a.normalized_value(quick_xml::XmlVersion::Implicit1_0).unwrap();
                        expected.push((a.key.as_ref().to_owned(), n.into_owned()));
                    }
                }
                quick_xml::events::Event::Eof => break,
                _ => {}
            }
        }
        let got: Vec<_> = el.attrs().map(|(k, v)| (k.to_owned(), v.to_owned())).collect();
        prop_assert_eq!(got, expected);
    }

    /// An element is refused exactly when two of its attributes share a name, with few of
    /// them (compared pairwise) and with many (through a set).
    #[test]
    fn an_element_with_a_repeated_attribute_is_refused(keys in prop::collection::vec(0u8..40, 0..30)) {
        let attrs: String = keys.iter().map(|k| format!(" k{k}=\"1\"")).collect();
        let text = format!("<root><X{attrs}/></root>");
        let repeated = (1..keys.len()).any(|i| keys[..i].contains(&keys[i]));
        let r = bt_core::xml::parse::Document::parse(&text, std::path::Path::new(""));
        match r {
            Ok(_) => prop_assert!(!repeated, "{text} loaded"),
            Err(e) => {
                prop_assert!(repeated, "{text}: {e}");
                prop_assert!(e.to_string().contains("is given twice"), "{e}");
                prop_assert!(e.to_string().contains("line 1, column 7"), "the element's position: {e}");
            }
        }
    }
}
