//! Fixed-step integration of M q̈ + C q̇ + g + F_v q̇ + F_c ∂|q̇| ∋ τ + τ_ext(t, q, q̇).
//!
//! The smooth part is integrated by classical RK4 or by semi-implicit (symplectic) Euler.
//! Coulomb friction is *not* integrated as the discontinuous force F_c sgn(q̇): at any step size
//! that makes the velocity chatter around zero (and with the seed's f_s = 8 N·m on a joint of
//! 0.07 kg·m², one step of 1 ms changes q̇ by ~1 rad/s). Instead, as in rigid-body engines
//! (Moreau–Jean time stepping), it is a velocity-level impulse λ with |λᵢ| ≤ F_cᵢ h chosen so
//! that the end-of-step velocity is as small as the bound allows: the joint sticks when the
//! other torques cannot overcome F_c, and slides against it otherwise. The impulse is found by
//! projected Gauss–Seidel on the Delassus matrix W = M⁻¹, which converges for SPD W and costs a
//! few N² flops. The result dissipates energy by construction, never produces NaN, and is the
//! same at 1 kHz and 20 kHz up to O(h).

use crate::arm::{ArmState, JointDynamics};
use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Integrator {
    /// Classical fourth-order Runge–Kutta on the smooth dynamics.
    #[default]
    Rk4,
    /// Semi-implicit (symplectic) Euler: velocity first, then position with the new velocity.
    SemiImplicitEuler,
}

/// How the simulated plant realises Coulomb friction.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CoulombModel {
    /// Set-valued stick–slip friction as a velocity-level impulse (physical; the default).
    #[default]
    StickSlip,
    /// The printed F_c sgn(q̇) with sgn(0) = 0, evaluated at every integrator stage: what a
    /// naive simulation of (4.71) does. The joint never sticks (any torque moves it from rest)
    /// and the velocity chatters by ~F_c h / M around zero.
    Sgn,
}

/// Integration settings of a plant.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StepConfig {
    pub integrator: Integrator,
    pub coulomb: CoulombModel,
}

impl From<Integrator> for StepConfig {
    fn from(integrator: Integrator) -> Self {
        Self { integrator, coulomb: CoulombModel::StickSlip }
    }
}

/// Joint torque held over the step (the controller's zero-order hold).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepInput<const N: usize> {
    pub tau: SVector<f64, N>,
}

/// Upper bound on Gauss–Seidel sweeps for the Coulomb impulse (it stops when converged).
const PGS_SWEEPS: usize = 200;

/// Joint acceleration of the smooth dynamics (everything but Coulomb friction),
/// M⁻¹ (τ − C q̇ − g − F_v q̇), given M and C q̇ + g at `s`.
fn acceleration_of<A: JointDynamics<N> + ?Sized, const N: usize>(
    arm: &A,
    s: &ArmState<N>,
    m: SMatrix<f64, N, N>,
    bias: &SVector<f64, N>,
    tau: &SVector<f64, N>,
) -> Option<SVector<f64, N>> {
    let rhs = tau - bias - arm.joint_friction().viscous_torque(&s.qd);
    nalgebra::Cholesky::new(m).map(|c| c.solve(&rhs))
}

/// Advances `s` by `h` seconds from time `t`. `ext(t, state)` returns the external joint torque
/// (e.g. Jᵀ F_H or Jᵀ F_E), evaluated at every stage so that stiff contacts are resolved
/// within the step. Returns `None` if M(q) stops being positive definite (a diverged state).
pub fn step<A, E, const N: usize>(
    arm: &A,
    cfg: impl Into<StepConfig>,
    s: &ArmState<N>,
    t: f64,
    h: f64,
    input: &StepInput<N>,
    ext: E,
) -> Option<ArmState<N>>
where
    A: JointDynamics<N>,
    E: Fn(f64, &ArmState<N>) -> SVector<f64, N>,
{
    step_with(arm, cfg, s, t, h, input, |t, st: &ArmState<N>, _: &SMatrix<f64, N, N>| ext(t, st), None)
}

/// [`step`] for an external torque that needs the stage's joint inertia (`ext(t, state, M)`,
/// M computed once a stage for the dynamics and passed on), and whose first stage's value the
/// caller may know already: `first_ext`, when given, must be `ext(t, s, M(s.q))` — the read of
/// the same state at the same time computed it — and the step is then the same to the bit
/// with one evaluation of `ext` less.
#[allow(clippy::too_many_arguments)]
pub fn step_with<A, E, const N: usize>(
    arm: &A,
    cfg: impl Into<StepConfig>,
    s: &ArmState<N>,
    t: f64,
    h: f64,
    input: &StepInput<N>,
    ext: E,
    first_ext: Option<SVector<f64, N>>,
) -> Option<ArmState<N>>
where
    A: JointDynamics<N>,
    E: Fn(f64, &ArmState<N>, &SMatrix<f64, N, N>) -> SVector<f64, N>,
{
    let cfg: StepConfig = cfg.into();
    let sgn_friction = cfg.coulomb == CoulombModel::Sgn;
    let acc_given = |t: f64, st: &ArmState<N>, known: Option<SVector<f64, N>>| {
        let (m, bias) = arm.joint_mass_and_bias(&st.q, &st.qd);
        let mut tau = input.tau + known.unwrap_or_else(|| ext(t, st, &m));
        if sgn_friction {
            tau -= arm.joint_friction().coulomb_torque(&st.qd);
        }
        acceleration_of(arm, st, m, &bias, &tau)
    };
    let acc = |t: f64, st: &ArmState<N>| acc_given(t, st, None);
    let coulomb = |free: &ArmState<N>| {
        if sgn_friction {
            Some(SVector::zeros())
        } else {
            coulomb_velocity_change(arm, free, h)
        }
    };
    let next = match cfg.integrator {
        Integrator::Rk4 => {
            let k1v = acc_given(t, s, first_ext)?;
            let k1q = s.qd;
            let s2 = ArmState { q: s.q + k1q * (h / 2.0), qd: s.qd + k1v * (h / 2.0) };
            let k2v = acc(t + h / 2.0, &s2)?;
            let k2q = s2.qd;
            let s3 = ArmState { q: s.q + k2q * (h / 2.0), qd: s.qd + k2v * (h / 2.0) };
            let k3v = acc(t + h / 2.0, &s3)?;
            let k3q = s3.qd;
            let s4 = ArmState { q: s.q + k3q * h, qd: s.qd + k3v * h };
            let k4v = acc(t + h, &s4)?;
            let k4q = s4.qd;
            let smooth = ArmState {
                q: s.q + (k1q + k2q * 2.0 + k3q * 2.0 + k4q) * (h / 6.0),
                qd: s.qd + (k1v + k2v * 2.0 + k3v * 2.0 + k4v) * (h / 6.0),
            };
            let dv = coulomb(&smooth)?;
            // The friction impulse acts as a force constant over the step, whose displacement
            // is ½ h Δv. A joint that was at rest and stays stuck did not move at all: keep its
            // position exactly, so that sticking never creeps (the smooth stages let velocity-
            // dependent terms act on motion that friction in fact prevented).
            let mut q = smooth.q + dv * (h / 2.0);
            let qd = smooth.qd + dv;
            for i in 0..N {
                if s.qd[i] == 0.0 && qd[i] == 0.0 {
                    q[i] = s.q[i];
                }
            }
            ArmState { q, qd }
        }
        Integrator::SemiImplicitEuler => {
            let a = acc_given(t, s, first_ext)?;
            let free = ArmState { q: s.q, qd: s.qd + a * h };
            let dv = coulomb(&free)?;
            let qd = free.qd + dv;
            ArmState { q: s.q + qd * h, qd }
        }
    };
    next.is_finite().then_some(next)
}

/// Velocity change Δv = W λ from the Coulomb impulse, |λᵢ| ≤ F_cᵢ h, that brings the free
/// end-of-step velocity `free.qd` as close to rest as the bounds allow (per-joint maximal
/// dissipation).
pub fn coulomb_velocity_change<A: JointDynamics<N> + ?Sized, const N: usize>(
    arm: &A,
    free: &ArmState<N>,
    h: f64,
) -> Option<SVector<f64, N>> {
    let fr = arm.joint_friction();
    if !fr.has_coulomb() {
        return Some(SVector::zeros());
    }
    let w = crate::linalg::spd_inverse(&arm.joint_mass_matrix(&free.q))?;
    let bound = SVector::<f64, N>::from_fn(|i, _| fr.coulomb[i] * h);
    let mut lambda = SVector::<f64, N>::zeros();
    let mut v = free.qd;
    for _ in 0..PGS_SWEEPS {
        let mut moved = 0.0f64;
        for i in 0..N {
            if bound[i] == 0.0 {
                continue;
            }
            // Velocity of joint i without its own impulse, and the impulse that would stop it.
            let v_without = v[i] - w[(i, i)] * lambda[i];
            let new = (-v_without / w[(i, i)]).clamp(-bound[i], bound[i]);
            let delta = new - lambda[i];
            if delta != 0.0 {
                v += w.column(i) * delta;
                lambda[i] = new;
                moved = moved.max(delta.abs());
            }
        }
        if moved <= 1e-15 * bound.max() {
            break;
        }
    }
    // Gauss–Seidel converges only linearly on a strongly coupled W; finish exactly on the
    // active set it found: stuck joints (impulse strictly inside its bound) end at rest,
    // sliding joints keep their bound.
    let stuck = |i: usize, l: &SVector<f64, N>| bound[i] > 0.0 && l[i].abs() < bound[i];
    let mut a = SMatrix::<f64, N, N>::identity();
    let mut b = lambda;
    for i in 0..N {
        if stuck(i, &lambda) {
            b[i] = -free.qd[i];
            for j in 0..N {
                if stuck(j, &lambda) {
                    a[(i, j)] = w[(i, j)];
                } else {
                    a[(i, j)] = 0.0;
                    b[i] -= w[(i, j)] * lambda[j];
                }
            }
        }
    }
    if let Some(exact) = crate::linalg::solve(&a, &b) {
        if (0..N).all(|i| exact[i].abs() <= bound[i]) && exact.iter().all(|x| x.is_finite()) {
            lambda = exact;
        }
    }
    let mut dv = w * lambda;
    for i in 0..N {
        if stuck(i, &lambda) {
            dv[i] = -free.qd[i];
        }
    }
    Some(dv)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arm::Arm;

    use crate::wam2::{CoriolisForm, Wam2};
    use nalgebra::Vector2;

    /// A first stage's external torque handed in is that stage's, not an approximation: the
    /// step is the same to the bit as computing it, and a different value changes the step.
    #[test]
    fn a_known_first_stage_torque_gives_the_same_step_to_the_bit() {
        let arm = Wam2::thesis();
        let ext = |t: f64, st: &ArmState<2>, m: &SMatrix<f64, 2, 2>| -> SVector<f64, 2> {
            m * SVector::<f64, 2>::new((3.0 * t).sin() - st.q[0], st.qd[1].cos()) * 0.7
        };
        let input = StepInput { tau: SVector::<f64, 2>::new(0.4, -0.3) };
        for integrator in [Integrator::Rk4, Integrator::SemiImplicitEuler] {
            for coulomb in [CoulombModel::StickSlip, CoulombModel::Sgn] {
                let cfg = StepConfig { integrator, coulomb };
                for &(q, qd, t) in &[([-0.78, 1.74], [0.2, -0.9], 0.37), ([0.1, -2.0], [0.0, 0.0], 4.0)] {
                    let s = ArmState { q: SVector::from(q), qd: SVector::from(qd) };
                    let first = ext(t, &s, &arm.mass_matrix(&s.q));
                    let computed = step_with(&arm, cfg, &s, t, 1e-3, &input, ext, None).unwrap();
                    let given = step_with(&arm, cfg, &s, t, 1e-3, &input, ext, Some(first)).unwrap();
                    assert_eq!(format!("{computed:?}"), format!("{given:?}"), "{cfg:?}");
                    // (At rest, stick–slip friction holds the arm against either torque.)
                    if s.qd.norm() > 0.0 {
                        let off = step_with(&arm, cfg, &s, t, 1e-3, &input, ext, Some(first * 1.5)).unwrap();
                        assert_ne!(off, computed, "{cfg:?}: the given first stage was not used");
                    }
                }
            }
        }
    }

    fn no_ext(_: f64, _: &ArmState<2>) -> Vector2<f64> {
        Vector2::zeros()
    }

    fn energy_drift(arm: &Wam2, integrator: Integrator, rate: f64, seconds: f64) -> f64 {
        let mut s = ArmState { q: Wam2::start_pose(), qd: Vector2::new(2.0, -3.0) };
        let e0 = arm.kinetic_energy(&s);
        let h = 1.0 / rate;
        let input = StepInput { tau: Vector2::zeros() };
        let mut worst: f64 = 0.0;
        for k in 0..(seconds * rate) as usize {
            match step(arm, integrator, &s, k as f64 * h, h, &input, no_ext) {
                Some(next) => s = next,
                None => return f64::INFINITY,
            }
            worst = worst.max((arm.kinetic_energy(&s) - e0).abs() / e0);
        }
        worst
    }

    /// Friction and input off: the consistent model conserves kinetic energy to RK4's
    /// truncation error (measured 8e-13 relative over 10 s at 1 kHz, spinning at ~3 rad/s;
    /// asserted below 1e-10).
    #[test]
    fn consistent_wam_conserves_energy_with_rk4() {
        let arm = Wam2::thesis().without_friction();
        let drift = energy_drift(&arm, Integrator::Rk4, 1000.0, 10.0);
        assert!(drift < 1e-10, "relative energy drift {drift:e}");
    }

    /// Semi-implicit Euler does not conserve energy exactly for a configuration-dependent
    /// inertia, but its error stays bounded (no drift: measured 0.97 % at 1 kHz over 10 s) and
    /// is first order in h (0.096 % at 10 kHz).
    #[test]
    fn semi_implicit_euler_energy_error_is_bounded_and_first_order() {
        let arm = Wam2::thesis().without_friction();
        let coarse = energy_drift(&arm, Integrator::SemiImplicitEuler, 1000.0, 10.0);
        let fine = energy_drift(&arm, Integrator::SemiImplicitEuler, 10_000.0, 10.0);
        assert!(coarse < 2e-2, "relative energy error {coarse:e} at 1 kHz");
        assert!(fine < coarse / 5.0, "not first order: {coarse:e} at 1 kHz, {fine:e} at 10 kHz");
    }

    /// The printed (4.71) Coriolis terms make the same unforced arm change its energy by far more
    /// than any integrator error: it gains energy until the state overflows within 10 s (at 1 and
    /// 10 kHz alike); asserted as a change of more than 5 %.
    #[test]
    fn printed_wam_does_not_conserve_energy() {
        let arm = Wam2::thesis().without_friction().with_coriolis(CoriolisForm::Printed);
        let drift = energy_drift(&arm, Integrator::Rk4, 1000.0, 10.0);
        assert!(drift > 0.05, "printed model unexpectedly conserves energy: {drift:e}");
    }

    /// Below the Coulomb level the arm sticks exactly (no creep, no chatter); above it, it
    /// slides. Checked at 1, 10 and 20 kHz.
    #[test]
    fn coulomb_friction_sticks_and_slips_at_every_rate() {
        let arm = Wam2::thesis();
        for &rate in &[1000.0, 10_000.0, 20_000.0] {
            let h = 1.0 / rate;
            for integrator in [Integrator::Rk4, Integrator::SemiImplicitEuler] {
                let q0 = Wam2::start_pose();
                let mut s = ArmState::at_rest(q0);
                let stick = StepInput { tau: Vector2::new(5.0, -2.0) };
                for k in 0..(rate as usize) {
                    s = step(&arm, integrator, &s, k as f64 * h, h, &stick, no_ext).unwrap();
                }
                assert!((s.q - q0).norm() < 1e-12 && s.qd.norm() < 1e-12, "crept: {:?}", s);
                let slide = StepInput { tau: Vector2::new(12.0, 0.0) };
                for k in 0..(rate as usize / 10) {
                    s = step(&arm, integrator, &s, k as f64 * h, h, &slide, no_ext).unwrap();
                }
                assert!(s.qd[0] > 0.05, "did not slide at {rate} Hz: {:?}", s);
                assert!(s.is_finite());
            }
        }
    }

    /// Released from a spin with no input, friction brings the arm to rest — exactly, not to
    /// a chattering ±ε — and never adds energy on the way.
    #[test]
    fn coulomb_friction_only_dissipates() {
        let arm = Wam2::thesis();
        let h = 1e-3;
        let mut s = ArmState { q: Wam2::start_pose(), qd: Vector2::new(3.0, -4.0) };
        let mut e = arm.kinetic_energy(&s);
        for k in 0..2000 {
            s = step(&arm, Integrator::Rk4, &s, k as f64 * h, h, &StepInput { tau: Vector2::zeros() }, no_ext).unwrap();
            let e2 = arm.kinetic_energy(&s);
            assert!(e2 <= e + 1e-12, "energy rose at step {k}: {e} -> {e2}");
            e = e2;
        }
        assert_eq!(s.qd, Vector2::zeros());
    }
}
