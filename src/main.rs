//! The `avatarback` binary: parses the command line and maps errors to exit codes (2 for bad input, 1 otherwise).

use clap::Parser;

fn main() {
    let cli = avatarback::cli::Cli::parse();
    if let Err(err) = avatarback::workers::run_on_pool(|| avatarback::cli::run(cli)) {
        eprintln!("error: {}", avatarback::error::one_line(&format!("{err:#}")));
        std::process::exit(avatarback::error::exit_code(&err));
    }
}
