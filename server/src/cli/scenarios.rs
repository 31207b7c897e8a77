//! `scenarios`: every built-in of every kind, grouped by what they are; or one scenario (a
//! built-in or a file) as the TOML it loads as, which loads back as the same scenario.

use super::{Error, OrExit};
use teleop_core::catalog;

#[derive(clap::Args)]
pub struct Args {
    /// Print this scenario (a built-in name or a file) as TOML, to copy and edit.
    #[arg(long, value_name = "NAME|FILE")]
    pub show: Option<String>,
}

pub fn run(a: Args) -> Result<(), Error> {
    if let Some(name) = a.show {
        print!("{}", teleop_server::scenarios::load_any(&name, &[]).usage()?.to_toml());
        return Ok(());
    }
    let mut kind = None;
    for b in catalog::builtins() {
        // Parsed from the built-in's own text: a file of the same name in the working
        // directory is not what is listed.
        let sc = catalog::parse(b.text, &[])
            .map_err(|e| anyhow::anyhow!("the built-in scenario {} does not load: {e}", b.name))?;
        if kind != Some(b.what) {
            if kind.is_some() {
                println!();
            }
            println!("{}:", b.what);
            kind = Some(b.what);
        }
        println!("  {:24} {}", b.name, sc.description());
    }
    println!();
    println!("`scenarios --show NAME` prints one as TOML; `simulate NAME` runs it.");
    Ok(())
}
