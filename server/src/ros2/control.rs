//! Session control as ROS 2 services, under each session's namespace:
//!
//! | service | type | what |
//! |---|---|---|
//! | `<session>/set_assist` | std_srvs/SetBool | the velocity-field assist on (γ = 1) or off (γ = 0) |
//! | `<session>/reconfigure` | teleop_msgs/Reconfigure | any live `law.*` setting, as `teleop-client set` takes them |
//!
//! Both go through the same path as the control channel's `set`: validated against the running
//! scenario, applied by the servo thread at a tick boundary, answered with the tick they took
//! effect at (or the reason they were refused), and recorded as a `reconfigured` event. The
//! bridge's thread waits for the servo thread's acknowledgement (a tick or two) before it
//! answers.
//!
//! ROS 2 maps services onto DDS in one of three incompatible ways, chosen by the client's RMW:
//! `--ros2-services` picks the server's (see [`ServiceMapping`]).

use super::msgs::{ReconfigureRequest, ReconfigureResponse, RosService, SetBoolRequest, SetBoolResponse};
use ros2_client::{Name, Node, Server, ServiceTypeName};

/// How requests and replies travel (ros2-client's mappings).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum ServiceMapping {
    /// The RTPS related-sample identity carries the request id (rmw_fastrtps_cpp, ROS 2's
    /// default RMW).
    #[default]
    Enhanced,
    /// The request id is a header in the payload (rmw_cyclonedds_cpp).
    Cyclone,
    /// The DDS-RPC basic mapping (rmw_connextdds with `RMW_CONNEXT_REQUEST_REPLY_MAPPING=basic`).
    Basic,
}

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
pub type ControlFn = Box<dyn Fn(u64, &[String]) -> Result<u64, String> + Send>;

fn server<S: RosService>(
    node: &mut Node,
    mapping: ServiceMapping,
    ns: &str,
    name: &str,
) -> anyhow::Result<Server<S::Request, S::Response>> {
    let name = Name::new(ns, name).map_err(|e| anyhow::anyhow!("service {ns}/{name}: {e:?}"))?;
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
    .map_err(|e| anyhow::anyhow!("service {name:?}: {e:?}"))
}

/// One session's services.
pub(super) struct SessionServices {
    set_assist: Server<SetBoolRequest, SetBoolResponse>,
    reconfigure: Server<ReconfigureRequest, ReconfigureResponse>,
}

/// Most requests answered per wake-up and service.
const REQUESTS_MAX: usize = 64;

impl SessionServices {
    pub(super) fn create(
        node: &mut Node,
        mapping: ServiceMapping,
        ns: &str,
        poll: &mio::Poll,
        token: mio::Token,
    ) -> anyhow::Result<Self> {
        let s = Self {
            set_assist: server::<super::msgs::SetBool>(node, mapping, ns, "set_assist")?,
            reconfigure: server::<super::msgs::Reconfigure>(node, mapping, ns, "reconfigure")?,
        };
        poll.register(&s.set_assist, token, mio::Ready::readable(), mio::PollOpt::edge())?;
        poll.register(&s.reconfigure, token, mio::Ready::readable(), mio::PollOpt::edge())?;
        Ok(s)
    }

    pub(super) fn deregister(&self, poll: &mio::Poll) {
        let _ = poll.deregister(&self.set_assist);
        let _ = poll.deregister(&self.reconfigure);
    }

    /// Answers every request waiting; returns how many were answered and how many failed
    /// (undecodable, or the reply could not be sent).
    pub(super) fn serve(&self, session: u64, control: Option<&ControlFn>) -> (u64, u64) {
        let apply = |set: &[String]| match control {
            Some(c) => c(session, set),
            None => Err("the server is starting; try again".to_string()),
        };
        let (mut answered, mut failed) = (0, 0);
        for _ in 0..REQUESTS_MAX {
            match self.set_assist.receive_request() {
                Ok(Some((id, req))) => {
                    let r = apply(&[format!("law.assist={}", req.data)]);
                    let on = if req.data { "on" } else { "off" };
                    let resp = match r {
                        Ok(tick) => SetBoolResponse { success: true, message: format!("assist {on} from tick {tick}") },
                        Err(why) => SetBoolResponse { success: false, message: why },
                    };
                    match self.set_assist.send_response(id, resp) {
                        Ok(()) => answered += 1,
                        Err(_) => failed += 1,
                    }
                }
                Ok(None) => break,
                Err(_) => failed += 1,
            }
        }
        for _ in 0..REQUESTS_MAX {
            match self.reconfigure.receive_request() {
                Ok(Some((id, req))) => {
                    let resp = match apply(&req.set) {
                        Ok(tick) => ReconfigureResponse {
                            success: true,
                            tick,
                            message: format!("{} from tick {tick}", req.set.join(" ")),
                        },
                        Err(why) => ReconfigureResponse { success: false, tick: 0, message: why },
                    };
                    match self.reconfigure.send_response(id, resp) {
                        Ok(()) => answered += 1,
                        Err(_) => failed += 1,
                    }
                }
                Ok(None) => break,
                Err(_) => failed += 1,
            }
        }
        (answered, failed)
    }
}
