use std::process::ExitCode;
use teleop_server::sim::{self, Scenario};

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    let text = match args.get(1) {
        Some(p) if std::path::Path::new(p).exists() => std::fs::read_to_string(p).unwrap(),
        Some(name) => sim::scenario::builtin(name).unwrap().to_string(),
        None => sim::scenario::builtin(sim::scenario::DEFAULT_SCENARIO).unwrap().to_string(),
    };
    let mut sc = Scenario::from_toml(&text).unwrap();
    if let Some(r) = args.get(2) {
        sc.run.rate_hz = r.parse().unwrap();
    }
    if let Some(d) = args.get(3) {
        sc.run.duration = d.parse().unwrap();
    }
    let every = std::env::var("DBG_EVERY").ok().and_then(|v| v.parse::<u64>().ok());
    let s = sim::run(&sc, |t| {
        if let Some(e) = every { if t.k % e == 0 {
            println!("{:.3} xm=({:.4},{:.4}) xs=({:.4},{:.4}) xi=({:.4},{:.4}) xi2=({:.4},{:.4}) fh=({:.3},{:.3}) fe=({:.3},{:.3}) fhat=({:.3},{:.3},{:.3},{:.3}) T1=({:.2},{:.2}) T2=({:.2},{:.2}) qdm=({:.3},{:.3}) qds=({:.3},{:.3})",
              t.t, t.x_m[0], t.x_m[1], t.x_s[0], t.x_s[1], t.xi[0], t.xi[1], t.xi_full[2], t.xi_full[3], t.f_h[0], t.f_h[1], t.f_e[0], t.f_e[1], t.f_hat[0], t.f_hat[1], t.f_hat[2], t.f_hat[3], t.t1[0], t.t1[1], t.t2[0], t.t2[1], t.qd_m[0], t.qd_m[1], t.qd_s[0], t.qd_s[1]);
        }}
    }, |_| {});
    println!("{s}");
    ExitCode::SUCCESS
}
