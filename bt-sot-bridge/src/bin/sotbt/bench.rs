//! `sotbt bench`: the figures of the control cycle, the simulation loop and the link.

use crate::common::*;
use crate::*;

/// The arguments of `sotbt bench`.
#[derive(clap::Args)]
pub(crate) struct BenchArgs {
    /// Number of random states near the neutral pose.
    #[arg(long, default_value_t = 2000)]
    pub(crate) states: usize,
    /// Timed passes over the states for the native backend.
    #[arg(long, default_value_t = 5)]
    pub(crate) passes: usize,
    /// Skip the (slow) Clarabel run.
    #[arg(long)]
    pub(crate) no_clarabel: bool,
    /// Also time the half-space levels with their slacks as QP variables (the formulation
    /// the solver avoids): its QP grows as (7 + planes)², minutes per cycle at 2,000 planes.
    #[arg(long)]
    pub(crate) compare_slack: bool,
    /// Instead, time the whole loop on the physics world (the framework example in
    /// lockstep: BT, controller and a 1 ms physics step per cycle, single-threaded), and
    /// print `sim-step median_us=… p99_us=… rtf=… tracking_rms_rad=…` for the whole cycle and
    /// `sim-physics median_us=… p99_us=… share_of_cycle=…` for its physics step alone, on the
    /// same trajectory; then `sim-floor case=resting|held physics_us=… floor_us=…`: the same
    /// steps beside rapier's step on the same colliders without the arm's multibody.
    #[arg(long)]
    pub(crate) sim: bool,
    /// Runs of the physics loop (with --sim).
    #[arg(long, default_value_t = 3)]
    pub(crate) runs: usize,
    /// Instead, time the Zenoh link over loopback TCP (a robot served in this process on
    /// its own session): command-to-state round trip and the control rate achieved, as
    /// `zenoh-loop rtt_p50_us=… rtt_p99_us=… rate_hz=… stale_stops=…`. Needs the `zenoh`
    /// feature.
    #[arg(long)]
    pub(crate) zenoh: bool,
    /// With --zenoh: both sides connect to the Zenoh router at this endpoint instead of to
    /// each other (as peers, rmw_zenoh's deployment: they meet through the router, then talk
    /// directly).
    #[arg(long, requires = "zenoh")]
    pub(crate) via: Option<String>,
    /// With --via: both sides are Zenoh clients, so every sample crosses the router.
    #[arg(long, requires = "via")]
    pub(crate) client: bool,
    /// Instead, time the paper's experiment: `--trials` robustness trials (spread over the
    /// start positions) on 1 job and on 2, and print `experiment-rate trials=…
    /// jobs1_per_min=… jobs2_per_min=… speedup=… same_outcomes=…` (the trials are
    /// deterministic per seed, so both passes must give the same outcomes).
    #[arg(long)]
    pub(crate) experiment: bool,
    /// Trials of each pass (with --experiment).
    #[arg(long, default_value_t = 10)]
    pub(crate) trials: usize,
    /// Instead, time the cascade on these stacks (comma-separated: panda4, chain30, chain60,
    /// dualarm; `all` for every one) over `--states` states, and print per stack
    /// `hqp-stack stack=… joints=… levels=… states=… native_us=… native_qp_us=… failures=…
    /// qps_per_cycle=… iterations_per_qp=…` (medians per cycle: the whole cycle, timed in
    /// passes with no clock read inside it, and its QP solves alone, timed in passes between;
    /// then the QPs a cycle solved and their active-set iterations, means).
    #[arg(long, value_delimiter = ',')]
    pub(crate) stacks: Vec<String>,
    /// With --stacks: also write every QP the cascade solved, one more pass, as JSON lines
    /// (`stack`, `state`, `qp`, `n`, `h`, `g`, `c`, `l`, `u` and the answer `x`; ±∞ as null),
    /// for another solver to be timed on exactly these (scripts/bench-vs-daqp).
    #[arg(long, requires = "stacks")]
    pub(crate) dump_qps: Option<std::path::PathBuf>,
    /// With --stacks: also write each stack's levels at every state, as JSON lines (`stack`,
    /// `state`, `n`, the native `qdot`, and `levels`: per priority, highest first, its rows
    /// `a`, `lb`, `ub` as the solver reads them and `hard`; ±∞ as null), for a reference
    /// cascade to solve the same levels (scripts/bench-vs-daqp).
    #[arg(long, requires = "stacks")]
    pub(crate) dump_levels: Option<std::path::PathBuf>,
    /// With --stacks: instead, time each stack with the native backend's thin form for
    /// diagonal `H` and with the full factorisation, in alternate passes of one run, and print
    /// `hqp-thin stack=… full_us=… thin_us=… ratio=… max_dqdot=…`.
    #[arg(long, requires = "stacks")]
    pub(crate) compare_thin: bool,
    /// Instead, time recording as MCAP: the paper's pick-place-push run on the physics world
    /// in lockstep, recorded, and print `mcap-write cycles=… cycle_median_us=…
    /// capture_median_us=… record_median_us=… record_p99_us=… record_mean_us=…
    /// mcap_bytes_per_sim_s=… html_bytes_per_sim_s=…`: the whole control cycle (BT tick
    /// share, SoT, physics step) beside what the control thread spends handing a sample
    /// over (capture) and what the recorder spends per cycle writing (record: every 10th
    /// cycle writes), on the same run.
    #[arg(long)]
    pub(crate) mcap: bool,
}

/// `sotbt bench`: the control cycle, the simulation loop, or the Zenoh link.
pub(crate) fn command(a: BenchArgs) -> Result<u8, String> {
    if a.zenoh {
        return bench_zenoh(a.via.as_deref(), a.client);
    }
    if a.mcap {
        return bench_mcap();
    }
    if a.experiment {
        bounded("--trials", a.trials, 1, 10_000)?;
        return bench_experiment(a.trials);
    }
    if !a.stacks.is_empty() {
        bounded("--states", a.states, 1, 1_000_000)?;
        bounded("--passes", a.passes, 1, 10_000)?;
        let names: Vec<String> = if a.stacks.iter().any(|s| s == "all") {
            crate::hqp_bench::STACKS
                .iter()
                .map(|s| s.to_string())
                .collect()
        } else {
            a.stacks.clone()
        };
        if a.compare_thin {
            crate::hqp_bench::compare_thin(&names, a.states, a.passes, |l| say!("{l}"))?;
            return Ok(code::SUCCESS);
        }
        crate::hqp_bench::run(
            &names,
            a.states,
            a.passes,
            a.dump_qps.as_deref(),
            a.dump_levels.as_deref(),
            |l| say!("{l}"),
        )?;
        return Ok(code::SUCCESS);
    }
    if a.sim {
        bounded("--runs", a.runs, 1, 1000)?;
        crate::figures::run_sim_report(a.runs, |l| say!("{l}"))?;
        return Ok(code::SUCCESS);
    }
    bounded("--states", a.states, 1, 1_000_000)?;
    bounded("--passes", a.passes, 1, 10_000)?;
    crate::figures::run_report(a.states, a.passes, !a.no_clarabel, a.compare_slack, |l| {
        say!("{l}")
    });
    Ok(code::SUCCESS)
}

/// `sotbt bench --experiment`: trials per minute on 1 and 2 jobs, the same trials.
fn bench_experiment(trials: usize) -> Result<u8, String> {
    use bt_sot_bridge::experiment as ex;
    let template = ex::TrialSpec::new(ex::Protocol::Robustness, 0, 1);
    let specs = ex::protocol_trials(ex::Protocol::Robustness, trials, 1, &template);
    let mut passes = Vec::new();
    for jobs in [1usize, 2] {
        let t0 = std::time::Instant::now();
        let done = std::sync::atomic::AtomicUsize::new(0);
        let results = ex::run_trials(&specs, jobs, None, |_| {
            let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            warn!("[sotbt] bench --experiment: {jobs} job(s), trial {n}/{trials}");
        })?;
        let wall = t0.elapsed().as_secs_f64();
        let outcomes: Vec<(bool, u32, u64)> = results
            .iter()
            .map(|r| (r.success, r.attempts, r.duration.to_bits()))
            .collect();
        passes.push((60.0 * trials as f64 / wall, outcomes));
    }
    let (one, two) = (&passes[0], &passes[1]);
    say!(
        "experiment-rate trials={trials} jobs1_per_min={:.1} jobs2_per_min={:.1} speedup={:.2} same_outcomes={} cores={}",
        one.0,
        two.0,
        two.0 / one.0,
        one.1 == two.1,
        std::thread::available_parallelism().map_or(0, std::num::NonZero::get)
    );
    Ok(code::SUCCESS)
}

/// `sotbt bench --mcap`.
fn bench_mcap() -> Result<u8, String> {
    use bt_sot_bridge::example::{CycleSample, McapTap, Session};
    use bt_sot_bridge::stats::Histogram;
    use std::time::Instant;
    let dir = std::env::temp_dir().join(format!("sotbt-bench-mcap-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let path = dir.join("run.mcap");
    let scene = sot_sim::Scene::embedded();
    let world = sot_sim::SimWorld::new(scene.clone(), 1).map_err(|e| e.to_string())?;
    let mut s = Session::with_driver(
        bt_sot_bridge::experiment::PICK_PLACE_PUSH,
        std::path::Path::new("examples/pick-place-push/tree.xml"),
        Arc::new(sot_panda::Panda::new()),
        Box::new(world),
        sot_core::registry::Registry::with_linked(),
    )?;
    bt_sot_bridge::experiment::write_scene(&s.tree, &scene);
    let setup = bt_sot_bridge::mcap_log::McapSetup::new(
        s.controller.robot_arc(),
        bt_sot_bridge::mcap_log::panda_urdf(),
        Some(bt_sot_bridge::mcap_log::sim_world(&*s.robot).ok_or("no physics world")?),
    )?;
    let mut tap = McapTap::attach(&mut s, &path, setup, 10)?;
    let (mut cycle, mut capture, mut record) =
        (Histogram::new(), Histogram::new(), Histogram::new());
    let (mut record_sum, mut k) = (0.0, 0u64);
    let dt = 1e-3;
    loop {
        let t = k as f64 * dt;
        let t0 = Instant::now();
        if k.is_multiple_of(10) && s.tick_at(t)? != bt_core::NodeStatus::Running {
            break;
        }
        s.control_cycle(t, dt);
        let t1 = Instant::now();
        let v = CycleSample::capture_with(t + dt, s.measured_q(), &s.controller, &*s.robot);
        let t2 = Instant::now();
        tap.record(&v, &s.stack.load());
        let t3 = Instant::now();
        cycle.record((t1 - t0).as_secs_f64() * 1e6);
        capture.record((t2 - t1).as_secs_f64() * 1e6);
        let r = (t3 - t2).as_secs_f64() * 1e6;
        record.record(r);
        record_sum += r;
        k += 1;
        if t > 60.0 {
            return Err("bench --mcap: the run did not end in 60 s".into());
        }
    }
    let file = tap.finish()?;
    let bytes = std::fs::read(&file).map_err(|e| format!("{}: {e}", file.display()))?;
    let data = bt_sot_bridge::mcap_log::replay::read(&bytes)?;
    let html = bt_sot_bridge::mcap_log::replay::html(&data, "bench");
    let sim_s = k as f64 * dt;
    say!(
        "mcap-write cycles={k} sim_s={sim_s:.2} cycle_median_us={:.2} capture_median_us={:.3} record_median_us={:.3} record_p99_us={:.2} record_mean_us={:.3} mcap_bytes_per_sim_s={:.0} html_bytes_per_sim_s={:.0}",
        cycle.quantile(0.5),
        capture.quantile(0.5),
        record.quantile(0.5),
        record.quantile(0.99),
        record_sum / k.max(1) as f64,
        bytes.len() as f64 / sim_s,
        html.len() as f64 / sim_s
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(code::SUCCESS)
}

/// `sotbt bench --zenoh`.
#[cfg(feature = "zenoh")]
pub(crate) fn bench_zenoh(via: Option<&str>, client: bool) -> Result<u8, String> {
    let path = match via {
        None => sot_zenoh::BenchPath::Direct,
        Some(e) => sot_zenoh::BenchPath::Router {
            endpoint: e.to_owned(),
            client,
        },
    };
    let b = sot_zenoh::bench_loop_via(2000, std::time::Duration::from_secs(3), &path)
        .map_err(|e| e.to_string())?;
    let label = match (via, client) {
        (None, _) => "direct".to_owned(),
        (Some(e), false) => format!("router_peers:{e}"),
        (Some(e), true) => format!("router_clients:{e}"),
    };
    say!(
        "zenoh-loop path={label} samples={} state_hz={:.1} state_p50_us={:.1} state_p99_us={:.1} rtt_p50_us={:.1} rtt_p99_us={:.1} rate_hz={:.1} stale_stops={}",
        b.samples,
        b.state_hz,
        b.state_p50_us,
        b.state_p99_us,
        b.rtt_p50_us,
        b.rtt_p99_us,
        b.rate_hz,
        b.stale_stops
    );
    Ok(code::SUCCESS)
}

#[cfg(not(feature = "zenoh"))]
pub(crate) fn bench_zenoh(_: Option<&str>, _: bool) -> Result<u8, String> {
    Err("bench --zenoh: this sotbt was built without the `zenoh` feature (cargo run --release -p bt-sot-bridge --features zenoh --bin sotbt -- bench --zenoh)".into())
}
