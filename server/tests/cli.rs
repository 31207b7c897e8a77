//! The `teleop-server` command line as a user meets it: the default job writes a recording and
//! figures and prints a summary; every built-in of every kind is listed and runs through the
//! same pipeline; bad input is refused once, with a message that names what to fix and the
//! exit code of its kind; `serve` logs on stderr and prints its output on stdout.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_teleop-server"));
    // Each test says what it logs; the caller's RUST_LOG is not part of it.
    c.env_remove("RUST_LOG");
    c
}

fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/test-scratch").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn run(args: &[&str]) -> Output {
    bin().args(args).output().unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// Messages per topic of an MCAP file.
fn topic_counts(path: &Path) -> BTreeMap<String, u64> {
    let bytes = std::fs::read(path).unwrap();
    let summary = mcap::read::Summary::read(&bytes).unwrap().expect("a summary section");
    let stats = summary.stats.expect("statistics");
    summary
        .channels
        .values()
        .map(|c| (c.topic.clone(), stats.channel_message_counts.get(&c.id).copied().unwrap_or(0)))
        .collect()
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
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", text(&out.stderr));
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
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(dir.join("svg/fig4_13_e12.svg").exists());
    // The errors' magnitudes on a log scale, where the sub-millimetre tail shows.
    let out = bin()
        .arg("plot")
        .arg(dir.join("run.mcap"))
        .args(["--format", "svg", "--log-errors", "--out"])
        .arg(dir.join("log"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let e12 = std::fs::read_to_string(dir.join("log/fig4_13_e12.svg")).unwrap();
    assert!(e12.contains("log scale") && e12.contains("‖e₁₂‖"), "not the log figure");
    assert!(dir.join("log/master_slave_paths.svg").exists());
}

#[test]
fn json_summary_is_machine_readable_and_measures_the_laws_compute_time() {
    let out = run(&["simulate", "mif-assist", "--duration", "1", "--no-record", "--json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON on stdout");
    assert_eq!(v["ticks"], 1000);
    assert_eq!(v["law"], "MIF");
    // Timed by the shell's clock: a law step takes some nanoseconds, never none.
    assert!(v["law_ns_p50"].as_u64().unwrap() > 0, "{v}");
    assert!(v["law_ns_mean"].as_f64().unwrap() > 0.0, "{v}");
}

/// The README promises the CRTK view in every teleoperation recording, at `record.crtk_hz`.
#[test]
fn simulate_recordings_carry_the_crtk_topics_at_the_requested_rate() {
    let dir = scratch("cli-crtk");
    let topics = [
        "/teleop/master/measured_cp",
        "/teleop/master/measured_cv",
        "/teleop/master/measured_cf",
        "/teleop/master/measured_js",
        "/teleop/slave/measured_cp",
        "/teleop/slave/measured_cv",
        "/teleop/slave/measured_cf",
        "/teleop/slave/measured_js",
        "/teleop/master/servo_cf",
        "/teleop/coordination",
    ];
    // 2 s at 1 kHz: 2000 ticks; 50 Hz is every 20th tick (100 messages), the default 100 Hz
    // every 10th (200).
    for (sets, per_topic) in [(&["--set", "record.crtk_hz=50"][..], 100), (&[], 200)] {
        let path = dir.join("run.mcap");
        let out = bin()
            .args(["simulate", "umif-assist", "--duration", "2", "-q", "--no-plots", "--out"])
            .arg(&path)
            .args(sets)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", text(&out.stderr));
        let counts = topic_counts(&path);
        assert_eq!(counts.get("/teleop/tick"), Some(&2000), "{counts:?}");
        for t in topics {
            assert_eq!(counts.get(t), Some(&per_topic), "{t} with {sets:?}: {counts:?}");
        }
    }
    let path = dir.join("none.mcap");
    let out = bin()
        .args(["simulate", "umif-assist", "--duration", "1", "-q", "--no-plots", "--set", "record.crtk_hz=0", "--out"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let counts = topic_counts(&path);
    assert_eq!(counts.keys().filter(|t| topics.contains(&t.as_str())).count(), 0, "{counts:?}");
    assert_eq!(counts.get("/teleop/tick"), Some(&1000));
}

/// Every task kind goes through one pipeline: each run recorded to the `--out` path (a run of
/// several with its name before `.mcap`), figures drawn from it, JSON one summary per run.
#[test]
fn a_task_records_each_run_beside_the_out_path_and_plots_from_it() {
    let dir = scratch("cli-task");
    let out = bin()
        .args(["simulate", "continuum-table", "--duration", "0.2", "--json", "--format", "svg", "--out"])
        .arg(dir.join("table.mcap"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let runs: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON on stdout");
    let controllers: Vec<&str> = runs.as_array().unwrap().iter().map(|r| r["controller"].as_str().unwrap()).collect();
    assert_eq!(controllers, ["pid", "rise", "rise_nn"]);
    for c in ["pid", "rise", "rise-nn"] {
        // 0.2 s at 500 Hz, every tick on the task's topic.
        let counts = topic_counts(&dir.join(format!("table-{c}.mcap")));
        assert_eq!(counts.get("/teleop/continuum"), Some(&100), "{c}: {counts:?}");
    }
    assert!(!dir.join("table.mcap").exists(), "the base name is no recording of its own");
    // Figures of every run in one directory, named after the --out path.
    for f in ["pid_lengths.svg", "fig3_03_lengths.svg", "fig3_08_pressure.svg"] {
        assert!(dir.join("table").join(f).exists(), "missing {f}");
    }
    // `plot` dispatches on the recording's kind.
    let out = bin().arg("plot").arg(dir.join("table-rise-nn.mcap")).output().unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(text(&out.stdout).lines().count(), 3, "{}", text(&out.stdout));
    assert!(dir.join("table-rise-nn/fig3_06_lengths.png").exists());
    let out =
        bin().arg("plot").arg(dir.join("table-pid.mcap")).arg("--compare").arg(dir.join("table-rise.mcap")).output();
    let out = out.unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("is a continuum-table recording"), "{}", text(&out.stderr));
}

/// A task that stops short of its goal exits 3, its one summary (an object) still printed.
#[test]
fn a_task_short_of_its_goal_exits_3_with_its_summary() {
    let dir = scratch("cli-grasp");
    let out = bin()
        .args(["simulate", "grasp", "--duration", "1", "-q", "--no-plots", "--json", "--out"])
        .arg(dir.join("g.mcap"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(3), "{}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("a JSON summary on stdout");
    assert!(v.is_object(), "{v}");
    assert!(text(&out.stderr).contains("grasp: the run did not complete"), "{}", text(&out.stderr));
    assert_eq!(topic_counts(&dir.join("g.mcap")).get("/teleop/grasp"), Some(&1000));
}

#[test]
fn scenarios_lists_every_built_in_of_every_kind_and_shows_each_so_it_loads_back() {
    let out = run(&["scenarios"]);
    assert!(out.status.success());
    let list = text(&out.stdout);
    let names: Vec<&str> = teleop_core::catalog::builtins().iter().map(|b| b.name).collect();
    for name in ["umif-assist", "mif-wall", "grasp", "grasp-seed", "continuum-table", "continuum-grasp"] {
        assert!(names.contains(&name), "{name} is no built-in");
    }
    let dir = scratch("cli-scenarios");
    for b in teleop_core::catalog::builtins() {
        // Listed with what it is: under its kind's heading, with its description.
        let line = list.lines().find(|l| l.split_whitespace().next() == Some(b.name)).unwrap_or_else(|| {
            panic!("{} is not listed:\n{list}", b.name);
        });
        let description = teleop_core::catalog::parse(b.text, &[]).unwrap().description().to_string();
        assert!(!description.is_empty() && line.contains(&description), "{line}");
        let heading = list.find(&format!("{}:", b.what)).unwrap_or_else(|| panic!("no heading {:?}", b.what));
        assert!(heading < list.find(line).unwrap(), "{} is listed before its kind's heading", b.name);
        // What --show prints loads back (as a file) and prints the same.
        let shown = run(&["scenarios", "--show", b.name]);
        assert!(shown.status.success(), "{}: {}", b.name, text(&shown.stderr));
        let file = dir.join(format!("{}.toml", b.name));
        std::fs::write(&file, &shown.stdout).unwrap();
        let again = bin().args(["scenarios", "--show"]).arg(&file).output().unwrap();
        assert!(again.status.success(), "{}: {}", b.name, text(&again.stderr));
        assert_eq!(text(&again.stdout), text(&shown.stdout), "{} does not load back as itself", b.name);
    }
}

#[test]
fn bad_input_is_refused_with_a_reason_and_exit_2() {
    let cases: &[(&[&str], &str)] = &[
        (&["simulate", "no-such-scenario"], "built-ins:"),
        (&["simulate", "umif-assist", "--rate", "5", "--no-record"], "run.rate_hz"),
        (&["simulate", "umif-assist", "--set", "law.ks=-1", "--no-record"], "law.ks"),
        (&["simulate", "umif-assist", "--set", "nonsense", "--no-record"], "KEY=VALUE"),
        (&["simulate", "umif-assist", "--no-record", "--plots", "x"], "--plots"),
        (&["simulate", "umif-assist", "--set", "record.enabled=false", "--out", "x.mcap"], "record.enabled"),
        (&["sweep", "grasp"], "grasp scenario"),
        (&["plot", "/nonexistent/rec.mcap"], "/nonexistent/rec.mcap: no such recording"),
        (&["--log-filter", "info,[", "scenarios"], "--log-filter"),
    ];
    for (args, needle) in cases {
        let out = run(args);
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: expected {needle:?} in {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?} panicked: {stderr}");
    }
    // A sweep checks every rate before it runs any: no half table.
    let out = run(&["sweep", "umif-assist", "--rates", "1000,5", "--duration", "1"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("with --rates/--duration: run.rate_hz"), "{}", text(&out.stderr));
    assert_eq!(text(&out.stdout), "");
    // With JSON logs the reason is an ERROR event with its exit code, or plain text if the
    // filter lets no error through: it is always said.
    let out = run(&["--log-format", "json", "simulate", "mine.toml"]);
    let event: serde_json::Value = serde_json::from_slice(&out.stderr).expect("one JSON event");
    assert_eq!((event["level"].as_str(), event["fields"]["exit_code"].as_u64()), (Some("ERROR"), Some(2)), "{event}");
    assert_eq!(event["fields"]["message"], "mine.toml: no such scenario file");
    let out = bin().env("RUST_LOG", "off").args(["--log-format", "json", "simulate", "mine.toml"]).output().unwrap();
    assert_eq!(text(&out.stderr), "error: mine.toml: no such scenario file\n");
    // --out names a file; the old meaning (a directory) is told apart.
    let dir = scratch("cli-out-dir");
    let out = bin().args(["simulate", "continuum-table", "--out"]).arg(&dir).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("is a directory; --out names the recording file"), "{}", text(&out.stderr));
}

#[test]
fn a_missing_toml_file_is_a_missing_file_not_an_unknown_name() {
    for args in [&["simulate", "mine.toml", "--no-record"][..], &["scenarios", "--show", "scenarios/mine"]] {
        let out = run(args);
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{stderr}");
        let file = args.iter().find(|a| a.contains("mine")).unwrap();
        assert_eq!(stderr.trim_end(), format!("error: {file}: no such scenario file"), "{args:?}");
    }
}

/// The binary prints the whole chain of an error: the user's file or `--set` key is named,
/// no line of a document the overrides generated is quoted, and nothing is said twice.
#[test]
fn a_toml_error_names_the_file_or_the_override_once() {
    let dir = scratch("cli-toml-error");
    let path = dir.join("bad.toml");
    std::fs::write(&path, "name = \"x\"\n[run]\nduration = 1.0\nrate_hz = 1000\nwobble = 3\n").unwrap();
    let out = bin().arg("simulate").arg(&path).args(["--no-record", "--set", "law.ks=30"]).output().unwrap();
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.starts_with(&format!("error: scenario file {}: ", path.display())), "{stderr}");
    assert_eq!(stderr.matches(&*path.display().to_string()).count(), 1, "{stderr}");
    assert_eq!(stderr.matches("unknown field").count(), 1, "{stderr}");
    for (scenario, set, field) in [("umif-assist", "law.kss=3", "kss"), ("grasp", "run.bogus=1", "bogus")] {
        let out = run(&["simulate", scenario, "--no-record", "--set", "run.duration=2", "--set", set]);
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{stderr}");
        let expected = format!("error: built-in scenario {scenario}: {set:?}: unknown field `{field}`");
        assert!(stderr.starts_with(&expected), "{stderr}");
        assert_eq!(stderr.matches(set).count(), 1, "{stderr}");
        assert_eq!(stderr.matches("unknown field").count(), 1, "{stderr}");
        assert!(!stderr.contains("line") && !stderr.contains(" | "), "a generated document is quoted: {stderr}");
        assert_eq!(stderr.lines().count(), 1, "{stderr}");
    }
    // A value out of range names its key once.
    let out = run(&["simulate", "umif-assist", "--no-record", "--set", "law.ks=-3"]);
    let stderr = text(&out.stderr);
    assert_eq!(stderr.matches("law.ks").count(), 1, "{stderr}");
}

/// List-valued flags show their defaults as they are typed.
#[test]
fn list_flags_show_their_defaults_the_way_the_flag_takes_them() {
    let cases: &[(&[&str], &[&str])] = &[
        (&["sweep", "--help"], &["[default: 1000,2000,5000,10000,20000]"]),
        (&["bench-servo", "--help"], &["[default: 1000,10000]", "[default: 1,16,64,256]"]),
        (&["bench-shm", "--help"], &["[default: 1000,10000]"]),
    ];
    for (args, defaults) in cases {
        let out = run(args);
        let help = text(&out.stdout);
        assert!(out.status.success(), "{args:?}");
        for d in *defaults {
            assert!(help.contains(d), "{args:?}: no {d} in\n{help}");
        }
        assert!(!help.contains("[default: 1000 "), "{args:?}: a list default with spaces:\n{help}");
    }
    // The same defaults are what the flag accepts.
    let out = run(&["sweep", "umif-assist", "--rates", "1000,2000", "--duration", "8"]);
    let stdout = text(&out.stdout);
    assert!(out.status.success());
    assert_eq!(stdout.lines().filter(|l| l.starts_with("| umif-assist")).count(), 2, "{stdout}");
    assert!(stdout.contains("converged"), "{stdout}");
}

#[test]
fn help_documents_the_exit_codes_and_the_logs() {
    let help = text(&run(&["--help"]).stdout);
    for line in ["0  success", "1  any other failure", "2  usage", "3  a simulated run diverged", "4  network"] {
        assert!(help.contains(line), "no {line:?} in\n{help}");
    }
    assert!(help.contains("--log-format") && help.contains("RUST_LOG"), "{help}");
}

fn serve(args: &[&str]) -> Output {
    let mut all = vec!["serve", "--credential", "demo:demo-secret", "--duration", "1.2"];
    all.extend_from_slice(args);
    run(&all)
}

#[test]
fn serve_takes_host_names_and_names_the_address_it_cannot_resolve_or_bind() {
    let out = serve(&["--control", "localhost:0", "--stream", "localhost:0", "--metrics", "localhost:0"]);
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        stdout.contains("serving: control tcp://127.0.0.1:") && stdout.contains("stream udp://127.0.0.1:"),
        "{stdout}"
    );
    assert!(stdout.contains("metrics: http://127.0.0.1:"), "{stdout}");

    let out = serve(&["--control", "no-such-host.invalid:7700"]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(4), "{stderr}");
    assert!(stderr.starts_with("error: --control no-such-host.invalid:7700: cannot resolve the host"), "{stderr}");

    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let out = serve(&["--control", "127.0.0.1:0", "--stream", "127.0.0.1:0", "--metrics", &addr]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(4), "{stderr}");
    assert!(stderr.starts_with(&format!("error: --metrics {addr}: cannot bind: ")), "{stderr}");
    assert!(stderr.contains("in use"), "{stderr}");

    let out = serve(&["--stream", "localhost"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("--stream \"localhost\": expected HOST:PORT"), "{}", text(&out.stderr));
}

/// `serve` refuses through `ServerConfig::validate`, which names the flag.
#[test]
fn serve_refuses_bad_settings_by_their_flag_with_exit_2() {
    let cases: &[(&[&str], &str)] = &[
        (&["--rate", "5"], "(--rate) must be in [10, 100000] Hz, got 5"),
        (&["--max-sessions", "0"], "(--max-sessions) must be in 1..=4096, got 0"),
        (&["--watchdog-ms", "0.1"], "(--watchdog-ms) must time out after at least one tick"),
        (&["--grace-s", "4000"], "(--grace-s) must be at most 3600 s"),
        (&["--grace-s=-1"], "--grace-s must be a number of seconds"),
        (&["--spin-us", "2000"], "(--spin-us) must fit in one period of 1000 µs"),
        (&["--driver", "ros2-wam"], "(--driver)"),
        (&["--ros2-domain", "300"], "(--ros2-domain) is not in 0..=232"),
        (&["--credential", "x:short"], "--credential (#2): the secret of \"x\" has 5 bytes"),
        (&["--credential", "demo:other-secret"], "credential \"demo\" (--credential): given twice"),
    ];
    for (args, needle) in cases {
        let out = serve(args);
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: expected {needle:?} in {stderr}");
        assert_eq!(stderr.lines().count(), 1, "{args:?}: {stderr}");
        assert!(!stderr.contains("short"), "{args:?}: a secret is repeated: {stderr}");
    }
    let out = run(&["serve", "--duration", "1"]);
    assert_eq!(out.status.code(), Some(2));
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("no credentials: give --credentials FILE") && stderr.contains("TELEOP_CREDENTIALS"),
        "{stderr}"
    );
}

/// Hello, challenge and a join of `id` with `secret` on a control connection to `addr`: the
/// server's answer (a `joined` checked for the server's signature).
fn join_as(addr: &str, id: &str, secret: &[u8]) -> teleop_protocol::control::ServerMsg {
    use std::io::{BufRead, BufReader, Write};
    use teleop_protocol::control::{self, ClientMsg, ScenarioRequest, ServerMsg};
    use teleop_protocol::handshake::{parse_hex, ClientProof};
    let s = std::net::TcpStream::connect(addr).unwrap();
    let mut lines = BufReader::new(s.try_clone().unwrap());
    let mut read = || {
        let mut l = String::new();
        lines.read_line(&mut l).unwrap();
        control::parse_server(l.trim_end()).unwrap()
    };
    let cn = [7u8; 16];
    let hello = ClientMsg::Hello {
        version: teleop_protocol::PROTOCOL_VERSION,
        credential_id: id.into(),
        nonce: control::hex(&cn),
    };
    (&s).write_all(control::to_line(&hello).as_bytes()).unwrap();
    let ServerMsg::Challenge { nonce, salt, kdf } = read() else { panic!("no challenge") };
    let sn = parse_hex(&nonce).unwrap();
    let proof = ClientProof::new(secret, id, &parse_hex(&salt).unwrap(), kdf, &cn, &sn).unwrap();
    let msg = ClientMsg::Join {
        client: "cli-test".into(),
        proof: control::hex(&proof.proof),
        scenario: ScenarioRequest::Builtin { name: "umif-assist".into() },
        resume: None,
        watch_port: None,
    };
    (&s).write_all(control::to_line(&msg).as_bytes()).unwrap();
    let reply = read();
    if let ServerMsg::Joined { signature, .. } = &reply {
        assert!(proof.server_proved(&parse_hex(signature).unwrap()), "the server's signature");
    }
    reply
}

/// `credential add` writes a verifier (never the secret) from TELEOP_SECRET or stdin, `list`
/// names the ids, `remove` takes one out; `serve --credentials FILE` admits a client that
/// proves the secret (and proves itself back), and `TELEOP_CREDENTIALS` serves as well.
#[test]
fn a_credentials_file_holds_verifiers_and_serves_joins() {
    use std::io::Write;
    use teleop_protocol::control::ServerMsg;
    let dir = scratch("credentials");
    let file = dir.join("creds.toml");
    let f = file.to_str().unwrap();
    let out = bin().env("TELEOP_SECRET", "alice-long-secret").args(["credential", "add", f, "alice"]).output().unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let mut add_bob = bin().args(["credential", "add", f, "bob"]).stdin(std::process::Stdio::piped()).spawn().unwrap();
    add_bob.stdin.take().unwrap().write_all(b"bob-secret-on-stdin\n").unwrap();
    assert!(add_bob.wait().unwrap().success());
    let body = std::fs::read_to_string(&file).unwrap();
    assert!(!body.contains("alice-long-secret") && !body.contains("bob-secret"), "a secret in the file:\n{body}");
    let list = text(&run(&["credential", "list", f]).stdout);
    assert!(list.starts_with("alice\targon2id m=19456 KiB t=2") && list.contains("\nbob\t"), "{list}");
    let short = bin().env("TELEOP_SECRET", "short").args(["credential", "add", f, "carol"]).output().unwrap();
    assert_eq!(short.status.code(), Some(2), "{}", text(&short.stderr));
    assert!(run(&["credential", "remove", f, "bob"]).status.success());
    assert!(!text(&run(&["credential", "list", f]).stdout).contains("bob"));

    // Served from the file: alice joins with her secret; a wrong one is refused.
    let (mut srv, control_addr) = serving(&[], &["--credentials", f]);
    let join = |secret: &[u8]| join_as(&control_addr, "alice", secret);
    assert!(matches!(join(b"alice-long-secret"), ServerMsg::Joined { .. }));
    assert!(matches!(join(b"not-alices-secret"), ServerMsg::Refused { field: Some(f), .. } if f == "proof"));
    let _ = srv.kill();
    let _ = srv.wait();

    // From the environment: no secret on the command line at all.
    let out = bin()
        .env("TELEOP_CREDENTIALS", "demo:demo-secret\nother:other-secret")
        .args(["serve", "--control", "127.0.0.1:0", "--stream", "127.0.0.1:0", "--duration", "0.5"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let bad = bin().env("TELEOP_CREDENTIALS", "demo").args(["serve", "--duration", "0.5"]).output().unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(text(&bad.stderr).contains("TELEOP_CREDENTIALS: expected ID:SECRET"), "{}", text(&bad.stderr));
}

/// Starts `serve` with `args` on a free control port for up to 10 s: the server and its
/// control address, once it says it serves.
fn serving(envs: &[(&str, &str)], args: &[&str]) -> (std::process::Child, String) {
    use std::io::{BufRead, BufReader};
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let control_addr = format!("127.0.0.1:{port}");
    let mut srv = bin()
        .envs(envs.iter().copied())
        .args(["serve", "--control", &control_addr, "--stream", "127.0.0.1:0", "--duration", "10"])
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(srv.stdout.take().unwrap()).read_line(&mut first).unwrap();
    assert!(first.starts_with("serving: control tcp://127.0.0.1:"), "{first}");
    (srv, control_addr)
}

/// `credential add --role` gives an id its role (operator without one; an id replaced without
/// `--role` keeps its own), `list` shows it, a role the server does not know is refused;
/// served, an observer's credential that proves itself is refused a join with its role named,
/// from the file and as `observer@ID:SECRET` in TELEOP_CREDENTIALS alike.
#[test]
fn credential_roles_are_set_by_add_shown_by_list_and_decide_what_a_proven_credential_may_do() {
    use teleop_protocol::control::ServerMsg;
    let dir = scratch("credential-roles");
    let file = dir.join("creds.toml");
    let f = file.to_str().unwrap();
    let add = |id: &str, more: &[&str]| {
        let secret = format!("{id}-long-secret");
        bin().env("TELEOP_SECRET", secret).args(["credential", "add", f, id]).args(more).output().unwrap()
    };
    let said = |out: &Output| {
        assert!(out.status.success(), "{}", text(&out.stderr));
        text(&out.stdout)
    };
    assert!(said(&add("op", &[])).starts_with("added \"op\" (operator) in "));
    assert!(said(&add("coach", &["--role", "trainer"])).starts_with("added \"coach\" (trainer) in "));
    assert!(said(&add("watcher", &["--role", "observer"])).starts_with("added \"watcher\" (observer) in "));
    let bad = add("boss", &["--role", "admin"]);
    let stderr = text(&bad.stderr);
    assert_eq!(bad.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("the role \"admin\" is none of operator, observer, trainer"), "{stderr}");
    assert!(said(&add("coach", &[])).starts_with("replaced \"coach\" (trainer) in "), "a new secret, the same role");
    let list = text(&run(&["credential", "list", f]).stdout);
    let roles: Vec<(&str, &str)> =
        list.lines().map(|l| (l.split('\t').next().unwrap(), l.rsplit('\t').next().unwrap())).collect();
    assert_eq!(roles, [("op", "operator"), ("coach", "trainer"), ("watcher", "observer")], "{list}");
    assert!(list.starts_with("op\targon2id m=19456 KiB t=2 p=1\toperator\n"), "{list}");
    let body = std::fs::read_to_string(&file).unwrap();
    assert_eq!(body.matches("role = ").count(), 2, "an operator's role is left out:\n{body}");
    assert!(body.contains("role = \"trainer\"") && body.contains("role = \"observer\""), "{body}");

    // Served from the file: the operator joins, the observer is refused for its role.
    let (mut srv, addr) = serving(&[], &["--credentials", f]);
    assert!(matches!(join_as(&addr, "op", b"op-long-secret"), ServerMsg::Joined { .. }));
    let refused = "credential \"watcher\" (observer) may not join or resume a session, only observe";
    match join_as(&addr, "watcher", b"watcher-long-secret") {
        ServerMsg::Refused { reason, field: None } => assert_eq!(reason, refused),
        other => panic!("an observer joined: {other:?}"),
    }
    assert!(matches!(join_as(&addr, "coach", b"coach-long-secret"), ServerMsg::Joined { .. }), "a trainer joins");
    let _ = srv.kill();
    let _ = srv.wait();

    // From the environment: ROLE@ID:SECRET, and ID:SECRET an operator as ever.
    let creds = "demo:demo-secret\nobserver@watcher:watcher-long-secret";
    let (mut srv, addr) = serving(&[("TELEOP_CREDENTIALS", creds)], &[]);
    assert!(matches!(join_as(&addr, "demo", b"demo-secret"), ServerMsg::Joined { .. }));
    assert!(
        matches!(join_as(&addr, "watcher", b"watcher-long-secret"), ServerMsg::Refused { reason, .. } if reason == refused)
    );
    let _ = srv.kill();
    let _ = srv.wait();
    let out = serve(&["--credential", "admin@x:abcdefgh"]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("--credential (#2): the role \"admin\" is none of operator, observer, trainer"),
        "{stderr}"
    );
    let help = text(&run(&["serve", "--help"]).stdout);
    assert!(help.contains("--credential <[ROLE@]ID:SECRET>") && help.contains("trainer@ID:SECRET"), "{help}");
    let help = text(&run(&["credential", "add", "--help"]).stdout);
    assert!(help.contains("--role <operator|observer|trainer>"), "{help}");
}

/// The once-a-second status is a log event on stderr (text or JSON, with a timestamp and
/// fields); what `serve` prints for people stays on stdout; the filter picks the events.
#[test]
fn serve_logs_its_status_as_events_on_stderr_and_prints_its_output_on_stdout() {
    let local = ["--control", "127.0.0.1:0", "--stream", "127.0.0.1:0"];
    let out = serve(&[&local[..], &["--log-format", "json"]].concat());
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(stdout.starts_with("serving: control tcp://127.0.0.1:"), "{stdout}");
    assert!(!stdout.contains('{') && !stdout.contains("ticks_per_s"), "a log line on stdout: {stdout}");
    let events: Vec<serde_json::Value> =
        text(&out.stderr).lines().map(|l| serde_json::from_str(l).expect("one JSON object per line")).collect();
    let status: Vec<_> = events
        .iter()
        .filter(|e| e["fields"]["message"].as_str().unwrap().contains("net RTT (server-measured"))
        .collect();
    assert!(!status.is_empty(), "{events:?}");
    for e in status {
        assert_eq!(e["level"], "INFO");
        assert!(e["timestamp"].as_str().unwrap().starts_with("20"), "{e}");
        let f = &e["fields"];
        assert_eq!(f["sessions"], 0, "{e}");
        // A 1 kHz servo loop ticks about a thousand times a second, even with nobody joined.
        let ticks = f["ticks_per_s"].as_u64().unwrap();
        assert!((500..=1500).contains(&ticks), "{e}");
        for field in ["overruns", "work_mean_ns", "late_p99_ns", "rx", "accepted", "late", "lost", "tx", "outbox_drops"]
        {
            assert!(f[field].is_u64(), "{field}: {e}");
        }
        assert!(f["net_rtt_p50_us"].is_f64() && f["net_rtt_p99_us"].is_f64(), "{e}");
    }

    let out = serve(&local);
    let stderr = text(&out.stderr);
    let line = stderr.lines().find(|l| l.contains("servo status")).unwrap_or_else(|| panic!("{stderr}"));
    assert!(line.starts_with("20") && line.contains(" INFO ") && line.contains("net_rtt_p99_us="), "{line}");
    assert!(!line.contains('\x1b'), "colours on a pipe: {line}");

    let mut quiet = bin();
    quiet.env("RUST_LOG", "warn").args(["serve", "--credential", "demo:demo-secret", "--duration", "1.2"]).args(local);
    let out = quiet.output().unwrap();
    assert!(out.status.success());
    assert_eq!(text(&out.stderr), "", "RUST_LOG=warn lets no info event through");
}

/// RustDDS logs through the `log` crate, iceoryx2 through its own logger: both arrive as
/// events of the CLI's subscriber, under their own targets.
#[test]
fn the_libraries_underneath_log_through_the_same_subscriber() {
    let local = ["--control", "127.0.0.1:0", "--stream", "127.0.0.1:0", "--log-format", "json"];
    let targets = |out: &Output| -> Vec<String> {
        text(&out.stderr)
            .lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).expect("JSON").get("target").unwrap().to_string())
            .collect()
    };
    let prefix = format!("clitest{}_", std::process::id());
    let out = bin()
        .env("RUST_LOG", "iceoryx2=debug")
        .args(["serve", "--credential", "demo:demo-secret", "--duration", "1", "--shm", "--shm-prefix", &prefix])
        .args(local)
        .output()
        .unwrap();
    // iceoryx2 keeps its global management object after the last node: this test's own.
    for f in std::fs::read_dir("/dev/shm").into_iter().flatten().flatten() {
        if f.file_name().to_string_lossy().starts_with(&prefix) {
            let _ = std::fs::remove_file(f.path());
        }
    }
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(targets(&out).iter().any(|t| t == "\"iceoryx2\""), "{}", text(&out.stderr));

    let domain = (200 + std::process::id() % 30).to_string();
    let out = bin()
        .env("RUST_LOG", "rustdds=info")
        .args(["serve", "--credential", "demo:demo-secret", "--duration", "1", "--ros2-domain", &domain])
        .args(local)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(targets(&out).iter().any(|t| t.starts_with("\"rustdds::")), "{}", text(&out.stderr));
}

#[test]
fn recover_writes_a_cut_recording_whole_and_says_what_it_recovered() {
    let dir = scratch("cli-recover");
    let whole = dir.join("run.mcap");
    // Long enough for several chunks (a checkpoint every 1 MiB: a headless run is faster than
    // the recorder's clock).
    let out = bin()
        .args(["simulate", "umif-assist", "--duration", "10", "--quiet", "--no-plots", "--out"])
        .arg(&whole)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let bytes = std::fs::read(&whole).unwrap();
    // Cut as a crash would, two thirds in.
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();

    let out = bin().arg("recover").arg(&cut).output().unwrap();
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", text(&out.stderr));
    let recovered = dir.join("cut.recovered.mcap");
    let counts = topic_counts(&recovered);
    let ticks = counts["/teleop/tick"];
    println!("{stdout}");
    assert!(stdout.starts_with(&format!("recovered {} into {}: ", cut.display(), recovered.display())), "{stdout}");
    assert!(stdout.contains(&format!("/teleop/tick {ticks}, ")), "{stdout}");
    assert!(
        stdout.contains(&format!(" of {} bytes dropped at the tail: reading stopped at byte ", bytes.len() * 2 / 3))
    );
    assert!((1..10_000).contains(&ticks), "{ticks} of 10000 ticks recovered from two thirds of the file");
    let all = topic_counts(&whole);
    assert_eq!(counts.keys().collect::<Vec<_>>(), all.keys().collect::<Vec<_>>());

    // Never onto an existing file unless told; never onto the input.
    let again = bin().arg("recover").arg(&cut).output().unwrap();
    assert_eq!(again.status.code(), Some(2));
    assert!(
        text(&again.stderr).contains("exists: pass --force to replace it, or -o to write elsewhere"),
        "{}",
        text(&again.stderr)
    );
    assert!(bin().arg("recover").arg(&cut).arg("--force").output().unwrap().status.success());
    let onto = bin().arg("recover").arg(&cut).arg("-o").arg(&cut).arg("--force").output().unwrap();
    assert_eq!(onto.status.code(), Some(2));
    assert!(text(&onto.stderr).contains("that is FILE itself"), "{}", text(&onto.stderr));
    assert_eq!(std::fs::read(&cut).unwrap().len(), bytes.len() * 2 / 3);

    // A complete recording comes out with the same messages.
    let copy = dir.join("copy.mcap");
    let out = bin().arg("recover").arg(&whole).arg("-o").arg(&copy).output().unwrap();
    assert!(text(&out.stdout).contains("0 of"), "{}", text(&out.stdout));
    assert!(text(&out.stdout).ends_with("the file was complete (it had its summary)\n"), "{}", text(&out.stdout));
    assert_eq!(topic_counts(&copy), all);
}

#[test]
fn recover_says_what_to_do_with_what_it_cannot_recover() {
    let dir = scratch("cli-recover-errors");
    let missing = dir.join("none.mcap");
    let out = bin().arg("recover").arg(&missing).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("none.mcap: no such file (give the path of a recording"),
        "{}",
        text(&out.stderr)
    );

    let pdf = dir.join("paper.pdf");
    std::fs::write(&pdf, b"%PDF-1.7 not a recording\n").unwrap();
    let out = bin().arg("recover").arg(&pdf).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(text(&out.stderr).contains("paper.pdf is not an MCAP file"), "{}", text(&out.stderr));

    let empty = dir.join("empty.mcap");
    std::fs::write(&empty, [0x89, b'M', b'C', b'A', b'P', 0x30, b'\r', b'\n']).unwrap();
    let out = bin().arg("recover").arg(&empty).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = text(&out.stderr);
    assert!(err.contains("nothing to recover from") && err.contains("without a footer"), "{err}");
    assert!(!dir.join("empty.recovered.mcap").exists() && !dir.join("empty.recovered.mcap.partial").exists());

    let help = text(&bin().args(["recover", "--help"]).output().unwrap().stdout);
    for said in ["stops", "cleanly at the first", "the summary rebuilt", "Example:", "--force", "-o, --out <OUT>"] {
        assert!(help.contains(said), "--help does not say {said:?}:\n{help}");
    }
}

/// `tls-cert` writes a certificate and a private key (0600), and will not overwrite them
/// unasked; `serve` refuses a plaintext control channel beyond loopback, naming both ways out;
/// with the certificate it serves TLS 1.3 (ALPN `teleop/4`) that a client pinning the
/// certificate completes, and answers a `hello` inside it.
#[test]
fn tls_cert_makes_an_identity_that_serve_speaks_tls_with() {
    use std::io::{BufRead, BufReader, Write};
    use std::os::unix::fs::PermissionsExt;
    use teleop_protocol::control::{self, ClientMsg, ServerMsg};
    let dir = scratch("tls-cert");
    let (cert, key) = (dir.join("cert.pem"), dir.join("key.pem"));
    let (c, k) = (cert.to_str().unwrap(), key.to_str().unwrap());
    let out = run(&["tls-cert", "localhost", "127.0.0.1", "--cert", c, "--key", k]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains("for localhost, 127.0.0.1"), "{}", text(&out.stdout));
    assert_eq!(std::fs::metadata(&key).unwrap().permissions().mode() & 0o777, 0o600);
    assert!(std::fs::read_to_string(&cert).unwrap().starts_with("-----BEGIN CERTIFICATE-----"));
    let again = run(&["tls-cert", "localhost", "--cert", c, "--key", k]);
    assert_eq!(again.status.code(), Some(2));
    assert!(text(&again.stderr).contains("exists; say --force"), "{}", text(&again.stderr));

    let serve = |args: &[&str]| {
        bin().env("TELEOP_CREDENTIALS", "alice:alice-long-secret").arg("serve").args(args).output().unwrap()
    };
    let open = serve(&["--control", "0.0.0.0:0", "--stream", "127.0.0.1:0", "--duration", "1"]);
    assert_eq!(open.status.code(), Some(2), "{}", text(&open.stderr));
    let err = text(&open.stderr);
    assert!(err.contains("--tls-cert FILE --tls-key FILE") && err.contains("--insecure-plaintext"), "{err}");
    let half = serve(&["--tls-cert", c, "--duration", "1"]);
    assert_eq!(half.status.code(), Some(2), "{}", text(&half.stderr));

    let (mut srv, control_addr) =
        serving(&[("TELEOP_CREDENTIALS", "alice:alice-long-secret")], &["--tls-cert", c, "--tls-key", k]);
    let pinned = teleop_client_tls(&std::fs::read(&cert).unwrap());
    let name = rustls::pki_types::ServerName::try_from("localhost").unwrap();
    let conn = rustls::ClientConnection::new(pinned, name).unwrap();
    let sock = std::net::TcpStream::connect(&control_addr).unwrap();
    sock.set_read_timeout(Some(std::time::Duration::from_secs(5))).unwrap();
    let mut tls = rustls::StreamOwned::new(conn, sock);
    let hello = ClientMsg::Hello {
        version: teleop_protocol::PROTOCOL_VERSION,
        credential_id: "alice".into(),
        nonce: control::hex(&[7u8; 16]),
    };
    tls.write_all(control::to_line(&hello).as_bytes()).unwrap();
    assert_eq!(tls.conn.alpn_protocol(), Some(&b"teleop/4"[..]));
    assert_eq!(tls.conn.protocol_version(), Some(rustls::ProtocolVersion::TLSv1_3));
    // X25519, whose handshake is a quarter of P-384's (a client offering every group).
    assert_eq!(tls.conn.negotiated_key_exchange_group().map(|g| g.name()), Some(rustls::NamedGroup::X25519));
    let mut line = String::new();
    BufReader::new(&mut tls).read_line(&mut line).unwrap();
    assert!(matches!(control::parse_server(line.trim_end()).unwrap(), ServerMsg::Challenge { .. }), "{line}");
    let _ = srv.kill();
    let _ = srv.wait();
}

/// A client configuration that trusts `cert_pem` alone, TLS 1.3, ALPN `teleop/4`.
#[allow(deprecated)]
fn teleop_client_tls(cert_pem: &[u8]) -> std::sync::Arc<rustls::ClientConfig> {
    use rustls::pki_types::{pem::PemObject, CertificateDer};
    let mut roots = rustls::RootCertStore::empty();
    roots.add(CertificateDer::from_pem_slice(cert_pem).unwrap()).unwrap();
    let mut config =
        rustls::ClientConfig::builder_with_provider(std::sync::Arc::new(rustls::crypto::ring::default_provider()))
            .with_protocol_versions(&[&rustls::version::TLS13])
            .unwrap()
            .with_root_certificates(roots)
            .with_no_client_auth();
    config.alpn_protocols = vec![b"teleop/4".to_vec()];
    std::sync::Arc::new(config)
}
