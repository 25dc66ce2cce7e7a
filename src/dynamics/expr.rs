//! Expressions as a hash-consed DAG with simplifying constructors and symbolic derivatives.
//!
//! Every node is stored once ([`ExprPool`] deduplicates structurally equal nodes), so common
//! subexpressions of f and of its derivatives are shared, and derivative tapes stay small.
//! Constructors fold constants and prune zeros and ones; constants are folded in f64
//! (round-to-nearest): the model *is* the folded expression, its constants are f64 numbers.

use std::collections::HashMap;

/// Index of a node in its pool.
pub type NodeId = u32;

/// Elementary functions of the model language.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Func {
    Sqrt,
    Exp,
    Log,
    Sin,
    Cos,
    Tan,
    Atan,
    Tanh,
    Sinh,
    Cosh,
    /// Non-smooth: its derivative is `sign`, whose derivative is a Dirac at 0 ([`Func::KinkAt0`]).
    Abs,
    /// `sign(a)` ∈ {−1, 0, 1}; as an interval `[−1, 1]` when the argument contains 0.
    Sign,
    /// Derivative of `sign`: 0 away from 0; as an interval the whole line when the argument
    /// contains 0, so Taylor remainders across a kink of `abs` are never under-approximated.
    KinkAt0,
}

impl Func {
    pub fn name(self) -> &'static str {
        match self {
            Func::Sqrt => "sqrt",
            Func::Exp => "exp",
            Func::Log => "log",
            Func::Sin => "sin",
            Func::Cos => "cos",
            Func::Tan => "tan",
            Func::Atan => "atan",
            Func::Tanh => "tanh",
            Func::Sinh => "sinh",
            Func::Cosh => "cosh",
            Func::Abs => "abs",
            Func::Sign => "sign",
            Func::KinkAt0 => "kink",
        }
    }

    /// The functions a model may call by name.
    pub fn from_name(s: &str) -> Option<Func> {
        Some(match s {
            "sqrt" => Func::Sqrt,
            "exp" => Func::Exp,
            "log" | "ln" => Func::Log,
            "sin" => Func::Sin,
            "cos" => Func::Cos,
            "tan" => Func::Tan,
            "atan" => Func::Atan,
            "tanh" => Func::Tanh,
            "sinh" => Func::Sinh,
            "cosh" => Func::Cosh,
            "abs" => Func::Abs,
            _ => return None,
        })
    }

    /// f64 value; `None` outside the domain (sqrt of a negative, log of a non-positive).
    pub fn eval_f64(self, x: f64) -> Option<f64> {
        Some(match self {
            Func::Sqrt if x < 0.0 => return None,
            Func::Sqrt => x.sqrt(),
            Func::Exp => x.exp(),
            Func::Log if x <= 0.0 => return None,
            Func::Log => x.ln(),
            Func::Sin => x.sin(),
            Func::Cos => x.cos(),
            Func::Tan => x.tan(),
            Func::Atan => x.atan(),
            Func::Tanh => x.tanh(),
            Func::Sinh => x.sinh(),
            Func::Cosh => x.cosh(),
            Func::Abs => x.abs(),
            Func::Sign => {
                if x > 0.0 {
                    1.0
                } else if x < 0.0 {
                    -1.0
                } else {
                    0.0
                }
            }
            Func::KinkAt0 => 0.0,
        })
    }
}

/// One DAG node. Constants are stored by their bit pattern so nodes can be hashed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Node {
    Const(u64),
    /// Variable `z_k` of the stacked vector `z = [x; u; w]`.
    Var(u32),
    Add(NodeId, NodeId),
    Mul(NodeId, NodeId),
    Neg(NodeId),
    Div(NodeId, NodeId),
    PowI(NodeId, i32),
    /// Constant real exponent (bit pattern), base must be ≥ 0.
    PowF(NodeId, u64),
    Func(Func, NodeId),
}

/// Error of expression construction (non-finite constant folding) or size.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExprError {
    #[error("expression graph exceeds {0} nodes")]
    TooLarge(usize),
}

/// Most nodes a pool may hold (f and all derivatives of a model together).
pub const MAX_NODES: usize = 2_000_000;

/// A hash-consed expression DAG.
#[derive(Debug, Clone, Default)]
pub struct ExprPool {
    nodes: Vec<Node>,
    index: HashMap<Node, NodeId>,
    /// Sorted variable indices each node depends on.
    deps: Vec<Vec<u32>>,
    /// Length of the longest path to a leaf (bounds the recursion of `derivative`).
    depth: Vec<u32>,
    derivative_memo: HashMap<(NodeId, u32), NodeId>,
    overflow: bool,
}

// Guards like `if x == 0.0` read better than float literal patterns and say that −0 matches.
#[allow(clippy::redundant_guards)]
impl ExprPool {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    pub fn node(&self, id: NodeId) -> Node {
        self.nodes[id as usize]
    }

    /// Longest path from `id` to a leaf.
    pub fn depth(&self, id: NodeId) -> u32 {
        self.depth[id as usize]
    }

    /// Variables node `id` depends on (sorted).
    pub fn deps(&self, id: NodeId) -> &[u32] {
        &self.deps[id as usize]
    }

    /// `Err` once the pool has exceeded [`MAX_NODES`] (construction saturates instead of
    /// panicking; check after building).
    pub fn check_size(&self) -> Result<(), ExprError> {
        if self.overflow {
            Err(ExprError::TooLarge(MAX_NODES))
        } else {
            Ok(())
        }
    }

    fn intern(&mut self, n: Node) -> NodeId {
        if let Some(&id) = self.index.get(&n) {
            return id;
        }
        if self.nodes.len() >= MAX_NODES {
            self.overflow = true;
            // Saturate: return a zero constant so callers terminate; check_size reports it.
            return self
                .index
                .get(&Node::Const(0f64.to_bits()))
                .copied()
                .unwrap_or(0);
        }
        let id = self.nodes.len() as NodeId;
        let deps = match n {
            Node::Const(_) => Vec::new(),
            Node::Var(k) => vec![k],
            Node::Add(a, b) | Node::Mul(a, b) | Node::Div(a, b) => {
                merge_sorted(&self.deps[a as usize], &self.deps[b as usize])
            }
            Node::Neg(a) | Node::PowI(a, _) | Node::PowF(a, _) | Node::Func(_, a) => {
                self.deps[a as usize].clone()
            }
        };
        let depth = match n {
            Node::Const(_) | Node::Var(_) => 0,
            Node::Add(a, b) | Node::Mul(a, b) | Node::Div(a, b) => {
                1 + self.depth[a as usize].max(self.depth[b as usize])
            }
            Node::Neg(a) | Node::PowI(a, _) | Node::PowF(a, _) | Node::Func(_, a) => {
                1 + self.depth[a as usize]
            }
        };
        self.nodes.push(n);
        self.deps.push(deps);
        self.depth.push(depth);
        self.index.insert(n, id);
        id
    }

    /// The constant value of a node, if it is a constant.
    pub fn as_const(&self, id: NodeId) -> Option<f64> {
        match self.nodes[id as usize] {
            Node::Const(b) => Some(f64::from_bits(b)),
            _ => None,
        }
    }

    /// A constant. Non-finite values are the caller's error to prevent (the parser rejects them).
    pub fn constant(&mut self, c: f64) -> NodeId {
        let c = if c == 0.0 { 0.0 } else { c }; // fold −0 into +0
        self.intern(Node::Const(c.to_bits()))
    }

    pub fn var(&mut self, k: u32) -> NodeId {
        self.intern(Node::Var(k))
    }

    fn fold(&mut self, v: f64, fallback: Node) -> NodeId {
        if v.is_finite() {
            self.constant(v)
        } else {
            self.intern(fallback)
        }
    }

    pub fn add(&mut self, a: NodeId, b: NodeId) -> NodeId {
        match (self.as_const(a), self.as_const(b)) {
            (Some(x), Some(y)) => self.fold(x + y, Node::Add(a.min(b), a.max(b))),
            (Some(x), _) if x == 0.0 => b,
            (_, Some(y)) if y == 0.0 => a,
            _ => {
                if let Node::Neg(nb) = self.node(b)
                    && nb == a
                {
                    return self.constant(0.0);
                }
                if let Node::Neg(na) = self.node(a)
                    && na == b
                {
                    return self.constant(0.0);
                }
                self.intern(Node::Add(a.min(b), a.max(b)))
            }
        }
    }

    pub fn sub(&mut self, a: NodeId, b: NodeId) -> NodeId {
        if a == b {
            return self.constant(0.0);
        }
        let nb = self.neg(b);
        self.add(a, nb)
    }

    pub fn mul(&mut self, a: NodeId, b: NodeId) -> NodeId {
        match (self.as_const(a), self.as_const(b)) {
            (Some(x), Some(y)) => self.fold(x * y, Node::Mul(a.min(b), a.max(b))),
            (Some(x), _) | (_, Some(x)) if x == 0.0 => self.constant(0.0),
            (Some(x), _) if x == 1.0 => b,
            (_, Some(y)) if y == 1.0 => a,
            (Some(x), _) if x == -1.0 => self.neg(b),
            (_, Some(y)) if y == -1.0 => self.neg(a),
            _ if a == b => self.powi(a, 2),
            _ => self.intern(Node::Mul(a.min(b), a.max(b))),
        }
    }

    pub fn neg(&mut self, a: NodeId) -> NodeId {
        match self.node(a) {
            Node::Const(b) => self.constant(-f64::from_bits(b)),
            Node::Neg(x) => x,
            _ => self.intern(Node::Neg(a)),
        }
    }

    pub fn div(&mut self, a: NodeId, b: NodeId) -> NodeId {
        match (self.as_const(a), self.as_const(b)) {
            (Some(x), _) if x == 0.0 => self.constant(0.0),
            (_, Some(y)) if y == 1.0 => a,
            (_, Some(y)) if y == -1.0 => self.neg(a),
            (Some(x), Some(y)) => self.fold(x / y, Node::Div(a, b)),
            _ if a == b => self.constant(1.0),
            _ => self.intern(Node::Div(a, b)),
        }
    }

    pub fn powi(&mut self, a: NodeId, n: i32) -> NodeId {
        match (n, self.as_const(a)) {
            (0, _) => self.constant(1.0),
            (1, _) => a,
            (_, Some(x)) => self.fold(x.powi(n), Node::PowI(a, n)),
            _ => match self.node(a) {
                Node::PowI(b, m) if (m as i64 * n as i64).abs() <= i32::MAX as i64 => {
                    self.powi(b, m * n)
                }
                _ => self.intern(Node::PowI(a, n)),
            },
        }
    }

    /// `a^p` for a constant real exponent; integer `p` becomes [`Self::powi`].
    pub fn powf(&mut self, a: NodeId, p: f64) -> NodeId {
        if p == p.trunc() && p.abs() <= 1e6 {
            return self.powi(a, p as i32);
        }
        if p == 0.5 {
            return self.func(Func::Sqrt, a);
        }
        match self.as_const(a) {
            Some(x) if x >= 0.0 => self.fold(x.powf(p), Node::PowF(a, p.to_bits())),
            _ => self.intern(Node::PowF(a, p.to_bits())),
        }
    }

    pub fn func(&mut self, f: Func, a: NodeId) -> NodeId {
        if let Some(x) = self.as_const(a)
            && let Some(v) = f.eval_f64(x)
            && v.is_finite()
        {
            return self.constant(v);
        }
        self.intern(Node::Func(f, a))
    }

    /// `∂e/∂z_k` (memoised). Zero whenever `e` does not depend on `z_k`.
    pub fn derivative(&mut self, e: NodeId, k: u32) -> NodeId {
        if self.deps[e as usize].binary_search(&k).is_err() {
            return self.constant(0.0);
        }
        if let Some(&d) = self.derivative_memo.get(&(e, k)) {
            return d;
        }
        let d = match self.node(e) {
            Node::Const(_) => self.constant(0.0),
            Node::Var(j) => self.constant(if j == k { 1.0 } else { 0.0 }),
            Node::Add(a, b) => {
                let (da, db) = (self.derivative(a, k), self.derivative(b, k));
                self.add(da, db)
            }
            Node::Mul(a, b) => {
                let (da, db) = (self.derivative(a, k), self.derivative(b, k));
                let (x, y) = (self.mul(da, b), self.mul(a, db));
                self.add(x, y)
            }
            Node::Neg(a) => {
                let da = self.derivative(a, k);
                self.neg(da)
            }
            Node::Div(a, b) => {
                // (a/b)' = (a' − (a/b)·b') / b
                let (da, db) = (self.derivative(a, k), self.derivative(b, k));
                let q = self.mul(e, db);
                let num = self.sub(da, q);
                self.div(num, b)
            }
            Node::PowI(a, n) => {
                let da = self.derivative(a, k);
                let p = self.powi(a, n - 1);
                let c = self.constant(n as f64);
                let t = self.mul(c, p);
                self.mul(t, da)
            }
            Node::PowF(a, pb) => {
                let p = f64::from_bits(pb);
                let da = self.derivative(a, k);
                let pw = self.powf(a, p - 1.0);
                let c = self.constant(p);
                let t = self.mul(c, pw);
                self.mul(t, da)
            }
            Node::Func(f, a) => {
                let da = self.derivative(a, k);
                let outer = match f {
                    Func::Sqrt => {
                        // 1 / (2 sqrt a)
                        let two = self.constant(2.0);
                        let den = self.mul(two, e);
                        let one = self.constant(1.0);
                        self.div(one, den)
                    }
                    Func::Exp => e,
                    Func::Log => {
                        let one = self.constant(1.0);
                        self.div(one, a)
                    }
                    Func::Sin => self.func(Func::Cos, a),
                    Func::Cos => {
                        let s = self.func(Func::Sin, a);
                        self.neg(s)
                    }
                    Func::Tan => {
                        let one = self.constant(1.0);
                        let sq = self.powi(e, 2);
                        self.add(one, sq)
                    }
                    Func::Atan => {
                        let one = self.constant(1.0);
                        let sq = self.powi(a, 2);
                        let den = self.add(one, sq);
                        self.div(one, den)
                    }
                    Func::Tanh => {
                        let one = self.constant(1.0);
                        let sq = self.powi(e, 2);
                        self.sub(one, sq)
                    }
                    Func::Sinh => self.func(Func::Cosh, a),
                    Func::Cosh => self.func(Func::Sinh, a),
                    Func::Abs => self.func(Func::Sign, a),
                    Func::Sign => self.func(Func::KinkAt0, a),
                    Func::KinkAt0 => self.func(Func::KinkAt0, a),
                };
                self.mul(outer, da)
            }
        };
        self.derivative_memo.insert((e, k), d);
        d
    }

    /// `e` with every variable `z_k` replaced by `replacement(k)` (`None`: kept), rebuilt
    /// through the simplifying constructors.
    pub fn substitute(
        &mut self,
        e: NodeId,
        replacement: &dyn Fn(&mut ExprPool, u32) -> Option<NodeId>,
    ) -> NodeId {
        let mut memo = HashMap::new();
        self.substitute_memo(e, replacement, &mut memo)
    }

    fn substitute_memo(
        &mut self,
        e: NodeId,
        replacement: &dyn Fn(&mut ExprPool, u32) -> Option<NodeId>,
        memo: &mut HashMap<NodeId, NodeId>,
    ) -> NodeId {
        if let Some(&r) = memo.get(&e) {
            return r;
        }
        let mut sub = |pool: &mut ExprPool, a: NodeId| pool.substitute_memo(a, replacement, memo);
        let r = match self.node(e) {
            Node::Const(_) => e,
            Node::Var(k) => replacement(self, k).unwrap_or(e),
            Node::Add(a, b) => {
                let (a, b) = (sub(self, a), sub(self, b));
                self.add(a, b)
            }
            Node::Mul(a, b) => {
                let (a, b) = (sub(self, a), sub(self, b));
                self.mul(a, b)
            }
            Node::Div(a, b) => {
                let (a, b) = (sub(self, a), sub(self, b));
                self.div(a, b)
            }
            Node::Neg(a) => {
                let a = sub(self, a);
                self.neg(a)
            }
            Node::PowI(a, n) => {
                let a = sub(self, a);
                self.powi(a, n)
            }
            Node::PowF(a, p) => {
                let a = sub(self, a);
                self.powf(a, f64::from_bits(p))
            }
            Node::Func(f, a) => {
                let a = sub(self, a);
                self.func(f, a)
            }
        };
        memo.insert(e, r);
        r
    }

    /// Is `e` affine in all variables (every first derivative constant)?
    pub fn is_affine(&mut self, e: NodeId) -> bool {
        let deps = self.deps[e as usize].clone();
        deps.into_iter().all(|k| {
            let d = self.derivative(e, k);
            self.as_const(d).is_some()
        })
    }

    /// A readable rendering (for error messages and debugging), with variable names.
    pub fn render(&self, e: NodeId, names: &[String]) -> String {
        let r = |id: NodeId| self.render(id, names);
        match self.node(e) {
            Node::Const(b) => format!("{}", f64::from_bits(b)),
            Node::Var(k) => names
                .get(k as usize)
                .cloned()
                .unwrap_or_else(|| format!("z{k}")),
            Node::Add(a, b) => format!("({} + {})", r(a), r(b)),
            Node::Mul(a, b) => format!("({} * {})", r(a), r(b)),
            Node::Neg(a) => format!("(-{})", r(a)),
            Node::Div(a, b) => format!("({} / {})", r(a), r(b)),
            Node::PowI(a, n) => format!("({}^{n})", r(a)),
            Node::PowF(a, p) => format!("({}^{})", r(a), f64::from_bits(p)),
            Node::Func(f, a) => format!("{}({})", f.name(), r(a)),
        }
    }
}

fn merge_sorted(a: &[u32], b: &[u32]) -> Vec<u32> {
    let mut out = Vec::with_capacity(a.len() + b.len());
    let (mut i, mut j) = (0, 0);
    while i < a.len() && j < b.len() {
        match a[i].cmp(&b[j]) {
            std::cmp::Ordering::Less => {
                out.push(a[i]);
                i += 1;
            }
            std::cmp::Ordering::Greater => {
                out.push(b[j]);
                j += 1;
            }
            std::cmp::Ordering::Equal => {
                out.push(a[i]);
                i += 1;
                j += 1;
            }
        }
    }
    out.extend_from_slice(&a[i..]);
    out.extend_from_slice(&b[j..]);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constructors_simplify() {
        let mut p = ExprPool::new();
        let x = p.var(0);
        let zero = p.constant(0.0);
        let one = p.constant(1.0);
        assert_eq!(p.add(x, zero), x);
        assert_eq!(p.mul(x, one), x);
        assert_eq!(p.mul(x, zero), zero);
        assert_eq!(p.sub(x, x), zero);
        let two = p.constant(2.0);
        let three = p.constant(3.0);
        let five = p.add(two, three);
        assert_eq!(p.as_const(five), Some(5.0));
        let nx = p.neg(x);
        assert_eq!(p.neg(nx), x);
        // Hash-consing: x·2 and 2·x are one node.
        let a = p.mul(x, two);
        let b = p.mul(two, x);
        assert_eq!(a, b);
    }

    #[test]
    fn derivatives_by_hand() {
        let mut p = ExprPool::new();
        let x = p.var(0);
        let y = p.var(1);
        // f = x² y + sin(x)  → f_x = 2xy + cos x, f_y = x², f_xy = 2x, f_yy = 0.
        let x2 = p.powi(x, 2);
        let t = p.mul(x2, y);
        let s = p.func(Func::Sin, x);
        let f = p.add(t, s);
        let fy = p.derivative(f, 1);
        assert_eq!(fy, x2);
        let fyy = p.derivative(fy, 1);
        assert_eq!(p.as_const(fyy), Some(0.0));
        let fx = p.derivative(f, 0);
        let fxy = p.derivative(fx, 1);
        let two = p.constant(2.0);
        assert_eq!(fxy, p.mul(two, x));
        assert!(!p.is_affine(f));
        let lin = p.add(x, y);
        assert!(p.is_affine(lin));
        assert_eq!(p.deps(f), &[0, 1]);
    }
}
