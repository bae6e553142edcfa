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
    /// same trajectory.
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
}

/// `sotbt bench`: the control cycle, the simulation loop, or the Zenoh link.
pub(crate) fn command(a: BenchArgs) -> Result<u8, String> {
    if a.zenoh {
        return bench_zenoh();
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

/// `sotbt bench --zenoh`.
#[cfg(feature = "zenoh")]
pub(crate) fn bench_zenoh() -> Result<u8, String> {
    let b = sot_zenoh::bench_loop(2000, std::time::Duration::from_secs(3))
        .map_err(|e| e.to_string())?;
    say!(
        "zenoh-loop samples={} state_hz={:.1} state_p50_us={:.1} state_p99_us={:.1} rtt_p50_us={:.1} rtt_p99_us={:.1} rate_hz={:.1} stale_stops={}",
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
pub(crate) fn bench_zenoh() -> Result<u8, String> {
    Err("bench --zenoh: this sotbt was built without the `zenoh` feature (cargo run --release -p bt-sot-bridge --features zenoh --bin sotbt -- bench --zenoh)".into())
}
