//! Values held by blackboard entries and scripts, with BehaviorTree.CPP's conversions.

use std::fmt::Write as _;

/// A dynamically typed value. Booleans are stored as integers 0/1, as BehaviorTree.CPP does.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// A signed integer (any width).
    Int(i64),
    /// A double.
    Double(f64),
    /// A string.
    Str(String),
}

/// The declared type of a port or of a blackboard entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PortType {
    /// Any type; an entry of this type is not fixed yet and takes the type of what is stored.
    /// (`BT::AnyTypeAllowed`.)
    Any,
    /// `BT::Any`: BehaviorTree.CPP's other "any" type, which it gives the `entry` port of
    /// `WasEntryUpdated`, `SkipUnlessUpdated` and `WaitValueUpdate`. It behaves as
    /// [`PortType::Any`]; only its name in TreeNodesModel exports differs.
    AnyValue,
    /// `bool`.
    Bool,
    /// 32-bit signed integer.
    Int,
    /// 64-bit signed integer.
    Int64,
    /// Unsigned integer.
    UInt,
    /// `double`.
    Double,
    /// `std::string`.
    String,
    /// A node status name.
    Status,
}

impl PortType {
    /// The name used in TreeNodesModel exports.
    pub fn name(self) -> &'static str {
        match self {
            PortType::Any => "BT::AnyTypeAllowed",
            PortType::AnyValue => "BT::Any",
            PortType::Bool => "bool",
            PortType::Int => "int",
            PortType::Int64 => "long",
            PortType::UInt => "unsigned int",
            PortType::Double => "double",
            PortType::String => "std::string",
            PortType::Status => "BT::NodeStatus",
        }
    }

    /// Whether values of this type are numbers.
    pub fn is_numeric(self) -> bool {
        matches!(
            self,
            PortType::Bool | PortType::Int | PortType::Int64 | PortType::UInt | PortType::Double
        )
    }
}

impl Value {
    /// Whether this is a number.
    pub fn is_number(&self) -> bool {
        !matches!(self, Value::Str(_))
    }

    /// The value as a double, if it is a number.
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            Value::Int(i) => Some(*i as f64),
            Value::Double(d) => Some(*d),
            Value::Str(_) => None,
        }
    }

    /// The value as a string, the way BehaviorTree.CPP casts it (`std::to_string` for doubles).
    pub fn to_text(&self) -> String {
        match self {
            Value::Int(i) => i.to_string(),
            Value::Double(d) => format!("{d:.6}"),
            Value::Str(s) => s.clone(),
        }
    }

    /// Converts to `ty`, as an assignment into an entry of that type does.
    pub fn convert_to(&self, ty: PortType) -> Result<Value, String> {
        match (ty, self) {
            (PortType::Any | PortType::AnyValue, v) => Ok(v.clone()),
            (PortType::String, v) => Ok(Value::Str(v.to_text())),
            (_, Value::Str(s)) => parse_as(ty, s),
            (PortType::Double, v) => Ok(Value::Double(v.as_f64().unwrap_or(0.0))),
            (PortType::Bool, Value::Int(i)) if *i == 0 || *i == 1 => Ok(Value::Int(*i)),
            (PortType::Bool, Value::Double(d)) if *d == 0.0 || *d == 1.0 => {
                Ok(Value::Int(*d as i64))
            }
            (PortType::Bool, v) => Err(format!("cannot convert {v:?} to bool")),
            (PortType::Status, v) => Err(format!("cannot convert {v:?} to a status")),
            (PortType::Int | PortType::Int64 | PortType::UInt, Value::Int(i)) => {
                check_int_range(ty, *i).map(Value::Int)
            }
            (PortType::Int | PortType::Int64 | PortType::UInt, Value::Double(d)) => {
                if d.fract() != 0.0 || !d.is_finite() {
                    return Err(format!("{d} is not an integer"));
                }
                check_int_range(ty, *d as i64).map(Value::Int)
            }
        }
    }

    /// Truthiness for `? :`: a non-empty string, or a number ≠ 0.
    pub fn truthy(&self) -> bool {
        match self {
            Value::Str(s) => !s.is_empty(),
            v => v.as_f64().is_some_and(|d| d != 0.0),
        }
    }
}

fn check_int_range(ty: PortType, i: i64) -> Result<i64, String> {
    let ok = match ty {
        PortType::Int => i32::try_from(i).is_ok(),
        PortType::UInt => i >= 0,
        _ => true,
    };
    if ok {
        Ok(i)
    } else {
        Err(format!("{i} is out of range for {}", ty.name()))
    }
}

/// Parses a leading integer like `std::from_chars`: an optional `-`, then digits; trailing text
/// is ignored, but a leading `+`, a space or no digit at all is an error.
pub fn parse_int_prefix(s: &str) -> Result<i64, String> {
    let b = s.as_bytes();
    let mut i = usize::from(b.first() == Some(&b'-'));
    let start = i;
    while i < b.len() && b[i].is_ascii_digit() {
        i += 1;
    }
    if i == start {
        return Err(format!("`{}` is not an integer", shown(s)));
    }
    s[..i]
        .parse::<i64>()
        .map_err(|_| format!("`{}` is out of range", shown(s)))
}

/// Parses a leading floating-point number like `std::from_chars`.
pub fn parse_double_prefix(s: &str) -> Result<f64, String> {
    let b = s.as_bytes();
    let mut i = usize::from(b.first() == Some(&b'-'));
    let digits_start = i;
    while i < b.len() && b[i].is_ascii_digit() {
        i += 1;
    }
    if i < b.len() && b[i] == b'.' {
        i += 1;
        while i < b.len() && b[i].is_ascii_digit() {
            i += 1;
        }
    }
    if i == digits_start || (i == digits_start + 1 && b[digits_start] == b'.') {
        let rest = &s[digits_start..];
        for (word, v) in [("inf", f64::INFINITY), ("nan", f64::NAN)] {
            if rest.to_ascii_lowercase().starts_with(word) {
                return Ok(if digits_start == 1 { -v } else { v });
            }
        }
        return Err(format!("`{}` is not a number", shown(s)));
    }
    if i < b.len() && (b[i] == b'e' || b[i] == b'E') {
        let mut j = i + 1;
        if j < b.len() && (b[j] == b'+' || b[j] == b'-') {
            j += 1;
        }
        let exp_start = j;
        while j < b.len() && b[j].is_ascii_digit() {
            j += 1;
        }
        if j > exp_start {
            i = j;
        }
    }
    s[..i]
        .parse::<f64>()
        .map_err(|_| format!("`{}` is not a number", shown(s)))
}

/// Parses a bool literal: `1 0 true false TRUE FALSE True False`.
pub fn parse_bool(s: &str) -> Result<bool, String> {
    match s {
        "1" | "true" | "TRUE" | "True" => Ok(true),
        "0" | "false" | "FALSE" | "False" => Ok(false),
        _ => Err(format!("`{}` is not a bool", shown(s))),
    }
}

/// Parses text as a value of type `ty`, with BehaviorTree.CPP's `convertFromString` rules.
pub fn parse_as(ty: PortType, s: &str) -> Result<Value, String> {
    match ty {
        PortType::Any | PortType::AnyValue | PortType::String => Ok(Value::Str(s.to_owned())),
        PortType::Bool => parse_bool(s).map(|b| Value::Int(i64::from(b))),
        PortType::Int | PortType::Int64 => {
            parse_int_prefix(s).and_then(|i| check_int_range(ty, i).map(Value::Int))
        }
        PortType::UInt => {
            if s.starts_with('-') {
                return Err(format!("`{}` is negative", shown(s)));
            }
            parse_int_prefix(s).map(Value::Int)
        }
        PortType::Double => parse_double_prefix(s).map(Value::Double),
        PortType::Status => match s {
            "IDLE" | "RUNNING" | "SUCCESS" | "FAILURE" | "SKIPPED" => Ok(Value::Str(s.to_owned())),
            _ => Err(format!("`{}` is not a node status", shown(s))),
        },
    }
}

/// A string converted to a port type as BehaviorTree.CPP's `convertFromString<T>` converts it,
/// with its error texts: integers and doubles by `std::from_chars` (a leading number, trailing
/// text ignored, no `+` or space first), `int` and `unsigned int` checked against their bounds
/// after an `int64_t` read, bools only `0`/`1`/`true`/`TRUE`/`True` and the three `false`s.
/// The script uses it for a string assigned to an entry a typed port created.
pub fn convert_from_string(ty: PortType, s: &str) -> Result<Value, String> {
    let integer = || format!("Can't convert string [{s}] to integer");
    let bound = || format!("Value out of bound when converting [{s}] to integer");
    match ty {
        PortType::Any | PortType::AnyValue | PortType::String | PortType::Status => {
            Ok(Value::Str(s.to_owned()))
        }
        PortType::Bool => match s {
            "1" | "true" | "TRUE" | "True" => Ok(Value::Int(1)),
            "0" | "false" | "FALSE" | "False" => Ok(Value::Int(0)),
            _ => Err("convertFromString(): invalid bool conversion".into()),
        },
        PortType::Int64 => parse_int_prefix(s).map(Value::Int).map_err(|_| integer()),
        PortType::Int => {
            let i = parse_int_prefix(s).map_err(|_| integer())?;
            i32::try_from(i).map_err(|_| bound())?;
            Ok(Value::Int(i))
        }
        PortType::UInt => {
            let i = parse_int_prefix(s).map_err(|_| integer())?;
            u32::try_from(i).map_err(|_| bound())?;
            Ok(Value::Int(i))
        }
        PortType::Double => parse_double_prefix(s)
            .map(Value::Double)
            .map_err(|_| format!("Can't convert string [{s}] to double")),
    }
}

/// Writes a double as nlohmann::json does: shortest round-trip digits, plain notation when the
/// decimal point falls within the first 15 digit positions (with `.0` for whole numbers),
/// otherwise `d.ddde±XX`. NaN and infinities are `null`.
pub fn json_double(out: &mut String, d: f64) {
    if !d.is_finite() {
        out.push_str("null");
        return;
    }
    if d == 0.0 {
        out.push_str(if d.is_sign_negative() { "-0.0" } else { "0.0" });
        return;
    }
    let sci = format!("{:e}", d.abs());
    let (mant, exp) = sci.split_once('e').unwrap_or((&sci, "0"));
    let exp: i32 = exp.parse().unwrap_or(0);
    let digits: String = mant.chars().filter(|c| c.is_ascii_digit()).collect();
    let k = digits.len() as i32;
    let n = exp + 1; // position of the decimal point
    if d < 0.0 {
        out.push('-');
    }
    if k <= n && n <= 15 {
        out.push_str(&digits);
        for _ in 0..(n - k) {
            out.push('0');
        }
        out.push_str(".0");
    } else if 0 < n && n <= 15 {
        out.push_str(&digits[..n as usize]);
        out.push('.');
        out.push_str(&digits[n as usize..]);
    } else if -4 < n && n <= 0 {
        out.push_str("0.");
        for _ in 0..(-n) {
            out.push('0');
        }
        out.push_str(&digits);
    } else {
        out.push_str(&digits[..1]);
        if k > 1 {
            out.push('.');
            out.push_str(&digits[1..]);
        }
        let e = n - 1;
        let _ = write!(out, "e{}{:02}", if e < 0 { '-' } else { '+' }, e.abs());
    }
}

/// Writes a JSON string literal with standard escaping.
pub fn json_string(out: &mut String, s: &str) {
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            '\u{8}' => out.push_str("\\b"),
            '\u{c}' => out.push_str("\\f"),
            c if (c as u32) < 0x20 => {
                let _ = write!(out, "\\u{:04x}", c as u32);
            }
            c => out.push(c),
        }
    }
    out.push('"');
}

/// A value as an error message shows it: cut after 80 characters, so that an error never
/// echoes a whole huge attribute.
fn shown(s: &str) -> String {
    if s.chars().count() <= 80 {
        s.to_owned()
    } else {
        let cut: String = s.chars().take(80).collect();
        format!("{cut}… ({} bytes)", s.len())
    }
}

/// The parts of a `;`-separated list as BehaviorTree.CPP 4.10's `splitString` gives them:
/// empty parts between separators are kept, one trailing `;` ends the list without adding an
/// empty part, and the empty string has no parts (`"a;;b;"` is `a`, ``, `b`).
///
/// ```
/// let parts: Vec<&str> = bt_core::value::split_list("a;;b;").collect();
/// assert_eq!(parts, ["a", "", "b"]);
/// assert_eq!(bt_core::value::split_list("").count(), 0);
/// assert_eq!(bt_core::value::split_list(";").collect::<Vec<_>>(), [""]);
/// ```
pub fn split_list(s: &str) -> impl Iterator<Item = &str> {
    let body = s.strip_suffix(';').unwrap_or(s);
    // "" has no parts, but ";" has one empty part.
    let parts = if s.is_empty() {
        None
    } else {
        Some(body.split(';'))
    };
    parts.into_iter().flatten()
}

#[cfg(test)]
mod tests {
    use super::*;

    proptest::proptest! {
        /// Splitting inverts joining with `;`, whether or not the list ends with one `;`
        /// (BT.CPP's splitString): empty parts inside are kept, and a last part must be
        /// non-empty for the list to say where it ends.
        #[test]
        fn split_list_inverts_join(
            mut parts in proptest::collection::vec("[a-z0-9 ]{0,3}", 1..6),
            last in "[a-z0-9]{1,3}",
            trailing in proptest::bool::ANY,
        ) {
            parts.push(last);
            let mut joined = parts.join(";");
            if trailing {
                joined.push(';');
            }
            let back: Vec<&str> = split_list(&joined).collect();
            proptest::prop_assert_eq!(back, parts.iter().map(String::as_str).collect::<Vec<_>>());
        }
    }

    fn j(d: f64) -> String {
        let mut s = String::new();
        json_double(&mut s, d);
        s
    }

    #[test]
    fn doubles_are_written_like_nlohmann_json() {
        let cases = [
            (2.0, "2.0"),
            (150.0, "150.0"),
            (0.1 + 0.2, "0.30000000000000004"),
            (1e14, "100000000000000.0"),
            (1e15, "1e+15"),
            (1e20, "1e+20"),
            (1.5e-7, "1.5e-07"),
            (1e-5, "1e-05"),
            (0.0001, "0.0001"),
            (-0.0, "-0.0"),
            (1.0 / 3.0, "0.3333333333333333"),
            (-5.0, "-5.0"),
            (4.5, "4.5"),
            (f64::NAN, "null"),
        ];
        for (d, want) in cases {
            assert_eq!(j(d), want, "{d}");
        }
    }

    #[test]
    fn integer_literals_are_lenient_like_from_chars() {
        assert_eq!(parse_int_prefix("3x"), Ok(3));
        assert_eq!(parse_int_prefix("0x5"), Ok(0));
        assert_eq!(parse_int_prefix("-7"), Ok(-7));
        assert!(parse_int_prefix("+3").is_err());
        assert!(parse_int_prefix(" 3").is_err());
        assert!(parse_int_prefix("").is_err());
    }
}
