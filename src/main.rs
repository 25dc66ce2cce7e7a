//! The `reachsynth` command line. Later layers add `reach`, `synth`, `serve`, … here.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use reachsynth::dynamics::{BUILTINS, ExprModel, builtin_spec};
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
    },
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
            ..
        } => {
            let spec = builtin_spec(&name, n).map_err(|e| e.to_string())?;
            // Compile once so a printed model is known to be valid.
            ExprModel::from_spec(spec.clone()).map_err(|e| e.to_string())?;
            Ok(serde_json::to_string_pretty(&spec).expect("specs serialize"))
        }
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(out) => {
            println!("{out}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
