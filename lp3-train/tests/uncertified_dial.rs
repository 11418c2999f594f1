//! A p(ε) whose support cannot meet its constraint is exported as learned and marked
//! uncertified, and everything that reads the file says so: the runtime, `lp3 inspect` (text
//! and JSON), `lp3 eval`, the ONNX metadata and the Python package. A certified dial is marked
//! held. Both runs are the toy task, a few hundred learner steps.

use lp3_model_format::Certification;
use lp3_train::config::{Algorithm, TrainConfig};
use std::path::{Path, PathBuf};
use std::process::Command;

fn run(task: &str, constraint: &str, name: &str) -> (PathBuf, lp3_train::run::Summary) {
    let mut cfg = TrainConfig::for_task(task, Algorithm::MoMpoD);
    cfg.constraints = vec![constraint.into()];
    cfg.steps = 300;
    cfg.seed = 2;
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    let summary = lp3_train::run::train(&cfg, &dir, true).unwrap();
    (dir, summary)
}

fn lp3(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_lp3"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "lp3 {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn onnx_certification(bytes: &[u8]) -> serde_json::Value {
    let policy = lp3_runtime::Policy::from_bytes(bytes).unwrap();
    let proto = lp3_onnx::model_proto(&policy);
    let entry = proto
        .metadata_props
        .iter()
        .find(|p| p.key == "lp3.certification")
        .expect("the ONNX file carries lp3.certification");
    serde_json::from_str(&entry.value).unwrap()
}

/// The Python package's view of `file` (the package `cargo xtask setup` installs into the test
/// venv): `certified` and `certification()["status"]`.
fn python_view(file: &Path) -> String {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let python = root.join("target/deps/venv/bin/python");
    assert!(
        python.exists(),
        "the test venv is missing at {}: run `cargo xtask setup`",
        python.display()
    );
    let script =
        "import sys, lp3\np = lp3.Policy.load(sys.argv[1])\nprint(p.certified, p.certification()['status'])";
    let out = Command::new(python)
        .args(["-c", script])
        .arg(file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "python: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap().trim().to_owned()
}

#[test]
fn a_support_that_cannot_meet_its_constraint_exports_an_uncertified_file() {
    // Schaffer's r2 = -(a - 2)² is at most 0, and 0 only at the action a = 2 exactly (in f32
    // too): no support point meets r2 >= 0 by the margin (a threshold outside r2's range
    // would be refused before training).
    let (dir, summary) = run("toy-schaffer", "r2>=0", "uncertified-dial");
    assert_eq!(summary.certified, "failed");
    let cert = &summary.certification[0];
    assert!(!cert.certified && cert.points_held() == 0, "{cert:?}");
    assert_eq!(
        cert.exported, cert.learned,
        "an uncertified p(ε) is exported as learned"
    );

    let file = dir.join("policy.lp3");
    let bytes = std::fs::read(&file).unwrap();
    let policy = lp3_runtime::Policy::from_bytes(&bytes).unwrap();
    assert!(!policy.certified());
    match policy.certification() {
        Certification::Failed(check) => {
            assert_eq!((check.points_held, check.points), (0, cert.support.len() as u16));
            assert_eq!(
                usize::from(check.episodes),
                TrainConfig::default().certify_episodes
            );
        }
        other => panic!("expected a failed certification, found {other:?}"),
    }
    let path = file.to_str().unwrap();
    assert!(lp3(&["inspect", path]).contains("certification UNCERTIFIED"));
    let json: serde_json::Value = serde_json::from_str(&lp3(&["inspect", path, "--json"])).unwrap();
    assert_eq!(json["certification"]["status"], "failed");
    assert_eq!(json["certification"]["certified"], false);
    assert_eq!(json["format_version"], 4);
    let eval = lp3(&["eval", path, "--episodes", "1"]);
    assert!(eval.contains("dial: UNCERTIFIED"), "{eval}");
    assert_eq!(onnx_certification(&bytes)["status"], "failed");
    assert_eq!(python_view(&file), "False failed");
}

#[test]
fn a_dial_that_meets_its_constraint_is_marked_held() {
    let (dir, summary) = run("toy-fonseca-fleming", "r2>=-0.9", "held-dial");
    assert_eq!(summary.certified, "held", "{:?}", summary.certification);
    let cert = &summary.certification[0];
    let bytes = std::fs::read(dir.join("policy.lp3")).unwrap();
    let policy = lp3_runtime::Policy::from_bytes(&bytes).unwrap();
    assert!(policy.certified());
    let check = *policy.certification().check().unwrap();
    assert_eq!(usize::from(check.points_held), cert.points_held());
    assert!(check.points_held >= 1);
    let path = dir.join("policy.lp3");
    assert!(lp3(&["inspect", path.to_str().unwrap()]).contains("certification certified"));
    assert_eq!(onnx_certification(&bytes)["status"], "held");
    assert_eq!(python_view(&path), "True held");
}
