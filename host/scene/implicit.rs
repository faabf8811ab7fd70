//! `[[implicit]]` tables: a surface f(x, y, z) = 0 written as an expression (format:
//! `docs/scene-format.md`), inside where f < 0, clipped to a box in object space.
//!
//! The expression is parsed by a small recursive-descent parser into an [`Expr`] tree,
//! which the shaders module compiles into WGSL (value, interval extension and gradient);
//! the f64 evaluators here ([`Expr::eval`], [`Expr::interval`], [`Expr::gradient`]) are
//! the host's reference for tests. Grammar (lowest precedence first):
//!
//! ```text
//! expr    := term (("+" | "-") term)*
//! term    := unary (("*" | "/") unary)*
//! unary   := ("-" | "+") unary | power
//! power   := primary ("^" unary)?            right-associative; -x^2 is -(x^2)
//! primary := number | "x" | "y" | "z" | "pi" | name "(" expr ("," expr)* ")" | "(" expr ")"
//! ```
//!
//! Functions: `sqrt`, `abs`, `sin`, `cos` (one argument), `min`, `max` (two or more).
//! An exponent must be constant (no x, y, z); an integer exponent n (|n| <= 64) is a
//! repeated product (so even powers of negative numbers are positive), any other is a
//! real power of max(base, 0). `sqrt` also takes max(argument, 0): every function is
//! defined everywhere, except division by 0.
//!
//! The parser refuses what no later pass could handle, each at the offending token: an
//! expression deeper than [`MAX_DEPTH`] or of more than [`MAX_NODES`] nodes, and a
//! constant part that folds to NaN or an infinity, or leaves a constant in the tree
//! that f32 cannot hold.

use super::geometry::{point_in_range, transform, TransformList};
use super::syntax::{number, vec3, Number, Source, Vector};
use super::Implicit;
use crate::error::Result;
use glam::{DVec3, Vec3};
use serde::Deserialize;
use toml::Spanned;

/// Largest |n| of an integer exponent.
pub const MAX_INT_EXPONENT: i32 = 64;

/// Deepest an expression may nest: a number or variable is 1 deep, and each operation,
/// call, sign and pair of parentheses adds 1 to the deepest of its operands (so the
/// chain `x + x + ... + x` of n terms is n deep). Every recursive pass over a tree
/// (the parser, the folder, the WGSL emitters, the f64 evaluators, drop) recurses at
/// most this deep, well within a thread's stack.
pub const MAX_DEPTH: usize = 128;

/// Most numbers, variables, operations and calls an expression may hold: the shader
/// compiler's time grows with them (docs/scene-format.md).
pub const MAX_NODES: usize = 1024;

/// A function of one argument.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Unary {
    Neg,
    Sqrt, // of max(a, 0)
    Abs,
    Sin,
    Cos,
}

/// A function of two arguments.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Binary {
    Add,
    Sub,
    Mul,
    Div,
    Min,
    Max,
}

/// An expression in x, y, z: the parsed form of `f`, constants folded.
#[derive(Clone, Debug, PartialEq)]
pub enum Expr {
    Const(f64),
    Var(usize), // 0: x, 1: y, 2: z
    Unary(Unary, Box<Expr>),
    Binary(Binary, Box<Expr>, Box<Expr>),
    /// a^n, a repeated product (n < 0: 1 / a^-n).
    PowInt(Box<Expr>, i32),
    /// max(a, 0)^r for a constant r that is not an integer.
    PowReal(Box<Expr>, f64),
}

/// A parse error at byte `offset` of the expression text.
#[derive(Clone, Debug, PartialEq)]
pub struct ParseError {
    pub offset: usize,
    pub msg: String,
}

const FUNCTIONS: &str = "sqrt, abs, sin, cos, min, max";

#[derive(Clone, Copy, Debug, PartialEq)]
enum Token<'a> {
    Number(f64),
    Name(&'a str),
    Op(u8), // one of + - * / ^ ( ) ,
    End,
}

struct Parser<'a> {
    text: &'a str,
    pos: usize,       // byte offset of the next unread character
    token: Token<'a>, // the current token
    start: usize,     // its byte offset
    end: usize,       // the byte offset just past the last token read before it
    open: Vec<usize>, // offsets of the "(" not yet closed
    nesting: usize,   // parentheses, calls, signs and exponents being parsed around the token
    nodes: usize,     // numbers, variables, operations and calls read so far
}

/// A parsed sub-expression: its tree (constants folded), its depth as [`MAX_DEPTH`]
/// counts it, and the bytes of the text it was read from.
struct Parsed {
    expr: Expr,
    depth: usize,
    span: std::ops::Range<usize>,
}

impl<'a> Parser<'a> {
    fn error<T>(&self, offset: usize, msg: impl Into<String>) -> Result<T, ParseError> {
        Err(ParseError { offset, msg: msg.into() })
    }

    /// Reads the next token into `token`.
    fn advance(&mut self) -> Result<(), ParseError> {
        self.end = self.pos;
        let bytes = self.text.as_bytes();
        while self.pos < bytes.len() && bytes[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
        self.start = self.pos;
        let Some(&c) = bytes.get(self.pos) else {
            self.token = Token::End;
            return Ok(());
        };
        if c.is_ascii_digit() || c == b'.' {
            let mut end = self.pos;
            let digits = |end: &mut usize| {
                let from = *end;
                while *end < bytes.len() && bytes[*end].is_ascii_digit() {
                    *end += 1;
                }
                *end > from
            };
            let mut any = digits(&mut end);
            if end < bytes.len() && bytes[end] == b'.' {
                end += 1;
                any |= digits(&mut end);
            }
            if !any {
                return self.error(self.pos, "expected a number after '.'");
            }
            if end < bytes.len() && (bytes[end] == b'e' || bytes[end] == b'E') {
                let mut exp = end + 1;
                if exp < bytes.len() && (bytes[exp] == b'+' || bytes[exp] == b'-') {
                    exp += 1;
                }
                if !digits(&mut exp) {
                    return self.error(end, "expected the digits of an exponent after 'e'");
                }
                end = exp;
            }
            let value: f64 = self.text[self.pos..end].parse().map_err(|_| ParseError {
                offset: self.pos,
                msg: format!("cannot read the number {}", &self.text[self.pos..end]),
            })?;
            if !value.is_finite() || !(value as f32).is_finite() {
                return self.error(self.pos, format!("number {value:e} is outside the range of a 32-bit float"));
            }
            self.token = Token::Number(value);
            self.pos = end;
        } else if c.is_ascii_alphabetic() || c == b'_' {
            let mut end = self.pos;
            while end < bytes.len() && (bytes[end].is_ascii_alphanumeric() || bytes[end] == b'_') {
                end += 1;
            }
            self.token = Token::Name(&self.text[self.pos..end]);
            self.pos = end;
        } else if b"+-*/^(),".contains(&c) {
            self.token = Token::Op(c);
            self.pos += 1;
        } else {
            let ch = self.text[self.pos..].chars().next().expect("a character");
            return self.error(self.pos, format!("unexpected character '{ch}' in the expression"));
        }
        Ok(())
    }

    fn describe(&self) -> String {
        match self.token {
            Token::Number(_) | Token::Name(_) | Token::Op(_) => format!("'{}'", &self.text[self.start..self.pos]),
            Token::End => "the end of the expression".into(),
        }
    }

    fn too_deep<T>(&self, offset: usize) -> Result<T, ParseError> {
        self.error(offset, format!("the expression is nested more than {MAX_DEPTH} levels deep"))
    }

    /// Enters a parenthesis, call, sign or exponent at byte `at`. Each adds a
    /// level to the depth of what it encloses, so `nesting` levels around a leaf make
    /// at least `nesting + 1`: refused here, before the parser recurses any deeper.
    fn enter(&mut self, at: usize) -> Result<(), ParseError> {
        self.nesting += 1;
        if self.nesting >= MAX_DEPTH {
            return self.too_deep(at);
        }
        Ok(())
    }

    /// Counts one more number, variable, operation or call, at byte `at`.
    fn count(&mut self, at: usize) -> Result<(), ParseError> {
        self.nodes += 1;
        if self.nodes > MAX_NODES {
            let msg = format!("the expression has more than {MAX_NODES} numbers, variables, operations and calls");
            return self.error(at, msg);
        }
        Ok(())
    }

    /// A constant that stays in the tree (an operand of an operation on x, y or z, or
    /// the whole expression) must be a finite 32-bit float: the shaders compute in f32.
    fn in_range(&self, p: &Parsed) -> Result<(), ParseError> {
        match p.expr {
            Expr::Const(c) if !(c as f32).is_finite() => {
                let msg = format!("{} evaluates to {}, outside the range of a 32-bit float", self.quote(p), short(c));
                self.error(p.span.start, msg)
            }
            _ => Ok(()),
        }
    }

    /// The text of a sub-expression, in backquotes (shortened if long).
    fn quote(&self, p: &Parsed) -> String {
        let text = self.text[p.span.clone()].trim();
        match text.char_indices().nth(40) {
            Some((cut, _)) => format!("`{}...`", &text[..cut]),
            None => format!("`{text}`"),
        }
    }

    /// The node `build` makes of `operands`, for the operation at byte `at`: within
    /// the limits, folded to a constant if every operand is one.
    fn node(
        &mut self,
        at: usize,
        operands: Vec<Parsed>,
        build: impl FnOnce(Vec<Expr>) -> Expr,
    ) -> Result<Parsed, ParseError> {
        let depth = 1 + operands.iter().map(|p| p.depth).max().unwrap_or(0);
        if depth > MAX_DEPTH {
            return self.too_deep(at);
        }
        self.count(at)?;
        let constant = operands.iter().all(|p| matches!(p.expr, Expr::Const(_)));
        if !constant {
            for p in &operands {
                self.in_range(p)?;
            }
        }
        let span = operands.iter().map(|p| p.span.start).chain([at]).min().unwrap_or(at)..self.end;
        let expr = build(operands.into_iter().map(|p| p.expr).collect());
        let parsed = Parsed { expr, depth, span };
        if !constant {
            return Ok(parsed);
        }
        let value = parsed.expr.eval(DVec3::ZERO);
        if !value.is_finite() {
            let named = if value.is_nan() { "NaN".to_string() } else { format!("{value}") };
            return self.error(parsed.span.start, format!("{} evaluates to {named}", self.quote(&parsed)));
        }
        Ok(Parsed { expr: Expr::Const(value), ..parsed })
    }

    fn unary_node(&mut self, at: usize, op: Unary, a: Parsed) -> Result<Parsed, ParseError> {
        self.node(at, vec![a], |mut e| Expr::Unary(op, Box::new(e.remove(0))))
    }

    fn binary_node(&mut self, at: usize, op: Binary, a: Parsed, b: Parsed) -> Result<Parsed, ParseError> {
        self.node(at, vec![a, b], |mut e| {
            let b = e.pop().expect("two operands");
            Expr::Binary(op, Box::new(e.pop().expect("two operands")), Box::new(b))
        })
    }

    /// A number or variable read from byte `at` up to the current token.
    fn leaf(&mut self, at: usize, expr: Expr) -> Result<Parsed, ParseError> {
        self.count(at)?;
        Ok(Parsed { expr, depth: 1, span: at..self.end })
    }

    fn expr(&mut self) -> Result<Parsed, ParseError> {
        let mut left = self.term()?;
        while let Token::Op(op @ (b'+' | b'-')) = self.token {
            let at = self.start;
            self.advance()?;
            let right = self.term()?;
            left = self.binary_node(at, if op == b'+' { Binary::Add } else { Binary::Sub }, left, right)?;
        }
        Ok(left)
    }

    fn term(&mut self) -> Result<Parsed, ParseError> {
        let mut left = self.unary()?;
        while let Token::Op(op @ (b'*' | b'/')) = self.token {
            let at = self.start;
            self.advance()?;
            let right = self.unary()?;
            left = self.binary_node(at, if op == b'*' { Binary::Mul } else { Binary::Div }, left, right)?;
        }
        Ok(left)
    }

    fn unary(&mut self) -> Result<Parsed, ParseError> {
        let at = self.start;
        match self.token {
            Token::Op(sign @ (b'-' | b'+')) => {
                self.enter(at)?;
                self.advance()?;
                let operand = self.unary()?;
                self.nesting -= 1;
                if sign == b'-' {
                    self.unary_node(at, Unary::Neg, operand)
                } else {
                    Ok(Parsed { depth: operand.depth + 1, span: at..self.end, ..operand })
                }
            }
            _ => self.power(),
        }
    }

    fn power(&mut self) -> Result<Parsed, ParseError> {
        let base = self.primary()?;
        if self.token != Token::Op(b'^') {
            return Ok(base);
        }
        let caret = self.start;
        self.enter(caret)?;
        self.advance()?;
        let at = self.start;
        let exponent = self.unary()?;
        self.nesting -= 1;
        let Expr::Const(e) = exponent.expr else {
            return self.error(at, "the exponent must be a constant (an expression without x, y or z)");
        };
        if e == e.round() {
            if e.abs() > MAX_INT_EXPONENT as f64 {
                return self.error(at, format!("integer exponents must be within ±{MAX_INT_EXPONENT}, got {e}"));
            }
            // a^0 is 1 everywhere: folded, so that no node of constants is left for the
            // shader compiler to evaluate (y^0 / 0 must be an error here, not in naga).
            self.node(caret, vec![base, exponent], |mut b| match e as i32 {
                0 => Expr::Const(1.0),
                n => Expr::PowInt(Box::new(b.remove(0)), n),
            })
        } else {
            self.node(caret, vec![base, exponent], |mut b| Expr::PowReal(Box::new(b.remove(0)), e))
        }
    }

    fn primary(&mut self) -> Result<Parsed, ParseError> {
        let at = self.start;
        match self.token {
            Token::Number(v) => {
                self.advance()?;
                self.leaf(at, Expr::Const(v))
            }
            Token::Op(b'(') => {
                self.enter(at)?;
                self.open.push(at);
                self.advance()?;
                let inner = self.expr()?;
                self.close()?;
                self.nesting -= 1;
                Ok(Parsed { depth: inner.depth + 1, span: at..self.end, ..inner })
            }
            Token::Name(name) => {
                self.advance()?;
                let called = self.token == Token::Op(b'(');
                let variable = match name {
                    "x" => Some(Expr::Var(0)),
                    "y" => Some(Expr::Var(1)),
                    "z" => Some(Expr::Var(2)),
                    "pi" => Some(Expr::Const(std::f64::consts::PI)),
                    _ => None,
                };
                if let Some(v) = variable {
                    if called {
                        return self.error(at, format!("{name} is not a function"));
                    }
                    return self.leaf(at, v);
                }
                let arity = match name {
                    "sqrt" | "abs" | "sin" | "cos" => 1,
                    "min" | "max" => 2,
                    _ => {
                        let msg = format!("unknown name \"{name}\" (expected x, y, z, pi or a function: {FUNCTIONS})");
                        return self.error(at, msg);
                    }
                };
                if !called {
                    return self.error(at, format!("{name} is a function: write {name}(...)"));
                }
                self.enter(at)?;
                self.open.push(self.start);
                self.advance()?;
                let mut args = vec![self.expr()?];
                while self.token == Token::Op(b',') {
                    self.advance()?;
                    args.push(self.expr()?);
                }
                self.close()?;
                self.nesting -= 1;
                let ok = if arity == 1 { args.len() == 1 } else { args.len() >= 2 };
                if !ok {
                    let wanted = if arity == 1 { "exactly 1 argument" } else { "at least 2 arguments" };
                    return self.error(at, format!("{name} takes {wanted}, got {}", args.len()));
                }
                let mut args = args.into_iter();
                let first = args.next().expect("one argument");
                let op = match name {
                    "sqrt" => Unary::Sqrt,
                    "abs" => Unary::Abs,
                    "sin" => Unary::Sin,
                    "cos" => Unary::Cos,
                    _ => {
                        let op = if name == "min" { Binary::Min } else { Binary::Max };
                        return args.try_fold(first, |a, b| self.binary_node(at, op, a, b));
                    }
                };
                self.unary_node(at, op, first)
            }
            Token::Op(b')') if self.open.is_empty() => self.error(at, "unmatched ')'"),
            Token::End if self.text.trim().is_empty() => self.error(at, "the expression is empty"),
            _ => self.error(at, format!("expected a number, a variable, a function or '(', found {}", self.describe())),
        }
    }

    /// Consumes the ")" closing the innermost open parenthesis.
    fn close(&mut self) -> Result<(), ParseError> {
        let open = self.open.pop().expect("an open parenthesis");
        match self.token {
            Token::Op(b')') => self.advance(),
            Token::End => self.error(open, "this '(' is never closed"),
            _ => self.error(self.start, format!("expected ')' or an operator, found {}", self.describe())),
        }
    }
}

/// `c` to 7 significant digits, without trailing zeros: `1e60`, `1.5e39`.
fn short(c: f64) -> String {
    let s = format!("{c:.6e}");
    match s.split_once('e') {
        Some((mantissa, exponent)) if mantissa.contains('.') => {
            format!("{}e{exponent}", mantissa.trim_end_matches('0').trim_end_matches('.'))
        }
        _ => s,
    }
}

/// Parses the expression `text`.
pub fn parse(text: &str) -> Result<Expr, ParseError> {
    let mut p = Parser { text, pos: 0, token: Token::End, start: 0, end: 0, open: vec![], nesting: 0, nodes: 0 };
    p.advance()?;
    let e = p.expr()?;
    match p.token {
        Token::End => {
            p.in_range(&e)?;
            Ok(e.expr)
        }
        Token::Op(b')') => p.error(p.start, "unmatched ')'"),
        _ => p.error(p.start, format!("expected an operator, found {}", p.describe())),
    }
}

/// a^n by repeated squaring (n >= 0).
fn powi(a: f64, n: u32) -> f64 {
    let (mut result, mut base, mut n) = (1.0, a, n);
    while n > 0 {
        if n & 1 == 1 {
            result *= base;
        }
        base *= base;
        n >>= 1;
    }
    result
}

/// 0 * inf counts as 0 in interval products (IEEE 1788's convention for bounds).
fn mul0(a: f64, b: f64) -> f64 {
    if a == 0.0 || b == 0.0 {
        0.0
    } else {
        a * b
    }
}

fn hull(values: &[f64]) -> (f64, f64) {
    values.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| (lo.min(v), hi.max(v)))
}

/// The range of sin over [lo, hi] (in f64; extrema where the interval holds one).
fn sin_range(lo: f64, hi: f64, turn_offset: f64, f: fn(f64) -> f64) -> (f64, f64) {
    if hi - lo >= std::f64::consts::TAU || hi.is_nan() || lo.is_nan() {
        return (-1.0, 1.0);
    }
    // In turns u = x / 2 pi (+ an offset for cos): maxima at u = 1/4 + k, minima at 3/4 + k.
    let (ulo, uhi) = (lo / std::f64::consts::TAU + turn_offset, hi / std::f64::consts::TAU + turn_offset);
    let has = |at: f64| (uhi - at).floor() >= (ulo - at).ceil();
    let (a, b) = (f(lo), f(hi));
    (if has(0.75) { -1.0 } else { a.min(b) }, if has(0.25) { 1.0 } else { a.max(b) })
}

impl Expr {
    /// The tree's depth (a leaf: 1) and its count of nodes, found without recursion, so
    /// also for a tree built by hand rather than by [`parse`].
    pub fn size(&self) -> (usize, usize) {
        let (mut depth, mut nodes) = (0, 0);
        let mut stack = vec![(self, 1)];
        while let Some((e, d)) = stack.pop() {
            depth = depth.max(d);
            nodes += 1;
            match e {
                Expr::Const(_) | Expr::Var(_) => {}
                Expr::Unary(_, a) | Expr::PowInt(a, _) | Expr::PowReal(a, _) => stack.push((&**a, d + 1)),
                Expr::Binary(_, a, b) => stack.extend([(&**a, d + 1), (&**b, d + 1)]),
            }
        }
        (depth, nodes)
    }

    /// f at p, in f64.
    pub fn eval(&self, p: DVec3) -> f64 {
        match self {
            Expr::Const(c) => *c,
            Expr::Var(i) => p[*i],
            Expr::Unary(op, a) => {
                let a = a.eval(p);
                match op {
                    Unary::Neg => -a,
                    Unary::Sqrt => a.max(0.0).sqrt(),
                    Unary::Abs => a.abs(),
                    Unary::Sin => a.sin(),
                    Unary::Cos => a.cos(),
                }
            }
            Expr::Binary(op, a, b) => {
                let (a, b) = (a.eval(p), b.eval(p));
                match op {
                    Binary::Add => a + b,
                    Binary::Sub => a - b,
                    Binary::Mul => a * b,
                    Binary::Div => a / b,
                    Binary::Min => a.min(b),
                    Binary::Max => a.max(b),
                }
            }
            Expr::PowInt(a, n) => {
                let v = powi(a.eval(p), n.unsigned_abs());
                if *n < 0 {
                    1.0 / v
                } else {
                    v
                }
            }
            Expr::PowReal(a, r) => a.eval(p).max(0.0).powf(*r),
        }
    }

    /// An interval holding f over the box [lo, hi], in f64 (natural interval extension,
    /// not rounded outwards: a reference, not a proof). Division by an interval holding
    /// 0 gives the whole line.
    pub fn interval(&self, lo: DVec3, hi: DVec3) -> (f64, f64) {
        match self {
            Expr::Const(c) => (*c, *c),
            Expr::Var(i) => (lo[*i], hi[*i]),
            Expr::Unary(op, a) => {
                let (l, h) = a.interval(lo, hi);
                match op {
                    Unary::Neg => (-h, -l),
                    Unary::Sqrt => (l.max(0.0).sqrt(), h.max(0.0).sqrt()),
                    Unary::Abs if l >= 0.0 => (l, h),
                    Unary::Abs if h <= 0.0 => (-h, -l),
                    Unary::Abs => (0.0, h.max(-l)),
                    Unary::Sin => sin_range(l, h, 0.0, f64::sin),
                    Unary::Cos => sin_range(l, h, 0.25, f64::cos),
                }
            }
            Expr::Binary(op, a, b) => {
                let ((al, ah), (bl, bh)) = (a.interval(lo, hi), b.interval(lo, hi));
                match op {
                    Binary::Add => (al + bl, ah + bh),
                    Binary::Sub => (al - bh, ah - bl),
                    Binary::Mul => hull(&[mul0(al, bl), mul0(al, bh), mul0(ah, bl), mul0(ah, bh)]),
                    Binary::Div if bl <= 0.0 && bh >= 0.0 => (f64::NEG_INFINITY, f64::INFINITY),
                    Binary::Div => hull(&[al / bl, al / bh, ah / bl, ah / bh]),
                    Binary::Min => (al.min(bl), ah.min(bh)),
                    Binary::Max => (al.max(bl), ah.max(bh)),
                }
            }
            Expr::PowInt(a, n) => {
                let (l, h) = a.interval(lo, hi);
                let m = n.unsigned_abs();
                let (pl, ph) = (powi(l, m), powi(h, m));
                let (vl, vh) = if m % 2 == 1 || l >= 0.0 {
                    (pl, ph)
                } else if h <= 0.0 {
                    (ph, pl)
                } else {
                    (0.0, pl.max(ph))
                };
                if *n >= 0 {
                    (vl, vh)
                } else if vl <= 0.0 && vh >= 0.0 {
                    (f64::NEG_INFINITY, f64::INFINITY)
                } else {
                    (1.0 / vh, 1.0 / vl)
                }
            }
            Expr::PowReal(a, r) => {
                let (l, h) = a.interval(lo, hi);
                let (pl, ph) = (l.max(0.0).powf(*r), h.max(0.0).powf(*r));
                (pl.min(ph), pl.max(ph))
            }
        }
    }

    /// f and its gradient at p (forward-mode differentiation, in f64).
    pub fn gradient(&self, p: DVec3) -> (f64, DVec3) {
        match self {
            Expr::Const(c) => (*c, DVec3::ZERO),
            Expr::Var(i) => {
                let mut g = DVec3::ZERO;
                g[*i] = 1.0;
                (p[*i], g)
            }
            Expr::Unary(op, a) => {
                let (v, g) = a.gradient(p);
                match op {
                    Unary::Neg => (-v, -g),
                    Unary::Sqrt if v > 0.0 => (v.sqrt(), g / (2.0 * v.sqrt())),
                    Unary::Sqrt => (0.0, DVec3::ZERO),
                    Unary::Abs => (v.abs(), if v < 0.0 { -g } else { g }),
                    Unary::Sin => (v.sin(), v.cos() * g),
                    Unary::Cos => (v.cos(), -v.sin() * g),
                }
            }
            Expr::Binary(op, a, b) => {
                let ((va, ga), (vb, gb)) = (a.gradient(p), b.gradient(p));
                match op {
                    Binary::Add => (va + vb, ga + gb),
                    Binary::Sub => (va - vb, ga - gb),
                    Binary::Mul => (va * vb, va * gb + vb * ga),
                    Binary::Div => (va / vb, (ga * vb - va * gb) / (vb * vb)),
                    Binary::Min => {
                        if va <= vb {
                            (va, ga)
                        } else {
                            (vb, gb)
                        }
                    }
                    Binary::Max => {
                        if va >= vb {
                            (va, ga)
                        } else {
                            (vb, gb)
                        }
                    }
                }
            }
            Expr::PowInt(a, n) => {
                let (v, g) = a.gradient(p);
                if *n == 0 {
                    return (1.0, DVec3::ZERO);
                }
                let m = n.unsigned_abs();
                let below = powi(v, m - 1);
                let (value, slope) = (below * v, m as f64 * below);
                if *n > 0 {
                    (value, slope * g)
                } else {
                    (1.0 / value, -slope / (value * value) * g)
                }
            }
            Expr::PowReal(a, r) => {
                let (v, g) = a.gradient(p);
                if v > 0.0 {
                    (v.powf(*r), r * v.powf(r - 1.0) * g)
                } else {
                    (0.0f64.powf(*r), DVec3::ZERO)
                }
            }
        }
    }
}

/// `[[implicit]]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct ImplicitTable {
    f: Spanned<String>,
    bounds: Spanned<[Vector; 2]>, // [[lo], [hi]] in object space
    lipschitz: Option<Number>,    // a bound on |grad f|: Lipschitz-bounded steps instead of intervals
    material: Spanned<String>,
    transform: Option<TransformList>,
}

/// Where in the file byte `offset` of a string value's text lies, when the value is
/// written verbatim between its quotes: `'...'` and `'''...'''` always, `"..."` and
/// `"""..."""` unless they hold escapes (then the string's start, `None`). The first
/// newline after a triple quote is not part of the value (TOML trims it).
fn value_offset(source: &Source, span: std::ops::Range<usize>, value: &str) -> Option<usize> {
    let raw = source.text.get(span.clone())?;
    let quote = ["'''", "\"\"\"", "'", "\""].into_iter().find(|q| raw.starts_with(q))?;
    let mut start = quote.len();
    if quote.len() == 3 {
        if raw[start..].starts_with("\r\n") {
            start += 2;
        } else if raw[start..].starts_with('\n') {
            start += 1;
        }
    }
    let body = raw.get(start..raw.len().checked_sub(quote.len())?)?;
    (body == value).then_some(span.start + start)
}

/// Converts the `[[implicit]]` tables.
pub(super) fn implicits(
    tables: &[ImplicitTable],
    source: &Source,
    material: &dyn Fn(&Spanned<String>) -> Result<u32>,
) -> Result<Vec<Implicit>> {
    tables
        .iter()
        .map(|t| {
            let text = t.f.get_ref();
            let expr = parse(text).map_err(|e| match value_offset(source, t.f.span(), text) {
                Some(base) => source.error(base + e.offset..base + e.offset, e.msg),
                None => {
                    let at = text[..e.offset.min(text.len())].chars().count() + 1;
                    source.error(t.f.span(), format!("{} (at character {at} of the expression)", e.msg))
                }
            })?;
            let [lo, hi] = t.bounds.get_ref();
            let (lo_v, hi_v) = (vec3(lo), vec3(hi));
            for k in 0..3 {
                let (l, h) = (&lo.get_ref()[k], &hi.get_ref()[k]);
                if number(h) <= number(l) {
                    let msg = format!(
                        "bounds: the upper corner must exceed the lower in every component, got {} <= {}",
                        number(h),
                        number(l)
                    );
                    return Err(source.error(h.span(), msg));
                }
            }
            let lipschitz = match &t.lipschitz {
                Some(l) if number(l) > 0.0 => Some(number(l)),
                Some(l) => return Err(source.error(l.span(), format!("lipschitz must be > 0, got {}", number(l)))),
                None => None,
            };
            let m = transform(t.transform.as_ref(), source)?;
            if corners(lo_v, hi_v).any(|c| point_in_range(&m, c.as_vec3()).is_none()) {
                let at = t.transform.as_ref().map_or(t.bounds.span(), |l| l.span());
                return Err(source.error(at, "the transformed bounds are outside the range of 32-bit floats"));
            }
            Ok(Implicit {
                expr,
                text: text.clone(),
                bounds: (lo_v, hi_v),
                lipschitz,
                transform: m,
                material: material(&t.material)?,
            })
        })
        .collect()
}

/// The object-space corners of a box, for bounds through a transform.
pub(crate) fn corners(lo: Vec3, hi: Vec3) -> impl Iterator<Item = DVec3> {
    (0..8).map(move |c| {
        DVec3::new(
            if c & 1 == 0 { lo.x } else { hi.x } as f64,
            if c & 2 == 0 { lo.y } else { hi.y } as f64,
            if c & 4 == 0 { lo.z } else { hi.z } as f64,
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> (usize, String) {
        let e = parse(text).expect_err(text);
        (e.offset, e.msg)
    }

    #[test]
    fn precedence_and_associativity() {
        let p = DVec3::new(2.0, 3.0, 5.0);
        let cases = [
            ("1 + 2 * 3", 7.0),
            ("(1 + 2) * 3", 9.0),
            ("-x^2", -4.0),
            ("2^3^2", 512.0),
            ("2^-1", 0.5),
            ("x - y - z", -6.0),
            ("z / x / 2", 1.25),
            ("-(-x)", 2.0),
            ("+x", 2.0),
            ("x*y^2", 18.0),
            ("min(x, y, z) + max(x, y, z)", 7.0),
            ("sqrt(x^2 + 5)", 3.0),
            ("sqrt(-x)", 0.0),
            ("abs(x - y)", 1.0),
            ("x^-2", 0.25),
            ("(-x)^3", -8.0),
            ("(-x)^2.5", 0.0),
            ("4^0.5", 2.0),
            ("cos(pi) + sin(0)", -1.0),
            ("1.5e1 + .5 + 2.", 17.5),
            ("x^0", 1.0),
        ];
        for (text, expected) in cases {
            let e = parse(text).unwrap_or_else(|e| panic!("{text}: {e:?}"));
            assert!((e.eval(p) - expected).abs() < 1e-12, "{text}: {} vs {expected}", e.eval(p));
        }
        // Constant subexpressions are folded.
        assert_eq!(parse("2 * pi / 2").unwrap(), Expr::Const(std::f64::consts::PI));
        assert!(matches!(parse("x^(1 + 1)").unwrap(), Expr::PowInt(_, 2)));
    }

    #[test]
    fn malformed_expressions() {
        assert_eq!(
            err("x + w"),
            (4, "unknown name \"w\" (expected x, y, z, pi or a function: sqrt, abs, sin, cos, min, max)".into())
        );
        assert_eq!(err("x # 2"), (2, "unexpected character '#' in the expression".into()));
        assert_eq!(err("x + (y * 2"), (4, "this '(' is never closed".into()));
        assert_eq!(err("sin(x"), (3, "this '(' is never closed".into()));
        assert_eq!(err("x + y)"), (5, "unmatched ')'".into()));
        assert_eq!(err("sin(x, y)"), (0, "sin takes exactly 1 argument, got 2".into()));
        assert_eq!(err("1 + max(x)"), (4, "max takes at least 2 arguments, got 1".into()));
        assert_eq!(err("x^y"), (2, "the exponent must be a constant (an expression without x, y or z)".into()));
        assert_eq!(err("x^65"), (2, "integer exponents must be within ±64, got 65".into()));
        assert_eq!(err(""), (0, "the expression is empty".into()));
        assert_eq!(
            err("x +"),
            (3, "expected a number, a variable, a function or '(', found the end of the expression".into())
        );
        assert_eq!(err("x y"), (2, "expected an operator, found 'y'".into()));
        assert_eq!(err("sin x"), (0, "sin is a function: write sin(...)".into()));
        assert_eq!(err("x(1)"), (0, "x is not a function".into()));
        assert_eq!(err("1e+"), (1, "expected the digits of an exponent after 'e'".into()));
        assert_eq!(err("1e39 * x"), (0, "number 1e39 is outside the range of a 32-bit float".into()));
        assert_eq!(err("(x + 1) ü"), (8, "unexpected character 'ü' in the expression".into()));
        assert_eq!(err("min(x, )"), (7, "expected a number, a variable, a function or '(', found ')'".into()));
        assert_eq!(err("(x + 1"), (0, "this '(' is never closed".into()));
        assert_eq!(err("(x 1)"), (3, "expected ')' or an operator, found '1'".into()));
    }

    /// An expression `depth` deep (as MAX_DEPTH counts) of each kind that nests.
    fn nested(kind: &str, depth: usize) -> String {
        let n = depth - 1;
        match kind {
            "parentheses" => format!("{}x{}", "(".repeat(n), ")".repeat(n)),
            "calls" => format!("{}x{}", "sin(".repeat(n), ")".repeat(n)),
            "signs" => format!("{}x", "-".repeat(n)),
            "exponents" => format!("x{}", "^1".repeat(n)),
            _ => vec!["x"; depth].join("+"), // a chain: left-leaning, n operators deep
        }
    }

    #[test]
    fn nesting_beyond_the_limit_is_an_error_at_the_token_that_passes_it() {
        let deep = format!("the expression is nested more than {MAX_DEPTH} levels deep");
        // The reported ones, far beyond the limit: the parser stops at the limit.
        assert_eq!(err(&format!("{}x{}", "(".repeat(9000), ")".repeat(9000))), (MAX_DEPTH - 1, deep.clone()));
        assert_eq!(err(&format!("{}x{}", "sin(".repeat(8600), ")".repeat(8600))), (4 * (MAX_DEPTH - 1), deep.clone()));
        // A chain is deep too: the operator that makes it MAX_DEPTH + 1 deep.
        assert_eq!(err(&vec!["x"; 10_000].join("+")), (2 * MAX_DEPTH - 1, deep.clone()));
        assert_eq!(err(&"-".repeat(100_000)), (MAX_DEPTH - 1, deep.clone()));
        assert_eq!(err(&format!("2{}", "^1".repeat(100_000))), (2 * MAX_DEPTH - 1, deep.clone()));
        // Nested calls of two arguments, folded constants: depth counts what was written.
        assert_eq!(err(&format!("{}1{}", "min(1, ".repeat(MAX_DEPTH), ")".repeat(MAX_DEPTH))).1, deep);
        for kind in ["parentheses", "calls", "signs", "exponents", "chain"] {
            let at = nested(kind, MAX_DEPTH);
            assert!(parse(&at).is_ok(), "{kind} {MAX_DEPTH} deep: {:?}", parse(&at));
            let beyond = nested(kind, MAX_DEPTH + 2);
            assert_eq!(err(&beyond).1, deep, "{kind}");
        }
    }

    #[test]
    fn an_expression_of_too_many_nodes_is_an_error() {
        // A balanced product of `leaves` variables: 2 leaves - 1 nodes, log2 deep.
        fn balanced(leaves: usize) -> String {
            match leaves {
                1 => "x".to_string(),
                _ => format!("({})*({})", balanced(leaves / 2), balanced(leaves - leaves / 2)),
            }
        }
        let fits = parse(&balanced(MAX_NODES / 2)).unwrap();
        assert_eq!(fits.size().1, MAX_NODES - 1);
        let text = balanced(MAX_NODES / 2 + 1);
        let (at, msg) = err(&text);
        assert_eq!(msg, format!("the expression has more than {MAX_NODES} numbers, variables, operations and calls"));
        // The root's operator, counted once every leaf and every other operator is.
        assert_eq!(at, balanced(MAX_NODES / 4).len() + 2);
    }

    /// Every recursive pass over the deepest trees allowed fits in a small stack: a
    /// quarter of a test thread's 2 MiB (each level takes about 2 KiB in a debug build).
    #[test]
    fn every_pass_over_the_deepest_trees_fits_a_small_stack() {
        let run = || {
            for kind in ["parentheses", "calls", "signs", "exponents", "chain"] {
                let e = parse(&nested(kind, MAX_DEPTH)).unwrap();
                let p = DVec3::new(0.3, 0.2, 0.1);
                assert!(e.eval(p).is_finite() && e.gradient(p).0.is_finite(), "{kind}");
                let _ = e.interval(p, p + 0.1);
                assert_eq!(e.clone(), e);
                assert!(!format!("{e:?}").is_empty());
                assert!(e.size().0 <= MAX_DEPTH);
            }
        };
        std::thread::Builder::new().stack_size(512 << 10).spawn(run).unwrap().join().unwrap();
    }

    #[test]
    fn constants_that_fold_to_nan_or_inf_are_errors_at_their_subexpression() {
        let f32_range = "outside the range of a 32-bit float";
        assert_eq!(err("0/0 + x"), (0, "`0/0` evaluates to NaN".into()));
        assert_eq!(err("x + 1/0"), (4, "`1/0` evaluates to inf".into()));
        assert_eq!(err("x - -1/0"), (4, "`-1/0` evaluates to -inf".into()));
        assert_eq!(err("x^(0/0)"), (3, "`0/0` evaluates to NaN".into()));
        assert_eq!(err("min(x, 0/0)"), (7, "`0/0` evaluates to NaN".into()));
        assert_eq!(err("x + 0^-1"), (4, "`0^-1` evaluates to inf".into()));
        // a^0 is the constant 1 whatever a is, and folds on.
        assert_eq!(parse("y^0").unwrap(), Expr::Const(1.0));
        assert_eq!(err("x^2 + y^0/0"), (6, "`y^0/0` evaluates to inf".into()));
        assert_eq!(err("sqrt(x) * 1e38^9"), (10, "`1e38^9` evaluates to inf".into()));
        assert_eq!(err("x*(1e30*1e30)"), (2, format!("`(1e30*1e30)` evaluates to 1e60, {f32_range}")));
        assert_eq!(err("1e30 * 1e30"), (0, format!("`1e30 * 1e30` evaluates to 1e60, {f32_range}")));
        assert_eq!(err("1e39 + x"), (0, format!("number 1e39 is {f32_range}")));
        // Folded in f64: only a constant left in the tree must fit in f32.
        assert_eq!(parse("x * (2^60 * 2^60 * 2^60 / 2^64 / 2^64)").unwrap(), parse("x * 2^52").unwrap());
        // A long sub-expression is shortened in the message.
        let long = format!("x + ({}1) / 0", "1 + ".repeat(30));
        let quoted: String = long[4..].chars().take(40).collect();
        assert_eq!(err(&long), (4, format!("`{quoted}...` evaluates to inf")));
    }

    /// Random boxes: the interval of f holds f at random points of the box, and is exact
    /// where the rules are (a single sin over a box holding a maximum reaches 1).
    #[test]
    fn intervals_hold_the_values() {
        let exprs = [
            "x^4 + y^4 + z^4 - 5*(x^2+y^2+z^2) + 11.8",
            "sin(x)*cos(y) + sin(y)*cos(z) + sin(z)*cos(x)",
            "max(sqrt(x^2 + z^2) - 1, abs(y) - 0.5) / (1 + z^2) - min(x, y^3, -z)",
            "(abs(x)^2.5 + abs(y)^2.5)^0.4 - 1/x + x^-3 + cos(3*x*y)",
        ];
        let mut state = 7u64;
        let mut next = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for text in exprs {
            let e = parse(text).unwrap();
            for _ in 0..2000 {
                let c = DVec3::new(next(), next(), next()) * 8.0 - 4.0;
                let w = DVec3::new(next(), next(), next()) * 10f64.powf(next() * 4.0 - 3.0);
                let (lo, hi) = (c - w, c + w);
                let (fl, fh) = e.interval(lo, hi);
                assert!(fl <= fh || (fl.is_nan() && fh.is_nan()), "{text}: [{fl}, {fh}]");
                for _ in 0..20 {
                    let p = lo + (hi - lo) * DVec3::new(next(), next(), next());
                    let v = e.eval(p);
                    if v.is_finite() {
                        let slack = 1e-9 * (1.0 + v.abs());
                        assert!(fl - slack <= v && v <= fh + slack, "{text} at {p}: {v} outside [{fl}, {fh}]");
                    }
                }
            }
        }
        let sin = parse("sin(x)").unwrap();
        assert_eq!(sin.interval(DVec3::splat(1.0), DVec3::splat(2.0)).1, 1.0);
        assert_eq!(sin.interval(DVec3::splat(4.0), DVec3::splat(5.0)).0, -1.0);
        let (l, h) = sin.interval(DVec3::splat(-0.5), DVec3::splat(0.5));
        assert!((l + 0.5f64.sin()).abs() < 1e-15 && (h - 0.5f64.sin()).abs() < 1e-15);
        let cos = parse("cos(x)").unwrap();
        assert_eq!(cos.interval(DVec3::splat(-0.1), DVec3::splat(0.1)).1, 1.0);
        assert_eq!(cos.interval(DVec3::splat(3.0), DVec3::splat(3.2)).0, -1.0);
        assert_eq!(parse("x^2").unwrap().interval(DVec3::splat(-1.0), DVec3::splat(2.0)), (0.0, 4.0));
        assert_eq!(parse("x^3").unwrap().interval(DVec3::splat(-1.0), DVec3::splat(2.0)), (-1.0, 8.0));
        assert_eq!(parse("x^-2").unwrap().interval(DVec3::splat(-1.0), DVec3::splat(2.0)).1, f64::INFINITY);
        assert_eq!(
            parse("1 / x").unwrap().interval(DVec3::splat(-1.0), DVec3::splat(2.0)),
            (f64::NEG_INFINITY, f64::INFINITY)
        );
        assert_eq!(parse("abs(x)").unwrap().interval(DVec3::splat(-3.0), DVec3::splat(2.0)), (0.0, 3.0));
        assert_eq!(parse("sqrt(x)").unwrap().interval(DVec3::splat(-3.0), DVec3::splat(4.0)), (0.0, 2.0));
        assert_eq!(parse("min(x, 1)").unwrap().interval(DVec3::splat(0.0), DVec3::splat(2.0)), (0.0, 1.0));
        assert_eq!(parse("x * (1/y)").unwrap().interval(DVec3::ZERO, DVec3::new(0.0, 1.0, 0.0)), (0.0, 0.0));
    }

    #[test]
    fn gradients_match_differences() {
        let e =
            parse("max(sqrt(x^2 + z^2) - 1, abs(y) - 0.5) / (1 + z^2) + sin(x*y)*cos(z) + x^-3 + (x^2)^1.5").unwrap();
        let p = DVec3::new(0.7, -0.3, 1.1);
        let (v, g) = e.gradient(p);
        assert!((v - e.eval(p)).abs() < 1e-12);
        for k in 0..3 {
            let mut h = DVec3::ZERO;
            h[k] = 1e-6;
            let numeric = (e.eval(p + h) - e.eval(p - h)) / 2e-6;
            assert!((numeric - g[k]).abs() < 1e-6 * (1.0 + g[k].abs()), "d/d{k}: {} vs {numeric}", g[k]);
        }
    }
}
