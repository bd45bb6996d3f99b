//! `avatarback view`: a run folder served to a browser — a WebGL2 3D Gaussian splat viewer of the run's avatars
//! (baseline and AvatarBack, any timestep) beside its comparison sheet and metrics.
//!
//! The server is std::net only: HTTP/1.1, one request per connection, a thread per connection, GET and HEAD,
//! read-only. It binds a loopback address unless `--allow-remote` is given, and then also answers only requests
//! whose `Host` is a loopback name (so a web page elsewhere cannot reach it through DNS rebinding). Routes: `/` (the
//! page, `viewer.js`, `style.css`, embedded in the binary), `/api/run.json` ([`run_info`]), `/api/splats?variant=
//! baseline|final&t=N` (the posed Gaussians, [`splats`] documents the binary), `/files/<path>` (the run folder's
//! files; [`files`] says what is refused).
//!
//! Modules along a request: [`http`] reads it and writes the answer, [`route`] picks the answer, [`files`],
//! [`splats`] and [`run_info`] make the bodies.

pub mod files;
pub mod http;
pub mod route;
pub mod run_info;
pub mod splats;

use std::io::BufReader;
use std::net::{IpAddr, SocketAddr, TcpListener, TcpStream};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use burn::prelude::*;

use crate::error::input_error;
use crate::pipeline::run_avatar::{OpenRun, Variant};
use route::{respond, ViewerState};
use splats::SplatSource;

/// How long a connection may take to send its request.
const READ_TIMEOUT: Duration = Duration::from_secs(10);

/// What to serve, and where.
#[derive(Debug, Clone)]
pub struct ViewOptions {
    /// The run folder.
    pub run: PathBuf,
    /// The address to bind.
    pub bind: IpAddr,
    /// The port (0: any free one).
    pub port: u16,
    /// Allow a non-loopback `bind` and requests for other host names.
    pub allow_remote: bool,
    /// Log each request to stderr.
    pub log: bool,
    /// The device the avatars are posed on.
    pub device: Device,
}

/// A bound viewer, ready to serve.
pub struct Viewer {
    listener: TcpListener,
    state: Arc<ViewerState>,
    log: bool,
}

/// Refuses a non-loopback `bind` unless `allow_remote`.
pub fn check_bind(bind: IpAddr, allow_remote: bool) -> anyhow::Result<()> {
    if !bind.is_loopback() && !allow_remote {
        return Err(input_error(
            "--bind",
            format!("{bind} is not a loopback address; pass --allow-remote to serve the run to other machines"),
        ));
    }
    Ok(())
}

impl Viewer {
    /// Checks the options, opens the run and its avatars and binds the socket.
    pub fn open(opts: &ViewOptions) -> anyhow::Result<Self> {
        check_bind(opts.bind, opts.allow_remote)?;
        let run = OpenRun::open(&opts.run)?;
        let head = run.head(&opts.device)?;
        let mut avatars = vec![];
        if run.is_avatarback() && run.has_separate_baseline() {
            avatars.push((Variant::Baseline, run.load_avatar(Variant::Baseline, head.clone())?));
        }
        avatars.push((Variant::Final, run.load_avatar(Variant::Final, head)?));
        let source = SplatSource::new(avatars);
        let run_json = serde_json::to_vec(&run_info::run_json(&run, &source))?;
        let root = run.dir.canonicalize().map_err(|e| input_error(&run.dir, format!("cannot resolve: {e}")))?;
        let listener = TcpListener::bind(SocketAddr::new(opts.bind, opts.port))
            .map_err(|e| input_error("--bind/--port", format!("cannot listen on {}:{}: {e}", opts.bind, opts.port)))?;
        let state = ViewerState {
            root,
            allow_remote: opts.allow_remote,
            run_json: run_json.into(),
            splats: Mutex::new(source),
        };
        Ok(Self { listener, state: Arc::new(state), log: opts.log })
    }

    /// The address the socket is bound to.
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.listener.local_addr()
    }

    /// The page's URL.
    pub fn url(&self) -> std::io::Result<String> {
        Ok(format!("http://{}/", self.local_addr()?))
    }

    /// Serves until the process ends, one thread per connection.
    pub fn serve(self) -> anyhow::Result<()> {
        for stream in self.listener.incoming() {
            let Ok(stream) = stream else { continue };
            let state = self.state.clone();
            let log = self.log;
            std::thread::spawn(move || handle(&state, stream, log));
        }
        Ok(())
    }
}

/// Answers the one request of `stream`.
fn handle(state: &ViewerState, stream: TcpStream, log: bool) {
    let _ = stream.set_read_timeout(Some(READ_TIMEOUT));
    let Ok(mut write) = stream.try_clone() else { return };
    let (line, resp, head_only) = match http::read_request(&mut BufReader::new(stream)) {
        Ok(req) => {
            let resp = respond(state, &req);
            (format!("{} {}", req.method, req.target), resp, req.method == "HEAD")
        }
        Err(http::RequestError::Io(_)) => return,
        Err(e) => ("(malformed)".to_string(), http::Response::error(400, &e.to_string()), false),
    };
    if log {
        eprintln!("{line} -> {}", resp.status);
    }
    let _ = http::write_response(&mut write, resp, head_only);
}
