//! `aoifusion`: UWB-IMU trajectory estimation under sparse, intermittent ranging.
//!
//! The binary parses arguments into checked settings and calls `aoifusion-pipeline`; it alone
//! decides how errors are shown (message on stderr, exit code 1; 2 for usage).

mod args;
mod commands;

use clap::{CommandFactory, FromArgMatches};

/// Large tensor buffers are reused between training steps instead of being returned to the
/// kernel and faulted in again (see `aoifusion_nn::alloc`).
#[global_allocator]
static ALLOCATOR: aoifusion_nn::alloc::BlockCache = aoifusion_nn::alloc::BlockCache::new();

fn main() {
    let matches = args::with_setting_defaults(args::Cli::command()).get_matches();
    let cli = args::Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    if let Err(e) = commands::dispatch(cli) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
