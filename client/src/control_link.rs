//! The client's end of the control channel: JSON lines over TCP, or TLS over TCP. Replies to requests and the
//! session's events share the stream; events are set aside for [`ControlLink::events`] while a
//! request waits for its reply.

use crate::endpoint::ControlStream;
use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Write};
use std::time::{Duration, Instant};
use teleop_protocol::control::{self, ClientMsg, ServerMsg};

/// A session event as the server reported it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Event {
    pub what: String,
    pub tick: u64,
    pub detail: String,
}

pub struct ControlLink {
    /// Reads through the buffer; writes go past it to the stream.
    reader: BufReader<ControlStream>,
    /// A line read in part before a timeout.
    partial: Vec<u8>,
    events: VecDeque<Event>,
    closed: bool,
}

fn invalid(e: impl ToString) -> std::io::Error {
    std::io::Error::new(std::io::ErrorKind::InvalidData, e.to_string())
}

impl ControlLink {
    pub fn new(stream: ControlStream) -> std::io::Result<Self> {
        Ok(Self { reader: BufReader::new(stream), partial: Vec::new(), events: VecDeque::new(), closed: false })
    }

    pub fn send(&mut self, msg: &ClientMsg) -> std::io::Result<()> {
        let w = self.reader.get_mut();
        w.write_all(control::to_line(msg).as_bytes())?;
        w.flush()
    }

    /// One message, waiting at most `timeout`; `None` on timeout or once the server closed.
    fn read_msg(&mut self, timeout: Duration) -> std::io::Result<Option<ServerMsg>> {
        if self.closed {
            return Ok(None);
        }
        self.reader.get_ref().tcp().set_read_timeout(Some(timeout.max(Duration::from_micros(1))))?;
        // Bounded like the server's: a line longer than MAX_LINE is an error, not a heap.
        let room = (control::MAX_LINE + 2).saturating_sub(self.partial.len()) as u64;
        let read = std::io::Read::take(&mut self.reader, room).read_until(b'\n', &mut self.partial);
        if self.partial.len() > control::MAX_LINE && !self.partial.ends_with(b"\n") {
            self.closed = true;
            return Err(invalid(format!("a control line over {} bytes from the server", control::MAX_LINE)));
        }
        match read {
            Ok(0) => {
                self.closed = true;
                Ok(None)
            }
            Ok(_) if !self.partial.ends_with(b"\n") => {
                self.closed = true;
                Ok(None)
            }
            Ok(_) => {
                let line = std::mem::take(&mut self.partial);
                let text = std::str::from_utf8(&line).map_err(invalid)?;
                control::parse_server(text.trim_end()).map(Some).map_err(invalid)
            }
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => Ok(None),
            // TLS without its close_notify (the server stopped, or its host went away): as
            // closed as an orderly end, what came before it kept.
            Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => {
                self.closed = true;
                Ok(None)
            }
            Err(e) => {
                // A reset or broken connection is as closed as an orderly end.
                self.closed = true;
                Err(e)
            }
        }
    }

    /// The next message that is not an event (the reply to a request); events that arrive
    /// first are kept for [`events`](Self::events).
    pub fn reply(&mut self, timeout: Duration) -> std::io::Result<ServerMsg> {
        let give_up = Instant::now() + timeout;
        loop {
            let left = give_up.saturating_duration_since(Instant::now());
            match self.read_msg(left)? {
                Some(ServerMsg::Event { what, tick, detail }) => self.events.push_back(Event { what, tick, detail }),
                Some(other) => return Ok(other),
                None if self.closed => {
                    return Err(std::io::Error::new(
                        std::io::ErrorKind::UnexpectedEof,
                        "the server closed the connection",
                    ))
                }
                None if left.is_zero() => {
                    return Err(std::io::Error::new(std::io::ErrorKind::TimedOut, "no reply from the server"))
                }
                None => {}
            }
        }
    }

    /// Events received so far (without waiting), oldest first.
    pub fn events(&mut self) -> std::io::Result<Vec<Event>> {
        while let Some(msg) = self.read_msg(Duration::from_micros(1))? {
            if let ServerMsg::Event { what, tick, detail } = msg {
                self.events.push_back(Event { what, tick, detail });
            }
        }
        Ok(self.events.drain(..).collect())
    }

    /// Waits up to `timeout` for the event named `what`; events before it are dropped.
    pub fn wait_event(&mut self, what: &str, timeout: Duration) -> std::io::Result<Option<Event>> {
        let give_up = Instant::now() + timeout;
        loop {
            while let Some(e) = self.events.pop_front() {
                if e.what == what {
                    return Ok(Some(e));
                }
            }
            let left = give_up.saturating_duration_since(Instant::now());
            if left.is_zero() || self.closed {
                return Ok(None);
            }
            if let Some(ServerMsg::Event { what, tick, detail }) = self.read_msg(left.min(Duration::from_millis(20)))? {
                self.events.push_back(Event { what, tick, detail });
            }
        }
    }

    /// Reads until the server closes the connection (after a `leave`), keeping the events.
    pub fn drain_until_closed(&mut self, timeout: Duration) -> std::io::Result<()> {
        let give_up = Instant::now() + timeout;
        while !self.closed && Instant::now() < give_up {
            if let Some(ServerMsg::Event { what, tick, detail }) = self.read_msg(Duration::from_millis(50))? {
                self.events.push_back(Event { what, tick, detail });
            }
        }
        Ok(())
    }

    /// Whether the server has closed the connection (as far as the reads so far have seen).
    pub fn is_closed(&self) -> bool {
        self.closed
    }

    /// Cuts the connection without a word (a crash or a cut cable).
    pub fn shutdown(&self) -> std::io::Result<()> {
        self.reader.get_ref().tcp().shutdown(std::net::Shutdown::Both)
    }
}
