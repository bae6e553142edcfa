//! Stage 1: XML text → a document of elements with file, line and column (line and column
//! are computed here from byte offsets, and only for errors).
//!
//! Two readers give the same records. Plain documents (ASCII names, attribute values with no
//! entity, `<`, tab or line break, comments, whitespace between tags, an XML declaration
//! first: what Groot2 and most people write) are read by a direct scan; at anything else the
//! scan gives up, keeping nothing, and quick-xml reads the document and reports every error.
//! quick-xml was 40 % of a load (it validates the UTF-8 of each event, and its attribute
//! iterators cost as much as recording them); the scan needs none of that on a `&str`. A
//! property test checks the two readers against each other on generated documents.
//!
//! The loader reads a [`Document`]: the text, kept whole, and every element and attribute in
//! flat arrays, names and values as ranges of the text. Loading allocates per array rather
//! than per element, name, key and value (those allocations were most of what loading a tree
//! cost). [`parse_document`] still gives an owned [`Element`] tree, for callers that want one.

use std::borrow::Cow;
use std::path::Path;
use std::sync::Arc;

use quick_xml::events::{BytesStart, Event};
use quick_xml::reader::Reader;

use super::LoadError;

/// Deepest element nesting accepted; deeper documents get an error, not a stack overflow.
pub const MAX_DEPTH: usize = 256;
/// Largest accepted attribute value, in bytes.
pub const MAX_ATTRIBUTE: usize = 1 << 20;
/// Longest accepted tag or attribute name, in bytes.
pub const MAX_NAME: usize = 1 << 20;
/// Largest accepted document, in bytes: positions inside it are `u32`.
pub const MAX_DOCUMENT: usize = u32::MAX as usize;

/// A range of a document's text or, for an attribute value that entities or whitespace
/// normalisation changed, of its side buffer: eight bytes, since the loader reads every
/// element's record three times (to check, to validate, to build) and their size is most of
/// what those passes cost in cache misses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Span {
    start: u32,
    /// The length, and in the top bit ([`IN_EXTRA`]) whether the range is of
    /// [`Document::extra`] rather than the text. Names and values are at most [`MAX_NAME`]
    /// and [`MAX_ATTRIBUTE`] bytes, far below that bit.
    len: u32,
}

const IN_EXTRA: u32 = 1 << 31;

impl Span {
    fn len(self) -> usize {
        (self.len & !IN_EXTRA) as usize
    }

    fn extra(self) -> bool {
        self.len & IN_EXTRA != 0
    }

    fn range(self) -> std::ops::Range<usize> {
        self.start as usize..self.start as usize + self.len()
    }
}

/// The bytes XML 1.0 attribute-value normalisation replaces or expands: entities and
/// character references, tabs and line breaks (quick-xml's own test, the same set).
fn normalised(c: u8) -> bool {
    matches!(c, b'&' | b'\t' | b'\n' | b'\r')
}

/// No attribute (an element without `ID` or `name`).
const NONE: u32 = u32::MAX;

/// The element is of BehaviorTree.CPP's generic form (`<Action ID="X"/>`, also Condition,
/// Control, Decorator): it names the node type its `ID` gives.
const GENERIC_FORM: u8 = 1;
/// One of its attributes' names starts with `_` (a script, or `_autoremap`).
const UNDERSCORED: u8 = 2;

/// What an element's attributes say about it, noted as they are read.
#[derive(Debug, Clone, Copy)]
struct Marks {
    id_attr: u32,
    name_attr: u32,
    flags: u8,
}

impl Default for Marks {
    fn default() -> Self {
        Marks {
            id_attr: NONE,
            name_attr: NONE,
            flags: 0,
        }
    }
}

/// Elements are numbered in document order: an element's first child is the element after
/// it, and each child's next sibling is the element after the child's subtree (its `end`), so
/// no links are stored.
#[derive(Debug, Clone)]
struct ElemRec {
    /// The tag as written.
    tag: Span,
    /// Its attributes: `Document::attrs[first_attr..first_attr + n_attrs]`.
    first_attr: u32,
    n_attrs: u32,
    /// Its `ID` and `name` attributes, as indices of `Document::attrs` ([`NONE`]: it has none).
    id_attr: u32,
    name_attr: u32,
    n_children: u32,
    /// One past its last descendant: its subtree is `id..end`.
    end: u32,
    /// Where it starts, in bytes: its line and column are counted when asked for (an error),
    /// not for every element.
    offset: u32,
    /// [`GENERIC_FORM`], [`UNDERSCORED`].
    flags: u8,
}

/// A parsed XML document: its text and its elements, which are read through [`El`].
///
/// ```
/// let doc = bt_core::xml::parse::Document::parse(
///     r#"<root><Action ID="Open" door="1"/><Sequence/></root>"#,
///     std::path::Path::new(""),
/// )?;
/// let kids: Vec<_> = doc.root().children().collect();
/// assert_eq!((kids[0].tag(), kids[0].name(), kids[0].attr("door")), ("Action", "Open", Some("1")));
/// assert_eq!(kids[1].pos().col, 35);
/// # Ok::<(), bt_core::LoadError>(())
/// ```
#[derive(Debug, Clone)]
pub struct Document {
    text: String,
    /// Attribute values that differ from their text (entities, normalised whitespace).
    extra: String,
    file: Arc<Path>,
    elements: Vec<ElemRec>,
    attrs: Vec<(Span, Span)>,
    /// The root element (the last at the top level, should there be more than one).
    root: u32,
}

impl Document {
    /// Parses `text`; errors name `file`.
    pub fn parse(text: &str, file: &Path) -> Result<Self, LoadError> {
        Self::parse_owned(text.to_owned(), file)
    }

    /// Parses `text` and keeps it.
    pub fn parse_owned(text: String, file: &Path) -> Result<Self, LoadError> {
        let mut doc = Self::empty(file);
        if text.len() > MAX_DOCUMENT {
            return Err(LoadError::at(
                &pos_at(&text, &Arc::from(file), 0),
                format!("the document is larger than {MAX_DOCUMENT} bytes"),
            ));
        }
        // At most an element per `<` and an attribute per `=`: reserved at their size rather
        // than grown by doubling, which left a quarter of each array unused on average and
        // the freed memory to be trimmed and faulted in again by the next load.
        doc.elements
            .reserve(memchr::memchr_iter(b'<', text.as_bytes()).count());
        doc.attrs
            .reserve(memchr::memchr_iter(b'=', text.as_bytes()).count());
        if !doc.read_plain(&text) {
            doc.elements.clear();
            doc.attrs.clear();
            doc.read(&text)?;
        }
        doc.text = text;
        Ok(doc)
    }

    /// No text and no elements yet.
    fn empty(file: &Path) -> Self {
        Document {
            text: String::new(),
            extra: String::new(),
            file: Arc::from(file),
            elements: Vec::new(),
            attrs: Vec::new(),
            root: 0,
        }
    }

    /// Adds the attribute `key` = `value` to the element being read, noting in `marks` what it
    /// says about the element.
    fn push_attr(&mut self, key: Span, value: Span, name: &[u8], marks: &mut Marks) {
        // Fewer attributes than bytes in the document, whose size is a u32.
        let at = self.attrs.len() as u32;
        if name == b"ID" && marks.id_attr == NONE {
            marks.id_attr = at;
        }
        if name == b"name" && marks.name_attr == NONE {
            marks.name_attr = at;
        }
        if name.first() == Some(&b'_') {
            marks.flags |= UNDERSCORED;
        }
        self.attrs.push((key, value));
    }

    /// Adds the element `tag` (its text `name`), starting at byte `offset`, whose attributes
    /// are those from `first_attr` on; its index.
    fn push_element(
        &mut self,
        tag: Span,
        name: &str,
        first_attr: u32,
        mut marks: Marks,
        offset: usize,
    ) -> u32 {
        if super::GENERIC.contains(&name) {
            marks.flags |= GENERIC_FORM;
        }
        let el = self.elements.len() as u32;
        self.elements.push(ElemRec {
            tag,
            first_attr,
            n_attrs: self.attrs.len() as u32 - first_attr,
            id_attr: marks.id_attr,
            name_attr: marks.name_attr,
            n_children: 0,
            end: el + 1,
            // Within a document of at most MAX_DOCUMENT bytes.
            offset: offset as u32,
            flags: marks.flags,
        });
        el
    }

    /// The root element.
    pub fn root(&self) -> El<'_> {
        El {
            doc: self,
            id: self.root,
        }
    }

    /// Element `id` ([`El::index`]).
    pub(crate) fn at(&self, id: u32) -> El<'_> {
        El { doc: self, id }
    }

    /// The file the document was read from (empty for text given directly).
    pub fn file(&self) -> &Path {
        &self.file
    }

    fn str(&self, s: Span) -> &str {
        let src = if s.extra() { &self.extra } else { &self.text };
        src.get(s.range()).unwrap_or("")
    }

    /// `part`'s range in `text`, which quick-xml hands out slices of when it reads in place;
    /// a copy in `extra` if it is not one.
    fn span(&mut self, text: &str, part: &str) -> Span {
        let (base, at) = (text.as_ptr() as usize, part.as_ptr() as usize);
        if at >= base && at + part.len() <= base + text.len() {
            // Within a document of at most MAX_DOCUMENT bytes; the callers keep parts to
            // MAX_NAME or MAX_ATTRIBUTE bytes, below IN_EXTRA.
            return Span {
                start: (at - base) as u32,
                len: part.len() as u32,
            };
        }
        self.extra_span(part)
    }

    fn extra_span(&mut self, part: &str) -> Span {
        let start = self.extra.len();
        self.extra.push_str(part);
        // The side buffer holds changed values, at most MAX_ATTRIBUTE bytes each, and is
        // shorter than the text they came from.
        Span {
            start: start as u32,
            len: part.len() as u32 | IN_EXTRA,
        }
    }

    /// Adds the element that `e` starts, at byte `start`, with no children yet.
    fn element(
        &mut self,
        text: &str,
        file: &Arc<Path>,
        e: &BytesStart<'_>,
    ) -> Result<u32, LoadError> {
        let name = e.name();
        let name = name.as_ref();
        let tag = self.span(text, name);
        // quick-xml reads in place: the name follows the `<`.
        let start = if tag.extra() {
            0
        } else {
            tag.start.saturating_sub(1) as usize
        };
        let pos = || pos_at(text, file, start);
        if name.len() > MAX_NAME {
            return Err(LoadError::at(
                &pos(),
                format!("a tag is longer than {MAX_NAME} bytes"),
            ));
        }
        let first_attr = self.attrs.len() as u32;
        let mut marks = Marks::default();
        // quick-xml's own duplicate check allocates a list per element; the keys are checked
        // below, against the element's spans.
        for a in e.attributes().with_checks(false) {
            let a = a.map_err(|err| {
                LoadError::at(&pos(), format!("bad attribute in <{name}>: {err}"))
            })?;
            let key = a.key.as_ref();
            // Most values hold nothing to replace: no entity, no tab or line break (the bytes
            // quick-xml's normalisation looks for). Those are taken as written, without the
            // call.
            let plain = match &a.value {
                Cow::Borrowed(v) => !v.bytes().any(normalised),
                Cow::Owned(_) => false,
            };
            let value = if plain {
                a.value.clone()
            } else {
                a.normalized_value(quick_xml::XmlVersion::Implicit1_0)
                    .map_err(|err| {
                        LoadError::at(&pos(), format!("attribute `{key}` of <{name}>: {err}"))
                    })?
            };
            if value.len() > MAX_ATTRIBUTE {
                return Err(LoadError::at(
                    &pos(),
                    format!("attribute `{key}` of <{name}> is longer than {MAX_ATTRIBUTE} bytes"),
                ));
            }
            if key.len() > MAX_NAME {
                return Err(LoadError::at(
                    &pos(),
                    format!("an attribute's name in <{name}> is longer than {MAX_NAME} bytes"),
                ));
            }
            let k = self.span(text, key);
            let v = match &value {
                Cow::Borrowed(v) => self.span(text, v),
                Cow::Owned(v) => self.extra_span(v),
            };
            self.push_attr(k, v, key.as_bytes(), &mut marks);
        }
        self.check_unique_keys(text, first_attr as usize, name, &pos)?;
        Ok(self.push_element(tag, name, first_attr, marks, start))
    }

    /// An error if two of the attributes from `first` (those of element `tag`) share a name,
    /// as XML forbids.
    fn check_unique_keys(
        &self,
        text: &str,
        first: usize,
        tag: &str,
        pos: &dyn Fn() -> Pos,
    ) -> Result<(), LoadError> {
        match self.repeated_key(text, first) {
            Some(k) => Err(LoadError::at(
                &pos(),
                format!("bad attribute in <{tag}>: `{k}` is given twice"),
            )),
            None => Ok(()),
        }
    }

    /// A name two of the attributes from `first` share, if any. Few attributes are compared
    /// pairwise; many go through a set, so that no element costs more than linear time in its
    /// attributes.
    fn repeated_key<'t>(&'t self, text: &'t str, first: usize) -> Option<&'t str> {
        const PAIRWISE: usize = 16;
        let keys = self.attrs.get(first..).filter(|k| k.len() > 1)?;
        let key = |s: Span| self.str_in(text, s);
        if keys.len() <= PAIRWISE {
            for (i, &(k, _)) in keys.iter().enumerate().skip(1) {
                let k = key(k);
                if keys[..i].iter().any(|&(j, _)| key(j) == k) {
                    return Some(k);
                }
            }
        } else {
            let mut seen = rustc_hash::FxHashSet::default();
            for &(k, _) in keys {
                if !seen.insert(key(k)) {
                    return Some(key(k));
                }
            }
        }
        None
    }

    /// Reads the documents most trees are directly: elements and attributes with ASCII names,
    /// values without an entity, a `<` or a tab or line break, comments, whitespace between
    /// tags, and an XML declaration first. quick-xml checks the UTF-8 of every event and
    /// builds an iterator per element's attributes, which took 40 % of loading a tree; this
    /// scan is what remains when none of that is needed. It gives the same elements,
    /// attributes and positions as [`Document::read`] (a property test compares the two) and
    /// reports no error: `false` at anything else (an entity, CDATA, a DOCTYPE, text, a
    /// malformed tag, a limit reached), with nothing kept, and quick-xml reads the document,
    /// with its own errors.
    fn read_plain(&mut self, text: &str) -> bool {
        // Looked up rather than compared: most of the scan is these two tests, byte by byte.
        const NAME: u8 = 1;
        const SPACE: u8 = 2;
        const CLASS: [u8; 256] = {
            let mut t = [0u8; 256];
            let mut c = 0;
            while c < 256 {
                let b = c as u8;
                if b.is_ascii_alphanumeric() || matches!(b, b'_' | b'-' | b'.' | b':') {
                    t[c] = NAME;
                } else if matches!(b, b' ' | b'\t' | b'\n' | b'\r') {
                    t[c] = SPACE;
                }
                c += 1;
            }
            t
        };
        let b = text.as_bytes();
        let space = |c: u8| CLASS[c as usize] == SPACE;
        let name_byte = |c: u8| CLASS[c as usize] == NAME;
        let name_end = |mut i: usize| {
            while i < b.len() && name_byte(b[i]) {
                i += 1;
            }
            i
        };
        let skip_space = |mut i: usize| {
            while i < b.len() && space(b[i]) {
                i += 1;
            }
            i
        };
        // Positions are u32 within a document of at most MAX_DOCUMENT bytes; lengths are
        // checked against MAX_NAME or MAX_ATTRIBUTE before a span is made, so stay below
        // IN_EXTRA.
        let span = |s: usize, e: usize| Span {
            start: s as u32,
            len: (e - s) as u32,
        };
        let mut stack: Vec<u32> = Vec::new();
        let mut root = None;
        let mut i = 0;
        loop {
            i = skip_space(i);
            if i == b.len() {
                break;
            }
            if b[i] != b'<' {
                return false;
            }
            let lt = i;
            i += 1;
            match b.get(i).copied() {
                Some(b'/') => {
                    let s = i + 1;
                    i = name_end(s);
                    if b.get(i) != Some(&b'>') {
                        return false;
                    }
                    i += 1;
                    let Some(el) = stack.pop() else {
                        return false;
                    };
                    let end = self.elements.len() as u32;
                    let r = &mut self.elements[el as usize];
                    if b.get(r.tag.range()) != Some(&b[s..i - 1]) {
                        return false;
                    }
                    r.end = end;
                }
                Some(b'!') => {
                    // A comment, whose text neither starts with `-` nor holds `--`: elsewhere
                    // quick-xml and the XML specification could disagree on where it ends.
                    let body = i + 3;
                    if !b[i..].starts_with(b"!--") {
                        return false;
                    }
                    let Some(len) = memchr::memmem::find(&b[body..], b"-->") else {
                        return false;
                    };
                    let comment = &b[body..body + len];
                    if comment.first() == Some(&b'-')
                        || memchr::memmem::find(comment, b"--").is_some()
                    {
                        return false;
                    }
                    i = body + len + 3;
                }
                Some(b'?') => {
                    if lt != 0 || !b[i..].starts_with(b"?xml ") {
                        return false;
                    }
                    let Some(len) = memchr::memmem::find(&b[i..], b"?>") else {
                        return false;
                    };
                    i += len + 2;
                }
                Some(c) if name_byte(c) => {
                    let tag_end = name_end(i);
                    if tag_end - i > MAX_NAME {
                        return false;
                    }
                    let tag = span(i, tag_end);
                    i = tag_end;
                    let first_attr = self.attrs.len() as u32;
                    let mut marks = Marks::default();
                    let empty = loop {
                        let after = skip_space(i);
                        let spaced = after > i;
                        i = after;
                        match b.get(i).copied() {
                            Some(b'>') => {
                                i += 1;
                                break false;
                            }
                            Some(b'/') if b.get(i + 1) == Some(&b'>') => {
                                i += 2;
                                break true;
                            }
                            Some(c) if spaced && name_byte(c) => {
                                let key_end = name_end(i);
                                if key_end - i > MAX_NAME {
                                    return false;
                                }
                                let key = span(i, key_end);
                                i = skip_space(key_end);
                                if b.get(i) != Some(&b'=') {
                                    return false;
                                }
                                i = skip_space(i + 1);
                                let Some(&quote) = b.get(i).filter(|q| matches!(q, b'"' | b'\''))
                                else {
                                    return false;
                                };
                                let v = i + 1;
                                let Some(len) = memchr::memchr(quote, &b[v..]) else {
                                    return false;
                                };
                                let value = &b[v..v + len];
                                if value.len() > MAX_ATTRIBUTE
                                    || value.iter().any(|&c| normalised(c) || c == b'<')
                                {
                                    return false;
                                }
                                i = v + len + 1;
                                self.push_attr(key, span(v, v + len), &b[key.range()], &mut marks);
                            }
                            _ => return false,
                        }
                    };
                    if self.repeated_key(text, first_attr as usize).is_some()
                        || (!empty && stack.len() >= MAX_DEPTH)
                    {
                        return false;
                    }
                    // The scan's spans are of the text.
                    let name = text.get(tag.range()).unwrap_or_default();
                    let el = self.push_element(tag, name, first_attr, marks, lt);
                    match stack.last() {
                        Some(&parent) => self.elements[parent as usize].n_children += 1,
                        None if root.is_none() => root = Some(el),
                        None => return false,
                    }
                    if !empty {
                        stack.push(el);
                    }
                }
                _ => return false,
            }
        }
        match root {
            Some(r) if stack.is_empty() => {
                self.root = r;
                true
            }
            _ => false,
        }
    }

    fn read(&mut self, text: &str) -> Result<(), LoadError> {
        let file = self.file.clone();
        let mut reader = Reader::from_str(text);
        reader.config_mut().check_end_names = true;
        // Indentation is ignored anyway: not made into events at all.
        reader.config_mut().trim_text(true);
        let mut stack: Vec<u32> = Vec::new();
        let mut root: Option<u32> = None;
        let mut place = |doc: &mut Self, stack: &[u32], el: u32| match stack.last() {
            Some(&parent) => doc.elements[parent as usize].n_children += 1,
            None => root = Some(el),
        };
        loop {
            let before = reader.buffer_position() as usize;
            let ev = reader.read_event().map_err(|e| {
                let at = pos_at(text, &file, reader.error_position() as usize);
                LoadError::at(&at, format!("Error parsing the XML: {e}"))
            })?;
            // The event's first byte (indentation before it is consumed with it), counted only
            // where a position is needed: an element's is its name's, less the `<`.
            let start = || {
                before
                    + text.as_bytes()[before.min(text.len())..]
                        .iter()
                        .take_while(|c| matches!(c, b' ' | b'\t' | b'\r' | b'\n'))
                        .count()
            };
            match ev {
                Event::Start(e) => {
                    if stack.len() >= MAX_DEPTH {
                        let at = pos_at(text, &file, start());
                        return Err(LoadError::at(
                            &at,
                            format!("elements are nested deeper than {MAX_DEPTH} levels"),
                        ));
                    }
                    let el = self.element(text, &file, &e)?;
                    place(self, &stack, el);
                    stack.push(el);
                }
                Event::Empty(e) => {
                    let el = self.element(text, &file, &e)?;
                    place(self, &stack, el);
                }
                Event::End(_) => {
                    let Some(el) = stack.pop() else {
                        return Err(LoadError::at(
                            &pos_at(text, &file, start()),
                            "unexpected end tag",
                        ));
                    };
                    self.elements[el as usize].end = self.elements.len() as u32;
                }
                Event::Eof => break,
                // Inside the root, text (the indentation) is ignored: decoded only outside it.
                Event::Text(t) if stack.is_empty() && !t.chars().all(char::is_whitespace) => {
                    return Err(LoadError::at(
                        &pos_at(text, &file, start()),
                        "text outside the root element",
                    ));
                }
                _ => {}
            }
        }
        if let Some(&open) = stack.last() {
            let r = &self.elements[open as usize];
            return Err(LoadError::at(
                &pos_at(text, &file, r.offset as usize),
                format!(
                    "Error parsing the XML: <{}> is never closed",
                    self.str_in(text, r.tag)
                ),
            ));
        }
        match root {
            Some(r) => {
                self.root = r;
                Ok(())
            }
            None => Err(LoadError::at(
                &pos_at(text, &file, 0),
                "the document has no root element",
            )),
        }
    }

    /// [`Document::str`] before the text is stored.
    fn str_in<'t>(&'t self, text: &'t str, s: Span) -> &'t str {
        let src = if s.extra() { &self.extra } else { text };
        src.get(s.range()).unwrap_or("")
    }
}

/// One element of a [`Document`].
#[derive(Debug, Clone, Copy)]
pub struct El<'d> {
    doc: &'d Document,
    id: u32,
}

impl<'d> El<'d> {
    fn rec(&self) -> &'d ElemRec {
        &self.doc.elements[self.id as usize]
    }

    /// Its index in the document, for [`Document::at`].
    pub(crate) fn index(&self) -> u32 {
        self.id
    }

    /// The tag, as written.
    pub fn tag(&self) -> &'d str {
        self.doc.str(self.rec().tag)
    }

    /// The node type the element names: the tag, or for BehaviorTree.CPP's generic form
    /// (`<Action ID="X"/>`, `<Condition>`, `<Control>`, `<Decorator>`) its `ID`.
    pub fn name(&self) -> &'d str {
        let r = self.rec();
        match self.doc.attrs.get(r.id_attr as usize) {
            Some(&(_, id)) if r.flags & GENERIC_FORM != 0 => self.doc.str(id),
            _ => self.doc.str(r.tag),
        }
    }

    /// Its attributes in document order, unescaped.
    pub fn attrs(&self) -> impl ExactSizeIterator<Item = (&'d str, &'d str)> + 'd {
        let r = self.rec();
        let doc = self.doc;
        doc.attrs[r.first_attr as usize..(r.first_attr + r.n_attrs) as usize]
            .iter()
            .map(move |&(k, v)| (doc.str(k), doc.str(v)))
    }

    /// An attribute's value.
    pub fn attr(&self, key: &str) -> Option<&'d str> {
        let r = self.rec();
        let doc = self.doc;
        doc.attrs[r.first_attr as usize..(r.first_attr + r.n_attrs) as usize]
            .iter()
            .find(|(k, _)| k.len() == key.len() && doc.str(*k) == key)
            .map(|&(_, v)| doc.str(v))
    }

    /// Its children, in order.
    pub fn children(&self) -> Children<'d> {
        let r = self.rec();
        Children {
            doc: self.doc,
            next: self.id + 1,
            left: r.n_children as usize,
        }
    }

    /// Its subtree in document order: itself, then each child followed by that child's subtree.
    pub fn subtree(&self) -> impl ExactSizeIterator<Item = El<'d>> + 'd {
        let doc = self.doc;
        (self.id..self.rec().end).map(move |id| El { doc, id })
    }

    /// Its `name` attribute, as [`El::attr`]`("name")` finds it.
    pub fn name_attr(&self) -> Option<&'d str> {
        let doc = self.doc;
        doc.attrs
            .get(self.rec().name_attr as usize)
            .map(|&(_, v)| doc.str(v))
    }

    /// Whether it has an `ID` attribute.
    pub fn has_id(&self) -> bool {
        self.rec().id_attr != NONE
    }

    /// Whether one of its attributes' names starts with `_` (BehaviorTree.CPP's scripts and
    /// `_autoremap`, `_description`…).
    pub fn has_underscored(&self) -> bool {
        self.rec().flags & UNDERSCORED != 0
    }

    /// The bytes of its attributes' names and values.
    pub fn attr_bytes(&self) -> usize {
        let r = self.rec();
        self.doc.attrs[r.first_attr as usize..(r.first_attr + r.n_attrs) as usize]
            .iter()
            .map(|(k, v)| k.len() + v.len())
            .sum()
    }

    /// How many attributes it has.
    pub fn attr_count(&self) -> usize {
        self.rec().n_attrs as usize
    }

    /// How many elements its subtree has, itself included.
    pub fn subtree_len(&self) -> usize {
        (self.rec().end - self.id) as usize
    }

    /// How many children it has.
    pub fn child_count(&self) -> usize {
        self.rec().n_children as usize
    }

    /// Where it starts.
    pub fn pos(&self) -> Pos {
        pos_at(&self.doc.text, &self.doc.file, self.rec().offset as usize)
    }

    /// A copy as an owned [`Element`] tree.
    pub fn to_element(&self) -> Element {
        Element {
            name: self.tag().to_owned(),
            attrs: self
                .attrs()
                .map(|(k, v)| (k.to_owned(), v.to_owned()))
                .collect(),
            children: self.children().map(|c| c.to_element()).collect(),
            pos: self.pos(),
        }
    }
}

/// The children of an [`El`], in order.
#[derive(Debug, Clone)]
pub struct Children<'d> {
    doc: &'d Document,
    next: u32,
    left: usize,
}

impl<'d> Iterator for Children<'d> {
    type Item = El<'d>;
    fn next(&mut self) -> Option<El<'d>> {
        if self.left == 0 {
            return None;
        }
        let el = El {
            doc: self.doc,
            id: self.next,
        };
        self.next = el.rec().end;
        self.left -= 1;
        Some(el)
    }
    fn size_hint(&self) -> (usize, Option<usize>) {
        (self.left, Some(self.left))
    }
}

impl ExactSizeIterator for Children<'_> {}

/// One XML element, owned.
#[derive(Debug, Clone, PartialEq)]
pub struct Element {
    /// Tag name.
    pub name: String,
    /// Attributes in document order, unescaped.
    pub attrs: Vec<(String, String)>,
    /// Child elements.
    pub children: Vec<Element>,
    /// Where the element starts.
    pub pos: Pos,
}

impl Element {
    /// An attribute's value.
    pub fn attr(&self, key: &str) -> Option<&str> {
        self.attrs
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }
}

/// A source position.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Pos {
    /// The file (empty for text given directly), shared by every position in it.
    pub file: Arc<Path>,
    /// 1-based line.
    pub line: usize,
    /// 1-based column (in characters).
    pub col: usize,
}

impl std::fmt::Display for Pos {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.file.as_os_str().is_empty() {
            write!(f, "line {}, column {}", self.line, self.col)
        } else {
            write!(f, "{}:{}:{}", self.file.display(), self.line, self.col)
        }
    }
}

/// The position of byte `offset` of `text`: 1-based line, and column in characters.
fn pos_at(text: &str, file: &Arc<Path>, offset: usize) -> Pos {
    let before = text.as_bytes().get(..offset).unwrap_or(text.as_bytes());
    let line_start = before
        .iter()
        .rposition(|&c| c == b'\n')
        .map_or(0, |i| i + 1);
    Pos {
        file: file.clone(),
        line: 1 + before.iter().filter(|&&c| c == b'\n').count(),
        // Characters, not UTF-8 continuation bytes.
        col: 1 + before[line_start..]
            .iter()
            .filter(|&&c| c & 0xC0 != 0x80)
            .count(),
    }
}

/// Parses a whole document and returns its root element, owned.
pub fn parse_document(text: &str, file: &Path) -> Result<Element, LoadError> {
    Ok(Document::parse(text, file)?.root().to_element())
}

#[cfg(test)]
#[path = "parse_tests.rs"]
mod tests;
