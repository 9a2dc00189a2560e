//! The HTTP side of the web listener: reading a request head (bounded in size and time), parsing it, the token
//! and origin rules, and plain responses.
//!
//! Hostile input is refused, never trusted: a head longer than [`MAX_HEAD`] bytes is answered 431, more than
//! [`MAX_HEADERS`] headers or malformed syntax 400; nothing here panics on any input.

use std::io::{ErrorKind, Read, Write};

/// Largest request head read (request line and headers).
pub const MAX_HEAD: usize = 8 * 1024;
/// Most headers parsed.
pub(super) const MAX_HEADERS: usize = 32;
/// Largest request body read (and discarded) on a POST.
pub(super) const MAX_BODY: usize = 4 * 1024;

/// Why a head could not be read.
#[derive(Debug, PartialEq, Eq)]
pub enum HeadError {
    /// Longer than [`MAX_HEAD`].
    TooLarge,
    /// The peer closed or timed out before the head ended.
    Incomplete,
    /// Not HTTP/1.x, or too many headers.
    Malformed,
}

/// A parsed request head (owned; small).
#[derive(Debug, Clone, Default)]
pub struct Request {
    pub method: String,
    /// The path without the query.
    pub path: String,
    pub query: String,
    /// Header names in lower case.
    pub headers: Vec<(String, String)>,
}

impl Request {
    /// The first header named `name` (lower case).
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_str())
    }

    /// A query parameter, percent-decoded.
    pub fn query_param(&self, key: &str) -> Option<String> {
        self.query.split('&').find_map(|kv| {
            let (k, v) = kv.split_once('=').unwrap_or((kv, ""));
            (k == key).then(|| percent_decode(v))
        })
    }

    /// The token the client presents: `?token=` or `Authorization: Bearer`.
    pub fn token(&self) -> Option<String> {
        if let Some(t) = self.query_param("token") {
            return Some(t);
        }
        let auth = self.header("authorization")?;
        let (scheme, rest) = auth.split_once(' ')?;
        scheme
            .eq_ignore_ascii_case("bearer")
            .then(|| rest.trim().to_string())
    }

    /// Whether a header holds `token` in its comma-separated list (case-insensitive).
    pub fn header_has(&self, name: &str, token: &str) -> bool {
        self.headers
            .iter()
            .filter(|(n, _)| n == name)
            .flat_map(|(_, v)| v.split(','))
            .any(|t| t.trim().eq_ignore_ascii_case(token))
    }

    pub fn is_websocket_upgrade(&self) -> bool {
        self.header_has("upgrade", "websocket") && self.header_has("connection", "upgrade")
    }
}

fn percent_decode(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        let hex = |c: u8| (c as char).to_digit(16);
        match b[i] {
            b'%' => {
                match (
                    b.get(i + 1).and_then(|c| hex(*c)),
                    b.get(i + 2).and_then(|c| hex(*c)),
                ) {
                    (Some(h), Some(l)) => {
                        out.push((h * 16 + l) as u8);
                        i += 3;
                    }
                    _ => {
                        out.push(b'%');
                        i += 1;
                    }
                }
            }
            b'+' => {
                out.push(b' ');
                i += 1;
            }
            c => {
                out.push(c);
                i += 1;
            }
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// Reads until the end of the head (`\r\n\r\n`), at most [`MAX_HEAD`] bytes; returns the head and any bytes read
/// past it.
pub fn read_head(r: &mut impl Read) -> Result<(Vec<u8>, Vec<u8>), HeadError> {
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 1024];
    loop {
        if let Some(end) = find_end(&buf) {
            let rest = buf.split_off(end);
            return Ok((buf, rest));
        }
        if buf.len() >= MAX_HEAD {
            return Err(HeadError::TooLarge);
        }
        let want = chunk.len().min(MAX_HEAD + 4 - buf.len());
        match r.read(&mut chunk[..want]) {
            Ok(0) => return Err(HeadError::Incomplete),
            Ok(n) => buf.extend_from_slice(&chunk[..n]),
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(_) => return Err(HeadError::Incomplete),
        }
    }
}

fn find_end(buf: &[u8]) -> Option<usize> {
    buf.windows(4)
        .position(|w| w == b"\r\n\r\n")
        .map(|p| p + 4)
        .filter(|end| *end <= MAX_HEAD)
}

/// Parses a complete head.
pub fn parse_head(head: &[u8]) -> Result<Request, HeadError> {
    let mut headers = [httparse::EMPTY_HEADER; MAX_HEADERS];
    let mut req = httparse::Request::new(&mut headers);
    match req.parse(head) {
        Ok(httparse::Status::Complete(_)) => {}
        Ok(httparse::Status::Partial) => return Err(HeadError::Incomplete),
        Err(_) => return Err(HeadError::Malformed),
    }
    let (Some(method), Some(target)) = (req.method, req.path) else {
        return Err(HeadError::Malformed);
    };
    let (path, query) = target.split_once('?').unwrap_or((target, ""));
    Ok(Request {
        method: method.to_string(),
        path: path.to_string(),
        query: query.to_string(),
        headers: req
            .headers
            .iter()
            .map(|h| {
                (
                    h.name.to_ascii_lowercase(),
                    String::from_utf8_lossy(h.value).trim().to_string(),
                )
            })
            .collect(),
    })
}

/// Compares two tokens without an early exit on the first differing byte.
pub fn tokens_equal(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    let diff = a.iter().zip(b).fold(0u8, |d, (x, y)| d | (x ^ y));
    std::hint::black_box(diff) == 0
}

/// Who may ask what of a listener.
#[derive(Debug, Clone)]
pub struct Policy {
    pub token: String,
    /// Bound beyond loopback: every request needs the token.
    pub public: bool,
    /// The bound port (Host headers must name it).
    pub port: u16,
}

/// Why a request is refused: status code and reason.
pub(super) type Refusal = (u16, &'static str);

impl Policy {
    fn token_ok(&self, req: &Request) -> bool {
        req.token()
            .is_some_and(|t| tokens_equal(t.as_bytes(), self.token.as_bytes()))
    }

    /// Host header on a loopback listener: a loopback name with our port (DNS rebinding gets a foreign name).
    fn host_ok(&self, req: &Request) -> bool {
        let Some(host) = req.header("host") else {
            return false;
        };
        if self.public {
            return true;
        }
        let (name, port) = match host.rsplit_once(':') {
            Some((n, p)) => (n, p.parse::<u16>().ok()),
            None => (host, Some(80)),
        };
        port == Some(self.port) && matches!(name, "127.0.0.1" | "localhost" | "[::1]")
    }

    /// Checks a request: every one when public, control actions (`control`) always.
    pub fn check(&self, req: &Request, control: bool) -> Result<(), Refusal> {
        if !self.host_ok(req) {
            return Err((403, "Host is not this listener"));
        }
        if control {
            // A browser on another site may post here; only our own page's origin may.
            if let Some(origin) = req.header("origin") {
                let host = req.header("host").unwrap_or("");
                if origin != format!("http://{host}") {
                    return Err((403, "Origin is not this listener"));
                }
            }
        }
        if (self.public || control) && !self.token_ok(req) {
            return Err((401, "token required (?token= or Authorization: Bearer)"));
        }
        Ok(())
    }
}

/// Writes a whole response and closes the exchange (`Connection: close`).
pub(super) fn respond(
    w: &mut impl Write,
    code: u16,
    content_type: &str,
    extra_headers: &str,
    body: &[u8],
) -> std::io::Result<()> {
    let reason = match code {
        200 => "OK",
        202 => "Accepted",
        204 => "No Content",
        400 => "Bad Request",
        401 => "Unauthorized",
        403 => "Forbidden",
        404 => "Not Found",
        405 => "Method Not Allowed",
        426 => "Upgrade Required",
        431 => "Request Header Fields Too Large",
        503 => "Service Unavailable",
        _ => "Error",
    };
    let mut head = format!(
        "HTTP/1.1 {code} {reason}\r\nContent-Type: {content_type}\r\nContent-Length: {}\r\nCache-Control: no-store\r\nX-Content-Type-Options: nosniff\r\nConnection: close\r\n",
        body.len()
    );
    if code == 401 {
        head += "WWW-Authenticate: Bearer realm=\"mocapd\"\r\n";
    }
    head += extra_headers;
    head += "\r\n";
    w.write_all(head.as_bytes())?;
    w.write_all(body)?;
    w.flush()
}

/// A JSON error body.
pub(super) fn error_body(reason: &str) -> Vec<u8> {
    serde_json::to_vec(&serde_json::json!({ "error": reason })).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn req(text: &str) -> Request {
        let (head, _) = read_head(&mut text.as_bytes()).unwrap();
        parse_head(&head).unwrap()
    }

    #[test]
    fn heads_parse_with_query_token_and_bearer() {
        let r =
            req("GET /api/status?x=1&token=ab%2Bc HTTP/1.1\r\nHost: 127.0.0.1:8765\r\n\r\nrest");
        assert_eq!((r.method.as_str(), r.path.as_str()), ("GET", "/api/status"));
        assert_eq!(r.token().as_deref(), Some("ab+c"));
        let r =
            req("POST /api/calibrate HTTP/1.1\r\nHost: h\r\nAuthorization: Bearer  t0k \r\n\r\n");
        assert_eq!(r.token().as_deref(), Some("t0k"));
        let (head, rest) =
            read_head(&mut &b"GET / HTTP/1.1\r\nHost: x\r\n\r\n\x81\x05hello"[..]).unwrap();
        assert!(head.ends_with(b"\r\n\r\n"));
        assert_eq!(rest, b"\x81\x05hello");
    }

    #[test]
    fn hostile_heads_are_refused_without_panicking() {
        // Oversized: refused once MAX_HEAD bytes came without an end, however much more the peer sends.
        let big = format!("GET / HTTP/1.1\r\nX: {}\r\n\r\n", "a".repeat(MAX_HEAD * 4));
        let mut src = big.as_bytes();
        assert_eq!(read_head(&mut src).unwrap_err(), HeadError::TooLarge);
        assert!(
            src.len() >= big.len() - MAX_HEAD - 1024 - 4,
            "read past the bound"
        );
        // An endless stream of bytes without a line end.
        let mut endless = std::io::repeat(b'A');
        assert_eq!(read_head(&mut endless).unwrap_err(), HeadError::TooLarge);
        // Closed early.
        assert_eq!(
            read_head(&mut &b"GET / HTTP/1.1\r\nHost"[..]).unwrap_err(),
            HeadError::Incomplete
        );
        // Too many headers, binary junk, bad percent escapes, empty.
        let many: String = (0..MAX_HEADERS + 1)
            .map(|i| format!("H{i}: v\r\n"))
            .collect();
        let many = format!("GET / HTTP/1.1\r\n{many}\r\n");
        let (h, _) = read_head(&mut many.as_bytes()).unwrap();
        assert_eq!(parse_head(&h).unwrap_err(), HeadError::Malformed);
        for junk in [
            &b"\x00\xff\xfe\r\n\r\n"[..],
            b"GET\r\n\r\n",
            b"\r\n\r\n",
            b"GET / HTTP/9.9\r\n\r\n",
        ] {
            let (h, _) = read_head(&mut &junk[..]).unwrap();
            assert!(parse_head(&h).is_err(), "{junk:?}");
        }
        for q in ["token=%", "token=%4", "token=%zz", "token=%e2%82", "token"] {
            let r = Request {
                query: q.into(),
                ..Request::default()
            };
            let _ = r.token();
        }
    }

    #[test]
    fn tokens_compare_whole() {
        assert!(tokens_equal(b"abc", b"abc"));
        assert!(!tokens_equal(b"abc", b"abd"));
        assert!(!tokens_equal(b"abc", b"ab"));
        assert!(!tokens_equal(b"", b"a"));
    }

    #[test]
    fn policy_token_origin_and_host() {
        let local = Policy {
            token: "s3cret".into(),
            public: false,
            port: 8765,
        };
        let get = req("GET /api/status HTTP/1.1\r\nHost: 127.0.0.1:8765\r\n\r\n");
        assert!(local.check(&get, false).is_ok());
        let post = req("POST /api/record/start HTTP/1.1\r\nHost: 127.0.0.1:8765\r\n\r\n");
        assert_eq!(local.check(&post, true).unwrap_err().0, 401);
        let post = req("POST /api/record/start?token=s3cret HTTP/1.1\r\nHost: localhost:8765\r\nOrigin: http://localhost:8765\r\n\r\n");
        assert!(local.check(&post, true).is_ok());
        let csrf = req("POST /api/record/start?token=s3cret HTTP/1.1\r\nHost: 127.0.0.1:8765\r\nOrigin: http://evil.example\r\n\r\n");
        assert_eq!(local.check(&csrf, true).unwrap_err().0, 403);
        let rebound = req("GET / HTTP/1.1\r\nHost: evil.example:8765\r\n\r\n");
        assert_eq!(local.check(&rebound, false).unwrap_err().0, 403);
        let public = Policy {
            public: true,
            ..local
        };
        let get = req("GET / HTTP/1.1\r\nHost: 10.0.0.5:8765\r\n\r\n");
        assert_eq!(public.check(&get, false).unwrap_err().0, 401);
        let get = req("GET /?token=s3cret HTTP/1.1\r\nHost: 10.0.0.5:8765\r\n\r\n");
        assert!(public.check(&get, false).is_ok());
        let wrong = req("GET /?token=s3cres HTTP/1.1\r\nHost: 10.0.0.5:8765\r\n\r\n");
        assert_eq!(public.check(&wrong, false).unwrap_err().0, 401);
    }
}
