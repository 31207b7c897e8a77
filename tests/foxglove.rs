//! Foxglove live (`serve --foxglove`): a Foxglove WebSocket client that shares no code with the
//! server (Python's `websockets`, `tests/py/foxglove_live.py`) connects to a server with a
//! session running, decodes the advertised channels, and checks every `foxglove.SceneUpdate`
//! against the tick sent with the same timestamp; requests that are not the protocol's get an
//! error status and leave the connection and the session undisturbed.

use nalgebra::Vector2;
use std::process::Command;
use std::sync::atomic::Ordering::Relaxed;
use std::time::Duration;
use teleop_client::{Connection, SimMaster};
use teleop_core::sim::{scenario, Scenario};
use teleop_plants::StepConfig;
use teleop_protocol::control::ScenarioRequest;
use teleop_server::serve::{Server, ServerConfig};
use teleop_tests as support;

const SECRET: &[u8] = b"test-secret";

/// A served session seen live: the scene of every frame draws its tick, at about 30 Hz; the
/// view withdraws the session's channels once it ends; a client without the protocol's
/// subprotocol is refused, and a connection that never finishes its handshake stalls nobody;
/// the session's coordination is what it is without a viewer.
#[test]
fn a_foxglove_client_sees_each_session_drawn_as_its_ticks_say() {
    let _rt = support::real_time();
    support::in_up_to_runs(3, || {
        let config = ServerConfig {
            foxglove: Some("127.0.0.1:0".parse().unwrap()),
            ..ServerConfig::loopback(1000.0, vec![("test".into(), SECRET.to_vec())])
        };
        let srv = Server::start(config).expect("server starts");
        let url = format!("ws://{}", srv.foxglove_addr.expect("the view's address"));
        let addr = srv.control_addr;
        let session = std::thread::spawn(move || {
            let sc = Scenario::from_toml(scenario::builtin("umif-assist").unwrap()).unwrap();
            let mut conn =
                Connection::join(addr, "test", SECRET, ScenarioRequest::Builtin { name: "umif-assist".into() })
                    .expect("join");
            let q0 = Vector2::new(sc.master.q0_deg[0].to_radians(), sc.master.q0_deg[1].to_radians());
            let mut master = SimMaster::new(sc.master.arm(), q0, sc.operator, StepConfig::default());
            let report = teleop_client::drive(&mut conn, &mut master, 5.0).expect("drive");
            conn.finish().expect("leave");
            report
        });
        std::thread::sleep(Duration::from_millis(300));
        // A connection that never sends its handshake: it must stall nobody, and is dropped.
        let silent = std::net::TcpStream::connect(srv.foxglove_addr.unwrap()).unwrap();
        let out = Command::new(support::python())
            .arg(support::workspace_root().join("tests/py/foxglove_live.py"))
            .arg(&url)
            .arg("2.5")
            .output()
            .expect("run the Python client");
        let drove = session.join().expect("the session's thread");
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "foxglove_live.py failed ({}):\n{}{stdout}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
        let r: serde_json::Value = serde_json::from_str(stdout.trim()).expect("the client's report is JSON");
        println!("Foxglove client: {r}");
        let counters = srv.foxglove_counters.clone().expect("the view's counters");
        srv.stop();
        assert_eq!(r["refused_without_subprotocol"], 400);
        assert_eq!(r["server"], "teleop-server");
        let topics: Vec<String> = serde_json::from_value(r["topics"].clone()).unwrap();
        assert_eq!(topics.len(), 3);
        assert!(topics.iter().all(|t| t.starts_with("/session_")), "{topics:?}");
        // 2.5 s at 30 frames a second: 75, less what a loaded machine delays.
        let scenes = r["scenes"].as_u64().unwrap();
        assert!((40..=80).contains(&scenes), "{scenes} scenes in 2.5 s");
        assert_eq!(r["unmatched"], 0, "every scene has its tick");
        assert!(r["matched"].as_u64().unwrap() + 1 >= scenes, "{r}");
        assert!(r["tfs"].as_u64().unwrap() >= scenes.saturating_sub(2));
        assert!(r["worst_m"].as_f64().unwrap() < 1e-9, "a scene drew {} m from its tick", r["worst_m"]);
        assert_eq!(r["unadvertised"], true, "the ended session's channels were not withdrawn");
        assert_eq!(counters.bad_input.load(Relaxed), 2);
        // The client without the subprotocol, and the silent connection after its second.
        assert_eq!(counters.refused.load(Relaxed), 2);
        // One viewer finished its handshake, and reading as it went it missed nothing.
        assert_eq!(counters.viewers.load(Relaxed), 1);
        assert_eq!(counters.unsent.load(Relaxed), 0, "a viewer reading everything was sent everything");
        println!("frames the view's queue had no room for: {}", counters.dropped.load(Relaxed));
        drop(silent);
        // The bad requests disturbed nothing: the session ran to its end, coordinated.
        assert_eq!(drove.refused, 0);
        assert!(drove.e12_max_tail < 5e-3, "‖e12‖ {} m in the tail", drove.e12_max_tail);
    });
}
