//! The claims of the thesis' Theorems 1–4, reproduced in simulation with numbers.
//!
//! Every bound below was measured first (see docs/STABILITY.md for the same runs across servo
//! rates) and then stated with a margin of 2–5× — tight enough that a regression in a law, a
//! plant or the discretization fails them. Run in release mode: these simulate minutes of
//! servo time.

use nalgebra::{Matrix2, Vector2};
use teleop_core::sim::{self, scenario, LawConfig, Scenario, Summary, Tick};
use teleop_plants::environment::Environment;
use teleop_plants::operator::{ForceProfile, HandTarget, Operator};

fn builtin(name: &str) -> Scenario {
    Scenario::from_toml(scenario::builtin(name).expect("built-in scenario")).expect("valid")
}

fn run(sc: &Scenario) -> (Summary, Vec<Tick>) {
    let mut ticks = Vec::new();
    let s = sim::run(sc, |t| ticks.push(*t), |_| {});
    assert!(s.completed(), "{} stopped early: {:?}", sc.name, s.stopped_early);
    (s, ticks)
}

fn norm(v: [f64; 2]) -> f64 {
    Vector2::from(v).norm()
}

/// Theorem 3 (UMIF, γ = 1): e₁₁ → 0 (tracking) and e₁₂ → 0 (coordination), and ξ₁ settles on
/// the circle (4.76). Measured at 1 kHz: tail max ‖e₁₁‖ 1.6e-4 m, ‖e₁₂‖ 2.4e-4 m, ξ₁ at
/// 0.2001 ± 0.0001 m from the centre.
#[test]
fn umif_with_assist_coordinates_tracks_and_draws_the_circle() {
    let (s, ticks) = run(&builtin("umif-assist"));
    assert!(s.e11_max_tail < 5e-4, "tail ‖e11‖ {:e}", s.e11_max_tail);
    assert!(s.e12_max_tail < 1e-3, "tail ‖e12‖ {:e}", s.e12_max_tail);
    assert!((s.xi_radius_mean_tail - 0.2).abs() < 1e-3, "ξ₁ radius {}", s.xi_radius_mean_tail);
    assert!(s.xi_radius_std_tail < 1e-3, "ξ₁ radius spread {}", s.xi_radius_std_tail);
    // Convergence, not just smallness: the last second is better than the first.
    let early = ticks.iter().take(1000).map(|t| norm(t.e12)).fold(0.0, f64::max);
    let late = ticks.iter().rev().take(1000).map(|t| norm(t.e12)).fold(0.0, f64::max);
    assert!(late < early, "‖e12‖ did not decrease: first s {early:e}, last s {late:e}");
    // The master and slave both follow ξ₁ round the circle: their own radii match too.
    let last = ticks.last().unwrap();
    for x in [last.x_m, last.x_s] {
        let r = (Vector2::from(x) - Vector2::new(0.5, -0.2)).norm();
        assert!((r - 0.2).abs() < 2e-3, "arm at radius {r}");
    }
}

/// The assist's purpose, with a trainee whose hand (5 N/m) tries to draw a smaller circle off
/// centre: with γ = 1 the desired path ends near the assist's 0.2 m circle (measured
/// 0.191 ± 0.013 m from its centre over the last 10 s); with γ = 0 it follows the hand's
/// (0.095 ± 0.020 m).
#[test]
fn umif_assist_keeps_a_trainee_on_the_circle() {
    let (on, _) = run(&builtin("umif-trainee-assist"));
    let (off, _) = run(&builtin("umif-trainee-noassist"));
    assert!((on.xi_radius_mean_tail - 0.2).abs() < 0.02 && on.xi_radius_std_tail < 0.03, "assist on: {on}");
    assert!(off.xi_radius_mean_tail < 0.15, "assist off still on the circle: {off}");
    for s in [&on, &off] {
        assert!(s.e11_max_tail < 1e-3 && s.e12_max_tail < 1e-3, "{s}");
    }
}

/// Theorem 4 (UMIF, γ = 0) with a hand on the master: the passivity integral (4.6) stays
/// bounded below — its minimum over the second half of a 30 s run is no lower than over the
/// first half (no drift), and small.
#[test]
fn umif_without_assist_is_passive() {
    let mut sc = builtin("umif-noassist");
    sc.run.duration = 30.0;
    sc.operator = hand_tracing_a_circle(200.0);
    let (s, ticks) = run(&sc);
    assert_passive(&s, &ticks);
    assert!(s.e12_max_tail < 2e-3, "coordination lost: {:e}", s.e12_max_tail);
}

/// Theorem 2 (MIF, γ = 0) with a hand on the master: the same passivity property.
#[test]
fn mif_without_assist_is_passive() {
    let mut sc = builtin("mif-noassist");
    sc.run.duration = 30.0;
    sc.operator = hand_tracing_a_circle(20.0);
    let (s, ticks) = run(&sc);
    assert_passive(&s, &ticks);
}

/// The thesis: "the passivity objective is not met when the user assist mechanism is
/// enabled". A relaxed hand on the handle (a pure damper, 5 N·s/m) while the assist drives it
/// round the circle absorbs energy without bound: the integral (4.6) keeps falling, roughly
/// linearly (≈ −B v² t with v = c₀ = 0.2 m/s, i.e. −0.2 J/s).
#[test]
fn assist_on_is_not_passive() {
    let mut sc = builtin("umif-assist");
    sc.run.duration = 30.0;
    sc.operator = Operator::SpringDamper { stiffness: 0.0, damping: 5.0, target: HandTarget::Hold, push: None };
    sc.environment = Environment::default();
    let (_, ticks) = run(&sc);
    let at = |sec: f64| ticks[(sec * sc.run.rate_hz) as usize].passivity;
    assert!(at(29.9) < at(20.0) && at(20.0) < at(10.0), "∫: {} {} {}", at(10.0), at(20.0), at(29.9));
    let slope = (at(29.9) - at(10.0)) / 19.9;
    assert!((-0.3..-0.1).contains(&slope), "∫ falls at {slope} J/s, expected ≈ −0.2");
}

/// Theorem 1 (MIF) with the tuned gains, γ = 1: coordination and tracking below the bounds
/// measured (tail max ‖e₁₁‖ 6.3e-4 m, ‖e₁₂‖ 5.5e-4 m at 1 kHz) and ξ near the circle despite
/// the (4.75) forcing at the target's resonance (0.212 ± 0.018 m).
#[test]
fn mif_with_assist_coordinates_and_tracks() {
    let (s, _) = run(&builtin("mif-assist"));
    assert!(s.e11_max_tail < 2e-3, "tail ‖e11‖ {:e}", s.e11_max_tail);
    assert!(s.e12_max_tail < 2e-3, "tail ‖e12‖ {:e}", s.e12_max_tail);
    assert!((s.xi_radius_mean_tail - 0.2).abs() < 0.03, "ξ radius {}", s.xi_radius_mean_tail);
}

/// The seed's MIF gains do not deliver Theorem 1 in this simulation (they violate its
/// α₁, α₂ > 2 and fall far short of (4.39)): decimetre tail errors, recorded here so that the
/// claim in docs/DESIGN.md stays true.
#[test]
fn mif_seed_gains_leave_decimetre_errors() {
    let mut sc = builtin("mif-assist");
    sc.law = match sc.law {
        LawConfig::Mif { assist, m_t, b_t, k_t, .. } => {
            LawConfig::Mif { assist, ks: 10.0, beta: 3.0, alpha1: 1.5, alpha2: 1.0, m_t, b_t, k_t }
        }
        other => other,
    };
    let (s, _) = run(&sc);
    assert!(s.e11_max_tail > 0.1, "seed gains unexpectedly track: {:e}", s.e11_max_tail);
}

/// With the environment force off, the MIF target (4.20) under γ = 1 is the pure velocity
/// field flow: ξ settles exactly on the circle, and master and slave follow it within 2 mm.
#[test]
fn mif_assist_without_forcing_settles_on_the_circle() {
    let mut sc = builtin("mif-assist");
    sc.environment = Environment::default();
    let (s, _) = run(&sc);
    assert!((s.xi_radius_mean_tail - 0.2).abs() < 1e-4, "ξ radius {}", s.xi_radius_mean_tail);
    assert!(s.xi_radius_std_tail < 1e-4);
    assert!(s.e11_max_tail < 2e-3 && s.e12_max_tail < 2e-3, "{s}");
}

/// MIF impedance (4.25): a constant hand force F displaces the target to ξ₀ + K_T⁻¹F at rest,
/// and the master follows it there.
#[test]
fn mif_constant_force_displaces_the_target_by_kt_inverse_f() {
    let mut sc = builtin("mif-noassist");
    sc.environment = Environment::default();
    sc.run.duration = 30.0;
    let f = [0.03, -0.02];
    sc.operator = Operator::Force { profile: ForceProfile::Constant { force: f, start: 0.0, end: None, ramp: 1.0 } };
    if let LawConfig::Mif { k_t, .. } = &mut sc.law {
        *k_t = [1.0, 2.0];
    }
    let (_, ticks) = run(&sc);
    let (first, last) = (ticks[0], *ticks.last().unwrap());
    let moved = Vector2::from(last.xi) - Vector2::from(first.xi);
    let predicted = Vector2::new(f[0] / 1.0, f[1] / 2.0);
    assert!((moved - predicted).norm() < 0.01 * predicted.norm(), "moved {moved}, predicted {predicted}");
    assert!((Vector2::from(last.x_m) - Vector2::from(last.xi)).norm() < 2e-3, "master did not follow");
}

/// UMIF impedance (4.52): the observer converges to the true force, F̂ → F̄ = [F_H; 0] with
/// F_E off, and the target settles where (4.49) puts it at rest:
/// K_T λ = M_T M̄⁻¹ F̂, whose master part is ξ₁ − ξ₁(t₀) = K_T⁻¹ M_T M₁⁻¹ F_H
/// (M̄⁻¹ = [M₁⁻¹ M₁⁻¹; M₁⁻¹ M₁⁻¹ + M₂⁻¹], so F_E does not enter ξ₁).
#[test]
fn umif_constant_force_is_observed_and_displaces_the_target_as_predicted() {
    let mut sc = builtin("umif-noassist");
    sc.environment = Environment::default();
    sc.run.duration = 10.0;
    let f = [0.4, -0.3];
    sc.operator = Operator::Force { profile: ForceProfile::Constant { force: f, start: 0.0, end: None, ramp: 0.5 } };
    let (_, ticks) = run(&sc);
    // The sign feedback of (4.61) makes F̂ fluctuate around F̄ (std 0.11 N at 1 kHz, a
    // discrete-time limit cycle); its mean over the last 4 s is the estimate.
    let tail = &ticks[ticks.len() - 4000..];
    let mean = |f: &dyn Fn(&Tick) -> f64| tail.iter().map(f).sum::<f64>() / tail.len() as f64;
    let f_hat: Vec<f64> = (0..4).map(|i| mean(&|t: &Tick| t.f_hat[i])).collect();
    let err1 = (Vector2::new(f_hat[0], f_hat[1]) - Vector2::from(f)).norm();
    assert!(err1 < 0.02 * Vector2::from(f).norm(), "mean F̂₁ = {f_hat:?}, F_H = {f:?}");
    assert!(Vector2::new(f_hat[2], f_hat[3]).norm() < 0.02 * Vector2::from(f).norm(), "mean F̂₂ = {f_hat:?}");
    // Predict with the master's task inertia at its final pose.
    let last = *ticks.last().unwrap();
    let arm = sc.master.arm();
    let st = teleop_plants::ArmState::at_rest(Vector2::from(last.q_m));
    let m1: Matrix2<f64> = teleop_plants::TaskModel::of(&arm, &st).unwrap().m_x;
    let (m_t, k_t) = (0.5, 8.0);
    let predicted = m1.try_inverse().unwrap() * Vector2::from(f) * (m_t / k_t);
    let xi_mean = Vector2::new(mean(&|t: &Tick| t.xi[0]), mean(&|t: &Tick| t.xi[1]));
    let moved = xi_mean - Vector2::from(ticks[0].xi);
    assert!((moved - predicted).norm() < 0.01 * predicted.norm(), "moved {moved}, predicted {predicted}");
}

/// Virtual environment, MIF: a stiff wall across the circle is felt — F_E pushes the target
/// back, the slave stays within 2 cm of the wall surface (penalty penetration ≈ F_E / 2000 N/m)
/// and coordination holds throughout the contact (‖e₁₂‖ < 1 mm).
#[test]
fn mif_wall_is_felt_and_not_penetrated() {
    let (s, ticks) = run(&builtin("mif-wall"));
    let deepest = ticks.iter().map(|t| t.x_s[0] - 0.65).fold(f64::NEG_INFINITY, f64::max);
    let contacts = ticks.iter().filter(|t| t.f_e[0] < -1.0).count();
    assert!(contacts > 1000, "the slave touched the wall for only {contacts} ticks");
    assert!(deepest < 0.02, "penetrated {deepest} m");
    assert!(ticks.iter().map(|t| t.xi[0]).fold(f64::NEG_INFINITY, f64::max) < 0.70, "target went through the wall");
    assert!(s.e12_max_tail < 1e-3, "coordination lost in contact: {:e}", s.e12_max_tail);
}

/// Virtual environment, UMIF: as (4.49) is printed, the environment force never reaches the
/// master's target — the drive of ξ₁ is (M̄⁻¹F̂)₁ = M₁⁻¹(F̂₁ + F̂₂) and F̄₁ + F̄₂ = F_H — so a
/// wall in the slave's path is not felt: the master follows the assist through it, the observer
/// sees the wall (F̂ ≈ [F_E; −F_E]) and the slave is held back by it, opening the coordination
/// error. This pins down the structural finding reported in docs/DESIGN.md.
#[test]
fn umif_environment_force_does_not_reach_the_master() {
    let free = run(&builtin("umif-assist")).1;
    let mut sc = builtin("umif-assist");
    sc.environment.contacts.push(teleop_plants::environment::Contact::Wall {
        point: [0.65, 0.0],
        normal: [-1.0, 0.0],
        stiffness: 2000.0,
        damping: 20.0,
    });
    sc.environment.thesis_force = None;
    let (_, walled) = run(&sc);
    // The master goes past the wall as if it were not there…
    let master_past = walled.iter().map(|t| t.x_m[0]).fold(f64::NEG_INFINITY, f64::max);
    assert!(master_past > 0.69, "the master felt the wall: max x {master_past}");
    // …while the slave is held near the wall surface…
    let slave_past = walled.iter().map(|t| t.x_s[0]).fold(f64::NEG_INFINITY, f64::max);
    assert!(slave_past < 0.68, "slave at {slave_past}");
    let worst_e12 = walled.iter().map(|t| norm(t.e12)).fold(0.0, f64::max);
    assert!(worst_e12 > 0.01, "coordination unexpectedly kept: {worst_e12}");
    // …and the observer sees the wall force on both halves, F̂ ≈ [F_E; −F_E].
    let hard: Vec<&Tick> = walled.iter().filter(|t| t.f_e[0] < -10.0).collect();
    assert!(hard.len() > 500, "{} ticks in hard contact", hard.len());
    let mean = |f: &dyn Fn(&Tick) -> f64| hard.iter().map(|t| f(t)).sum::<f64>() / hard.len() as f64;
    let (fe, fh0, fh2) = (mean(&|t| t.f_e[0]), mean(&|t| t.f_hat[0]), mean(&|t| t.f_hat[2]));
    assert!((fh0 - fe).abs() < 0.1 * fe.abs() && (fh2 + fe).abs() < 0.1 * fe.abs(), "F_E {fe}, F̂ {fh0}, {fh2}");
    // Without the wall the same master path (to within the observer's chatter).
    let n = free.len().min(walled.len());
    let dev = (0..n).map(|k| (Vector2::from(free[k].x_m) - Vector2::from(walled[k].x_m)).norm()).fold(0.0, f64::max);
    assert!(dev < 5e-3, "the master's path changed by {dev} m");
}

/// The UMIF default holds at every servo rate from 1 to 20 kHz, and its tail errors shrink as
/// the rate grows (the discretization error is what remains).
#[test]
fn umif_is_stable_from_1_to_20_khz() {
    let mut prev = f64::INFINITY;
    for rate in [1000.0, 2000.0, 5000.0, 10_000.0, 20_000.0] {
        let mut sc = builtin("umif-assist");
        sc.run.rate_hz = rate;
        sc.run.duration = 10.0;
        let (s, _) = run(&sc);
        assert!(s.e12_max_tail < 1e-3, "{rate} Hz: {:e}", s.e12_max_tail);
        assert!(s.e12_max_tail < prev, "{rate} Hz: error did not shrink ({:e} ≥ {prev:e})", s.e12_max_tail);
        prev = s.e12_max_tail;
    }
}

/// The contour is a plug-in: with an ellipse (semi-axes 0.22 × 0.14 m, tilted 0.5 rad) in
/// place of the circle, the UMIF assist draws the ellipse — ξ₁ ends within 1 mm of the curve
/// (distance |f| / ‖∇f‖) and keeps moving along it.
#[test]
fn umif_assist_follows_an_ellipse_too() {
    let mut sc = builtin("umif-assist");
    sc.field.contour = teleop_core::laws::Contour::Ellipse { centre: [0.5, -0.2], semi_axes: [0.22, 0.14], angle: 0.5 };
    let (s, ticks) = run(&sc);
    let tail = &ticks[ticks.len() - 5000..];
    let worst = tail.iter().map(|t| sc.field.contour.distance_estimate(&Vector2::from(t.xi))).fold(0.0, f64::max);
    assert!(worst < 1e-3, "ξ₁ up to {worst} m off the ellipse");
    let travelled: f64 = tail.windows(2).map(|w| (Vector2::from(w[1].xi) - Vector2::from(w[0].xi)).norm()).sum();
    assert!((travelled / 5.0 - 0.2).abs() < 0.02, "speed along the ellipse {} m/s, c₀ = 0.2", travelled / 5.0);
    assert!(s.e12_max_tail < 1e-3, "{s}");
}

/// Deterministic replay: the same scenario gives the same ticks bit for bit.
#[test]
fn sessions_are_deterministic() {
    let mut sc = builtin("umif-assist");
    sc.run.duration = 2.0;
    let (_, a) = run(&sc);
    let (_, b) = run(&sc);
    assert_eq!(a.len(), b.len());
    assert!(a.iter().zip(&b).all(|(x, y)| x == y), "two runs of one scenario differ");
}

/// (4.6) bounded below: the integral never goes below −0.05 J, and its minimum over the second
/// half of the run is no lower than over the first (no downward drift).
fn assert_passive(s: &Summary, ticks: &[Tick]) {
    let half = ticks.len() / 2;
    let min_first = ticks[..half].iter().map(|t| t.passivity).fold(f64::INFINITY, f64::min);
    let min_second = ticks[half..].iter().map(|t| t.passivity).fold(f64::INFINITY, f64::min);
    assert!(s.passivity_min > -0.05, "∫ went down to {} J", s.passivity_min);
    assert!(min_second >= min_first - 1e-3, "∫ drifts down: {min_first} then {min_second}");
}

/// A hand that tries to trace a circle of its own (offset and smaller than the assist's):
/// what a trainee does. Stiffness in N/m.
fn hand_tracing_a_circle(stiffness: f64) -> Operator {
    Operator::SpringDamper {
        stiffness,
        damping: 0.1 * stiffness,
        target: HandTarget::Circle { centre: [0.55, -0.15], radius: 0.05, period: 6.0, phase: 0.0 },
        push: None,
    }
}

// ── Theorems 1–4 in three dimensions ────────────────────────────────────────────────────────
//
// The same properties, with the 3-DOF desk device as master and the 4-DOF WAM as slave
// (`teleop_core::spatial`), n = 3. Measured first at 1 kHz, stated with a margin of 2–5×.

mod in_3d {
    use nalgebra::{SVector, Vector3};
    use teleop_core::spatial::scenario::{Law3Config, Scenario3, BUILTIN};
    use teleop_core::spatial::{Summary3, Tick3};
    use teleop_plants::spatial::operator::{ForceProfile3, HandTarget3, Operator3};
    use teleop_plants::spatial::SpatialTaskModel;

    fn builtin(name: &str) -> Scenario3 {
        let text = BUILTIN.iter().find(|(n, _)| *n == name).expect("a built-in 3-D scenario").1;
        Scenario3::from_toml(text).expect("valid")
    }

    fn run(sc: &Scenario3) -> (Summary3, Vec<Tick3>) {
        let mut ticks = Vec::new();
        let s = teleop_core::task::run::<teleop_core::spatial::task::Teleop3>(sc, |t| ticks.push(*t));
        assert!(s.completed(), "{} stopped early: {:?}", sc.name, s.error);
        (s, ticks)
    }

    fn set_assist(sc: &mut Scenario3, on: bool) {
        match &mut sc.law {
            Law3Config::Mif { assist, .. } | Law3Config::Umif { assist, .. } => *assist = on,
        }
    }

    fn tail<'a>(sc: &Scenario3, ticks: &'a [Tick3], secs: f64) -> &'a [Tick3] {
        &ticks[ticks.len() - (secs * sc.run.rate_hz) as usize..]
    }

    fn mean_distance(sc: &Scenario3, ticks: &[Tick3]) -> f64 {
        ticks.iter().map(|t| sc.contour().distance(&Vector3::from(t.xi))).sum::<f64>() / ticks.len() as f64
    }

    /// A hand tracing a level 3 cm circle of its own, off the assist's: stiffness in N/m.
    fn hand_tracing_a_circle(stiffness: f64) -> Operator3 {
        Operator3::SpringDamper {
            stiffness,
            damping: 0.1 * stiffness,
            target: HandTarget3::Circle {
                centre: [0.64, 0.01, 0.21],
                normal: [0.0, 0.0, 1.0],
                radius: 0.03,
                period: 6.0,
                phase: 0.0,
            },
            push: None,
        }
    }

    /// Theorem 3 in 3-D (UMIF, γ = 1): coordination and tracking, and ξ₁ on the tilted circle.
    /// Measured: tail max ‖e₁₂‖ 0.28 mm, ‖e₁₁‖ 0.27 mm, ξ₁ within 0.32 mm of the circle (mean
    /// 0.09 mm) — the 1 mm coordination bound, headless.
    #[test]
    fn umif_3d_coordinates_tracks_and_draws_the_tilted_circle() {
        let sc = builtin("umif-3d-circle");
        let (s, ticks) = run(&sc);
        assert!(s.tail_max_coordination < 1e-3, "tail ‖e12‖ {:e}", s.tail_max_coordination);
        assert!(s.tail_max_tracking < 1e-3, "tail ‖e11‖ {:e}", s.tail_max_tracking);
        assert!(s.tail_max_contour_distance < 1e-3, "ξ₁ off the circle by {:e}", s.tail_max_contour_distance);
        assert!(mean_distance(&sc, tail(&sc, &ticks, 5.0)) < 3e-4);
        // It goes round: in the tail ξ₁ covers the circle's whole height range in z.
        let z = tail(&sc, &ticks, 5.0).iter().map(|t| t.xi[2]);
        let span = z.clone().fold(f64::NEG_INFINITY, f64::max) - z.fold(f64::INFINITY, f64::min);
        assert!(span > 0.03, "ξ₁ spans {span} m in z; the tilted circle spans 0.035");
    }

    /// Theorem 1 in 3-D (MIF, γ = 1) on a surface: the tool traces the circle on the table
    /// pressing with the operator's 1 N, sliding against friction. Measured over the last 5 s:
    /// mean F_E,z 0.996 N, tangential 0.199 N (μ f_n, μ = 0.2), the tool 0.9–1.2 mm into the
    /// table, ξ within 0.2 mm of the circle, ‖e₁₂‖ ≤ 0.2 mm.
    #[test]
    fn mif_3d_traces_the_table_carrying_the_push_against_friction() {
        let sc = builtin("mif-3d-surface");
        let (s, ticks) = run(&sc);
        let last = tail(&sc, &ticks, 5.0);
        let n = last.len() as f64;
        let fz = last.iter().map(|t| t.f_e[2]).sum::<f64>() / n;
        let ft = last.iter().map(|t| t.f_e[0].hypot(t.f_e[1])).sum::<f64>() / n;
        assert!((fz - 1.0).abs() < 0.02, "the table carries {fz} N of the 1 N push");
        assert!((ft - 0.2 * fz).abs() < 0.01, "friction {ft} N, μ f_n = {}", 0.2 * fz);
        assert!(last.iter().all(|t| (0.0..3e-3).contains(&t.depth)), "the tool left the table or sank");
        assert!(s.tail_max_contour_distance < 1e-3, "ξ off the circle by {:e}", s.tail_max_contour_distance);
        assert!(s.tail_max_coordination < 1e-3, "tail ‖e12‖ {:e}", s.tail_max_coordination);
    }

    /// Without the arms' own gravity compensation the seed's MIF gains cannot hold the WAM's
    /// weight: the tool sinks 0.1 m into the table and the run stops at a singularity within
    /// a second (docs/STABILITY.md, "Three dimensions"; why mif-3d-surface compensates).
    #[test]
    fn mif_3d_without_gravity_compensation_fails() {
        let mut sc = builtin("mif-3d-surface");
        sc.master.gravity_compensation = false;
        sc.slave.gravity_compensation = false;
        let s = teleop_core::task::run::<teleop_core::spatial::task::Teleop3>(&sc, |_| {});
        assert!(s.error.is_some() && s.duration < 1.0, "MIF held the WAM's weight: {s}");
        assert!(s.max_depth > 0.05, "sank only {} m", s.max_depth);
    }

    /// Through F_E the table is a 1 kN/m spring on the MIF target; with the seed's target
    /// damping B_T = I (the scenario uses 60 I) the target is thrown off it and the run stops
    /// within 2 s (measured: 1.87 s, the desk device pulled out to a singularity).
    #[test]
    fn mif_3d_with_the_seeds_target_damping_is_thrown_off_the_table() {
        let mut sc = builtin("mif-3d-surface");
        if let Law3Config::Mif { b_t, .. } = &mut sc.law {
            *b_t = [1.0; 3];
        }
        let s = teleop_core::task::run::<teleop_core::spatial::task::Teleop3>(&sc, |_| {});
        assert!(s.error.as_deref().is_some_and(|e| e.contains("singularity")) && s.duration < 2.0, "{s}");
    }

    /// The assist keeps a 3-D trainee near the circle: with γ = 1 the target's mean distance
    /// from it over the last 10 s is half what it is with γ = 0 (measured 17.5 vs 33 mm).
    #[test]
    fn the_3d_assist_keeps_a_trainee_near_the_circle() {
        let on = builtin("trainee-3d");
        let mut off = on.clone();
        set_assist(&mut off, false);
        let (s_on, t_on) = run(&on);
        let (s_off, t_off) = run(&off);
        let (d_on, d_off) = (mean_distance(&on, tail(&on, &t_on, 10.0)), mean_distance(&off, tail(&off, &t_off, 10.0)));
        assert!(d_on < 0.6 * d_off, "assist on {d_on} m, off {d_off} m");
        for s in [&s_on, &s_off] {
            assert!(s.tail_max_coordination < 1e-3 && s.tail_max_tracking < 1e-3, "{s}");
        }
    }

    /// Theorems 2 and 4 in 3-D (γ = 0): with a hand tracing a circle of its own, the passivity
    /// integral (4.6) never goes below zero and does not drift down (measured: it rises to
    /// 0.035 J for UMIF and 0.19 J for MIF in 30 s).
    #[test]
    fn both_laws_without_assist_are_passive_in_3d() {
        for name in ["umif-3d-circle", "mif-3d-surface"] {
            let mut sc = builtin(name);
            sc.run.duration = 30.0;
            sc.environment = Default::default();
            sc.operator = hand_tracing_a_circle(20.0);
            set_assist(&mut sc, false);
            let (s, ticks) = run(&sc);
            let half = ticks.len() / 2;
            let min = |t: &[Tick3]| t.iter().map(|t| t.passivity).fold(f64::INFINITY, f64::min);
            assert!(s.passivity_min > -0.01, "{name}: ∫ went down to {} J", s.passivity_min);
            assert!(min(&ticks[half..]) >= min(&ticks[..half]) - 1e-3, "{name}: ∫ drifts down");
            assert!(s.tail_max_coordination < 2e-3, "{name}: coordination lost, {:e}", s.tail_max_coordination);
        }
    }

    /// (4.25) in 3-D: a constant hand force displaces the MIF target by K_T⁻¹F at rest (K_T =
    /// diag(1, 2, 4)), and the master follows it there (measured: to 1e-8 m of the prediction).
    #[test]
    fn mif_3d_constant_force_displaces_the_target_by_kt_inverse_f() {
        let mut sc = builtin("mif-3d-surface");
        sc.environment = Default::default();
        sc.run.duration = 30.0;
        if let Law3Config::Mif { assist, k_t, b_t, .. } = &mut sc.law {
            (*assist, *k_t, *b_t) = (false, [1.0, 2.0, 4.0], [1.0; 3]);
        }
        let f = [0.03, -0.02, 0.04];
        sc.operator =
            Operator3::Force { profile: ForceProfile3::Constant { force: f, start: 0.0, end: None, ramp: 1.0 } };
        let (_, ticks) = run(&sc);
        let last = ticks.last().unwrap();
        let moved = Vector3::from(last.xi) - Vector3::from(ticks[0].xi);
        let predicted = Vector3::new(f[0], f[1] / 2.0, f[2] / 4.0);
        assert!((moved - predicted).norm() < 0.01 * predicted.norm(), "moved {moved}, predicted {predicted}");
        assert!((Vector3::from(last.x_m) - Vector3::from(last.xi)).norm() < 1e-3, "the master did not follow");
    }

    /// (4.52) in 3-D: the UMIF target settles where K_T λ = M_T M̄⁻¹ F̂ puts it, its master part
    /// ξ₁ − ξ₁(t₀) = K_T⁻¹ M_T M₁⁻¹ F_H with the desk device's task inertia M₁ — the observer
    /// has found F_H (measured: within 0.04 % of the prediction).
    #[test]
    fn umif_3d_constant_force_displaces_the_target_as_predicted() {
        let mut sc = builtin("umif-3d-circle");
        sc.run.duration = 10.0;
        set_assist(&mut sc, false);
        let f = [0.02, -0.015, 0.01];
        sc.operator =
            Operator3::Force { profile: ForceProfile3::Constant { force: f, start: 0.0, end: None, ramp: 0.5 } };
        let (_, ticks) = run(&sc);
        let last = ticks.last().unwrap();
        let st = teleop_plants::ArmState::at_rest(SVector::<f64, 3>::from(last.q_m));
        let m1 = SpatialTaskModel::of(&sc.master.chain::<3>(), &st).unwrap().m_x;
        let predicted = m1.try_inverse().unwrap() * Vector3::from(f) * (0.5 / 8.0);
        let window = tail(&sc, &ticks, 4.0);
        let xi = window.iter().fold(Vector3::zeros(), |a, t| a + Vector3::from(t.xi)) / window.len() as f64;
        let moved = xi - Vector3::from(ticks[0].xi);
        assert!((moved - predicted).norm() < 0.01 * predicted.norm(), "moved {moved}, predicted {predicted}");
    }

    /// The contour is a plug-in in 3-D too: with a closed path tube (a spline through four
    /// points) in place of the circle, the UMIF assist draws the path — ξ₁ ends within 1 mm of
    /// the spline and moves along it at c₀ — and the arms still coordinate.
    #[test]
    fn umif_3d_assist_follows_a_path_tube() {
        use teleop_core::laws::SpatialContour;
        let mut sc = builtin("umif-3d-circle");
        let points = vec![[0.65, -0.05, 0.2], [0.7, 0.0, 0.23], [0.65, 0.05, 0.24], [0.6, 0.0, 0.21]];
        sc.field.contour = SpatialContour::Path { points: points.try_into().unwrap(), closed: true, radius: 0.05 };
        let (s, ticks) = run(&sc);
        let window = tail(&sc, &ticks, 5.0);
        let worst = window.iter().map(|t| sc.contour().distance(&Vector3::from(t.xi))).fold(0.0, f64::max);
        assert!(worst < 1e-3, "ξ₁ up to {worst} m off the path");
        let travelled: f64 = window.windows(2).map(|w| (Vector3::from(w[1].xi) - Vector3::from(w[0].xi)).norm()).sum();
        let c0 = sc.field.c0;
        assert!((travelled / 5.0 - c0).abs() < 0.1 * c0, "speed along the path {} m/s, c₀ = {c0}", travelled / 5.0);
        assert!(s.tail_max_coordination < 1e-3, "{s}");
    }

    /// Near a singularity the task model is refused and the session stops with the reason
    /// named, never commanding unbounded forces: a hand pulls the desk device toward a point
    /// past its reach, its arm straightens, and the run ends "singular" with the commanded
    /// forces within the device's 3.3 N (measured 1.5 N). With the old 1e-3 margin the same
    /// run commanded 578 N and its joints ran away first.
    #[test]
    fn a_3d_arm_pulled_past_its_reach_stops_as_singular() {
        let mut sc = builtin("umif-3d-circle");
        set_assist(&mut sc, false);
        sc.operator = Operator3::SpringDamper {
            stiffness: 1.0,
            damping: 0.2,
            target: HandTarget3::Fixed { point: [1.0, 0.0, 0.3] },
            push: None,
        };
        let mut ticks = Vec::new();
        let s = teleop_core::task::run::<teleop_core::spatial::task::Teleop3>(&sc, |t| ticks.push(*t));
        let why = s.error.as_deref().unwrap_or("");
        assert!(why.contains("master arm reached a kinematic singularity"), "the run ended: {why:?} ({s})");
        let worst = ticks.iter().map(|t| Vector3::from(t.t1).norm()).fold(0.0, f64::max);
        assert!(worst < 3.3, "commanded {worst} N on the desk device on the way");
    }

    /// The 3-D UMIF holds from 1 to 10 kHz and its tail error shrinks with the rate (measured
    /// 0.21, 0.14, 0.026, 0.0075 mm over 10 s).
    #[test]
    fn umif_3d_is_stable_from_1_to_10_khz() {
        let mut prev = f64::INFINITY;
        for rate in [1000.0, 2000.0, 5000.0, 10_000.0] {
            let mut sc = builtin("umif-3d-circle");
            (sc.run.rate_hz, sc.run.duration) = (rate, 10.0);
            let (s, _) = run(&sc);
            assert!(s.tail_max_coordination < prev, "{rate} Hz: {:e} ≥ {prev:e}", s.tail_max_coordination);
            prev = s.tail_max_coordination;
        }
        assert!(prev < 1e-4, "10 kHz: {prev:e}");
    }
}
