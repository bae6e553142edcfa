//! Reading a Groot2 request's JSON as BehaviorTree.CPP's publisher reads it, with nlohmann's
//! error texts: the publisher sends them back to the client verbatim (`ex.what()`), so a
//! client that parses them sees the same words from either server. serde_json does the
//! parsing; only the messages are nlohmann's (its `parse_error.101`, `type_error.302` and
//! `.304`, `out_of_range.403`), recorded from BehaviorTree.CPP 4.10.0 and nlohmann 3.11.
//!
//! Parse errors: a small model of nlohmann's lexer and parser gives its words, position and
//! `last read` for bad literals, unexpected tokens, a missing bracket or brace, an unclosed
//! string and trailing text (recorded: empty input, `not json`, `  tru`, `{"uid":3`, `{} x`);
//! faults it does not model (bad escapes, malformed numbers) get nlohmann's prefix with
//! serde_json's line and column.

use serde_json::Value;

/// nlohmann's name of a JSON value's type.
fn type_name(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "boolean",
        Value::Number(_) => "number",
        Value::String(_) => "string",
        Value::Array(_) => "array",
        Value::Object(_) => "object",
    }
}

/// `json::parse(text)`.
pub(super) fn parse(text: &str) -> Result<Value, String> {
    serde_json::from_str(text).map_err(|e| {
        Syntax::new(text).error().unwrap_or_else(|| {
            // A fault the model below does not know (a bad escape, a malformed number).
            format!(
                "[json.exception.parse_error.101] parse error at line {}, column {}: syntax \
                 error while parsing value",
                e.line(),
                e.column()
            )
        })
    })
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Token {
    Uninitialized,
    BeginArray,
    BeginObject,
    EndArray,
    EndObject,
    NameSeparator,
    ValueSeparator,
    Literal,
    Str,
    Number,
    ParseError,
    EndOfInput,
    LiteralOrValue,
}

/// nlohmann's `token_type_name`.
fn token_name(t: Token) -> &'static str {
    match t {
        Token::Uninitialized => "<uninitialized>",
        Token::BeginArray => "'['",
        Token::BeginObject => "'{'",
        Token::EndArray => "']'",
        Token::EndObject => "'}'",
        Token::NameSeparator => "':'",
        Token::ValueSeparator => "','",
        Token::Literal => "literal",
        Token::Str => "string literal",
        Token::Number => "number literal",
        Token::ParseError => "<parse error>",
        Token::EndOfInput => "end of input",
        Token::LiteralOrValue => "'[', '{', or a literal",
    }
}

/// nlohmann's lexer and parser, as far as their error messages go: the position it counts
/// (every character read, the end of the input too, less those put back), the text it has
/// read of the current token (whitespace and one-character tokens included, restarted at a
/// string or a number), and the context and expected token of each syntax error.
struct Syntax<'a> {
    chars: std::str::Chars<'a>,
    current: Option<char>,
    put_back: bool,
    line: usize,
    column: usize,
    total: usize,
    read: String,
    lexer_error: &'static str,
    last: Token,
}

impl<'a> Syntax<'a> {
    fn new(text: &'a str) -> Self {
        Self {
            chars: text.chars(),
            current: None,
            put_back: false,
            line: 0,
            column: 0,
            total: 0,
            read: String::new(),
            lexer_error: "",
            last: Token::Uninitialized,
        }
    }

    fn get(&mut self) -> Option<char> {
        self.total += 1;
        self.column += 1;
        if self.put_back {
            self.put_back = false;
        } else {
            self.current = self.chars.next();
            if let Some(c) = self.current {
                self.read.push(c);
            }
        }
        if self.current == Some('\n') {
            self.line += 1;
            self.column = 0;
        }
        self.current
    }

    fn unget(&mut self) {
        self.put_back = true;
        self.total -= 1;
        self.column = self.column.saturating_sub(1);
        if self.current.is_some() {
            self.read.pop();
        }
    }

    fn restart_token(&mut self) {
        self.read.clear();
        if let Some(c) = self.current {
            self.read.push(c);
        }
    }

    fn fail(&mut self, msg: &'static str) -> Token {
        self.lexer_error = msg;
        Token::ParseError
    }

    fn scan(&mut self) -> Token {
        while matches!(self.get(), Some(' ' | '\t' | '\n' | '\r')) {}
        let t = match self.current {
            None => Token::EndOfInput,
            Some('[') => Token::BeginArray,
            Some(']') => Token::EndArray,
            Some('{') => Token::BeginObject,
            Some('}') => Token::EndObject,
            Some(':') => Token::NameSeparator,
            Some(',') => Token::ValueSeparator,
            Some(c @ ('t' | 'f' | 'n')) => {
                let word = match c {
                    't' => "true",
                    'f' => "false",
                    _ => "null",
                };
                let mut t = Token::Literal;
                for e in word.chars().skip(1) {
                    if self.get() != Some(e) {
                        t = self.fail("invalid literal");
                        break;
                    }
                }
                t
            }
            Some('"') => {
                self.restart_token();
                loop {
                    match self.get() {
                        Some('"') => break Token::Str,
                        None => break self.fail("invalid string: missing closing quote"),
                        Some('\\') => {
                            self.get();
                        }
                        Some(_) => {}
                    }
                }
            }
            Some('-' | '0'..='9') => {
                self.restart_token();
                while matches!(self.get(), Some('0'..='9' | '.' | 'e' | 'E' | '+' | '-')) {}
                self.unget();
                Token::Number
            }
            Some(_) => self.fail("invalid literal"),
        };
        self.last = t;
        t
    }

    fn message(&self, expected: Token, context: &str) -> String {
        let mut m = format!(
            "[json.exception.parse_error.101] parse error at line {}, column {}: syntax error \
             while parsing {context} - ",
            self.line + 1,
            self.column
        );
        if self.last == Token::ParseError {
            m.push_str(self.lexer_error);
            m.push_str("; last read: '");
            for c in self.read.chars() {
                if u32::from(c) < 0x20 {
                    m.push_str(&format!("<U+{:04X}>", u32::from(c)));
                } else {
                    m.push(c);
                }
            }
            m.push('\'');
        } else {
            m.push_str("unexpected ");
            m.push_str(token_name(self.last));
        }
        if expected != Token::Uninitialized {
            m.push_str("; expected ");
            m.push_str(token_name(expected));
        }
        m
    }

    /// The error nlohmann reports for the text, `None` if the model finds none.
    fn error(mut self) -> Option<String> {
        let first = self.scan();
        if first == Token::EndOfInput && self.total == 1 {
            return Some(
                "[json.exception.parse_error.101] parse error at line 1, column 1: attempting \
                 to parse an empty input; check that your input string or stream contains the \
                 expected JSON"
                    .into(),
            );
        }
        if let Err(e) = self.value(first, 0)? {
            return Some(e);
        }
        match self.scan() {
            Token::EndOfInput => None,
            _ => Some(self.message(Token::EndOfInput, "value")),
        }
    }

    /// A value starting with token `t`: `Some(Err(message))` at the first syntax error,
    /// `None` past the depth the model follows.
    fn value(&mut self, t: Token, depth: usize) -> Option<Result<(), String>> {
        if depth > 128 {
            return None;
        }
        match t {
            Token::Literal | Token::Str | Token::Number => Some(Ok(())),
            Token::BeginObject => {
                let mut t = self.scan();
                if t == Token::EndObject {
                    return Some(Ok(()));
                }
                loop {
                    if t != Token::Str {
                        return Some(Err(self.message(Token::Str, "object key")));
                    }
                    if self.scan() != Token::NameSeparator {
                        return Some(Err(self.message(Token::NameSeparator, "object separator")));
                    }
                    let v = self.scan();
                    if let Err(e) = self.value(v, depth + 1)? {
                        return Some(Err(e));
                    }
                    match self.scan() {
                        Token::ValueSeparator => t = self.scan(),
                        Token::EndObject => return Some(Ok(())),
                        _ => return Some(Err(self.message(Token::EndObject, "object"))),
                    }
                }
            }
            Token::BeginArray => {
                let mut t = self.scan();
                if t == Token::EndArray {
                    return Some(Ok(()));
                }
                loop {
                    if let Err(e) = self.value(t, depth + 1)? {
                        return Some(Err(e));
                    }
                    match self.scan() {
                        Token::ValueSeparator => t = self.scan(),
                        Token::EndArray => return Some(Ok(())),
                        _ => return Some(Err(self.message(Token::EndArray, "array"))),
                    }
                }
            }
            Token::ParseError => Some(Err(self.message(Token::Uninitialized, "value"))),
            _ => Some(Err(self.message(Token::LiteralOrValue, "value"))),
        }
    }
}

/// `j.at(key)`.
pub(super) fn at<'a>(j: &'a Value, key: &str) -> Result<&'a Value, String> {
    match j {
        Value::Object(m) => m
            .get(key)
            .ok_or_else(|| format!("[json.exception.out_of_range.403] key '{key}' not found")),
        other => Err(format!(
            "[json.exception.type_error.304] cannot use at() with {}",
            type_name(other)
        )),
    }
}

fn must_be(what: &str, v: &Value) -> String {
    format!(
        "[json.exception.type_error.302] type must be {what}, but is {}",
        type_name(v)
    )
}

/// A number as nlohmann converts it to an integer type: a boolean is 0 or 1, a float is
/// truncated.
fn number(v: &Value) -> Result<i64, String> {
    match v {
        Value::Bool(b) => Ok(i64::from(*b)),
        Value::Number(n) => Ok(n
            .as_i64()
            .or_else(|| n.as_u64().map(|u| u as i64))
            .unwrap_or_else(|| n.as_f64().unwrap_or(0.0) as i64)),
        other => Err(must_be("number", other)),
    }
}

/// `get<uint16_t>()`: C++'s conversion keeps the low 16 bits.
pub(super) fn get_u16(v: &Value) -> Result<u16, String> {
    number(v).map(|n| n as u16)
}

/// `get<int>()`.
pub(super) fn get_int(v: &Value) -> Result<i32, String> {
    number(v).map(|n| n as i32)
}

/// `get<bool>()`.
pub(super) fn get_bool(v: &Value) -> Result<bool, String> {
    v.as_bool().ok_or_else(|| must_be("boolean", v))
}

/// `get<std::string>()`.
pub(super) fn get_str(v: &Value) -> Result<&str, String> {
    v.as_str().ok_or_else(|| must_be("string", v))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// Texts recorded from BehaviorTree.CPP 4.10.0's publisher.
    #[test]
    fn errors_read_as_nlohmann_words_them() {
        assert_eq!(
            parse("not json").unwrap_err(),
            "[json.exception.parse_error.101] parse error at line 1, column 2: syntax error \
             while parsing value - invalid literal; last read: 'no'"
        );
        let j = parse(r#"{"uid":"x","position":0}"#).unwrap();
        assert_eq!(
            get_u16(at(&j, "uid").unwrap()).unwrap_err(),
            "[json.exception.type_error.302] type must be number, but is string"
        );
        assert_eq!(
            at(&j, "desired_status").unwrap_err(),
            "[json.exception.out_of_range.403] key 'desired_status' not found"
        );
    }

    proptest::proptest! {
        /// Every text that is JSON parses to what serde_json gives; a bad first literal is
        /// always worded as nlohmann's lexer words it, with what it read from the start and
        /// a column inside the text (or just past it).
        #[test]
        fn parse_agrees_with_serde_and_words_bad_literals(word in "[a-z]{1,6}", pad in " {0,3}") {
            let text = format!("{pad}{word}");
            match serde_json::from_str::<Value>(&text) {
                Ok(v) => proptest::prop_assert_eq!(parse(&text).unwrap(), v),
                Err(_) => {
                    let e = parse(&text).unwrap_err();
                    proptest::prop_assert!(e.contains("invalid literal; last read: '"), "{}", e);
                    proptest::prop_assert!(e.contains(&format!("last read: '{pad}")), "{}", e);
                    let col: usize = e
                        .split("column ")
                        .nth(1)
                        .and_then(|r| r.split(':').next())
                        .and_then(|c| c.parse().ok())
                        .unwrap();
                    // The end of the input is read as a character too.
                    proptest::prop_assert!(col > pad.len() && col <= text.len() + 1, "{}", e);
                }
            }
        }
    }
}
