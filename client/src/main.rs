fn main() {
    eprintln!(
        "teleop-client (protocol v{}): the network transport is not built yet; \
         run `teleop-server simulate` for a headless master+slave session.",
        teleop_client::PROTOCOL_VERSION
    );
    std::process::exit(2);
}
