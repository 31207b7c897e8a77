//! A CRTK device on ROS 2 as the session's master (`--device ros2:/NAMESPACE`): the gateway the
//! server's ROS 2 bridge runs for a ROS 2 device (crate `teleop-ros2-gateway`), here inside the
//! client on a thread of its own, and a [`ShmDevice`] reading what it writes.
//!
//! The gateway subscribes to `<ns>/measured_cp` (geometry_msgs/PoseStamped: the handle's
//! position), `<ns>/measured_cv` (TwistStamped, optional: its velocity) and `<ns>/measured_cf`
//! (WrenchStamped, optional: the hand's force), checks each message and writes the device's
//! sample into local-path blackboards; every force the client renders it publishes on
//! `<ns>/servo_cf` (WrenchStamped) at once. The blackboards are the client's own: created under
//! a private iceoryx2 configuration of this process (a root of its own under the temporary
//! directory, a prefix with the process id), so that they collide with no server's, no device
//! process's and no other client's, and removed when the device is dropped.
//!
//! CRTK carries no buttons: a ROS 2 device's operator is present and unclutched (the dead-man
//! pressed, the clutch released, throughout). Everything else is the [`ShmDevice`]'s: the
//! session's `[mapping]`, the health checks, a device that falls silent is a lost master and the
//! session resumes when it publishes again.

use super::{Device, DeviceError, DeviceStats, Read, ShmDevice};
use std::sync::atomic::{AtomicU32, Ordering::Relaxed};
use teleop_core::device::Mapping;
use teleop_ros2_gateway::gateway::{GatewayStats, Kind};
use teleop_ros2_gateway::io::GatewayThread;
use teleop_shm::{ShmConfig, MAX_ROOT_AND_PREFIX};

/// Private configurations made by this process so far (each device has its own).
static MADE: AtomicU32 = AtomicU32::new(0);

/// A configuration of this process's alone: a fresh root under the temporary directory (or
/// `/tmp` if that is too long for iceoryx2's socket names) and a prefix with the process id.
fn private_config() -> ShmConfig {
    let (pid, n) = (std::process::id(), MADE.fetch_add(1, Relaxed));
    let prefix = format!("tr{pid}_{n}_");
    let dir = format!("teleop-ros2-{pid}-{n}");
    let mut root = std::env::temp_dir().join(&dir);
    if root.as_os_str().len() + 1 + prefix.len() > MAX_ROOT_AND_PREFIX {
        root = std::path::Path::new("/tmp").join(dir);
    }
    ShmConfig { root, prefix }
}

/// Removes what iceoryx2 leaves of a configuration once its last node is gone: its root, and the
/// prefix's management segment it keeps on purpose (for the next node of a shared prefix; this
/// one is ours alone).
fn remove_config(cfg: &ShmConfig) {
    let _ = std::fs::remove_dir_all(&cfg.root);
    let Ok(dir) = std::fs::read_dir("/dev/shm") else { return };
    for e in dir.flatten() {
        if e.file_name().to_string_lossy().starts_with(&cfg.prefix) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

pub struct Ros2Device {
    namespace: String,
    cfg: ShmConfig,
    // Dropped in this order: the reader of the blackboards, then the gateway that created them.
    device: Option<ShmDevice>,
    gateway: Option<GatewayThread>,
}

impl Ros2Device {
    /// The CRTK device under `namespace` on DDS domain `domain_id` (0..=232, ROS_DOMAIN_ID),
    /// mapped by `mapping`, for a session at `rate_hz` whose watchdog is `timeout` ticks.
    pub fn open(
        domain_id: u16,
        namespace: &str,
        mapping: Mapping,
        rate_hz: f64,
        timeout: u32,
    ) -> Result<Self, DeviceError> {
        let failed = |why: String| DeviceError::Failed { name: format!("ros2:{namespace}"), why };
        teleop_core::names::check_ros2_namespace(namespace).map_err(failed)?;
        if domain_id > 232 {
            return Err(failed(format!("DDS domain {domain_id} is not in 0..=232")));
        }
        let mut d = Self { namespace: namespace.into(), cfg: private_config(), device: None, gateway: None };
        let gateway =
            GatewayThread::start(domain_id, Kind::Device, namespace, &d.cfg).map_err(|e| failed(e.to_string()))?;
        d.gateway = Some(gateway);
        let name = teleop_core::names::gateway_name(namespace);
        d.device = Some(ShmDevice::open(&d.cfg, &name, mapping, rate_hz, timeout).map_err(|e| match e {
            DeviceError::Failed { why, .. } => failed(why),
            e => e,
        })?);
        Ok(d)
    }

    /// Whether a `measured_cp` has come (and been written for the client to read).
    pub fn heard(&self) -> bool {
        self.gateway_stats().measured.load(Relaxed) > 0
    }

    /// What the gateway did: measurements written, messages refused, forces published.
    pub fn gateway_stats(&self) -> &GatewayStats {
        &self.gateway.as_ref().expect("the gateway runs while the device is open").info().stats
    }

    /// The private local-path configuration its blackboards are under.
    pub fn shm_config(&self) -> &ShmConfig {
        &self.cfg
    }

    fn shm(&mut self) -> &mut ShmDevice {
        self.device.as_mut().expect("open while the device is")
    }
}

impl Device for Ros2Device {
    fn name(&self) -> String {
        format!("ros2:{}", self.namespace)
    }

    fn read(&mut self, t: f64) -> Read {
        self.shm().read(t)
    }

    fn render(&mut self, force: [f64; 2], safe: bool, h: f64) -> Result<(), DeviceError> {
        self.shm().render(force, safe, h)?;
        // Published now, not at the gateway's next sweep.
        if let Some(g) = &self.gateway {
            g.kick();
        }
        Ok(())
    }

    fn stats(&self) -> DeviceStats {
        self.device.as_ref().map(|d| d.stats()).unwrap_or_default()
    }
}

impl Drop for Ros2Device {
    fn drop(&mut self) {
        self.device = None;
        self.gateway = None;
        remove_config(&self.cfg);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_device_has_a_configuration_of_its_own_that_iceoryx2_can_use() {
        let (a, b) = (private_config(), private_config());
        assert!(a.root != b.root && a.prefix != b.prefix);
        assert!(a.prefix.contains(&std::process::id().to_string()));
        assert!(a.iceoryx().is_ok(), "{a:?}");
    }

    #[test]
    fn a_bad_namespace_or_domain_is_refused_with_the_device_named() {
        let e = Ros2Device::open(0, "touch", Mapping::default(), 1000.0, 30).err().unwrap().to_string();
        assert!(e.contains("ros2:touch") && e.contains("absolute"), "{e}");
        let e = Ros2Device::open(233, "/touch", Mapping::default(), 1000.0, 30).err().unwrap().to_string();
        assert!(e.contains("233"), "{e}");
    }

    /// Opened with no ROS 2 device on the domain, it waits for one: nothing read, and nothing
    /// left behind once dropped.
    #[test]
    fn with_no_device_on_the_domain_it_reads_nothing_and_leaves_nothing() {
        // A domain nothing else in these tests uses.
        let domain = 200 + (std::process::id() % 30) as u16;
        let mut d = Ros2Device::open(domain, "/nobody_here", Mapping::default(), 1000.0, 30).expect("open");
        assert_eq!(d.name(), "ros2:/nobody_here");
        assert!(d.device.as_ref().unwrap().attached(), "the gateway's blackboards are there at once");
        for k in 0..20 {
            assert_eq!(d.read(k as f64 * 1e-3), Read::Nothing);
            d.render([0.0; 2], false, 1e-3).unwrap();
        }
        assert!(!d.heard());
        let cfg = d.shm_config().clone();
        drop(d);
        assert!(!cfg.root.exists(), "{cfg:?}");
        let left = std::fs::read_dir("/dev/shm")
            .map(|d| d.flatten().filter(|e| e.file_name().to_string_lossy().starts_with(&cfg.prefix)).count())
            .unwrap_or(0);
        assert_eq!(left, 0);
    }
}
