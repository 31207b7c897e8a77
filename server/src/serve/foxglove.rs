//! Foxglove live (`serve --foxglove HOST:PORT`): the Foxglove WebSocket protocol
//! (`foxglove.websocket.v1`) on a thread of its own, so that Foxglove's app connected to
//! `ws://HOST:PORT` shows every teleoperation session in its 3D and plot panels, drawn by the
//! code that draws the recordings' scene ([`crate::scene`]).
//!
//! Per session three channels: `/session_<id>/scene` (`foxglove.SceneUpdate`),
//! `/session_<id>/tf` (`foxglove.FrameTransforms`) and `/session_<id>/tick` (the tick's
//! coordination signals for plots, [`crate::scene::LiveTick`]), all JSON with JSON Schemas.
//!
//! The send thread offers each session's ticks at [`super::live::HZ`] to a bounded queue
//! ([`super::live::Feed`]: never blocking, a full queue drops the frame and counts it); nothing
//! of this reaches the servo thread. This thread advertises a session's channels at its first frame and withdraws
//! them [`GONE_AFTER`] its last. A viewer that reads too slowly loses frames (counted), never
//! the others' or the session's; bytes that are not the protocol get a status message, never a
//! panic; handshakes are non-blocking, so a connection that never finishes one stalls nobody
//! (it is dropped after a second). The protocol has no authentication, so the view binds loopback only (see
//! [`crate::serve::ServerConfig::validate`]); reach it from elsewhere through a tunnel.

use super::live::{Frame, Frames, Live, ViewCounters};
use super::servo::Shared;
use crate::scene::{LiveTick, SCENE_SCHEMA, SCENE_SCHEMA_NAME, TF_SCHEMA, TF_SCHEMA_NAME, TICK_SCHEMA};
use std::collections::{BTreeMap, HashMap};
use std::net::{TcpListener, TcpStream};
use std::sync::atomic::Ordering;
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tungstenite::handshake::server::{Callback, ErrorResponse, Request, Response, ServerHandshake};
use tungstenite::handshake::{HandshakeError, MidHandshake};
use tungstenite::protocol::WebSocketConfig;
use tungstenite::{Message, WebSocket};

/// The protocol's subprotocol name; a client that does not offer it is refused.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";
/// A session's channels are withdrawn this long after its last frame.
pub const GONE_AFTER: Duration = Duration::from_secs(2);
/// Viewers at most; one more is refused at its handshake.
pub const MAX_VIEWERS: usize = 16;
/// Bytes a viewer may leave unread before its frames are dropped.
const MAX_UNSENT: usize = 4 << 20;
/// How long a new connection may take to finish its WebSocket handshake.
const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(1);

/// A handshake waiting for the rest of its request (non-blocking: a connection that never sends
/// it stalls nobody), with its deadline.
type Pending = (MidHandshake<ServerHandshake<TcpStream, ChooseSubprotocol>>, Instant);

/// Starts the view's thread on `listener`, serving `frames`; it runs until the server stops.
pub fn spawn(
    listener: TcpListener,
    frames: Frames,
    shared: Arc<Shared>,
) -> std::io::Result<(Arc<ViewCounters>, std::thread::JoinHandle<()>)> {
    listener.set_nonblocking(true)?;
    let counters = frames.counters;
    let view = View {
        listener,
        rx: frames.rx,
        stop: shared,
        counters: counters.clone(),
        viewers: Vec::new(),
        handshakes: Vec::new(),
        sessions: BTreeMap::new(),
        next_channel: 1,
        payloads: Default::default(),
    };
    let thread = std::thread::Builder::new().name("teleop-foxglove".into()).spawn(move || view.run())?;
    Ok((counters, thread))
}

/// One session's channels.
struct Channels {
    /// Its scene's; the frames' and the tick's are the next two.
    first: u32,
    last_frame: Instant,
}

impl Channels {
    fn advertised(&self, session: u64) -> [serde_json::Value; 3] {
        let topic = |what: &str| format!("/session_{session:016x}/{what}");
        let channel = |id: u32, what: &str, name: &str, schema: &str| {
            serde_json::json!({
                "id": id, "topic": topic(what), "encoding": "json",
                "schemaName": name, "schema": schema, "schemaEncoding": "jsonschema",
            })
        };
        [
            channel(self.first, "scene", SCENE_SCHEMA_NAME, SCENE_SCHEMA),
            channel(self.first + 1, "tf", TF_SCHEMA_NAME, TF_SCHEMA),
            channel(self.first + 2, "tick", "teleop.LiveTick", TICK_SCHEMA),
        ]
    }
}

struct Viewer {
    ws: WebSocket<TcpStream>,
    /// Channel id → the viewer's subscription id.
    subscribed: HashMap<u32, u32>,
}

struct View {
    listener: TcpListener,
    rx: Receiver<Live>,
    stop: Arc<Shared>,
    counters: Arc<ViewCounters>,
    viewers: Vec<Viewer>,
    handshakes: Vec<Pending>,
    sessions: BTreeMap<u64, Channels>,
    next_channel: u32,
    /// The scene's, the frames' and the tick's payloads of the frame being published.
    payloads: [Vec<u8>; 3],
}

impl View {
    fn run(mut self) {
        while !self.stop.stop.load(Ordering::Relaxed) {
            self.accept();
            match self.rx.recv_timeout(Duration::from_millis(10)) {
                Ok(Live::Frame(frame)) => self.publish(frame),
                Ok(Live::Event { .. } | Live::Task(_)) | Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => break,
            }
            while let Ok(live) = self.rx.try_recv() {
                if let Live::Frame(frame) = live {
                    self.publish(frame);
                }
            }
            self.read();
            self.withdraw_gone();
            for v in &mut self.viewers {
                let _ = v.ws.flush();
            }
        }
        for mut v in self.viewers.drain(..) {
            let _ = v.ws.close(None);
            let _ = v.ws.flush();
        }
    }

    /// Takes new connections and moves every pending handshake on; a connection becomes a
    /// viewer once its handshake is done, and is told the server and the channels.
    fn accept(&mut self) {
        while let Ok((stream, _)) = self.listener.accept() {
            if self.viewers.len() + self.handshakes.len() >= MAX_VIEWERS {
                self.counters.refused.fetch_add(1, Ordering::Relaxed);
                continue;
            }
            let config = WebSocketConfig::default().max_write_buffer_size(MAX_UNSENT).max_message_size(Some(64 << 10));
            if stream.set_nonblocking(true).is_err() {
                self.counters.refused.fetch_add(1, Ordering::Relaxed);
                continue;
            }
            let started = tungstenite::accept_hdr_with_config(stream, ChooseSubprotocol, Some(config));
            self.progress(started, Instant::now() + HANDSHAKE_TIMEOUT);
        }
        for (mid, deadline) in std::mem::take(&mut self.handshakes) {
            if Instant::now() > deadline {
                self.counters.refused.fetch_add(1, Ordering::Relaxed);
                continue;
            }
            self.progress(mid.handshake(), deadline);
        }
    }

    /// A handshake's next step: done (a viewer), waiting for bytes, or failed.
    fn progress(
        &mut self,
        step: Result<WebSocket<TcpStream>, HandshakeError<ServerHandshake<TcpStream, ChooseSubprotocol>>>,
        deadline: Instant,
    ) {
        match step {
            Ok(mut ws) => {
                let info = serde_json::json!({
                    "op": "serverInfo", "name": "teleop-server", "capabilities": [],
                    "metadata": {"version": env!("CARGO_PKG_VERSION")},
                });
                let channels: Vec<serde_json::Value> =
                    self.sessions.iter().flat_map(|(id, c)| c.advertised(*id)).collect();
                let advertise = serde_json::json!({"op": "advertise", "channels": channels});
                if send_text(&mut ws, &info).and_then(|()| send_text(&mut ws, &advertise)).is_ok() {
                    self.viewers.push(Viewer { ws, subscribed: HashMap::new() });
                    self.counters.viewers.fetch_add(1, Ordering::Relaxed);
                }
            }
            Err(HandshakeError::Interrupted(mid)) => self.handshakes.push((mid, deadline)),
            Err(HandshakeError::Failure(_)) => {
                self.counters.refused.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// Sends a frame to its subscribers, advertising its session's channels first if new.
    fn publish(&mut self, f: Frame) {
        if !self.sessions.contains_key(&f.session) {
            let c = Channels { first: self.next_channel, last_frame: Instant::now() };
            self.next_channel += 3;
            let advertise = serde_json::json!({"op": "advertise", "channels": c.advertised(f.session)});
            self.viewers.retain_mut(|v| send_text(&mut v.ws, &advertise).is_ok());
            self.sessions.insert(f.session, c);
        }
        let c = self.sessions.get_mut(&f.session).expect("inserted above");
        c.last_frame = Instant::now();
        let first = c.first;
        // Each payload drawn only when somebody looks at its channel: 64 sessions' scenes are
        // megabytes of JSON a second, and a plot panel wants the tick alone.
        let wanted: [bool; 3] =
            std::array::from_fn(|i| self.viewers.iter().any(|v| v.subscribed.contains_key(&(first + i as u32))));
        if !wanted.contains(&true) {
            return;
        }
        let [scene, frames, tick] = &mut self.payloads;
        if wanted[0] {
            f.scene.encode(&f.tick, f.log_ns, scene);
        }
        if wanted[1] {
            f.scene.encode_frames(f.log_ns, frames);
        }
        if wanted[2] {
            tick.clear();
            serde_json::to_writer(&mut *tick, &LiveTick::of(&f.tick, f.log_ns)).expect("a tick serializes to memory");
        }
        // A channel nobody wants is in nobody's subscriptions: its stale buffer is never sent.
        let payloads = [(first, &*scene), (first + 1, &*frames), (first + 2, &*tick)];
        let counters = &self.counters;
        self.viewers.retain_mut(|v| {
            for (channel, payload) in payloads {
                let Some(&sub) = v.subscribed.get(&channel) else { continue };
                // Message Data: opcode 1, the subscription, the time (ns), the payload.
                let mut data = Vec::with_capacity(13 + payload.len());
                data.push(0x01);
                data.extend_from_slice(&sub.to_le_bytes());
                data.extend_from_slice(&f.log_ns.to_le_bytes());
                data.extend_from_slice(payload);
                match v.ws.write(Message::Binary(data.into())) {
                    Ok(()) => {}
                    // Queued: the socket takes it later.
                    Err(tungstenite::Error::Io(e)) if e.kind() == std::io::ErrorKind::WouldBlock => {}
                    Err(tungstenite::Error::WriteBufferFull(_)) => {
                        counters.unsent.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(_) => return false,
                }
            }
            true
        });
    }

    /// Reads what each viewer sent: subscriptions, unsubscriptions, the close.
    fn read(&mut self) {
        let known: Vec<u32> = self.sessions.values().flat_map(|c| [c.first, c.first + 1, c.first + 2]).collect();
        let counters = &self.counters;
        self.viewers.retain_mut(|v| loop {
            match v.ws.read() {
                Ok(Message::Text(text)) => {
                    if let Err(why) = request(&mut v.subscribed, text.as_str(), &known) {
                        counters.bad_input.fetch_add(1, Ordering::Relaxed);
                        let status = serde_json::json!({"op": "status", "level": 2, "message": why});
                        if send_text(&mut v.ws, &status).is_err() {
                            break false;
                        }
                    }
                }
                Ok(Message::Close(_)) => break false,
                Ok(_) => {}
                Err(tungstenite::Error::Io(e)) if e.kind() == std::io::ErrorKind::WouldBlock => break true,
                Err(_) => break false,
            }
        });
    }

    /// Withdraws the channels of sessions that sent nothing for [`GONE_AFTER`].
    fn withdraw_gone(&mut self) {
        let gone: Vec<u64> =
            self.sessions.iter().filter(|(_, c)| c.last_frame.elapsed() > GONE_AFTER).map(|(id, _)| *id).collect();
        for id in gone {
            let c = self.sessions.remove(&id).expect("listed above");
            let ids = [c.first, c.first + 1, c.first + 2];
            let unadvertise = serde_json::json!({"op": "unadvertise", "channelIds": ids});
            self.viewers.retain_mut(|v| {
                v.subscribed.retain(|ch, _| !ids.contains(ch));
                send_text(&mut v.ws, &unadvertise).is_ok()
            });
        }
    }
}

/// A viewer's JSON request applied to its subscriptions (channel → subscription id), or why it
/// is not one this server answers; `known`: the channels advertised.
fn request(subscribed: &mut HashMap<u32, u32>, text: &str, known: &[u32]) -> Result<(), String> {
    #[derive(serde::Deserialize)]
    struct Subscription {
        id: u32,
        #[serde(rename = "channelId")]
        channel_id: u32,
    }
    #[derive(serde::Deserialize)]
    #[serde(tag = "op", rename_all = "camelCase")]
    enum Request {
        Subscribe {
            subscriptions: Vec<Subscription>,
        },
        Unsubscribe {
            #[serde(rename = "subscriptionIds")]
            subscription_ids: Vec<u32>,
        },
    }
    let req: Request = serde_json::from_str(text)
        .map_err(|e| format!("not a request this server answers (subscribe, unsubscribe): {e}"))?;
    match req {
        Request::Subscribe { subscriptions } => {
            let mut unknown = Vec::new();
            for s in subscriptions {
                if !known.contains(&s.channel_id) {
                    unknown.push(s.channel_id);
                } else if subscribed.values().any(|&id| id == s.id) {
                    return Err(format!("subscription id {} is in use", s.id));
                } else {
                    subscribed.insert(s.channel_id, s.id);
                }
            }
            if !unknown.is_empty() {
                return Err(format!("no channel {unknown:?}: subscribe to an advertised channel"));
            }
        }
        Request::Unsubscribe { subscription_ids } => subscribed.retain(|_, id| !subscription_ids.contains(id)),
    }
    Ok(())
}

/// Answers a WebSocket handshake with [`SUBPROTOCOL`], or refuses one that does not offer it.
struct ChooseSubprotocol;

impl Callback for ChooseSubprotocol {
    fn on_request(self, req: &Request, mut resp: Response) -> Result<Response, ErrorResponse> {
        let offered = req
            .headers()
            .get_all("Sec-WebSocket-Protocol")
            .iter()
            .filter_map(|h| h.to_str().ok())
            .flat_map(|h| h.split(','))
            .any(|p| p.trim() == SUBPROTOCOL);
        if !offered {
            let mut refusal = ErrorResponse::new(Some(format!("offer the subprotocol {SUBPROTOCOL}")));
            *refusal.status_mut() = tungstenite::http::StatusCode::BAD_REQUEST;
            return Err(refusal);
        }
        resp.headers_mut().insert("Sec-WebSocket-Protocol", tungstenite::http::HeaderValue::from_static(SUBPROTOCOL));
        Ok(resp)
    }
}

fn send_text(ws: &mut WebSocket<TcpStream>, v: &serde_json::Value) -> Result<(), tungstenite::Error> {
    match ws.write(Message::Text(v.to_string().into())) {
        Err(tungstenite::Error::Io(e)) if e.kind() == std::io::ErrorKind::WouldBlock => Ok(()),
        other => other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Subscriptions to advertised channels are kept, an unknown channel or a reused id is
    /// refused with the reason (the others of the same request still taken), unsubscribing
    /// drops them, and what is not a request is refused whatever its bytes.
    #[test]
    fn requests_change_the_subscriptions_or_say_why_not() {
        let known = [1, 2, 3];
        let mut subs = HashMap::new();
        let sub = r#"{"op":"subscribe","subscriptions":[{"id":10,"channelId":1},{"id":11,"channelId":3}]}"#;
        request(&mut subs, sub, &known).unwrap();
        assert_eq!(subs, HashMap::from([(1, 10), (3, 11)]));
        let unknown = r#"{"op":"subscribe","subscriptions":[{"id":12,"channelId":2},{"id":13,"channelId":99}]}"#;
        let why = request(&mut subs, unknown, &known).unwrap_err();
        assert!(why.contains("no channel [99]"), "{why}");
        assert_eq!(subs.get(&2), Some(&12), "the known channel of the same request is taken");
        let reused = r#"{"op":"subscribe","subscriptions":[{"id":10,"channelId":2}]}"#;
        assert!(request(&mut subs, reused, &known).unwrap_err().contains("in use"));
        request(&mut subs, r#"{"op":"unsubscribe","subscriptionIds":[10,12]}"#, &known).unwrap();
        assert_eq!(subs, HashMap::from([(3, 11)]));
        for bad in ["", "null", "{}", r#"{"op":"getParameters"}"#, r#"{"op":"subscribe"}"#, "\u{0}\u{ff}"] {
            let why = request(&mut subs, bad, &known).unwrap_err();
            assert!(why.contains("not a request"), "{bad:?}: {why}");
        }
        assert_eq!(subs, HashMap::from([(3, 11)]), "refusals change nothing");
    }
}
