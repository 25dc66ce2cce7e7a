//! Compiled evaluation tapes: the nodes an output set needs, in topological order, evaluated
//! into a reusable workspace over any [`Scalar`] (f64 or outward-rounded [`Interval`]).

use super::expr::{ExprPool, Func, Node, NodeId};
use crate::sets::Interval;

/// Number types a tape can be evaluated over.
pub trait Scalar: Copy + std::fmt::Debug {
    fn from_f64(c: f64) -> Self;
    fn add(self, o: Self) -> Self;
    fn mul(self, o: Self) -> Self;
    fn neg(self) -> Self;
    fn div(self, o: Self) -> Self;
    fn powi(self, n: i32) -> Self;
    /// `None` outside the domain (negative base).
    fn powf(self, p: f64) -> Option<Self>;
    /// `None` outside the domain of `f`.
    fn func(self, f: Func) -> Option<Self>;
}

impl Scalar for f64 {
    fn from_f64(c: f64) -> Self {
        c
    }
    fn add(self, o: Self) -> Self {
        self + o
    }
    fn mul(self, o: Self) -> Self {
        self * o
    }
    fn neg(self) -> Self {
        -self
    }
    fn div(self, o: Self) -> Self {
        self / o
    }
    fn powi(self, n: i32) -> Self {
        f64::powi(self, n)
    }
    fn powf(self, p: f64) -> Option<Self> {
        (self >= 0.0).then(|| f64::powf(self, p))
    }
    fn func(self, f: Func) -> Option<Self> {
        f.eval_f64(self)
    }
}

impl Scalar for Interval {
    fn from_f64(c: f64) -> Self {
        Interval::point(c)
    }
    fn add(self, o: Self) -> Self {
        self + o
    }
    /// Plain product: equal operand intervals may still be independent quantities (x·y with
    /// x, y ∈ [−1, 1]); squares are `PowI` nodes in the DAG and use the tight `powi`.
    fn mul(self, o: Self) -> Self {
        self * o
    }
    fn neg(self) -> Self {
        -self
    }
    /// Division by an interval containing 0 gives the entire line (sound).
    fn div(self, o: Self) -> Self {
        self / o
    }
    fn powi(self, n: i32) -> Self {
        Interval::powi(&self, n)
    }
    fn powf(self, p: f64) -> Option<Self> {
        Interval::powf(&self, p).ok()
    }
    fn func(self, f: Func) -> Option<Self> {
        Some(match f {
            Func::Sqrt => return self.sqrt().ok(),
            Func::Exp => self.exp(),
            Func::Log => return self.ln().ok(),
            Func::Sin => self.sin(),
            Func::Cos => self.cos(),
            Func::Tan => self.tan(),
            Func::Atan => self.atan(),
            Func::Tanh => self.tanh(),
            Func::Sinh => self.sinh(),
            Func::Cosh => self.cosh(),
            Func::Abs => self.abs(),
            Func::Sign => {
                if self.lo() > 0.0 {
                    Interval::ONE
                } else if self.hi() < 0.0 {
                    -Interval::ONE
                } else if self.is_point() {
                    Interval::ZERO
                } else {
                    Interval::UNIT
                }
            }
            Func::KinkAt0 => {
                if self.contains_zero() {
                    Interval::ENTIRE
                } else {
                    Interval::ZERO
                }
            }
        })
    }
}

/// A domain violation during evaluation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("argument outside the domain of `{function}`")]
pub struct DomainError {
    pub function: &'static str,
}

#[derive(Debug, Clone, Copy)]
enum Instr {
    Const(f64),
    Var(u32),
    Add(u32, u32),
    Mul(u32, u32),
    Neg(u32),
    Div(u32, u32),
    PowI(u32, i32),
    PowF(u32, f64),
    Func(Func, u32),
}

/// A compiled set of outputs of one pool.
#[derive(Debug, Clone)]
pub struct Tape {
    instrs: Vec<Instr>,
    outputs: Vec<u32>,
    num_vars: usize,
}

impl Tape {
    /// Compiles the nodes `outputs` (and everything they depend on) of `pool`.
    pub fn compile(pool: &ExprPool, outputs: &[NodeId]) -> Tape {
        // Reachable nodes; node ids are topologically ordered (children are created first).
        let mut needed = vec![false; pool.len()];
        let mut stack: Vec<NodeId> = outputs.to_vec();
        while let Some(id) = stack.pop() {
            if needed[id as usize] {
                continue;
            }
            needed[id as usize] = true;
            match pool.node(id) {
                Node::Const(_) | Node::Var(_) => {}
                Node::Add(a, b) | Node::Mul(a, b) | Node::Div(a, b) => {
                    stack.push(a);
                    stack.push(b);
                }
                Node::Neg(a) | Node::PowI(a, _) | Node::PowF(a, _) | Node::Func(_, a) => {
                    stack.push(a)
                }
            }
        }
        let mut slot = vec![u32::MAX; pool.len()];
        let mut instrs = Vec::new();
        let mut num_vars = 0;
        for id in 0..pool.len() {
            if !needed[id] {
                continue;
            }
            let s = |x: NodeId| slot[x as usize];
            let ins = match pool.node(id as NodeId) {
                Node::Const(b) => Instr::Const(f64::from_bits(b)),
                Node::Var(k) => {
                    num_vars = num_vars.max(k as usize + 1);
                    Instr::Var(k)
                }
                Node::Add(a, b) => Instr::Add(s(a), s(b)),
                Node::Mul(a, b) => Instr::Mul(s(a), s(b)),
                Node::Neg(a) => Instr::Neg(s(a)),
                Node::Div(a, b) => Instr::Div(s(a), s(b)),
                Node::PowI(a, n) => Instr::PowI(s(a), n),
                Node::PowF(a, p) => Instr::PowF(s(a), f64::from_bits(p)),
                Node::Func(f, a) => Instr::Func(f, s(a)),
            };
            slot[id] = instrs.len() as u32;
            instrs.push(ins);
        }
        let outputs = outputs.iter().map(|&o| slot[o as usize]).collect();
        Tape {
            instrs,
            outputs,
            num_vars,
        }
    }

    pub fn len(&self) -> usize {
        self.instrs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.instrs.is_empty()
    }

    pub fn num_outputs(&self) -> usize {
        self.outputs.len()
    }

    /// A workspace for [`Tape::eval`].
    pub fn workspace<T: Scalar>(&self) -> Vec<T> {
        vec![T::from_f64(0.0); self.instrs.len()]
    }

    /// Evaluates all outputs at `z` into `out` (`out.len() == num_outputs()`), using `work`
    /// (resized if needed, so after the first call no allocation happens).
    pub fn eval<T: Scalar>(
        &self,
        z: &[T],
        work: &mut Vec<T>,
        out: &mut [T],
    ) -> Result<(), DomainError> {
        assert!(
            z.len() >= self.num_vars,
            "tape needs {} variables, got {}",
            self.num_vars,
            z.len()
        );
        assert_eq!(out.len(), self.outputs.len(), "output buffer size");
        if work.len() < self.instrs.len() {
            work.resize(self.instrs.len(), T::from_f64(0.0));
        }
        for (i, ins) in self.instrs.iter().enumerate() {
            let v = match *ins {
                Instr::Const(c) => T::from_f64(c),
                Instr::Var(k) => z[k as usize],
                Instr::Add(a, b) => work[a as usize].add(work[b as usize]),
                Instr::Mul(a, b) => work[a as usize].mul(work[b as usize]),
                Instr::Neg(a) => work[a as usize].neg(),
                Instr::Div(a, b) => work[a as usize].div(work[b as usize]),
                Instr::PowI(a, n) => work[a as usize].powi(n),
                Instr::PowF(a, p) => work[a as usize].powf(p).ok_or(DomainError {
                    function: "^ (real power)",
                })?,
                Instr::Func(f, a) => work[a as usize]
                    .func(f)
                    .ok_or(DomainError { function: f.name() })?,
            };
            work[i] = v;
        }
        for (o, &s) in out.iter_mut().zip(&self.outputs) {
            *o = work[s as usize];
        }
        Ok(())
    }
}
