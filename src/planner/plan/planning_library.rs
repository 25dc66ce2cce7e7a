//! The library a planner searches: every primitive with its sets, its occupancy grouped
//! into hulls, and its successors.

use super::*;

/// One primitive as the planner sees it (valid primitives only).
#[derive(Debug, Clone)]
pub struct PlannerPrimitive {
    pub id: String,
    pub initial: Zonotope,
    pub final_set: Zonotope,
    pub duration: f64,
    pub occupancy: Vec<Occupancy>,
    /// The hull of all occupancy polygons over the whole span (`None` without occupancy).
    pub occupancy_hull: Option<TimedPolygon>,
    /// Consecutive occupancy polygons in groups of [`OCCUPANCY_GROUP`]: each group's hull over
    /// its time span and the range of its members (the search tests coarse to fine).
    pub occupancy_groups: Vec<(TimedPolygon, std::ops::Range<usize>)>,
    /// The original when this primitive is a mirror image.
    pub mirror_of: Option<String>,
    pub document: std::sync::Arc<ControllerDocument>,
    pub(super) initial_box: IntervalBox,
    pub(super) initial_bound: FactorNormBound,
    /// Successors `(index, margin)`.
    pub(super) successors: Vec<(u32, f64)>,
}

/// Occupancy polygons per group of [`PlannerPrimitive::occupancy_groups`].
pub const OCCUPANCY_GROUP: usize = 8;

/// An octagon containing occupancy polygons, over the hull of their times: the intersection
/// of the supporting half-planes in the 8 directions `kπ/4`, its vertices padded by
/// `1e-9·(1 + s)` (far above the rounding of the supports and the line intersections). Eight
/// vertices keep the search's coarse tests cheap.
pub(super) fn hull_of(occupancy: &[Occupancy]) -> TimedPolygon {
    let pts: Vec<[f64; 2]> = occupancy
        .iter()
        .flat_map(|o| o.polygon.vertices().iter().copied())
        .collect();
    let t = occupancy
        .iter()
        .fold([f64::INFINITY, f64::NEG_INFINITY], |t, o| {
            [t[0].min(o.t[0]), t[1].max(o.t[1])]
        });
    TimedPolygon {
        t,
        polygon: octagon(&pts),
    }
}

/// The octagon of [`hull_of`] around points.
pub(super) fn octagon(pts: &[[f64; 2]]) -> ConvexPolygon {
    let s = pts
        .iter()
        .map(|p| p[0].abs().max(p[1].abs()))
        .fold(0.0, f64::max);
    let dirs: Vec<[f64; 2]> = (0..8)
        .map(|k| {
            let a = k as f64 * std::f64::consts::FRAC_PI_4;
            [a.cos(), a.sin()]
        })
        .collect();
    let h: Vec<f64> = dirs
        .iter()
        .map(|u| {
            pts.iter()
                .map(|p| u[0] * p[0] + u[1] * p[1])
                .fold(f64::NEG_INFINITY, f64::max)
        })
        .collect();
    let corners: Vec<[f64; 2]> = (0..8)
        .map(|k| {
            let (a, b) = (dirs[k], dirs[(k + 1) % 8]);
            let det = a[0] * b[1] - a[1] * b[0];
            let (ha, hb) = (h[k], h[(k + 1) % 8]);
            [(ha * b[1] - hb * a[1]) / det, (a[0] * hb - b[0] * ha) / det]
        })
        .collect();
    ConvexPolygon::hull(&corners).padded(1e-9 * (1.0 + s))
}

/// Why a library cannot be planned over.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LibraryError {
    #[error("the library has no valid primitive")]
    Empty,
    #[error("primitive {id}: {message}")]
    Primitive { id: String, message: String },
    #[error("the primitives do not share one invariance and dimension")]
    Mixed,
    #[error("vehicle: {0}")]
    Vehicle(String),
}

/// The valid primitives of one library with their graph, ready for planning.
#[derive(Debug, Clone)]
pub struct PlanningLibrary {
    pub name: String,
    pub invariance: Invariance,
    pub vehicle: Option<Vehicle>,
    pub dim: usize,
    pub primitives: Vec<PlannerPrimitive>,
    pub(super) by_id: HashMap<String, u32>,
    /// Cost-to-go tables by the goal coordinates they measure (at most
    /// [`COST_TO_GO_TABLES`], the first one made for the rotated position pair).
    pub(super) cost_to_go: Arc<Mutex<Vec<CostToGoEntry>>>,
}

/// A cost-to-go table and the sorted state coordinates it measures.
pub(super) type CostToGoEntry = (Vec<usize>, Arc<CostToGo>);

/// Most cost-to-go tables kept per library (one per choice of goal coordinates).
pub const COST_TO_GO_TABLES: usize = 8;

pub(super) fn zonotope_of(id: &str, what: &str, s: &Set) -> Result<Zonotope, LibraryError> {
    match s {
        Set::Zonotope(z) => Ok(z.clone()),
        Set::Interval(b) => Ok(b.to_zonotope()),
        other => Err(LibraryError::Primitive {
            id: id.into(),
            message: format!("{what} is a {}, not a zonotope", other.type_name()),
        }),
    }
}

/// One primitive handed to [`PlanningLibrary::new`].
pub struct PrimitiveInput {
    pub id: String,
    pub document: std::sync::Arc<ControllerDocument>,
    pub occupancy: Vec<Occupancy>,
    pub mirror_of: Option<String>,
}

impl PlanningLibrary {
    /// The valid primitives of a library document and its graph.
    pub fn from_document(doc: &LibraryDocument) -> Result<PlanningLibrary, LibraryError> {
        let inputs = doc
            .primitives
            .iter()
            .filter(|p| p.valid && p.document.checks.valid)
            .map(|p| PrimitiveInput {
                id: p.id.clone(),
                document: std::sync::Arc::new(p.document.clone()),
                occupancy: p.occupancy.clone(),
                mirror_of: match &p.document.derivation {
                    Some(d) if d.transform == DerivationKind::Mirror => d.from.clone(),
                    _ => None,
                },
            })
            .collect();
        PlanningLibrary::new(
            &doc.spec.name,
            doc.spec.vehicle.clone(),
            inputs,
            &doc.graph.edges,
        )
    }

    /// A planning library from valid primitives and the edges among them (edges naming
    /// other primitives are ignored). Primitives whose checks failed are refused.
    pub fn new(
        name: &str,
        vehicle: Option<Vehicle>,
        inputs: Vec<PrimitiveInput>,
        edges: &[Edge],
    ) -> Result<PlanningLibrary, LibraryError> {
        let first = inputs.first().ok_or(LibraryError::Empty)?;
        let invariance = first
            .document
            .problem
            .invariance
            .clone()
            .unwrap_or_default();
        let dim = first.document.problem.target.len();
        let mut primitives = Vec::with_capacity(inputs.len());
        let mut by_id = HashMap::new();
        for p in inputs {
            if !p.document.checks.valid {
                return Err(LibraryError::Primitive {
                    id: p.id,
                    message: "it failed its checks".into(),
                });
            }
            let inv = p.document.problem.invariance.clone().unwrap_or_default();
            if inv != invariance || p.document.problem.target.len() != dim {
                return Err(LibraryError::Mixed);
            }
            let initial = zonotope_of(&p.id, "initial_set", &p.document.problem.initial_set)?;
            let final_set = zonotope_of(&p.id, "final_set", &p.document.final_set)?;
            let duration = p.document.problem.time_horizon;
            let occupancy_hull = (!p.occupancy.is_empty()).then(|| hull_of(&p.occupancy));
            let occupancy_groups = (0..p.occupancy.len())
                .step_by(OCCUPANCY_GROUP)
                .map(|a| {
                    let r = a..(a + OCCUPANCY_GROUP).min(p.occupancy.len());
                    (hull_of(&p.occupancy[r.clone()]), r)
                })
                .collect();
            by_id.insert(p.id.clone(), primitives.len() as u32);
            primitives.push(PlannerPrimitive {
                initial_box: initial.interval_hull(),
                initial_bound: FactorNormBound::new(&initial),
                id: p.id,
                initial,
                final_set,
                duration,
                occupancy: p.occupancy,
                occupancy_hull,
                occupancy_groups,
                mirror_of: p.mirror_of,
                document: p.document,
                successors: Vec::new(),
            });
        }
        for e in edges {
            if let (Some(&a), Some(&b)) = (by_id.get(&e.from), by_id.get(&e.to)) {
                primitives[a as usize].successors.push((b, e.margin));
            }
        }
        for p in &mut primitives {
            p.successors.sort_by_key(|s| s.0);
            p.successors.dedup_by_key(|s| s.0);
        }
        if let Some(v) = &vehicle {
            let ok = match &invariance.rotation {
                Some(r) => {
                    v.position == r.position && v.heading.is_none_or(|h| h == r.angle)
                        || primitives.iter().all(|p| p.occupancy.is_empty())
                }
                None => true,
            };
            if !ok {
                return Err(LibraryError::Vehicle(
                    "with a rotation invariance the vehicle's position must be its position pair and its heading its angle".into(),
                ));
            }
        }
        let lib = PlanningLibrary {
            name: name.to_string(),
            invariance,
            vehicle,
            dim,
            primitives,
            by_id,
            cost_to_go: Arc::default(),
        };
        // Goals over positions are the common case: their table is made with the library.
        if let Some(r) = &lib.invariance.rotation {
            let mut pair = r.position.to_vec();
            pair.sort_unstable();
            lib.cost_to_go(&pair);
        }
        Ok(lib)
    }

    /// The cost-to-go table over the sorted state coordinates `coords` ([`heuristic`]),
    /// made on first use and kept (the oldest dropped beyond [`COST_TO_GO_TABLES`]).
    pub fn cost_to_go(&self, coords: &[usize]) -> Arc<CostToGo> {
        let mut tables = self
            .cost_to_go
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some((_, t)) = tables.iter().find(|(c, _)| c == coords) {
            return t.clone();
        }
        let table = Arc::new(CostToGo::new(self, coords));
        if tables.len() >= COST_TO_GO_TABLES {
            tables.remove(1);
        }
        tables.push((coords.to_vec(), table.clone()));
        table
    }

    pub fn index_of(&self, id: &str) -> Option<u32> {
        self.by_id.get(id).copied()
    }

    pub fn primitive(&self, k: u32) -> &PlannerPrimitive {
        &self.primitives[k as usize]
    }

    /// The successors `(index, margin)` of primitive `k` in the stored graph.
    pub fn successors(&self, k: u32) -> &[(u32, f64)] {
        &self.primitives[k as usize].successors
    }

    /// Whether the library has occupancies (a vehicle).
    pub fn has_occupancy(&self) -> bool {
        self.primitives.iter().any(|p| !p.occupancy.is_empty())
    }
}
