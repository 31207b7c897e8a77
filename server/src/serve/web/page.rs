//! One page's conversation over its WebSocket (JSON text messages both ways; PROTOCOL.md,
//! "The web view"): a login with the credential's secret first, then the session list twice a
//! second, the frames and events of the sessions it watches, and reconfigurations for the
//! credentials allowed them, through the control channel's path ([`teleop_core::control`]).

use super::super::live::ViewCounters;
use super::super::server::State;
use super::hub::{session_hex, Hub};
use serde::Deserialize;
use std::io::{Read, Write};
use std::net::IpAddr;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};
use teleop_core::credential::Role;
use tungstenite::{Message, WebSocket};

/// How often the session list is sent.
const LIST_EVERY: Duration = Duration::from_millis(500);
/// Sessions a page may watch at once (the classroom view).
pub const MAX_WATCHED: usize = 16;
/// Settings in one reconfiguration at most.
const MAX_SETTINGS: usize = 16;
/// A connection that has not logged in this long after it opened is closed: idle sockets do
/// not hold the connection slots.
const LOGIN_WITHIN: Duration = Duration::from_secs(10);
/// Bytes a page may leave unread before its messages are dropped (counted as unsent).
pub const MAX_UNSENT: usize = 1 << 20;
/// Messages handed to a page's socket per turn of its loop: a page falling behind still has
/// its requests read and the server's stop seen.
const DRAIN: usize = 64;
/// Logins whose Argon2id may run at once, all pages together (each takes the KDF's memory).
const MAX_CHECKING: usize = 4;
static CHECKING: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// What a page may send.
#[derive(Debug, PartialEq, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case", deny_unknown_fields)]
pub enum PageMsg {
    /// The credential's id and secret: the first message, once.
    Login { id: String, secret: String },
    /// The sessions (16 hex digits each) to get frames and events of, replacing the last.
    Watch { sessions: Vec<String> },
    /// `set` (`law.KEY=VALUE`, as `teleop-client reconfigure` takes them) for `session`; the
    /// answer names `request`.
    Reconfigure { request: u64, session: String, set: Vec<String> },
}

/// A page's message parsed, or what to tell it.
pub fn parse(text: &str) -> Result<PageMsg, String> {
    let msg: PageMsg = serde_json::from_str(text).map_err(|e| format!("not a message of this page: {e}"))?;
    match &msg {
        PageMsg::Watch { sessions } if sessions.len() > MAX_WATCHED => {
            Err(format!("watch at most {MAX_WATCHED} sessions at once"))
        }
        PageMsg::Reconfigure { set, .. } if set.is_empty() || set.len() > MAX_SETTINGS => {
            Err(format!("a reconfiguration has 1 to {MAX_SETTINGS} settings"))
        }
        _ => Ok(msg),
    }
}

/// A session id from the page's 16 hex digits.
pub fn parse_session(s: &str) -> Result<u64, String> {
    if s.len() != 16 || !s.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(format!("session {s:?}: 16 hex digits"));
    }
    u64::from_str_radix(s, 16).map_err(|_| format!("session {s:?}: 16 hex digits"))
}

/// The credential a page logged in with.
struct Login {
    id: String,
    role: Role,
}

/// Talks with one page until it leaves, the connection fails or the server stops.
pub(super) fn converse<S: Read + Write>(
    st: &Arc<State>,
    hub: &Hub,
    counters: &ViewCounters,
    mut ws: WebSocket<S>,
    peer: IpAddr,
) {
    let (page, queue) = hub.join();
    let mut login: Option<Login> = None;
    let mut visible: Vec<u64> = Vec::new();
    let mut last_list = Instant::now() - LIST_EVERY;
    let hello = serde_json::json!({
        "op": "hello", "server": "teleop-server", "version": env!("CARGO_PKG_VERSION"),
        "rate_hz": st.config.rate_hz, "protocol": 1,
    });
    let opened = Instant::now();
    let mut ok = send(&mut ws, &hello.to_string(), counters);
    while ok && !st.shared.stop.load(Ordering::Relaxed) {
        if login.is_none() && opened.elapsed() > LOGIN_WITHIN {
            let _ = send(&mut ws, &refused("no login within 10 s: closed", Some("login")), counters);
            break;
        }
        match ws.read() {
            Ok(Message::Text(text)) => {
                let was_in = login.is_some();
                let reply = match parse(text.as_str()) {
                    Err(why) => {
                        counters.bad_input.fetch_add(1, Ordering::Relaxed);
                        Some(refused(&why, None))
                    }
                    Ok(msg) => answer(st, hub, page, peer, &mut login, &visible, msg),
                };
                if let Some(r) = reply {
                    ok = send(&mut ws, &r, counters);
                }
                if !was_in && login.is_some() {
                    last_list = Instant::now() - LIST_EVERY; // logged in: the list at once
                }
            }
            Ok(Message::Close(_)) => break,
            Ok(Message::Binary(_)) => {
                counters.bad_input.fetch_add(1, Ordering::Relaxed);
                ok = send(&mut ws, &refused("this page's messages are JSON text", None), counters);
            }
            Ok(_) => {}
            Err(tungstenite::Error::Io(e))
                if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
            Err(_) => break,
        }
        if let Some(l) = &login {
            if last_list.elapsed() >= LIST_EVERY {
                last_list = Instant::now();
                let (list, ids) = sessions(st, l);
                // What a later watch may name (a session gone sends no more frames).
                visible = ids;
                ok = ok && send(&mut ws, &list, counters);
            }
        }
        for msg in queue.try_iter().take(DRAIN) {
            ok = ok && send(&mut ws, &msg, counters);
        }
        ok = ok && ws.flush().is_ok();
    }
    hub.leave(page);
    let _ = ws.close(None);
    let _ = ws.flush();
}

/// What a well-formed message gets: a reply, or nothing (a watch).
fn answer(
    st: &Arc<State>,
    hub: &Hub,
    page: u64,
    peer: IpAddr,
    login: &mut Option<Login>,
    visible: &[u64],
    msg: PageMsg,
) -> Option<String> {
    match (msg, &*login) {
        (PageMsg::Login { id, secret }, None) => Some(match log_in(st, peer, &id, secret.as_bytes()) {
            Ok(role) => {
                let reply = serde_json::json!({"op": "welcome", "id": id, "role": role.name()}).to_string();
                *login = Some(Login { id, role });
                reply
            }
            Err(why) => refused(&why, Some("login")),
        }),
        (PageMsg::Login { .. }, Some(_)) => Some(refused("already logged in: one login per connection", Some("login"))),
        (_, None) => Some(refused("log in first", Some("login"))),
        (PageMsg::Watch { sessions }, Some(_)) => {
            let ids: Result<Vec<u64>, String> = sessions.iter().map(|s| parse_session(s)).collect();
            match ids {
                Err(why) => Some(refused(&why, Some("watch"))),
                Ok(ids) => {
                    let (shown, hidden): (Vec<u64>, Vec<u64>) = ids.into_iter().partition(|s| visible.contains(s));
                    hub.watch(page, shown);
                    (!hidden.is_empty()).then(|| {
                        let hidden: Vec<String> = hidden.into_iter().map(session_hex).collect();
                        refused(&format!("no session {hidden:?} this credential may watch"), Some("watch"))
                    })
                }
            }
        }
        (PageMsg::Reconfigure { request, session, set }, Some(l)) => {
            let result = parse_session(&session).and_then(|s| {
                let ticket = st.next_request.fetch_add(1, Ordering::Relaxed);
                let out = st.with_plane(|p| p.reconfigure_as(ticket, s, &set, &l.id, l.role));
                out.answer(ticket).unwrap_or_else(|| Err("the request was not answered".into()))
            });
            Some(match result {
                Ok(tick) => serde_json::json!({
                    "op": "reconfigured", "request": request, "session": session, "tick": tick, "set": set,
                })
                .to_string(),
                Err(why) => {
                    serde_json::json!({"op": "refused", "request": request, "reason": why, "of": "reconfigure"})
                        .to_string()
                }
            })
        }
    }
}

/// Checks a login: the verifier under the control channel's back-off, the Argon2id off the
/// plane's lock, the outcome counted.
fn log_in(st: &State, peer: IpAddr, id: &str, secret: &[u8]) -> Result<Role, String> {
    if CHECKING.fetch_add(1, Ordering::AcqRel) >= MAX_CHECKING {
        CHECKING.fetch_sub(1, Ordering::AcqRel);
        return Err("the server is checking other logins: try again in a second".into());
    }
    let verifier = st.plane().login_verifier(peer, id, st.clock_ns());
    let accepted = verifier.as_ref().is_ok_and(|v| v.accepts_secret(secret));
    CHECKING.fetch_sub(1, Ordering::AcqRel);
    verifier?;
    let outcome = st.plane().login_checked(peer, id, accepted, st.clock_ns());
    match &outcome {
        Ok(role) => tracing::info!(credential = %id, %peer, role = role.name(), "web view: logged in"),
        Err(why) => tracing::warn!(credential = %id, %peer, "web view: login refused: {why}"),
    }
    outcome
}

/// The `sessions` message for a login, and the ids it lists.
fn sessions(st: &State, l: &Login) -> (String, Vec<u64>) {
    let (mut infos, may): (Vec<_>, Vec<bool>) = {
        let p = st.plane();
        let infos = p.list_for(&l.id, l.role);
        let may = infos.iter().map(|i| p.may_reconfigure_as(&l.id, l.role, i.session)).collect();
        (infos, may)
    };
    super::super::effects::add_live_figures(st, &mut infos);
    let ids = infos.iter().map(|i| i.session).collect();
    let list: Vec<serde_json::Value> = infos
        .iter()
        .zip(may)
        .map(|(i, may)| {
            let mut v = serde_json::to_value(i).expect("a session serializes");
            v["session"] = session_hex(i.session).into();
            v["may_reconfigure"] = may.into();
            v
        })
        .collect();
    (serde_json::json!({"op": "sessions", "sessions": list}).to_string(), ids)
}

fn refused(why: &str, of: Option<&str>) -> String {
    serde_json::json!({"op": "refused", "reason": why, "of": of}).to_string()
}

/// Sends a text message; false once the connection is lost. A page [`MAX_UNSENT`] behind
/// loses the message (counted); a write that made no progress for the write timeout means the
/// page is gone.
fn send<S: Read + Write>(ws: &mut WebSocket<S>, text: &str, counters: &ViewCounters) -> bool {
    match ws.write(Message::Text(text.into())) {
        Ok(()) => true,
        Err(tungstenite::Error::WriteBufferFull(_)) => {
            counters.unsent.fetch_add(1, Ordering::Relaxed);
            true
        }
        Err(_) => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pages_messages_are_parsed_or_refused_with_the_reason() {
        assert_eq!(
            parse(r#"{"op":"login","id":"coach","secret":"s"}"#),
            Ok(PageMsg::Login { id: "coach".into(), secret: "s".into() })
        );
        assert_eq!(
            parse(r#"{"op":"reconfigure","request":3,"session":"00000000000000ff","set":["law.assist=false"]}"#),
            Ok(PageMsg::Reconfigure {
                request: 3,
                session: "00000000000000ff".into(),
                set: vec!["law.assist=false".into()]
            })
        );
        let many: Vec<String> = (0..17).map(|i| format!("\"{i:016x}\"")).collect();
        assert!(parse(&format!(r#"{{"op":"watch","sessions":[{}]}}"#, many.join(",")))
            .unwrap_err()
            .contains("at most 16"));
        assert!(parse(r#"{"op":"reconfigure","request":1,"session":"00","set":[]}"#).unwrap_err().contains("1 to 16"));
        for bad in [
            "",
            "{}",
            "[]",
            r#"{"op":"login"}"#,
            r#"{"op":"shutdown"}"#,
            r#"{"op":"login","id":"a","secret":"b","role":"trainer"}"#,
        ] {
            assert!(parse(bad).unwrap_err().starts_with("not a message"), "{bad:?}");
        }
        assert_eq!(parse_session("00000000000000ff"), Ok(255));
        for bad in ["ff", "00000000000000fg", "-000000000000001", "+00000000000000f", "0000000000000000ff"] {
            assert!(parse_session(bad).is_err(), "{bad}");
        }
    }

    proptest::proptest! {
        /// Whatever text a page sends, it is a message or a reason, never a panic.
        #[test]
        fn any_text_is_parsed_or_refused_without_a_panic(text in ".{0,300}", hex in "[0-9a-fA-F+-]{0,20}") {
            let _ = parse(&text);
            let _ = parse(&format!(r#"{{"op":"watch","sessions":["{hex}"]}}"#));
            let _ = parse_session(&hex);
        }
    }
}
