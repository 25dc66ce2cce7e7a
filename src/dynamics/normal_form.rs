//! A canonical form for deciding that an expression is identically zero: expressions expanded
//! into Laurent polynomials over *atoms* (variables, elementary functions of canonical
//! arguments, real powers and reciprocals of sums), with the parity of odd and even functions
//! applied (`sin(−a) = −sin(a)`, `cos(−a) = cos(a)`).
//!
//! A zero normal form proves that the expression is identically zero wherever it is defined,
//! with one stated caveat: every rewrite is an identity of real functions, but coefficients
//! are combined in f64. Sums are exact when they cancel (two f64 numbers add to zero only if
//! they are exact negatives); products and reciprocals of constants are rounded (relative
//! error 2⁻⁵³ each), so two coefficients whose real values differ in the last bit can cancel.
//! Zero therefore means "zero up to the rounding of constant products", far below what any
//! f64 evaluation of the dynamics resolves. Rounding more often works the other way, leaving
//! a tiny non-zero coefficient (`(1/3)·3`): such forms are undecided, and callers fall back
//! to interval evaluation. The form does not know `sin² + cos² = 1`, `exp(a)exp(b) = exp(a + b)` and similar; those are
//! undecided too.

use std::collections::{BTreeMap, HashMap};

use super::expr::{ExprPool, Func, Node, NodeId};

/// Most terms a normal form may have before it is given up (expansion can blow up).
pub const MAX_TERMS: usize = 4096;
/// Largest integer power expanded (higher powers of sums become atoms).
const MAX_EXPANDED_POWER: i32 = 12;

/// A monomial: atoms with non-zero integer exponents, sorted by atom.
type Monomial = Vec<(u32, i32)>;

/// A Laurent polynomial over atoms, coefficients as f64 bit patterns in canonical order.
#[derive(Debug, Clone, PartialEq, Default)]
struct Poly {
    terms: BTreeMap<Monomial, f64>,
}

/// Hashable key of a polynomial (for atoms whose argument is a polynomial).
type PolyKey = Vec<(Monomial, u64)>;

#[derive(Debug, Clone, PartialEq, Eq, Hash)]
enum Atom {
    Var(u32),
    Func(Func, PolyKey),
    PowF(PolyKey, u64),
    /// `1/p` of a polynomial with more than one term.
    Reciprocal(PolyKey),
}

impl Poly {
    fn constant(c: f64) -> Poly {
        let mut terms = BTreeMap::new();
        if c != 0.0 {
            terms.insert(Vec::new(), c);
        }
        Poly { terms }
    }

    fn monomial(m: Monomial, c: f64) -> Poly {
        let mut terms = BTreeMap::new();
        if c != 0.0 {
            terms.insert(m, c);
        }
        Poly { terms }
    }

    fn is_zero(&self) -> bool {
        self.terms.is_empty()
    }

    fn as_constant(&self) -> Option<f64> {
        match self.terms.len() {
            0 => Some(0.0),
            1 => self.terms.get(&Vec::new()).copied(),
            _ => None,
        }
    }

    fn key(&self) -> PolyKey {
        self.terms
            .iter()
            .map(|(m, c)| (m.clone(), c.to_bits()))
            .collect()
    }

    fn add_term(&mut self, m: Monomial, c: f64) {
        let entry = self.terms.entry(m).or_insert(0.0);
        *entry += c;
        if *entry == 0.0 {
            let zero: Vec<Monomial> = self
                .terms
                .iter()
                .filter(|(_, v)| **v == 0.0)
                .map(|(k, _)| k.clone())
                .collect();
            for k in zero {
                self.terms.remove(&k);
            }
        }
    }

    fn add(&self, other: &Poly) -> Poly {
        let mut out = self.clone();
        for (m, c) in &other.terms {
            out.add_term(m.clone(), *c);
        }
        out
    }

    fn scale(&self, s: f64) -> Poly {
        let mut out = Poly::default();
        for (m, c) in &self.terms {
            out.add_term(m.clone(), c * s);
        }
        out
    }

    fn mul(&self, other: &Poly) -> Option<Poly> {
        if self.terms.len().saturating_mul(other.terms.len()) > 4 * MAX_TERMS {
            return None;
        }
        let mut out = Poly::default();
        for (ma, ca) in &self.terms {
            for (mb, cb) in &other.terms {
                out.add_term(multiply_monomials(ma, mb), ca * cb);
            }
        }
        (out.terms.len() <= MAX_TERMS).then_some(out)
    }

    /// The single term `c·m`, if there is exactly one.
    fn single_term(&self) -> Option<(&Monomial, f64)> {
        (self.terms.len() == 1).then(|| {
            let (m, c) = self.terms.iter().next().expect("one term");
            (m, *c)
        })
    }

    /// Sign making the form canonical under negation: the sign of the first coefficient.
    fn leading_negative(&self) -> bool {
        self.terms.values().next().is_some_and(|c| *c < 0.0)
    }
}

fn multiply_monomials(a: &Monomial, b: &Monomial) -> Monomial {
    let mut out: BTreeMap<u32, i32> = a.iter().copied().collect();
    for &(atom, e) in b {
        *out.entry(atom).or_insert(0) += e;
    }
    out.into_iter().filter(|(_, e)| *e != 0).collect()
}

/// Parity of an elementary function: `Some(true)` odd, `Some(false)` even, `None` neither.
fn parity(f: Func) -> Option<bool> {
    match f {
        Func::Sin | Func::Tan | Func::Atan | Func::Tanh | Func::Sinh | Func::Sign => Some(true),
        Func::Cos | Func::Cosh | Func::Abs | Func::KinkAt0 => Some(false),
        Func::Sqrt | Func::Exp | Func::Log => None,
    }
}

/// Builds normal forms of nodes of one pool (memoised across calls).
pub struct Normalizer<'a> {
    pool: &'a ExprPool,
    atoms: HashMap<Atom, u32>,
    memo: HashMap<NodeId, Option<Poly>>,
}

impl<'a> Normalizer<'a> {
    pub fn new(pool: &'a ExprPool) -> Normalizer<'a> {
        Normalizer {
            pool,
            atoms: HashMap::new(),
            memo: HashMap::new(),
        }
    }

    /// `Some(true)`: `e` is identically zero (proved); `Some(false)`: its normal form is not
    /// zero (the expression may still be zero through an identity the form does not know, or
    /// through rounded constants); `None`: the form grew beyond [`MAX_TERMS`].
    pub fn is_identically_zero(&mut self, e: NodeId) -> Option<bool> {
        self.normal_form(e).map(|p| p.is_zero())
    }

    fn atom(&mut self, a: Atom) -> u32 {
        let next = self.atoms.len() as u32;
        *self.atoms.entry(a).or_insert(next)
    }

    fn atom_poly(&mut self, a: Atom) -> Poly {
        let id = self.atom(a);
        Poly::monomial(vec![(id, 1)], 1.0)
    }

    fn normal_form(&mut self, e: NodeId) -> Option<Poly> {
        if let Some(p) = self.memo.get(&e) {
            return p.clone();
        }
        let p = self.build(e);
        self.memo.insert(e, p.clone());
        p
    }

    fn reciprocal(&mut self, p: &Poly) -> Option<Poly> {
        if let Some((m, c)) = p.single_term() {
            let inv: Monomial = m.iter().map(|&(a, e)| (a, -e)).collect();
            return Some(Poly::monomial(inv, 1.0 / c));
        }
        if p.is_zero() {
            return None; // 1/0: leave to interval evaluation
        }
        // Canonical under negation: 1/(−q) = −1/q.
        if p.leading_negative() {
            let q = p.scale(-1.0);
            return Some(self.atom_poly(Atom::Reciprocal(q.key())).scale(-1.0));
        }
        Some(self.atom_poly(Atom::Reciprocal(p.key())))
    }

    fn power(&mut self, a: &Poly, n: i32) -> Option<Poly> {
        if let Some((m, c)) = a.single_term() {
            let powered: Monomial = m.iter().map(|&(atom, e)| (atom, e * n)).collect();
            return Some(Poly::monomial(powered, c.powi(n)));
        }
        let base = if n < 0 {
            self.reciprocal(a)?
        } else {
            a.clone()
        };
        let k = n.unsigned_abs() as i32;
        if k > MAX_EXPANDED_POWER {
            return None;
        }
        let mut out = Poly::constant(1.0);
        for _ in 0..k {
            out = out.mul(&base)?;
        }
        Some(out)
    }

    fn build(&mut self, e: NodeId) -> Option<Poly> {
        Some(match self.pool.node(e) {
            Node::Const(b) => Poly::constant(f64::from_bits(b)),
            Node::Var(k) => self.atom_poly(Atom::Var(k)),
            Node::Add(a, b) => {
                let (a, b) = (self.normal_form(a)?, self.normal_form(b)?);
                let s = a.add(&b);
                if s.terms.len() > MAX_TERMS {
                    return None;
                }
                s
            }
            Node::Mul(a, b) => {
                let (a, b) = (self.normal_form(a)?, self.normal_form(b)?);
                a.mul(&b)?
            }
            Node::Neg(a) => self.normal_form(a)?.scale(-1.0),
            Node::Div(a, b) => {
                let (a, b) = (self.normal_form(a)?, self.normal_form(b)?);
                let r = self.reciprocal(&b)?;
                a.mul(&r)?
            }
            Node::PowI(a, n) => {
                let a = self.normal_form(a)?;
                self.power(&a, n)?
            }
            Node::PowF(a, p) => {
                let a = self.normal_form(a)?;
                self.atom_poly(Atom::PowF(a.key(), p))
            }
            Node::Func(f, a) => {
                let a = self.normal_form(a)?;
                if let Some(c) = a.as_constant() {
                    // Constant arguments the pool did not fold (a non-finite value): an atom.
                    return Some(self.atom_poly(Atom::Func(f, Poly::constant(c).key())));
                }
                match parity(f) {
                    Some(odd) if a.leading_negative() => {
                        let g = self.atom_poly(Atom::Func(f, a.scale(-1.0).key()));
                        if odd { g.scale(-1.0) } else { g }
                    }
                    _ => self.atom_poly(Atom::Func(f, a.key())),
                }
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::ModelSpec;

    fn zero_of(dynamics: &[&str], residual: impl Fn(&mut ExprPool, &[NodeId]) -> NodeId) -> bool {
        let spec = ModelSpec {
            name: None,
            description: None,
            states: (0..dynamics.len()).map(|i| format!("x{i}")).collect(),
            inputs: vec!["u".into()],
            disturbances: vec![],
            parameters: [("c".to_string(), 0.3)].into_iter().collect(),
            definitions: vec![],
            dynamics: dynamics.iter().map(|s| s.to_string()).collect(),
        };
        let mut eq = spec.equations().unwrap();
        let r = residual(&mut eq.pool, &eq.f);
        Normalizer::new(&eq.pool).is_identically_zero(r).unwrap()
    }

    #[test]
    fn rotation_residual_of_the_car_is_zero() {
        // ẋ1 = x0 cos(x2), ẋ2 = x0 sin(x2): ∂f1/∂x2 + f2 ≡ 0.
        assert!(zero_of(&["u", "x0*cos(x3)", "x0*sin(x3)", "u"], |p, f| {
            let d = p.derivative(f[1], 3);
            p.add(d, f[2])
        }));
        // With a drag term in the second component the residual is −c·x1, not zero.
        assert!(!zero_of(
            &["u", "x0*cos(x3)", "x0*sin(x3) - c*x1", "u"],
            |p, f| {
                let d = p.derivative(f[1], 3);
                p.add(d, f[2])
            }
        ));
    }

    #[test]
    fn parity_and_expansion() {
        // sin(−x0)·(x1 + 1)² + sin(x0)·(x1² + 2 x1 + 1) ≡ 0.
        assert!(zero_of(
            &["sin(-x0)*(x1 + 1)^2 + sin(x0)*(x1^2 + 2*x1 + 1)", "0"],
            |_, f| f[0]
        ));
        // cos(x1 − x0) − cos(x0 − x1) ≡ 0 (even), tan(x1 − x0) + tan(x0 − x1) ≡ 0 (odd).
        assert!(zero_of(
            &["cos(x1 - x0) - cos(x0 - x1)", "tan(x1 - x0) + tan(x0 - x1)"],
            |p, f| {
                let s = p.powi(f[0], 2);
                p.add(s, f[1])
            }
        ));
        // Reciprocals: x0/(x1 − x0) + x0/(x0 − x1) ≡ 0; x0/(2 x1) − 0.5 x0/x1 ≡ 0.
        assert!(zero_of(
            &["x0/(x1 - x0) + x0/(x0 - x1)", "x0/(2*x1) - 0.5*x0/x1"],
            |p, f| { p.add(f[0], f[1]) }
        ));
        // exp is neither odd nor even: exp(−x0) + exp(x0) is not decided zero.
        assert!(!zero_of(&["exp(-x0) - exp(x0)", "0"], |_, f| f[0]));
        // sin² + cos² − 1 is an identity the form does not know: undecided (not zero).
        assert!(!zero_of(&["sin(x0)^2 + cos(x0)^2 - 1", "0"], |_, f| f[0]));
    }
}
