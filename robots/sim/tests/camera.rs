//! The realistic camera model's statistics, each measured on many frames and compared with
//! what the scene's figures say it should be.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use nalgebra::{Isometry3, Vector3};
use sot_core::driver::ObjectTracker;
use sot_sim::camera::{MarkerTracker, Sight, view_axes};
use sot_sim::scene::{Camera, CameraModel, RealisticCamera};
use sot_sim::{Scene, SimWorld};

fn realistic(r: RealisticCamera) -> Camera {
    let mut c = Scene::embedded().camera;
    c.model = CameraModel::Realistic;
    c.realistic = r;
    c
}

/// Only the white and correlated noise: no bias, no bursts, no jitter.
fn plain() -> RealisticCamera {
    RealisticCamera {
        bias_sigma_m: [0.0, 0.0],
        burst_rate_hz: 0.0,
        latency_jitter_s: 0.0,
        ..RealisticCamera::default()
    }
}

/// Position errors of every published estimate over `seconds`, cube at `truth`.
fn errors(cam: &mut MarkerTracker, truth: &Isometry3<f64>, seconds: f64) -> Vec<Vector3<f64>> {
    let mut out = Vec::new();
    let mut last = f64::NEG_INFINITY;
    let steps = (seconds * 1000.0) as u64;
    for k in 1..=steps {
        let t = k as f64 * 1e-3;
        cam.step(t, truth, true);
        if let Some(e) = cam.latest(t)
            && e.stamp > last
        {
            last = e.stamp;
            out.push(Vector3::from(e.position) - truth.translation.vector);
        }
    }
    out
}

fn sd_along(errs: &[Vector3<f64>], axis: &Vector3<f64>) -> f64 {
    let n = errs.len() as f64;
    let xs: Vec<f64> = errs.iter().map(|e| e.dot(axis)).collect();
    let mean = xs.iter().sum::<f64>() / n;
    (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt()
}

#[test]
fn axial_noise_grows_with_depth_and_lateral_noise_is_smaller() {
    let r = plain();
    let cfg = realistic(r.clone());
    let eye = Vector3::from(cfg.position);
    let mut last_axial = 0.0;
    for (i, p) in [[0.6, 0.5, 0.02], [0.5, -0.1, 0.02], [0.4, -0.5, 0.02]]
        .iter()
        .enumerate()
    {
        let truth = Isometry3::translation(p[0], p[1], p[2]);
        let d = (truth.translation.vector - eye).norm();
        let mut cam = MarkerTracker::new(cfg.clone(), 100 + i as u64);
        let errs = errors(&mut cam, &truth, 400.0);
        let [x, y, z] = view_axes(&eye, &truth.translation.vector);
        let (ax, l1, l2) = (
            sd_along(&errs, &z),
            sd_along(&errs, &x),
            sd_along(&errs, &y),
        );
        let want = r.axial_sigma(d);
        println!("depth {d:.2} m: axial σ {ax:.5} (model {want:.5}), lateral {l1:.5} {l2:.5}");
        // 12,000 correlated frames (τ = 0.4 s, about 30 independent samples per 12 s): the
        // sample σ is within 10 %.
        assert!(
            (ax / want - 1.0).abs() < 0.10,
            "axial σ {ax} against {want}"
        );
        for l in [l1, l2] {
            assert!(
                (l / (want * r.lateral_ratio) - 1.0).abs() < 0.10,
                "lateral σ {l}"
            );
        }
        assert!(ax > last_axial, "axial σ grows with depth");
        last_axial = ax;
    }
}

#[test]
fn the_noise_is_correlated_over_the_stated_time() {
    let r = plain();
    let cfg = realistic(r.clone());
    let truth = Isometry3::translation(0.5, -0.1, 0.02);
    let eye = Vector3::from(cfg.position);
    let [_, _, z] = view_axes(&eye, &truth.translation.vector);
    let mut cam = MarkerTracker::new(cfg.clone(), 7);
    let xs: Vec<f64> = errors(&mut cam, &truth, 600.0)
        .iter()
        .map(|e| e.dot(&z))
        .collect();
    let n = xs.len();
    let mean = xs.iter().sum::<f64>() / n as f64;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
    let lag_corr = |lag: usize| {
        (0..n - lag)
            .map(|i| (xs[i] - mean) * (xs[i + lag] - mean))
            .sum::<f64>()
            / (n - lag) as f64
            / var
    };
    // Frame to frame and a correlation time apart: share·exp(−Δt/τ) for the AR(1) part,
    // the white part uncorrelated.
    let frame = 1.0 / cfg.rate_hz;
    for lag in [1usize, 12, 30] {
        let want = r.correlated_share * (-(lag as f64) * frame / r.correlation_time_s).exp();
        let got = lag_corr(lag);
        println!("lag {lag} frames: correlation {got:.3} (model {want:.3})");
        assert!((got - want).abs() < 0.06, "lag {lag}: {got} against {want}");
    }
    // Independent frames would have no correlation at all.
    assert!(lag_corr(1) > 0.4);
}

#[test]
fn each_trial_has_its_own_bias_with_the_stated_spread() {
    let r = RealisticCamera::default();
    let cfg = realistic(r.clone());
    let eye = Vector3::from(cfg.position);
    let [x, _, z] = view_axes(&eye, &Vector3::from(cfg.look_at));
    let (mut lat, mut ax) = (Vec::new(), Vec::new());
    for seed in 0..2000 {
        let cam = MarkerTracker::new(cfg.clone(), seed);
        let b = Vector3::from(cam.trial_bias());
        lat.push(b.dot(&x));
        ax.push(b.dot(&z));
    }
    let sd = |v: &[f64]| (v.iter().map(|a| a * a).sum::<f64>() / v.len() as f64).sqrt();
    let (sl, sa) = (sd(&lat), sd(&ax));
    println!(
        "bias σ lateral {sl:.5} (model {}), axial {sa:.5} (model {})",
        r.bias_sigma_m[0], r.bias_sigma_m[1]
    );
    assert!((sl / r.bias_sigma_m[0] - 1.0).abs() < 0.06);
    assert!((sa / r.bias_sigma_m[1] - 1.0).abs() < 0.06);
    // The same seed, the same bias; the bias is constant through a trial.
    let a = MarkerTracker::new(cfg.clone(), 5).trial_bias();
    assert_eq!(a, MarkerTracker::new(cfg.clone(), 5).trial_bias());
    let mut r0 = plain();
    r0.axial_sigma_m = [0.0, 0.0];
    r0.bias_sigma_m = r.bias_sigma_m;
    let mut cam = MarkerTracker::new(realistic(r0), 5);
    let errs = errors(&mut cam, &Isometry3::translation(0.5, -0.1, 0.02), 5.0);
    let b = Vector3::from(cam.trial_bias());
    assert!(errs.iter().all(|e| (e - b).norm() < 1e-12));
}

#[test]
fn bad_estimates_come_in_bursts_of_the_stated_length_and_rate() {
    let mut r = plain();
    r.axial_sigma_m = [0.0, 0.0];
    r.burst_rate_hz = 0.5;
    r.burst_duration_s = [0.2, 0.4];
    r.burst_sigma_m = 0.03;
    let cfg = realistic(r.clone());
    let truth = Isometry3::translation(0.5, -0.1, 0.02);
    let mut cam = MarkerTracker::new(cfg.clone(), 3);
    let errs = errors(&mut cam, &truth, 600.0);
    // Runs of consecutive frames with one burst's offset (with no other noise, a burst's
    // frames all have exactly its offset; two bursts back to back have different ones).
    let mut runs = Vec::new();
    let mut run = 0usize;
    let mut prev = Vector3::zeros();
    for e in &errs {
        if e.norm() > 1e-9 {
            if run > 0 && (e - prev).norm() > 1e-12 {
                runs.push(run);
                run = 0;
            }
            run += 1;
        } else if run > 0 {
            runs.push(run);
            run = 0;
        }
        prev = *e;
    }
    let frames_per = |s: f64| s * cfg.rate_hz;
    let mean_len = runs.iter().sum::<usize>() as f64 / runs.len() as f64;
    let rate = runs.len() as f64 / 600.0;
    println!(
        "{} bursts ({rate:.3}/s, model {} less the time spent in bursts), mean length {mean_len:.1} frames (model {:.1})",
        runs.len(),
        r.burst_rate_hz,
        frames_per(0.3)
    );
    // Every burst lasts several frames: none is a single outlier.
    assert!(runs.iter().all(|&n| n >= frames_per(0.2).floor() as usize));
    assert!(
        runs.iter()
            .all(|&n| n <= frames_per(0.4).ceil() as usize + 1)
    );
    assert!((mean_len / frames_per(0.3) - 1.0).abs() < 0.1);
    // Bursts start at the rate outside bursts (0.5/s, for 85 % of the time).
    assert!((rate / (0.5 * 0.85) - 1.0).abs() < 0.2, "rate {rate}");
    assert_eq!(
        cam.stats().bursts as usize,
        runs.len() + usize::from(run > 0)
    );
}

#[test]
fn frames_drop_near_occlusion_edges_and_not_elsewhere() {
    let mut scene = Scene::embedded();
    scene.camera.realistic.edge_dropout_probability = 0.5;
    let mut sim = SimWorld::new(scene.clone(), 1).unwrap();
    let cube = sim.cube_pose().translation.vector;
    let eye = Vector3::from(scene.camera.position);
    let u = (cube - eye).normalize();
    let [x, _, _] = view_axes(&eye, &cube);
    // A ball on the line of sight, halfway: hidden. Beside it by its radius plus a little:
    // near the edge. Far beside it: clear.
    let mid = eye + u * ((cube - eye).norm() * 0.5);
    let r = 0.05;
    sim.set_hand(Some((mid, r)));
    assert_eq!(sim.sight(&cube), Sight::default(), "hidden behind the ball");
    sim.set_hand(Some((mid + x * (r + 0.004), r)));
    let edge = sim.sight(&cube);
    assert!(edge.visible && edge.near_edge, "{edge:?}");
    sim.set_hand(Some((mid + x * (r + 0.05), r)));
    let clear = sim.sight(&cube);
    assert!(clear.visible && !clear.near_edge, "{clear:?}");
    // Near the edge, half the frames are dropped.
    let mut cfg = scene.camera.clone();
    cfg.realistic = plain();
    cfg.realistic.edge_dropout_probability = 0.5;
    let mut cam = MarkerTracker::new(cfg, 9);
    let truth = Isometry3::translation(cube.x, cube.y, cube.z);
    for k in 1..=100_000 {
        cam.step_with(
            k as f64 * 1e-3,
            &truth,
            Sight {
                visible: true,
                near_edge: true,
            },
        );
    }
    let s = cam.stats();
    let share = s.edge_dropouts as f64 / s.frames as f64;
    println!(
        "{} of {} frames dropped near the edge",
        s.edge_dropouts, s.frames
    );
    assert!((share - 0.5).abs() < 0.04, "{share}");
}

#[test]
fn orientation_error_grows_at_grazing_angles() {
    let mut r = plain();
    r.orientation_sigma_rad = 0.02;
    let cfg = realistic(r.clone());
    let eye = Vector3::from(cfg.position);
    let p = Vector3::new(0.5, -0.1, 0.02);
    // A cube turned so that one face looks at the camera, and one that shows the camera a
    // corner (its diagonal along the line of sight): every face is seen at 54.7°, so the σ
    // is √3 times larger.
    let face_on = nalgebra::UnitQuaternion::rotation_between(&Vector3::z(), &(eye - p)).unwrap();
    let oblique =
        nalgebra::UnitQuaternion::rotation_between(&Vector3::new(1.0, 1.0, 1.0), &(eye - p))
            .unwrap();
    let mut rms = Vec::new();
    for (i, rot) in [face_on, oblique].iter().enumerate() {
        let truth = Isometry3::from_parts(nalgebra::Translation3::from(p), *rot);
        let mut cam = MarkerTracker::new(cfg.clone(), 20 + i as u64);
        let mut sq = 0.0;
        let mut n = 0;
        let mut last = f64::NEG_INFINITY;
        for k in 1..=100_000 {
            let t = k as f64 * 1e-3;
            cam.step(t, &truth, true);
            if let Some(e) = cam.latest(t)
                && e.stamp > last
            {
                last = e.stamp;
                let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                    e.orientation[0],
                    e.orientation[1],
                    e.orientation[2],
                    e.orientation[3],
                ));
                sq += q.angle_to(rot).powi(2);
                n += 1;
            }
        }
        rms.push((sq / n as f64 / 3.0).sqrt());
    }
    println!("orientation σ face on {:.4}, oblique {:.4}", rms[0], rms[1]);
    assert!((rms[0] / r.orientation_sigma_rad - 1.0).abs() < 0.08);
    assert!((rms[1] / (r.orientation_sigma_rad * 3f64.sqrt()) - 1.0).abs() < 0.08);
}

#[test]
fn noise_zero_is_the_truth() {
    let cfg = realistic(RealisticCamera::noiseless());
    let truth = Isometry3::translation(0.5, -0.1, 0.02);
    let mut cam = MarkerTracker::new(cfg, 1);
    let errs = errors(&mut cam, &truth, 3.0);
    assert!(errs.len() > 80);
    assert!(errs.iter().all(|e| e.norm() < 1e-12));
}
