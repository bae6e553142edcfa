//! The direct reader of plain documents against quick-xml's: on every document the direct
//! reader accepts, the two give the same elements, attributes, children and positions.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use super::*;
use proptest::prelude::*;

/// Everything a document's records say, in order.
fn dump(doc: &Document) -> Vec<String> {
    let mut out = vec![format!("root {}", doc.root)];
    for id in 0..doc.elements.len() as u32 {
        let el = doc.at(id);
        let attrs: Vec<_> = el.attrs().collect();
        let r = el.rec();
        out.push(format!(
            "{id} <{}> name={} attrs={attrs:?} kids={} end={} at={} id={} name_attr={:?} _={}",
            el.tag(),
            el.name(),
            el.child_count(),
            r.end,
            r.offset,
            el.has_id(),
            el.name_attr(),
            el.has_underscored()
        ));
    }
    out
}

/// The document as each reader leaves it: the direct one's, if it accepts the text, and
/// quick-xml's (or its error).
fn both(text: &str) -> (Option<Vec<String>>, Result<Vec<String>, String>) {
    let file = Path::new("t.xml");
    let mut plain = Document::empty(file);
    let plain = plain.read_plain(text).then(|| {
        plain.text = text.to_owned();
        dump(&plain)
    });
    let mut quick = Document::empty(file);
    let quick = match quick.read(text) {
        Ok(()) => {
            quick.text = text.to_owned();
            Ok(dump(&quick))
        }
        Err(e) => Err(e.to_string()),
    };
    (plain, quick)
}

fn pick(options: &'static [&'static str]) -> impl Strategy<Value = String> + Clone {
    prop::sample::select(options).prop_map(str::to_owned)
}

/// Mostly one of `usual`, now and then one of `odd` (the direct reader must leave those to
/// quick-xml, or read them as it does).
fn mostly(
    usual: &'static [&'static str],
    odd: &'static [&'static str],
) -> impl Strategy<Value = String> + Clone {
    prop_oneof![40 => pick(usual), 1 => pick(odd)]
}

fn attribute() -> impl Strategy<Value = String> {
    (
        mostly(&[" ", "\n  ", "\t", "  "], &[""]),
        mostly(&["k", "ID", "name", "_x", "k2", "a:b"], &["é", "1", "k$"]),
        mostly(&["=", " = ", "=\n"], &[""]),
        mostly(&["\"", "'"], &["\"'"]),
        prop::collection::vec(
            mostly(
                &["v", " ", ">", "é", "{key}", "/", "x y"],
                &["&amp;", "&#65;", "\t", "\n", "'", "\"", "<"],
            ),
            0..4,
        ),
    )
        .prop_map(|(sep, k, eq, q, v)| {
            // A quote of each kind written twice is the odd case: an open quote then the other.
            let (q1, q2) = match q.as_str() {
                "\"'" => ("\"", "'"),
                q => (q, q),
            };
            format!("{sep}{k}{eq}{q1}{}{q2}", v.concat())
        })
}

fn between() -> impl Strategy<Value = String> {
    mostly(
        &[
            "",
            " ",
            "\n    ",
            "\r\n",
            "<!-- c -->",
            "<!---->",
            "<!-- a --->",
        ],
        &[
            "text",
            "<!-- a--b -->",
            "<!--->",
            "<![CDATA[x]]>",
            "<?pi x?>",
            "&amp;",
        ],
    )
}

fn element() -> impl Strategy<Value = String> {
    let tag = mostly(
        &["a", "Action", "Sequence", "x:y", "_t", "a.b-c", "Root"],
        &["é", "a$"],
    );
    let leaf = (
        tag.clone(),
        prop::collection::vec(attribute(), 0..4),
        mostly(&["/>", " />", "></a>"], &["/ >", ">"]),
    )
        .prop_map(|(t, a, close)| {
            let close = if close == "></a>" {
                format!("></{t}>")
            } else {
                close
            };
            format!("<{t}{}{close}", a.concat())
        });
    leaf.prop_recursive(4, 24, 4, move |inner| {
        (
            tag.clone(),
            prop::collection::vec(attribute(), 0..3),
            prop::collection::vec((between(), inner), 0..4),
            between(),
            mostly(&[""], &[" ", "x"]),
        )
            .prop_map(|(t, a, kids, last, end)| {
                let kids: String = kids.into_iter().map(|(w, k)| w + &k).collect();
                let end_tag = match end.as_str() {
                    "x" => "</other>".to_owned(),
                    s => format!("</{t}{s}>"),
                };
                format!("<{t}{}>{kids}{last}{end_tag}", a.concat())
            })
    })
}

fn document() -> impl Strategy<Value = String> {
    (
        mostly(
            &[
                "",
                "<?xml version=\"1.0\"?>",
                "<?xml version='1.0' encoding='UTF-8'?>\n",
                " ",
                "<!-- c -->",
            ],
            &["\u{feff}", "<?xmlfoo?>"],
        ),
        element(),
        mostly(&["", "\n", "<!-- end -->"], &["<b/>", "x", "</a>"]),
    )
        .prop_map(|(pre, el, post)| format!("{pre}{el}{post}"))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    /// Whatever the direct reader accepts, quick-xml reads the same way.
    #[test]
    fn the_direct_reader_agrees_with_quick_xml(text in document()) {
        let (plain, quick) = both(&text);
        if let Some(plain) = plain {
            prop_assert_eq!(Ok(plain), quick, "{}", text);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(3000))]

    /// Any soup of markup pieces is read or refused, never a panic, and never kept half-read:
    /// when the direct reader gives up, quick-xml's answer is the document's.
    #[test]
    fn markup_soup_never_panics(pieces in prop::collection::vec(pick(&[
        "<", ">", "/", "=", "\"", "'", "a", "ID", " ", "\n", "!--", "-->", "--", "-", "?xml ",
        "?>", "&amp;", "é", "<a>", "</a>", "<a/>", "<root>", "</root>",
    ]), 0..40)) {
        let text = pieces.concat();
        let (plain, quick) = both(&text);
        if let Some(plain) = plain {
            prop_assert_eq!(Ok(plain), quick.clone(), "{}", text);
        }
        let parsed = Document::parse(&text, Path::new("t.xml")).map(|d| dump(&d));
        prop_assert_eq!(parsed.map_err(|e| e.to_string()), quick);
    }
}

#[test]
fn trees_as_written_are_read_directly() {
    // The benchmark tree, and a tree with every construct the direct reader takes.
    let bench = include_str!("../../tests/conformance/bench/tree-b10-d3-mixed.xml");
    let written = r#"<?xml version="1.0" encoding="UTF-8"?>
<!-- a tree -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence name="top">
      <Action ID="Open" door = '1' note="a > b"/>
      <SubTree ID="Sub" _autoremap="true" />
      <Script code="x := 'é'"/>
    </Sequence>
  </BehaviorTree>
</root>
"#;
    for text in [bench, written] {
        let (plain, quick) = both(text);
        assert!(plain.is_some(), "read directly:\n{text}");
        assert_eq!(Ok(plain.unwrap()), quick);
    }
    // And what it leaves to quick-xml: an entity, a tab in a value, text, CDATA, a DOCTYPE.
    for text in [
        r#"<root><a k="&amp;"/></root>"#,
        "<root><a k=\"\t\"/></root>",
        "<root>text</root>",
        "<root><![CDATA[x]]></root>",
        "<!DOCTYPE root><root/>",
    ] {
        assert!(both(text).0.is_none(), "{text}");
    }
}
