//! The `reachsynth` command line (`reachsynth --help`); the commands are `reachsynth::cli`.

use std::process::ExitCode;

use clap::Parser;
use reachsynth::cli::Cli;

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

fn main() -> ExitCode {
    tune_allocator();
    let cli = Cli::parse();
    match reachsynth::cli::run(cli) {
        Ok(out) => print_output(&out),
        Err(e) => {
            // A partial result (a benchmark table with failed rows) is printed all the same.
            if let Some(out) = e.output() {
                print_output(out);
            }
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

/// Writes a command's output to stdout (nothing when empty).
fn print_output(out: &str) -> ExitCode {
    if out.is_empty() {
        return ExitCode::SUCCESS;
    }
    use std::io::Write;
    let mut stdout = std::io::stdout().lock();
    // A reader that closed the pipe early (`| head`) has all it wanted.
    match writeln!(stdout, "{out}").and_then(|()| stdout.flush()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: writing the output: {e}");
            ExitCode::from(2)
        }
    }
}
