//! `device-sim`: the simulated haptic device of a client host, the same simulator as
//! `teleop-server device-sim`, so that a client host needs no server binary to try a local
//! device.

use teleop_shm::sim::{run_device, SimArgs};

pub fn main(args: &SimArgs) -> anyhow::Result<()> {
    run_device(args)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use crate::cli::args::{Cli, Command};
    use clap::{CommandFactory, Parser};

    fn sim_args(args: &[&str]) -> teleop_shm::sim::SimArgs {
        let cli = Cli::try_parse_from(std::iter::once("teleop-client").chain(args.iter().copied())).unwrap();
        let Command::DeviceSim(a) = cli.command else { panic!("not device-sim") };
        a
    }

    #[test]
    fn it_takes_the_server_simulators_flags_and_names_what_it_is_for() {
        let a = sim_args(&["device-sim", "--name", "dev0", "--rate", "500", "--stall", "1:10", "--shm-prefix", "t_"]);
        assert_eq!((a.name.as_str(), a.rate, a.stalls.as_slice()), ("dev0", 500.0, ["1:10".to_string()].as_slice()));
        assert_eq!((a.shm.root.to_str(), a.shm.prefix.as_str()), (Some("/tmp/iceoryx2"), "t_"));
        assert!(Cli::try_parse_from(["teleop-client", "device-sim"]).is_err(), "a device needs its name");
        let mut cmd = Cli::command();
        let help = cmd.find_subcommand_mut("device-sim").expect("the subcommand").render_long_help().to_string();
        assert!(help.contains("teleop-client run --device shm:NAME"), "{help}");
    }

    #[test]
    fn a_value_the_simulator_refuses_is_a_usage_error() {
        let e = super::main(&sim_args(&["device-sim", "--name", "dev0", "--rate", "1"])).unwrap_err();
        assert!(e.to_string().contains("--rate"), "{e}");
        assert_eq!(crate::cli::exit::code(&e), crate::cli::exit::USAGE);
    }
}
