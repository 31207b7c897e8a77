//! The gateways' IO on the bridge's thread: DDS subscriptions in, local-path blackboards
//! written; local-path commands read, DDS publications out (see [`super::gateway`] for what
//! goes where and why).

use super::gateway::{self, Kind, Latest, LocalEnd};
use super::msgs::{JointState, PoseStamped, RosMessage, TwistStamped, WrenchStamped};
use super::{publisher, GatewayInfo};
use super::{Result, Ros2Error};
use crate::serve::clock::now_ns;
use crate::shm::{EndError, ShmConfig};
use ros2_client::{MessageTypeName, Name, Node, Publisher, Subscription};
use std::sync::atomic::Ordering::Relaxed;
use std::time::{Duration, Instant};

/// Most messages taken from one subscription per wake-up (the rest wait for the next).
const TAKE_MAX: usize = 1024;
/// How often a gateway whose local name is still held retries creating its end.
const RETRY: Duration = Duration::from_millis(100);

fn subscription<M: RosMessage + serde::de::DeserializeOwned + 'static>(
    node: &mut Node,
    ns: &str,
    name: &str,
) -> Result<Subscription<M>> {
    let name = Name::new(ns, name).map_err(|e| Ros2Error::new(format!("topic {ns}/{name}"), e))?;
    // Best effort matches a reliable publisher and a best-effort one; the newest sample is what
    // counts, a few are kept so that a burst is not cut to one before it is looked at.
    let qos = ros2_client::QosProfile::subscription_default()
        .reliability_best_effort()
        .history(ros2_client::qos::History::KeepLast { depth: 8 });
    let topic = node
        .create_topic(&name, MessageTypeName::new(M::PACKAGE, M::NAME), &qos)
        .map_err(|e| Ros2Error::new(format!("topic {name:?}"), e))?;
    node.create_subscription::<M>(&topic, Some(qos)).map_err(|e| Ros2Error::new(format!("subscription to {name:?}"), e))
}

/// Takes what arrived on `sub`, counting what failed to deserialise; the newest value.
fn drain<M: serde::de::DeserializeOwned + 'static>(sub: &Subscription<M>, info: &GatewayInfo, mut each: impl FnMut(M)) {
    for _ in 0..TAKE_MAX {
        match sub.take() {
            Ok(Some((m, _))) => each(m),
            Ok(None) => return,
            Err(_) => {
                info.stats.refused.fetch_add(1, Relaxed);
            }
        }
    }
}

/// What arrived on `sub`, each message checked (a refused one counted): the newest accepted.
fn newest_valid<M: serde::de::DeserializeOwned + 'static, T>(
    sub: &Subscription<M>,
    info: &GatewayInfo,
    check: impl Fn(M) -> Result<T, gateway::Refusal>,
) -> Option<T> {
    let mut newest = None;
    drain(sub, info, |m| match check(m) {
        Ok(v) => newest = Some(v),
        Err(_) => {
            info.stats.refused.fetch_add(1, Relaxed);
        }
    });
    newest
}

// One per gateway, held for the session: the size difference does not matter.
#[allow(clippy::large_enum_variant)]
enum Topics {
    Arm {
        js: Subscription<JointState>,
        cf: Subscription<WrenchStamped>,
        servo_jf: Publisher<JointState>,
    },
    Device {
        cp: Subscription<PoseStamped>,
        cv: Subscription<TwistStamped>,
        cf: Subscription<WrenchStamped>,
        servo_cf: Publisher<WrenchStamped>,
    },
}

struct Gateway {
    session: u64,
    info: GatewayInfo,
    shm: ShmConfig,
    topics: Topics,
    /// None until created (its name may still be held by a predecessor not yet reaped).
    end: Option<LocalEnd>,
    tried: Instant,
    latest: Latest,
}

/// Every gateway of the bridge.
#[derive(Default)]
pub(super) struct Gateways {
    all: Vec<Gateway>,
}

impl Gateways {
    pub(super) fn add(&mut self, node: &mut Node, session: u64, info: GatewayInfo, shm: ShmConfig) -> Result<()> {
        let ns = info.namespace.as_str();
        let topics = match info.kind {
            Kind::Arm => Topics::Arm {
                js: subscription(node, ns, "measured_js")?,
                cf: subscription(node, ns, "measured_cf")?,
                servo_jf: publisher(node, ns, "servo_jf")?,
            },
            Kind::Device => Topics::Device {
                cp: subscription(node, ns, "measured_cp")?,
                cv: subscription(node, ns, "measured_cv")?,
                cf: subscription(node, ns, "measured_cf")?,
                servo_cf: publisher(node, ns, "servo_cf")?,
            },
        };
        let mut g =
            Gateway { session, info, shm, topics, end: None, tried: Instant::now() - RETRY, latest: Latest::default() };
        g.try_end();
        self.all.push(g);
        Ok(())
    }

    pub(super) fn remove_session(&mut self, session: u64) {
        self.all.retain(|g| g.session != session);
    }

    /// Writes every gateway's newest measurement.
    pub(super) fn measure_all(&mut self) {
        for g in &mut self.all {
            g.measure();
        }
    }

    /// Publishes every command written since the last call.
    pub(super) fn forward_commands(&mut self) {
        for g in &mut self.all {
            g.command();
        }
    }

    pub(super) fn retry_ends(&mut self) {
        for g in &mut self.all {
            if g.end.is_none() && g.tried.elapsed() >= RETRY {
                g.try_end();
            }
        }
    }
}

impl Gateway {
    fn try_end(&mut self) {
        self.tried = Instant::now();
        match LocalEnd::create(&self.shm, self.info.kind, &self.info.namespace) {
            Ok(end) => self.end = Some(end),
            Err(EndError::Busy) => {}
            Err(e) => tracing::warn!(target: "teleop::ros2", namespace = %self.info.namespace, "{e}"),
        }
    }

    /// Takes the new ROS 2 messages and writes the newest measurement.
    fn measure(&mut self) {
        let (info, latest) = (&self.info, &mut self.latest);
        let stamped = |v| Some((v, now_ns()));
        match &self.topics {
            Topics::Arm { js, cf, .. } => {
                if let Some(f) = newest_valid(cf, info, |w| gateway::planar_force(&w)) {
                    latest.force = stamped(f);
                }
                let Some(m) = newest_valid(js, info, |m| gateway::arm_state(&m, None, 0, 0).map(|_| m)) else { return };
                let now = now_ns();
                latest.name_joints(&m.name);
                latest.seq += 1;
                if let (Ok(state), Some(LocalEnd::Arm(end))) =
                    (gateway::arm_state(&m, latest.force_at(now), latest.seq, now), &self.end)
                {
                    end.state.write(state);
                    info.stats.measured.fetch_add(1, Relaxed);
                }
            }
            Topics::Device { cp, cv, cf, .. } => {
                if let Some(v) = newest_valid(cv, info, |t| gateway::planar_velocity(&t)) {
                    latest.velocity = stamped(v);
                }
                if let Some(f) = newest_valid(cf, info, |w| gateway::planar_force(&w)) {
                    latest.force = stamped(f);
                }
                let check = |m: PoseStamped| gateway::device_state(&m, [0.0; 2], None, 0, 0).map(|_| m);
                let Some(m) = newest_valid(cp, info, check) else { return };
                let now = now_ns();
                latest.seq += 1;
                if let (Ok(state), Some(LocalEnd::Device(end))) = (
                    gateway::device_state(&m, latest.velocity_at(now), latest.force_at(now), latest.seq, now),
                    &self.end,
                ) {
                    end.state.write(state);
                    info.stats.measured.fetch_add(1, Relaxed);
                }
            }
        }
    }

    /// Publishes the servo loop's newest command, if it is new.
    fn command(&mut self) {
        let ok = match (&mut self.end, &self.topics) {
            (Some(LocalEnd::Arm(end)), Topics::Arm { servo_jf, .. }) => match end.command.read() {
                Some(cmd) => {
                    servo_jf.publish(gateway::servo_jf(&cmd, &self.latest.names, gateway::header_now())).is_ok()
                }
                None => return,
            },
            (Some(LocalEnd::Device(end)), Topics::Device { servo_cf, .. }) => match end.force.read() {
                Some(cmd) => servo_cf.publish(gateway::servo_cf(&cmd, gateway::header_now())).is_ok(),
                None => return,
            },
            _ => return,
        };
        let counter = if ok { &self.info.stats.commanded } else { &self.info.stats.failed };
        counter.fetch_add(1, Relaxed);
    }
}
