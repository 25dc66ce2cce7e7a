//! Pictures of reachable sets and controllers (`reachsynth plot`): a document in, a
//! [`Figure`] out, written as SVG ([`Figure::to_svg`]) or PNG ([`render::png`]).
//!
//! Three views:
//! * [`View::Plane`] — the sets projected onto two state coordinates: the state constraints X,
//!   the time-interval sets coloured by time, the time-point sets, X(0), the reached final set,
//!   X_f and the target state, and sampled closed-loop trajectories on top;
//! * [`View::OverTime`] — one state coordinate over time (CORA's `plotOverTime`): the
//!   time-interval sets' projections as bands, the time-point sets as bars, X as its bounds;
//! * [`View::Inputs`] — one input over time: U and, per substep, the set of inputs the law
//!   can apply on the verified sets; sampled inputs on top.
//!
//! Every drawn set is an outer approximation of the set it stands for (module [`project`]);
//! sampled trajectories come from the same simulation as `reachsynth verify`
//! ([`crate::synth::problem::closed_loop_samples`]). Plotting knows nothing of HTTP or storage.

pub mod figure;
pub mod library;
pub mod plan;
pub mod project;
#[cfg(feature = "png")]
pub mod render;
mod views;
use self::views::{inputs, over_time, plane};

use nalgebra::DVector;
use serde_json::Value;

pub use figure::{Color, Figure, Item, Layer, Shape, Style};
pub use project::{Rect, Region};

use crate::planner::library::{LIBRARY_FORMAT, LibraryDocument};
use crate::planner::plan::{PlanAnswer, PlanRequest};
use crate::reach::{ReachResult, TimedSet};
use crate::sets::{Set, SetError};
use crate::synth::problem::{
    CONTROLLER_FORMAT, ControllerDocument, SampleEvent, closed_loop_samples,
};

/// Most sampled trajectories a plot simulates.
pub const MAX_SAMPLES: usize = 1000;

/// Largest figure side in pixels.
pub const MAX_PIXELS: u32 = 8192;

/// Why a plot could not be drawn.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlotError {
    /// The input is not a document `plot` knows.
    #[error("{0}")]
    Document(String),
    /// The settings do not fit the document (coordinates out of range, samples without a
    /// controller, …).
    #[error("{0}")]
    Settings(String),
    /// The document has nothing to draw.
    #[error("nothing to plot: {0}")]
    Empty(String),
    /// A set could not be projected.
    #[error("{what}: {source}")]
    Set { what: String, source: SetError },
    /// The closed-loop simulation failed.
    #[error("simulation: {0}")]
    Simulation(#[from] crate::synth::problem::SampleError),
    /// Rasterizing failed.
    #[error("rendering: {0}")]
    Render(String),
}

/// What to draw of a document.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum View {
    /// State coordinates `(i, j)` (0-based) on the horizontal and vertical axes.
    Plane { dims: (usize, usize) },
    /// State coordinate `i` over time.
    OverTime { dim: usize },
    /// Input `k` over time.
    Inputs { input: usize },
}

/// How to draw it.
#[derive(Debug, Clone, PartialEq)]
pub struct PlotSettings {
    pub view: View,
    /// Sampled closed-loop trajectories (controllers only; 0: none).
    pub samples: usize,
    pub seed: u64,
    /// Rounds of splitting polynomial zonotopes ([`project::MAX_SPLITS`] at most).
    pub splits: usize,
    pub width: u32,
    pub height: u32,
    /// Overrides the title (default: what the document is).
    pub title: Option<String>,
    /// Plans: draw the obstacles at this world time and emphasise the occupancy covering it
    /// (default: every time, coloured).
    pub time: Option<f64>,
}

impl Default for PlotSettings {
    fn default() -> Self {
        PlotSettings {
            view: View::Plane { dims: (0, 1) },
            samples: 0,
            seed: 1,
            splits: 4,
            width: 900,
            height: 640,
            title: None,
            time: None,
        }
    }
}

/// A document `plot` can draw.
#[derive(Debug, Clone, PartialEq)]
pub enum PlotDocument {
    /// A controller document (`reachsynth synth`, a stored primitive).
    Controller(Box<ControllerDocument>),
    /// A reachability result (`reachsynth reach`).
    Reach(Box<ReachResult>),
    /// A library document (`reachsynth library build`): its valid primitives' sets.
    Library(Box<LibraryDocument>),
    /// A plan (`reachsynth plan`, `POST /v1/plan`) with the request it answers.
    Plan {
        answer: Box<PlanAnswer>,
        request: Box<PlanRequest>,
        /// The state coordinates of the world position (the library's `vehicle.position`),
        /// when known: the goal and the steps' final sets are drawn there.
        positions: Option<[usize; 2]>,
    },
}

impl PlotDocument {
    /// Reads a document, telling the kinds apart by their fields: `format` names a controller
    /// document; `time_interval_sets` with `stats` is a reachability result; `answer` with
    /// `request` a stored plan. A stored primitive (`{"document": {…}}`) is unwrapped. A bare
    /// plan answer needs its request: [`PlotDocument::plan_from_json`].
    pub fn from_json(text: &str) -> Result<PlotDocument, PlotError> {
        let v: Value = serde_json::from_str(text)
            .map_err(|e| PlotError::Document(format!("not JSON: {e}")))?;
        Self::from_value(v)
    }

    pub fn from_value(v: Value) -> Result<PlotDocument, PlotError> {
        let Some(o) = v.as_object() else {
            return Err(PlotError::Document(
                "expected a JSON object (a controller document or a reachability result)".into(),
            ));
        };
        if let Some(inner) = o.get("document").filter(|d| d.is_object()) {
            return Self::from_value(inner.clone());
        }
        if let (Some(answer), Some(request)) = (o.get("answer"), o.get("request")) {
            // A stored plan (`GET /v1/plans/{id}`): the answer with its request.
            return Self::plan_from_json(&answer.to_string(), &request.to_string(), None);
        }
        let parse_error = |what: &str, e: serde_path_to_error::Error<serde_json::Error>| {
            PlotError::Document(format!("{what}: {}: {}", e.path(), e.inner()))
        };
        if o.get("format").is_some_and(|f| f == LIBRARY_FORMAT) {
            let lib: LibraryDocument = serde_path_to_error::deserialize(&v)
                .map_err(|e| parse_error("library document", e))?;
            return Ok(PlotDocument::Library(Box::new(lib)));
        }
        if let Some(format) = o.get("format") {
            if format != CONTROLLER_FORMAT {
                return Err(PlotError::Document(format!(
                    "format: {format} is not a document plot draws (expected \"{CONTROLLER_FORMAT}\" or \"{LIBRARY_FORMAT}\")"
                )));
            }
            let doc: ControllerDocument = serde_path_to_error::deserialize(&v)
                .map_err(|e| parse_error("controller document", e))?;
            return Ok(PlotDocument::Controller(Box::new(doc)));
        }
        if o.contains_key("steps") && o.contains_key("stop") && o.contains_key("status") {
            return Err(PlotError::Document(
                "a plan is drawn with the request it answers: give it (`--request FILE`)".into(),
            ));
        }
        if o.contains_key("time_interval_sets") && o.contains_key("stats") {
            let r: ReachResult = serde_path_to_error::deserialize(&v)
                .map_err(|e| parse_error("reachability result", e))?;
            return Ok(PlotDocument::Reach(Box::new(r)));
        }
        Err(PlotError::Document(
            "not a controller document (no `format`) nor a reachability result (no \
             `time_interval_sets` and `stats`)"
                .into(),
        ))
    }

    /// A plan answer (`reachsynth plan`, or a stored plan's `answer`), its request, and
    /// optionally its library (a document or a specification: only `vehicle.position` is
    /// read).
    pub fn plan_from_json(
        answer: &str,
        request: &str,
        library: Option<&str>,
    ) -> Result<PlotDocument, PlotError> {
        let read = |what: &str, text: &str| -> Result<Value, PlotError> {
            serde_json::from_str(text)
                .map_err(|e| PlotError::Document(format!("{what}: not JSON: {e}")))
        };
        let mut a = read("plan", answer)?;
        if let Some(inner) = a.get("answer").filter(|v| v.is_object()) {
            a = inner.clone();
        }
        let parse_error = |what: &str, e: serde_path_to_error::Error<serde_json::Error>| {
            PlotError::Document(format!("{what}: {}: {}", e.path(), e.inner()))
        };
        let answer: PlanAnswer =
            serde_path_to_error::deserialize(&a).map_err(|e| parse_error("plan", e))?;
        let request: PlanRequest = serde_path_to_error::deserialize(&read("request", request)?)
            .map_err(|e| parse_error("request", e))?;
        let positions = match library {
            None => None,
            Some(text) => {
                let lib = read("library", text)?;
                let vehicle = lib
                    .get("spec")
                    .unwrap_or(&lib)
                    .get("vehicle")
                    .ok_or_else(|| {
                        PlotError::Document("library: no vehicle (vehicle.position)".into())
                    })?;
                let p: [usize; 2] =
                    serde_json::from_value(vehicle.get("position").cloned().unwrap_or(Value::Null))
                        .map_err(|e| {
                            PlotError::Document(format!("library: vehicle.position: {e}"))
                        })?;
                Some(p)
            }
        };
        Ok(PlotDocument::Plan {
            answer: Box::new(answer),
            request: Box::new(request),
            positions,
        })
    }

    fn sets(&self) -> (&[TimedSet], &[TimedSet]) {
        match self {
            PlotDocument::Controller(d) => (&d.time_interval_sets, &d.time_point_sets),
            PlotDocument::Reach(r) => (&r.time_interval_sets, &r.time_point_sets),
            PlotDocument::Plan { .. } | PlotDocument::Library(_) => (&[], &[]),
        }
    }

    fn state_dim(&self) -> Option<usize> {
        match self {
            PlotDocument::Controller(d) => Some(d.problem.initial_set.dim()),
            PlotDocument::Reach(r) => r
                .time_interval_sets
                .first()
                .or(r.time_point_sets.first())
                .map(|s| s.set.dim()),
            PlotDocument::Library(l) => l
                .primitives
                .first()
                .map(|p| p.document.problem.initial_set.dim()),
            PlotDocument::Plan { .. } => None,
        }
    }

    /// State names from the controller's model, `x0, x1, …` otherwise.
    fn state_names(&self, n: usize) -> Vec<String> {
        let named = match self {
            PlotDocument::Controller(d) => d.problem.model.spec().ok().map(|s| s.states),
            PlotDocument::Library(l) => l
                .primitives
                .first()
                .and_then(|p| p.document.problem.model.spec().ok())
                .map(|s| s.states),
            PlotDocument::Reach(_) | PlotDocument::Plan { .. } => None,
        };
        named
            .filter(|s| s.len() == n)
            .unwrap_or_else(|| (0..n).map(|i| format!("x{i}")).collect())
    }
}

/// Draws `doc` as `settings` say.
pub fn figure(doc: &PlotDocument, settings: &PlotSettings) -> Result<Figure, PlotError> {
    if let PlotDocument::Library(lib) = doc {
        check_settings(doc, settings)?;
        let View::Plane { dims } = settings.view else {
            return Err(PlotError::Settings(
                "a library is drawn on two state coordinates: --dims i,j".into(),
            ));
        };
        let n = doc.state_dim().unwrap_or(0);
        let fig = library::library_figure(lib, dims, settings.splits, &doc.state_names(n))?;
        return Ok(sized(fig, settings));
    }
    if !matches!(doc, PlotDocument::Plan { .. })
        && doc.sets().0.is_empty()
        && doc.sets().1.is_empty()
    {
        return Err(PlotError::Empty(
            "the document has no reachable sets".into(),
        ));
    }
    check_settings(doc, settings)?;
    if let PlotDocument::Plan {
        answer,
        request,
        positions,
    } = doc
    {
        let fig = plan::plan_figure(answer, request, *positions, settings.time, settings.splits)?;
        return Ok(sized(fig, settings));
    }
    let n = doc.state_dim().unwrap_or(0);
    let names = doc.state_names(n);
    let samples = match doc {
        PlotDocument::Controller(d) if settings.samples > 0 => {
            Some(Samples::simulate(d, settings.samples, settings.seed)?)
        }
        _ => None,
    };
    let fig = match settings.view {
        View::Plane { dims } => plane(doc, dims, settings.splits, samples.as_ref(), &names)?,
        View::OverTime { dim } => over_time(doc, dim, settings.splits, samples.as_ref(), &names)?,
        View::Inputs { input } => inputs(doc, input, samples.as_ref())?,
    };
    Ok(sized(fig, settings))
}

/// The figure at the settings' size, with their title if they give one.
fn sized(mut fig: Figure, settings: &PlotSettings) -> Figure {
    fig.width = settings.width;
    fig.height = settings.height;
    if let Some(t) = &settings.title {
        fig.title = t.clone();
    }
    fig
}

/// The layer of the time-interval sets, coloured over `range`.
fn time_interval_layer(range: [f64; 2]) -> Layer {
    let mut l = Layer::new(
        "time-interval-sets",
        "time-interval sets",
        Style::filled(Color::BLUE, 0.45),
    );
    l.time_range = Some(range);
    l
}

/// The target state as a red dot at `point`.
fn target_layer(point: [f64; 2]) -> Layer {
    let mut st = Style::filled(Color::RED, 1.0);
    st.marker = 4.0;
    let mut l = Layer::new("target", "target state", st);
    l.items.push(Item::new(Shape::Points(vec![point])));
    l
}

/// An empty layer for the lines of `runs` sampled runs.
fn samples_layer(runs: usize) -> Layer {
    Layer::new(
        "samples",
        format!("{runs} sampled runs"),
        Style::outline(Color(20, 20, 20), 0.7),
    )
}

fn check_settings(doc: &PlotDocument, s: &PlotSettings) -> Result<(), PlotError> {
    let bad = |m: String| Err(PlotError::Settings(m));
    if s.samples > MAX_SAMPLES {
        return bad(format!("samples: {} > {MAX_SAMPLES}", s.samples));
    }
    if s.splits > project::MAX_SPLITS {
        return bad(format!("splits: {} > {}", s.splits, project::MAX_SPLITS));
    }
    if !(100..=MAX_PIXELS).contains(&s.width) || !(100..=MAX_PIXELS).contains(&s.height) {
        return bad(format!(
            "size: {}×{} pixels (each side 100..={MAX_PIXELS})",
            s.width, s.height
        ));
    }
    if let PlotDocument::Library(l) = doc
        && l.primitives.is_empty()
    {
        return Err(PlotError::Empty("the library has no primitives".into()));
    }
    if s.samples > 0 && !matches!(doc, PlotDocument::Controller(_)) {
        return bad("samples: only a controller document can be simulated".into());
    }
    if let PlotDocument::Plan { .. } = doc {
        if s.view != (View::Plane { dims: (0, 1) }) {
            return bad(
                "a plan is drawn in the world plane: no --dims, --over-time or --input".into(),
            );
        }
        if s.time.is_some_and(|t| !t.is_finite()) {
            return bad("time: must be finite".into());
        }
        return Ok(());
    }
    if s.time.is_some() {
        return bad("time: only plans are drawn at a time".into());
    }
    let n = doc.state_dim().unwrap_or(0);
    match s.view {
        View::Plane { dims: (i, j) } => {
            if n < 2 {
                return bad(format!(
                    "dims: the states have {n} coordinate(s); a plane needs two (use \
                     --over-time 0)"
                ));
            }
            if i == j || i >= n || j >= n {
                return bad(format!(
                    "dims: {i},{j} must be two different state coordinates in 0..{n}"
                ));
            }
        }
        View::OverTime { dim } if dim >= n => {
            return bad(format!("over-time: coordinate {dim} is not in 0..{n}"));
        }
        View::Inputs { input } => {
            let PlotDocument::Controller(d) = doc else {
                return bad("inputs: only a controller document has inputs".into());
            };
            let m = d.problem.input_set.dim();
            if input >= m {
                return bad(format!("inputs: input {input} is not in 0..{m}"));
            }
        }
        _ => {}
    }
    Ok(())
}

/// Sampled closed-loop runs: states and inputs with their times.
#[derive(Debug, Clone, Default)]
struct Samples {
    /// Per run: `(t, x)`.
    states: Vec<Vec<(f64, DVector<f64>)>>,
    /// Per run: `(t, u)`.
    inputs: Vec<Vec<(f64, Vec<f64>)>>,
}

impl Samples {
    fn simulate(doc: &ControllerDocument, samples: usize, seed: u64) -> Result<Samples, PlotError> {
        let mut out = Samples::default();
        closed_loop_samples(doc, samples, seed, |event| {
            match event {
                SampleEvent::State { run, t, x } => {
                    if out.states.len() <= run {
                        out.states.resize(run + 1, Vec::new());
                    }
                    out.states[run].push((t, x.clone()));
                }
                SampleEvent::Input { run, t, u } => {
                    if out.inputs.len() <= run {
                        out.inputs.resize(run + 1, Vec::new());
                    }
                    out.inputs[run].push((t, u.to_vec()));
                }
                SampleEvent::Final { .. } => {}
            }
            Ok(())
        })
        .map_err(PlotError::Simulation)?;
        Ok(out)
    }
}

fn set_error(what: impl Into<String>) -> impl FnOnce(SetError) -> PlotError {
    let what = what.into();
    move |source| PlotError::Set { what, source }
}

fn time_range(sets: &[TimedSet]) -> [f64; 2] {
    let lo = sets.iter().map(|s| s.t[0]).fold(f64::INFINITY, f64::min);
    let hi = sets
        .iter()
        .map(|s| *s.t.last().unwrap_or(&s.t[0]))
        .fold(f64::NEG_INFINITY, f64::max);
    if lo.is_finite() && hi.is_finite() {
        [lo, hi]
    } else {
        [0.0, 1.0]
    }
}

fn time_attr(t: &[f64]) -> String {
    t.iter()
        .map(|v| v.to_string())
        .collect::<Vec<_>>()
        .join(" ")
}

/// Where `t` falls in `range`, in [0, 1].
fn time_fraction(t: f64, [a, b]: [f64; 2]) -> f64 {
    if b > a { (t - a) / (b - a) } else { 0.0 }
}

/// The problem's sets of a controller document, for the context layers.
struct ProblemSets<'a> {
    initial: Option<&'a Set>,
    state_constraints: Option<&'a Set>,
    final_set: Option<&'a Set>,
    reached: Option<&'a Set>,
    target: Option<&'a [f64]>,
    horizon: Option<f64>,
}

fn problem_sets(doc: &PlotDocument) -> ProblemSets<'_> {
    match doc {
        PlotDocument::Controller(d) => ProblemSets {
            initial: Some(&d.problem.initial_set),
            state_constraints: d.problem.state_constraints.as_ref(),
            final_set: d.problem.final_set.as_ref(),
            reached: Some(&d.final_set),
            target: Some(&d.problem.target),
            horizon: Some(d.problem.time_horizon),
        },
        PlotDocument::Reach(_) | PlotDocument::Plan { .. } | PlotDocument::Library(_) => {
            ProblemSets {
                initial: None,
                state_constraints: None,
                final_set: None,
                reached: None,
                target: None,
                horizon: None,
            }
        }
    }
}

fn title_of(doc: &PlotDocument) -> String {
    match doc {
        PlotDocument::Controller(d) => {
            let model = d
                .problem
                .model
                .spec()
                .ok()
                .and_then(|s| s.name)
                .unwrap_or_else(|| "model".into());
            format!(
                "{model}: {} controller ({})",
                serde_json::to_value(d.problem.algorithm)
                    .ok()
                    .and_then(|v| v.as_str().map(str::to_string))
                    .unwrap_or_default(),
                if d.checks.valid { "valid" } else { "INVALID" }
            )
        }
        PlotDocument::Reach(r) => format!(
            "reachable sets ({} steps of {})",
            r.stats.steps, r.stats.time_step
        ),
        PlotDocument::Plan { answer, .. } => format!("plan over {}", answer.library),
        PlotDocument::Library(l) => format!("library {}", l.spec.name),
    }
}
