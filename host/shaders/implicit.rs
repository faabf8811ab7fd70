//! WGSL for a scene's implicit surfaces (layout::SHAPE_IMPLICIT): each surface's
//! expression compiled into three functions (value; intervals of f and of df/dt along a
//! ray over a box, for the root finder; gradient by dual numbers), its root finder (a template instantiated per surface: interval subdivision,
//! or Lipschitz-bounded steps when the scene gives a bound), and the dispatch over the
//! surfaces that `shape_leaf` and `shape_finalize` call. See shaders/lib/implicit.wgsl.

use super::{float, source};
use crate::error::{Error, Result};
use crate::scene::implicit::{Binary, Expr, Unary, MAX_DEPTH, MAX_NODES};
use std::fmt::Write as _;

/// What the shaders need of one implicit surface.
#[derive(Clone, Debug, PartialEq)]
pub struct ImplicitSurface {
    pub expr: Expr,
    pub lo: [f32; 3], // object-space bounds box
    pub hi: [f32; 3],
    pub lipschitz: Option<f32>, // Lipschitz-bounded steps instead of interval subdivision
}

impl From<&crate::scene::Implicit> for ImplicitSurface {
    fn from(i: &crate::scene::Implicit) -> Self {
        ImplicitSurface {
            expr: i.expr.clone(),
            lo: i.bounds.0.to_array(),
            hi: i.bounds.1.to_array(),
            lipschitz: i.lipschitz,
        }
    }
}

/// Subdivision depth at which a cell is a leaf whatever its width.
pub const ROOT_MAX_DEPTH: u32 = 24;
/// Cells an interval search evaluates at most per ray.
pub const ROOT_MAX_CELLS: u32 = 4096;
/// A cell no wider than this fraction of its t is a leaf (f32's resolution: 2^-21, 4 ulp).
pub const ROOT_T_RESOLUTION: f32 = 1.0 / (1 << 21) as f32;
/// Shortest Lipschitz step, as a fraction of the stretch inside the bounds box.
pub const ROOT_MIN_STEP: f32 = 1e-5;
/// Lipschitz steps per ray at most.
pub const ROOT_MAX_STEPS: u32 = 4096;

/// Straight-line code for one expression, in one of three number types.
struct Emitter {
    body: String,
    next: usize,
}

#[derive(Clone, Copy, PartialEq)]
enum Mode {
    Value, // f32
    Real,  // `real`: f32, or f64 in the f64 mode (sin, cos and powers in f32: SPIR-V has no f64 ones)
    Dual,  // vec4<f32> (value, d/dx, d/dy, d/dz)
}

/// A constant that f32 cannot hold (NaN, an infinity or beyond its range), which WGSL
/// cannot write as a literal.
#[derive(Debug)]
struct NonFinite(f64);

/// The WGSL literal of `c`; never NaN or inf.
fn finite(c: f32) -> Result<String, NonFinite> {
    if c.is_finite() {
        Ok(float(c))
    } else {
        Err(NonFinite(c as f64))
    }
}

/// The WGSL literal of `c` rounded to f32, parenthesised when negative; never NaN or inf.
fn literal(c: f64) -> Result<String, NonFinite> {
    let s = finite(c as f32).map_err(|_| NonFinite(c))?;
    Ok(if s.starts_with('-') { format!("({s})") } else { s })
}

impl Emitter {
    fn tmp(&mut self, expr: String) -> String {
        let name = format!("v{}", self.next);
        self.next += 1;
        let _ = writeln!(self.body, "    let {name} = {expr};");
        name
    }

    /// `base`^n (n >= 1) by repeated squaring, componentwise.
    fn chain(&mut self, base: &str, mut n: u32) -> String {
        let (mut result, mut square) = (None::<String>, base.to_string());
        loop {
            if n & 1 == 1 {
                result = Some(match result {
                    None => square.clone(),
                    Some(r) => self.tmp(format!("{r} * {square}")),
                });
            }
            n >>= 1;
            if n == 0 {
                return result.expect("n >= 1");
            }
            square = self.tmp(format!("{square} * {square}"));
        }
    }

    fn emit(&mut self, e: &Expr, mode: Mode) -> Result<String, NonFinite> {
        use Mode::*;
        Ok(match e {
            Expr::Const(c) => match mode {
                Value => literal(*c)?,
                Real => format!("real({})", literal(*c)?),
                Dual => format!("vec4<f32>({}, 0.0, 0.0, 0.0)", literal(*c)?),
            },
            Expr::Var(i) => {
                let axis = ["x", "y", "z"][*i];
                match mode {
                    Value | Real => format!("p.{axis}"),
                    Dual => format!("d{axis}"),
                }
            }
            Expr::Unary(op, a) => {
                let a = self.emit(a, mode)?;
                let call = match (op, mode) {
                    (Unary::Neg, _) => format!("-{a}"),
                    (Unary::Sqrt, Value | Real) => format!("sqrt(max({a}, 0.0))"),
                    (Unary::Abs, Value | Real) => format!("abs({a})"),
                    (Unary::Sin, Value) => format!("sin({a})"),
                    (Unary::Cos, Value) => format!("cos({a})"),
                    (Unary::Sin, Real) => format!("real(sin(f32({a})))"),
                    (Unary::Cos, Real) => format!("real(cos(f32({a})))"),
                    (Unary::Sqrt, Dual) => format!("dual_sqrt({a})"),
                    (Unary::Abs, Dual) => format!("dual_abs({a})"),
                    (Unary::Sin, Dual) => format!("dual_sin({a})"),
                    (Unary::Cos, Dual) => format!("dual_cos({a})"),
                };
                self.tmp(call)
            }
            Expr::Binary(op, a, b) => {
                let (a, b) = (self.emit(a, mode)?, self.emit(b, mode)?);
                let call = match (op, mode) {
                    (Binary::Add, _) => format!("{a} + {b}"),
                    (Binary::Sub, _) => format!("{a} - {b}"),
                    (Binary::Mul, Value | Real) => format!("{a} * {b}"),
                    (Binary::Div, Value | Real) => format!("{a} / {b}"),
                    (Binary::Min, Value | Real) => format!("min({a}, {b})"),
                    (Binary::Max, Value | Real) => format!("max({a}, {b})"),
                    (Binary::Mul, Dual) => format!("dual_mul({a}, {b})"),
                    (Binary::Div, Dual) => format!("dual_div({a}, {b})"),
                    (Binary::Min, Dual) => format!("dual_min({a}, {b})"),
                    (Binary::Max, Dual) => format!("dual_max({a}, {b})"),
                };
                self.tmp(call)
            }
            Expr::PowInt(a, n) => {
                let m = n.unsigned_abs();
                let a = self.emit(a, mode)?;
                let positive = match (m, mode) {
                    (0, Value) => "1.0".to_string(),
                    (0, Real) => "real(1.0)".to_string(),
                    (0, Dual) => "vec4<f32>(1.0, 0.0, 0.0, 0.0)".to_string(),
                    (1, _) => a,
                    (_, Value | Real) => self.chain(&a, m),
                    (_, Dual) => {
                        let value = format!("{a}.x");
                        let below = self.chain(&value, m - 1);
                        self.tmp(format!("dual_powi({a}, {below}, {})", literal(m as f64)?))
                    }
                };
                if *n >= 0 {
                    return Ok(positive);
                }
                self.tmp(match mode {
                    Value | Real => format!("1.0 / {positive}"),
                    Dual => format!("dual_div(vec4<f32>(1.0, 0.0, 0.0, 0.0), {positive})"),
                })
            }
            Expr::PowReal(a, r) => {
                let a = self.emit(a, mode)?;
                let r = literal(*r)?;
                self.tmp(match mode {
                    Value => format!("implicit_pow({a}, {r})"),
                    Real => format!("real(implicit_pow(f32({a}), {r}))"),
                    Dual => format!("dual_powr({a}, {r})"),
                })
            }
        })
    }

    /// The interval powers of `v`: a^n from its bounds' powers (repeated squaring rounds
    /// at most n - 1 times: n ulp, at least 4, covers it).
    fn iv_pow(&mut self, v: &str, n: u32) -> Result<String, NonFinite> {
        Ok(match n {
            0 => "vec2<f32>(1.0)".to_string(),
            1 => v.to_string(),
            2 => self.tmp(format!("iv_sqr({v})")),
            _ => {
                let p = self.chain(v, n);
                let rel = literal((n as f64 * 2f64.powi(-23)).max(2f64.powi(-21)))?;
                self.tmp(format!("iv_powi({v}, {p}, {}, {rel})", n % 2 == 1))
            }
        })
    }

    /// Intervals holding f and df/dt over the cell (names or WGSL expressions of
    /// vec2<f32>): the natural interval extension and its derivative along the ray by
    /// the chain rule, each step through the outward-rounded iv_* helpers.
    fn slope(&mut self, e: &Expr) -> Result<(String, String), NonFinite> {
        let zero = "vec2<f32>(0.0)".to_string();
        Ok(match e {
            Expr::Const(c) => (format!("vec2<f32>({})", literal(*c)?), zero),
            Expr::Var(i) => {
                let axis = ["x", "y", "z"][*i];
                (format!("i{axis}"), format!("vec2<f32>(d.{axis})"))
            }
            Expr::Unary(op, a) => {
                let (v, s) = self.slope(a)?;
                match op {
                    Unary::Neg => (self.tmp(format!("iv_neg({v})")), self.tmp(format!("iv_neg({s})"))),
                    Unary::Sqrt => {
                        let r = self.tmp(format!("iv_sqrt({v})"));
                        (r.clone(), self.tmp(format!("iv_div({s}, iv_mul(vec2<f32>(2.0), {r}))")))
                    }
                    Unary::Abs => (self.tmp(format!("iv_abs({v})")), self.tmp(format!("iv_abs_slope({v}, {s})"))),
                    Unary::Sin => (self.tmp(format!("iv_sin({v})")), self.tmp(format!("iv_mul(iv_cos({v}), {s})"))),
                    Unary::Cos => {
                        (self.tmp(format!("iv_cos({v})")), self.tmp(format!("iv_neg(iv_mul(iv_sin({v}), {s}))")))
                    }
                }
            }
            Expr::Binary(op, a, b) => {
                let same = a == b;
                let (a_const, b_const) = (matches!(**a, Expr::Const(_)), matches!(**b, Expr::Const(_)));
                let ((va, sa), (vb, sb)) = (self.slope(a)?, self.slope(b)?);
                let v = self.tmp(match op {
                    Binary::Add => format!("iv_add({va}, {vb})"),
                    Binary::Sub => format!("iv_sub({va}, {vb})"),
                    Binary::Mul if same => format!("iv_sqr({va})"),
                    Binary::Mul => format!("iv_mul({va}, {vb})"),
                    Binary::Div => format!("iv_div({va}, {vb})"),
                    Binary::Min => format!("iv_min({va}, {vb})"),
                    Binary::Max => format!("iv_max({va}, {vb})"),
                });
                let s = self.tmp(match op {
                    Binary::Add => format!("iv_add({sa}, {sb})"),
                    Binary::Sub => format!("iv_sub({sa}, {sb})"),
                    Binary::Mul if same => format!("iv_mul(vec2<f32>(2.0), iv_mul({va}, {sa}))"),
                    Binary::Mul if a_const => format!("iv_mul({va}, {sb})"),
                    Binary::Mul if b_const => format!("iv_mul({sa}, {vb})"),
                    Binary::Div if b_const => format!("iv_div({sa}, {vb})"),
                    Binary::Mul => format!("iv_add(iv_mul({sa}, {vb}), iv_mul({va}, {sb}))"),
                    Binary::Div => format!("iv_div(iv_sub(iv_mul({sa}, {vb}), iv_mul({va}, {sb})), iv_sqr({vb}))"),
                    Binary::Min => format!("iv_min_slope({va}, {vb}, {sa}, {sb})"),
                    Binary::Max => format!("iv_max_slope({va}, {vb}, {sa}, {sb})"),
                });
                (v, s)
            }
            Expr::PowInt(a, n) => {
                let (v, s) = self.slope(a)?;
                let m = n.unsigned_abs();
                if m == 0 {
                    return Ok(("vec2<f32>(1.0)".to_string(), zero));
                }
                let power = self.iv_pow(&v, m)?;
                let below = self.iv_pow(&v, m - 1)?;
                let slope = self.tmp(format!("iv_mul(iv_mul(vec2<f32>({}), {below}), {s})", literal(m as f64)?));
                if *n > 0 {
                    return Ok((power, slope));
                }
                // 1 / a^m: (1 / p, -p' / p^2).
                let value = self.tmp(format!("iv_div(vec2<f32>(1.0), {power})"));
                (value, self.tmp(format!("iv_neg(iv_div({slope}, iv_sqr({power})))")))
            }
            Expr::PowReal(a, r) => {
                let (v, s) = self.slope(a)?;
                let value = self.tmp(format!("iv_powr({v}, {})", literal(*r)?));
                let slope = self.tmp(format!(
                    "iv_mul(iv_mul(vec2<f32>({}), iv_powr({v}, {})), {s})",
                    literal(*r)?,
                    literal(*r - 1.0)?
                ));
                (value, slope)
            }
        })
    }
}

/// `fn PREFIX_slope(lo, hi, d) -> vec4<f32>`'s body: f's interval in xy, df/dt's in zw.
fn slope_function(e: &Expr) -> Result<String, NonFinite> {
    let mut em = Emitter { body: String::new(), next: 0 };
    em.body.push_str("    let ix = vec2<f32>(lo.x, hi.x);\n    let iy = vec2<f32>(lo.y, hi.y);\n");
    em.body.push_str("    let iz = vec2<f32>(lo.z, hi.z);\n");
    let (v, s) = em.slope(e)?;
    let _ = writeln!(em.body, "    return vec4<f32>({v}, {s});");
    Ok(em.body)
}

fn function(e: &Expr, mode: Mode) -> Result<String, NonFinite> {
    let mut em = Emitter { body: String::new(), next: 0 };
    match mode {
        Mode::Value | Mode::Real => {}
        Mode::Dual => {
            em.body
                .push_str("    let dx = vec4<f32>(p.x, 1.0, 0.0, 0.0);\n    let dy = vec4<f32>(p.y, 0.0, 1.0, 0.0);\n");
            em.body.push_str("    let dz = vec4<f32>(p.z, 0.0, 0.0, 1.0);\n");
        }
    }
    let result = em.emit(e, mode)?;
    let _ = writeln!(em.body, "    return {result};");
    Ok(em.body)
}

/// Surface `i`'s constants and functions (named with `prefix`), or why they cannot be
/// written: a tree beyond the parser's limits, or a constant f32 cannot hold.
fn surface_code(i: usize, prefix: &str, s: &ImplicitSurface) -> Result<String> {
    let name = format!("implicit surface {i} (generated)");
    let (depth, nodes) = s.expr.size();
    if depth > MAX_DEPTH || nodes > MAX_NODES {
        let msg =
            format!("{name}: the expression is {depth} deep with {nodes} nodes, beyond {MAX_DEPTH} and {MAX_NODES}");
        return Err(Error::Unsupported(msg));
    }
    let written = |code: Result<String, NonFinite>| {
        code.map_err(|NonFinite(c)| Error::Shader {
            file: name.clone(),
            msg: format!("the constant {c:e} is not a finite 32-bit float and cannot be written in WGSL"),
        })
    };
    let vec3 = |v: [f32; 3]| -> Result<String> {
        let [x, y, z] = v.map(finite);
        Ok(format!("vec3<f32>({}, {}, {})", written(x)?, written(y)?, written(z)?))
    };
    let mut code = String::new();
    let _ = writeln!(code, "// f = the scene's implicit surface {i}, compiled by host/shaders/implicit.rs.");
    let _ = writeln!(code, "const {prefix}_LO: vec3<f32> = {};", vec3(s.lo)?);
    let _ = writeln!(code, "const {prefix}_HI: vec3<f32> = {};", vec3(s.hi)?);
    if let Some(l) = s.lipschitz {
        let _ = writeln!(code, "const {prefix}_LIPSCHITZ: f32 = {};", written(finite(l))?);
    }
    let value = written(function(&s.expr, Mode::Value))?;
    let _ = write!(code, "fn {prefix}_value(p: vec3<f32>) -> f32 {{\n{value}}}\n");
    // The same in the tests' `real` arithmetic, for the root finders' last bisection.
    let real = written(function(&s.expr, Mode::Real))?;
    let _ = write!(code, "fn {prefix}_value_real(p: vec3<real>) -> real {{\n{real}}}\n");
    let slope = written(slope_function(&s.expr))?;
    let _ = write!(code, "fn {prefix}_slope(lo: vec3<f32>, hi: vec3<f32>, d: vec3<f32>) -> vec4<f32> {{\n{slope}}}\n");
    let _ = write!(
        code,
        "fn {prefix}_dual(p: vec3<f32>) -> vec4<f32> {{\n{}}}\nfn {prefix}_gradient(p: vec3<f32>) -> vec3<f32> {{\n    return {prefix}_dual(p).yzw;\n}}\n",
        written(function(&s.expr, Mode::Dual))?
    );
    Ok(code)
}

/// The modules for a scene's implicit surfaces, in order: (name, WGSL) per surface (its
/// functions and constants, then its root finder), then the dispatch.
pub fn modules(surfaces: &[ImplicitSurface]) -> Result<Vec<(String, String)>> {
    let mut out = Vec::new();
    let mut intersect = String::new();
    let mut surface = String::new();
    for (i, s) in surfaces.iter().enumerate() {
        let prefix = format!("implicit_{i}");
        out.push((format!("implicit surface {i} (generated)"), surface_code(i, &prefix, s)?));
        let template = if s.lipschitz.is_some() { "lib/implicit_lipschitz.wgsl" } else { "lib/implicit_interval.wgsl" };
        let search = source(template).expect("embedded").replace("IMPL", &prefix);
        out.push((format!("{template}[{prefix}]"), search));
        let _ = writeln!(
            intersect,
            "        case {i}u: {{\n            c = {prefix}_intersect(o, d, tmin, tmax);\n        }}"
        );
        let _ = writeln!(
            surface,
            "        case {i}u: {{\n            g = {prefix}_gradient(p);\n            f = {prefix}_slope(p, p, vec3<f32>(0.0)).xy;\n        }}"
        );
    }
    let dispatch = format!(
        "const ROOT_MAX_DEPTH: u32 = {ROOT_MAX_DEPTH}u;
const ROOT_MAX_CELLS: u32 = {ROOT_MAX_CELLS}u;
const ROOT_T_RESOLUTION: f32 = {};
const ROOT_MIN_STEP: f32 = {};
const ROOT_MAX_STEPS: u32 = {ROOT_MAX_STEPS}u;

fn implicit_intersect(o: vec3<real>, d: vec3<real>, tmin: real, tmax: real, param: f32) -> ShapeHit {{
    var c = shape_miss();
    switch bitcast<u32>(param) {{
{intersect}        default: {{}}
    }}
    return c;
}}

fn implicit_surface(p: vec3<f32>, part: u32, param: f32) -> ShapeSurface {{
    var g = vec3<f32>(0.0, 1.0, 0.0);
    var f = vec2<f32>(0.0);
    switch bitcast<u32>(param) {{
{surface}        default: {{}}
    }}
    return implicit_gradient_surface(p, g, f);
}}
",
        float(ROOT_T_RESOLUTION),
        float(ROOT_MIN_STEP),
    );
    out.push(("implicit dispatch (generated)".to_string(), dispatch));
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::implicit::parse;

    #[test]
    fn generated_code_reads_as_expected() {
        let e = parse("x^4 - 2*y + min(z, -1.5)").unwrap();
        let value = function(&e, Mode::Value).unwrap();
        assert!(value.contains("let v0 = p.x * p.x;\n    let v1 = v0 * v0;"), "{value}");
        assert!(value.contains("min(p.z, (-1.5))"), "{value}");
        let slope = slope_function(&e).unwrap();
        assert!(slope.contains("let v2 = iv_powi(ix, v1, false, "), "{slope}");
        assert!(slope.contains("iv_mul(vec2<f32>(2.0), iy)"), "{slope}");
        assert!(slope.contains("let v8 = iv_mul(vec2<f32>(2.0), vec2<f32>(d.y));"), "{slope}");
        // d/dt x^4 = 4 x^3 dx/dt, with dx/dt = d.x.
        assert!(slope.contains("iv_mul(iv_mul(vec2<f32>(4.0), v5), vec2<f32>(d.x))"), "{slope}");
        let dual = function(&parse("x^3").unwrap(), Mode::Dual).unwrap();
        assert!(dual.contains("let v0 = dx.x * dx.x;\n    let v1 = dual_powi(dx, v0, 3.0);"), "{dual}");
        // x * x is a square (never negative), x^-2 a quotient.
        assert!(slope_function(&parse("x * x").unwrap()).unwrap().contains("iv_sqr(ix)"));
        assert!(slope_function(&parse("x^-2").unwrap()).unwrap().contains("iv_div(vec2<f32>(1.0), v0)"));
    }

    fn features(surfaces: Vec<ImplicitSurface>) -> crate::shaders::Features {
        crate::shaders::Features {
            shapes: Some(crate::shaders::BvhShape { root: crate::layout::LEAF_BIT, depth: 0 }),
            shape_kinds: 1 << crate::layout::SHAPE_IMPLICIT,
            implicits: surfaces,
            ..Default::default()
        }
    }

    fn surface(expr: Expr) -> ImplicitSurface {
        ImplicitSurface { expr, lo: [-1.0; 3], hi: [1.0; 3], lipschitz: None }
    }

    /// The deepest expression and the one of the most nodes the parser allows compile
    /// and pass naga's validation.
    #[test]
    fn expressions_at_the_limits_compile() {
        let deepest = vec!["x"; MAX_DEPTH].join("+");
        // A sum of MAX_NODES / 8 products of four variables (7 nodes each), in groups of
        // 8 so as not to be deep: MAX_NODES - 1 nodes.
        let group = format!("({})", ["x*y*z*x", "y*z*x*y"].repeat(4).join(" + "));
        let largest = vec![group; MAX_NODES / 64].join(" + ");
        let exprs = [parse(&deepest).unwrap(), parse(&largest).unwrap()];
        assert_eq!(exprs[0].size().0, MAX_DEPTH);
        assert_eq!(exprs[1].size().1, MAX_NODES - 1);
        let c =
            crate::shaders::compose(crate::shaders::Stage::Intersect, &features(exprs.map(surface).to_vec())).unwrap();
        crate::shaders::compile(&c).unwrap_or_else(|e| panic!("{e}"));
    }

    /// No tree reaches the emitters with a constant f32 cannot hold, or beyond the limits:
    /// a tree built by hand rather than parsed is refused with an error, not a panic.
    #[test]
    fn constants_f32_cannot_hold_and_trees_beyond_the_limits_are_errors() {
        use crate::error::Error;
        let x = || Box::new(Expr::Var(0));
        for c in [f64::NAN, f64::INFINITY, -1e60] {
            let e = Expr::Binary(Binary::Add, x(), Box::new(Expr::Const(c)));
            let f = features(vec![surface(e)]);
            match crate::shaders::compose(crate::shaders::Stage::Intersect, &f) {
                Err(Error::Shader { file, msg }) => {
                    assert_eq!(file, "implicit surface 0 (generated)");
                    assert!(msg.contains("is not a finite 32-bit float"), "{msg}");
                }
                other => panic!("{c}: {:?}", other.map(|c| c.modules)),
            }
        }
        let exponent = Expr::PowReal(x(), f64::NAN);
        assert!(matches!(modules(&[surface(exponent)]), Err(Error::Shader { .. })));
        let bounds = ImplicitSurface { lo: [f32::NEG_INFINITY, 0.0, 0.0], ..surface(Expr::Var(0)) };
        assert!(matches!(modules(&[bounds]), Err(Error::Shader { .. })));
        let lipschitz = ImplicitSurface { lipschitz: Some(f32::NAN), ..surface(Expr::Var(0)) };
        assert!(matches!(modules(&[lipschitz]), Err(Error::Shader { .. })));
        let deep = (0..MAX_DEPTH).fold(Expr::Var(0), |e, _| Expr::Unary(Unary::Sin, Box::new(e)));
        match modules(&[surface(deep)]) {
            Err(Error::Unsupported(msg)) => assert!(msg.contains(&format!("{} deep", MAX_DEPTH + 1)), "{msg}"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn one_root_finder_per_surface_of_its_kind() {
        let surface = |text: &str, lipschitz| ImplicitSurface {
            expr: parse(text).unwrap(),
            lo: [-1.0; 3],
            hi: [1.0; 3],
            lipschitz,
        };
        let m =
            modules(&[surface("x^2 + y^2 + z^2 - 1", None), surface("sqrt(x^2 + y^2 + z^2) - 1", Some(1.0))]).unwrap();
        let names: Vec<&str> = m.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(
            names,
            [
                "implicit surface 0 (generated)",
                "lib/implicit_interval.wgsl[implicit_0]",
                "implicit surface 1 (generated)",
                "lib/implicit_lipschitz.wgsl[implicit_1]",
                "implicit dispatch (generated)"
            ]
        );
        assert!(m[1].1.contains("fn implicit_0_intersect(") && !m[1].1.contains("IMPL"));
        assert!(m[2].1.contains("const implicit_1_LIPSCHITZ: f32 = 1.0;"));
        assert!(m[4].1.contains("case 1u: {\n            c = implicit_1_intersect(o, d, tmin, tmax);"));
    }
}
