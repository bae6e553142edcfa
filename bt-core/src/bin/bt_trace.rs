//! `bt-trace`: the conformance tracer (`run`), the benchmark (`bench`) and the
//! TreeNodesModel export (`models`). All logic lives in `bt_core::trace`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

const RUN_OPTIONS: &str =
    "Options after TREE.xml (the conformance contract, passed through as they are):
  --max-ticks K          tick at most K times (default 100)
  --tree ID              create tree ID instead of the main tree
  --plugin FILE.so       register the node types of a node plugin first (repeatable;
                         a name without a slash is looked for in the current directory)
  --max-nodes N          refuse a tree of more than N nodes (default: none; the tree's
                         nodes are bounded by memory, 1 GiB)
  --mode exactly|once    tickExactlyOnce (default) or tickOnce
  --bb KEY=VALUE         set a root blackboard entry after creation (repeatable)
  --set N:KEY=VALUE      set an entry before tick N (repeatable)
  --sleep-ms MS          sleep between ticks, waking at the tree's timers
  --keep-going           tick K times even after the root completes
  --no-idle              leave out changes to IDLE
  --trace                print every tick() call and halt of the test nodes
  --dump-bb              print the blackboards as JSON at the end
  --halt-at-end          halt the tree after the last tick
  --btlog FILE.btlog     write a Groot2 log
  --groot2 PORT          publish to Groot2 while running (REP on PORT, PUB on PORT + 1;
                         Groot2's default is 1667; feature groot2)
Values: true/false are bools, integers ints, numbers doubles, the rest strings; force a type
with str:, int:, double:, bool: (--bb s=str:RUNNING).
Exit status: 0 the run ended, 2 the tree could not be created, 3 a tick failed.";

/// BehaviorTree.CPP-compatible tracer, benchmark and model export of bt-core.
#[derive(Parser)]
#[command(name = "bt-trace", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Load a tree, tick it and print every status change, as BehaviorTree.CPP's tracer does.
    #[command(after_help = RUN_OPTIONS)]
    Run {
        /// The tree file.
        tree: PathBuf,
        /// The options listed below.
        #[arg(
            trailing_var_arg = true,
            allow_hyphen_values = true,
            value_name = "OPTIONS"
        )]
        options: Vec<String>,
    },
    /// Time loading and ticking a tree (or, with --scaling, loading generated trees).
    Bench {
        /// The tree file (not with --scaling).
        #[arg(required_unless_present = "scaling")]
        tree: Option<PathBuf>,
        /// Load time of generated trees of 1k, 10k and 100k nodes instead.
        #[arg(long)]
        scaling: bool,
        /// `--bb KEY=VALUE`, `--ticks N` for N ticks instead of 3 timed runs, `--parse-reps N`
        /// parses (20).
        #[arg(
            trailing_var_arg = true,
            allow_hyphen_values = true,
            value_name = "OPTIONS"
        )]
        options: Vec<String>,
    },
    /// Print the TreeNodesModel XML of every built-in node (for Groot2), and of the nodes of
    /// the plugins named.
    Models {
        /// A node plugin whose node types to list too (repeatable).
        #[arg(long = "plugin", value_name = "FILE.so")]
        plugins: Vec<String>,
    },
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            // --help and --version exit 0; usage errors 64, as before clap.
            return if e.use_stderr() {
                ExitCode::from(64)
            } else {
                ExitCode::SUCCESS
            };
        }
    };
    match cli.command {
        Command::Run { tree, options } => {
            let (text, code) = bt_core::trace::run(&tree, &options);
            print!("{text}");
            ExitCode::from(code)
        }
        Command::Models { plugins } => match bt_core::trace::models_with(&plugins) {
            Ok(text) => {
                print!("{text}");
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("bt-trace models: {e}");
                ExitCode::from(2)
            }
        },
        Command::Bench { scaling: true, .. } => {
            let defs = bt_core::trace::definitions_scaling(&[10_000, 20_000, 40_000], 3);
            match bt_core::trace::loading_scaling(&[1_000, 10_000, 100_000], 5)
                .and_then(|rows| defs.map(|d| (rows, d)))
            {
                Ok((rows, defs)) => {
                    for (n, ms) in rows {
                        println!(
                            "bt-load nodes={n} parse_ms={ms:.3} ns_per_node={:.0}",
                            ms * 1e6 / n as f64
                        );
                    }
                    for (n, ms) in defs {
                        println!(
                            "bt-load-defs trees={n} load_ms={ms:.1} us_per_tree={:.2}",
                            ms * 1e3 / n as f64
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
        Command::Bench {
            tree: Some(tree),
            options,
            ..
        } => match bt_core::trace::bench(&tree, &options) {
            Ok(f) => {
                println!(
                    "parse + instantiate, median of {}: {:.3} ms",
                    f.parse_reps, f.parse_ms
                );
                match f.fixed_ticks {
                    Some(n) => println!("ticks per second, over {n} ticks: {:.0}", f.ticks_per_s),
                    None => println!(
                        "ticks per second, median of 3 runs of 2 s: {:.0}",
                        f.ticks_per_s
                    ),
                }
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
        },
        Command::Bench { tree: None, .. } => {
            eprintln!("bt-trace bench: a tree file or --scaling");
            ExitCode::from(64)
        }
    }
}
