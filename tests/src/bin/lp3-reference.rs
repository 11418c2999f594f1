//! Writes a reference policy file: `lp3-reference SHAPE OUT.lp3 [--cases N] [--seed S]`.
//! Shapes: tiny, cartpole, humanoid. Used by `cargo xtask` to build firmware images.

use lp3_tests::golden::reference_file;
use lp3_tests::reference::Shape;
use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: lp3-reference tiny|cartpole|humanoid OUT.lp3 [--cases N] [--seed S]";
    let (Some(shape), Some(out)) = (args.first(), args.get(1)) else {
        eprintln!("{usage}");
        return ExitCode::from(2);
    };
    let Some(shape) = Shape::from_name(shape) else {
        eprintln!("unknown shape {shape:?}; {usage}");
        return ExitCode::from(2);
    };
    let mut cases = 16usize;
    let mut seed = 7u64;
    let mut rest = args[2..].iter();
    while let Some(flag) = rest.next() {
        let value = rest.next().and_then(|v| v.parse::<u64>().ok());
        match (flag.as_str(), value) {
            ("--cases", Some(v)) => cases = v as usize,
            ("--seed", Some(v)) => seed = v,
            _ => {
                eprintln!("bad argument {flag:?}; {usage}");
                return ExitCode::from(2);
            }
        }
    }
    let bytes = reference_file(shape, seed, cases);
    if let Err(e) = std::fs::write(out, &bytes) {
        eprintln!("cannot write {out}: {e}");
        return ExitCode::from(1);
    }
    println!(
        "wrote {out}: {} bytes, {} golden cases, {} MACs per inference",
        bytes.len(),
        cases,
        shape.macs()
    );
    ExitCode::SUCCESS
}
