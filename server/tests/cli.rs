//! The `teleop-server` command line as a user meets it: the default job writes a recording and
//! figures and prints a summary; bad input is refused with a message that says what to fix.

use std::path::PathBuf;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_teleop-server"))
}

fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/test-scratch").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn simulate_writes_a_recording_figures_and_a_summary() {
    let dir = scratch("cli-simulate");
    let out = bin()
        .args(["simulate", "umif-assist", "--duration", "3", "--quiet", "--out"])
        .arg(dir.join("run.mcap"))
        .arg("--plots")
        .arg(dir.join("figs"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("completed 3000 ticks"), "{stdout}");
    assert!(stdout.contains("‖e12‖"), "{stdout}");
    assert!(dir.join("run.mcap").metadata().unwrap().len() > 100_000);
    for fig in ["fig4_09_desired_path.png", "fig4_16_f_hat.png", "overview.png"] {
        assert!(dir.join("figs").join(fig).exists(), "missing {fig}");
    }
    // `plot` redraws from the recording alone, here as SVG.
    let out = bin()
        .arg("plot")
        .arg(dir.join("run.mcap"))
        .args(["--format", "svg", "--out"])
        .arg(dir.join("svg"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(dir.join("svg/fig4_13_e12.svg").exists());
}

#[test]
fn json_summary_is_machine_readable() {
    let out = bin().args(["simulate", "mif-assist", "--duration", "1", "--no-record", "--json"]).output().unwrap();
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON on stdout");
    assert_eq!(v["ticks"], 1000);
    assert_eq!(v["law"], "MIF");
}

#[test]
fn bad_input_is_refused_with_a_reason() {
    let cases: &[(&[&str], &str)] = &[
        (&["simulate", "no-such-scenario"], "built-ins:"),
        (&["simulate", "umif-assist", "--rate", "5", "--no-record"], "run.rate_hz"),
        (&["simulate", "umif-assist", "--set", "law.ks=-1", "--no-record"], "law.ks"),
        (&["simulate", "umif-assist", "--set", "nonsense", "--no-record"], "KEY=VALUE"),
        (&["plot", "/nonexistent/rec.mcap"], "cannot read"),
    ];
    for (args, needle) in cases {
        let out = bin().args(*args).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: expected {needle:?} in {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?} panicked: {stderr}");
    }
    // A scenario file with an unknown key names it.
    let dir = scratch("cli-bad");
    let path = dir.join("bad.toml");
    std::fs::write(&path, "name = \"x\"\n[run]\nduration = 1.0\nrate_hz = 1000\nwobble = 3\n").unwrap();
    let out = bin().arg("simulate").arg(&path).arg("--no-record").output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr.contains("wobble"), "{stderr}");
}

#[test]
fn sweep_prints_a_markdown_table() {
    let out = bin().args(["sweep", "umif-assist", "--rates", "1000,2000", "--duration", "8"]).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success());
    assert_eq!(stdout.lines().filter(|l| l.starts_with("| umif-assist")).count(), 2, "{stdout}");
    assert!(stdout.contains("converged"), "{stdout}");
}
