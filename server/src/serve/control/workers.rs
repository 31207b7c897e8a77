//! The control plane's workers: a fixed few threads that hand each connection's bytes to the
//! plane and carry out what it decides. What it decides may wait (a reconfiguration waits
//! for the servo thread's acknowledgement, an admission opens a recording), so it is not done
//! on the event loop, which would stall every connection meanwhile. A connection always goes
//! to the same worker, so its requests are handled in the order they came.

use super::super::server::State;
use std::net::IpAddr;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc::{channel, Receiver, Sender};
use std::sync::Arc;
use std::thread::JoinHandle;
use teleop_core::control::ConnId;

/// Plaintext bytes of one connection read but not yet handled, above which the event loop
/// stops reading it (TCP's own flow control then holds the peer back) ...
pub const HIGH: usize = 256 * 1024;
/// ... and below which it reads again.
pub const LOW: usize = 64 * 1024;

/// One connection's bytes on their way to the plane.
#[derive(Default)]
pub struct Flow {
    pub inflight: AtomicUsize,
    /// The event loop stopped reading the connection; a worker that brings `inflight` under
    /// [`LOW`] wakes it.
    pub paused: AtomicBool,
}

pub enum Job {
    Open {
        conn: ConnId,
        ip: IpAddr,
    },
    Bytes {
        conn: ConnId,
        bytes: Vec<u8>,
        flow: Arc<Flow>,
    },
    /// The peer sent its last byte: close the connection once what it sent is handled (and
    /// what that answered is written).
    Eof {
        conn: ConnId,
    },
    Closed {
        conn: ConnId,
    },
    /// Ends the sessions past their grace and the connections past their handshake time, and
    /// frees what the servo thread handed back.
    Poll,
}

pub struct Workers {
    queues: Vec<Sender<Job>>,
    threads: Vec<JoinHandle<()>>,
    poll_queued: Arc<AtomicBool>,
}

impl Workers {
    pub fn start(st: &Arc<State>, n: usize, wake: Arc<dyn Fn() + Send + Sync>) -> std::io::Result<Self> {
        let poll_queued = Arc::new(AtomicBool::new(false));
        let (mut queues, mut threads) = (Vec::new(), Vec::new());
        for i in 0..n.max(1) {
            let (tx, rx) = channel();
            let (st, wake, poll_queued) = (st.clone(), wake.clone(), poll_queued.clone());
            threads.push(
                std::thread::Builder::new()
                    .name(format!("teleop-ctl-{i}"))
                    .spawn(move || work(&st, &rx, &*wake, &poll_queued))?,
            );
            queues.push(tx);
        }
        Ok(Self { queues, threads, poll_queued })
    }

    /// Queues a job of `conn`'s, behind its earlier ones.
    pub fn send(&self, conn: ConnId, job: Job) {
        let _ = self.queues[(conn % self.queues.len() as u64) as usize].send(job);
    }

    /// Queues a poll, unless one is waiting already.
    pub fn poll(&self) {
        if !self.poll_queued.swap(true, Ordering::AcqRel) {
            let _ = self.queues[0].send(Job::Poll);
        }
    }

    /// Lets each worker finish what it was given, and waits for them.
    pub fn stop(self) {
        drop(self.queues);
        for t in self.threads {
            let _ = t.join();
        }
    }
}

fn work(st: &State, jobs: &Receiver<Job>, wake: &(dyn Fn() + Send + Sync), poll_queued: &AtomicBool) {
    while let Ok(job) = jobs.recv() {
        // A bug that panics on one job must not take a quarter of the connections (or every
        // poll, on worker 0) with it: the job is lost, the worker goes on.
        let done = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(st, job, wake, poll_queued)));
        if done.is_err() {
            poll_queued.store(false, Ordering::Release);
            tracing::error!("a control worker's job panicked; it goes on with the next");
        }
    }
}

fn run(st: &State, job: Job, wake: &(dyn Fn() + Send + Sync), poll_queued: &AtomicBool) {
    match job {
        Job::Open { conn, ip } => {
            st.with_plane(|p| p.open(conn, ip));
        }
        Job::Bytes { conn, bytes, flow } => {
            // Counted off first, so that a job that panics does not leave its connection
            // paused for ever.
            let left = flow.inflight.fetch_sub(bytes.len(), Ordering::AcqRel) - bytes.len();
            let now = st.clock_ns();
            st.with_plane(|p| p.receive(conn, &bytes, now));
            if left < LOW && flow.paused.load(Ordering::Acquire) {
                wake();
            }
        }
        Job::Eof { conn } => st.outboxes.close(conn),
        Job::Closed { conn } => {
            st.outboxes.remove(conn);
            let now = st.clock_ns();
            st.with_plane(|p| p.closed(conn, now));
            tracing::debug!(conn, "control connection closed");
        }
        Job::Poll => {
            poll_queued.store(false, Ordering::Release);
            while st.shared.graveyard.pop().is_some() {}
            let now = st.clock_ns();
            st.with_plane(|p| p.poll(now));
        }
    }
}
