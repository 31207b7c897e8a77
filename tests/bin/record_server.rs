//! A recording server as a process of its own, for the tests that kill it: the server
//! `teleop-server serve --record DIR` runs (a test cannot name another package's binary), on
//! loopback ports of the system's choosing.
//!
//!     teleop-record-server DIR ID:SECRET
//!
//! Prints `control HOST:PORT` once it serves, then serves until it is killed, or until its
//! stdin closes (the test that started it is gone).

use std::io::{Read, Write};
use teleop_core::credential::Credential;
use teleop_server::serve::{Server, ServerConfig};

fn main() -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [dir, credential] = &args[..] else {
        eprintln!("usage: teleop-record-server DIR ID:SECRET");
        return std::process::ExitCode::from(2);
    };
    let credential: Credential = match credential.parse() {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return std::process::ExitCode::from(2);
        }
    };
    let config = ServerConfig { record_dir: Some(dir.into()), ..ServerConfig::loopback(1000.0, Vec::new()) }
        .with_credentials(&[credential]);
    let server = match Server::start(config) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: cannot start the server: {e}");
            return std::process::ExitCode::FAILURE;
        }
    };
    println!("control {}", server.control_addr);
    let _ = std::io::stdout().flush();
    let _ = std::io::stdin().read_to_end(&mut Vec::new());
    server.stop();
    std::process::ExitCode::SUCCESS
}
