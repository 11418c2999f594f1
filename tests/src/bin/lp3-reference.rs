//! Writes a reference policy file:
//! `lp3-reference SHAPE OUT.lp3 [--cases N] [--seed S] [--weights f32|f16]`.
//! Shapes: tiny, cartpole, humanoid. Used by `cargo xtask` to build firmware images.

use lp3_tests::golden::{reference_file, reference_file_f16};
use lp3_tests::reference::Shape;
use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage =
        "usage: lp3-reference tiny|cartpole|humanoid OUT.lp3 [--cases N] [--seed S] [--weights f32|f16]";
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
    let mut half = false;
    let mut rest = args[2..].iter();
    while let Some(flag) = rest.next() {
        let text = rest.next().map(String::as_str);
        let value = text.and_then(|v| v.parse::<u64>().ok());
        match (flag.as_str(), value, text) {
            ("--cases", Some(v), _) => cases = v as usize,
            ("--seed", Some(v), _) => seed = v,
            ("--weights", _, Some("f32")) => half = false,
            ("--weights", _, Some("f16")) => half = true,
            _ => {
                eprintln!("bad argument {flag:?}; {usage}");
                return ExitCode::from(2);
            }
        }
    }
    let bytes = if half {
        reference_file_f16(shape, seed, cases)
    } else {
        reference_file(shape, seed, cases)
    };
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
