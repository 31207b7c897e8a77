//! The live web view (`serve --http`) in a real browser: headless Chromium (the distribution's,
//! driven over its DevTools protocol) logs in, lists the served sessions, draws one, charts it,
//! toggles its assist as a trainer, and is refused the controls as an observer; everything it
//! showed is checked against the session's recording. And the view's protocol spoken badly,
//! without a browser: each bad message refused by name, nothing disturbed.

use nalgebra::Vector2;
use serde_json::{json, Value};
use std::path::Path;
use std::sync::atomic::Ordering::Relaxed;
use std::time::Duration;
use teleop_client::{Connection, SimMaster};
use teleop_core::credential::Role;
use teleop_core::sim::{scenario, Scenario};
use teleop_plants::StepConfig;
use teleop_protocol::control::ScenarioRequest;
use teleop_server::serve::{Server, ServerConfig};
use teleop_tests as support;
use teleop_tests::browser::{decode_png, Browser, PageClient};

/// The credentials: two operators with a session each, a trainer, an observer.
fn config(record: Option<&Path>) -> ServerConfig {
    let creds =
        [("ann", "ann-secret-1"), ("bob", "bob-secret-1"), ("coach", "coach-secret"), ("watch", "watch-secret")];
    ServerConfig {
        http: Some("127.0.0.1:0".parse().unwrap()),
        record_dir: record.map(Path::to_path_buf),
        roles: vec![("coach".into(), Role::Trainer), ("watch".into(), Role::Observer)],
        ..ServerConfig::loopback(1000.0, creds.iter().map(|(i, s)| (i.to_string(), s.as_bytes().to_vec())).collect())
    }
}

/// A master driving umif-assist for `seconds` as `id`: its id and session id once joined, then
/// its report.
fn master(
    addr: impl Into<teleop_client::Endpoint>,
    id: &'static str,
    secret: &'static str,
    seconds: f64,
    joined: std::sync::mpsc::Sender<(&'static str, u64)>,
) -> std::thread::JoinHandle<teleop_client::DriveReport> {
    let addr = addr.into();
    std::thread::spawn(move || {
        let sc = Scenario::from_toml(scenario::builtin("umif-assist").unwrap()).unwrap();
        let mut conn = Connection::join(
            addr.clone(),
            id,
            secret.as_bytes(),
            ScenarioRequest::Builtin { name: "umif-assist".into() },
        )
        .expect("join");
        joined.send((id, conn.session)).unwrap();
        let q0 = Vector2::new(sc.master.q0_deg[0].to_radians(), sc.master.q0_deg[1].to_radians());
        let mut m = SimMaster::new(sc.master.arm(), q0, sc.operator, StepConfig::default());
        let report = teleop_client::drive(&mut conn, &mut m, seconds).expect("drive");
        conn.finish().expect("leave");
        report
    })
}

fn hex(id: u64) -> String {
    format!("{id:016x}")
}

/// Logs the page in as `id` and waits for the list to show `sessions` rows.
fn log_in(b: &mut Browser, url: &str, id: &str, secret: &str, sessions: usize) {
    b.navigate(url);
    b.eval(&format!(
        "document.getElementById('login-id').value = {id:?}; document.getElementById('login-secret').value = {secret:?}; \
         document.getElementById('login').requestSubmit(); true"
    ));
    b.wait_for("teleop.state.login !== null", Duration::from_secs(20));
    b.wait_for(&format!("document.querySelectorAll('#sessions tr').length === {sessions}"), Duration::from_secs(10));
}

/// Opens `session`'s view from its row's button and waits for its first frame.
fn watch(b: &mut Browser, session: &str) {
    b.eval(&format!("document.querySelector('#sessions tr[data-session=\"{session}\"] button.watch').click(); true"));
    b.wait_for(&format!("teleop.state.frames.has({session:?})"), Duration::from_secs(10));
}

/// The pixels that differ between two screenshots of one size.
fn changed(a: &(u32, u32, Vec<u8>), b: &(u32, u32, Vec<u8>)) -> Vec<(u32, u32)> {
    assert_eq!((a.0, a.1), (b.0, b.1), "screenshots of one rectangle");
    let w = a.0;
    a.2.chunks(4)
        .zip(b.2.chunks(4))
        .enumerate()
        .filter(|(_, (p, q))| p.iter().zip(q.iter()).any(|(x, y)| x.abs_diff(*y) > 24))
        .map(|(i, _)| (i as u32 % w, i as u32 / w))
        .collect()
}

/// Saves a screenshot where `$TELEOP_SCREENSHOTS` says, relative to the workspace (the
/// README's come from here: `TELEOP_SCREENSHOTS=docs/img`).
fn keep(png: &[u8], name: &str) {
    if let Ok(dir) = std::env::var("TELEOP_SCREENSHOTS") {
        let dir = support::workspace_root().join(dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join(name), png).unwrap();
    }
}

/// Two served sessions seen in Chromium by a trainer and by an observer.
/// - The trainer's list shows both sessions, with their credentials and scenario.
/// - The session view draws: two screenshots of its canvas a second apart differ where the
///   slave's tool was (it moved on along the circle), and not in the corner, where nothing is.
/// - The ‖e₁₂‖ it shows is the recording's at the tick it names, to the 3 decimals shown.
/// - The trainer's "Assist off" reaches the session: the server answers the tick it took effect
///   at, and the recording's assist flag is on before that tick and off from it; the event
///   appears in the page's event list.
/// - The classroom view draws both sessions side by side.
/// - An observer's page shows no controls; a reconfiguration it sends anyway is refused with the
///   reason, and the recording holds one reconfiguration only.
#[test]
fn a_browser_lists_draws_and_controls_the_sessions_a_credential_may() {
    let _rt = support::real_time();
    let dir = support::scratch("web-browser");
    let srv = Server::start(config(Some(&dir))).expect("server starts");
    let url = format!("http://{}/", srv.http_addr.expect("the web view's address"));
    let (tx, rx) = std::sync::mpsc::channel();
    let masters = [
        master(srv.control_addr, "ann", "ann-secret-1", 24.0, tx.clone()),
        master(srv.control_addr, "bob", "bob-secret-1", 24.0, tx),
    ];
    let joined = [rx.recv_timeout(Duration::from_secs(10)), rx.recv_timeout(Duration::from_secs(10))];
    let id_of = |who: &str| joined.iter().flatten().find(|(w, _)| *w == who).map(|(_, s)| *s).expect("joined");
    let (ann, bob) = (id_of("ann"), id_of("bob"));
    let mut b = Browser::launch(dir.join("chromium"), 1280, 1000);

    // The trainer: both sessions listed.
    log_in(&mut b, &url, "coach", "coach-secret", 2);
    let rows = b.eval(
        "[...document.querySelectorAll('#sessions tr')].map(r => [...r.cells].slice(0, 4).map(c => c.textContent))",
    );
    let mut rows: Vec<Vec<String>> = serde_json::from_value(rows).unwrap();
    rows.sort();
    let mut want = vec![
        vec![hex(ann), "ann".into(), "umif-assist".into(), "umif".into()],
        vec![hex(bob), "bob".into(), "umif-assist".into(), "umif".into()],
    ];
    want.sort();
    assert_eq!(rows, want, "the list shows both sessions");
    assert_eq!(b.eval("document.getElementById('who').textContent"), "coach (trainer)");
    keep(&b.screenshot(None), "web-list.png");

    // The session view draws, and moves where the arms are.
    let a = hex(ann);
    watch(&mut b, &a);
    b.wait_for("document.getElementById('fig-e12').dataset.k !== undefined", Duration::from_secs(10));
    std::thread::sleep(Duration::from_millis(500));
    let canvas = b.rect("#plane");
    let tool = |b: &mut Browser| -> [f64; 2] {
        let v = b.eval(&format!("(() => {{ const t = teleop.state.frames.get({a:?}).tick; return teleop.project({a:?}, t.x_s[0], t.x_s[1]); }})()"));
        serde_json::from_value(v).unwrap()
    };
    let before_tool = tool(&mut b);
    let first = decode_png(&b.screenshot(Some(canvas)));
    std::thread::sleep(Duration::from_secs(1));
    let second = decode_png(&b.screenshot(Some(canvas)));
    let after_tool = tool(&mut b);
    let moved = changed(&first, &second);
    let near =
        |p: [f64; 2], r: f64| moved.iter().filter(|(x, y)| (*x as f64 - p[0]).hypot(*y as f64 - p[1]) < r).count();
    println!(
        "{} pixels changed in a second; tool {before_tool:?} → {after_tool:?}; {} near the tool's old place, {} near its new",
        moved.len(),
        near(before_tool, 12.0),
        near(after_tool, 12.0)
    );
    assert!(
        (before_tool[0] - after_tool[0]).hypot(before_tool[1] - after_tool[1]) > 10.0,
        "the slave's tool moved on the page"
    );
    assert!(
        near(before_tool, 12.0) >= 20 && near(after_tool, 12.0) >= 20,
        "the drawing changed where the tool was and is"
    );
    assert!(moved.iter().all(|&(x, y)| x >= 40 || y >= 40), "nothing changed in the empty corner");

    // The error shown is the recording's at the tick shown.
    let shown = b.eval(
        "(() => { const e = document.getElementById('fig-e12'); return [Number(e.dataset.k), e.textContent]; })()",
    );
    let (shown_k, shown_mm): (u64, String) = serde_json::from_value(shown).unwrap();

    // The trainer's assist toggle.
    assert_eq!(b.eval("document.getElementById('controls').hidden"), false, "a trainer has the controls");
    assert_eq!(b.eval("document.getElementById('fig-assist').textContent"), "on");
    b.eval("document.getElementById('assist-off').click(); true");
    let answer = b.wait_for("teleop.state.answers[0]", Duration::from_secs(10));
    let assist_off_at = answer["tick"].as_u64().unwrap_or_else(|| panic!("the toggle was refused: {answer}"));
    b.wait_for("document.getElementById('fig-assist').textContent === 'off'", Duration::from_secs(5));
    b.wait_for("document.getElementById('events').textContent.includes('assist')", Duration::from_secs(5));
    let reconfigured = format!("tick {assist_off_at} ");
    b.wait_for(
        &format!("[...document.querySelectorAll('#events li')].some(li => li.textContent.startsWith({reconfigured:?}) && li.textContent.includes('reconfigured — law.assist=false (by trainer coach)'))"),
        Duration::from_secs(5),
    );
    std::thread::sleep(Duration::from_secs(2)); // the charts fill
    keep(&b.screenshot(None), "web-session.png");

    // The classroom view: both sessions drawn side by side.
    b.eval("document.getElementById('show-classroom').click(); true");
    b.wait_for(
        "[...document.querySelectorAll('.tile p')].filter(p => p.textContent.startsWith('t ')).length === 2",
        Duration::from_secs(10),
    );
    keep(&b.screenshot(None), "web-classroom.png");

    // An observer: no controls, and a reconfiguration sent anyway is refused.
    log_in(&mut b, &url, "watch", "watch-secret", 2);
    watch(&mut b, &a);
    b.wait_for("document.getElementById('fig-e12').dataset.k !== undefined", Duration::from_secs(10));
    assert_eq!(b.eval("document.getElementById('controls').hidden"), true, "an observer has no controls");
    b.eval(&format!("teleop.send({{op: 'reconfigure', request: 7, session: {a:?}, set: ['law.assist=true']}}); true"));
    let refused = b.wait_for("teleop.state.answers[0]", Duration::from_secs(10));
    assert_eq!(refused["request"], 7);
    assert_eq!(refused["refused"], "credential \"watch\" (observer) may not reconfigure a session");
    drop(b);

    for m in masters {
        let r = m.join().expect("a master's thread");
        assert_eq!(r.refused, 0);
    }
    let counters = srv.web_counters.clone().expect("the view's counters");
    srv.stop();
    assert_eq!(counters.bad_input.load(Relaxed), 0, "the page sent nothing the server could not read");
    assert!(counters.viewers.load(Relaxed) >= 2, "two pages connected");

    let rec = teleop_server::record::read(&dir.join(format!("session-{ann:016x}.mcap"))).expect("ann's recording");
    let at = |k: u64| rec.ticks.iter().find(|t| t.k == k).unwrap_or_else(|| panic!("tick {k} recorded"));
    let e12 = at(shown_k).e12;
    let recorded_mm = format!("{:.3}", e12[0].hypot(e12[1]) * 1e3);
    assert_eq!(shown_mm, recorded_mm, "‖e₁₂‖ shown at tick {shown_k}");
    assert!(at(assist_off_at - 1).assist && !at(assist_off_at).assist, "the assist flag flips at tick {assist_off_at}");
    assert!(rec.ticks.iter().all(|t| t.assist == (t.k < assist_off_at)), "on before, off from then on");
    let reconfigured: Vec<&str> =
        rec.events.iter().filter(|e| e.what == "reconfigured").map(|e| e.detail.as_str()).collect();
    assert_eq!(reconfigured, ["law.assist=false (by trainer coach)"], "the observer's was refused");
}

/// The view's protocol spoken badly, each answered by name, and the session undisturbed:
/// - HTTP that is not a GET, a path that is not served, a head that never ends, a socket
///   opened by another site's page;
/// - before a login: junk, binary frames, a watch; a wrong secret and an unknown id (told
///   alike); a second login after one;
/// - after one: a session that is not one, another operator's session to watch (an operator
///   sees only its own), a reconfiguration of another's session, a message past the size cap.
#[test]
fn bad_input_to_the_web_view_is_refused_by_name_and_disturbs_nothing() {
    use std::io::{Read, Write};
    let _rt = support::real_time();
    let srv = Server::start(config(None)).expect("server starts");
    let addr = srv.http_addr.unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let ann_master = master(srv.control_addr, "ann", "ann-secret-1", 4.0, tx.clone());
    let (_, ann) = rx.recv_timeout(Duration::from_secs(10)).unwrap();
    let bob_master = master(srv.control_addr, "bob", "bob-secret-1", 4.0, tx);
    let (_, bob) = rx.recv_timeout(Duration::from_secs(10)).unwrap();

    let http = |req: &[u8]| {
        let mut s = std::net::TcpStream::connect(addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        s.write_all(req).unwrap();
        let mut out = String::new();
        let _ = s.read_to_string(&mut out);
        out.lines().next().unwrap_or_default().to_string()
    };
    assert_eq!(http(b"POST / HTTP/1.1\r\n\r\n"), "HTTP/1.1 405 Method Not Allowed");
    assert_eq!(http(b"GET /../../etc/passwd HTTP/1.1\r\n\r\n"), "HTTP/1.1 404 Not Found");
    assert_eq!(http(b"GET /ws HTTP/1.1\r\n\r\n"), "HTTP/1.1 400 Bad Request");
    assert_eq!(http(b"GET / HTTP/1.1\r\nHost: x\r\n"), "", "a head that never ends is dropped");
    let foreign = b"GET /ws HTTP/1.1\r\nHost: 127.0.0.1\r\nOrigin: http://evil.example\r\nUpgrade: websocket\r\n\
                    Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\r\n";
    assert_eq!(http(foreign), "HTTP/1.1 403 Forbidden", "another site's page may not open the socket");
    assert!(http(b"GET /app.js HTTP/1.1\r\n\r\n").starts_with("HTTP/1.1 200"));

    let refusal =
        |c: &mut PageClient| c.next_op(&["refused"], Duration::from_secs(5)).expect("a refusal")["reason"].clone();
    let mut page = PageClient::connect(addr);
    page.send(&json!("junk"));
    assert!(refusal(&mut page).as_str().unwrap().starts_with("not a message of this page"));
    page.ws.send(tungstenite::Message::Binary(vec![1, 2, 3].into())).unwrap();
    assert_eq!(refusal(&mut page), "this page's messages are JSON text");
    page.send(&json!({"op": "watch", "sessions": [hex(ann)]}));
    assert_eq!(refusal(&mut page), "log in first");
    page.send(&json!({"op": "login", "id": "ann", "secret": "ann-secret-2"}));
    let wrong = refusal(&mut page);
    page.send(&json!({"op": "login", "id": "nobody", "secret": "ann-secret-1"}));
    assert_eq!(refusal(&mut page), wrong, "a wrong secret and an unknown id are told alike");
    page.send(&json!({"op": "login", "id": "ann", "secret": "ann-secret-1"}));
    let welcome = page.next_op(&["welcome"], Duration::from_secs(5)).expect("welcome");
    assert_eq!((welcome["id"].clone(), welcome["role"].clone()), (json!("ann"), json!("operator")));
    let list = page.next_op(&["sessions"], Duration::from_secs(5)).expect("the list");
    let listed: Vec<Value> = list["sessions"].as_array().unwrap().iter().map(|s| s["session"].clone()).collect();
    assert_eq!(listed, [json!(hex(ann))], "an operator sees its own session only");
    assert_eq!(list["sessions"][0]["may_reconfigure"], true);
    page.send(&json!({"op": "login", "id": "ann", "secret": "ann-secret-1"}));
    assert!(refusal(&mut page).as_str().unwrap().starts_with("already logged in"));
    page.send(&json!({"op": "watch", "sessions": ["not-a-session"]}));
    assert_eq!(refusal(&mut page), "session \"not-a-session\": 16 hex digits");
    page.send(&json!({"op": "watch", "sessions": [hex(ann), hex(bob)]}));
    assert_eq!(refusal(&mut page), format!("no session [\"{}\"] this credential may watch", hex(bob)));
    let frame = page.next_op(&["frame"], Duration::from_secs(5)).expect("its own session's frames come");
    assert_eq!(frame["session"], hex(ann));
    assert_eq!(frame["scene"]["entities"].as_array().unwrap().len(), 3, "the environment and both arms");
    page.send(&json!({"op": "reconfigure", "request": 1, "session": hex(bob), "set": ["law.assist=false"]}));
    let r = page.next_op(&["refused"], Duration::from_secs(5)).unwrap();
    assert_eq!(
        (r["request"].clone(), r["reason"].clone()),
        (json!(1), json!("credential \"ann\" (operator) may reconfigure only its own sessions"))
    );
    page.send(&json!({"op": "reconfigure", "request": 2, "session": hex(ann), "set": ["law.kind=mif"]}));
    let r = page.next_op(&["refused"], Duration::from_secs(5)).unwrap();
    assert!(r["reason"].as_str().unwrap().starts_with("law.kind: only law settings"), "{r}");
    // Past the size cap (64 KiB): the connection is closed, the server carries on.
    let _ = page.ws.send(tungstenite::Message::Text("x".repeat(70_000).into()));
    let closed = (0..100).any(|_| match page.ws.read() {
        Err(tungstenite::Error::Io(e))
            if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) =>
        {
            false
        }
        Err(_) | Ok(tungstenite::Message::Close(_)) => true,
        Ok(_) => false,
    });
    assert!(closed, "a message past the cap closes the connection");
    let mut again = PageClient::connect(addr);
    again.send(&json!({"op": "login", "id": "bob", "secret": "bob-secret-1"}));
    assert_eq!(again.next_op(&["welcome"], Duration::from_secs(5)).expect("another page logs in")["role"], "operator");

    for m in [ann_master, bob_master] {
        let r = m.join().unwrap();
        assert_eq!(r.refused, 0, "the sessions ran to their end, nothing of theirs refused");
    }
    let counters = srv.web_counters.clone().unwrap();
    let auth = srv.auth_counters();
    srv.stop();
    assert_eq!(
        counters.bad_input.load(Relaxed),
        2 + 3,
        "junk and binary; POST, /ws without its upgrade, a foreign origin"
    );
    assert!(counters.refused.load(Relaxed) >= 1, "the head that never ended");
    assert_eq!((auth.failed, auth.forbidden), (2, 1), "two failed logins; one forbidden reconfiguration");
}

/// With a certificate, the page is served over HTTPS and its socket over WSS with the control
/// channel's identity: Chromium (told to accept the self-signed certificate, as a user who
/// pinned it would) logs in and lists the session; plain HTTP on the same port gets nothing.
#[test]
fn with_a_certificate_the_page_and_its_socket_are_served_over_tls() {
    use std::io::{Read, Write};
    let _rt = support::real_time();
    let dir = support::scratch("web-tls");
    let (cert, key) = teleop_server::serve::tls::self_signed(&["127.0.0.1".into()]).expect("a certificate");
    let pinned = teleop_client::ClientTls::pinned(cert.as_bytes(), "127.0.0.1").expect("the certificate pinned");
    let srv = Server::start(ServerConfig {
        tls: Some(teleop_server::serve::TlsIdentity { cert_pem: cert.into_bytes(), key_pem: key.into_bytes() }),
        ..config(None)
    })
    .expect("server starts");
    let addr = srv.http_addr.unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let ann_master = master(teleop_client::Endpoint::tls(srv.control_addr, pinned), "ann", "ann-secret-1", 6.0, tx);
    let (_, ann) = rx.recv_timeout(Duration::from_secs(10)).unwrap();

    let mut plain = std::net::TcpStream::connect(addr).unwrap();
    plain.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    plain.write_all(b"GET / HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
    let mut got = Vec::new();
    let _ = plain.read_to_end(&mut got);
    assert!(!got.starts_with(b"HTTP/1.1 200"), "plain HTTP is not served on a TLS port");

    let mut b = Browser::launch_with(dir.join("chromium"), 1024, 768, &["--ignore-certificate-errors"]);
    log_in(&mut b, &format!("https://{addr}/"), "coach", "coach-secret", 1);
    assert_eq!(b.eval("location.protocol"), "https:");
    let listed = b.eval("document.querySelector('#sessions tr').dataset.session");
    assert_eq!(listed, hex(ann));
    watch(&mut b, &hex(ann));
    drop(b);
    ann_master.join().unwrap();
    srv.stop();
}

/// A slave-side task is drawn too: a grasp task (Chapter 2) served and started by its
/// supervisor shows in the list as a task, its view draws the arm and the object and names the
/// task's figures (‖β‖ among them), and the drawing moves as the arm closes on the object.
#[test]
fn a_task_session_is_drawn_with_its_figures() {
    let _rt = support::real_time();
    let dir = support::scratch("web-task");
    let srv = Server::start(config(None)).expect("server starts");
    let url = format!("http://{}/", srv.http_addr.unwrap());
    let addr = srv.control_addr;
    let (tx, rx) = std::sync::mpsc::channel();
    let supervisor = std::thread::spawn(move || {
        let req = ScenarioRequest::Builtin { name: "grasp".into() };
        let mut sup = teleop_client::Supervisor::join(addr, "ann", b"ann-secret-1", req).expect("join the task");
        tx.send(sup.session).unwrap();
        sup.start().expect("start");
        sup.receive_until(std::time::Instant::now() + Duration::from_secs(12), |_, _| {}).expect("the task's samples");
        sup.finish().expect("leave");
    });
    let task = rx.recv_timeout(Duration::from_secs(10)).expect("the task joined");
    let mut b = Browser::launch(dir.join("chromium"), 1280, 900);
    log_in(&mut b, &url, "coach", "coach-secret", 1);
    let row = b.eval("[...document.querySelector('#sessions tr').cells].slice(0, 4).map(c => c.textContent)");
    assert_eq!(row, json!([hex(task), "ann", "task", "task"]));
    watch(&mut b, &hex(task));
    let figures = b.wait_for("document.getElementById('task-figures').textContent", Duration::from_secs(10));
    assert!(figures.as_str().unwrap().contains("‖β‖"), "{figures}");
    assert_eq!(b.eval("document.getElementById('charts').hidden"), true, "no teleoperation charts for a task");
    let canvas = b.rect("#plane");
    let first = decode_png(&b.screenshot(Some(canvas)));
    std::thread::sleep(Duration::from_secs(1));
    let second = decode_png(&b.screenshot(Some(canvas)));
    let moved = changed(&first, &second).len();
    println!("{moved} pixels of the task's drawing changed in a second");
    assert!(moved > 50, "the arm moved on the page ({moved} pixels changed)");
    keep(&b.screenshot(None), "web-task.png");
    drop(b);
    supervisor.join().expect("the supervisor");
    srv.stop();
}
