//! The connectivity graph of a maneuver automaton, built incrementally, and the spatial index
//! behind its queries (thesis sec. 3.1: primitive B may follow A when A's final set lies in
//! B's initial set moved along the symmetries of the dynamics).
//!
//! All primitives of one [`Automaton`] share one model and one [`Invariance`]. Each primitive
//! is indexed twice in R-trees (`rstar`) over *symmetry-reduced features* of its box hulls:
//! * a coordinate no symmetry moves (`Fixed`): the interval of the box;
//! * a shifted coordinate or the heading (`HalfWidth`): the box half-width;
//! * the rotated position pair (`PairRadius`): the half-diagonal of its box.
//!
//! For B to follow A, A's final set must fit in the moved initial set of B, which forces for
//! every feature: the fixed interval of A inside B's, A's half-width at most B's, and A's
//! largest half-width of the pair at most B's half-diagonal (a rotated set stays within its
//! box's half-diagonal of its centre). The index answers exactly these necessary conditions
//! (initial sets stored as `[lo, hi]` / `[0, w]` envelopes, final sets as `[lo, hi]` / points),
//! and only the survivors get the exact test. Inserting a primitive tests its own edges in
//! both directions, never all pairs again.
//!
//! **Edge test.** With `(M, d)` the symmetry moving B's initial centre onto A's final centre
//! ([`Invariance::aligning_map`]), A's final set is taken into B's frame, `A′ = Mᵀ(A − d)`
//! (M is orthogonal), and `s = min{σ ≥ 0 : A′ ⊆ c_B + σ(Z_B − c_B)}` is computed exactly from
//! B's facets (`s = maxᵢ (h_{A′}(aᵢ) − aᵢᵀc_B)/(bᵢ − aᵢᵀc_B)`), or, when B has too many
//! facets, bounded from above by Prop. 4.5's LP. The edge exists when `s ≤ 1` (tolerance
//! `1e-9·scale` on each facet, as the geometric containment test, or `1 + LP_TOL` for the
//! LP); its **margin** is `1 − s`: A's final set still fits if B's initial set shrinks about
//! its centre by that fraction.

use std::collections::HashMap;

use nalgebra::DVector;
use rstar::{AABB, RTree, RTreeObject};
use serde::{Deserialize, Serialize};

use crate::dynamics::Invariance;
use crate::sets::containment::{ContainmentNorm, FactorNormBound, LP_TOL};
use crate::sets::{HPolytope, IntervalBox, Set, SetError, SetResult, Zonotope};

/// Number of features the R-trees index (more features are checked on the survivors).
pub const INDEX_DIMS: usize = 4;
/// Relative widening of stored envelopes: pruning must keep every pair the exact test (with
/// its `1e-9` tolerance) accepts.
const PRUNE_TOL: f64 = 1e-8;

/// "B may follow A", with the margin of the containment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Edge {
    pub from: String,
    pub to: String,
    pub margin: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Feature {
    Fixed(usize),
    HalfWidth(usize),
    PairRadius([usize; 2]),
}

type Envelope = AABB<[f64; INDEX_DIMS]>;

#[derive(Debug, Clone, PartialEq)]
struct Entry {
    key: u32,
    envelope: Envelope,
}

impl RTreeObject for Entry {
    type Envelope = Envelope;
    fn envelope(&self) -> Envelope {
        self.envelope
    }
}

/// Feature ranges `(lo, hi)` of one set.
type Features = Vec<(f64, f64)>;

fn envelope(f: &Features) -> Envelope {
    let mut lo = [0.0; INDEX_DIMS];
    let mut hi = [0.0; INDEX_DIMS];
    for (k, (a, b)) in f.iter().take(INDEX_DIMS).enumerate() {
        lo[k] = *a;
        hi[k] = *b;
    }
    AABB::from_corners(lo, hi)
}

fn widened(f: &Features) -> Features {
    f.iter()
        .map(|&(a, b)| {
            let t = PRUNE_TOL * (1.0 + a.abs().max(b.abs()));
            (a - t, b + t)
        })
        .collect()
}

fn fits(inner: &Features, outer: &Features) -> bool {
    inner
        .iter()
        .zip(outer)
        .all(|(i, o)| i.0 >= o.0 && i.1 <= o.1)
}

/// A node checked against the automaton, not yet added.
pub struct PreparedNode(Node);

struct Node {
    id: String,
    initial: Zonotope,
    initial_box: IntervalBox,
    /// Exact H-representation of the initial set (`None` beyond the facet cap).
    initial_facets: Option<HPolytope>,
    initial_bound: FactorNormBound,
    final_set: Zonotope,
    /// Widened outer features of the initial set.
    outer: Features,
    /// Inner features of the final set.
    inner: Features,
}

/// The primitives of one model and invariance, their R-trees, and the edge test.
pub struct Automaton {
    invariance: Invariance,
    dim: usize,
    features: Vec<Feature>,
    nodes: Vec<Option<Node>>,
    by_id: HashMap<String, u32>,
    initial_tree: RTree<Entry>,
    final_tree: RTree<Entry>,
}

fn as_zonotope(what: &str, s: &Set) -> SetResult<Zonotope> {
    match s {
        Set::Zonotope(z) => Ok(z.clone()),
        Set::Interval(b) => Ok(b.to_zonotope()),
        other => Err(SetError::Invalid(format!(
            "{what} must be an interval or zonotope, got {}",
            other.type_name()
        ))),
    }
}

impl Automaton {
    /// An empty automaton for states of dimension `dim` (the invariance validated by the
    /// caller against the model).
    pub fn new(invariance: Invariance, dim: usize) -> Automaton {
        let rotated: Vec<usize> = invariance
            .rotation
            .as_ref()
            .map(|r| r.position.to_vec())
            .unwrap_or_default();
        let angle = invariance.rotation.as_ref().map(|r| r.angle);
        let mut features: Vec<Feature> = (0..dim)
            .filter(|k| !invariance.translation.contains(k) && Some(*k) != angle)
            .map(Feature::Fixed)
            .collect();
        features.extend(
            invariance
                .translation
                .iter()
                .filter(|k| !rotated.contains(k))
                .chain(angle.iter())
                .map(|&k| Feature::HalfWidth(k)),
        );
        if let Some(r) = &invariance.rotation {
            features.push(Feature::PairRadius(r.position));
        }
        Automaton {
            invariance,
            dim,
            features,
            nodes: Vec::new(),
            by_id: HashMap::new(),
            initial_tree: RTree::new(),
            final_tree: RTree::new(),
        }
    }

    /// The state dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    pub fn invariance(&self) -> &Invariance {
        &self.invariance
    }

    pub fn len(&self) -> usize {
        self.by_id.len()
    }

    pub fn is_empty(&self) -> bool {
        self.by_id.is_empty()
    }

    pub fn contains_id(&self, id: &str) -> bool {
        self.by_id.contains_key(id)
    }

    fn outer_features(&self, b: &IntervalBox) -> Features {
        let hw = |k: usize| 0.5 * (b.upper()[k] - b.lower()[k]);
        self.features
            .iter()
            .map(|f| match *f {
                Feature::Fixed(k) => (b.lower()[k], b.upper()[k]),
                Feature::HalfWidth(k) => (0.0, hw(k)),
                Feature::PairRadius([p, q]) => (0.0, hw(p).hypot(hw(q))),
            })
            .collect()
    }

    fn inner_features(&self, b: &IntervalBox) -> Features {
        let hw = |k: usize| 0.5 * (b.upper()[k] - b.lower()[k]);
        self.features
            .iter()
            .map(|f| match *f {
                Feature::Fixed(k) => (b.lower()[k], b.upper()[k]),
                Feature::HalfWidth(k) => (hw(k), hw(k)),
                Feature::PairRadius([p, q]) => {
                    let r = hw(p).max(hw(q));
                    (r, r)
                }
            })
            .collect()
    }

    fn point_features(&self, x: &DVector<f64>) -> Features {
        self.features
            .iter()
            .map(|f| match *f {
                Feature::Fixed(k) => (x[k], x[k]),
                _ => (0.0, 0.0),
            })
            .collect()
    }

    fn node(&self, key: u32) -> &Node {
        self.nodes[key as usize]
            .as_ref()
            .expect("index entries point at live nodes")
    }

    /// Adds a primitive (initial and final set: intervals or zonotopes of the automaton's
    /// dimension) and returns its edges: every A → new and new → B that holds, the loop once.
    pub fn insert(&mut self, id: &str, initial: &Set, final_set: &Set) -> SetResult<Vec<Edge>> {
        let node = self.prepare(id, initial, final_set)?;
        let edges = self.edges_of(&node)?;
        self.add(node);
        Ok(edges)
    }

    /// Adds a primitive without computing its edges (loading a stored graph).
    pub fn insert_without_edges(
        &mut self,
        id: &str,
        initial: &Set,
        final_set: &Set,
    ) -> SetResult<()> {
        let node = self.prepare(id, initial, final_set)?;
        self.add(node);
        Ok(())
    }

    /// A node ready to add: its sets checked and indexed ([`Automaton::edges_of`] gives its
    /// edges before it is added, [`Automaton::add`] adds it).
    pub fn prepare(&self, id: &str, initial: &Set, final_set: &Set) -> SetResult<PreparedNode> {
        if self.by_id.contains_key(id) {
            return Err(SetError::Invalid(format!(
                "primitive {id} is already in the automaton"
            )));
        }
        let initial = as_zonotope("the initial set", initial)?;
        let final_set = as_zonotope("the final set", final_set)?;
        for (what, d) in [("initial", initial.dim()), ("final", final_set.dim())] {
            if d != self.dim {
                return Err(SetError::Invalid(format!(
                    "the {what} set has dimension {d}, the automaton {}",
                    self.dim
                )));
            }
        }
        let initial_box = initial.interval_hull();
        let initial_facets = match HPolytope::from_zonotope(&initial) {
            Ok(h) => Some(h),
            Err(SetError::TooLarge { .. }) => None,
            Err(e) => return Err(e),
        };
        Ok(PreparedNode(Node {
            id: id.to_string(),
            initial_bound: FactorNormBound::new(&initial),
            outer: widened(&self.outer_features(&initial_box)),
            inner: self.inner_features(&final_set.interval_hull()),
            initial,
            initial_box,
            initial_facets,
            final_set,
        }))
    }

    /// Adds a prepared node.
    pub fn add(&mut self, node: PreparedNode) {
        let node = node.0;
        let key = self.nodes.len() as u32;
        self.initial_tree.insert(Entry {
            key,
            envelope: envelope(&node.outer),
        });
        self.final_tree.insert(Entry {
            key,
            envelope: envelope(&node.inner),
        });
        self.by_id.insert(node.id.clone(), key);
        self.nodes.push(Some(node));
    }

    /// Removes a primitive; `false` if it was not there.
    pub fn remove(&mut self, id: &str) -> bool {
        let Some(key) = self.by_id.remove(id) else {
            return false;
        };
        let node = self.nodes[key as usize].take().expect("live node");
        self.initial_tree.remove(&Entry {
            key,
            envelope: envelope(&node.outer),
        });
        self.final_tree.remove(&Entry {
            key,
            envelope: envelope(&node.inner),
        });
        true
    }

    /// The edges a prepared node would have in both directions (its loop included).
    pub fn edges_of(&self, node: &PreparedNode) -> SetResult<Vec<Edge>> {
        let node = &node.0;
        let mut edges = Vec::new();
        if let Some(margin) = self.margin_between(node, node)? {
            edges.push(Edge {
                from: node.id.clone(),
                to: node.id.clone(),
                margin,
            });
        }
        // node → B: B's initial envelope must contain node's final features.
        let mut successors: Vec<u32> = self
            .initial_tree
            .locate_in_envelope_intersecting(envelope(&node.inner))
            .map(|e| e.key)
            .filter(|&b| fits(&node.inner, &self.node(b).outer))
            .collect();
        successors.sort_unstable();
        for b in successors {
            let nb = self.node(b);
            if let Some(margin) = self.margin_between(node, nb)? {
                edges.push(Edge {
                    from: node.id.clone(),
                    to: nb.id.clone(),
                    margin,
                });
            }
        }
        // A → node: A's final features inside node's initial envelope.
        let mut predecessors: Vec<u32> = self
            .final_tree
            .locate_in_envelope(envelope(&node.outer))
            .map(|e| e.key)
            .filter(|&a| fits(&self.node(a).inner, &node.outer))
            .collect();
        predecessors.sort_unstable();
        for a in predecessors {
            let na = self.node(a);
            if let Some(margin) = self.margin_between(na, node)? {
                edges.push(Edge {
                    from: na.id.clone(),
                    to: node.id.clone(),
                    margin,
                });
            }
        }
        Ok(edges)
    }

    fn edge(&self, a: u32, b: u32, margin: f64) -> Edge {
        Edge {
            from: self.node(a).id.clone(),
            to: self.node(b).id.clone(),
            margin,
        }
    }

    fn margin(&self, a: u32, b: u32) -> SetResult<Option<f64>> {
        self.margin_between(self.node(a), self.node(b))
    }

    /// The margin `1 − s` of "nb may follow na" (module docs), `None` when it does not.
    fn margin_between(&self, na: &Node, nb: &Node) -> SetResult<Option<f64>> {
        let (m, d) = self
            .invariance
            .aligning_map(nb.initial.center(), na.final_set.center());
        let inner = na.final_set.translate(&(-d))?.linear_map(&m.transpose())?;
        let c = nb.initial.center();
        let scale =
            1.0 + c.amax() + nb.initial_box.radius().amax() + inner.interval_hull().radius().amax();
        let tol = 1e-9 * scale;
        let hull = inner.interval_hull();
        for k in 0..self.dim {
            if hull.upper()[k] > nb.initial_box.upper()[k] + tol
                || hull.lower()[k] < nb.initial_box.lower()[k] - tol
            {
                return Ok(None);
            }
        }
        if let Some(h) = &nb.initial_facets {
            let rho = inner.support_function_rows(h.a())?;
            let ac = h.a() * c;
            let mut s: f64 = 0.0;
            for i in 0..h.num_constraints() {
                let (num, den) = (rho[i] - ac[i], h.b()[i] - ac[i]);
                if num > den + tol {
                    return Ok(None);
                }
                if den > tol {
                    s = s.max(num / den);
                }
            }
            return Ok(Some(1.0 - s));
        }
        Ok(match inner.containment_norm_lp(&nb.initial)? {
            ContainmentNorm::Norm(s) if s <= 1.0 + LP_TOL => Some(1.0 - s),
            ContainmentNorm::Exact(true) => Some(1.0),
            _ => None,
        })
    }

    /// Every edge by testing all ordered pairs (the oracle of the incremental graph).
    pub fn all_pairs(&self) -> SetResult<Vec<Edge>> {
        let keys: Vec<u32> = self.by_id.values().copied().collect();
        let mut edges = Vec::new();
        for &a in &keys {
            for &b in &keys {
                if let Some(margin) = self.margin(a, b)? {
                    edges.push(self.edge(a, b, margin));
                }
            }
        }
        Ok(edges)
    }

    /// Keys of the primitives whose initial-set envelope may contain the state `x` (its fixed
    /// coordinates), in insertion order; an error for a state of the wrong dimension.
    fn point_candidates(&self, x: &DVector<f64>) -> SetResult<Vec<u32>> {
        if x.len() != self.dim {
            return Err(SetError::Invalid(format!(
                "state of dimension {}, the automaton {}",
                x.len(),
                self.dim
            )));
        }
        let query = envelope(&self.point_features(x));
        let mut keys: Vec<u32> = self
            .initial_tree
            .locate_in_envelope_intersecting(query)
            .map(|e| e.key)
            .collect();
        keys.sort_unstable();
        Ok(keys)
    }

    /// Ids of the primitives whose initial set (in their own frame) contains `x`: R-tree
    /// candidates, the box hull, then the factor-norm bound or the exact LP.
    pub fn containing(&self, x: &DVector<f64>) -> SetResult<Vec<String>> {
        let keys = self.point_candidates(x)?;
        let mut out = Vec::new();
        for key in keys {
            let n = self.node(key);
            if point_in_initial(n, x)? {
                out.push(n.id.clone());
            }
        }
        Ok(out)
    }

    /// [`Automaton::containing`] by testing every primitive (the oracle of the index).
    pub fn containing_exhaustive(&self, x: &DVector<f64>) -> SetResult<Vec<String>> {
        let mut keys: Vec<u32> = self.by_id.values().copied().collect();
        keys.sort_unstable();
        let mut out = Vec::new();
        for key in keys {
            let n = self.node(key);
            if n.initial.contains_point(x)? {
                out.push(n.id.clone());
            }
        }
        Ok(out)
    }

    /// The primitives that contain `x` once placed with their initial centre at `x` in every
    /// coordinate a symmetry moves (the heading turned to `x`'s, the position shifted onto
    /// `x`'s), with the placement `(M, d)`: moved set `M·Z + d`.
    pub fn placements_containing(&self, x: &DVector<f64>) -> SetResult<Vec<Placement>> {
        let mut out = Vec::new();
        for id in self.containing_aligned_ids(x)? {
            let n = self.node(self.by_id[&id]);
            let (m, d) = self.aligned_map(n, x);
            out.push(Placement {
                id,
                matrix: m.iter().copied().collect(),
                offset: d.iter().copied().collect(),
            });
        }
        Ok(out)
    }

    fn aligned_map(&self, n: &Node, x: &DVector<f64>) -> (nalgebra::DMatrix<f64>, DVector<f64>) {
        let mut to = n.initial.center().clone();
        for &k in &self.invariance.translation {
            to[k] = x[k];
        }
        if let Some(r) = &self.invariance.rotation {
            to[r.angle] = x[r.angle];
        }
        self.invariance.aligning_map(n.initial.center(), &to)
    }

    fn containing_aligned_ids(&self, x: &DVector<f64>) -> SetResult<Vec<String>> {
        let keys = self.point_candidates(x)?;
        let mut out = Vec::new();
        for key in keys {
            let n = self.node(key);
            let (m, d) = self.aligned_map(n, x);
            let local = m.transpose() * (x - d);
            if point_in_initial(n, &local)? {
                out.push(n.id.clone());
            }
        }
        Ok(out)
    }
}

/// Where a primitive is placed: the moved initial set is `M·Z + d` (`matrix` column-major).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Placement {
    pub id: String,
    pub matrix: Vec<f64>,
    pub offset: Vec<f64>,
}

/// `x ∈ Z` for a node's initial set: the box hull (necessary), the factor-norm bound
/// `‖Gᵀ(GGᵀ)⁻¹(x − c)‖∞ ≤ 1` (sufficient), otherwise the exact LP.
fn point_in_initial(n: &Node, x: &DVector<f64>) -> SetResult<bool> {
    let scale = 1.0 + n.initial.center().amax() + n.initial_box.radius().amax();
    if !n.initial_box.contains_point_tol(x, 1e-9 * scale) {
        return Ok(false);
    }
    if n.initial_bound.upper(x).is_some_and(|u| u <= 1.0) {
        return Ok(true);
    }
    n.initial.contains_point(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::Rotation;
    use crate::rng::SplitMix64;
    use nalgebra::DMatrix;

    fn car() -> Invariance {
        Invariance {
            translation: vec![2, 3],
            rotation: Some(Rotation {
                angle: 1,
                position: [2, 3],
            }),
            mirror: None,
        }
    }

    /// A car-like primitive: initial set around `(v, 0, 0, 0)`, final set around the end of an
    /// arc of curvature `k` after 1 s, rotated generators for the final set.
    fn primitive(rng: &mut SplitMix64, v: f64, k: f64, shrink: f64) -> (Set, Set) {
        let initial = Zonotope::new(
            DVector::from_vec(vec![v, 0.0, 0.0, 0.0]),
            DMatrix::from_diagonal(&DVector::from_vec(vec![0.5, 0.1, 0.6, 0.6]))
                * (1.0 + 0.2 * rng.uniform()),
        )
        .unwrap();
        let psi = k * v;
        let (x, y) = if k == 0.0 {
            (v, 0.0)
        } else {
            (psi.sin() / k, (1.0 - psi.cos()) / k)
        };
        let (s, c) = psi.sin_cos();
        let g = DMatrix::from_row_slice(
            4,
            5,
            &[
                0.4,
                0.0,
                0.0,
                0.0,
                0.05, //
                0.0,
                0.08,
                0.0,
                0.0,
                0.01, //
                0.0,
                0.0,
                0.5 * c,
                -0.3 * s,
                0.02, //
                0.0,
                0.0,
                0.5 * s,
                0.3 * c,
                0.0,
            ],
        ) * shrink;
        let final_set = Zonotope::new(DVector::from_vec(vec![v + 0.1, psi, x, y]), g).unwrap();
        (Set::Zonotope(initial), Set::Zonotope(final_set))
    }

    fn library(rng: &mut SplitMix64, n: usize) -> Vec<(String, Set, Set)> {
        (0..n)
            .map(|i| {
                let v = [8.0, 8.4, 9.0, 10.0][i % 4];
                let k = [-0.03, 0.0, 0.02, 0.05][(i / 4) % 4];
                let shrink = 0.6 + 0.7 * rng.uniform();
                let (a, b) = primitive(rng, v, k, shrink);
                (format!("p{i}"), a, b)
            })
            .collect()
    }

    fn sorted(mut e: Vec<Edge>) -> Vec<(String, String, u64)> {
        e.sort_by(|a, b| (&a.from, &a.to).cmp(&(&b.from, &b.to)));
        e.into_iter()
            .map(|e| (e.from, e.to, (e.margin * 1e9).round() as u64))
            .collect()
    }

    #[test]
    fn incremental_graph_equals_all_pairs_in_random_orders() {
        let mut rng = SplitMix64::new(11);
        let prims = library(&mut rng, 40);
        let mut reference = None;
        for order_seed in 0..3 {
            let mut order: Vec<usize> = (0..prims.len()).collect();
            let mut r = SplitMix64::new(100 + order_seed);
            for i in (1..order.len()).rev() {
                order.swap(i, r.next_u64() as usize % (i + 1));
            }
            let mut a = Automaton::new(car(), 4);
            let mut incremental = Vec::new();
            for &i in &order {
                let (id, x0, xf) = &prims[i];
                incremental.extend(a.insert(id, x0, xf).unwrap());
            }
            let all = sorted(a.all_pairs().unwrap());
            assert_eq!(sorted(incremental), all, "order {order_seed}");
            // Edges exist and are not all pairs: the test means something.
            assert!(all.len() > prims.len() && all.len() < prims.len() * prims.len() / 2);
            match &reference {
                None => reference = Some(all),
                Some(r) => assert_eq!(r, &all),
            }
        }
        // Removal and re-insertion give the same edges of the node.
        let mut a = Automaton::new(car(), 4);
        let mut first = Vec::new();
        for (id, x0, xf) in &prims {
            let e = a.insert(id, x0, xf).unwrap();
            if id == "p0" {
                first = e;
            }
        }
        assert!(a.remove("p0") && !a.remove("p0"));
        let again = a.insert("p0", &prims[0].1, &prims[0].2).unwrap();
        let all_with_p0: Vec<Edge> = a
            .all_pairs()
            .unwrap()
            .into_iter()
            .filter(|e| e.from == "p0" || e.to == "p0")
            .collect();
        assert_eq!(sorted(again), sorted(all_with_p0));
        assert!(first.len() <= a.all_pairs().unwrap().len());
    }

    #[test]
    fn margins_by_hand() {
        // Boxes, translation only in coordinate 1: [−1, 1] × [−1, 1] initial; a final box
        // [−0.5, 0.5] × [4.5, 5.5] fits with s = 0.5 after the shift.
        let inv = Invariance {
            translation: vec![1],
            rotation: None,
            mirror: None,
        };
        let mut a = Automaton::new(inv, 2);
        let b = |c: [f64; 2], r: [f64; 2]| {
            Set::Interval(
                IntervalBox::new(
                    DVector::from_vec(vec![c[0] - r[0], c[1] - r[1]]),
                    DVector::from_vec(vec![c[0] + r[0], c[1] + r[1]]),
                )
                .unwrap(),
            )
        };
        let e = a
            .insert("a", &b([0.0, 0.0], [1.0, 1.0]), &b([0.0, 5.0], [0.5, 0.5]))
            .unwrap();
        assert_eq!(e.len(), 1);
        assert!((e[0].margin - 0.5).abs() < 1e-12);
        // b: initial half-widths (1, 2), final [−0.2, 0.8] × [−2.5, −1.5].
        let e = a
            .insert("b", &b([0.0, 0.0], [1.0, 2.0]), &b([0.3, -2.0], [0.5, 0.5]))
            .unwrap();
        // a → b: s = max(0.5/1, 0.5/2) = 0.5.
        let ab = e.iter().find(|e| e.from == "a" && e.to == "b").unwrap();
        assert!((ab.margin - 0.5).abs() < 1e-12);
        // b → b: the fixed coordinate off-centre, s = max(0.8/1, 0.5/2) = 0.8.
        let bb = e.iter().find(|e| e.from == "b" && e.to == "b").unwrap();
        assert!((bb.margin - 0.2).abs() < 1e-12);
        // b → a: s = max(0.8/1, 0.5/1) = 0.8.
        let ba = e.iter().find(|e| e.from == "b" && e.to == "a").unwrap();
        assert!((ba.margin - 0.2).abs() < 1e-12);
    }

    #[test]
    fn index_answers_equal_the_exhaustive_scan() {
        let mut rng = SplitMix64::new(5);
        let prims = library(&mut rng, 60);
        let mut a = Automaton::new(car(), 4);
        for (id, x0, xf) in &prims {
            a.insert(id, x0, xf).unwrap();
        }
        let mut hits = 0;
        for _ in 0..500 {
            let x = DVector::from_vec(vec![
                rng.uniform_in(7.0, 11.0),
                rng.uniform_in(-0.15, 0.15),
                rng.uniform_in(-0.8, 0.8),
                rng.uniform_in(-0.8, 0.8),
            ]);
            let fast = a.containing(&x).unwrap();
            assert_eq!(fast, a.containing_exhaustive(&x).unwrap());
            hits += fast.len();
            // Aligned placements: the state's own position and heading are always matched.
            for p in a.placements_containing(&x).unwrap() {
                let m = DMatrix::from_column_slice(4, 4, &p.matrix);
                let d = DVector::from_column_slice(&p.offset);
                let (_, x0, _) = prims.iter().find(|q| q.0 == p.id).unwrap();
                let Set::Zonotope(z) = x0 else { unreachable!() };
                assert!(
                    z.linear_map(&m)
                        .unwrap()
                        .translate(&d)
                        .unwrap()
                        .contains_point(&x)
                        .unwrap()
                );
            }
        }
        assert!(hits > 100, "{hits}");
    }
}
