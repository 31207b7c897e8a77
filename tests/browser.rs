//! Headless Chromium driven over its DevTools protocol (one WebSocket, JSON commands), and a
//! page client that speaks the web view's protocol without a browser. The browser is the
//! distribution's (`apt-get install chromium`; `$TELEOP_CHROMIUM` names another): nothing here
//! downloads one.

use serde_json::{json, Value};
use std::io::{BufRead, BufReader};
use std::net::{SocketAddr, TcpStream};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

/// The Chromium to run: `$TELEOP_CHROMIUM`, else the first of the distributions' names on the
/// PATH. Panics with the fix if there is none: these tests must not silently pass.
pub fn chromium() -> PathBuf {
    if let Ok(p) = std::env::var("TELEOP_CHROMIUM") {
        return p.into();
    }
    for name in ["chromium", "chromium-browser", "google-chrome"] {
        let found = std::env::var_os("PATH")
            .map(|paths| std::env::split_paths(&paths).map(|d| d.join(name)).find(|p| p.is_file()))
            .unwrap_or_default();
        if let Some(p) = found {
            return p;
        }
    }
    panic!("no Chromium: install the distribution's (apt-get install chromium) or set TELEOP_CHROMIUM");
}

/// A headless Chromium with one page, driven by DevTools commands; killed when dropped.
pub struct Browser {
    child: Child,
    profile: PathBuf,
    ws: WebSocket<MaybeTlsStream<TcpStream>>,
    /// The page's DevTools session.
    session: String,
    next: u64,
}

impl Browser {
    /// Starts Chromium headless with a fresh profile under `profile` (a window of
    /// `width`×`height` CSS pixels) and attaches to its page.
    pub fn launch(profile: PathBuf, width: u32, height: u32) -> Self {
        Self::launch_with(profile, width, height, &[])
    }

    /// As [`launch`](Self::launch), with more of Chromium's flags.
    pub fn launch_with(profile: PathBuf, width: u32, height: u32, flags: &[&str]) -> Self {
        let _ = std::fs::remove_dir_all(&profile);
        std::fs::create_dir_all(&profile).expect("the browser's profile directory");
        let mut child = Command::new(chromium())
            .args([
                "--headless=new",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-dev-shm-usage",
                "--no-first-run",
                "--no-default-browser-check",
                "--disable-extensions",
                "--disable-background-networking",
                "--remote-debugging-port=0",
                "--hide-scrollbars",
                &format!("--window-size={width},{height}"),
                &format!("--user-data-dir={}", profile.display()),
            ])
            .args(flags)
            .arg("about:blank")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start Chromium");
        // It says where its DevTools listen on stderr.
        let stderr = child.stderr.take().expect("piped");
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if let Some(url) = line.strip_prefix("DevTools listening on ") {
                    let _ = tx.send(url.trim().to_string());
                }
            }
        });
        let url = rx.recv_timeout(Duration::from_secs(30)).expect("Chromium printed its DevTools address");
        let (ws, _) = tungstenite::connect(url.as_str()).expect("connect to Chromium's DevTools");
        if let MaybeTlsStream::Plain(s) = ws.get_ref() {
            s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
        }
        let mut b = Self { child, profile, ws, session: String::new(), next: 0 };
        let targets = b.browser_call("Target.getTargets", json!({}));
        let page = targets["targetInfos"]
            .as_array()
            .and_then(|t| t.iter().find(|t| t["type"] == "page"))
            .map(|t| t["targetId"].clone())
            .expect("Chromium has a page");
        let attached = b.browser_call("Target.attachToTarget", json!({"targetId": page, "flatten": true}));
        b.session = attached["sessionId"].as_str().expect("a DevTools session").to_string();
        b.call("Page.enable", json!({}));
        b.call("Runtime.enable", json!({}));
        b
    }

    fn send(&mut self, session: Option<&str>, method: &str, params: Value) -> Value {
        self.next += 1;
        let id = self.next;
        let mut msg = json!({"id": id, "method": method, "params": params});
        if let Some(s) = session {
            msg["sessionId"] = s.into();
        }
        self.ws.send(Message::Text(msg.to_string().into())).expect("send to DevTools");
        loop {
            let m = self.ws.read().expect("DevTools answers");
            let Message::Text(t) = m else { continue };
            let v: Value = serde_json::from_str(t.as_str()).expect("DevTools speaks JSON");
            if v["id"] == id {
                assert!(v.get("error").is_none(), "{method}: {}", v["error"]);
                return v["result"].clone();
            }
        }
    }

    fn browser_call(&mut self, method: &str, params: Value) -> Value {
        self.send(None, method, params)
    }

    /// A command to the page.
    pub fn call(&mut self, method: &str, params: Value) -> Value {
        let session = self.session.clone();
        self.send(Some(&session), method, params)
    }

    /// Opens `url` and waits for its load.
    pub fn navigate(&mut self, url: &str) {
        self.call("Page.navigate", json!({"url": url}));
        self.wait_for("document.readyState === 'complete' && !!window.teleop", Duration::from_secs(20));
    }

    /// The value of a JavaScript expression on the page (promises awaited); panics with the
    /// page's exception.
    pub fn eval(&mut self, expr: &str) -> Value {
        let r = self.call("Runtime.evaluate", json!({"expression": expr, "returnByValue": true, "awaitPromise": true}));
        assert!(r.get("exceptionDetails").is_none(), "{expr}: {}", r["exceptionDetails"]);
        r["result"]["value"].clone()
    }

    /// Waits until `expr` is truthy (polled every 50 ms), and returns its value; panics with
    /// the expression after `timeout`.
    pub fn wait_for(&mut self, expr: &str, timeout: Duration) -> Value {
        let give_up = Instant::now() + timeout;
        loop {
            let v = self.eval(expr);
            let truthy = !(v.is_null() || v == false || v == 0 || v == "");
            if truthy {
                return v;
            }
            assert!(Instant::now() < give_up, "waited {timeout:?} for {expr}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// A PNG of the page, or of the CSS-pixel rectangle `clip` (x, y, width, height).
    pub fn screenshot(&mut self, clip: Option<[f64; 4]>) -> Vec<u8> {
        let mut params = json!({"format": "png", "captureBeyondViewport": false});
        if let Some([x, y, width, height]) = clip {
            params["clip"] = json!({"x": x, "y": y, "width": width, "height": height, "scale": 1});
        }
        let r = self.call("Page.captureScreenshot", params);
        use base64::Engine;
        base64::engine::general_purpose::STANDARD.decode(r["data"].as_str().expect("a screenshot")).expect("base64")
    }

    /// An element's rectangle in CSS pixels (x, y, width, height).
    pub fn rect(&mut self, selector: &str) -> [f64; 4] {
        let r = self.eval(&format!(
            "(() => {{ const r = document.querySelector({selector:?}).getBoundingClientRect(); \
             return [r.x, r.y, r.width, r.height]; }})()"
        ));
        serde_json::from_value(r).expect("a rectangle")
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.profile);
    }
}

/// A PNG's pixels: width, height, RGBA bytes.
pub fn decode_png(png_bytes: &[u8]) -> (u32, u32, Vec<u8>) {
    let decoder = png::Decoder::new(png_bytes);
    let mut reader = decoder.read_info().expect("a PNG");
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).expect("a PNG frame");
    buf.truncate(info.buffer_size());
    let rgba = match info.color_type {
        png::ColorType::Rgba => buf,
        png::ColorType::Rgb => buf.chunks(3).flat_map(|p| [p[0], p[1], p[2], 255]).collect(),
        other => panic!("a screenshot in {other:?}"),
    };
    (info.width, info.height, rgba)
}

/// The web view's protocol without a browser: a page's WebSocket.
pub struct PageClient {
    pub ws: WebSocket<TcpStream>,
}

impl PageClient {
    /// Connects to the view at `addr` (its `hello` read).
    pub fn connect(addr: SocketAddr) -> Self {
        let stream = TcpStream::connect(addr).expect("connect to the web view");
        stream.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
        let (ws, _) = tungstenite::client(format!("ws://{addr}/ws"), stream).expect("the page's WebSocket");
        let mut c = Self { ws };
        let hello = c.next_op(&["hello"], Duration::from_secs(5)).expect("hello");
        assert_eq!(hello["server"], "teleop-server");
        c
    }

    pub fn send(&mut self, v: &Value) {
        self.ws.send(Message::Text(v.to_string().into())).expect("send to the web view");
    }

    /// The next message whose `op` is one of `ops` (others skipped), within `timeout`.
    pub fn next_op(&mut self, ops: &[&str], timeout: Duration) -> Option<Value> {
        let give_up = Instant::now() + timeout;
        while Instant::now() < give_up {
            match self.ws.read() {
                Ok(Message::Text(t)) => {
                    let v: Value = serde_json::from_str(t.as_str()).expect("the view speaks JSON");
                    if ops.iter().any(|op| v["op"] == *op) {
                        return Some(v);
                    }
                }
                Ok(_) => {}
                Err(tungstenite::Error::Io(e))
                    if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
                Err(e) => panic!("the view's connection: {e}"),
            }
        }
        None
    }
}
