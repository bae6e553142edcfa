//! `sotbt experiment`: the paper's protocols, trial by trial.

use crate::common::*;
use crate::*;

/// The arguments of `sotbt experiment`.
#[derive(clap::Args)]
pub(crate) struct ExperimentArgs {
    /// robustness, local, global, all or scenes.
    #[arg(value_enum)]
    pub(crate) which: Which,
    /// Trials of each protocol in all, over all the start positions (default: 50 for
    /// robustness, 25 for local and global, 10 per scene variant). Robustness deals them out
    /// in one block per position and local/global go round the positions, so fewer trials
    /// than positions (5) cover only the first ones. See --per-position.
    #[arg(long, conflicts_with = "per_position")]
    pub(crate) trials: Option<usize>,
    /// Trials at each start position instead (each protocol, each scene variant): 10 is the
    /// paper's Table I (5 positions × 10).
    #[arg(long)]
    pub(crate) per_position: Option<usize>,
    /// Seed of the whole experiment (each trial derives its own).
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
    /// Threads (default: the number of cores).
    #[arg(long)]
    pub(crate) jobs: Option<usize>,
    /// Scene file (JSON; default: the embedded scene). Its start positions are the
    /// robustness protocol's.
    #[arg(long)]
    pub(crate) scene: Option<std::path::PathBuf>,
    /// Camera model (default: the scene's, realistic in the embedded scene).
    #[arg(long, value_enum)]
    pub(crate) camera: Option<CameraArg>,
    /// Perception noise, mm: the realistic model's axial σ at 1.5 m (the scene's is
    /// 3.05 mm; the other σ's scale with it), or the ideal model's σ per axis. 0 is the
    /// true pose.
    #[arg(long)]
    pub(crate) noise_mm: Option<f64>,
    /// The realistic camera's per-trial bias: σ per axis, mm (the scene's: 1.5 lateral,
    /// 3 axial).
    #[arg(long)]
    pub(crate) bias_mm: Option<f64>,
    /// Feed the tree the camera's raw estimates (no filter).
    #[arg(long)]
    pub(crate) no_filter: bool,
    /// Where the global disturbance may put the cube: x_min,x_max,y_min,y_max (m;
    /// default: anywhere free on the table 0.30–0.72 m from the base).
    #[arg(long, value_delimiter = ',', num_args = 4)]
    pub(crate) disturbance_region: Option<Vec<f64>>,
    /// Run the robustness protocol at noise 0, 1, 2, …, 15 mm and print the success rate
    /// (overall and first attempt, with 95 % intervals) against the noise.
    #[arg(long)]
    pub(crate) sweep: bool,
    /// Re-run one trial from its seed (the `seed` column of trials.csv, or a failure
    /// line) with the protocol given and `--position`, and trace it: prints each change of
    /// the running leaves with where the cube, its estimate and the hand were, and writes
    /// the timeline every 0.1 s to `trace-…csv`, its .btlog and its storyboard.
    #[arg(long, value_name = "TRIAL_SEED")]
    pub(crate) trial: Option<u64>,
    /// Continue an interrupted run: the trials already in --out's trials.csv (the same
    /// command, seed and flags) are not run again, and the tables cover them all.
    #[arg(long, conflicts_with = "trial")]
    pub(crate) resume: bool,
    /// The start position (1–5) of the `--trial` to re-run.
    #[arg(long, default_value_t = 1, requires = "trial")]
    pub(crate) position: usize,
    /// BT rate, Hz.
    #[arg(long, default_value_t = 100.0)]
    pub(crate) bt_hz: f64,
    /// SoT rate, Hz (a multiple of 1 Hz dividing 1000: the physics step is 1 ms).
    #[arg(long, default_value_t = 1000.0)]
    pub(crate) sot_hz: f64,
    /// Output folder.
    #[arg(long, default_value = "out/experiment")]
    pub(crate) out: std::path::PathBuf,
    /// Record trials as MCAP into DIR (`sotbt replay`, Foxglove, `ros2 bag`): every failed
    /// trial, and the first successful one of each protocol, as PROTOCOL-pN-sSEED.mcap.
    /// With --trial, that one trial.
    #[arg(long, value_name = "DIR")]
    pub(crate) mcap: Option<std::path::PathBuf>,
}

/// Trials of one protocol: `--trials` in all, or `--per-position` times the start positions
/// of `t`'s scene, or `default`.
fn trial_count(
    a: &ExperimentSettings,
    default: usize,
    t: &bt_sot_bridge::experiment::TrialSpec,
) -> usize {
    match (a.trials, a.per_position) {
        (Some(n), _) => n,
        (None, Some(k)) => k * t.scene.cube.start_positions.len().max(1),
        (None, None) => default,
    }
}

/// `sotbt experiment`.
pub(crate) fn command(a: ExperimentArgs) -> Result<u8, String> {
    experiment(&ExperimentSettings {
        which: a.which,
        trials: a.trials,
        per_position: a.per_position,
        seed: a.seed,
        jobs: a.jobs,
        scene: a.scene,
        camera: a.camera,
        noise_mm: a.noise_mm,
        bias_mm: a.bias_mm,
        no_filter: a.no_filter,
        disturbance_region: a.disturbance_region,
        sweep: a.sweep,
        trial: a.trial,
        position: a.position,
        resume: a.resume,
        bt_hz: a.bt_hz,
        sot_hz: a.sot_hz,
        out: a.out,
        mcap: a.mcap,
    })
}

/// `sotbt experiment <protocol> --trial SEED --position N`: one trial, traced.
pub(crate) fn trace_trial(
    a: &ExperimentSettings,
    template: &bt_sot_bridge::experiment::TrialSpec,
    trial_seed: u64,
) -> Result<(), String> {
    use bt_sot_bridge::experiment::{self as ex, Protocol};
    let protocol = match a.which {
        Which::Robustness => Protocol::Robustness,
        Which::Local => Protocol::Local,
        Which::Global => Protocol::Global,
        Which::All | Which::Scenes => {
            return Err(
                "--trial re-runs one trial: give its protocol (robustness, local or global)".into(),
            );
        }
    };
    let positions = template.scene.cube.start_positions.len();
    if !(1..=positions).contains(&a.position) {
        return Err(format!(
            "--position {}: the scene has start positions 1–{positions}",
            a.position
        ));
    }
    let mut spec = template.clone();
    spec.protocol = protocol;
    spec.position = a.position - 1;
    spec.seed = trial_seed;
    spec.trace = true;
    let out = a.out.as_path();
    let stem = format!("{}-p{}-s{trial_seed}", protocol.name(), a.position);
    let btlog = out.join(format!("{stem}.btlog"));
    let rec = match &a.mcap {
        Some(d) => {
            std::fs::create_dir_all(d).map_err(|e| format!("{}: {e}", d.display()))?;
            Some(d.join(format!("{stem}.mcap")))
        }
        None => None,
    };
    let r = ex::run_trial_recorded(&spec, Some(&btlog), rec.as_deref())?;
    if let Some(p) = &rec {
        say!("wrote {}", p.display());
    }
    let fmt3 = |v: &[f64; 3]| format!("({:.3}, {:.3}, {:.3})", v[0], v[1], v[2]);
    let mut last: Option<(&[String], &[String])> = None;
    for row in &r.timeline {
        let now = (row.running.as_slice(), row.tasks.as_slice());
        if last != Some(now) {
            say!(
                "{:6.2} s  attempt {}  cube {}{}  estimate {}  hand {}  width {:.0} mm  running: {}",
                row.t,
                row.attempt,
                fmt3(&row.cube),
                if row.carried { " (carried)" } else { "" },
                row.estimate.as_ref().map_or("none".to_owned(), fmt3),
                fmt3(&row.tcp),
                row.width * 1e3,
                if row.running.is_empty() {
                    "-".to_owned()
                } else {
                    row.running.join(", ")
                }
            );
            if last.is_none_or(|l| l.1 != now.1) {
                say!("          tasks: {}", row.tasks.join(", "));
            }
            last = Some(now);
        }
    }
    for l in ex::failure_lines(std::slice::from_ref(&r)) {
        say!("{l}");
    }
    let csv = out.join(format!("trace-{stem}.csv"));
    std::fs::write(&csv, ex::timeline_csv(&r.timeline))
        .map_err(|e| format!("{}: {e}", csv.display()))?;
    let svg = out.join(format!("storyboard-{stem}.svg"));
    std::fs::write(&svg, ex::storyboard_svg(&r)?).map_err(|e| format!("{}: {e}", svg.display()))?;
    say!(
        "trial {}: {}; wrote {}, {} and {}",
        trial_seed,
        if r.success { "success" } else { "failure" },
        csv.display(),
        btlog.display(),
        svg.display()
    );
    Ok(())
}

pub(crate) struct ExperimentSettings {
    pub(crate) which: Which,
    pub(crate) trials: Option<usize>,
    pub(crate) per_position: Option<usize>,
    pub(crate) seed: u64,
    pub(crate) jobs: Option<usize>,
    pub(crate) scene: Option<std::path::PathBuf>,
    pub(crate) camera: Option<CameraArg>,
    pub(crate) noise_mm: Option<f64>,
    pub(crate) bias_mm: Option<f64>,
    pub(crate) no_filter: bool,
    pub(crate) disturbance_region: Option<Vec<f64>>,
    pub(crate) sweep: bool,
    pub(crate) trial: Option<u64>,
    pub(crate) position: usize,
    pub(crate) resume: bool,
    pub(crate) bt_hz: f64,
    pub(crate) sot_hz: f64,
    pub(crate) out: std::path::PathBuf,
    pub(crate) mcap: Option<std::path::PathBuf>,
}

pub(crate) fn experiment(a: &ExperimentSettings) -> Result<u8, String> {
    use bt_sot_bridge::experiment::{self as ex, Protocol};
    use sot_sim::scene::CameraModel;
    let (bt_hz, sot_hz, seed, out) = (a.bt_hz, a.sot_hz, a.seed, a.out.as_path());
    if !(bt_hz > 0.0 && sot_hz > 0.0 && sot_hz <= 1000.0 && bt_hz <= sot_hz) {
        return Err("--bt-hz and --sot-hz must be positive, with bt ≤ sot ≤ 1000".into());
    }
    for (flag, v) in [("--noise-mm", a.noise_mm), ("--bias-mm", a.bias_mm)] {
        if let Some(n) = v
            && !(n.is_finite() && n >= 0.0)
        {
            return Err(format!("{flag} {n}: must be ≥ 0"));
        }
    }
    if let Some(n) = a.per_position {
        bounded("--per-position", n, 1, 20_000)?;
    }
    if let Some(n) = a.trials {
        bounded("--trials", n, 1, 100_000)?;
    }
    if let Some(n) = a.jobs {
        bounded("--jobs", n, 1, 1024)?;
    }
    let jobs = a
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    let (scene, scene_name) = match &a.scene {
        Some(p) => (
            sot_sim::Scene::from_file(p).map_err(|e| e.to_string())?,
            p.display().to_string(),
        ),
        None => (sot_sim::Scene::embedded(), "embedded".to_owned()),
    };
    let mut template = ex::TrialSpec::on(
        std::sync::Arc::new(scene),
        &scene_name,
        Protocol::Robustness,
        0,
        0,
    );
    if let Some(c) = a.camera {
        template.camera = match c {
            CameraArg::Realistic => CameraModel::Realistic,
            CameraArg::Ideal => CameraModel::Ideal,
        };
    }
    template.noise_m = a.noise_mm.map(|n| n * 1e-3);
    template.bias_sigma_m = a.bias_mm.map(|n| n * 1e-3);
    if a.no_filter {
        template.filter = false;
    }
    if let Some(r) = &a.disturbance_region {
        let [x0, x1, y0, y1] = [r[0], r[1], r[2], r[3]];
        if !(x0 < x1 && y0 < y1 && r.iter().all(|v| v.is_finite())) {
            return Err(format!(
                "--disturbance-region {x0},{x1},{y0},{y1}: needs x_min < x_max and y_min < y_max"
            ));
        }
        template.disturbance_region = Some([x0, x1, y0, y1]);
    }
    template.bt_hz = bt_hz;
    template.sot_hz = sot_hz;
    // Checks the camera's settings before any trial runs.
    template.world_scene()?;
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    if let Some(d) = &a.mcap {
        std::fs::create_dir_all(d).map_err(|e| format!("{}: {e}", d.display()))?;
    }
    if let Some(trial_seed) = a.trial {
        return trace_trial(a, &template, trial_seed).map(|()| code::SUCCESS);
    }
    // A signal stops the run between trials: those under way finish, and everything that
    // finished is written (trials.csv row by row as they end; the tables and the summary of
    // what finished at the end), then the exit code says which signal.
    let stop = Arc::new(AtomicBool::new(false));
    let which = Arc::new(AtomicUsize::new(0));
    install_stop_handlers(&stop, &which)?;
    let stream_path = out.join("trials.csv");
    let io_err = |e: std::io::Error| format!("{}: {e}", stream_path.display());
    // --resume: the rows already written (a row cut short by a kill is dropped and its trial
    // run again); the file keeps them and gets the new ones after.
    let previous = if a.resume {
        let text = std::fs::read_to_string(&stream_path).map_err(|e| {
            format!(
                "--resume: {}: {e} (resume needs the --out of the interrupted run)",
                stream_path.display()
            )
        })?;
        let whole = match text.rfind('\n') {
            Some(i) => text[..=i].to_owned(),
            None => String::new(),
        };
        Some(whole)
    } else {
        None
    };
    let stream = std::sync::Mutex::new({
        use std::io::Write as _;
        let mut f = std::fs::File::create(&stream_path).map_err(io_err)?;
        match &previous {
            Some(text) if !text.is_empty() => f.write_all(text.as_bytes()),
            _ => f.write_all(ex::CSV_HEADER.as_bytes()),
        }
        .map_err(io_err)?;
        f
    });
    let resumed = std::sync::atomic::AtomicUsize::new(0);
    let run = |specs: Vec<ex::TrialSpec>, label: &str| -> Result<Vec<ex::TrialResult>, String> {
        let done = match &previous {
            Some(text) if !text.is_empty() => {
                ex::resumed_results(text, &stream_path.display().to_string(), &specs)?
            }
            _ => vec![None; specs.len()],
        };
        let n_done = done.iter().filter(|d| d.is_some()).count();
        resumed.fetch_add(n_done, Ordering::Relaxed);
        let all_specs = specs;
        let specs: Vec<ex::TrialSpec> = all_specs
            .iter()
            .zip(&done)
            .filter(|(_, d)| d.is_none())
            .map(|(s, _)| s.clone())
            .collect();
        let bar = indicatif::ProgressBar::new(specs.len() as u64);
        bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
        if let Ok(style) = indicatif::ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} trials, {elapsed} ({msg})",
        ) {
            bar.set_style(style.progress_chars("=> "));
        }
        bar.set_prefix(label.to_owned());
        let failures = std::sync::atomic::AtomicUsize::new(0);
        let r = ex::run_trials_recorded(&specs, jobs, Some(out), a.mcap.as_deref(), &stop, |r| {
            // Unbuffered: each finished trial is on disk before the next one ends, whatever
            // stops the process.
            if let Ok(mut f) = stream.lock() {
                use std::io::Write as _;
                let _ = f.write_all(ex::csv_row(r).as_bytes());
            }
            if !r.success {
                failures.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            }
            bar.set_message(format!(
                "{} failed",
                failures.load(std::sync::atomic::Ordering::Relaxed)
            ));
            bar.inc(1);
        });
        bar.finish_and_clear();
        // In the order of the protocol: the resumed ones where they were, the new ones (a
        // prefix of those to run, if a signal came) in their places.
        let mut fresh = r?.into_iter().peekable();
        let mut merged = Vec::with_capacity(all_specs.len());
        for (spec, d) in all_specs.iter().zip(done) {
            if let Some(r) = d {
                merged.push(r);
            } else if let Some(r) = fresh.next_if(|r| &r.spec == spec) {
                merged.push(r);
            }
        }
        Ok(merged)
    };
    let t0 = std::time::Instant::now();
    let camera_line = |t: &ex::TrialSpec| -> Result<String, String> {
        let sc = t.world_scene()?;
        let c = &sc.camera;
        Ok(match t.camera {
            CameraModel::Realistic => format!(
                "camera=realistic: axial σ {:.2} mm at 1.5 m ({:.2} mm at 1 m, {:.2} mm at 2 m), lateral ×{}, AR(1) τ {} s ({:.0} % of the variance), per-trial bias σ {:.1}/{:.1} mm (lateral/axial), bursts {}/s of {}–{} s (σ {:.0} mm), edge dropouts {:.0} %, latency {:.0}+{:.0} ms; filter {}",
                c.realistic.axial_sigma(1.5) * 1e3,
                c.realistic.axial_sigma(1.0) * 1e3,
                c.realistic.axial_sigma(2.0) * 1e3,
                c.realistic.lateral_ratio,
                c.realistic.correlation_time_s,
                c.realistic.correlated_share * 100.0,
                c.realistic.bias_sigma_m[0] * 1e3,
                c.realistic.bias_sigma_m[1] * 1e3,
                c.realistic.burst_rate_hz,
                c.realistic.burst_duration_s[0],
                c.realistic.burst_duration_s[1],
                c.realistic.burst_sigma_m * 1e3,
                c.realistic.edge_dropout_probability * 100.0,
                c.latency_s * 1e3,
                c.realistic.latency_jitter_s * 1e3,
                if t.filter { "on" } else { "off" }
            ),
            CameraModel::Ideal => format!(
                "camera=ideal: σ {:.1} mm and {:.3} rad per axis, {:.0} % outliers of σ {:.0} mm; filter {}",
                c.position_sigma_m * 1e3,
                c.orientation_sigma_rad,
                c.outlier_probability * 100.0,
                c.outlier_sigma_m * 1e3,
                if t.filter { "on" } else { "off" }
            ),
        })
    };
    if a.sweep {
        let n = trial_count(a, 50, &template);
        say!(
            "noise sweep (robustness protocol, {n} trials each, {})",
            template.camera.name()
        );
        say!("noise_mm  success  first_attempt");
        let mut csv =
            String::from("noise_mm,trials,success,success_pct,first_attempt,first_attempt_pct\n");
        let mut points = Vec::new();
        for sigma in 0..=15 {
            let sigma = f64::from(sigma);
            let mut t = template.clone();
            t.noise_m = Some(sigma * 1e-3);
            let specs = ex::protocol_trials(Protocol::Robustness, n, seed, &t);
            let rs = run(specs, &format!("{sigma} mm"))?;
            if rs.is_empty() {
                break;
            }
            let ok = rs.iter().filter(|r| r.success).count();
            let first = rs.iter().filter(|r| r.success && r.attempts == 1).count();
            let total = rs.len().max(1);
            let pct = 100.0 * ok as f64 / total as f64;
            say!(
                "{sigma:>8}  {pct:>6.0}%  {:>12.0}%  {}",
                100.0 * first as f64 / total as f64,
                "#".repeat((pct / 2.0).round() as usize)
            );
            csv += &format!(
                "{sigma},{total},{ok},{pct:.1},{first},{:.1}\n",
                100.0 * first as f64 / total as f64
            );
            points.push(ex::SweepPoint {
                noise_mm: sigma,
                trials: total,
                success: ok,
                first_attempt: first,
            });
        }
        let svg = out.join("sweep.svg");
        std::fs::write(&svg, ex::sweep_svg(&points, template.camera.name()))
            .map_err(|e| format!("{}: {e}", svg.display()))?;
        let path = out.join("sweep.csv");
        std::fs::write(&path, csv).map_err(|e| format!("{}: {e}", path.display()))?;
        say!(
            "wrote {}, {} and {}; sweep wall time {:.1} s",
            path.display(),
            svg.display(),
            stream_path.display(),
            t0.elapsed().as_secs_f64()
        );
        return Ok(stopped_code(&stop, &which));
    }
    let mut specs = Vec::new();
    if a.which == Which::Scenes {
        for (name, sc) in ex::scene_variants()? {
            let mut t = template.clone();
            t.scene = std::sync::Arc::new(sc);
            t.scene_name = name;
            let n = trial_count(a, 10, &t);
            specs.extend(ex::protocol_trials(Protocol::Robustness, n, seed, &t));
        }
    }
    for (p, n) in [
        (Protocol::Robustness, 50),
        (Protocol::Local, 25),
        (Protocol::Global, 25),
    ] {
        let wanted = match a.which {
            Which::All => true,
            Which::Robustness => p == Protocol::Robustness,
            Which::Local => p == Protocol::Local,
            Which::Global => p == Protocol::Global,
            Which::Scenes => false,
        };
        if wanted {
            specs.extend(ex::protocol_trials(
                p,
                trial_count(a, n, &template),
                seed,
                &template,
            ));
        }
    }
    let name = match a.which {
        Which::All => "all",
        Which::Robustness => "robustness",
        Which::Local => "local",
        Which::Global => "global",
        Which::Scenes => "scenes",
    };
    let planned = specs.len();
    let results = run(specs, name)?;
    let wall = t0.elapsed().as_secs_f64();
    if a.resume {
        say!(
            "resumed: {} of {planned} trials were already in {}",
            resumed.load(Ordering::Relaxed),
            stream_path.display()
        );
    }
    if stop.load(Ordering::Relaxed) {
        say!(
            "stopped by a signal: {} of {planned} trials finished; the tables below are theirs",
            results.len()
        );
    }
    say!("{}; seed {seed}", camera_line(&template)?);
    if a.which == Which::Scenes {
        say_raw!("{}", ex::table_scenes(&results));
    } else {
        if results
            .iter()
            .any(|r| r.spec.protocol == Protocol::Robustness)
        {
            say_raw!("{}", ex::table_one(&results));
        }
        if results
            .iter()
            .any(|r| r.spec.protocol != Protocol::Robustness)
        {
            say_raw!("{}", ex::table_two(&results));
        }
    }
    for l in ex::failure_lines(&results) {
        say!("{l}");
    }
    if let Some(r) = results.iter().find(|r| !r.success) {
        say!(
            "to trace a failed trial: sotbt experiment {} --trial {} --position {} (with the same camera flags)",
            r.spec.protocol.name(),
            r.spec.seed,
            r.spec.position + 1
        );
    }
    let csv = out.join("trials.csv");
    // In the protocol's order. A resumed file keeps what it had (rows of other commands too)
    // and the new rows after them, as streamed.
    if !a.resume {
        std::fs::write(&csv, ex::csv(&results)).map_err(|e| format!("{}: {e}", csv.display()))?;
    }
    let json = out.join("summary.json");
    let mut summary = ex::summary_json(&results, name, wall);
    if let Some(m) = summary.as_object_mut() {
        m.insert("planned_trials".into(), planned.into());
        m.insert(
            "stopped_by_signal".into(),
            stop.load(Ordering::Relaxed).into(),
        );
    }
    std::fs::write(&json, format!("{summary:#}\n"))
        .map_err(|e| format!("{}: {e}", json.display()))?;
    // One storyboard per protocol's first success, and one per failure (of the trials run
    // now: a resumed trial's row has no snapshots, and its storyboard was written before).
    for p in [Protocol::Robustness, Protocol::Local, Protocol::Global] {
        if let Some(r) = results
            .iter()
            .find(|r| r.success && r.spec.protocol == p && !r.snapshots.is_empty())
        {
            let svg = out.join(format!("storyboard-{}-success.svg", p.name()));
            std::fs::write(&svg, ex::storyboard_svg(r)?)
                .map_err(|e| format!("{}: {e}", svg.display()))?;
        }
    }
    for r in results
        .iter()
        .filter(|r| !r.success && !r.snapshots.is_empty())
    {
        let svg = out.join(format!(
            "storyboard-{}-p{}-s{}.svg",
            r.spec.protocol.name(),
            r.spec.position + 1,
            r.spec.seed
        ));
        std::fs::write(&svg, ex::storyboard_svg(r)?)
            .map_err(|e| format!("{}: {e}", svg.display()))?;
    }
    say!(
        "wrote {}, {} and storyboards in {}",
        csv.display(),
        json.display(),
        out.display()
    );
    let rate = |p: Protocol, first_only: bool| {
        let rs: Vec<_> = results.iter().filter(|r| r.spec.protocol == p).collect();
        (!rs.is_empty()).then(|| {
            100.0
                * rs.iter()
                    .filter(|r| r.success && (!first_only || r.attempts == 1))
                    .count() as f64
                / rs.len() as f64
        })
    };
    let mut line = format!(
        "experiment={name} trials={} camera={}",
        results.len(),
        template.camera.name()
    );
    if let Some(n) = template.noise_m {
        line += &format!(" noise_mm={:.1}", n * 1e3);
    }
    if let Some(v) = rate(Protocol::Robustness, false) {
        line += &format!(" overall_pct={v:.0}");
    }
    if let Some(v) = rate(Protocol::Robustness, true) {
        line += &format!(" attempt1_pct={v:.0}");
    }
    let retried: Vec<_> = results
        .iter()
        .filter(|r| r.spec.protocol == Protocol::Robustness && r.attempts >= 2)
        .collect();
    if !retried.is_empty() {
        let ok = retried
            .iter()
            .filter(|r| r.success && r.attempts == 2)
            .count();
        line += &format!(
            " attempt2_pct={:.0}",
            100.0 * ok as f64 / retried.len() as f64
        );
    }
    if let Some(v) = rate(Protocol::Local, false) {
        line += &format!(" local_pct={v:.0}");
    }
    if let Some(v) = rate(Protocol::Global, false) {
        line += &format!(" global_pct={v:.0}");
    }
    let n = results.len().max(1) as f64;
    let truth = results.iter().filter(|r| r.success).count() as f64;
    let tree = results.iter().filter(|r| r.tree_success).count() as f64;
    // The speed of what ran now (resumed trials took their time in another process).
    let sim: f64 = results
        .iter()
        .filter(|r| !r.snapshots.is_empty())
        .map(|r| r.duration)
        .sum();
    line += &format!(
        " true_success_pct={:.0} tree_success_pct={:.0} failures={} rtf={:.1} wall_s={wall:.1}",
        100.0 * truth / n,
        100.0 * tree / n,
        ex::failure_counts(&results),
        sim / wall
    );
    if stop.load(Ordering::Relaxed) {
        line += &format!(" stopped_after={} planned={planned}", results.len());
    }
    say!("{line}");
    Ok(stopped_code(&stop, &which))
}
