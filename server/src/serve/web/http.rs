//! The little HTTP the web view speaks, pure: a request head parsed (bounded, every byte
//! checked), what it asks for, and the answer's head. The page's assets are compiled into the
//! binary (no CDN, nothing read from disk at run time).

/// A request head's bytes at most: a browser's is under 2 KB.
pub const MAX_HEAD: usize = 8 << 10;

/// What a request asks for.
#[derive(Debug, PartialEq, Eq)]
pub enum Route {
    /// A page asset: its content type and bytes.
    Asset { content_type: &'static str, body: &'static [u8] },
    /// The page's WebSocket: the client's `Sec-WebSocket-Key`.
    Socket { key: String },
    /// Not something this server has.
    NotFound,
    /// Not a request this server answers (its status and why).
    Bad { status: &'static str, why: String },
}

/// The assets: path, content type, bytes.
const ASSETS: [(&str, &str, &[u8]); 4] = [
    ("/", "text/html; charset=utf-8", include_bytes!("../../../web/index.html")),
    ("/index.html", "text/html; charset=utf-8", include_bytes!("../../../web/index.html")),
    ("/app.js", "text/javascript; charset=utf-8", include_bytes!("../../../web/app.js")),
    ("/style.css", "text/css; charset=utf-8", include_bytes!("../../../web/style.css")),
];

/// Where a complete head ends (the index after its blank line), if `buf` holds one.
pub fn head_end(buf: &[u8]) -> Option<usize> {
    buf.windows(4).position(|w| w == b"\r\n\r\n").map(|i| i + 4)
}

/// What the request head `head` asks for.
pub fn route(head: &[u8]) -> Route {
    let bad = |why: &str| Route::Bad { status: "400 Bad Request", why: why.to_string() };
    let Ok(text) = std::str::from_utf8(head) else { return bad("the request head is not UTF-8") };
    let mut lines = text.split("\r\n");
    let request_line = lines.next().unwrap_or_default();
    let mut parts = request_line.split(' ');
    let (Some(method), Some(target), Some(version), None) = (parts.next(), parts.next(), parts.next(), parts.next())
    else {
        return bad("the request line is not METHOD TARGET VERSION");
    };
    if !version.starts_with("HTTP/1.") {
        return Route::Bad { status: "505 HTTP Version Not Supported", why: "HTTP/1.x only".into() };
    }
    if method != "GET" {
        return Route::Bad { status: "405 Method Not Allowed", why: "only GET is served here".into() };
    }
    let path = target.split('?').next().unwrap_or_default();
    let header = |name: &str| {
        text.split("\r\n").skip(1).find_map(|l| {
            let (k, v) = l.split_once(':')?;
            k.trim().eq_ignore_ascii_case(name).then(|| v.trim().to_string())
        })
    };
    if path == "/ws" {
        let upgrade = header("upgrade").is_some_and(|u| u.eq_ignore_ascii_case("websocket"));
        let connection =
            header("connection").is_some_and(|c| c.split(',').any(|t| t.trim().eq_ignore_ascii_case("upgrade")));
        // A browser names the page that opens a socket: only this server's own page may (a
        // foreign site in the trainer's browser must not use the socket, not even to fail
        // logins against this address's back-off). Programs send no Origin.
        if let Some(origin) = header("origin") {
            let host = header("host").unwrap_or_default();
            let ours = ["http://", "https://"].iter().any(|s| origin.strip_prefix(s) == Some(host.as_str()));
            if host.is_empty() || !ours {
                return Route::Bad {
                    status: "403 Forbidden",
                    why: format!("the socket is for this server's own page, not for {origin}"),
                };
            }
        }
        return match header("sec-websocket-key") {
            Some(key) if upgrade && connection && !key.is_empty() && key.len() <= 64 => Route::Socket { key },
            _ => bad("/ws is the page's WebSocket: send Upgrade: websocket with a Sec-WebSocket-Key"),
        };
    }
    match ASSETS.iter().find(|(p, _, _)| *p == path) {
        Some(&(_, content_type, body)) => Route::Asset { content_type, body },
        None => Route::NotFound,
    }
}

/// An answer's head: `status`, `content_type`, `len` bytes of body, nothing cached (the page is
/// the server's version), no framing, no sniffing.
pub fn response_head(status: &str, content_type: &str, len: usize) -> String {
    format!(
        "HTTP/1.1 {status}\r\nContent-Type: {content_type}\r\nContent-Length: {len}\r\nCache-Control: no-store\r\n\
         X-Content-Type-Options: nosniff\r\nX-Frame-Options: DENY\r\n\
         Content-Security-Policy: default-src 'self'; connect-src 'self'; img-src 'self' data:\r\n\
         Connection: close\r\n\r\n"
    )
}

/// The WebSocket handshake's answer to `key`.
pub fn upgrade_head(key: &str) -> String {
    let accept = tungstenite::handshake::derive_accept_key(key.as_bytes());
    format!("HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Accept: {accept}\r\n\r\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_page_its_assets_and_its_socket_are_served_and_nothing_else() {
        let get = |path: &str| route(format!("GET {path} HTTP/1.1\r\nHost: x\r\n\r\n").as_bytes());
        for (path, kind) in [
            ("/", "text/html"),
            ("/index.html", "text/html"),
            ("/app.js", "text/javascript"),
            ("/style.css", "text/css"),
        ] {
            let Route::Asset { content_type, body } = get(path) else { panic!("{path}: {:?}", get(path)) };
            assert!(content_type.starts_with(kind) && !body.is_empty(), "{path}");
        }
        assert!(matches!(get("/?x=1"), Route::Asset { .. }), "a query is ignored");
        for path in ["/../Cargo.toml", "/etc/passwd", "/app.js/", "//", "/web/app.js"] {
            assert_eq!(get(path), Route::NotFound, "{path}");
        }
        let ws = "GET /ws HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: keep-alive, Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\r\n";
        assert_eq!(route(ws.as_bytes()), Route::Socket { key: "dGhlIHNhbXBsZSBub25jZQ==".into() });
        // A browser's socket from this server's page is taken; from another site's, refused.
        let from =
            |origin: &str| route(format!("{}Origin: {origin}\r\n\r\n", ws.strip_suffix("\r\n").unwrap()).as_bytes());
        assert!(matches!(from("http://x"), Route::Socket { .. }));
        assert!(matches!(from("https://x"), Route::Socket { .. }));
        for foreign in ["http://evil.example", "http://x.evil.example", "null", "http://x:8080"] {
            assert!(matches!(from(foreign), Route::Bad { status: "403 Forbidden", .. }), "{foreign}");
        }
        // RFC 6455's example key and answer.
        assert!(upgrade_head("dGhlIHNhbXBsZSBub25jZQ==").contains("Sec-WebSocket-Accept: s3pPLMBiTxaQ9kYGzzhZRbK+xOo="));
    }

    #[test]
    fn a_request_that_is_not_one_gets_its_status_and_reason() {
        let status = |head: &[u8]| match route(head) {
            Route::Bad { status, why } => (status, why),
            other => panic!("{other:?}"),
        };
        assert_eq!(status(b"POST / HTTP/1.1\r\n\r\n").0, "405 Method Not Allowed");
        assert_eq!(status(b"GET / HTTP/2\r\n\r\n").0, "505 HTTP Version Not Supported");
        assert!(status(b"GET /ws HTTP/1.1\r\nHost: x\r\n\r\n").1.contains("Upgrade: websocket"));
        for junk in [&b""[..], b"\r\n\r\n", b"GET\r\n\r\n", b"GET / HTTP/1.1 extra\r\n\r\n", &[0xff, 0xfe, 0x00][..]] {
            assert_eq!(status(junk).0, "400 Bad Request", "{junk:?}");
        }
        assert_eq!(head_end(b"GET / HTTP/1.1\r\n\r\nrest"), Some(18));
        assert_eq!(head_end(b"GET / HTTP/1.1\r\n"), None);
    }

    proptest::proptest! {
        /// Whatever arrives, the head is answered without a panic.
        #[test]
        fn any_bytes_are_routed_without_a_panic(bytes in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..512)) {
            let _ = route(&bytes);
            let _ = head_end(&bytes);
        }
    }
}
