//! Cross-check of the generic n-link planar arm against Pinocchio (PyPI `pin`), an independent
//! rigid-body dynamics library: M(q) and the bias torques C(q, q̇) q̇ + g(q) must agree to
//! floating-point precision for two- and three-link chains, with and without gravity in the
//! plane, at pseudo-random states.

use nalgebra::SVector;
use serde_json::{json, Value};
use std::io::Write;
use std::process::{Command, Stdio};
use teleop_plants::{Arm, LinkParams, PlanarArm};

fn pinocchio(request: &Value) -> Value {
    let script = teleop_tests::workspace_root().join("tests/py/pin_check.py");
    let mut child = Command::new(teleop_tests::python())
        .arg(&script)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start python");
    child.stdin.take().unwrap().write_all(request.to_string().as_bytes()).unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "pin_check.py failed: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("pin_check.py prints JSON")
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
