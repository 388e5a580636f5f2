//! The `artic3d` command-line program.

mod cli;

use clap::Parser;

/// mimalloc, not the system allocator: the renderer hands Candle fresh multi-megabyte
/// tensors on every call, which glibc's malloc returns to the OS and then faults back in
/// (about 2,300 page faults, a quarter of the time, per layered forward + backward at 512²);
/// mimalloc keeps and reuses them. See `docs/notes/render-performance.md`.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
