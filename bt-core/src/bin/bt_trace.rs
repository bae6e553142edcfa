//! `bt-trace`: the conformance tracer (`run`), the benchmark (`bench`) and the
//! TreeNodesModel export (`models`). All logic lives in `bt_core::trace`.

use std::path::Path;
use std::process::ExitCode;

const USAGE: &str = "usage: bt-trace run TREE.xml [--max-ticks K] [--tree ID] [--mode exactly|once]
                      [--bb KEY=VALUE]... [--set N:KEY=VALUE]... [--sleep-ms MS]
                      [--keep-going] [--no-idle] [--trace] [--dump-bb] [--halt-at-end]
                      [--btlog FILE.btlog]
       bt-trace bench TREE.xml [--bb KEY=VALUE]... [--ticks N]   (N ticks instead of 3 timed runs)
       bt-trace bench --scaling (load time of generated 1k, 10k and 100k node trees)
       bt-trace models          (the TreeNodesModel XML, for Groot2)";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("run") if args.len() >= 2 => {
            let (text, code) = bt_core::trace::run(Path::new(&args[1]), &args[2..]);
            print!("{text}");
            ExitCode::from(code)
        }
        Some("models") => {
            print!("{}", bt_core::trace::models());
            ExitCode::SUCCESS
        }
        Some("bench") if args.get(1).map(String::as_str) == Some("--scaling") => {
            match bt_core::trace::loading_scaling(&[1_000, 10_000, 100_000], 5) {
                Ok(rows) => {
                    for (n, ms) in rows {
                        println!(
                            "bt-load nodes={n} parse_ms={ms:.3} ns_per_node={:.0}",
                            ms * 1e6 / n as f64
                        );
                    }
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("bt-trace bench --scaling: {e}");
                    ExitCode::from(2)
                }
            }
        }
        Some("bench") if args.len() >= 2 => {
            match bt_core::trace::bench(Path::new(&args[1]), &args[2..]) {
                Ok(f) => {
                    println!("parse + instantiate, median of 20: {:.3} ms", f.parse_ms);
                    println!(
                        "ticks per second, median of 3 runs of 2 s: {:.0}",
                        f.ticks_per_s
                    );
                    println!(
                        "bt-bench nodes={} parse_ms={:.3} ticks_per_s={:.0} ns_per_node={:.1}",
                        f.nodes,
                        f.parse_ms,
                        f.ticks_per_s,
                        1e9 / f.ticks_per_s / f.nodes.max(1) as f64
                    );
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("bt-trace bench: {e}");
                    ExitCode::from(2)
                }
            }
        }
        _ => {
            eprintln!("{USAGE}");
            ExitCode::from(64)
        }
    }
}
