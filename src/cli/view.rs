//! `avatarback view`: serve a run folder to a browser (a 3D Gaussian splat viewer of its avatars, its comparison
//! sheet and metrics; see [`crate::view`]) and print the URL.

use std::io::Write;
use std::net::IpAddr;
use std::path::PathBuf;

use crate::device::{open, Backend};
use crate::error::input_error;
use crate::view::{check_bind, ViewOptions, Viewer};

/// Arguments of `avatarback view`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The run folder (e.g. runs/demo).
    #[arg(long)]
    pub run: PathBuf,
    /// The port (0: any free port; the URL printed says which).
    #[arg(long, default_value_t = 8765)]
    pub port: u16,
    /// The address to listen on (loopback only unless --allow-remote).
    #[arg(long, default_value = "127.0.0.1")]
    pub bind: String,
    /// Allow a non-loopback --bind (anyone who can reach it can read the run folder).
    #[arg(long)]
    pub allow_remote: bool,
    /// Do not log requests to stderr.
    #[arg(long)]
    pub quiet: bool,
    /// Compute backend used to pose the avatars.
    #[arg(long, value_enum, default_value_t = Backend::Cpu)]
    pub device: Backend,
}

/// Runs `view`: binds, prints the URL, serves until interrupted.
pub fn run(args: Args) -> anyhow::Result<()> {
    let bind: IpAddr =
        args.bind.parse().map_err(|_| input_error("--bind", format!("`{}` is not an IP address", args.bind)))?;
    check_bind(bind, args.allow_remote)?;
    let opts = ViewOptions {
        run: args.run,
        bind,
        port: args.port,
        allow_remote: args.allow_remote,
        log: !args.quiet,
        device: open(args.device)?,
    };
    let viewer = Viewer::open(&opts)?;
    println!("serving {} at {} (Ctrl-C to stop)", opts.run.display(), viewer.url()?);
    std::io::stdout().flush()?;
    viewer.serve()
}
