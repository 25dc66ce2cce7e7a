//! The `reachsynth` command line: its arguments ([`args`]), one module per command (each
//! returns its output or a [`CliError`]), progress on stderr ([`progress`]). No numerics here:
//! the commands read their inputs, call the library and write what it answers.

pub mod args;
mod bench;
mod error;
mod inspect;
mod library;
mod plan;
mod plot;
pub mod progress;
mod reach;
mod service;
mod synth;

use std::path::PathBuf;

pub use args::Cli;
use args::{Command, LibraryCommand, ProgressArg};
pub use error::CliError;
use progress::{CliProgress, ProgressMode};

/// What every command gets besides its arguments.
pub struct Context {
    /// How progress is shown on stderr.
    pub progress: ProgressMode,
}

impl Context {
    /// The progress display of a long command.
    pub fn progress(&self, task: &str) -> CliProgress {
        CliProgress::new(self.progress, task)
    }
}

/// The command for each job kind: `synth` and `reach` read job bodies too.
pub(crate) const JOB_COMMANDS: [(&str, &str); 2] = [
    ("synthesis", "reachsynth synth"),
    ("reach", "reachsynth reach"),
];

/// A file's text, or stdin's for `-`.
pub(crate) fn read_input(path: &PathBuf) -> std::io::Result<String> {
    if path.as_os_str() == "-" {
        std::io::read_to_string(std::io::stdin())
    } else {
        std::fs::read_to_string(path)
    }
}

/// Runs the command: its output for stdout (empty: nothing to print), or why it failed.
pub fn run(cli: Cli) -> Result<String, CliError> {
    let ctx = Context {
        progress: match (cli.quiet, cli.progress) {
            (true, _) | (_, ProgressArg::None) => ProgressMode::Quiet,
            (_, ProgressArg::Json) => ProgressMode::Json,
            (_, ProgressArg::Auto) => ProgressMode::Auto,
        },
    };
    let ctx = &ctx;
    match cli.command {
        Command::Set { file } => inspect::set(&file),
        Command::Model {
            name,
            n,
            list,
            stats,
        } => inspect::model(list, name, n, stats),
        Command::Simulate(a) => inspect::simulate(a),
        Command::Serve {
            store,
            listen,
            workers,
            imports,
        } => service::serve(store, listen, workers, imports),
        Command::Worker {
            store,
            workers,
            grace,
        } => service::worker(store, workers, grace),
        Command::Backup {
            dest,
            config,
            data_dir,
        } => service::backup(dest, config, data_dir),
        Command::Restore {
            src,
            config,
            data_dir,
        } => service::restore(src, config, data_dir),
        Command::Token { action } => service::token(action),
        Command::Openapi => service::openapi(),
        Command::Bench { suite, only } => bench::bench(ctx, suite, only.as_deref()),
        Command::Synth { problem, out } => synth::synth(ctx, &problem, out),
        Command::Control { controller } => synth::control(&controller),
        Command::Verify {
            controller,
            samples,
            seed,
        } => synth::verify(&controller, samples, seed),
        Command::Library {
            action: LibraryCommand::Build { spec, out, threads },
        } => library::build(ctx, &spec, &out, threads),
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
                (Some(r), None) => plan::PlanSource::Request(r),
                (None, Some(path)) => plan::PlanSource::Scenario {
                    path,
                    planning_problem,
                    velocity_state,
                    orientation_state,
                },
                _ => return Err(CliError::Usage("give a request file or --scenario".into())),
            };
            plan::plan_offline(ctx, &source, &library, out.as_ref())
        }
        Command::PlanControl { plan, library } => plan::plan_control(&plan, &library),
        Command::Plot(a) => plot::plot(a),
        Command::Reach { problem, out } => reach::reach(ctx, &problem, out),
    }
}
