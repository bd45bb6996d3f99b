//! What each request gets: the embedded page and its script and style, the run description, the posed splats, or
//! a file of the run folder — and the refusals (methods other than GET/HEAD, a foreign `Host`, paths that leave
//! the folder).

use std::net::IpAddr;
use std::sync::{Arc, Mutex};

use super::files::{content_type, resolve, PathRefusal};
use super::http::{parse_query, percent_decode, Body, Request, Response};
use super::splats::{SplatRequestError, SplatSource};
use crate::pipeline::run_avatar::Variant;

const INDEX_HTML: &str = include_str!("assets/index.html");
const VIEWER_JS: &str = include_str!("assets/viewer.js");
const STYLE_CSS: &str = include_str!("assets/style.css");

/// Everything a request may read, shared by the connection threads.
pub struct ViewerState {
    /// The run folder, canonical.
    pub root: std::path::PathBuf,
    /// Whether requests naming another host than a loopback one are answered.
    pub allow_remote: bool,
    /// The body of `/api/run.json`.
    pub run_json: Arc<[u8]>,
    /// The avatars and their cached splat buffers.
    pub splats: Mutex<SplatSource>,
}

/// The response to `req`.
pub fn respond(state: &ViewerState, req: &Request) -> Response {
    if req.method != "GET" && req.method != "HEAD" {
        let mut resp = Response::error(405, "the viewer is read-only: GET and HEAD only");
        resp.headers.push(("Allow", "GET, HEAD".into()));
        return resp;
    }
    if !state.allow_remote && !req.host.as_deref().is_some_and(is_loopback_host) {
        return Response::error(403, "only loopback host names are served (start with --allow-remote to change)");
    }
    let (raw_path, query) = req.target.split_once('?').unwrap_or((&req.target, ""));
    if !raw_path.starts_with('/') {
        return Response::error(400, "the request target must be a path");
    }
    let Some(path) = percent_decode(raw_path) else {
        return Response::error(400, "bad percent-encoding in the path");
    };
    match path.as_str() {
        "/" | "/index.html" => Response::ok("text/html; charset=utf-8", INDEX_HTML.as_bytes()),
        "/viewer.js" => Response::ok("text/javascript; charset=utf-8", VIEWER_JS.as_bytes()),
        "/style.css" => Response::ok("text/css; charset=utf-8", STYLE_CSS.as_bytes()),
        "/api/run.json" => Response::ok("application/json", state.run_json.clone()),
        "/api/splats" => splats(state, query),
        _ => match path.strip_prefix("/files/") {
            Some(rel) => run_file(state, rel),
            None => Response::error(404, "no such page"),
        },
    }
}

/// Whether a `Host` header value names this machine (`localhost` or a loopback address, any port).
fn is_loopback_host(host: &str) -> bool {
    let name = match host.strip_prefix('[') {
        Some(rest) => rest.split(']').next().unwrap_or_default(),
        None => host.rsplit_once(':').map_or(host, |(h, _)| h),
    };
    name.eq_ignore_ascii_case("localhost") || name.parse::<IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

/// `/api/splats?variant=baseline|final&t=N`.
fn splats(state: &ViewerState, query: &str) -> Response {
    let Some(pairs) = parse_query(query) else {
        return Response::error(400, "bad percent-encoding in the query");
    };
    let get = |key: &str| pairs.iter().find(|(k, _)| k == key).map(|(_, v)| v.as_str());
    let variant = match get("variant").unwrap_or("final") {
        "baseline" => Variant::Baseline,
        "final" => Variant::Final,
        other => return Response::error(400, &format!("unknown variant `{other}` (baseline or final)")),
    };
    let Ok(t) = get("t").unwrap_or("0").parse::<usize>() else {
        return Response::error(400, "t must be a timestep number");
    };
    let result = state.splats.lock().unwrap_or_else(std::sync::PoisonError::into_inner).splats(variant, t);
    match result {
        Ok(bytes) => Response::ok("application/octet-stream", bytes),
        Err(e @ (SplatRequestError::NoVariant(_) | SplatRequestError::Timestep { .. })) => {
            Response::error(404, &e.to_string())
        }
    }
}

/// `/files/<rel>`: a file of the run folder.
fn run_file(state: &ViewerState, rel: &str) -> Response {
    let path = match resolve(&state.root, rel) {
        Ok(p) => p,
        Err(PathRefusal::Outside(why)) => return Response::error(403, why),
        Err(PathRefusal::NotFound) => return Response::error(404, "no such file in the run folder"),
    };
    let opened = std::fs::File::open(&path).and_then(|f| Ok((f.metadata()?.len(), f)));
    match opened {
        Ok((len, file)) => {
            Response { status: 200, content_type: content_type(&path), body: Body::File(file, len), headers: vec![] }
        }
        Err(_) => Response::error(404, "the file cannot be read"),
    }
}

#[cfg(test)]
mod tests {
    use super::is_loopback_host;

    #[test]
    fn loopback_hosts() {
        for ok in ["127.0.0.1:80", "localhost:1", "LOCALHOST", "[::1]:9", "127.1.2.3"] {
            assert!(is_loopback_host(ok), "{ok}");
        }
        for bad in ["evil.example:80", "10.0.0.1:5", "[fe80::1]:5", "127.0.0.1.evil.example"] {
            assert!(!is_loopback_host(bad), "{bad}");
        }
    }
}
