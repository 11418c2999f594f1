//! `cargo xtask bench runtime`: per-inference latency (batch 1, one thread) of lp3-runtime on
//! the three reference shapes, side by side in one process with
//! * candle (`candle-core` CPU tensors): the peer a user might pick,
//! * a plain nalgebra `DMatrix`/`DVector` version,
//! * two physical bounds measured here by this same binary: multiply-add throughput (MACs ÷ the
//!   measured peak rate of non-fused f32 multiply + add) and weight-read bandwidth (weight
//!   bytes ÷ the measured read bandwidth of a buffer of that size).
//!
//! * the activation bound: each activation layer's width times the measured per-element cost
//!   of the runtime's own tanh, ELU and layer-norm kernels.
//!
//! After criterion's own report it prints one table with each latency, its ratio to the bound
//! (the larger of the first two, plus the activation bound: activations wait for their layer's
//! outputs), and candle's latency over lp3's.

use candle_core::{Device, Tensor};
use criterion::Criterion;
use lp3_runtime::format::Layer;
use lp3_runtime::Policy;
use lp3_tests::golden::{reference_file, reference_file_f16};
use lp3_tests::reference::Shape;
use nalgebra::{DMatrix, DVector};
use std::hint::black_box;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// One layer of the peers' networks.
enum PeerLayer {
    Linear {
        w: Vec<f32>,
        b: Vec<f32>,
        input: usize,
        output: usize,
    },
    LayerNorm {
        scale: Vec<f32>,
        offset: Vec<f32>,
        eps: f32,
    },
    Tanh,
    Elu,
    Relu,
}

fn peer_layers(policy: &Policy<'_>) -> Vec<PeerLayer> {
    policy
        .model()
        .network
        .layers
        .iter()
        .map(|l| match *l {
            Layer::Linear {
                input,
                output,
                weights,
                bias,
            } => PeerLayer::Linear {
                w: weights.iter().collect(),
                b: bias.iter().collect(),
                input: input as usize,
                output: output as usize,
            },
            Layer::LinearF16 {
                input,
                output,
                weights,
                bias,
            } => PeerLayer::Linear {
                w: weights.iter().collect(),
                b: bias.iter().collect(),
                input: input as usize,
                output: output as usize,
            },
            Layer::LayerNorm {
                epsilon,
                scale,
                offset,
                ..
            } => PeerLayer::LayerNorm {
                scale: scale.iter().collect(),
                offset: offset.iter().collect(),
                eps: epsilon,
            },
            Layer::Tanh => PeerLayer::Tanh,
            Layer::Elu => PeerLayer::Elu,
            Layer::Relu => PeerLayer::Relu,
        })
        .collect()
}

/// The network in candle: row-vector input times input-major weights, like the file's layout.
struct CandleNet {
    layers: Vec<CandleLayer>,
}

enum CandleLayer {
    Linear(Tensor, Tensor),
    LayerNorm(Tensor, Tensor, f64),
    Tanh,
    Elu,
    Relu,
}

impl CandleNet {
    fn new(layers: &[PeerLayer]) -> Self {
        let d = Device::Cpu;
        let layers = layers
            .iter()
            .map(|l| match l {
                PeerLayer::Linear { w, b, input, output } => CandleLayer::Linear(
                    Tensor::from_slice(w, (*input, *output), &d).unwrap(),
                    Tensor::from_slice(b, (1, *output), &d).unwrap(),
                ),
                PeerLayer::LayerNorm { scale, offset, eps } => CandleLayer::LayerNorm(
                    Tensor::from_slice(scale, (1, scale.len()), &d).unwrap(),
                    Tensor::from_slice(offset, (1, offset.len()), &d).unwrap(),
                    *eps as f64,
                ),
                PeerLayer::Tanh => CandleLayer::Tanh,
                PeerLayer::Elu => CandleLayer::Elu,
                PeerLayer::Relu => CandleLayer::Relu,
            })
            .collect();
        CandleNet { layers }
    }

    fn act(&self, input: &Tensor) -> Vec<f32> {
        let mut x = input.clone();
        for l in &self.layers {
            x = match l {
                CandleLayer::Linear(w, b) => x.matmul(w).unwrap().broadcast_add(b).unwrap(),
                CandleLayer::LayerNorm(s, o, eps) => {
                    let mean = x.mean_keepdim(1).unwrap();
                    let d = x.broadcast_sub(&mean).unwrap();
                    let var = d.sqr().unwrap().mean_keepdim(1).unwrap();
                    let inv = (var + *eps).unwrap().sqrt().unwrap();
                    d.broadcast_div(&inv)
                        .unwrap()
                        .broadcast_mul(s)
                        .unwrap()
                        .broadcast_add(o)
                        .unwrap()
                }
                CandleLayer::Tanh => x.tanh().unwrap(),
                CandleLayer::Elu => x.elu(1.0).unwrap(),
                CandleLayer::Relu => x.relu().unwrap(),
            };
        }
        x.clamp(-1f32, 1f32)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap()
    }
}

/// A linear layer's `Wᵀ` and `b` as nalgebra values.
type NalgebraLinear = (DMatrix<f32>, DVector<f32>);

/// The network with nalgebra: `y = Wᵀ x + b` as a `DMatrix` times a `DVector`.
struct NalgebraNet {
    layers: Vec<(Option<NalgebraLinear>, PeerLayer)>,
}

impl NalgebraNet {
    fn new(layers: Vec<PeerLayer>) -> Self {
        let layers = layers
            .into_iter()
            .map(|l| match &l {
                PeerLayer::Linear { w, b, input, output } => {
                    // Row-major (output × input) from the input-major weights.
                    let m = DMatrix::from_fn(*output, *input, |j, i| w[i * output + j]);
                    (Some((m, DVector::from_column_slice(b))), l)
                }
                _ => (None, l),
            })
            .collect();
        NalgebraNet { layers }
    }

    fn act(&self, input: &DVector<f32>) -> DVector<f32> {
        let mut x = input.clone();
        for (dense, l) in &self.layers {
            match (dense, l) {
                (Some((w, b)), _) => x = w * &x + b,
                (None, PeerLayer::LayerNorm { scale, offset, eps }) => {
                    let n = x.len() as f32;
                    let mean = x.sum() / n;
                    let var = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
                    let inv = 1.0 / (var + eps).sqrt();
                    for ((v, s), o) in x.iter_mut().zip(scale).zip(offset) {
                        *v = (*v - mean) * inv * s + o;
                    }
                }
                (None, PeerLayer::Tanh) => x.apply(|v| *v = v.tanh()),
                (None, PeerLayer::Elu) => x.apply(|v| *v = if *v > 0.0 { *v } else { v.exp_m1() }),
                (None, PeerLayer::Relu) => x.apply(|v| *v = v.max(0.0)),
                (None, PeerLayer::Linear { .. }) => unreachable!(),
            }
        }
        x.apply(|v| *v = v.clamp(-1.0, 1.0));
        x
    }
}

/// Peak rate of non-fused f32 multiply + add pairs on one core, MAC/s: `N` independent
/// `a = a * m + c` chains kept in registers (nothing but the loop counter touches memory),
/// the best of several widths so that both the latency and the port limit are covered.
fn peak_mac_rate() -> f64 {
    #[inline(never)]
    fn chains<const N: usize>(iters: usize) -> f64 {
        let m = black_box(0.999_f32);
        let c = black_box(0.001_f32);
        let mut acc = [0.0f32; N];
        for (i, a) in acc.iter_mut().enumerate() {
            *a = i as f32 * 1e-3;
        }
        let mut acc = black_box(acc);
        let start = Instant::now();
        for _ in 0..iters {
            for a in acc.iter_mut() {
                *a = *a * m + c;
            }
        }
        let secs = start.elapsed().as_secs_f64();
        black_box(acc);
        (N * iters) as f64 / secs
    }
    let iters = 2_000_000;
    let mut best: f64 = 0.0;
    for _ in 0..3 {
        best = best
            .max(chains::<16>(iters))
            .max(chains::<32>(iters))
            .max(chains::<64>(iters))
            .max(chains::<128>(iters));
    }
    best
}

/// Read bandwidth, bytes/s, of a buffer of `bytes` bytes summed repeatedly (16 independent
/// lanes, so the sum is not latency-bound).
fn read_bandwidth(bytes: usize) -> f64 {
    let buf: Vec<f32> = (0..bytes / 4).map(|i| (i % 7) as f32).collect();
    let reps = (400_000_000 / bytes).max(8);
    let mut best: f64 = 0.0;
    for _ in 0..3 {
        let start = Instant::now();
        let mut acc = [0.0f32; 16];
        for _ in 0..reps {
            for chunk in black_box(&buf).chunks_exact(16) {
                for (a, v) in acc.iter_mut().zip(chunk) {
                    *a += v;
                }
            }
        }
        black_box(acc);
        best = best.max((bytes * reps) as f64 / start.elapsed().as_secs_f64());
    }
    best
}

/// Nanoseconds per element of the runtime's own activation kernels (`lp3_runtime::kernels`:
/// `libm::tanhf`, ELU through `libm::expm1f`, layer normalization), each timed on a 256-wide
/// buffer of values spread over [-3, 3] (half of ELU's inputs negative), best of three.
struct ActivationCost {
    tanh: f64,
    elu: f64,
    layer_norm: f64,
}

fn activation_cost() -> ActivationCost {
    const WIDTH: usize = 256;
    let input: Vec<f32> = (0..WIDTH)
        .map(|i| ((i as f32 * 0.618_034).fract() - 0.5) * 6.0)
        .collect();
    let scale = lp3_runtime::format::f32_bytes(&[1.0; WIDTH]);
    let offset = lp3_runtime::format::f32_bytes(&[0.0; WIDTH]);
    let reps = 20_000;
    let time = |f: &mut dyn FnMut(&mut [f32])| -> f64 {
        let mut best = f64::INFINITY;
        for _ in 0..3 {
            let mut buf = input.clone();
            let start = Instant::now();
            for _ in 0..reps {
                buf.copy_from_slice(&input);
                f(black_box(&mut buf));
            }
            black_box(&buf);
            best = best.min(start.elapsed().as_secs_f64() * 1e9 / (reps * WIDTH) as f64);
        }
        best
    };
    let copy = time(&mut |_| {});
    ActivationCost {
        tanh: time(&mut |b| lp3_runtime::kernels::tanh(b)) - copy,
        elu: time(&mut |b| lp3_runtime::kernels::elu(b)) - copy,
        layer_norm: time(&mut |b| {
            lp3_runtime::kernels::layer_norm(
                b,
                1e-5,
                lp3_runtime::format::F32s::from_le_bytes(&scale),
                lp3_runtime::format::F32s::from_le_bytes(&offset),
            )
        }) - copy,
    }
}

/// The activation bound of `policy`: each activation layer's width times the measured cost of
/// one element (ReLU, a compare, is left out).
fn activation_bound_ns(policy: &Policy<'_>, cost: &ActivationCost) -> f64 {
    let mut width = policy.observation_dim() + policy.model().preference.inputs.len();
    let mut total = 0.0;
    for layer in policy.model().network.layers.iter() {
        match *layer {
            Layer::Linear { output, .. } | Layer::LinearF16 { output, .. } => width = output as usize,
            Layer::Tanh => total += width as f64 * cost.tanh,
            Layer::Elu => total += width as f64 * cost.elu,
            Layer::LayerNorm { .. } => total += width as f64 * cost.layer_norm,
            Layer::Relu => {}
        }
    }
    total
}

fn criterion_mean_ns(group: &str, id: &str) -> Option<f64> {
    let dir = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target"));
    let path = dir
        .join("criterion")
        .join(group)
        .join(id)
        .join("new/estimates.json");
    let text = std::fs::read_to_string(path).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    v["mean"]["point_estimate"].as_f64()
}

fn main() {
    // Batch 1 on one thread: keep candle's thread pool to one worker, as lp3 uses one.
    std::env::set_var("RAYON_NUM_THREADS", "1");
    let mut c = Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
        .configure_from_args();
    let files: Vec<(Shape, Vec<u8>)> = Shape::ALL
        .iter()
        .map(|&s| (s, reference_file(s, 99, 0)))
        .collect();
    for (shape, bytes) in &files {
        let policy = Policy::from_bytes(bytes).unwrap();
        let obs: Vec<f32> = (0..policy.observation_dim())
            .map(|i| (i as f32 * 0.37).sin())
            .collect();
        let pref = *policy.selector().preference();
        let mut scratch = vec![0.0; policy.scratch_len()];
        let mut out = vec![0.0; policy.action_dim()];
        // The network input the peers start from: normalized observation and encoded ε.
        let mut features = obs.clone();
        let spec = &policy.model().observation;
        for ((f, o), s) in features.iter_mut().zip(spec.offset.iter()).zip(spec.scale.iter()) {
            *f = (*f - o) * s;
        }
        for input in policy.model().preference.inputs.iter() {
            features.push((pref.values()[input.objective as usize].ln() - input.offset) * input.scale);
        }
        let layers = peer_layers(&policy);
        let candle = CandleNet::new(&layers);
        let candle_in = Tensor::from_slice(&features, (1, features.len()), &Device::Cpu).unwrap();
        let nalgebra = NalgebraNet::new(layers);
        let na_in = DVector::from_column_slice(&features);
        // The peers compute the same function (to rounding): check before timing.
        policy.act(&obs, &pref, &mut scratch, &mut out).unwrap();
        let from_candle = candle.act(&candle_in);
        let from_nalgebra = nalgebra.act(&na_in);
        for ((a, b), n) in out.iter().zip(&from_candle).zip(from_nalgebra.iter()) {
            assert!(
                (a - b).abs() < 1e-3 && (a - n).abs() < 1e-3,
                "peers disagree: {a} {b} {n}"
            );
        }
        let mut group = c.benchmark_group(shape.name());
        group.bench_function("lp3", |b| {
            b.iter(|| {
                policy
                    .act(black_box(&obs), &pref, &mut scratch, &mut out)
                    .unwrap()
            })
        });
        // The same draws with binary16 weights (`lp3 export --weights f16`).
        let half = reference_file_f16(*shape, 99, 0);
        let half_policy = Policy::from_bytes(&half).unwrap();
        group.bench_function("lp3-f16", |b| {
            b.iter(|| {
                half_policy
                    .act(black_box(&obs), &pref, &mut scratch, &mut out)
                    .unwrap()
            })
        });
        group.bench_function("candle", |b| b.iter(|| candle.act(black_box(&candle_in))));
        group.bench_function("nalgebra", |b| b.iter(|| nalgebra.act(black_box(&na_in))));
        group.finish();
    }
    c.final_summary();

    let peak = peak_mac_rate();
    let cost = activation_cost();
    println!();
    println!(
        "measured peak non-fused f32 multiply+add: {:.2} GMAC/s (one core); per element: tanh {:.2} ns, ELU {:.2} ns, layer norm {:.2} ns",
        peak / 1e9,
        cost.tanh,
        cost.elu,
        cost.layer_norm
    );
    println!(
        "{:<9} {:>7} {:>9} {:>9} {:>9} {:>10} {:>9} {:>9} {:>9} {:>10} {:>11}",
        "shape",
        "MACs",
        "weights",
        "lp3",
        "candle",
        "nalgebra",
        "MAC bnd",
        "BW bnd",
        "act bnd",
        "lp3/bound",
        "candle/lp3"
    );
    for (shape, bytes) in &files {
        let policy = Policy::from_bytes(bytes).unwrap();
        let weight_bytes: usize = policy.model().network.layers.iter().map(layer_bytes).sum();
        let bw = read_bandwidth(weight_bytes.max(4096));
        let mac_bound = shape.macs() as f64 / peak * 1e9;
        let bw_bound = weight_bytes as f64 / bw * 1e9;
        let act_bound = activation_bound_ns(&policy, &cost);
        let bound = mac_bound.max(bw_bound) + act_bound;
        let get = |id| criterion_mean_ns(shape.name(), id).unwrap_or(f64::NAN);
        let (lp3, candle, na) = (get("lp3"), get("candle"), get("nalgebra"));
        println!(
            "{:<9} {:>7} {:>7}KB {:>7.2}us {:>7.2}us {:>8.2}us {:>7.2}us {:>7.2}us {:>7.2}us {:>9.2}x {:>10.1}x",
            shape.name(),
            shape.macs(),
            weight_bytes / 1024,
            lp3 / 1e3,
            candle / 1e3,
            na / 1e3,
            mac_bound / 1e3,
            bw_bound / 1e3,
            act_bound / 1e3,
            lp3 / bound,
            candle / lp3
        );
    }
    println!();
    println!("binary16 weights (same draws, rounded; weights and biases in bytes, latency as above):");
    println!(
        "{:<9} {:>11} {:>11} {:>9} {:>9} {:>9}",
        "shape", "f32 bytes", "f16 bytes", "lp3", "lp3-f16", "f16/f32"
    );
    for (shape, bytes) in &files {
        let half = reference_file_f16(*shape, 99, 0);
        let size = |b: &[u8]| -> usize {
            Policy::from_bytes(b)
                .unwrap()
                .model()
                .network
                .layers
                .iter()
                .map(layer_bytes)
                .sum()
        };
        let get = |id| criterion_mean_ns(shape.name(), id).unwrap_or(f64::NAN);
        let (full, halved) = (get("lp3"), get("lp3-f16"));
        println!(
            "{:<9} {:>11} {:>11} {:>7.2}us {:>7.2}us {:>8.2}x",
            shape.name(),
            size(bytes),
            size(&half),
            full / 1e3,
            halved / 1e3,
            halved / full
        );
    }
}

/// Bytes of a layer's weights and bias.
fn layer_bytes(layer: &Layer<'_>) -> usize {
    match layer {
        Layer::Linear { weights, bias, .. } => weights.as_bytes().len() + bias.as_bytes().len(),
        Layer::LinearF16 { weights, bias, .. } => weights.as_bytes().len() + bias.as_bytes().len(),
        _ => 0,
    }
}
