//! `lp3 front` and its measures. The hypervolume against pymoo's on fixed point sets in two
//! to four objectives (`tests/oracle/front.py`, in the venv `cargo xtask setup` makes), the
//! sparsity against the same script's numpy version of PGMORL's definition; then the command
//! on a trained toy LP3[MO-MPO-D] policy: every support point evaluated, the flags and measures
//! consistent with the returns it reports, and `front.json` written into the run directory.

use lp3_train::config::{Algorithm, TrainConfig};
use lp3_train::judge::pareto::{dominates, hypervolume, non_dominated, sparsity};
use serde_json::{json, Value};
use std::path::PathBuf;
use std::process::Command;

#[path = "oracle/venv.rs"]
mod venv;
use venv::run_oracle;

/// pymoo's hypervolume and numpy's sparsity of each `(points, reference)` set.
fn oracle(sets: &[(Vec<Vec<f64>>, Vec<f64>)]) -> (Vec<f64>, Vec<f64>) {
    let request =
        json!({ "sets": sets.iter().map(|(p, r)| json!({"points": p, "reference": r})).collect::<Vec<_>>() });
    let v = run_oracle("front.py", &request);
    let floats = |k: &str| {
        v[k].as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    (floats("hypervolume"), floats("sparsity"))
}

/// Deterministic points: a concave front plus dominated and out-of-range points.
fn point_set(dims: usize, n: usize, seed: u64) -> (Vec<Vec<f64>>, Vec<f64>) {
    let mut state = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    let mut unit = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let points = (0..n)
        .map(|_| {
            let raw: Vec<f64> = (0..dims).map(|_| unit() + 0.05).collect();
            let norm = raw.iter().map(|x| x * x).sum::<f64>().sqrt();
            // On the sphere of radius 10 (a front), shrunk for every third point (dominated),
            // shifted by -1 (some components fall below the reference at 0).
            let radius = if unit() < 0.33 { 6.0 } else { 10.0 };
            raw.iter().map(|x| x / norm * radius - 1.0).collect()
        })
        .collect();
    (points, vec![0.0; dims])
}

#[test]
fn hypervolume_and_sparsity_agree_with_pymoo_and_the_definition() {
    let mut sets = Vec::new();
    for (dims, n) in [(2, 12), (3, 15), (4, 10), (2, 1), (3, 40)] {
        sets.push(point_set(dims, n, (dims * 100 + n) as u64));
    }
    // A hand-made staircase with a duplicate and a negative reference.
    sets.push((
        vec![
            vec![-5.0, -1.0],
            vec![-3.0, -3.0],
            vec![-3.0, -3.0],
            vec![-1.0, -6.0],
        ],
        vec![-10.0, -10.0],
    ));
    let (hv, sp) = oracle(&sets);
    for (i, (points, reference)) in sets.iter().enumerate() {
        let ours = hypervolume(points, reference);
        assert!(
            (ours - hv[i]).abs() <= 1e-9 * hv[i].abs().max(1.0),
            "set {i}: ours {ours}, pymoo {}",
            hv[i]
        );
        let s = sparsity(points);
        assert!(
            (s - sp[i]).abs() <= 1e-9 * sp[i].abs().max(1.0),
            "set {i}: sparsity ours {s}, numpy {}",
            sp[i]
        );
    }
    assert!(hv.iter().any(|v| *v > 0.0), "the sets must have volume");
}

#[test]
fn lp3_front_reports_a_consistent_front_of_a_trained_policy() {
    let mut cfg = TrainConfig::for_task("toy-fonseca-fleming", Algorithm::MoMpoD);
    cfg.constraints = vec!["r2>=-0.7".into()];
    cfg.steps = 800;
    cfg.seed = 3;
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("front");
    let _ = std::fs::remove_dir_all(&dir);
    lp3_train::run::train(&cfg, &dir, true).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_lp3"))
        .args(["front", "--episodes", "3", "--json"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let front: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        front,
        serde_json::from_str::<Value>(&std::fs::read_to_string(dir.join("front.json")).unwrap()).unwrap()
    );
    let points = front["points"].as_array().unwrap();
    assert_eq!(
        points.len(),
        cfg.preference_support.len(),
        "one point per support point"
    );
    let names = ["r1", "r2"];
    let returns: Vec<Vec<f64>> = points
        .iter()
        .map(|p| names.iter().map(|n| p["returns"][n].as_f64().unwrap()).collect())
        .collect();
    let mass: f64 = points.iter().map(|p| p["probability"].as_f64().unwrap()).sum();
    assert!(
        (mass - 1.0).abs() < 1e-5,
        "the support's probabilities sum to {mass}"
    );
    for (i, p) in points.iter().enumerate() {
        let dominated = returns.iter().any(|q| dominates(q, &returns[i]));
        assert_eq!(p["non_dominated"].as_bool().unwrap(), !dominated, "point {i}");
        assert_eq!(
            p["satisfied"].as_bool().unwrap(),
            returns[i][1] >= -0.7,
            "point {i}"
        );
    }
    assert_eq!(
        front["reference"],
        json!([-1.0, -1.0]),
        "toy rewards lie in [-1, 0], one step per episode"
    );
    let reference = vec![-1.0, -1.0];
    let feasible: Vec<Vec<f64>> = returns.iter().filter(|r| r[1] >= -0.7).cloned().collect();
    let nd = non_dominated(&returns);
    let mut front_points: Vec<Vec<f64>> = Vec::new();
    for (r, keep) in returns.iter().zip(&nd) {
        if *keep && !front_points.contains(r) {
            front_points.push(r.clone());
        }
    }
    let (hv, sp) = oracle(&[
        (returns.clone(), reference.clone()),
        (feasible, reference),
        (front_points, vec![0.0, 0.0]),
    ]);
    // The JSON prints each f32 return in its shortest form, which differs from the f32's
    // exact value in the f64 digits past the f32's precision.
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-6 * b.abs().max(1.0);
    assert!(
        close(front["hypervolume"].as_f64().unwrap(), hv[0]),
        "{} vs pymoo {}",
        front["hypervolume"],
        hv[0]
    );
    assert!(close(front["feasible_hypervolume"].as_f64().unwrap(), hv[1]));
    assert!(close(front["sparsity"].as_f64().unwrap(), sp[2]));
    assert!(hv[0] > 0.0);
    // `lp3 plot` draws the front next to the run's other figures.
    let plot = Command::new(env!("CARGO_BIN_EXE_lp3"))
        .arg("plot")
        .arg(&dir)
        .output()
        .unwrap();
    assert!(plot.status.success(), "{}", String::from_utf8_lossy(&plot.stderr));
    assert!(dir.join("plots/front.png").exists() && dir.join("plots/front.svg").exists());
    // Refusals: a bad grid, a reference of the wrong length, no episodes.
    for (args, needle) in [
        (vec!["--grid", "1"], "--grid 1"),
        (vec!["--ref", "0"], "--ref"),
        (vec!["--episodes", "0"], "--episodes"),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_lp3"))
            .arg("front")
            .args(&args)
            .arg(&dir)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains(needle),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

#[test]
fn every_combination_of_several_distributions_is_evaluated() {
    // The humanoid reference policy: four objectives, a p(ε) on each of the last three.
    let bytes = lp3_tests::golden::reference_file(lp3_tests::reference::Shape::Humanoid, 5, 0);
    let policy = lp3_runtime::Policy::from_bytes(&bytes).unwrap();
    let dists = &policy.model().preference.distributions;
    assert_eq!(dists.len(), 3);
    let base: Vec<f32> = policy.selector().preference().values().to_vec();
    let points = lp3_train::judge::front::preference_points(&policy, None);
    let combinations: usize = dists.iter().map(|d| d.support.len()).product();
    assert!(combinations > 1);
    assert_eq!(points.len(), combinations);
    let total: f32 = points.iter().map(|(_, p)| p.unwrap()).sum();
    assert!(
        (total - 1.0).abs() < 1e-4,
        "probabilities of all combinations sum to {total}"
    );
    let mut seen = std::collections::HashSet::new();
    for (eps, _) in &points {
        assert_eq!(
            eps[0], base[0],
            "the objective without a distribution stays at its base"
        );
        assert!(
            seen.insert(eps.iter().map(|e| e.to_bits()).collect::<Vec<_>>()),
            "duplicate {eps:?}"
        );
        for d in dists.iter() {
            assert!(d.support.iter().any(|s| s == eps[d.objective as usize]));
        }
    }
    let grid = lp3_train::judge::front::preference_points(&policy, Some(3));
    assert_eq!(grid.len(), 27);
    // The grid's ends are support points (probability known), its middle is not.
    let ends = grid.iter().filter(|(_, p)| p.is_some()).count();
    assert_eq!(ends, 8, "2 × 2 × 2 combinations of the ends");
}
