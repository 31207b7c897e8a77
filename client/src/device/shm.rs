//! A device process on this host, over shared memory: the same blackboards as the server's
//! local path (`teleop/device/<name>/{state,force}`, [`teleop_shm::DeviceEnd`] on the device's
//! side), read and written here by the client instead of the servo loop. Any vendor SDK needs
//! only a small adapter process that creates them (see `examples/device-adapter`);
//! `teleop-client device-sim` simulates one.
//!
//! The device's frame is mapped onto the task frame by the session's `[mapping]`; a 3-DOF
//! device's third axis is held by a rendered spring. A device that has not created its
//! blackboards yet, or whose process died, is looked for again every [`RETRY_TICKS`] ticks
//! (its dead node's resources reaped first), so the session resumes when it is restarted.

use super::{Device, DeviceError, HandleSample, Read};
use teleop_core::buttons::Buttons;
use teleop_core::device::{DeviceStats, Fault, Health, HealthLimits, Mapping, Motion, TaskSample};
use teleop_protocol::shm::{device_buttons, DeviceForceMsg, DeviceStateMsg};
use teleop_protocol::stream::MAX_FORCE;
use teleop_shm::{monotonic_ns, DevicePort, ShmConfig, ShmNode};

/// Ticks between two looks for a device that is not (or no longer) there.
pub const RETRY_TICKS: u32 = 100;

/// Ticks without a usable sample after which the device is dropped and looked for again (a
/// dead process is not coming back on the same blackboards).
const REATTACH_AFTER_TICKS: u32 = 1000;

pub struct ShmDevice {
    name: String,
    cfg: ShmConfig,
    node: ShmNode,
    port: Option<DevicePort>,
    mapping: Mapping,
    health: Health,
    /// The watchdog time in ticks: a device whose echo of the force lags more is not taking it.
    timeout: u64,
    force_seq: u64,
    /// The device's newest sample: its sequence number (echoed with the force), dimension and
    /// where it is in the task frame.
    last: Option<(u64, u32, TaskSample)>,
    /// Ticks since the device last gave a usable sample, and until the next look for it.
    unusable: u32,
    retry_in: u32,
    ticks: u64,
    rate_hz: f64,
    pub attaches: u64,
}

impl ShmDevice {
    /// The device `name` under `cfg` (the device process's `--shm-root` and `--shm-prefix`),
    /// mapped by `mapping`, for a session at `rate_hz` whose watchdog is `timeout` ticks.
    pub fn open(
        cfg: &ShmConfig,
        name: &str,
        mapping: Mapping,
        rate_hz: f64,
        timeout: u32,
    ) -> Result<Self, DeviceError> {
        let failed = |why: String| DeviceError::Failed { name: format!("shm:{name}"), why };
        teleop_core::names::check_name(name).map_err(failed)?;
        mapping.validate().map_err(|(key, why)| failed(format!("{key}: {why}")))?;
        let node = cfg.node(&format!("client-{}", std::process::id())).map_err(|e| failed(e.to_string()))?;
        let mut d = Self {
            name: name.into(),
            cfg: cfg.clone(),
            node,
            port: None,
            mapping,
            health: Health::new(HealthLimits::default(), timeout),
            timeout: u64::from(timeout),
            force_seq: 0,
            last: None,
            unusable: 0,
            retry_in: 0,
            ticks: 0,
            rate_hz,
            attaches: 0,
        };
        d.look();
        Ok(d)
    }

    /// Whether the device's blackboards are open.
    pub fn attached(&self) -> bool {
        self.port.is_some()
    }

    fn look(&mut self) {
        self.cfg.reap_dead_nodes();
        if let Ok(Some(port)) = DevicePort::open(&self.node, &self.name) {
            self.port = Some(port);
            self.attaches += 1;
        }
        self.retry_in = RETRY_TICKS;
    }

    /// The sample in the task frame, or the fault that keeps it from being used.
    fn judge(&mut self, m: &DeviceStateMsg) -> Result<HandleSample, Fault> {
        if !(2..=6).contains(&m.dim) {
            return Err(Fault::Invalid);
        }
        // A 6-DOF handle's last three coordinates are its orientation: the planar task uses
        // the position.
        let n = m.dim.min(3) as usize;
        let (mut p, mut pd) = ([0.0; 3], [0.0; 3]);
        p[..n].copy_from_slice(&m.x[..n]);
        pd[..n].copy_from_slice(&m.xd[..n]);
        let stamp_ns = if m.stamp_ns > 0 { m.stamp_ns } else { (self.ticks as f64 * 1e9 / self.rate_hz) as u64 };
        if m.echo_seq > 0 && self.force_seq > m.echo_seq + self.timeout {
            return Err(Fault::ForceNotTaken);
        }
        if !self.health.judge(Ok(Some(Motion { p, pd, stamp_ns }))) {
            return Err(Fault::Implausible);
        }
        let at = self.mapping.to_task(&p[..n], &pd[..n], if m.has_f_h == 1 { &m.f_h[..n] } else { &[] });
        self.last = Some((m.seq, m.dim, at));
        Ok(HandleSample {
            x: at.x.into(),
            xd: at.xd.into(),
            f_h: at.f_h.into(),
            wrench_measured: m.has_f_h == 1,
            buttons: Buttons {
                clutch: m.buttons & device_buttons::CLUTCH != 0,
                deadman: m.buttons & device_buttons::DEADMAN != 0,
            },
        })
    }
}

impl Device for ShmDevice {
    fn name(&self) -> String {
        format!("shm:{}", self.name)
    }

    fn read(&mut self, _t: f64) -> Read {
        self.ticks += 1;
        let Some(port) = &mut self.port else {
            self.retry_in = self.retry_in.saturating_sub(1);
            if self.retry_in == 0 {
                self.look();
            }
            self.health.judge(Ok(None));
            return Read::Nothing;
        };
        let invalid = port.state.invalid;
        let read = match port.state.read() {
            Some(m) => self.judge(&m),
            None if self.port.as_ref().is_some_and(|p| p.state.invalid > invalid) => Err(Fault::Invalid),
            None => {
                self.health.judge(Ok(None));
                self.unusable += 1;
                if self.unusable >= REATTACH_AFTER_TICKS {
                    // Silent for a second: perhaps dead. Let go of its blackboards and look
                    // for a restarted one.
                    (self.port, self.unusable, self.retry_in) = (None, 0, RETRY_TICKS);
                }
                return Read::Nothing;
            }
        };
        match read {
            Ok(s) => {
                self.unusable = 0;
                Read::Fresh(s)
            }
            Err(fault) => {
                if fault != Fault::Implausible {
                    self.health.judge(Err(fault));
                }
                self.unusable += 1;
                Read::Fault(fault)
            }
        }
    }

    fn render(&mut self, force: [f64; 2], safe: bool, _h: f64) -> Result<(), DeviceError> {
        let (Some(port), Some((echo, dim, at))) = (&self.port, self.last) else { return Ok(()) };
        let f = self.mapping.to_device(&force.into(), &at);
        let n = dim.min(3) as usize;
        let mut out = [0.0; 6];
        for (o, v) in out.iter_mut().zip(f.iter()).take(n) {
            *o = v.clamp(-MAX_FORCE, MAX_FORCE);
        }
        self.force_seq += 1;
        port.force.write(DeviceForceMsg {
            seq: self.force_seq,
            stamp_ns: monotonic_ns(),
            echo_seq: echo,
            dim,
            safe: u32::from(safe),
            force: out,
        });
        Ok(())
    }

    fn stats(&self) -> DeviceStats {
        self.health.stats
    }
}
