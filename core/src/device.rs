//! A haptic device as a session's master: the map from the device's frame to the session's
//! task frame (scaling, a rigid transform, the projection of a 3-DOF handle onto today's
//! planar task, workspace limits) and the device's health (is what it sends plausible and
//! new). Pure: the client's device shells ([`Mapping::to_task`] on every sample,
//! [`Mapping::to_device`] on every force) and the tests use it alike.
//!
//! **The map.** A handle at `p` (m, device frame, up to three coordinates) is at
//! `y = s_p R p + o` in the task frame's space; the session's plane is y's first two
//! coordinates, its third is held at 0 by a rendered spring (stiffness `hold_stiffness`, with
//! damping `hold_damping`) — so a desktop 3-DOF device (a Touch, a Falcon, an Inverse3) drives
//! the planar task and the operator feels the plane. Velocities map as `ẏ = s_p R ṗ`, the hand's
//! force as `F_H = R f / s_f` (its first two coordinates), and the force the session wants on
//! the master, `T₁`, comes back as `f = s_f Rᵀ T₁` plus the plane's spring and the workspace's
//! boundary. The power the device exchanges is then `ṗᵀf = (s_f / s_p) ẏᵀT₁`: with
//! `force_scale = position_scale` (both 1 by default) the map neither makes nor takes energy,
//! so the law's passivity (Theorem 2, γ = 0) carries over; with other scales it is scaled by
//! their ratio, as in every scaled console.
//!
//! **The workspace.** Limits on the task coordinates; past one, a spring of `boundary_stiffness`
//! pushes the handle back (a soft wall: the sample is still sent as measured — the law must see
//! where the master really is).

use nalgebra::{Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// How a device's frame maps onto the session's task frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mapping {
    /// Task metres per device metre (s_p > 0): 0.5 makes the slave move half as far.
    #[serde(default = "one")]
    pub position_scale: f64,
    /// Device newtons per task newton (s_f > 0): what the hand feels of T₁.
    #[serde(default = "one")]
    pub force_scale: f64,
    /// The rotation R from the device frame to the task frame, rows (orthonormal, det +1).
    #[serde(default = "identity")]
    pub rotation: [[f64; 3]; 3],
    /// Where the device's origin lands in the task frame (m), after scaling and rotating.
    #[serde(default)]
    pub offset: [f64; 3],
    /// Task-frame limits [[x_min, x_max], [y_min, y_max]] (m); none by default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub workspace: Option<[[f64; 2]; 2]>,
    /// The soft wall's stiffness past a workspace limit (N/m, task frame).
    #[serde(default = "default_boundary_stiffness")]
    pub boundary_stiffness: f64,
    /// The spring and damper that hold a 3-DOF handle's third task coordinate at 0 (N/m, N·s/m).
    #[serde(default = "default_hold_stiffness")]
    pub hold_stiffness: f64,
    #[serde(default = "default_hold_damping")]
    pub hold_damping: f64,
}

fn one() -> f64 {
    1.0
}

fn identity() -> [[f64; 3]; 3] {
    [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
}

fn default_boundary_stiffness() -> f64 {
    200.0
}

fn default_hold_stiffness() -> f64 {
    200.0
}

fn default_hold_damping() -> f64 {
    5.0
}

impl Default for Mapping {
    fn default() -> Self {
        Self {
            position_scale: 1.0,
            force_scale: 1.0,
            rotation: identity(),
            offset: [0.0; 3],
            workspace: None,
            boundary_stiffness: default_boundary_stiffness(),
            hold_stiffness: default_hold_stiffness(),
            hold_damping: default_hold_damping(),
        }
    }
}

/// One device sample in the task frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TaskSample {
    pub x: Vector2<f64>,
    pub xd: Vector2<f64>,
    pub f_h: Vector2<f64>,
    /// The handle's third task coordinate and its rate (0 for a planar device).
    pub off_plane: f64,
    pub off_plane_rate: f64,
}

/// Largest deviation of RᵀR from I (and of det R from 1) accepted as a rotation.
const ORTHONORMAL_TOL: f64 = 1e-6;

impl Mapping {
    /// Every number finite, both scales > 0, the rotation orthonormal with det +1, the
    /// workspace's limits ordered; the error names the key.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        let bad = |key: &'static str, why: String| Err((key, why));
        for (key, v) in [("mapping.position_scale", self.position_scale), ("mapping.force_scale", self.force_scale)] {
            if !(v.is_finite() && v > 0.0) {
                return bad(key, format!("must be finite and > 0, got {v}"));
            }
        }
        let r = self.rotation_matrix();
        if r.iter().any(|v| !v.is_finite()) {
            return bad("mapping.rotation", "must be finite".into());
        }
        let err = (r.transpose() * r - Matrix3::identity()).abs().max();
        if err > ORTHONORMAL_TOL || (r.determinant() - 1.0).abs() > ORTHONORMAL_TOL {
            return bad(
                "mapping.rotation",
                format!(
                    "must be a rotation (orthonormal rows, determinant +1); RᵀR is {err:.2e} from I, det R = {:.6}",
                    r.determinant()
                ),
            );
        }
        if self.offset.iter().any(|v| !v.is_finite()) {
            return bad("mapping.offset", format!("must be finite, got {:?}", self.offset));
        }
        if let Some(w) = self.workspace {
            if w.iter().flatten().any(|v| !v.is_finite()) || w.iter().any(|[lo, hi]| lo >= hi) {
                return bad(
                    "mapping.workspace",
                    format!("must be [[x_min, x_max], [y_min, y_max]] with min < max, got {w:?}"),
                );
            }
        }
        for (key, v) in [
            ("mapping.boundary_stiffness", self.boundary_stiffness),
            ("mapping.hold_stiffness", self.hold_stiffness),
            ("mapping.hold_damping", self.hold_damping),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(key, format!("must be finite and ≥ 0, got {v}"));
            }
        }
        Ok(())
    }

    fn rotation_matrix(&self) -> Matrix3<f64> {
        let r = &self.rotation;
        Matrix3::new(r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2])
    }

    fn lift(v: &[f64]) -> Vector3<f64> {
        Vector3::new(
            v.first().copied().unwrap_or(0.0),
            v.get(1).copied().unwrap_or(0.0),
            v.get(2).copied().unwrap_or(0.0),
        )
    }

    /// A device sample (position, velocity, the hand's force; 2 or 3 coordinates, device frame)
    /// in the task frame.
    pub fn to_task(&self, p: &[f64], pd: &[f64], f: &[f64]) -> TaskSample {
        let r = self.rotation_matrix();
        let y = r * Self::lift(p) * self.position_scale + Vector3::from(self.offset);
        let yd = r * Self::lift(pd) * self.position_scale;
        let fh = r * Self::lift(f) / self.force_scale;
        TaskSample {
            x: Vector2::new(y.x, y.y),
            xd: Vector2::new(yd.x, yd.y),
            f_h: Vector2::new(fh.x, fh.y),
            off_plane: y.z,
            off_plane_rate: yd.z,
        }
    }

    /// The workspace's soft wall on a master at `x` (task frame, N): zero inside.
    pub fn boundary_force(&self, x: &Vector2<f64>) -> Vector2<f64> {
        let Some(w) = self.workspace else { return Vector2::zeros() };
        let past = |v: f64, [lo, hi]: [f64; 2]| v - v.clamp(lo, hi);
        -Vector2::new(past(x.x, w[0]), past(x.y, w[1])) * self.boundary_stiffness
    }

    /// The force for the device to render (device frame, 3 coordinates): the session's `t1`
    /// and the workspace's wall in the plane, the plane's spring off it, scaled and rotated back.
    pub fn to_device(&self, t1: &Vector2<f64>, at: &TaskSample) -> Vector3<f64> {
        let b = self.boundary_force(&at.x);
        let hold = -self.hold_stiffness * at.off_plane - self.hold_damping * at.off_plane_rate;
        self.rotation_matrix().transpose() * Vector3::new(t1.x + b.x, t1.y + b.y, hold) * self.force_scale
    }
}

/// What makes a device sample implausible even when every number is in the wire's range.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HealthLimits {
    /// The fastest a hand moves a handle (m/s, device frame): a faster sample is a fault.
    pub max_speed: f64,
}

impl Default for HealthLimits {
    fn default() -> Self {
        Self { max_speed: 5.0 }
    }
}

/// Why a device sample was not used.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fault {
    /// A number not finite, or out of the payload's range (refused by validation).
    Invalid,
    /// A velocity no hand can produce, or a jump in position that implies one.
    Implausible,
    /// The device keeps publishing but no longer takes the force it is sent (its echo of the
    /// force's sequence number lags by more than the watchdog time).
    ForceNotTaken,
}

/// Counts of what the device sent and what was not used, for the client's report.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct DeviceStats {
    pub fresh: u64,
    /// Client ticks without a new sample from the device.
    pub held: u64,
    pub invalid: u64,
    pub implausible: u64,
    /// Samples of a device that no longer took its force.
    pub force_not_taken: u64,
    /// Ticks the client sent no master sample for (the device was silent, faulty or did not
    /// take its force): the server holds, then goes to its safe state.
    pub withheld: u64,
    /// Times the device fell silent (or faulty) for the watchdog time and came back.
    pub outages: u64,
}

/// A new device sample as health judges it: position and velocity (device frame, m and m/s)
/// and when it was taken (ns, the device's clock).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Motion {
    pub p: [f64; 3],
    pub pd: [f64; 3],
    pub stamp_ns: u64,
}

/// The device's health over time: a sample is used only if it is new and plausible; a device
/// without a usable sample for `timeout` ticks is out, as a silent master is to the server.
#[derive(Clone, Copy, Debug)]
pub struct Health {
    pub limits: HealthLimits,
    timeout: u32,
    since_usable: u32,
    last: Option<(Vector3<f64>, u64)>,
    out: bool,
    pub stats: DeviceStats,
}

impl Health {
    pub fn new(limits: HealthLimits, timeout: u32) -> Self {
        Self { limits, timeout, since_usable: 0, last: None, out: false, stats: DeviceStats::default() }
    }

    /// Judges this tick's read: the device's new sample, or None when nothing new came, or
    /// `Err` when the payload's validation refused it. Returns whether to use it.
    pub fn judge(&mut self, read: Result<Option<Motion>, Fault>) -> bool {
        let usable = match read {
            Ok(Some(Motion { p, pd, stamp_ns: stamp })) => {
                let (p, pd) = (Vector3::from(p), Vector3::from(pd));
                self.stats.fresh += 1;
                // A jump is judged over at least a millisecond, so that stamp jitter does not
                // turn a small step into a large speed.
                let implied = self.last.and_then(|(lp, ls)| {
                    let dt = stamp.checked_sub(ls).filter(|&dt| dt >= 1_000_000)?;
                    Some((p - lp).norm() / (dt as f64 * 1e-9))
                });
                if pd.norm() > self.limits.max_speed || implied.is_some_and(|v| v > 2.0 * self.limits.max_speed) {
                    self.stats.implausible += 1;
                    false
                } else {
                    self.last = Some((p, stamp));
                    true
                }
            }
            Ok(None) => {
                self.stats.held += 1;
                false
            }
            Err(Fault::Invalid) => {
                self.stats.invalid += 1;
                false
            }
            Err(Fault::Implausible) => {
                self.stats.implausible += 1;
                false
            }
            Err(Fault::ForceNotTaken) => {
                self.stats.force_not_taken += 1;
                false
            }
        };
        if usable {
            if self.out {
                self.stats.outages += 1;
                self.out = false;
            }
            self.since_usable = 0;
        } else {
            self.stats.withheld += 1;
            self.since_usable = self.since_usable.saturating_add(1);
            self.out |= self.since_usable >= self.timeout;
        }
        usable
    }

    /// No usable sample for the watchdog time.
    pub fn is_out(&self) -> bool {
        self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    /// A quarter turn about the vertical axis: device x is task y.
    fn turned() -> Mapping {
        Mapping {
            rotation: [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
            offset: [0.5, -0.2, 0.0],
            position_scale: 0.5,
            force_scale: 2.0,
            ..Default::default()
        }
    }

    #[test]
    fn the_identity_map_changes_nothing() {
        let m = Mapping::default();
        m.validate().unwrap();
        let s = m.to_task(&[0.4, -0.1], &[0.1, 0.2], &[1.0, -2.0]);
        assert_eq!((s.x, s.xd, s.f_h), (Vector2::new(0.4, -0.1), Vector2::new(0.1, 0.2), Vector2::new(1.0, -2.0)));
        assert_eq!(m.to_device(&Vector2::new(3.0, 4.0), &s), Vector3::new(3.0, 4.0, 0.0));
    }

    #[test]
    fn scaling_and_rotation_map_positions_and_forces_and_keep_the_power_ratio() {
        let m = turned();
        m.validate().unwrap();
        let (p, pd, f) = ([0.1, 0.02, 0.0], [0.3, -0.1, 0.0], [2.0, 1.0, 0.0]);
        let s = m.to_task(&p, &pd, &f);
        // x_task = 0.5 · (−0.02, 0.1) + (0.5, −0.2)
        assert!(close(s.x.x, 0.49) && close(s.x.y, -0.15), "{:?}", s.x);
        assert!(close(s.xd.x, 0.05) && close(s.xd.y, 0.15));
        assert!(close(s.f_h.x, -0.5) && close(s.f_h.y, 1.0), "F_H = R f / s_f");
        let t1 = Vector2::new(1.5, -0.7);
        let back = m.to_device(&t1, &s);
        // The power at the device is (s_f / s_p) times the power at the task.
        let device_power = Vector3::from(pd).dot(&back);
        let task_power = s.xd.dot(&t1);
        assert!(close(device_power, 4.0 * task_power), "{device_power} vs {task_power}");
    }

    #[test]
    fn a_third_axis_is_projected_out_and_held_by_a_spring() {
        let m = Mapping::default();
        let s = m.to_task(&[0.4, -0.1, 0.03], &[0.0, 0.0, -0.2], &[0.0, 0.0, 5.0]);
        assert_eq!(s.x, Vector2::new(0.4, -0.1), "the plane is the first two coordinates");
        assert!(close(s.off_plane, 0.03) && close(s.off_plane_rate, -0.2));
        let f = m.to_device(&Vector2::zeros(), &s);
        assert!(close(f.z, -200.0 * 0.03 + 5.0 * 0.2), "spring and damper toward the plane: {f:?}");
        assert!(close(f.x, 0.0) && close(f.y, 0.0));
    }

    #[test]
    fn the_workspace_pushes_back_past_its_limits_only() {
        let m = Mapping { workspace: Some([[0.3, 0.7], [-0.4, 0.0]]), boundary_stiffness: 100.0, ..Default::default() };
        m.validate().unwrap();
        assert_eq!(m.boundary_force(&Vector2::new(0.5, -0.2)), Vector2::zeros());
        let f = m.boundary_force(&Vector2::new(0.72, 0.01));
        assert!(close(f.x, -2.0) && close(f.y, -1.0), "{f:?}");
        let s = m.to_task(&[0.25, -0.5], &[0.0; 2], &[0.0; 2]);
        let f = m.to_device(&Vector2::new(1.0, 0.0), &s);
        assert!(close(f.x, 1.0 + 5.0) && close(f.y, 10.0), "T₁ plus the wall: {f:?}");
    }

    #[test]
    fn bad_mappings_are_refused_with_the_key() {
        let key = |m: Mapping| m.validate().unwrap_err().0;
        assert_eq!(key(Mapping { position_scale: 0.0, ..Default::default() }), "mapping.position_scale");
        assert_eq!(key(Mapping { position_scale: -1.0, ..Default::default() }), "mapping.position_scale");
        assert_eq!(key(Mapping { force_scale: f64::NAN, ..Default::default() }), "mapping.force_scale");
        let sheared = Mapping { rotation: [[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], ..Default::default() };
        assert_eq!(key(sheared), "mapping.rotation");
        let mirrored = Mapping { rotation: [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], ..Default::default() };
        let (k, why) = mirrored.validate().unwrap_err();
        assert!(k == "mapping.rotation" && why.contains("det R = -1"), "{why}");
        assert_eq!(key(Mapping { offset: [0.0, f64::INFINITY, 0.0], ..Default::default() }), "mapping.offset");
        assert_eq!(
            key(Mapping { workspace: Some([[0.7, 0.3], [0.0, 1.0]]), ..Default::default() }),
            "mapping.workspace"
        );
        assert_eq!(key(Mapping { hold_stiffness: -1.0, ..Default::default() }), "mapping.hold_stiffness");
    }

    #[test]
    fn health_uses_new_plausible_samples_and_counts_the_rest() {
        let mut h = Health::new(HealthLimits { max_speed: 2.0 }, 30);
        let at =
            |k: u64, x: f64, v: f64| Ok(Some(Motion { p: [x, 0.0, 0.0], pd: [v, 0.0, 0.0], stamp_ns: k * 1_000_000 }));
        assert!(h.judge(at(1, 0.0, 0.1)));
        assert!(!h.judge(at(2, 0.0, 9.0)), "a velocity no hand makes");
        assert!(!h.judge(at(3, 0.5, 0.1)), "a 0.5 m jump in 2 ms");
        assert!(h.judge(at(4, 0.0003, 0.1)));
        assert!(!h.judge(Err(Fault::Invalid)));
        assert!(!h.judge(Err(Fault::ForceNotTaken)));
        assert!(!h.judge(Ok(None)));
        assert_eq!(
            (
                h.stats.fresh,
                h.stats.implausible,
                h.stats.invalid,
                h.stats.force_not_taken,
                h.stats.held,
                h.stats.withheld
            ),
            (4, 2, 1, 1, 1, 5)
        );
        for _ in 0..30 {
            h.judge(Ok(None));
        }
        assert!(h.is_out(), "silent for the watchdog time");
        assert!(h.judge(at(40, 0.0003, 0.0)));
        assert!(!h.is_out() && h.stats.outages == 1, "back");
    }
}
