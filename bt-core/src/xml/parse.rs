//! Stage 1: XML text → an element tree with file, line and column (quick-xml, which reports
//! byte offsets only; line and column are computed here).

use std::path::Path;

use quick_xml::events::{BytesStart, Event};
use quick_xml::reader::Reader;

use super::LoadError;

/// Deepest element nesting accepted; deeper documents get an error, not a stack overflow.
pub const MAX_DEPTH: usize = 256;
/// Largest accepted attribute value, in bytes.
pub const MAX_ATTRIBUTE: usize = 1 << 20;

/// One XML element.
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
    pub file: std::sync::Arc<Path>,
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

/// Turns byte offsets into line and column. Offsets arrive in increasing order while parsing,
/// so the scan resumes where it stopped: loading stays linear in the file size.
struct Lines<'a> {
    text: &'a str,
    file: std::sync::Arc<Path>,
    offset: usize,
    line: usize,
    col: usize,
}

impl<'a> Lines<'a> {
    fn new(text: &'a str, file: &Path) -> Self {
        Self {
            text,
            file: std::sync::Arc::from(file),
            offset: 0,
            line: 1,
            col: 1,
        }
    }

    fn pos(&mut self, offset: usize) -> Pos {
        let offset = offset.min(self.text.len());
        if offset < self.offset {
            (self.offset, self.line, self.col) = (0, 1, 1);
        }
        for c in &self.text.as_bytes()[self.offset..offset] {
            if *c == b'\n' {
                self.line += 1;
                self.col = 1;
            } else if c & 0xC0 != 0x80 {
                // Count characters, not UTF-8 continuation bytes.
                self.col += 1;
            }
        }
        self.offset = offset;
        Pos {
            file: self.file.clone(),
            line: self.line,
            col: self.col,
        }
    }
}

fn pos_at(text: &str, file: &Path, offset: usize) -> Pos {
    Lines::new(text, file).pos(offset)
}

fn element(lines: &mut Lines<'_>, start: usize, e: &BytesStart<'_>) -> Result<Element, LoadError> {
    let pos = lines.pos(start);
    let name = e.name().as_ref().to_owned();
    let mut attrs = Vec::new();
    for a in e.attributes() {
        let a =
            a.map_err(|err| LoadError::at(&pos, format!("bad attribute in <{name}>: {err}")))?;
        let key = a.key.as_ref().to_owned();
        let value = a
            .normalized_value(quick_xml::XmlVersion::Implicit1_0)
            .map_err(|err| LoadError::at(&pos, format!("attribute `{key}` of <{name}>: {err}")))?;
        if value.len() > MAX_ATTRIBUTE {
            return Err(LoadError::at(
                &pos,
                format!("attribute `{key}` of <{name}> is longer than {MAX_ATTRIBUTE} bytes"),
            ));
        }
        attrs.push((key, value.into_owned()));
    }
    Ok(Element {
        name,
        attrs,
        children: Vec::new(),
        pos,
    })
}

/// Parses a whole document and returns its root element.
pub fn parse_document(text: &str, file: &Path) -> Result<Element, LoadError> {
    let mut reader = Reader::from_str(text);
    let mut lines = Lines::new(text, file);
    reader.config_mut().check_end_names = true;
    let mut stack: Vec<Element> = Vec::new();
    let mut root: Option<Element> = None;
    loop {
        let start = reader.buffer_position() as usize;
        let ev = reader.read_event().map_err(|e| {
            let at = pos_at(text, file, reader.error_position() as usize);
            LoadError::at(&at, format!("Error parsing the XML: {e}"))
        })?;
        match ev {
            Event::Start(e) => {
                if stack.len() >= MAX_DEPTH {
                    let at = pos_at(text, file, start);
                    return Err(LoadError::at(
                        &at,
                        format!("elements are nested deeper than {MAX_DEPTH} levels"),
                    ));
                }
                stack.push(element(&mut lines, start, &e)?);
            }
            Event::Empty(e) => {
                let el = element(&mut lines, start, &e)?;
                match stack.last_mut() {
                    Some(parent) => parent.children.push(el),
                    None => root = Some(el),
                }
            }
            Event::End(_) => {
                let Some(el) = stack.pop() else {
                    return Err(LoadError::at(
                        &pos_at(text, file, start),
                        "unexpected end tag",
                    ));
                };
                match stack.last_mut() {
                    Some(parent) => parent.children.push(el),
                    None => root = Some(el),
                }
            }
            Event::Eof => break,
            // Inside the root, text (the indentation) is ignored: decoded only outside it.
            Event::Text(t) if stack.is_empty() && !t.chars().all(char::is_whitespace) => {
                return Err(LoadError::at(
                    &pos_at(text, file, start),
                    "text outside the root element",
                ));
            }
            _ => {}
        }
    }
    if let Some(open) = stack.last() {
        return Err(LoadError::at(
            &open.pos,
            format!("Error parsing the XML: <{}> is never closed", open.name),
        ));
    }
    root.ok_or_else(|| LoadError::at(&pos_at(text, file, 0), "the document has no root element"))
}
