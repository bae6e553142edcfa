//! A short fuzz run of scene files, on every `cargo test`: each file of the corpus
//! (`robots/sim/fuzz/corpus`, the audit's scenes among them), then mutations of them (a number
//! set to an extreme or scaled, a value of the wrong type, a field removed or added), is
//! parsed and checked, and a scene the check accepts is simulated for a few cycles with random
//! joint velocities. Nothing may panic: a bad scene is an error naming the file, and a world
//! that steps is healthy or says it is at fault. `FUZZ_SCENES` sets the number of mutations
//! (300 by default; `.ci/run` runs more in release).
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::PathBuf;

use serde_json::Value;
use sot_core::driver::{Health, RobotInterface};
use sot_sim::{Scene, SimWorld};

fn corpus() -> Vec<(String, String)> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus");
    let mut v: Vec<(String, String)> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| {
            let p = e.unwrap().path();
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read_to_string(&p).unwrap(),
            )
        })
        .collect();
    v.sort();
    assert!(v.len() >= 8, "only {} files in {}", v.len(), dir.display());
    v
}

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The JSON pointers of every leaf of `v`.
fn leaves(v: &Value, at: String, out: &mut Vec<String>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                leaves(x, format!("{at}/{k}"), out);
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                leaves(x, format!("{at}/{i}"), out);
            }
        }
        _ => out.push(at),
    }
}

const EXTREMES: [f64; 16] = [
    0.0,
    -0.0,
    5e-324,
    1e-300,
    1e-12,
    1e-6,
    -1.0,
    0.5,
    2.0,
    64.0,
    65.0,
    1e6,
    1e12,
    1e300,
    -1e300,
    1.7976931348623157e308,
];

/// The embedded scene (every field present, so every field can be hit), with a mutation.
fn mutate(seed: &str, embedded: &Value, rng: &mut Rng) -> String {
    let mut v: Value = serde_json::from_str(seed).unwrap_or(Value::Null);
    // Half the time start from the full scene, with the seed's fields over it.
    if rng.below(2) == 0 {
        let mut full = embedded.clone();
        if let (Value::Object(f), Value::Object(s)) = (&mut full, &v) {
            for (k, x) in s {
                match (f.get_mut(k), x) {
                    (Some(Value::Object(fo)), Value::Object(so)) => {
                        for (kk, xx) in so {
                            fo.insert(kk.clone(), xx.clone());
                        }
                    }
                    _ => {
                        f.insert(k.clone(), x.clone());
                    }
                }
            }
        }
        v = full;
    }
    for _ in 0..1 + rng.below(3) {
        let mut paths = Vec::new();
        leaves(&v, String::new(), &mut paths);
        if paths.is_empty() {
            break;
        }
        let p = paths[rng.below(paths.len())].clone();
        let Some(leaf) = v.pointer_mut(&p) else {
            continue;
        };
        *leaf = match rng.below(10) {
            0..=4 => {
                let x = EXTREMES[rng.below(EXTREMES.len())];
                serde_json::json!(x)
            }
            5..=6 => {
                let x = leaf.as_f64().unwrap_or(1.0);
                let f = [1e-6, 1e-3, 0.5, 2.0, 10.0, 1e3, 1e6, -1.0][rng.below(8)];
                serde_json::json!(x * f * (0.5 + rng.unit()))
            }
            7 => Value::String("x".into()),
            8 => Value::Null,
            _ => serde_json::json!([1, 2]),
        };
    }
    if rng.below(8) == 0
        && let Value::Object(m) = &mut v
    {
        m.insert("unexpected_field".into(), Value::Bool(true));
    }
    v.to_string()
}

/// Parses `text`; if the scene is accepted, runs its world a little. Returns whether it was
/// accepted.
fn exercise(name: &str, text: &str, seed: u64) -> bool {
    let scene = match Scene::parse(text, name) {
        Ok(s) => s,
        Err(e) => {
            let m = e.to_string();
            assert!(m.starts_with(name), "the error names the file: {m}");
            return false;
        }
    };
    let Ok(mut w) = SimWorld::new(scene, seed) else {
        return false;
    };
    let mut rng = Rng(seed | 1);
    let mut q = [0.0; 7];
    for _ in 0..10 {
        let v: [f64; 7] = std::array::from_fn(|_| (rng.unit() - 0.5) * 2.0);
        w.command(&v, 0.002);
        w.read_q(&mut q);
        match w.health() {
            Health::Ok => assert!(q.iter().all(|x| x.is_finite()), "{name}: {q:?}"),
            Health::Fault => {
                assert!(w.fault().is_some());
                break;
            }
            h => panic!("{name}: {h:?}"),
        }
    }
    true
}

#[test]
fn the_scene_corpus_and_its_mutations_never_panic_the_check_or_the_world() {
    let files = corpus();
    let embedded: Value = serde_json::from_str(sot_sim::scene::DEFAULT_SCENE).unwrap();
    let mut accepted = 0;
    for (name, text) in &files {
        let r = catch_unwind(AssertUnwindSafe(|| exercise(name, text, 7)));
        accepted += usize::from(r.unwrap_or_else(|_| panic!("{name} panicked")));
    }
    assert!(
        accepted >= 2,
        "the embedded scene and the extreme-but-valid ones are accepted"
    );
    let n: usize = std::env::var("FUZZ_SCENES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(300);
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let (mut ok, mut refused) = (0, 0);
    for i in 0..n {
        let (name, seed) = &files[rng.below(files.len())];
        let text = mutate(seed, &embedded, &mut rng);
        let label = format!("mutation-{i}-of-{name}");
        match catch_unwind(AssertUnwindSafe(|| exercise(&label, &text, i as u64))) {
            Ok(true) => ok += 1,
            Ok(false) => refused += 1,
            Err(_) => panic!("{label} panicked on:\n{text}"),
        }
    }
    println!("{n} mutated scenes: {ok} accepted and simulated, {refused} refused");
    assert_eq!(ok + refused, n);
}
