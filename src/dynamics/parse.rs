//! Parser of the model expression language (documented in `api/models.md`).
//!
//! Grammar (precedence low → high; `^` is right-associative and binds tighter than unary minus,
//! so `-x^2 = -(x^2)` and `2^-1` is allowed):
//! ```text
//! expr   := term (('+' | '-') term)*
//! term   := unary (('*' | '/') unary)*
//! unary  := '-' unary | '+' unary | power
//! power  := atom ('^' unary)?
//! atom   := number | name | name '(' expr ')' | '(' expr ')'
//! ```
//! Names resolve to states, inputs, disturbances (variables), parameters (numbers substituted
//! at parse time) or the constant `pi`. A non-constant exponent is rewritten as
//! `exp(b·log(a))`, defined for `a > 0`.

use std::collections::HashMap;

use super::expr::{ExprPool, Func, NodeId};

/// Most characters in one expression.
pub const MAX_EXPR_LEN: usize = 10_000;
/// Deepest nesting of parentheses/unary operators.
pub const MAX_DEPTH: usize = 200;

/// A parse error: what went wrong and where (0-based character offset in the expression).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParseError {
    pub position: usize,
    pub message: String,
}

/// What a name stands for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Symbol {
    Var(u32),
    Const(f64),
    /// A named intermediate expression (a model definition).
    Expr(NodeId),
}

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Num(f64),
    Name(String),
    Op(char),
}

fn tokenize(src: &str) -> Result<Vec<(usize, Tok)>, ParseError> {
    let chars: Vec<char> = src.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        if c.is_whitespace() {
            i += 1;
        } else if c.is_ascii_digit()
            || (c == '.' && chars.get(i + 1).is_some_and(|d| d.is_ascii_digit()))
        {
            let start = i;
            while i < chars.len() && (chars[i].is_ascii_digit() || chars[i] == '.') {
                i += 1;
            }
            if i < chars.len() && (chars[i] == 'e' || chars[i] == 'E') {
                let save = i;
                i += 1;
                if i < chars.len() && (chars[i] == '+' || chars[i] == '-') {
                    i += 1;
                }
                if i < chars.len() && chars[i].is_ascii_digit() {
                    while i < chars.len() && chars[i].is_ascii_digit() {
                        i += 1;
                    }
                } else {
                    i = save; // `2e` followed by a name: not an exponent
                }
            }
            let text: String = chars[start..i].iter().collect();
            let v: f64 = text.parse().map_err(|_| ParseError {
                position: start,
                message: format!("malformed number `{text}`"),
            })?;
            if !v.is_finite() {
                return Err(ParseError {
                    position: start,
                    message: format!("number `{text}` is not finite"),
                });
            }
            out.push((start, Tok::Num(v)));
        } else if c.is_alphabetic() || c == '_' {
            let start = i;
            while i < chars.len() && (chars[i].is_alphanumeric() || chars[i] == '_') {
                i += 1;
            }
            out.push((start, Tok::Name(chars[start..i].iter().collect())));
        } else if "+-*/^(),".contains(c) {
            out.push((i, Tok::Op(c)));
            i += 1;
        } else {
            return Err(ParseError {
                position: i,
                message: format!("unexpected character `{c}`"),
            });
        }
    }
    Ok(out)
}

struct Parser<'a> {
    toks: Vec<(usize, Tok)>,
    pos: usize,
    end: usize,
    pool: &'a mut ExprPool,
    symbols: &'a HashMap<String, Symbol>,
    depth: usize,
}

impl Parser<'_> {
    fn peek(&self) -> Option<&Tok> {
        self.toks.get(self.pos).map(|t| &t.1)
    }

    fn here(&self) -> usize {
        self.toks.get(self.pos).map_or(self.end, |t| t.0)
    }

    fn err<T>(&self, position: usize, message: impl Into<String>) -> Result<T, ParseError> {
        Err(ParseError {
            position,
            message: message.into(),
        })
    }

    fn eat(&mut self, op: char) -> bool {
        if self.peek() == Some(&Tok::Op(op)) {
            self.pos += 1;
            true
        } else {
            false
        }
    }

    fn expr(&mut self) -> Result<NodeId, ParseError> {
        let mut lhs = self.term()?;
        loop {
            if self.eat('+') {
                let r = self.term()?;
                lhs = self.pool.add(lhs, r);
            } else if self.eat('-') {
                let r = self.term()?;
                lhs = self.pool.sub(lhs, r);
            } else {
                return Ok(lhs);
            }
        }
    }

    fn term(&mut self) -> Result<NodeId, ParseError> {
        let mut lhs = self.unary()?;
        loop {
            if self.eat('*') {
                let r = self.unary()?;
                lhs = self.pool.mul(lhs, r);
            } else if self.peek() == Some(&Tok::Op('/')) {
                let at = self.here();
                self.pos += 1;
                let r = self.unary()?;
                if self.pool.as_const(r) == Some(0.0) {
                    return self.err(at, "division by the constant zero");
                }
                lhs = self.pool.div(lhs, r);
            } else {
                return Ok(lhs);
            }
        }
    }

    fn enter(&mut self) -> Result<(), ParseError> {
        self.depth += 1;
        if self.depth > MAX_DEPTH {
            return self.err(
                self.here(),
                format!("expression nested deeper than {MAX_DEPTH}"),
            );
        }
        Ok(())
    }

    fn unary(&mut self) -> Result<NodeId, ParseError> {
        self.enter()?;
        let r = if self.eat('-') {
            let a = self.unary()?;
            Ok(self.pool.neg(a))
        } else if self.eat('+') {
            self.unary()
        } else {
            self.power()
        };
        self.depth -= 1;
        r
    }

    fn power(&mut self) -> Result<NodeId, ParseError> {
        let base = self.atom()?;
        if self.peek() != Some(&Tok::Op('^')) {
            return Ok(base);
        }
        let at = self.here();
        self.pos += 1;
        let exponent = self.unary()?;
        match self.pool.as_const(exponent) {
            Some(p) => {
                if self.pool.as_const(base) == Some(0.0) && p < 0.0 {
                    return self.err(at, "zero raised to a negative power");
                }
                Ok(self.pool.powf(base, p))
            }
            None => {
                // a^b = exp(b·log a), a > 0.
                let l = self.pool.func(Func::Log, base);
                let m = self.pool.mul(exponent, l);
                Ok(self.pool.func(Func::Exp, m))
            }
        }
    }

    fn atom(&mut self) -> Result<NodeId, ParseError> {
        let at = self.here();
        let Some(tok) = self.peek().cloned() else {
            return self.err(at, "unexpected end of expression");
        };
        self.pos += 1;
        match tok {
            Tok::Num(v) => Ok(self.pool.constant(v)),
            Tok::Op('(') => {
                self.enter()?;
                let e = self.expr()?;
                self.depth -= 1;
                if !self.eat(')') {
                    return self.err(self.here(), "expected `)`");
                }
                Ok(e)
            }
            Tok::Op(c) => self.err(at, format!("unexpected `{c}`")),
            Tok::Name(name) => {
                if self.peek() == Some(&Tok::Op('(')) {
                    let Some(f) = Func::from_name(&name) else {
                        return self.err(at, format!("unknown function `{name}`"));
                    };
                    self.pos += 1;
                    self.enter()?;
                    let a = self.expr()?;
                    self.depth -= 1;
                    if self.peek() == Some(&Tok::Op(',')) {
                        return self.err(self.here(), format!("`{name}` takes one argument"));
                    }
                    if !self.eat(')') {
                        return self.err(self.here(), "expected `)`");
                    }
                    if let Some(x) = self.pool.as_const(a)
                        && f.eval_f64(x).is_none_or(|v| !v.is_finite())
                    {
                        return self.err(
                            at,
                            format!("`{name}` of the constant {x} is undefined or overflows"),
                        );
                    }
                    return Ok(self.pool.func(f, a));
                }
                match self.symbols.get(&name) {
                    Some(Symbol::Var(k)) => Ok(self.pool.var(*k)),
                    Some(Symbol::Const(c)) => Ok(self.pool.constant(*c)),
                    Some(Symbol::Expr(e)) => Ok(*e),
                    None if name == "pi" => Ok(self.pool.constant(std::f64::consts::PI)),
                    None if Func::from_name(&name).is_some() => self.err(
                        at,
                        format!("function `{name}` needs an argument in parentheses"),
                    ),
                    None => self.err(at, format!("unknown name `{name}`")),
                }
            }
        }
    }
}

/// `src` with every name in `map` replaced by its value (wrapped in parentheses), the rest of
/// the text unchanged: how derived models copy an equation onto other variables.
pub fn substitute_names(src: &str, map: &HashMap<String, String>) -> Result<String, ParseError> {
    let chars: Vec<char> = src.chars().collect();
    let mut out = String::with_capacity(src.len());
    let mut copied = 0;
    for (start, tok) in tokenize(src)? {
        if let Tok::Name(name) = &tok
            && let Some(with) = map.get(name)
        {
            out.extend(&chars[copied..start]);
            out.push('(');
            out.push_str(with);
            out.push(')');
            copied = start + name.chars().count();
        }
    }
    out.extend(&chars[copied..]);
    Ok(out)
}

/// Parses one expression into `pool`.
pub fn parse_expression(
    src: &str,
    pool: &mut ExprPool,
    symbols: &HashMap<String, Symbol>,
) -> Result<NodeId, ParseError> {
    if src.chars().count() > MAX_EXPR_LEN {
        return Err(ParseError {
            position: MAX_EXPR_LEN,
            message: format!("expression longer than {MAX_EXPR_LEN} characters"),
        });
    }
    let toks = tokenize(src)?;
    let end = src.chars().count();
    if toks.is_empty() {
        return Err(ParseError {
            position: 0,
            message: "empty expression".into(),
        });
    }
    let mut p = Parser {
        toks,
        pos: 0,
        end,
        pool,
        symbols,
        depth: 0,
    };
    let e = p.expr()?;
    if p.pos < p.toks.len() {
        let at = p.here();
        let what = match &p.toks[p.pos].1 {
            Tok::Num(v) => format!("number {v}"),
            Tok::Name(n) => format!("name `{n}`"),
            Tok::Op(c) => format!("`{c}`"),
        };
        return Err(ParseError {
            position: at,
            message: format!("unexpected {what} (missing operator?)"),
        });
    }
    Ok(e)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn syms() -> HashMap<String, Symbol> {
        [
            ("x".to_string(), Symbol::Var(0)),
            ("y".to_string(), Symbol::Var(1)),
            ("k".to_string(), Symbol::Const(2.0)),
        ]
        .into_iter()
        .collect()
    }

    /// Whole names only (not `x` inside `xx` or `exp`), numbers like `2e-3` untouched, and the
    /// result parses to the substituted value.
    #[test]
    fn substitute_names_replaces_whole_names() {
        let map: HashMap<String, String> = [
            ("x".to_string(), "y - 1".to_string()),
            ("xx".to_string(), "0".to_string()),
        ]
        .into_iter()
        .collect();
        let out = substitute_names("exp(x)*2e-3 + xx + x^2", &map).unwrap();
        assert_eq!(out, "exp((y - 1))*2e-3 + (0) + (y - 1)^2");
        let v = eval(&out, 0.0, 3.0);
        assert!((v - (2f64.exp() * 2e-3 + 4.0)).abs() < 1e-12);
        assert!(substitute_names("x $ 1", &map).is_err());
    }

    fn eval(src: &str, x: f64, y: f64) -> f64 {
        let mut pool = ExprPool::new();
        let e = parse_expression(src, &mut pool, &syms()).unwrap();
        let tape = super::super::tape::Tape::compile(&pool, &[e]);
        let mut out = [0.0];
        tape.eval(&[x, y], &mut tape.workspace(), &mut out).unwrap();
        out[0]
    }

    #[test]
    fn precedence_and_associativity() {
        assert_eq!(eval("1 + 2 * 3", 0.0, 0.0), 7.0);
        assert_eq!(eval("-x^2", 3.0, 0.0), -9.0);
        assert_eq!(eval("2^3^2", 0.0, 0.0), 512.0);
        assert_eq!(eval("2^-1", 0.0, 0.0), 0.5);
        assert_eq!(eval("8 / 4 / 2", 0.0, 0.0), 1.0);
        assert_eq!(eval("x - y - 1", 5.0, 2.0), 2.0);
        assert_eq!(eval("k*x", 1.5, 0.0), 3.0);
        assert!((eval("sin(pi/2) + 1e-1 + .5", 0.0, 0.0) - 1.6).abs() < 1e-15);
        assert!((eval("x^y", 2.0, 0.5) - 2f64.sqrt()).abs() < 1e-15);
        assert!((eval("x^1.5", 4.0, 0.0) - 8.0).abs() < 1e-14);
    }

    #[test]
    fn errors_carry_positions() {
        let cases = [
            ("x +", 3, "end of expression"),
            ("x + * y", 4, "unexpected `*`"),
            ("2 x", 2, "missing operator"),
            ("foo(x)", 0, "unknown function `foo`"),
            ("z + 1", 0, "unknown name `z`"),
            ("(x + 1", 6, "expected `)`"),
            ("x # y", 2, "unexpected character"),
            ("1e999", 0, "not finite"),
            ("x / 0", 2, "division by the constant zero"),
            ("sqrt(-1)", 0, "undefined"),
            ("sin", 0, "needs an argument"),
            ("", 0, "empty"),
            ("atan(x, y)", 6, "one argument"),
        ];
        for (src, pos, msg) in cases {
            let mut pool = ExprPool::new();
            let e = parse_expression(src, &mut pool, &syms()).unwrap_err();
            assert!(e.message.contains(msg), "{src}: {e:?}");
            assert_eq!(e.position, pos, "{src}: {e:?}");
        }
        let deep = "(".repeat(300) + "x" + &")".repeat(300);
        let mut pool = ExprPool::new();
        assert!(
            parse_expression(&deep, &mut pool, &syms())
                .unwrap_err()
                .message
                .contains("nested")
        );
    }
}
