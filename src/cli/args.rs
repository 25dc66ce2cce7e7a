//! The command line's arguments (clap): every command, its options and their documentation.

use std::path::PathBuf;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "reachsynth",
    version,
    about = "Verified controller synthesis for reach-avoid problems"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
    /// Progress of `synth`, `reach`, `library build`, `plan` and `bench` on stderr: `auto` (a
    /// bar on a terminal, plain lines otherwise), `json` (one JSON object per report), `none`.
    #[arg(long, global = true, value_enum, default_value_t = ProgressArg::Auto)]
    pub progress: ProgressArg,
    /// No progress on stderr (as `--progress none`).
    #[arg(long, global = true)]
    pub quiet: bool,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ProgressArg {
    Auto,
    Json,
    None,
}

#[derive(Subcommand)]
pub enum Command {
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
    Simulate(SimulateArgs),
    /// Run the synthesis service (HTTP/JSON API, worker pool, SQLite or PostgreSQL store).
    /// Settings: config/default.toml, then --config FILE, then REACHSYNTH_* variables, then
    /// these flags.
    Serve {
        #[command(flatten)]
        store: StoreArgs,
        /// Address to listen on (port 0: ephemeral, printed at start-up).
        #[arg(long)]
        listen: Option<String>,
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
        #[command(flatten)]
        store: StoreArgs,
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
    Plot(PlotArgs),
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
pub struct StoreArgs {
    /// A TOML file overriding config/default.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Directory of the SQLite database.
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    /// The database: `postgres://user@host/db`, or empty for SQLite under --data-dir.
    #[arg(long)]
    pub database_url: Option<String>,
}

#[derive(Subcommand)]
pub enum TokenCommand {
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
pub enum LibraryCommand {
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
pub enum BenchSuite {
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
pub enum OutputFormat {
    Csv,
    Json,
}

/// The options of `reachsynth simulate`: a request file, or a model with its signals.
#[derive(clap::Args)]
pub struct SimulateArgs {
    /// Model JSON file or built-in name.
    pub model: Option<String>,
    /// A simulation request file (JSON), `-` for stdin.
    #[arg(long, conflicts_with = "model")]
    pub request: Option<PathBuf>,
    /// Initial state, comma-separated.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub x0: Vec<f64>,
    /// Constant input, comma-separated (default zero).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub input: Vec<f64>,
    /// Constant disturbance, comma-separated (default zero).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub disturbance: Vec<f64>,
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub t0: f64,
    #[arg(long)]
    pub t_final: Option<f64>,
    /// Output spacing (default: every integrator step).
    #[arg(long)]
    pub dt: Option<f64>,
    #[arg(long, default_value = "csv")]
    pub format: OutputFormat,
}

/// The options of `reachsynth plot`.
#[derive(clap::Args)]
pub struct PlotArgs {
    /// The document (JSON), `-` for stdin.
    pub document: PathBuf,
    /// The planning request a plan answers (plans only).
    #[arg(long)]
    pub request: Option<PathBuf>,
    /// Plans: the library (document or specification) whose vehicle says which states are
    /// the world position, to draw the goal and the steps' final sets there.
    #[arg(long, requires = "request")]
    pub library: Option<PathBuf>,
    /// Plans: the obstacles at this world time, the occupancy covering it emphasised.
    #[arg(long, allow_hyphen_values = true)]
    pub time: Option<f64>,
    /// Two state coordinates, 0-based: `--dims 0,1`.
    #[arg(long, value_delimiter = ',', conflicts_with_all = ["over_time", "input"])]
    pub dims: Option<Vec<usize>>,
    /// One state coordinate over time.
    #[arg(long, conflicts_with = "input")]
    pub over_time: Option<usize>,
    /// One input over time (controller documents).
    #[arg(long)]
    pub input: Option<usize>,
    /// Sampled closed-loop runs drawn on top (controller documents; the simulation of
    /// `verify`).
    #[arg(long, default_value_t = 0)]
    pub samples: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Rounds of splitting polynomial zonotopes (2^splits pieces per set).
    #[arg(long, default_value_t = 4)]
    pub splits: usize,
    #[arg(long, default_value_t = 900)]
    pub width: u32,
    #[arg(long, default_value_t = 640)]
    pub height: u32,
    #[arg(long)]
    pub title: Option<String>,
    /// Write here; a `.png` name writes PNG, anything else SVG.
    #[arg(long)]
    pub out: Option<PathBuf>,
}
