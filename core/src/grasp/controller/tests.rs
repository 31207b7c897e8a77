use super::*;
use teleop_plants::wam3;

fn start() -> (PlanarChain<3>, Vector3<f64>) {
    (wam3::arm().chain, wam3::start_theta())
}

/// Golden values at q(0), computed independently (Python, from the equations as printed) for
/// l = (0.55, 0.30, 0.28) m, r = 0.16 m: the points, β, y_a and J_s, in the thesis' q.
#[test]
fn the_body_terms_at_the_start_pose_match_an_independent_computation() {
    let (chain, theta) = start();
    let g = GraspGains::default();
    let b = body(&chain, &g, &theta);
    let points = [
        (-0.03827, -0.27232),
        (-0.07655, -0.54465),
        (0.01539, -0.66317),
        (0.10733, -0.78169),
        (0.23785, -0.83232),
        (0.36838, -0.88295),
    ];
    for (p, want) in b.points.iter().zip(points) {
        assert!((p[0] - want.0).abs() < 1e-4 && (p[1] - want.1).abs() < 1e-4, "{p:?} vs {want:?}");
    }
    let beta = [0.11774, 0.30439, 0.35774, 0.45609, 0.49087, 0.56484];
    for (a, b) in b.beta.iter().zip(beta) {
        assert!((a - b).abs() < 1e-4, "β {a} vs {b}");
    }
    assert!((b.y_a - 4.21302).abs() < 1e-3, "y_a {}", b.y_a);
    // J_s in q is J_s in θ times S (θ = S q).
    let j_s_q = b.j_s.component_mul(&SMatrix::<f64, 1, 3>::from_row_slice(&wam3::SIGNS));
    for (a, b) in j_s_q.iter().zip([-9.91931, 12.01774, 5.97498]) {
        assert!((a - b).abs() < 2e-3, "J_s {a} vs {b}");
    }
}

/// J_s is the gradient of y_a (2.20)–(2.21): against central differences.
#[test]
fn j_s_is_the_gradient_of_y_a() {
    let (chain, theta) = start();
    let g = GraspGains::default();
    for pose in [theta, theta + Vector3::new(0.3, -0.4, 0.5), Vector3::new(-0.7, 1.5, 1.0)] {
        let b = body(&chain, &g, &pose);
        for k in 0..3 {
            let d = 1e-6;
            let mut up = pose;
            up[k] += d;
            let mut dn = pose;
            dn[k] -= d;
            let fd = (body(&chain, &g, &up).y_a - body(&chain, &g, &dn).y_a) / (2.0 * d);
            assert!((b.j_s[k] - fd).abs() < 1e-6 * (1.0 + fd.abs()), "∂y_a/∂θ{k}: {} vs {fd}", b.j_s[k]);
        }
    }
}

/// The first tick at the start pose: the pseudo-inverse and projector satisfy (2.6)–(2.8), the
/// self-motion term lies in the null space (it does not move the end effector), and the
/// command matches the independent computation, (−47.450, −212.172, 295.037) in q.
#[test]
fn the_kinematic_command_at_the_start_pose() {
    let (chain, theta) = start();
    let mut c = GraspController::new(GraspGains::default(), chain, 1e-3, &theta);
    let out = c.step(&theta, &Vector3::zeros()).unwrap();
    let v_q = wam3::to_thesis(&out.v);
    for (a, b) in v_q.iter().zip([-47.450, -212.172, 295.037]) {
        assert!((a - b).abs() < 0.05, "v {a} vs {b}");
    }
    assert_eq!(out.saturated, [false, true, true]);
    assert_eq!(out.tau, Vector3::zeros(), "τ(t₀) = 0");
    let j = chain.jacobian(&theta);
    let jp = j.transpose() * (j * j.transpose()).try_inverse().unwrap();
    let p = Matrix3::identity() - jp * j;
    assert!((j * jp - Matrix2::identity()).norm() < 1e-12, "(2.6)");
    assert!((p * p - p).norm() < 1e-12 && (p - p.transpose()).norm() < 1e-12 && (j * p).norm() < 1e-12, "(2.8)");
    let b = body(&chain, &GraspGains::default(), &theta);
    let u_m = -(p * b.j_s.transpose()) * (100.0 * b.y_a);
    assert!((j * u_m).norm() < 1e-9, "the self-motion moves the end effector");
}

/// (2.29) exactly discretised: it starts at rest at θ(0), and a constant command c drives θ_d
/// at the rate ẇ = g c − ε w once the κ stages settle (g = ε printed, 1 for the integrator
/// reading), θ̇_d being that rate.
#[test]
fn the_trajectory_filter_integrates_its_command() {
    let (chain, theta) = start();
    for (reading, gain) in [(FilterReading::Printed, 0.01), (FilterReading::Integrator, 1.0)] {
        let gains = GraspGains { filter_reading: reading, ..GraspGains::default() };
        let mut c = GraspController::new(gains, chain, 1e-3, &theta);
        assert_eq!(c.desired(), (theta, Vector3::zeros()), "starts at rest at θ(0)");
        for _ in 0..200 {
            for s in c.states.iter_mut() {
                c.filter.advance(s, 0.5);
            }
        }
        let (_, rate) = c.desired();
        for jt in 0..3 {
            let w = c.states[jt][0];
            let want = gain * 0.5 - 0.01 * w;
            assert!((rate[jt] - want).abs() < 1e-3 * gain.max(0.01), "{reading:?}: rate {} vs {want}", rate[jt]);
        }
    }
}

/// The stop rule's printed η₀ = 0.01 m² is below what any pose of this arm reaches: the elbow
/// alone keeps ‖β‖ ≥ 0.0235 m². Checked against a sweep of poses.
#[test]
fn the_printed_stop_threshold_is_unreachable() {
    let (chain, _) = start();
    let g = GraspGains::default();
    let floor = beta_norm_floor(wam3::LENGTHS[0], g.centre, g.r_repulsion);
    assert!((floor - 0.0235).abs() < 5e-4 && floor > g.eta0, "floor {floor}");
    let mut min = f64::INFINITY;
    for a in 0..72 {
        for b in 0..36 {
            for c in 0..36 {
                let th = Vector3::new(a as f64 * 0.0873, b as f64 * 0.1745 - 3.1, c as f64 * 0.1745 - 3.1);
                let bb = body(&chain, &g, &th);
                min = min.min(bb.beta.iter().map(|x| x * x).sum::<f64>().sqrt());
            }
        }
    }
    assert!(min >= floor - 1e-12, "a pose reached ‖β‖ = {min} below the floor {floor}");
}
