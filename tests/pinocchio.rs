//! Cross-check of the arms against Pinocchio (PyPI `pin`), an independent rigid-body dynamics
//! library: M(q) and the bias torques C(q, q̇) q̇ + g(q) must agree to floating-point precision
//! at pseudo-random states, for the generic n-link planar arm (two and three links, with and
//! without gravity in the plane) and for every shipped spatial model, which Pinocchio reads
//! from the same URDF with its own parser (and then also the tool's position and Jacobian).

use nalgebra::SVector;
use serde_json::{json, Value};
use std::io::Write;
use std::process::{Command, Stdio};
use teleop_plants::spatial::SpatialChain;
use teleop_plants::{Arm, LinkParams, PlanarArm};

fn pinocchio(request: &Value) -> Value {
    run_script("pin_check.py", request)
}

fn run_script(name: &str, request: &Value) -> Value {
    let script = teleop_tests::workspace_root().join("tests/py").join(name);
    let mut child = Command::new(teleop_tests::python())
        .arg(&script)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start python");
    child.stdin.take().unwrap().write_all(request.to_string().as_bytes()).unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{name} failed: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("the script prints JSON")
}

/// Deterministic pseudo-random numbers in [lo, hi) (no dependency, reproducible).
fn lcg(seed: &mut u64, lo: f64, hi: f64) -> f64 {
    *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    lo + (hi - lo) * ((*seed >> 11) as f64 / (1u64 << 53) as f64)
}

fn check<const N: usize>(links: [LinkParams; N], gravity: [f64; 2]) {
    let arm = PlanarArm::new(links).with_gravity(gravity);
    let mut seed = 0x5eed_0000 + N as u64;
    let states: Vec<(SVector<f64, N>, SVector<f64, N>)> = (0..20)
        .map(|_| {
            (SVector::from_fn(|_, _| lcg(&mut seed, -3.1, 3.1)), SVector::from_fn(|_, _| lcg(&mut seed, -4.0, 4.0)))
        })
        .collect();
    let request = json!({
        "links": links.iter().map(|l| json!({"length": l.length, "mass": l.mass, "com": l.com, "inertia": l.inertia})).collect::<Vec<_>>(),
        "gravity": gravity,
        "states": states.iter().map(|(q, v)| json!({"q": q.as_slice(), "v": v.as_slice()})).collect::<Vec<_>>(),
    });
    let reply = pinocchio(&request);
    let results = reply["results"].as_array().expect("results");
    assert_eq!(results.len(), states.len());
    for ((q, v), r) in states.iter().zip(results) {
        let m = arm.mass_matrix(q);
        let bias = arm.bias_torque(q, v);
        for i in 0..N {
            for j in 0..N {
                let pm = r["M"][i][j].as_f64().unwrap();
                assert!(
                    (m[(i, j)] - pm).abs() < 1e-10 * (1.0 + pm.abs()),
                    "M[{i}][{j}] at q={q}: ours {} pinocchio {pm}",
                    m[(i, j)]
                );
            }
            let pn = r["nle"][i].as_f64().unwrap();
            assert!(
                (bias[i] - pn).abs() < 1e-9 * (1.0 + pn.abs()),
                "bias[{i}] at q={q}, v={v}: ours {} pinocchio {pn}",
                bias[i]
            );
        }
    }
}

fn link(length: f64, mass: f64, com: f64, inertia: f64) -> LinkParams {
    LinkParams { length, mass, com, inertia }
}

#[test]
fn two_link_arm_matches_pinocchio() {
    check([link(0.558, 3.0, 0.25, 0.05), link(0.32, 1.2, 0.14, 0.012)], [0.0, 0.0]);
    check([link(0.558, 3.0, 0.25, 0.05), link(0.32, 1.2, 0.14, 0.012)], [0.0, -9.81]);
}

#[test]
fn three_link_arm_matches_pinocchio() {
    let links = [link(0.558, 4.0, 0.28, 0.09), link(0.29, 1.8, 0.13, 0.02), link(0.12, 0.6, 0.06, 0.002)];
    check(links, [0.0, 0.0]);
    check(links, [3.0, -9.81]);
}

fn close(ours: f64, theirs: &Value, tol: f64, what: &str) {
    let theirs = theirs.as_f64().unwrap_or_else(|| panic!("{what}: no number from pinocchio"));
    assert!((ours - theirs).abs() < tol * (1.0 + theirs.abs()), "{what}: ours {ours}, pinocchio {theirs}");
}

/// Barrett's table for the 4-DOF WAM (libbarrett, config/wam4.conf): standard DH α, a, d and
/// each link's mass, centre of mass and inertia about it, in its DH frame.
fn wam4_dh_table() -> Value {
    let h = std::f64::consts::FRAC_PI_2;
    let row = |alpha: f64, a: f64, d: f64, mass: f64, com: [f64; 3], i: [f64; 6]| {
        json!({"alpha": alpha, "a": a, "d": d, "mass": mass, "com": com,
               "inertia": [[i[0], i[1], i[2]], [i[1], i[3], i[4]], [i[2], i[4], i[5]]]})
    };
    json!([
        row(
            -h,
            0.0,
            0.0,
            10.7677,
            [-4.43e-3, 121.89e-3, -0.66e-3],
            [134880.33e-6, -2130.41e-6, -124.85e-6, 113283.69e-6, 685.55e-6, 90463.30e-6]
        ),
        row(
            h,
            0.0,
            0.0,
            3.8749,
            [-2.37e-3, 31.06e-3, 15.42e-3],
            [21409.58e-6, 271.72e-6, 24.61e-6, 13778.75e-6, -1819.20e-6, 15589.06e-6]
        ),
        row(
            -h,
            0.045,
            0.55,
            1.8023,
            [-38.26e-3, 207.51e-3, 0.03e-3],
            [59110.77e-6, -2496.12e-6, 7.38e-6, 3245.50e-6, -17.67e-6, 59270.43e-6]
        ),
        row(
            h,
            -0.045,
            0.0,
            1.0651,
            [10.95e-3, -0.03e-3, 140.54e-3],
            [18485.77e-6, 2.19e-6, -1608.68e-6, 18916.58e-6, 5.15e-6, 1975.17e-6]
        ),
    ])
}

/// A shipped spatial model: M, C q̇ + g, the tool's position and its Jacobian, ours from our URDF
/// reader and Newton–Euler, Pinocchio's from its URDF parser, CRBA and RNEA, to 1e-10; with a
/// manufacturer's DH table, also that the URDF is that table (Pinocchio builds the chain from the
/// DH rows directly).
fn check_urdf<const N: usize>(arm: &SpatialChain<N>, urdf: &str, tool: &str, dh: Option<Value>) {
    let mut seed = 0x5eed_0100 + N as u64;
    let states: Vec<(SVector<f64, N>, SVector<f64, N>)> = (0..25)
        .map(|_| {
            (SVector::from_fn(|_, _| lcg(&mut seed, -2.5, 2.5)), SVector::from_fn(|_, _| lcg(&mut seed, -3.0, 3.0)))
        })
        .collect();
    let mut request = json!({
        "urdf": urdf,
        "tool": tool,
        "states": states.iter().map(|(q, v)| json!({"q": q.as_slice(), "v": v.as_slice()})).collect::<Vec<_>>(),
    });
    if let Some(table) = &dh {
        request["dh"] = table.clone();
    }
    let reply = run_script("pin_urdf_check.py", &request);
    assert_eq!(reply["nq"], N, "pinocchio reads another joint count");
    if dh.is_some() {
        let worst = reply["dh_worst"].as_f64().expect("dh_worst");
        assert!(worst < 1e-12, "the URDF is not the DH table: M or the bias differ by {worst}");
    }
    let results = reply["results"].as_array().expect("results");
    assert_eq!(results.len(), states.len());
    for ((q, v), r) in states.iter().zip(results) {
        let m = arm.mass_matrix_generic(q);
        let bias = arm.bias_torque(q, v);
        let x = arm.tool_position(q);
        let j = arm.position_jacobian(q);
        for i in 0..N {
            for k in 0..N {
                close(m[(i, k)], &r["M"][i][k], 1e-10, &format!("M[{i}][{k}] at q={q}"));
            }
            close(bias[i], &r["nle"][i], 1e-10, &format!("bias[{i}] at q={q}, v={v}"));
        }
        for row in 0..3 {
            close(x[row], &r["x"][row], 1e-12, &format!("x[{row}] at q={q}"));
            for k in 0..N {
                close(j[(row, k)], &r["J"][row][k], 1e-12, &format!("J[{row}][{k}] at q={q}"));
            }
        }
    }
}

#[test]
fn the_shipped_wam4_matches_pinocchio_and_barretts_table() {
    use teleop_plants::spatial::models::{wam4, WAM4_URDF};
    check_urdf(&wam4().chain, WAM4_URDF, "wam/tool", Some(wam4_dh_table()));
}

#[test]
fn the_shipped_desktop_device_matches_pinocchio() {
    use teleop_plants::spatial::models::{touch3, TOUCH3_URDF};
    check_urdf(&touch3().chain, TOUCH3_URDF, "touch/gimbal", None);
}
