//! The scripting language of BehaviorTree.CPP 4: compiled once when the tree loads, evaluated
//! against a blackboard at tick time.
//!
//! Precedence, loosest to tightest: assignment (`:=` `=` `+=` `-=` `*=` `/=`, right-assoc),
//! `? :`, `||`, `&&`, comparisons (chained: `1 < 2 < 3`), `|` `^`, `&`, `+` `-` `..`, `*` `/`,
//! unary `-` `~` `!`. Integer literals are 64-bit integers; real literals and `true`/`false`
//! are doubles; arithmetic yields doubles; `&&`/`||` evaluate both sides.

use crate::blackboard::{BbId, Blackboards};
use crate::value::{PortType, Value};

/// A script error, at parse time or at evaluation time.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct ScriptError(pub String);

fn err<T>(msg: impl Into<String>) -> Result<T, ScriptError> {
    Err(ScriptError(msg.into()))
}

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Int(i64),
    Real(f64),
    Str(String),
    Name(String),
    Op(&'static str),
    End,
}

const OPS: [&str; 30] = [
    ":=", "+=", "-=", "*=", "/=", "==", "!=", "<=", ">=", "&&", "||", "..", "=", "<", ">", "+",
    "-", "*", "/", "&", "|", "^", "~", "!", "?", ":", "(", ")", ";", ",",
];

fn lex(src: &str) -> Result<Vec<(usize, Tok)>, ScriptError> {
    let b = src.as_bytes();
    let mut i = 0;
    let mut out = Vec::new();
    while i < b.len() {
        let c = b[i];
        if c.is_ascii_whitespace() {
            i += 1;
            continue;
        }
        let start = i;
        if c.is_ascii_digit() || (c == b'.' && b.get(i + 1).is_some_and(u8::is_ascii_digit)) {
            if c == b'0' && matches!(b.get(i + 1), Some(b'x' | b'X')) {
                i += 2;
                let hs = i;
                while i < b.len() && b[i].is_ascii_hexdigit() {
                    i += 1;
                }
                let v = i64::from_str_radix(&src[hs..i], 16)
                    .map_err(|_| ScriptError(format!("bad hex literal at position {start}")))?;
                out.push((start, Tok::Int(v)));
                continue;
            }
            while i < b.len() && b[i].is_ascii_digit() {
                i += 1;
            }
            let mut real = false;
            if i < b.len() && b[i] == b'.' && b.get(i + 1) != Some(&b'.') {
                real = true;
                i += 1;
                while i < b.len() && b[i].is_ascii_digit() {
                    i += 1;
                }
            }
            if i < b.len() && (b[i] == b'e' || b[i] == b'E') {
                let mut j = i + 1;
                if j < b.len() && (b[j] == b'+' || b[j] == b'-') {
                    j += 1;
                }
                if j < b.len() && b[j].is_ascii_digit() {
                    real = true;
                    i = j;
                    while i < b.len() && b[i].is_ascii_digit() {
                        i += 1;
                    }
                }
            }
            let text = &src[start..i];
            let tok =
                if real {
                    Tok::Real(text.parse().map_err(|_| {
                        ScriptError(format!("bad number `{text}` at position {start}"))
                    })?)
                } else {
                    match text.parse::<i64>() {
                        Ok(v) => Tok::Int(v),
                        Err(_) => Tok::Real(text.parse().unwrap_or(f64::INFINITY)),
                    }
                };
            out.push((start, tok));
            continue;
        }
        // Only single-quoted strings exist in BehaviorTree.CPP's scripts.
        if c == b'"' {
            return err(format!("Invalid token '\"' at position {start}"));
        }
        if c == b'\'' {
            let q = c;
            i += 1;
            let s0 = i;
            while i < b.len() && b[i] != q {
                i += 1;
            }
            if i >= b.len() {
                return err(format!(
                    "Parse error at position {start}: unterminated string"
                ));
            }
            out.push((start, Tok::Str(src[s0..i].to_owned())));
            i += 1;
            continue;
        }
        if c.is_ascii_alphabetic() || c == b'_' || c == b'@' {
            i += 1;
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_') {
                i += 1;
            }
            out.push((start, Tok::Name(src[start..i].to_owned())));
            continue;
        }
        match OPS.iter().find(|op| src[i..].starts_with(**op)) {
            Some(op) => {
                out.push((start, Tok::Op(op)));
                i += op.len();
            }
            None => {
                return err(format!(
                    "Parse error at position {start}: unexpected character '{}'",
                    src[i..].chars().next().unwrap_or('?')
                ));
            }
        }
    }
    out.push((src.len(), Tok::End));
    Ok(out)
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Bin {
    Add,
    Sub,
    Mul,
    Div,
    Concat,
    BitAnd,
    BitOr,
    BitXor,
    And,
    Or,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Cmp {
    Eq,
    Ne,
    Lt,
    Gt,
    Le,
    Ge,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Assign {
    Create,
    Existing,
    Add,
    Sub,
    Mul,
    Div,
}

#[derive(Debug, Clone, PartialEq)]
enum Expr {
    Lit(Value),
    Name(String),
    Neg(Box<Expr>),
    Not(Box<Expr>),
    Complement(Box<Expr>),
    Bin(Bin, Box<Expr>, Box<Expr>),
    Cmp(Vec<Cmp>, Vec<Expr>),
    If(Box<Expr>, Box<Expr>, Box<Expr>),
    Assign(Assign, String, Box<Expr>),
}

/// Deepest expression nesting a script may have by default (parentheses, chained unary
/// operators or assignments, operands of an operator chain): far beyond any script written by
/// hand, and far below what the parser, the evaluator and the drop of an expression can recurse
/// through on a 2 MiB thread stack. Deeper scripts are a load error, not a stack overflow.
pub const MAX_SCRIPT_DEPTH: usize = 64;

struct Parser {
    toks: Vec<(usize, Tok)>,
    pos: usize,
    /// Open recursive calls (parentheses, unary chains, assignment right sides, branches).
    nest: usize,
    /// Depth of the expression the last parse function returned.
    depth: usize,
    limit: usize,
}

impl Parser {
    /// Enters one level of recursion, refused past the limit.
    fn enter(&mut self) -> Result<(), ScriptError> {
        self.nest += 1;
        if self.nest > self.limit {
            return self.too_deep();
        }
        Ok(())
    }
    /// The depth of a node over operands of depth `d`, refused past the limit.
    fn over(&mut self, d: usize) -> Result<(), ScriptError> {
        self.depth = d + 1;
        if self.depth > self.limit {
            return self.too_deep();
        }
        Ok(())
    }
    fn too_deep<T>(&self) -> Result<T, ScriptError> {
        err(format!(
            "Parse error at position {}: the script nests deeper than {} levels",
            self.at(),
            self.limit
        ))
    }
    fn peek(&self) -> &Tok {
        &self.toks[self.pos].1
    }
    fn at(&self) -> usize {
        self.toks[self.pos].0
    }
    fn eat(&mut self, op: &str) -> bool {
        if matches!(self.peek(), Tok::Op(o) if *o == op) {
            self.pos += 1;
            true
        } else {
            false
        }
    }
    fn got(&self) -> String {
        match self.peek() {
            Tok::End => String::new(),
            Tok::Op(o) => (*o).to_owned(),
            Tok::Name(n) => n.clone(),
            Tok::Str(s) => format!("'{s}'"),
            Tok::Int(i) => i.to_string(),
            Tok::Real(r) => r.to_string(),
        }
    }
    fn expect(&mut self, op: &str) -> Result<(), ScriptError> {
        if self.eat(op) {
            Ok(())
        } else {
            err(format!(
                "Parse error at position {}: expected '{op}' (got '{}')",
                self.at(),
                self.got()
            ))
        }
    }

    fn assignment(&mut self) -> Result<Expr, ScriptError> {
        let lhs = self.ternary()?;
        let op = match self.peek() {
            Tok::Op(":=") => Assign::Create,
            Tok::Op("=") => Assign::Existing,
            Tok::Op("+=") => Assign::Add,
            Tok::Op("-=") => Assign::Sub,
            Tok::Op("*=") => Assign::Mul,
            Tok::Op("/=") => Assign::Div,
            _ => return Ok(lhs),
        };
        let at = self.at();
        self.pos += 1;
        let Expr::Name(name) = lhs else {
            return err(format!(
                "Parse error at position {at}: the left side of an assignment must be a name"
            ));
        };
        self.enter()?;
        let rhs = self.assignment()?;
        self.nest -= 1;
        self.over(self.depth)?;
        Ok(Expr::Assign(op, name, Box::new(rhs)))
    }

    fn ternary(&mut self) -> Result<Expr, ScriptError> {
        let cond = self.logic_or()?;
        if self.eat("?") {
            let dc = self.depth;
            self.enter()?;
            let a = self.assignment()?;
            let da = self.depth;
            self.expect(":")?;
            let b = self.ternary()?;
            self.nest -= 1;
            self.over(dc.max(da).max(self.depth))?;
            return Ok(Expr::If(Box::new(cond), Box::new(a), Box::new(b)));
        }
        Ok(cond)
    }

    fn logic_or(&mut self) -> Result<Expr, ScriptError> {
        let mut l = self.logic_and()?;
        let mut dl = self.depth;
        while self.eat("||") {
            let r = self.logic_and()?;
            self.over(dl.max(self.depth))?;
            dl = self.depth;
            l = Expr::Bin(Bin::Or, Box::new(l), Box::new(r));
        }
        self.depth = dl;
        Ok(l)
    }

    fn logic_and(&mut self) -> Result<Expr, ScriptError> {
        let mut l = self.comparison()?;
        let mut dl = self.depth;
        while self.eat("&&") {
            let r = self.comparison()?;
            self.over(dl.max(self.depth))?;
            dl = self.depth;
            l = Expr::Bin(Bin::And, Box::new(l), Box::new(r));
        }
        self.depth = dl;
        Ok(l)
    }

    fn comparison(&mut self) -> Result<Expr, ScriptError> {
        let first = self.bit_or()?;
        let mut d = self.depth;
        let mut ops = Vec::new();
        let mut operands = vec![first];
        loop {
            let op = match self.peek() {
                Tok::Op("==") => Cmp::Eq,
                Tok::Op("!=") => Cmp::Ne,
                Tok::Op("<") => Cmp::Lt,
                Tok::Op(">") => Cmp::Gt,
                Tok::Op("<=") => Cmp::Le,
                Tok::Op(">=") => Cmp::Ge,
                _ => break,
            };
            self.pos += 1;
            ops.push(op);
            operands.push(self.bit_or()?);
            d = d.max(self.depth);
        }
        if ops.is_empty() {
            Ok(operands.pop().unwrap_or(Expr::Lit(Value::Int(0))))
        } else {
            self.over(d)?;
            Ok(Expr::Cmp(ops, operands))
        }
    }

    fn bit_or(&mut self) -> Result<Expr, ScriptError> {
        let mut l = self.bit_and()?;
        let mut dl = self.depth;
        loop {
            let op = if self.eat("|") {
                Bin::BitOr
            } else if self.eat("^") {
                Bin::BitXor
            } else {
                self.depth = dl;
                return Ok(l);
            };
            let r = self.bit_and()?;
            self.over(dl.max(self.depth))?;
            dl = self.depth;
            l = Expr::Bin(op, Box::new(l), Box::new(r));
        }
    }

    fn bit_and(&mut self) -> Result<Expr, ScriptError> {
        let mut l = self.sum()?;
        let mut dl = self.depth;
        while self.eat("&") {
            let r = self.sum()?;
            self.over(dl.max(self.depth))?;
            dl = self.depth;
            l = Expr::Bin(Bin::BitAnd, Box::new(l), Box::new(r));
        }
        self.depth = dl;
        Ok(l)
    }

    fn sum(&mut self) -> Result<Expr, ScriptError> {
        let mut l = self.product()?;
        let mut dl = self.depth;
        loop {
            let op = if self.eat("+") {
                Bin::Add
            } else if self.eat("-") {
                Bin::Sub
            } else if self.eat("..") {
                Bin::Concat
            } else {
                self.depth = dl;
                return Ok(l);
            };
            let r = self.product()?;
            self.over(dl.max(self.depth))?;
            dl = self.depth;
            l = Expr::Bin(op, Box::new(l), Box::new(r));
        }
    }

    fn product(&mut self) -> Result<Expr, ScriptError> {
        let mut l = self.unary()?;
        let mut dl = self.depth;
        loop {
            let op = if self.eat("*") {
                Bin::Mul
            } else if self.eat("/") {
                Bin::Div
            } else {
                self.depth = dl;
                return Ok(l);
            };
            let r = self.unary()?;
            self.over(dl.max(self.depth))?;
            dl = self.depth;
            l = Expr::Bin(op, Box::new(l), Box::new(r));
        }
    }

    fn unary(&mut self) -> Result<Expr, ScriptError> {
        let wrap: fn(Box<Expr>) -> Expr = if self.eat("-") {
            Expr::Neg
        } else if self.eat("!") {
            Expr::Not
        } else if self.eat("~") {
            Expr::Complement
        } else {
            return self.atom();
        };
        self.enter()?;
        let inner = self.unary()?;
        self.nest -= 1;
        self.over(self.depth)?;
        Ok(wrap(Box::new(inner)))
    }

    fn atom(&mut self) -> Result<Expr, ScriptError> {
        let at = self.at();
        let tok = self.peek().clone();
        self.pos += 1;
        self.depth = 1;
        Ok(match tok {
            Tok::Int(i) => Expr::Lit(Value::Int(i)),
            Tok::Real(r) => Expr::Lit(Value::Double(r)),
            Tok::Str(s) => Expr::Lit(Value::Str(s)),
            Tok::Name(n) if n == "true" => Expr::Lit(Value::Double(1.0)),
            Tok::Name(n) if n == "false" => Expr::Lit(Value::Double(0.0)),
            Tok::Name(n) => Expr::Name(n),
            Tok::Op("(") => {
                self.enter()?;
                let e = self.assignment()?;
                self.nest -= 1;
                self.expect(")")?;
                e
            }
            _ => {
                self.pos -= 1;
                return err(format!(
                    "Parse error at position {at}: expected operand (got '{}')",
                    self.got()
                ));
            }
        })
    }
}

/// A compiled script: a list of expressions separated by `;`.
#[derive(Debug, Clone, PartialEq)]
pub struct Script {
    source: String,
    exprs: Vec<Expr>,
}

/// Named values visible to scripts besides the blackboard (for example node statuses).
pub type Enums = [(&'static str, i64)];

impl Script {
    /// Compiles `source`. An empty script is valid and evaluates to nothing. A script nested
    /// deeper than [`MAX_SCRIPT_DEPTH`] is an error.
    pub fn parse(source: &str) -> Result<Self, ScriptError> {
        Self::parse_with_depth(source, MAX_SCRIPT_DEPTH)
    }

    /// [`parse`](Self::parse) with another nesting limit (see [`crate::xml::Limits`]).
    ///
    /// ```
    /// use bt_core::script::Script;
    /// assert!(Script::parse_with_depth("a := ((1))", 8).is_ok());
    /// assert!(Script::parse_with_depth("a := ((((((((1))))))))", 8).is_err());
    /// ```
    pub fn parse_with_depth(source: &str, max_depth: usize) -> Result<Self, ScriptError> {
        let toks = lex(source)?;
        let mut p = Parser {
            toks,
            pos: 0,
            nest: 0,
            depth: 0,
            limit: max_depth,
        };
        let mut exprs = Vec::new();
        loop {
            while p.eat(";") {}
            if *p.peek() == Tok::End {
                break;
            }
            exprs.push(p.assignment()?);
            if *p.peek() != Tok::End && !p.eat(";") {
                return err(format!(
                    "Parse error at position {}: expected ';' or end of script (got '{}')",
                    p.at(),
                    p.got()
                ));
            }
        }
        Ok(Self {
            source: source.to_owned(),
            exprs,
        })
    }

    /// The source text.
    pub fn source(&self) -> &str {
        &self.source
    }

    /// Runs the script on blackboard `bb`; returns the value of the last expression.
    pub fn eval(&self, bbs: &mut Blackboards, bb: BbId) -> Result<Option<Value>, ScriptError> {
        let mut last = None;
        let mut env = Env { bbs, bb };
        for e in &self.exprs {
            last = env.eval(e)?;
        }
        Ok(last)
    }

    /// Runs the script and reads the result as a condition, as BehaviorTree.CPP 4.10 casts it
    /// to bool: `0`/`1` (or `0.0`/`1.0`), or a string that parses as a bool; any other number
    /// is an error ("Implicit casting to bool is not allowed").
    pub fn eval_bool(&self, bbs: &mut Blackboards, bb: BbId) -> Result<bool, ScriptError> {
        match self.eval(bbs, bb)? {
            None => err("the script returned no value"),
            // BehaviorTree.CPP's `Any::cast<bool>`: a number is a bool only if it is 0 or 1.
            Some(Value::Int(i @ (0 | 1))) => Ok(i == 1),
            Some(Value::Double(d)) if d == 0.0 || d == 1.0 => Ok(d == 1.0),
            Some(Value::Int(_) | Value::Double(_)) => {
                err("Implicit casting to bool is not allowed")
            }
            Some(Value::Str(s)) => crate::value::parse_bool(&s).map_err(ScriptError),
        }
    }
}

struct Env<'a> {
    bbs: &'a mut Blackboards,
    bb: BbId,
}

const EPS: f64 = f32::EPSILON as f64;

fn string_to_double(s: &str) -> Result<f64, ScriptError> {
    match s {
        "true" => Ok(1.0),
        "false" => Ok(0.0),
        _ => s
            .trim()
            .parse::<f64>()
            .map_err(|_| ScriptError(format!("cannot convert '{s}' to a number"))),
    }
}

/// A number as the double BehaviorTree.CPP computes with (`Any::cast<double>`): an integer
/// beyond 2^53 − 1 in magnitude has no exact double, and is an error rather than a rounded
/// value.
fn to_double(v: &Value) -> Result<f64, ScriptError> {
    const MAX_EXACT: u64 = (1 << f64::MANTISSA_DIGITS) - 1;
    match v {
        Value::Int(i) if i.unsigned_abs() > MAX_EXACT => err(format!(
            "Loss of precision when converting a large integer number to floating point:{i}"
        )),
        Value::Int(i) => Ok(*i as f64),
        Value::Double(d) => Ok(*d),
        Value::Str(s) => string_to_double(s),
    }
}

fn as_bool(v: &Value) -> Result<bool, ScriptError> {
    match v {
        Value::Int(0) => Ok(false),
        Value::Int(1) => Ok(true),
        Value::Double(d) if *d == 0.0 => Ok(false),
        Value::Double(d) if *d == 1.0 => Ok(true),
        _ => err("Logic operators are not allowed if one of the operands is not castable to bool"),
    }
}

fn as_i64(v: &Value) -> Result<i64, ScriptError> {
    match v {
        Value::Int(i) => Ok(*i),
        Value::Double(d) if d.fract() == 0.0 && d.abs() < 9.2e18 => Ok(*d as i64),
        _ => err("Binary operators are not allowed if one of the operands is not an integer"),
    }
}

fn cmp_values<T: PartialOrd>(l: T, r: T, op: Cmp, same: bool) -> bool {
    match op {
        Cmp::Eq => same,
        Cmp::Ne => !same,
        Cmp::Lt => l < r,
        Cmp::Gt => l > r,
        Cmp::Le => l <= r,
        Cmp::Ge => l >= r,
    }
}

impl Env<'_> {
    fn eval(&mut self, e: &Expr) -> Result<Option<Value>, ScriptError> {
        Ok(match e {
            Expr::Lit(v) => Some(v.clone()),
            Expr::Name(n) => match self.bbs.get(self.bb, n) {
                Some(entry) => entry.value.clone(),
                None => return err(format!("Variable not found: {n}")),
            },
            Expr::Neg(x) | Expr::Not(x) | Expr::Complement(x) => {
                let v = self.eval(x)?;
                let d = match &v {
                    Some(Value::Str(_)) => return err("Invalid operator for std::string"),
                    Some(v) => to_double(v)?,
                    None => return err("ExprUnaryArithmetic: undefined"),
                };
                Some(Value::Double(match e {
                    Expr::Neg(_) => -d,
                    Expr::Not(_) => f64::from(u8::from(d == 0.0)),
                    _ => {
                        if d.abs() > 9.2e18 {
                            return err("Number out of range for bitwise operation");
                        }
                        !(d as i64) as f64
                    }
                }))
            }
            Expr::Bin(op, l, r) => {
                let lv = self.eval(l)?;
                let rv = self.eval(r)?;
                let name = bin_name(*op);
                let Some(lv) = lv else {
                    return err(format!(
                        "The left operand of the operator [{name}] is not initialized"
                    ));
                };
                let Some(rv) = rv else {
                    return err(format!(
                        "The right operand of the operator [{name}] is not initialized"
                    ));
                };
                Some(self.binary(*op, &lv, &rv)?)
            }
            Expr::Cmp(ops, operands) => {
                let mut lhs = self.eval(&operands[0])?;
                for (i, op) in ops.iter().enumerate() {
                    let rhs = self.eval(&operands[i + 1])?;
                    let (Some(l), Some(r)) = (&lhs, &rhs) else {
                        return err("an operand of a comparison is not initialized");
                    };
                    let ok = match (l, r) {
                        (Value::Str(a), Value::Str(b)) => cmp_values(a, b, *op, a == b),
                        (a, b) => {
                            let (x, y) = (to_double(a)?, to_double(b)?);
                            cmp_values(x, y, *op, (x - y).abs() <= EPS)
                        }
                    };
                    if !ok {
                        return Ok(Some(Value::Double(0.0)));
                    }
                    lhs = rhs;
                }
                Some(Value::Double(1.0))
            }
            Expr::If(c, a, b) => {
                let v = self.eval(c)?;
                if v.as_ref().is_some_and(Value::truthy) {
                    self.eval(a)?
                } else {
                    self.eval(b)?
                }
            }
            Expr::Assign(op, key, rhs) => self.assign(*op, key, rhs)?,
        })
    }

    fn binary(&self, op: Bin, l: &Value, r: &Value) -> Result<Value, ScriptError> {
        if l.is_number() && r.is_number() {
            let (x, y) = (to_double(l)?, to_double(r)?);
            return Ok(Value::Double(match op {
                Bin::Add => x + y,
                Bin::Sub => x - y,
                Bin::Mul => x * y,
                Bin::Div => x / y,
                Bin::BitAnd => (as_i64(l)? & as_i64(r)?) as f64,
                Bin::BitOr => (as_i64(l)? | as_i64(r)?) as f64,
                Bin::BitXor => (as_i64(l)? ^ as_i64(r)?) as f64,
                Bin::And => {
                    let (a, b) = (as_bool(l)?, as_bool(r)?);
                    f64::from(u8::from(a && b))
                }
                Bin::Or => {
                    let (a, b) = (as_bool(l)?, as_bool(r)?);
                    f64::from(u8::from(a || b))
                }
                Bin::Concat => return err("Operation not permitted: '..' between two numbers"),
            }));
        }
        match (op, l, r) {
            (Bin::Add, Value::Str(a), Value::Str(b))
            | (Bin::Concat, Value::Str(a), Value::Str(b)) => {
                self.bbs
                    .check_string_len(a.len() + b.len())
                    .map_err(ScriptError)?;
                Ok(Value::Str(format!("{a}{b}")))
            }
            (Bin::Concat, a, b) => {
                let (a, b) = (a.to_text(), b.to_text());
                self.bbs
                    .check_string_len(a.len() + b.len())
                    .map_err(ScriptError)?;
                Ok(Value::Str(format!("{a}{b}")))
            }
            _ => err("Operation not permitted"),
        }
    }

    fn assign(&mut self, op: Assign, key: &str, rhs: &Expr) -> Result<Option<Value>, ScriptError> {
        if self.bbs.get(self.bb, key).is_none() {
            if op == Assign::Create {
                self.bbs
                    .create(self.bb, key, PortType::Any)
                    .map_err(ScriptError)?;
            } else {
                return err(format!(
                    "The blackboard entry [{key}] doesn't exist, yet. If you want to create a \
                     new one, use the operator [:=] instead of [=]"
                ));
            }
        }
        let value = self.eval(rhs)?;
        let Some(value) = value else {
            return err(format!(
                "The right operand of the operator [{}] is not initialized",
                assign_name(op)
            ));
        };
        let limit = self.bbs.max_string_bytes();
        let entry = self
            .bbs
            .get_mut(self.bb, key)
            .ok_or_else(|| ScriptError(format!("entry [{key}] vanished")))?;
        let prefix = || format!("Error assigning a value to entry [{key}]. ");
        let new_value = match op {
            Assign::Create | Assign::Existing => {
                match (&entry.value, entry.ty) {
                    // An empty entry takes a number as it is, whatever its declared type; a
                    // string goes through the converter of the type a port gave the entry,
                    // as BehaviorTree.CPP's assignment does (`n := 'text'` into an `int`
                    // entry is its "Can't convert string [text] to integer").
                    (None, ty) => match &value {
                        Value::Str(s) => {
                            crate::value::convert_from_string(ty, s).map_err(ScriptError)?
                        }
                        _ => value,
                    },
                    (Some(cur), _) => {
                        copy_into(&value, cur, entry.ty).map_err(|m| ScriptError(prefix() + &m))?
                    }
                }
            }
            _ => {
                let Some(cur) = entry.value.clone() else {
                    return err(format!(
                        "The left operand of the operator [{}] is not initialized",
                        assign_name(op)
                    ));
                };
                let tmp = match (&cur, &value) {
                    (c, v) if v.is_number() => {
                        if !c.is_number() {
                            return err(
                                "This Assignment operator can't be used with a non-numeric type",
                            );
                        }
                        let (x, y) = (c.as_f64().unwrap_or(0.0), v.as_f64().unwrap_or(0.0));
                        Value::Double(match op {
                            Assign::Add => x + y,
                            Assign::Sub => x - y,
                            Assign::Mul => x * y,
                            _ => x / y,
                        })
                    }
                    (c, Value::Str(s)) if op == Assign::Add => {
                        let c = c.to_text();
                        if c.len() + s.len() > limit {
                            return err(format!(
                                "a string of {} bytes is over the limit of {limit} (Blackboards::set_max_string_bytes)",
                                c.len() + s.len()
                            ));
                        }
                        Value::Str(format!("{c}{s}"))
                    }
                    _ => return err("Operator not supported for strings"),
                };
                copy_into(&tmp, &cur, entry.ty).map_err(|m| ScriptError(prefix() + &m))?
            }
        };
        entry.value = Some(new_value.clone());
        entry.sequence += 1;
        Ok(Some(new_value))
    }
}

/// Converts `value` into the type of the entry's current value `cur` (declared type `ty`).
fn copy_into(value: &Value, cur: &Value, ty: PortType) -> Result<Value, String> {
    if ty != PortType::Any {
        return value.convert_to(ty);
    }
    match (cur, value) {
        (Value::Int(_), Value::Int(_))
        | (Value::Double(_), Value::Double(_))
        | (Value::Str(_), Value::Str(_)) => Ok(value.clone()),
        (Value::Int(_), Value::Double(_)) => value.convert_to(PortType::Int64),
        (Value::Double(_), Value::Int(i)) => Ok(Value::Double(*i as f64)),
        (Value::Int(_) | Value::Double(_), Value::Str(s)) => {
            string_to_double(s).map(Value::Double).map_err(|e| e.0)
        }
        (Value::Str(_), v) => Ok(Value::Str(v.to_text())),
    }
}

fn bin_name(op: Bin) -> &'static str {
    match op {
        Bin::Add => "+",
        Bin::Sub => "-",
        Bin::Mul => "*",
        Bin::Div => "/",
        Bin::Concat => "..",
        Bin::BitAnd => "&",
        Bin::BitOr => "|",
        Bin::BitXor => "^",
        Bin::And => "&&",
        Bin::Or => "||",
    }
}

fn assign_name(op: Assign) -> &'static str {
    match op {
        Assign::Create => ":=",
        Assign::Existing => "=",
        Assign::Add => "+=",
        Assign::Sub => "-=",
        Assign::Mul => "*=",
        Assign::Div => "/=",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(src: &str) -> String {
        let mut bbs = Blackboards::default();
        let bb = bbs.add("Main", None, false);
        Script::parse(src).unwrap().eval(&mut bbs, bb).unwrap();
        bbs.dump_json()
    }

    #[test]
    fn precedence_and_types_match_the_reference() {
        assert_eq!(
            run("a := 2 + 3 * 4; f := 1 + 2 .. 'x'; g := 6 | 3 & 5; j := !0 + 1; n := 5"),
            r#"{"Main":{"a":14.0,"f":"3.000000x","g":7.0,"j":2.0,"n":5}}"#
        );
        assert_eq!(
            run("x := 10; x += 5; x -= 3; x *= 2; x /= 4; s := 'ab'; s += 'cd'"),
            r#"{"Main":{"s":"abcd","x":6}}"#
        );
        assert_eq!(
            run("c1 := 1 < 2 < 3; c2 := 3 < 2 < 1; e5 := 0.1 + 0.2 == 0.3; e4 := '10' > 9"),
            r#"{"Main":{"c1":1.0,"c2":0.0,"e4":1.0,"e5":1.0}}"#
        );
    }

    #[test]
    fn errors() {
        assert!(Script::parse("a := (1 + 2").is_err());
        let mut bbs = Blackboards::default();
        let bb = bbs.add("Main", None, false);
        assert!(
            Script::parse("x := 2 && 3")
                .unwrap()
                .eval(&mut bbs, bb)
                .is_err()
        );
        assert!(Script::parse("y = 1").unwrap().eval(&mut bbs, bb).is_err());
        assert!(
            Script::parse("z := 1 .. 2")
                .unwrap()
                .eval(&mut bbs, bb)
                .is_err()
        );
    }
}
