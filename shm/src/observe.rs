//! Local observers: every tick of a session on a publish–subscribe service, with an event so
//! that an observer can block until ticks arrive. Published by the sender thread, never the
//! servo thread; a slow observer loses its oldest ticks (the queue overflows safely) and never
//! blocks the publisher.

use super::Ipc;
use super::{Result, ShmError};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::time::Duration;
use teleop_protocol::shm::SessionTickMsg;

/// Ticks an observer may fall behind before it loses the oldest (one second at 1 kHz).
const OBSERVER_QUEUE: usize = 1024;

fn names(session: u64) -> Result<(ServiceName, ServiceName)> {
    let ticks = format!("teleop/session/{session:016x}/ticks");
    let event = format!("teleop/session/{session:016x}/tick-event");
    Ok((
        ServiceName::new(&ticks).map_err(|e| ShmError::new(format!("service name {ticks:?}"), e))?,
        ServiceName::new(&event).map_err(|e| ShmError::new(format!("service name {event:?}"), e))?,
    ))
}

type Ticks = iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, SessionTickMsg, ()>;

fn services(
    node: &Node<Ipc>,
    session: u64,
) -> Result<(Ticks, iceoryx2::service::port_factory::event::PortFactory<Ipc>)> {
    let (ticks, event) = names(session)?;
    let t = node
        .service_builder(&ticks)
        .publish_subscribe::<SessionTickMsg>()
        .enable_safe_overflow(true)
        .subscriber_max_buffer_size(OBSERVER_QUEUE)
        .max_subscribers(8)
        .history_size(0)
        .open_or_create()
        .map_err(|e| ShmError::new(format!("cannot open the tick service of session {session:016x}"), e))?;
    let e = node
        .service_builder(&event)
        .event()
        .open_or_create()
        .map_err(|e| ShmError::new(format!("cannot open the tick event of session {session:016x}"), e))?;
    Ok((t, e))
}

/// The sender thread's side: one per session.
pub struct TickPublisher {
    publisher: Publisher<Ipc, SessionTickMsg, ()>,
    notifier: Notifier<Ipc>,
    /// Ticks that could not be published (shared memory exhausted).
    pub failed: u64,
    pending: bool,
}

impl TickPublisher {
    pub fn new(node: &Node<Ipc>, session: u64) -> Result<Self> {
        let (t, e) = services(node, session)?;
        let publisher = t.publisher_builder().create().map_err(|e| ShmError::new("cannot publish ticks", e))?;
        let notifier = e.notifier_builder().create().map_err(|e| ShmError::new("cannot notify observers", e))?;
        Ok(Self { publisher, notifier, failed: 0, pending: false })
    }

    /// Publishes one tick (observers are woken by [`notify`](Self::notify)).
    pub fn send(&mut self, tick: SessionTickMsg) {
        if self.publisher.send_copy(tick).is_err() {
            self.failed += 1;
        }
        self.pending = true;
    }

    /// Wakes the observers if ticks were published since the last call.
    pub fn notify(&mut self) {
        if std::mem::take(&mut self.pending) {
            let _ = self.notifier.notify();
        }
    }
}

/// A local observer of one session's ticks.
pub struct TickObserver {
    subscriber: Subscriber<Ipc, SessionTickMsg, ()>,
    listener: Listener<Ipc>,
    /// Ticks refused by validation.
    pub invalid: u64,
}

impl TickObserver {
    pub fn open(node: &Node<Ipc>, session: u64) -> Result<Self> {
        let (t, e) = services(node, session)?;
        let subscriber = t
            .subscriber_builder()
            .buffer_size(OBSERVER_QUEUE)
            .create()
            .map_err(|e| ShmError::new("cannot subscribe to the ticks", e))?;
        let listener = e.listener_builder().create().map_err(|e| ShmError::new("cannot listen for ticks", e))?;
        Ok(Self { subscriber, listener, invalid: 0 })
    }

    /// Waits up to `timeout` for ticks, then hands every valid one waiting to `f`; returns how
    /// many it handed.
    pub fn wait(&mut self, timeout: Duration, mut f: impl FnMut(&SessionTickMsg)) -> Result<usize> {
        self.listener.timed_wait(|_| {}, timeout).map_err(|e| ShmError::new("waiting for ticks", e))?;
        let mut n = 0;
        while let Some(s) = self.subscriber.receive().map_err(|e| ShmError::new("receiving ticks", e))? {
            if s.payload().validate().is_ok() {
                f(s.payload());
                n += 1;
            } else {
                self.invalid += 1;
            }
        }
        Ok(n)
    }
}
