//! omnirt-router: the Zenoh router on the robot's SBC for boards that reach it over a UART.
//!
//! The eclipse-zenoh Python wheel the master runs has no serial transport, so boards on
//! `serial/...` locators join this router, which links to the master's router over TCP.
//!
//! Usage: omnirt-router --listen LOCATOR [--listen ...] [--connect LOCATOR ...]
//!                      [--config FILE.json5] [--lease-ms MS] [--log LEVEL]
//! Every flag may repeat. Scouting (multicast and gossip) is off: a robot's processes find each
//! other through configured locators only, as everywhere in omnirt. Exits 0 on SIGINT/SIGTERM,
//! 2 on a bad command line, 1 when the session cannot open (the reason on stderr).
//!
//! Lease: 1 s by default (keep-alive every 250 ms). A serial line gives no FIN: a board that
//! stops answering is dropped within a second, and boards see a dead router as fast.

use std::process::ExitCode;

struct Args {
    listen: Vec<String>,
    connect: Vec<String>,
    config: Option<String>,
    log: String,
    lease_ms: u64,
}

const USAGE: &str = "usage: omnirt-router --listen LOCATOR [--listen LOCATOR ...] [--connect LOCATOR ...] \
[--config FILE.json5] [--lease-ms MS] [--log error|warn|info|debug]\n\
  LOCATOR: serial/<device>#baudrate=<N> (e.g. serial//dev/ttyACM0#baudrate=921600) or tcp/<host>:<port>";

fn parse(argv: &[String]) -> Result<Args, String> {
    let mut a = Args { listen: vec![], connect: vec![], config: None, log: "warn".into(), lease_ms: 1000 };
    let mut it = argv.iter();
    while let Some(flag) = it.next() {
        let mut value = |name: &str| it.next().cloned().ok_or_else(|| format!("{name} needs a value"));
        match flag.as_str() {
            "--listen" => a.listen.push(check_locator("--listen", &value("--listen")?)?),
            "--connect" => a.connect.push(check_locator("--connect", &value("--connect")?)?),
            "--config" => a.config = Some(value("--config")?),
            "--log" => a.log = value("--log")?,
            "--lease-ms" => {
                let v = value("--lease-ms")?;
                a.lease_ms = match v.parse::<u64>() {
                    Ok(n) if (100..=600_000).contains(&n) => n,
                    _ => return Err(format!("--lease-ms must be 100..600000, got {v:?}")),
                };
            }
            "-h" | "--help" => return Err(String::new()),
            other => return Err(format!("unknown argument {other:?}")),
        }
    }
    if a.listen.is_empty() && a.config.is_none() {
        return Err("nothing to listen on: give --listen (or a --config that has listen endpoints)".into());
    }
    Ok(a)
}

/// A locator the router can use: `tcp/HOST:PORT` or `serial/DEVICE[#baudrate=N]`.
fn check_locator(flag: &str, loc: &str) -> Result<String, String> {
    if let Some(rest) = loc.strip_prefix("tcp/") {
        let port = rest.rsplit_once(':').map(|(_, p)| p).unwrap_or("");
        if port.parse::<u16>().is_err() {
            return Err(format!("{flag} {loc:?}: a tcp locator is tcp/HOST:PORT"));
        }
        return Ok(loc.to_string());
    }
    if let Some(rest) = loc.strip_prefix("serial/") {
        let (dev, params) = rest.split_once('#').unwrap_or((rest, ""));
        if dev.is_empty() {
            return Err(format!("{flag} {loc:?}: a serial locator names a device, serial//dev/ttyACM0"));
        }
        for p in params.split(';').filter(|p| !p.is_empty()) {
            if let Some(b) = p.strip_prefix("baudrate=") {
                if b.parse::<u32>().map(|v| v == 0).unwrap_or(true) {
                    return Err(format!("{flag} {loc:?}: baudrate must be a positive whole number"));
                }
            }
        }
        return Ok(loc.to_string());
    }
    Err(format!("{flag} {loc:?}: not a locator (tcp/HOST:PORT or serial/DEVICE#baudrate=N)"))
}

fn json_list(v: &[String]) -> String {
    serde_json::to_string(v).expect("a list of strings serialises")
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> ExitCode {
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let args = match parse(&argv) {
        Ok(a) => a,
        Err(e) => {
            if !e.is_empty() {
                eprintln!("omnirt-router: {e}");
            }
            eprintln!("{USAGE}");
            return ExitCode::from(if e.is_empty() { 0 } else { 2 });
        }
    };
    zenoh::init_log_from_env_or(args.log.as_str());
    let mut config = match &args.config {
        Some(path) => match zenoh::Config::from_file(path) {
            Ok(c) => c,
            Err(e) => {
                eprintln!("omnirt-router: {path}: {e}");
                return ExitCode::from(2);
            }
        },
        None => zenoh::Config::default(),
    };
    let settings = [
        ("mode", "\"router\"".to_string()),
        ("transport/link/tx/lease", args.lease_ms.to_string()),
        ("transport/link/tx/keep_alive", "4".to_string()),
        ("scouting/multicast/enabled", "false".to_string()),
        ("scouting/gossip/enabled", "false".to_string()),
        // A router timestamps every sample it routes unless told not to: 26 bytes per message on
        // a board's line that no omnirt process reads.
        ("timestamping/enabled", "false".to_string()),
    ];
    for (k, v) in settings.iter() {
        if let Err(e) = config.insert_json5(k, v) {
            eprintln!("omnirt-router: config {k}: {e}");
            return ExitCode::from(2);
        }
    }
    if !args.listen.is_empty() {
        if let Err(e) = config.insert_json5("listen/endpoints", &json_list(&args.listen)) {
            eprintln!("omnirt-router: --listen: {e}");
            return ExitCode::from(2);
        }
    }
    if !args.connect.is_empty() {
        if let Err(e) = config.insert_json5("connect/endpoints", &json_list(&args.connect)) {
            eprintln!("omnirt-router: --connect: {e}");
            return ExitCode::from(2);
        }
    }
    let session = match zenoh::open(config).await {
        Ok(s) => s,
        Err(e) => {
            eprintln!("omnirt-router: cannot open the router (listen {:?}, connect {:?}): {e}", args.listen, args.connect);
            return ExitCode::from(1);
        }
    };
    eprintln!("omnirt-router: up, zid {}, listening on {}", session.zid(), args.listen.join(", "));
    let mut term = match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("omnirt-router: cannot watch SIGTERM: {e}");
            return ExitCode::from(1);
        }
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {},
        _ = term.recv() => {},
    }
    if let Err(e) = session.close().await {
        eprintln!("omnirt-router: close: {e}");
    }
    eprintln!("omnirt-router: stopped");
    ExitCode::SUCCESS
}
