//! The `reachsynth` command line. Later layers add `reach`, `synth`, `serve`, … here.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use reachsynth::dynamics::{
    BUILTINS, ExprModel, ModelRef, Signal, SimulationRequest, builtin_spec,
};
use reachsynth::reach::{ReachProblem, reach};
use reachsynth::sets::Set;

#[derive(Parser)]
#[command(
    name = "reachsynth",
    version,
    about = "Verified controller synthesis for reach-avoid problems"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// Progress of `synth`, `reach`, `library build`, `plan` and `bench` on stderr: `auto` (a
    /// bar on a terminal, plain lines otherwise), `json` (one JSON object per report), `none`.
    #[arg(long, global = true, value_enum, default_value_t = ProgressArg::Auto)]
    progress: ProgressArg,
    /// No progress on stderr (as `--progress none`).
    #[arg(long, global = true)]
    quiet: bool,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum ProgressArg {
    Auto,
    Json,
    None,
}

/// The progress mode of this invocation (set once in `main`).
static PROGRESS: std::sync::OnceLock<reachsynth::cli::progress::ProgressMode> =
    std::sync::OnceLock::new();

/// The progress display of a long command.
fn progress(task: &str) -> reachsynth::cli::progress::CliProgress {
    use reachsynth::cli::progress::{CliProgress, ProgressMode};
    CliProgress::new(*PROGRESS.get().unwrap_or(&ProgressMode::Auto), task)
}

#[derive(Subcommand)]
enum Command {
    /// Validate a set in the JSON set format (api/sets.md) and print its type, dimension and
    /// box enclosure as JSON. Reads stdin when FILE is `-`.
    Set { file: PathBuf },
    /// Print a built-in model in the JSON model format (api/models.md).
    Model {
        /// Built-in name (`reachsynth model --list` lists them).
        name: Option<String>,
        /// Size of a family (`tanks`).
        #[arg(long)]
        n: Option<usize>,
        /// List the built-in models.
        #[arg(long)]
        list: bool,
        /// Print the compiled derivative statistics (tape sizes, non-zeros) instead of the spec.
        #[arg(long)]
        stats: bool,
    },
    /// Simulate a model (DOPRI5, restarts at input switches) and print the trajectory.
    /// Either give a request file (`--request`, format in api/models.md) or a model (a JSON
    /// file or a built-in name) with `--x0` and `--t-final`.
    Simulate {
        /// Model JSON file or built-in name.
        model: Option<String>,
        /// A simulation request file (JSON), `-` for stdin.
        #[arg(long, conflicts_with = "model")]
        request: Option<PathBuf>,
        /// Initial state, comma-separated.
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
        x0: Vec<f64>,
        /// Constant input, comma-separated (default zero).
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
        input: Vec<f64>,
        /// Constant disturbance, comma-separated (default zero).
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
        disturbance: Vec<f64>,
        #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
        t0: f64,
        #[arg(long)]
        t_final: Option<f64>,
        /// Output spacing (default: every integrator step).
        #[arg(long)]
        dt: Option<f64>,
        #[arg(long, default_value = "csv")]
        format: OutputFormat,
    },
    /// Run the synthesis service (HTTP/JSON API, worker pool, SQLite or PostgreSQL store).
    /// Settings: config/default.toml, then --config FILE, then REACHSYNTH_* variables, then
    /// these flags.
    Serve {
        /// A TOML file overriding config/default.toml.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Address to listen on (port 0: ephemeral, printed at start-up).
        #[arg(long)]
        listen: Option<String>,
        /// Directory of the SQLite database.
        #[arg(long)]
        data_dir: Option<PathBuf>,
        /// The database: `postgres://user@host/db`, or empty for SQLite under --data-dir.
        #[arg(long)]
        database_url: Option<String>,
        /// Worker threads: `auto` (cores − 1) or a number; 0 serves the API only.
        #[arg(long)]
        workers: Option<String>,
        /// Import a library document (`reachsynth library build`) before serving; repeatable.
        #[arg(long = "import")]
        imports: Vec<PathBuf>,
    },
    /// Run synthesis workers without HTTP against the service's database (SQLite under
    /// --data-dir, shared with `serve` on this machine, or PostgreSQL on any number of
    /// machines). SIGTERM: stop claiming, finish within shutdown_grace_seconds or hand the jobs
    /// back.
    Worker {
        /// A TOML file overriding config/default.toml.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Directory of the SQLite database.
        #[arg(long)]
        data_dir: Option<PathBuf>,
        /// The database: `postgres://user@host/db`, or empty for SQLite under --data-dir.
        #[arg(long)]
        database_url: Option<String>,
        /// Worker threads: `auto` (cores − 1) or a number ≥ 1.
        #[arg(long)]
        workers: Option<String>,
        /// Seconds running jobs may take to finish after SIGTERM before they are handed back.
        #[arg(long)]
        grace: Option<f64>,
    },
    /// Copy the service's database to DEST while it runs (a consistent snapshot, checked
    /// after writing); prints what the backup holds.
    Backup {
        /// The backup file to write (must not exist).
        dest: PathBuf,
        /// A TOML file overriding config/default.toml (for `data_dir`).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Directory of the SQLite database.
        #[arg(long)]
        data_dir: Option<PathBuf>,
    },
    /// Put a backup in place as the service's database (the service must be stopped; a
    /// database already there is kept beside it, renamed, never deleted).
    Restore {
        /// The backup file (from `reachsynth backup`).
        src: PathBuf,
        /// A TOML file overriding config/default.toml (for `data_dir`).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Directory of the SQLite database.
        #[arg(long)]
        data_dir: Option<PathBuf>,
    },
    /// API tokens of the service (api/service.md "Access control"), written to its database
    /// directly (no server needed; one that runs sees the change at its next request).
    Token {
        #[command(subcommand)]
        action: TokenCommand,
    },
    /// Print the OpenAPI 3.1 document of the service API (committed as api/openapi.json).
    Openapi,
    /// Release benchmarks that print a table (`reachsynth bench reach`).
    Bench {
        #[arg(value_enum)]
        suite: BenchSuite,
        /// `synth`: run only the cases whose name or algorithm contains this text
        /// (e.g. `roc`, `tanks`).
        #[arg(long)]
        only: Option<String>,
    },
    /// Synthesize a verified controller for a reach-avoid problem (api/problem.md) and print
    /// the controller document (api/controller.md) as JSON.
    Synth {
        /// Problem file (JSON), `-` for stdin.
        problem: PathBuf,
        /// Write the document here instead of stdout.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Evaluate a controller document's law: one JSON request per stdin line,
    /// `{"t": …, "x_step": […], "x": […]}` or an array of them; one JSON answer per line,
    /// `{"u": […]}` or `{"error": "…"}` (arrays answered by arrays).
    Control {
        /// Controller document (api/controller.md).
        controller: PathBuf,
    },
    /// Closed-loop random simulation of a controller document: every sample against the
    /// verified sets, U, X and X_f. Prints a JSON summary; exits non-zero on any violation.
    Verify {
        controller: PathBuf,
        #[arg(long, default_value_t = 200)]
        samples: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Draw a controller document, a reachability result or a plan as SVG (or PNG): the sets
    /// projected onto two state coordinates (`--dims`), one coordinate over time
    /// (`--over-time`) or one input over time (`--input`), sampled closed-loop runs on top
    /// (`--samples`); a plan (with `--request`) in the world plane. Every set is drawn by an
    /// outer approximation (api/plot.md). Writes SVG to stdout without `--out`.
    Plot {
        /// The document (JSON), `-` for stdin.
        document: PathBuf,
        /// The planning request a plan answers (plans only).
        #[arg(long)]
        request: Option<PathBuf>,
        /// Plans: the library (document or specification) whose vehicle says which states are
        /// the world position, to draw the goal and the steps' final sets there.
        #[arg(long, requires = "request")]
        library: Option<PathBuf>,
        /// Plans: the obstacles at this world time, the occupancy covering it emphasised.
        #[arg(long, allow_hyphen_values = true)]
        time: Option<f64>,
        /// Two state coordinates, 0-based: `--dims 0,1`.
        #[arg(long, value_delimiter = ',', conflicts_with_all = ["over_time", "input"])]
        dims: Option<Vec<usize>>,
        /// One state coordinate over time.
        #[arg(long, conflicts_with = "input")]
        over_time: Option<usize>,
        /// One input over time (controller documents).
        #[arg(long)]
        input: Option<usize>,
        /// Sampled closed-loop runs drawn on top (controller documents; the simulation of
        /// `verify`).
        #[arg(long, default_value_t = 0)]
        samples: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Rounds of splitting polynomial zonotopes (2^splits pieces per set).
        #[arg(long, default_value_t = 4)]
        splits: usize,
        #[arg(long, default_value_t = 900)]
        width: u32,
        #[arg(long, default_value_t = 640)]
        height: u32,
        #[arg(long)]
        title: Option<String>,
        /// Write here; a `.png` name writes PNG, anything else SVG.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Primitive libraries of a maneuver automaton (api/library.md).
    Library {
        #[command(subcommand)]
        action: LibraryCommand,
    },
    /// Plan over a library document offline (api/planner.md): search, verify, print the
    /// answer as JSON. Exits non-zero when there is no plan.
    Plan {
        /// Planning request (JSON), `-` for stdin; or none with `--scenario`.
        request: Option<PathBuf>,
        /// Library document (from `reachsynth library build`).
        #[arg(long)]
        library: PathBuf,
        /// A CommonRoad scenario (XML 2020a) instead of a request: its lanelets, obstacles
        /// and planning problem.
        #[arg(long, conflicts_with = "request")]
        scenario: Option<PathBuf>,
        /// With `--scenario`: the planning problem's id (default: the first).
        #[arg(long, requires = "scenario")]
        planning_problem: Option<String>,
        /// With `--scenario`: the state that is the velocity.
        #[arg(long, requires = "scenario")]
        velocity_state: Option<usize>,
        /// With `--scenario`: the state that is the orientation (default: the vehicle's heading).
        #[arg(long, requires = "scenario")]
        orientation_state: Option<usize>,
        /// Write the answer here instead of stdout.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Execute a plan offline: one JSON request per stdin line, `{"t", "x_step", "x"}` in the
    /// world frame and clock; one answer per line (the active step's input, or an error).
    PlanControl {
        /// A plan answer (from `reachsynth plan`).
        plan: PathBuf,
        #[arg(long)]
        library: PathBuf,
    },
    /// Compute outer approximations of the reachable sets of a problem (api/reach.md) and
    /// print the result as JSON.
    Reach {
        /// Problem file (JSON), `-` for stdin.
        problem: PathBuf,
        /// Write the result here instead of stdout.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

/// Where the service's database is (as for `serve`).
#[derive(clap::Args)]
struct StoreArgs {
    /// A TOML file overriding config/default.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Directory of the SQLite database.
    #[arg(long)]
    data_dir: Option<PathBuf>,
    /// The database: `postgres://user@host/db`, or empty for SQLite under --data-dir.
    #[arg(long)]
    database_url: Option<String>,
}

#[derive(Subcommand)]
enum TokenCommand {
    /// Make a token and print it (once; only its SHA-256 digest is stored) on stdout.
    Create {
        /// The owner of what the token creates (tokens with one name share an owner).
        #[arg(long)]
        name: String,
        /// read | submit | admin.
        #[arg(long)]
        role: String,
        /// A duration (90d, 12h, 30m, 45s, 2w) or a UTC date or time (2027-01-31,
        /// 2027-01-31T12:00:00Z); default: never.
        #[arg(long)]
        expires: Option<String>,
        /// Jobs of the owner that may wait at once (default: quota_max_queued_jobs).
        #[arg(long)]
        max_queued_jobs: Option<i64>,
        /// Jobs of the owner that may run at once (default: quota_max_running_jobs).
        #[arg(long)]
        max_running_jobs: Option<i64>,
        /// Requests per minute (default: quota_requests_per_minute).
        #[arg(long)]
        requests_per_minute: Option<i64>,
        #[command(flatten)]
        store: StoreArgs,
    },
    /// List the tokens as JSON (no secrets, no digests).
    List {
        #[command(flatten)]
        store: StoreArgs,
    },
    /// Revoke the token with this id, or every token of this name; refused from the next
    /// request on.
    Revoke {
        id_or_name: String,
        #[command(flatten)]
        store: StoreArgs,
    },
}

#[derive(Subcommand)]
enum LibraryCommand {
    /// Synthesize every member of a library specification on all cores and write one
    /// self-contained library document (members, mirrors, occupancies, graph).
    Build {
        /// Library specification (JSON), `-` for stdin.
        spec: PathBuf,
        /// Where to write the library document.
        #[arg(long)]
        out: PathBuf,
        /// Members synthesized at once (default: the number of cores).
        #[arg(long)]
        threads: Option<usize>,
    },
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum BenchSuite {
    /// Reachability: the example problems and a tanks scaling series with "lin".
    Reach,
    /// Synthesis: the thesis benchmarks of examples/problems beside the thesis' numbers.
    Synth,
    /// The service under load: 1,000 stored primitives, busy workers, loopback clients.
    Service,
    /// The maneuver automaton: a car library build, graph updates and `contains_state` at
    /// 100, 1,000 and 10,000 primitives with busy workers.
    Automaton,
    /// Planning: the take-over and a 120-obstacle road, with and without dominance.
    Planner,
    /// The job queue: claim-to-finish throughput for 1, 4 and 16 worker threads, submit-to-start
    /// latency and the heartbeat, on SQLite and on the PostgreSQL server of
    /// REACHSYNTH_TEST_POSTGRES (default postgres://postgres@127.0.0.1:5432/postgres).
    Queue,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum OutputFormat {
    Csv,
    Json,
}

/// `reachsynth library build`: members in parallel, one line per finished member on stderr.
fn library_build(spec: &PathBuf, out: &PathBuf, threads: Option<usize>) -> Result<String, String> {
    use reachsynth::planner::library::{build_library, check_library};
    let text = read_input(spec).map_err(|e| format!("{}: {e}", spec.display()))?;
    let value = reachsynth::input::parse_value(text.as_bytes())
        .map_err(|e| format!("{}: {e}", spec.display()))?;
    let lib = check_library(value).map_err(|e| format!("{}: {e}", spec.display()))?;
    let threads = threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    let total = lib.members.len();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let shown = progress("library build");
    shown.note(&format!(
        "{}: {total} members on {threads} threads",
        lib.spec.name
    ));
    let doc = build_library(&lib, threads, &|member, result| {
        use reachsynth::synth::hooks::Progress;
        let k = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        let what = match result {
            Ok(d) if d.checks.valid => format!(
                "valid, csize {:.4}, {:.1} s",
                d.metrics.csize, d.metrics.seconds_total
            ),
            Ok(d) => format!("invalid: {}", d.checks.failures()),
            Err(e) => format!("failed: {e}"),
        };
        shown.note(&format!("[{k}/{total}] {}: {what}", member.name));
        shown.report(&reachsynth::synth::hooks::ProgressReport::phase(
            "members", k, total,
        ));
    })
    .map_err(|e| e.to_string())?;
    shown.finish();
    let json = serde_json::to_string(&doc).expect("library documents serialize");
    std::fs::write(out, json).map_err(|e| format!("{}: {e}", out.display()))?;
    let valid = doc.primitives.iter().filter(|p| p.valid).count();
    Ok(format!(
        "wrote {} ({} members, {} primitives of which {valid} valid, {} edges; {:.1} s)",
        out.display(),
        doc.members.len(),
        doc.primitives.len(),
        doc.graph.edges.len(),
        doc.metrics.seconds_total
    ))
}

fn load_planning_library(
    path: &PathBuf,
) -> Result<reachsynth::planner::plan::PlanningLibrary, String> {
    let text = read_input(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let doc: reachsynth::planner::library::LibraryDocument =
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    reachsynth::planner::plan::PlanningLibrary::from_document(&doc)
        .map_err(|e| format!("{}: {e}", path.display()))
}

/// What `reachsynth plan` plans: a request file or a CommonRoad scenario.
enum PlanSource {
    Request(PathBuf),
    Scenario {
        path: PathBuf,
        planning_problem: Option<String>,
        velocity_state: Option<usize>,
        orientation_state: Option<usize>,
    },
}

/// `reachsynth plan`: the answer on stdout (or `--out`), a summary on stderr.
fn plan_offline(
    source: &PlanSource,
    library: &PathBuf,
    out: Option<&PathBuf>,
) -> Result<String, String> {
    use reachsynth::planner::commonroad::{
        ScenarioPlanRequest, ScenarioSource, request_from_scenario,
    };
    use reachsynth::planner::plan::{PlanStatus, parse_request, solve_reporting};
    let lib = load_planning_library(library)?;
    let (req, request) = match source {
        PlanSource::Request(request) => {
            let text = read_input(request).map_err(|e| format!("{}: {e}", request.display()))?;
            let value = reachsynth::input::parse_object(text.as_bytes())
                .map_err(|e| format!("{}: {e}", request.display()))?;
            let req = parse_request(serde_json::Value::Object(value))
                .map_err(|e| format!("{}: {e}", request.display()))?;
            (req, request)
        }
        PlanSource::Scenario {
            path,
            planning_problem,
            velocity_state,
            orientation_state,
        } => {
            let xml = read_input(path).map_err(|e| format!("{}: {e}", path.display()))?;
            let s = ScenarioPlanRequest {
                library: None,
                scenario: ScenarioSource {
                    xml,
                    planning_problem: planning_problem.clone(),
                    velocity_state: *velocity_state,
                    orientation_state: *orientation_state,
                },
                limits: Default::default(),
                search: Default::default(),
            };
            let req = request_from_scenario(&s, &lib)
                .map_err(|e| format!("{}: {}", path.display(), e.message))?;
            (req, path)
        }
    };
    let shown = progress("plan");
    {
        use reachsynth::synth::hooks::Progress;
        shown.report(&reachsynth::synth::hooks::ProgressReport::phase(
            "search", 0, 1,
        ));
    }
    let answer =
        solve_reporting(&lib, &req, &shown).map_err(|e| format!("{}: {e}", request.display()))?;
    shown.finish();
    let json = serde_json::to_string(&answer).expect("answers serialize");
    let s = &answer.stats;
    let summary = match answer.status {
        PlanStatus::Found => format!(
            "verified plan of {} steps, {:.3} s long ({:?}); {} nodes expanded, {} generated, {:.1} ms",
            answer.steps.len(),
            answer.duration.unwrap_or(0.0),
            answer.stop,
            s.expanded,
            s.generated,
            s.seconds * 1e3
        ),
        PlanStatus::NoPlan => format!(
            "no plan: {:?}; {} nodes expanded, {} generated, {:.1} ms",
            answer.reason,
            s.expanded,
            s.generated,
            s.seconds * 1e3
        ),
    };
    eprintln!("{summary}");
    let written = match out {
        Some(path) => {
            std::fs::write(path, &json).map_err(|e| format!("{}: {e}", path.display()))?;
            format!("wrote {}", path.display())
        }
        None => json,
    };
    match answer.status {
        PlanStatus::Found => Ok(written),
        PlanStatus::NoPlan => {
            println!("{written}");
            Err(summary)
        }
    }
}

/// `reachsynth plan-control`: world-frame control requests on stdin, one answer per line.
fn plan_control(plan: &PathBuf, library: &PathBuf) -> Result<String, String> {
    use reachsynth::planner::plan::execute::PlanExecutor;
    use std::io::{BufRead, Write};
    let lib = load_planning_library(library)?;
    let text = read_input(plan).map_err(|e| format!("{}: {e}", plan.display()))?;
    let answer: reachsynth::planner::plan::PlanAnswer =
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", plan.display()))?;
    let exec =
        PlanExecutor::from_answer(&lib, &answer).map_err(|e| format!("{}: {e}", plan.display()))?;
    let stdin = std::io::stdin();
    let mut stdout = std::io::stdout().lock();
    for line in stdin.lock().lines() {
        let line = line.map_err(|e| format!("stdin: {e}"))?;
        if line.trim().is_empty() {
            continue;
        }
        let answer = match serde_json::from_str::<serde_json::Value>(&line) {
            Ok(v) => match reachsynth::synth::certified::ControlRequest::from_json(&v)
                .and_then(|r| exec.control(&r))
            {
                Ok(a) => serde_json::to_value(a).expect("answers serialize"),
                Err(e) => serde_json::json!({ "error": e }),
            },
            Err(e) => {
                serde_json::json!({ "error": {"field": "body", "message": format!("invalid JSON: {e}")} })
            }
        };
        writeln!(stdout, "{answer}").map_err(|e| e.to_string())?;
        stdout.flush().map_err(|e| e.to_string())?;
    }
    Ok(String::new())
}

fn read_input(path: &PathBuf) -> std::io::Result<String> {
    if path.as_os_str() == "-" {
        std::io::read_to_string(std::io::stdin())
    } else {
        std::fs::read_to_string(path)
    }
}

fn run(cli: Cli) -> Result<String, String> {
    match cli.command {
        Command::Set { file } => {
            let text = read_input(&file).map_err(|e| format!("{}: {e}", file.display()))?;
            let set = Set::from_json(&text).map_err(|e| format!("{}: {e}", file.display()))?;
            let hull = set.interval_hull().map_err(|e| e.to_string())?;
            let info = serde_json::json!({
                "type": set.type_name(),
                "dim": set.dim(),
                "interval_hull": Set::Interval(hull),
            });
            Ok(serde_json::to_string_pretty(&info).expect("json value serializes"))
        }
        Command::Model { list: true, .. } => Ok(BUILTINS.join("\n")),
        Command::Model { name: None, .. } => Err("give a model name or --list".into()),
        Command::Model {
            name: Some(name),
            n,
            stats,
            ..
        } => {
            let spec = builtin_spec(&name, n).map_err(|e| e.to_string())?;
            // Compile once so a printed model is known to be valid.
            let model = ExprModel::from_spec(spec.clone()).map_err(|e| e.to_string())?;
            Ok(if stats {
                serde_json::to_string_pretty(&model.tape_stats()).expect("stats serialize")
            } else {
                serde_json::to_string_pretty(&spec).expect("specs serialize")
            })
        }
        Command::Simulate {
            model,
            request,
            x0,
            input,
            disturbance,
            t0,
            t_final,
            dt,
            format,
        } => {
            let req = match (request, model) {
                (Some(path), _) => {
                    let text = read_input(&path).map_err(|e| format!("{}: {e}", path.display()))?;
                    serde_json::from_str::<SimulationRequest>(&text)
                        .map_err(|e| format!("{}: {e}", path.display()))?
                }
                (None, Some(m)) => {
                    let model = if std::path::Path::new(&m).is_file() {
                        let text = std::fs::read_to_string(&m).map_err(|e| format!("{m}: {e}"))?;
                        ModelRef::Spec(
                            serde_json::from_str(&text).map_err(|e| format!("{m}: {e}"))?,
                        )
                    } else {
                        ModelRef::Name(m)
                    };
                    SimulationRequest {
                        model,
                        x0,
                        t0,
                        t_final: t_final.ok_or("--t-final is required")?,
                        input: (!input.is_empty()).then_some(Signal::Constant(input)),
                        disturbance: (!disturbance.is_empty())
                            .then_some(Signal::Constant(disturbance)),
                        dt,
                        integrator: Default::default(),
                    }
                }
                (None, None) => return Err("give a model or --request".into()),
            };
            let result = req.run().map_err(|e| e.to_string())?;
            Ok(match format {
                OutputFormat::Csv => result.to_csv().trim_end().to_string(),
                OutputFormat::Json => serde_json::to_string(&result).expect("results serialize"),
            })
        }
        Command::Serve {
            config,
            listen,
            data_dir,
            database_url,
            workers,
            imports,
        } => service_commands::serve(config, listen, data_dir, database_url, workers, imports),
        Command::Worker {
            config,
            data_dir,
            database_url,
            workers,
            grace,
        } => service_commands::worker(config, data_dir, database_url, workers, grace),
        Command::Backup {
            dest,
            config,
            data_dir,
        } => service_commands::backup(dest, config, data_dir),
        Command::Restore {
            src,
            config,
            data_dir,
        } => service_commands::restore(src, config, data_dir),
        Command::Token { action } => service_commands::token(action),
        Command::Openapi => service_commands::openapi(),
        Command::Bench {
            suite: BenchSuite::Reach,
            ..
        } => bench_reach(),
        Command::Bench {
            suite: BenchSuite::Synth,
            only,
        } => bench_synth(only.as_deref()),
        Command::Bench {
            suite: BenchSuite::Automaton,
            ..
        } => reachsynth::planner::bench::run(&progress("bench automaton")),
        Command::Bench {
            suite: BenchSuite::Planner,
            ..
        } => reachsynth::planner::plan::bench::run(&progress("bench planner")),
        Command::Bench {
            suite: BenchSuite::Service,
            ..
        } => service_commands::bench(),
        Command::Bench {
            suite: BenchSuite::Queue,
            ..
        } => service_commands::bench_queue(),
        Command::Synth { problem, out } => {
            let text = read_input(&problem).map_err(|e| format!("{}: {e}", problem.display()))?;
            let p: reachsynth::synth::problem::SynthesisProblem =
                reachsynth::input::problem_document(text.as_bytes(), "synthesis", &JOB_COMMANDS)
                    .map_err(|e| format!("{}: {e}", problem.display()))?;
            let shown = progress("synth");
            let cancel = reachsynth::synth::hooks::Cancel::new();
            let hooks = reachsynth::synth::hooks::Hooks {
                progress: &shown,
                cancel: &cancel,
            };
            let doc = reachsynth::synth::problem::synthesize_with(&p, hooks)
                .map_err(|e| e.to_string())?;
            shown.finish();
            let json = serde_json::to_string(&doc).expect("documents serialize");
            let summary = format!(
                "{} controller: valid {}, csize {:.4}, input margin {:.4}, {:.3} s",
                doc.controller.kind,
                doc.checks.valid,
                doc.metrics.csize,
                doc.checks.input.margin,
                doc.metrics.seconds_total
            );
            // The document is always written; a controller that fails a check exits non-zero.
            let written = match out {
                Some(path) => {
                    std::fs::write(&path, json).map_err(|e| format!("{}: {e}", path.display()))?;
                    format!("wrote {} ({summary})", path.display())
                }
                None => json,
            };
            if doc.checks.valid {
                Ok(written)
            } else {
                println!("{written}");
                Err(format!(
                    "the controller failed its checks: {}",
                    serde_json::to_string(&doc.checks).expect("checks serialize")
                ))
            }
        }
        Command::Library {
            action: LibraryCommand::Build { spec, out, threads },
        } => library_build(&spec, &out, threads),
        Command::Plan {
            request,
            library,
            scenario,
            planning_problem,
            velocity_state,
            orientation_state,
            out,
        } => {
            let source = match (request, scenario) {
                (Some(r), None) => PlanSource::Request(r),
                (None, Some(path)) => PlanSource::Scenario {
                    path,
                    planning_problem,
                    velocity_state,
                    orientation_state,
                },
                _ => return Err("give a request file or --scenario".into()),
            };
            plan_offline(&source, &library, out.as_ref())
        }
        Command::PlanControl { plan, library } => plan_control(&plan, &library),
        Command::Control { controller } => {
            let doc = load_controller(&controller)?;
            control_loop(doc)
        }
        Command::Plot {
            document,
            request,
            library,
            time,
            dims,
            over_time,
            input,
            samples,
            seed,
            splits,
            width,
            height,
            title,
            out,
        } => {
            use reachsynth::plot::{PlotDocument, PlotSettings, View};
            let text = read_input(&document).map_err(|e| format!("{}: {e}", document.display()))?;
            let doc = match &request {
                Some(r) => {
                    let req = read_input(r).map_err(|e| format!("{}: {e}", r.display()))?;
                    let lib = match &library {
                        Some(l) => {
                            Some(read_input(l).map_err(|e| format!("{}: {e}", l.display()))?)
                        }
                        None => None,
                    };
                    PlotDocument::plan_from_json(&text, &req, lib.as_deref())
                }
                None => PlotDocument::from_json(&text),
            }
            .map_err(|e| format!("{}: {e}", document.display()))?;
            let view = match (dims, over_time, input) {
                (_, Some(dim), _) => View::OverTime { dim },
                (_, _, Some(input)) => View::Inputs { input },
                (Some(d), _, _) if d.len() == 2 => View::Plane { dims: (d[0], d[1]) },
                (Some(d), _, _) => {
                    return Err(format!(
                        "--dims: two coordinates i,j, not {} value(s)",
                        d.len()
                    ));
                }
                (None, None, None) => View::Plane { dims: (0, 1) },
            };
            let settings = PlotSettings {
                view,
                samples,
                seed,
                splits,
                width,
                height,
                title,
                time,
            };
            let fig = reachsynth::plot::figure(&doc, &settings).map_err(|e| e.to_string())?;
            match out {
                Some(path)
                    if path
                        .extension()
                        .is_some_and(|e| e.eq_ignore_ascii_case("png")) =>
                {
                    #[cfg(feature = "png")]
                    {
                        let png = reachsynth::plot::render::png(&fig).map_err(|e| e.to_string())?;
                        std::fs::write(&path, png)
                            .map_err(|e| format!("{}: {e}", path.display()))?;
                        Ok(format!("wrote {}", path.display()))
                    }
                    #[cfg(not(feature = "png"))]
                    {
                        Err(format!(
                            "{}: PNG needs the `png` cargo feature (write .svg)",
                            path.display()
                        ))
                    }
                }
                Some(path) => {
                    std::fs::write(&path, fig.to_svg())
                        .map_err(|e| format!("{}: {e}", path.display()))?;
                    Ok(format!("wrote {}", path.display()))
                }
                None => Ok(fig.to_svg().trim_end().to_string()),
            }
        }
        Command::Verify {
            controller,
            samples,
            seed,
        } => {
            if samples == 0 || samples > 1_000_000 {
                return Err("--samples must be in 1..=1000000".into());
            }
            let doc = load_controller(&controller)?;
            let report = reachsynth::synth::problem::verify(&doc, samples, seed)?;
            let json = serde_json::to_string_pretty(&report).expect("reports serialize");
            if report.violations.is_empty() {
                Ok(json)
            } else {
                println!("{json}");
                Err(format!("{} violation(s) found", report.violations.len()))
            }
        }
        Command::Reach { problem, out } => {
            let text = read_input(&problem).map_err(|e| format!("{}: {e}", problem.display()))?;
            let p: ReachProblem =
                reachsynth::input::problem_document(text.as_bytes(), "reach", &JOB_COMMANDS)
                    .map_err(|e| format!("{}: {e}", problem.display()))?;
            let shown = progress("reach");
            let result = reachsynth::reach::reach_monitored(&p, &|step, steps| {
                use reachsynth::synth::hooks::Progress;
                shown.report(&reachsynth::synth::hooks::ProgressReport::phase(
                    "reach", step, steps,
                ));
                false
            })
            .map_err(|e| e.to_string())?;
            shown.finish();
            let json = serde_json::to_string(&result).expect("results serialize");
            match out {
                Some(path) => {
                    std::fs::write(&path, json).map_err(|e| format!("{}: {e}", path.display()))?;
                    Ok(format!(
                        "wrote {} ({} steps, {:.3} s)",
                        path.display(),
                        result.stats.steps,
                        result.stats.seconds
                    ))
                }
                None => Ok(json),
            }
        }
    }
}

/// The reach benchmark table: case, algorithm, steps, seconds, max generators, final hull width.
fn bench_reach() -> Result<String, String> {
    let mut cases: Vec<(String, ReachProblem)> = [
        (
            "vanderpol_lin",
            include_str!("../examples/reach/vanderpol_lin.json"),
        ),
        (
            "tank6_cora",
            include_str!("../examples/reach/tank6_cora.json"),
        ),
        ("linear5d", include_str!("../examples/reach/linear5d.json")),
        ("car_lin", include_str!("../examples/reach/car_lin.json")),
        ("cart_lin", include_str!("../examples/reach/cart_lin.json")),
        (
            "laub_loomis_poly",
            include_str!("../examples/reach/laub_loomis_poly.json"),
        ),
    ]
    .iter()
    .map(|(n, t)| {
        (
            n.to_string(),
            serde_json::from_str(t).expect("example problems parse"),
        )
    })
    .collect();
    for n in [2usize, 4, 8, 16, 32] {
        let c = vec![10.0; n];
        let g: Vec<Vec<f64>> = (0..n)
            .map(|i| (0..n).map(|j| if i == j { 0.2 } else { 0.0 }).collect())
            .collect();
        let u_eq = 0.015 * (2.0f64 * 9.81 * 10.0).sqrt();
        let text = serde_json::json!({
            "model": {"builtin": "tanks", "n": n},
            "initial_set": {"type": "zonotope", "center": c, "generators": g},
            "input_set": {"type": "interval", "lower": [u_eq - 0.005], "upper": [u_eq + 0.005]},
            "disturbance_set": {"type": "interval", "lower": [-0.002], "upper": [0.002]},
            "time_horizon": 120.0,
            "options": {"algorithm": "lin", "time_step": 2.0, "zonotope_order": 20}
        });
        cases.push((
            format!("tanks{n}_lin"),
            serde_json::from_value(text).expect("tanks problem"),
        ));
    }
    for name in ["vanderpol_lin", "tank6_cora", "car_lin"] {
        let mut p = cases
            .iter()
            .find(|c| c.0 == name)
            .expect("case exists")
            .1
            .clone();
        p.options.algorithm = reachsynth::reach::Algorithm::Poly;
        cases.push((format!("{}_poly", name.trim_end_matches("_lin")), p));
    }
    // The Laub–Loomis case with conservative linearization, for comparison.
    let mut p = cases
        .iter()
        .find(|c| c.0 == "laub_loomis_poly")
        .expect("case exists")
        .1
        .clone();
    p.options.algorithm = reachsynth::reach::Algorithm::Lin;
    p.options.tensor_order = 2;
    cases.push(("laub_loomis_lin".into(), p));
    let mut out = String::from(
        "| case | algorithm | steps | seconds | max generators | final hull width (max over dims) |\n|---|---|---|---|---|---|\n",
    );
    let shown = progress("bench reach");
    let total = cases.len();
    for (k, (name, p)) in cases.iter().enumerate() {
        {
            use reachsynth::synth::hooks::Progress;
            shown.report(&reachsynth::synth::hooks::ProgressReport::phase(
                name, k, total,
            ));
        }
        let r = reach(p, &|| false).map_err(|e| format!("{name}: {e}"))?;
        shown.note(&format!(
            "{name}: {} steps, {:.3} s",
            r.stats.steps, r.stats.seconds
        ));
        let width = match &r
            .time_interval_sets
            .last()
            .expect("at least one step")
            .interval_hull
        {
            Set::Interval(b) => b.width().max(),
            _ => f64::NAN,
        };
        out.push_str(&format!(
            "| {name} | {:?} | {} | {:.4} | {} | {:.6} |\n",
            r.stats.algorithm, r.stats.steps, r.stats.seconds, r.stats.max_generators, width
        ));
    }
    Ok(out.trim_end().to_string())
}

/// The synthesis benchmark table: thesis Tab. 5.1, 5.2 and 6.1–6.4 (MATLAB on an i7-9700K;
/// ROC on 8 cores) beside reachsynth's wall time and csize (5.37). Tanks 16 and 32 have no
/// thesis numbers (the n-scaling series).
fn bench_synth(only: Option<&str>) -> Result<String, String> {
    let cases = [
        (
            "bicycle",
            include_str!("../examples/problems/bicycle_gsc.json"),
            27.5,
            0.92,
        ),
        (
            "bicycle",
            include_str!("../examples/problems/bicycle_pgsc1.json"),
            36.9,
            0.65,
        ),
        (
            "vanderpol",
            include_str!("../examples/problems/vanderpol_gsc.json"),
            15.50,
            1.22,
        ),
        (
            "vanderpol",
            include_str!("../examples/problems/vanderpol_pgsc1.json"),
            20.44,
            1.09,
        ),
        (
            "vanderpol",
            include_str!("../examples/problems/vanderpol_pgsc2.json"),
            18.52,
            0.79,
        ),
        (
            "bicycle (X_f)",
            include_str!("../examples/problems/bicycle_ipgsc1.json"),
            196.0,
            0.17,
        ),
        (
            "vanderpol (X_f)",
            include_str!("../examples/problems/vanderpol_ipgsc2.json"),
            146.66,
            0.67,
        ),
        (
            "space rendezvous",
            include_str!("../examples/problems/space_rendezvous_roc.json"),
            553.0,
            0.19,
        ),
        (
            "kinematic car",
            include_str!("../examples/problems/kinematic_car_roc.json"),
            487.0,
            0.39,
        ),
        (
            "tanks n=2",
            include_str!("../examples/problems/tanks2_roc.json"),
            30.0,
            0.48,
        ),
        (
            "tanks n=4",
            include_str!("../examples/problems/tanks4_roc.json"),
            102.0,
            2.00,
        ),
        (
            "tanks n=6",
            include_str!("../examples/problems/tanks6_roc.json"),
            383.0,
            4.00,
        ),
        (
            "tanks n=8",
            include_str!("../examples/problems/tanks8_roc.json"),
            1209.0,
            6.06,
        ),
        (
            "tanks n=16",
            include_str!("../examples/problems/tanks16_roc.json"),
            f64::NAN,
            f64::NAN,
        ),
        (
            "tanks n=32",
            include_str!("../examples/problems/tanks32_roc.json"),
            f64::NAN,
            f64::NAN,
        ),
        (
            "space rendezvous",
            include_str!("../examples/problems/space_rendezvous_iproc.json"),
            732.0,
            0.15,
        ),
        (
            "kinematic car",
            include_str!("../examples/problems/kinematic_car_iproc.json"),
            497.0,
            0.13,
        ),
        (
            "tanks n=2",
            include_str!("../examples/problems/tanks2_iproc.json"),
            116.0,
            0.17,
        ),
        (
            "tanks n=4",
            include_str!("../examples/problems/tanks4_iproc.json"),
            218.0,
            1.62,
        ),
        (
            "tanks n=6",
            include_str!("../examples/problems/tanks6_iproc.json"),
            473.0,
            3.66,
        ),
        (
            "tanks n=8",
            include_str!("../examples/problems/tanks8_iproc.json"),
            1056.0,
            5.77,
        ),
        (
            "tanks n=16",
            include_str!("../examples/problems/tanks16_iproc.json"),
            f64::NAN,
            f64::NAN,
        ),
        (
            "tanks n=32",
            include_str!("../examples/problems/tanks32_iproc.json"),
            f64::NAN,
            f64::NAN,
        ),
    ];
    let mut out = String::from(
        "| case | algorithm | κ | seconds | csize | valid | thesis seconds | thesis csize | speed-up |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    let shown = progress("bench synth");
    let total = cases.len();
    for (k, (name, text, t_thesis, c_thesis)) in cases.into_iter().enumerate() {
        let p: reachsynth::synth::problem::SynthesisProblem =
            serde_json::from_str(text).map_err(|e| format!("{name}: {e}"))?;
        if only.is_some_and(|o| !name.contains(o) && p.algorithm.name() != o) {
            continue;
        }
        {
            use reachsynth::synth::hooks::Progress;
            let mut r = reachsynth::synth::hooks::ProgressReport::phase(name, k, total);
            r.phase = format!("{name} ({})", p.algorithm.name());
            shown.report(&r);
        }
        let doc = reachsynth::synth::problem::synthesize(&p).map_err(|e| format!("{name}: {e}"))?;
        shown.note(&format!(
            "{name} ({}): csize {:.4}, {:.2} s",
            p.algorithm.name(),
            doc.metrics.csize,
            doc.metrics.seconds_total
        ));
        let m = &doc.metrics;
        let phases = match (m.seconds_param_reach, m.seconds_nlp) {
            (Some(pr), Some(nlp)) => format!(
                "ref {:.3}, LP {:.3}, param. set {pr:.3}, NLP {nlp:.3} ({} it.), reach {:.3}{}",
                m.seconds_reference,
                m.seconds_lp,
                m.controller_nlp.iter().map(|c| c.iterations).sum::<usize>(),
                m.seconds_reach,
                if m.trust_region.is_empty() {
                    String::new()
                } else {
                    format!(
                        ", TR it. {} ({} accepted)",
                        m.trust_region
                            .iter()
                            .map(|s| s.iterations.len())
                            .sum::<usize>(),
                        m.trust_region
                            .iter()
                            .flat_map(|s| &s.iterations)
                            .filter(|i| i.accepted)
                            .count()
                    )
                }
            ),
            _ => match m.closed_loop_evaluations {
                Some(evaluations) => format!(
                    "ref {:.3}, LP {:.3}, weight search {:.3} ({evaluations} closed loops on {} threads)",
                    m.seconds_reference,
                    m.seconds_lp,
                    m.seconds_reach,
                    m.threads.unwrap_or(1)
                ),
                None => format!(
                    "ref {:.3}, LP {:.3}, reach {:.3}",
                    m.seconds_reference, m.seconds_lp, m.seconds_reach
                ),
            },
        };
        out.push_str(&format!(
            "| {name} | {} | {} | {:.3} ({phases}) | {:.4} | {} | {t_thesis} | {c_thesis} | {:.0}× |\n",
            p.algorithm.name(),
            p.options.controller_order,
            m.seconds_total,
            m.csize,
            doc.checks.valid,
            t_thesis / m.seconds_total
        ));
    }
    Ok(out.trim_end().to_string())
}

fn load_controller(
    path: &PathBuf,
) -> Result<reachsynth::synth::problem::ControllerDocument, String> {
    let text = read_input(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let doc: reachsynth::synth::problem::ControllerDocument =
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    if doc.format != reachsynth::synth::problem::CONTROLLER_FORMAT
        || doc.version != reachsynth::synth::problem::CONTROLLER_FORMAT_VERSION
    {
        return Err(format!(
            "{}: not a reachsynth controller document of version {}",
            path.display(),
            reachsynth::synth::problem::CONTROLLER_FORMAT_VERSION
        ));
    }
    Ok(doc)
}

/// One answer line of `reachsynth control`: the input with its certificate margins, or
/// `{"error": {"field", "message"}}` (api/controller.md).
fn control_answer(
    law: &reachsynth::synth::certified::CertifiedLaw,
    v: &serde_json::Value,
) -> serde_json::Value {
    use reachsynth::synth::certified::ControlRequest;
    match ControlRequest::from_json(v).and_then(|r| law.answer(&r)) {
        Ok(a) => serde_json::to_value(a).expect("answers serialize"),
        Err(e) => serde_json::json!({ "error": e }),
    }
}

/// Streams answers: one line per request line, flushed, so a simulator can drive the law.
fn control_loop(doc: reachsynth::synth::problem::ControllerDocument) -> Result<String, String> {
    use std::io::{BufRead, Write};
    let law = reachsynth::synth::certified::CertifiedLaw::new(std::sync::Arc::new(doc))
        .map_err(|e| e.to_string())?;
    let doc = &law;
    let stdin = std::io::stdin();
    let mut stdout = std::io::stdout().lock();
    for line in stdin.lock().lines() {
        let line = line.map_err(|e| format!("stdin: {e}"))?;
        if line.trim().is_empty() {
            continue;
        }
        if line.len() > 10_000_000 {
            writeln!(
                stdout,
                "{}",
                serde_json::json!({"error": {"field": "body", "message": "request longer than 10 MB"}})
            )
            .map_err(|e| e.to_string())?;
            continue;
        }
        let answer = match serde_json::from_str::<serde_json::Value>(&line) {
            Ok(serde_json::Value::Array(items)) => {
                serde_json::Value::Array(items.iter().map(|v| control_answer(doc, v)).collect())
            }
            Ok(v) => control_answer(doc, &v),
            Err(e) => {
                serde_json::json!({ "error": {"field": "body", "message": format!("invalid JSON: {e}")} })
            }
        };
        writeln!(stdout, "{answer}").map_err(|e| e.to_string())?;
        stdout.flush().map_err(|e| e.to_string())?;
    }
    Ok(String::new())
}

/// The commands that need the `service` feature.
#[cfg(feature = "service")]
mod service_commands {
    use std::path::PathBuf;

    pub fn serve(
        config: Option<PathBuf>,
        listen: Option<String>,
        data_dir: Option<PathBuf>,
        database_url: Option<String>,
        workers: Option<String>,
        imports: Vec<PathBuf>,
    ) -> Result<String, String> {
        let workers = parse_workers(workers)?;
        let cfg = settings(
            &config,
            reachsynth::service::config::Overrides {
                listen,
                data_dir,
                database_url,
                workers,
                ..Default::default()
            },
        )?;
        init_logging(&cfg)?;
        run_service(reachsynth::service::serve(cfg, &imports))
    }

    pub fn worker(
        config: Option<PathBuf>,
        data_dir: Option<PathBuf>,
        database_url: Option<String>,
        workers: Option<String>,
        grace: Option<f64>,
    ) -> Result<String, String> {
        let workers = parse_workers(workers)?;
        let cfg = settings(
            &config,
            reachsynth::service::config::Overrides {
                data_dir,
                database_url,
                workers,
                shutdown_grace_seconds: grace,
                ..Default::default()
            },
        )?;
        init_logging(&cfg)?;
        run_service(reachsynth::service::work(cfg))
    }

    /// `reachsynth token create|list|revoke` against the configured database.
    pub fn token(action: super::TokenCommand) -> Result<String, String> {
        use super::TokenCommand;
        use reachsynth::service::store::{Role, TokenQuotas};
        let store_args = match &action {
            TokenCommand::Create { store, .. }
            | TokenCommand::List { store }
            | TokenCommand::Revoke { store, .. } => store,
        };
        let cfg = settings(
            &store_args.config,
            reachsynth::service::config::Overrides {
                data_dir: store_args.data_dir.clone(),
                database_url: store_args.database_url.clone(),
                ..Default::default()
            },
        )?;
        let tokens = async move {
            let (_lock, store) = reachsynth::service::open_store(&cfg).await?;
            let out = match action {
                TokenCommand::Create {
                    name,
                    role,
                    expires,
                    max_queued_jobs,
                    max_running_jobs,
                    requests_per_minute,
                    ..
                } => {
                    let role = Role::parse(&role)
                        .ok_or_else(|| format!("--role: read, submit or admin, got {role:?}"))?;
                    let now = reachsynth::service::store::now_ms();
                    let expires_at_ms = expires
                        .as_deref()
                        .map(|e| reachsynth::service::auth::parse_expiry(e, now))
                        .transpose()
                        .map_err(|e| format!("--expires: {e}"))?;
                    let quotas = TokenQuotas {
                        max_queued_jobs,
                        max_running_jobs,
                        requests_per_minute,
                    };
                    let (record, bearer) = reachsynth::service::auth::issue_token(
                        &store,
                        &name,
                        role,
                        expires_at_ms,
                        quotas,
                    )
                    .await?;
                    eprintln!(
                        "token {} for {} ({}, expires {}); it is shown only now",
                        record.id,
                        record.name,
                        record.role,
                        record.expires_at.as_deref().unwrap_or("never")
                    );
                    bearer
                }
                TokenCommand::List { .. } => {
                    let list = store.tokens().await.map_err(|e| e.to_string())?;
                    serde_json::to_string_pretty(&list).expect("tokens serialize")
                }
                TokenCommand::Revoke { id_or_name, .. } => {
                    let revoked = store
                        .revoke_tokens(&id_or_name)
                        .await
                        .map_err(|e| e.to_string())?;
                    if revoked.is_empty() {
                        return Err(format!("no token has the id or name {id_or_name:?}"));
                    }
                    serde_json::to_string_pretty(&revoked).expect("tokens serialize")
                }
            };
            store.close().await.map_err(|e| e.to_string())?;
            Ok::<String, String>(out)
        };
        block_on(tokens)?
    }

    /// `--workers`: `auto` or a number.
    fn parse_workers(
        workers: Option<String>,
    ) -> Result<Option<reachsynth::service::config::Workers>, String> {
        workers
            .map(|w| w.parse().map_err(|e| format!("--workers: {e}")))
            .transpose()
    }

    /// Runs a long-lived service future on a multi-threaded runtime.
    fn run_service(
        f: impl std::future::Future<Output = Result<(), String>>,
    ) -> Result<String, String> {
        tokio::runtime::Builder::new_multi_thread()
            .enable_all()
            .build()
            .map_err(|e| e.to_string())?
            .block_on(f)?;
        Ok(String::new())
    }

    /// The settings as `serve` resolves them (config/default.toml, `--config`, REACHSYNTH_*,
    /// flags).
    fn settings(
        config: &Option<PathBuf>,
        overrides: reachsynth::service::config::Overrides,
    ) -> Result<reachsynth::service::config::Config, String> {
        let file = match config {
            Some(p) => {
                Some(std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display()))?)
            }
            None => None,
        };
        reachsynth::service::config::Config::load(file.as_deref(), std::env::vars(), overrides)
    }

    /// The settings with only `data_dir` overridden (backup, restore).
    fn data_dir_settings(
        config: &Option<PathBuf>,
        data_dir: Option<PathBuf>,
    ) -> Result<reachsynth::service::config::Config, String> {
        settings(
            config,
            reachsynth::service::config::Overrides {
                data_dir,
                ..Default::default()
            },
        )
    }

    fn block_on<T>(f: impl std::future::Future<Output = T>) -> Result<T, String> {
        Ok(tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|e| e.to_string())?
            .block_on(f))
    }

    fn summary(verb: &str, s: &reachsynth::service::store::BackupSummary) -> String {
        format!(
            "{verb}: {} jobs, {} primitives, {} reachability results (schema version {}), integrity ok",
            s.jobs, s.primitives, s.reach_results, s.schema_version
        )
    }

    /// Backup and restore copy the SQLite file; a PostgreSQL store has its own tools.
    fn sqlite_only(
        cfg: &reachsynth::service::config::Config,
        verb: &str,
        tool: &str,
    ) -> Result<(), String> {
        use reachsynth::service::store::Backend;
        match cfg.database_url().and_then(Backend::of_url) {
            Some(Backend::Postgres) => Err(format!(
                "reachsynth {verb} copies the SQLite database under data_dir; database_url names \
                 a PostgreSQL database: use {tool}"
            )),
            _ => Ok(()),
        }
    }

    pub fn backup(
        dest: PathBuf,
        config: Option<PathBuf>,
        data_dir: Option<PathBuf>,
    ) -> Result<String, String> {
        let cfg = data_dir_settings(&config, data_dir)?;
        sqlite_only(&cfg, "backup", "pg_dump")?;
        let s = block_on(reachsynth::service::store::Store::backup(
            &cfg.data_dir,
            &dest,
        ))??;
        Ok(summary(&format!("wrote {}", dest.display()), &s))
    }

    pub fn restore(
        src: PathBuf,
        config: Option<PathBuf>,
        data_dir: Option<PathBuf>,
    ) -> Result<String, String> {
        let cfg = data_dir_settings(&config, data_dir)?;
        sqlite_only(&cfg, "restore", "pg_restore")?;
        let s = block_on(reachsynth::service::store::Store::restore(
            &src,
            &cfg.data_dir,
        ))??;
        Ok(summary(
            &format!("restored {} into {}", src.display(), cfg.data_dir.display()),
            &s,
        ))
    }

    pub fn openapi() -> Result<String, String> {
        reachsynth::service::api::openapi()
            .to_pretty_json()
            .map_err(|e| e.to_string())
    }

    pub fn bench_queue() -> Result<String, String> {
        let admin = std::env::var(reachsynth::service::scratch::TEST_POSTGRES_VAR)
            .unwrap_or_else(|_| "postgres://postgres@127.0.0.1:5432/postgres".into());
        let reachable = block_on(async {
            use sqlx::Connection;
            sqlx::postgres::PgConnection::connect(&admin).await.is_ok()
        })?;
        if !reachable {
            eprintln!(
                "no PostgreSQL at {}: SQLite only",
                reachsynth::service::store::redacted_url(&admin)
            );
        }
        reachsynth::service::queue_bench::run(
            reachable.then_some(admin.as_str()),
            &super::progress("bench queue"),
        )
    }

    pub fn bench() -> Result<String, String> {
        reachsynth::service::loadtest::run(
            &reachsynth::service::loadtest::LoadSettings {
                primitives: 1000,
                requests: 2000,
                concurrency: 16,
                busy_jobs: 8,
            },
            &super::progress("bench service"),
        )
    }

    /// `tracing` to stderr, human-readable or JSON lines, filtered by `log_level`.
    fn init_logging(cfg: &reachsynth::service::config::Config) -> Result<(), String> {
        let filter = tracing_subscriber::EnvFilter::try_new(&cfg.log_level)
            .map_err(|e| format!("log_level: {e}"))?;
        let builder = tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_writer(std::io::stderr)
            .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()));
        let result = if cfg.log_format == "json" {
            builder.json().try_init()
        } else {
            builder.try_init()
        };
        result.map_err(|e| format!("logging: {e}"))
    }
}

#[cfg(not(feature = "service"))]
mod service_commands {
    use std::path::PathBuf;

    const MISSING: &str = "this reachsynth was built without the `service` feature";

    pub fn token(_: super::TokenCommand) -> Result<String, String> {
        Err(MISSING.into())
    }

    pub fn worker(
        _: Option<PathBuf>,
        _: Option<PathBuf>,
        _: Option<String>,
        _: Option<String>,
        _: Option<f64>,
    ) -> Result<String, String> {
        Err(MISSING.into())
    }

    pub fn serve(
        _: Option<PathBuf>,
        _: Option<String>,
        _: Option<PathBuf>,
        _: Option<String>,
        _: Option<String>,
        _: Vec<PathBuf>,
    ) -> Result<String, String> {
        Err(MISSING.into())
    }
    pub fn openapi() -> Result<String, String> {
        Err(MISSING.into())
    }
    pub fn backup(_: PathBuf, _: Option<PathBuf>, _: Option<PathBuf>) -> Result<String, String> {
        Err(MISSING.into())
    }
    pub fn restore(_: PathBuf, _: Option<PathBuf>, _: Option<PathBuf>) -> Result<String, String> {
        Err(MISSING.into())
    }
    pub fn bench() -> Result<String, String> {
        Err(MISSING.into())
    }
    pub fn bench_queue() -> Result<String, String> {
        Err(MISSING.into())
    }
}

/// glibc's malloc hands freed blocks above its mmap threshold (128 KiB, rising to at most
/// 32 MiB) and the free top of every heap back to the kernel at once, and the numerics free and
/// re-allocate such blocks (generator matrices, NLP matrices) millions of times: on iPROC's tank
/// n = 6 benchmark that was 15 s of page-fault system time, 39–43 s wall (0.1 s and 29–34 s
/// with this). Freed memory is kept in the process instead (heaps grow by 256 MiB and are not
/// trimmed below 2 GiB of free top). Skipped when the user sets `GLIBC_TUNABLES`.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn tune_allocator() {
    if std::env::var_os("GLIBC_TUNABLES").is_some() {
        return;
    }
    // SAFETY: mallopt only sets allocator parameters; it runs before any other thread exists.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
        libc::mallopt(libc::M_TOP_PAD, 256 << 20);
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn tune_allocator() {}

/// The command for each job kind: `synth` and `reach` read job bodies too.
const JOB_COMMANDS: [(&str, &str); 2] = [
    ("synthesis", "reachsynth synth"),
    ("reach", "reachsynth reach"),
];

fn main() -> ExitCode {
    tune_allocator();
    let cli = Cli::parse();
    {
        use reachsynth::cli::progress::ProgressMode;
        let mode = match (cli.quiet, cli.progress) {
            (true, _) | (_, ProgressArg::None) => ProgressMode::Quiet,
            (_, ProgressArg::Json) => ProgressMode::Json,
            (_, ProgressArg::Auto) => ProgressMode::Auto,
        };
        let _ = PROGRESS.set(mode);
    }
    match run(cli) {
        Ok(out) => {
            if !out.is_empty() {
                use std::io::Write;
                let mut stdout = std::io::stdout().lock();
                // A reader that closed the pipe early (`| head`) has all it wanted.
                match writeln!(stdout, "{out}").and_then(|()| stdout.flush()) {
                    Ok(()) => {}
                    Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {}
                    Err(e) => {
                        eprintln!("error: writing the output: {e}");
                        return ExitCode::from(2);
                    }
                }
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
