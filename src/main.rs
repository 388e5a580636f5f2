//! The `artic3d` command-line program.

mod cli;

use clap::Parser;

/// mimalloc, not the system allocator: the renderer hands Candle fresh multi-megabyte
/// tensors on every call, which glibc's malloc returns to the OS and then faults back in on
/// the next call; mimalloc keeps and reuses them. The measurement is in
/// `docs/notes/render-design.md`.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {}", cli::error_message(&err));
            std::process::ExitCode::FAILURE
        }
    }
}
