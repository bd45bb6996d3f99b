//! The small part of HTTP/1.1 the viewer speaks: one request per connection (`Connection: close`), the request
//! line and headers read with a size limit, percent-decoding of the target, and a response written with its
//! length and content type (the body left out for `HEAD`).
//!
//! Nothing here knows about run folders; [`super::route`] decides what a request gets.

use std::fs::File;
use std::io::{self, BufRead, Read, Write};
use std::sync::Arc;

/// Longest request head (request line and headers) read, in bytes.
const MAX_HEAD_BYTES: usize = 16 * 1024;

/// A parsed request head.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Request {
    /// The method, as sent (`GET`, `HEAD`, ...).
    pub method: String,
    /// The request target, still percent-encoded (`/files/a%20b.png?x=1`).
    pub target: String,
    /// The `Host` header, when sent.
    pub host: Option<String>,
}

/// Why a request head could not be read.
#[derive(Debug, thiserror::Error)]
pub enum RequestError {
    /// The connection failed or timed out.
    #[error("reading the request: {0}")]
    Io(#[from] io::Error),
    /// The head is not HTTP/1.x or is too long.
    #[error("malformed request: {0}")]
    Malformed(&'static str),
}

/// Reads one request head from `reader`.
pub fn read_request(reader: &mut impl BufRead) -> Result<Request, RequestError> {
    let mut taken = 0;
    let request_line = read_line(reader, &mut taken)?;
    let mut parts = request_line.split(' ');
    let (Some(method), Some(target), Some(version), None) = (parts.next(), parts.next(), parts.next(), parts.next())
    else {
        return Err(RequestError::Malformed("the request line is not `METHOD TARGET VERSION`"));
    };
    if !version.starts_with("HTTP/1.") || method.is_empty() || target.is_empty() {
        return Err(RequestError::Malformed("not an HTTP/1.x request"));
    }
    let mut host = None;
    loop {
        let line = read_line(reader, &mut taken)?;
        if line.is_empty() {
            break;
        }
        if let Some((name, value)) = line.split_once(':') {
            if name.trim().eq_ignore_ascii_case("host") {
                host = Some(value.trim().to_string());
            }
        }
    }
    Ok(Request { method: method.to_string(), target: target.to_string(), host })
}

/// One CRLF- (or LF-) terminated line, counted against [`MAX_HEAD_BYTES`].
fn read_line(reader: &mut impl BufRead, taken: &mut usize) -> Result<String, RequestError> {
    let mut buf = Vec::new();
    let limit = (MAX_HEAD_BYTES - *taken) as u64 + 1;
    reader.take(limit).read_until(b'\n', &mut buf)?;
    *taken += buf.len();
    if *taken > MAX_HEAD_BYTES {
        return Err(RequestError::Malformed("request head too long"));
    }
    if buf.last() != Some(&b'\n') {
        return Err(RequestError::Malformed("connection closed inside the request head"));
    }
    let line = String::from_utf8(buf).map_err(|_| RequestError::Malformed("request head is not UTF-8"))?;
    Ok(line.trim_end_matches(['\r', '\n']).to_string())
}

/// `text` with `%XX` escapes decoded; `None` for a bad escape, a NUL, or bytes that are not UTF-8.
pub fn percent_decode(text: &str) -> Option<String> {
    let bytes = text.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' {
            let hex = std::str::from_utf8(bytes.get(i + 1..i + 3)?).ok()?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    if out.contains(&0) {
        return None;
    }
    String::from_utf8(out).ok()
}

/// The `key=value` pairs of a query string, decoded (`None` when an escape is bad).
pub fn parse_query(query: &str) -> Option<Vec<(String, String)>> {
    query
        .split('&')
        .filter(|p| !p.is_empty())
        .map(|pair| {
            let (k, v) = pair.split_once('=').unwrap_or((pair, ""));
            Some((percent_decode(k)?, percent_decode(v)?))
        })
        .collect()
}

/// A response body.
#[derive(Debug)]
pub enum Body {
    /// Bytes in memory (shared with a cache).
    Bytes(Arc<[u8]>),
    /// An open file of the given length, streamed.
    File(File, u64),
}

/// A response: status, content type, body and any extra headers.
#[derive(Debug)]
pub struct Response {
    /// Status code.
    pub status: u16,
    /// `Content-Type` value.
    pub content_type: &'static str,
    /// The body.
    pub body: Body,
    /// Extra headers (name, value).
    pub headers: Vec<(&'static str, String)>,
}

impl Response {
    /// A 200 response with `body` of type `content_type`.
    pub fn ok(content_type: &'static str, body: impl Into<Arc<[u8]>>) -> Self {
        Self { status: 200, content_type, body: Body::Bytes(body.into()), headers: Vec::new() }
    }

    /// An error response whose body is `message` as plain text.
    pub fn error(status: u16, message: &str) -> Self {
        let body: Arc<[u8]> = format!("{status} {}: {message}\n", reason(status)).into_bytes().into();
        Self { status, content_type: "text/plain; charset=utf-8", body: Body::Bytes(body), headers: Vec::new() }
    }

    /// The body's length in bytes.
    pub fn len(&self) -> u64 {
        match &self.body {
            Body::Bytes(b) => b.len() as u64,
            Body::File(_, n) => *n,
        }
    }

    /// Whether the body is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The reason phrase of the statuses the viewer sends.
pub fn reason(status: u16) -> &'static str {
    match status {
        200 => "OK",
        400 => "Bad Request",
        403 => "Forbidden",
        404 => "Not Found",
        405 => "Method Not Allowed",
        500 => "Internal Server Error",
        _ => "Unknown",
    }
}

/// Writes `resp` to `out`; with `head_only` the headers alone (as `HEAD` asks).
pub fn write_response(out: &mut impl Write, resp: Response, head_only: bool) -> io::Result<()> {
    let mut head = format!(
        "HTTP/1.1 {} {}\r\nContent-Type: {}\r\nContent-Length: {}\r\nConnection: close\r\n\
         Cache-Control: no-cache\r\nX-Content-Type-Options: nosniff\r\nReferrer-Policy: no-referrer\r\n",
        resp.status,
        reason(resp.status),
        resp.content_type,
        resp.len()
    );
    for (name, value) in &resp.headers {
        head.push_str(&format!("{name}: {value}\r\n"));
    }
    head.push_str("\r\n");
    out.write_all(head.as_bytes())?;
    if !head_only {
        match resp.body {
            Body::Bytes(b) => out.write_all(&b)?,
            Body::File(f, n) => {
                io::copy(&mut f.take(n), out)?;
            }
        }
    }
    out.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percent_decoding_rejects_bad_escapes_and_nul() {
        assert_eq!(percent_decode("a%20b%2E%2e").as_deref(), Some("a b.."));
        assert_eq!(percent_decode("%zz"), None);
        assert_eq!(percent_decode("%2"), None);
        assert_eq!(percent_decode("a%00b"), None);
        assert_eq!(percent_decode("%ff"), None);
    }

    #[test]
    fn request_head_is_parsed_and_bounded() {
        let req = read_request(&mut &b"GET /x?y=1 HTTP/1.1\r\nHost: 127.0.0.1:9\r\nAccept: */*\r\n\r\n"[..]).unwrap();
        assert_eq!((req.method.as_str(), req.target.as_str()), ("GET", "/x?y=1"));
        assert_eq!(req.host.as_deref(), Some("127.0.0.1:9"));
        assert!(read_request(&mut &b"GET /x\r\n\r\n"[..]).is_err());
        let long = format!("GET / HTTP/1.1\r\nX: {}\r\n\r\n", "a".repeat(MAX_HEAD_BYTES));
        assert!(read_request(&mut long.as_bytes()).is_err());
        assert_eq!(parse_query("variant=final&t=%32").unwrap()[1], ("t".into(), "2".into()));
    }
}
