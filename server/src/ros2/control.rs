//! Session control as ROS 2 services, under each session's namespace:
//!
//! | service | type | what |
//! |---|---|---|
//! | `<session>/set_assist` | std_srvs/SetBool | the velocity-field assist on (γ = 1) or off (γ = 0) |
//! | `<session>/reconfigure` | teleop_msgs/Reconfigure | any live `law.*` setting, as `teleop-client set` takes them |
//!
//! Both go through the same path as the control channel's `set`: validated against the running
//! scenario, applied by the servo thread at a tick boundary, answered with the tick they took
//! effect at (or the reason they were refused), and recorded as a `reconfigured` event. Waiting
//! for the servo thread's acknowledgement (a tick or two, at most 0.5 s) is a worker thread's
//! job: the bridge's thread only takes requests and sends replies, so that a burst of requests
//! never delays the ROS 2 arms and devices it serves.
//!
//! They are off unless `--ros2-services` is given: DDS has no access control of its own (unless
//! DDS Security is set up), so anything on the domain could change any session's law, where the
//! control channel asks for a credential.
//!
//! ROS 2 maps services onto DDS in one of three incompatible ways, chosen by the client's RMW:
//! `--ros2-services` picks the server's (see [`ServiceMapping`]).

use super::msgs::{ReconfigureRequest, ReconfigureResponse, RosService, SetBoolRequest, SetBoolResponse};
use super::{Result, Ros2Error};
use ros2_client::{Name, Node, Server, ServiceTypeName};

pub use crate::serve::config::ServiceMapping;

impl ServiceMapping {
    fn ros2(self) -> ros2_client::ServiceMapping {
        match self {
            ServiceMapping::Enhanced => ros2_client::ServiceMapping::Enhanced,
            ServiceMapping::Cyclone => ros2_client::ServiceMapping::Cyclone,
            ServiceMapping::Basic => ros2_client::ServiceMapping::Basic,
        }
    }
}

/// Applies `law.*` settings to a session: the tick they took effect at, or why not.
pub use crate::serve::ControlFn;

fn server<S: RosService>(
    node: &mut Node,
    mapping: ServiceMapping,
    ns: &str,
    name: &str,
) -> Result<Server<S::Request, S::Response>> {
    let name = Name::new(ns, name).map_err(|e| Ros2Error::new(format!("service {ns}/{name}"), e))?;
    // ROS 2's service default (reliable, keep last 10); a reply never waits for a slow
    // client's acknowledgements: the bridge's thread must not stall.
    let qos = ros2_client::QosProfile::publisher_default()
        .reliability_reliable(ros2_client::qos::WhenFull::Fail)
        .history(ros2_client::qos::History::KeepLast { depth: 10 });
    node.create_server::<S::Request, S::Response>(
        mapping.ros2(),
        &name,
        &ServiceTypeName::new(S::PACKAGE, S::NAME),
        qos.clone(),
        qos,
    )
    .map_err(|e| Ros2Error::new(format!("service {name:?}"), e))
}

/// Which service a request came to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Which {
    SetAssist(bool),
    Reconfigure,
}

/// A request for the worker: apply `set` to `session`, then answer `id` on `which`.
pub(super) struct Job {
    pub session: u64,
    pub which: Which,
    pub id: ros2_client::RmwRequestId,
    pub set: Vec<String>,
}

/// The worker's answer to a [`Job`].
pub(super) struct Answer {
    pub session: u64,
    pub which: Which,
    pub id: ros2_client::RmwRequestId,
    pub result: Result<u64, String>,
}

/// Starts the worker that applies requests through `apply` and hands each answer to `done`;
/// it ends when the returned sender is dropped.
pub(super) fn worker(apply: ControlFn, done: impl Fn(Answer) + Send + 'static) -> std::sync::mpsc::Sender<Job> {
    let (tx, rx) = std::sync::mpsc::channel::<Job>();
    let spawned = std::thread::Builder::new().name("teleop-ros2-ctl".into()).spawn(move || {
        while let Ok(job) = rx.recv() {
            let result = apply(job.session, &job.set);
            done(Answer { session: job.session, which: job.which, id: job.id, result });
        }
    });
    if let Err(e) = spawned {
        tracing::error!(target: "teleop::ros2", "no session services: cannot start their worker: {e}");
    }
    tx
}

/// One session's services.
pub(super) struct SessionServices {
    set_assist: Server<SetBoolRequest, SetBoolResponse>,
    reconfigure: Server<ReconfigureRequest, ReconfigureResponse>,
}

/// Most requests taken per call and service (the rest wait for the next).
const REQUESTS_MAX: usize = 64;

impl SessionServices {
    pub(super) fn create(node: &mut Node, mapping: ServiceMapping, ns: &str) -> Result<Self> {
        Ok(Self {
            set_assist: server::<super::msgs::SetBool>(node, mapping, ns, "set_assist")?,
            reconfigure: server::<super::msgs::Reconfigure>(node, mapping, ns, "reconfigure")?,
        })
    }

    /// The requests waiting, as jobs (never blocks); and how many could not be decoded.
    pub(super) fn take(&self, session: u64, jobs: &mut Vec<Job>) -> u64 {
        let mut failed = 0;
        for _ in 0..REQUESTS_MAX {
            match self.set_assist.receive_request() {
                Ok(Some((id, req))) => jobs.push(Job {
                    session,
                    which: Which::SetAssist(req.data),
                    id,
                    set: vec![format!("law.assist={}", req.data)],
                }),
                Ok(None) => break,
                Err(_) => failed += 1,
            }
        }
        for _ in 0..REQUESTS_MAX {
            match self.reconfigure.receive_request() {
                Ok(Some((id, req))) => jobs.push(Job { session, which: Which::Reconfigure, id, set: req.set }),
                Ok(None) => break,
                Err(_) => failed += 1,
            }
        }
        failed
    }

    /// Sends the worker's answer; whether it went out.
    pub(super) fn reply(&self, a: Answer) -> bool {
        match a.which {
            Which::SetAssist(on) => {
                let on = if on { "on" } else { "off" };
                let resp = match a.result {
                    Ok(tick) => SetBoolResponse { success: true, message: format!("assist {on} from tick {tick}") },
                    Err(why) => SetBoolResponse { success: false, message: why },
                };
                self.set_assist.send_response(a.id, resp).is_ok()
            }
            Which::Reconfigure => {
                let resp = match a.result {
                    Ok(tick) => ReconfigureResponse { success: true, tick, message: format!("from tick {tick}") },
                    Err(why) => ReconfigureResponse { success: false, tick: 0, message: why },
                };
                self.reconfigure.send_response(a.id, resp).is_ok()
            }
        }
    }
}
