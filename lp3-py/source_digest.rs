// The digest of the sources a built `lp3` wheel is made of: `lp3-py`, `lp3-runtime` and
// `lp3-model-format` (each `Cargo.toml` and every file under `src/`; `lp3-py`'s lock file,
// `pyproject.toml`, `build.rs` and this file), FNV-1a over the sorted
// relative paths and contents. `build.rs` bakes it into the module as `__source_digest__`;
// the Python package's test recomputes it from the tree and refuses a wheel built from other
// sources. Included by both with `include!`, so the two cannot disagree.

/// The parts of the repository at `root` a wheel is built from.
const SOURCE_PARTS: [&str; 3] = ["lp3-py", "lp3-runtime", "lp3-model-format"];
/// `lp3-py`'s own files outside `src/` that change what is built.
const PACKAGE_FILES: [&str; 4] = ["Cargo.lock", "pyproject.toml", "build.rs", "source_digest.rs"];

/// The hex digest of the wheel's sources under the repository at `root`.
pub fn source_digest(root: &std::path::Path) -> String {
    let mut files = Vec::new();
    for part in SOURCE_PARTS {
        files.push(root.join(part).join("Cargo.toml"));
        collect_files(&root.join(part).join("src"), &mut files);
    }
    files.extend(PACKAGE_FILES.iter().map(|f| root.join("lp3-py").join(f)));
    let mut named: Vec<(String, std::path::PathBuf)> = files
        .into_iter()
        .map(|f| (f.strip_prefix(root).unwrap_or(&f).to_string_lossy().into_owned(), f))
        .collect();
    named.sort();
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    for (name, path) in named {
        let bytes = std::fs::read(&path).unwrap_or_default();
        for b in name.as_bytes().iter().chain([0u8].iter()).chain(&bytes) {
            hash = (hash ^ u64::from(*b)).wrapping_mul(0x0100_0000_01b3);
        }
    }
    format!("{hash:016x}")
}

fn collect_files(dir: &std::path::Path, out: &mut Vec<std::path::PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        if path.is_dir() {
            collect_files(&path, out);
        } else {
            out.push(path);
        }
    }
}
