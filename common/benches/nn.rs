//! Network library benchmark: training step (forward + backward + Adam) and inference, one thread, medians.
//!
//! `cargo bench -p hive-common --bench nn` prints a table. PyTorch's figures for the same rows come from
//! `HIVE_TORCH_JSON` (written by `common/benches/torch_nn.py`, run on the same machine just before) or,
//! without it, from the foundation issue (PyTorch 2.15, CPU, 1 thread, "this kind of machine").
//! `HIVE_BENCH_JSON=path` also writes this run's medians; `common/benches/compare_nn.py` alternates both
//! benchmarks for several rounds and keeps each row's best median (this machine is shared and noisy).

use std::collections::HashMap;
use std::hint::black_box;
use std::time::Instant;

use hive_common::nn::{
    Activation, ActorCritic, ActorCriticWorkspace, Adam, Padding, PolicyHead, Shape, Spec,
};

/// This thread's CPU time in seconds: unlike wall time it does not count the time other processes hold the
/// core, so it stays comparable on a loaded machine (this one is shared).
#[cfg(target_os = "linux")]
fn thread_cpu_s() -> f64 {
    #[repr(C)]
    struct Timespec {
        sec: i64,
        nsec: i64,
    }
    unsafe extern "C" {
        fn clock_gettime(clock: i32, ts: *mut Timespec) -> i32;
    }
    const CLOCK_THREAD_CPUTIME_ID: i32 = 3;
    let mut ts = Timespec { sec: 0, nsec: 0 };
    // SAFETY: clock_gettime writes one timespec (two i64 on 64-bit Linux) into `ts`.
    unsafe { clock_gettime(CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.sec as f64 + ts.nsec as f64 * 1e-9
}
#[cfg(not(target_os = "linux"))]
fn thread_cpu_s() -> f64 {
    f64::NAN
}

/// Medians of one call, in ms: (wall, thread CPU).
#[derive(Clone, Copy)]
struct Ms {
    wall: f64,
    cpu: f64,
}

/// Runs `f` until `budget_s` seconds or `max_iters` have passed (after warm-up) and returns the medians.
fn median_ms(budget_s: f64, max_iters: usize, mut f: impl FnMut()) -> Ms {
    for _ in 0..3 {
        f();
    }
    let start = Instant::now();
    let (mut wall, mut cpu) = (Vec::new(), Vec::new());
    while wall.len() < max_iters && (wall.len() < 5 || start.elapsed().as_secs_f64() < budget_s) {
        let (t, c) = (Instant::now(), thread_cpu_s());
        f();
        cpu.push((thread_cpu_s() - c) * 1e3);
        wall.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    Ms {
        wall: median(&mut wall),
        cpu: median(&mut cpu),
    }
}

/// Deterministic pseudo-random values in [-1, 1) (no RNG dependency needed here).
fn filler(n: usize, seed: u32) -> Vec<f32> {
    let mut s = seed.wrapping_mul(2_654_435_761).wrapping_add(1);
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            (s as f32 / u32::MAX as f32) * 2.0 - 1.0
        })
        .collect()
}

struct Net {
    name: &'static str,
    ac: ActorCritic,
}

fn nets() -> Vec<Net> {
    let mlp = ActorCritic::mlp(
        8,
        &[64, 64],
        Activation::Tanh,
        PolicyHead::Categorical { actions: 2 },
        true,
    );
    // ELU MLP 32→128→128, value-style scalar output; the policy head is a 1-output linear layer too.
    let elu_trunk = Spec::new(Shape::flat(32))
        .linear(128)
        .elu()
        .linear(128)
        .elu()
        .build();
    let grid = Spec::new(Shape::image(3, 10, 10))
        .conv2d(20, 3, 1, Padding::Same)
        .relu()
        .conv2d(20, 2, 1, Padding::Valid)
        .relu()
        .conv2d(20, 2, 1, Padding::Valid)
        .relu()
        .flatten()
        .build();
    let nature = Spec::new(Shape::image(1, 100, 160))
        .conv2d(32, 8, 4, Padding::Valid)
        .relu()
        .conv2d(64, 4, 2, Padding::Valid)
        .relu()
        .conv2d(64, 3, 1, Padding::Valid)
        .relu()
        .flatten()
        .linear(512)
        .relu()
        .build();
    let heads = |trunk: Spec, head: PolicyHead| {
        let f = trunk.output();
        let p = Spec::new(f).linear(head.size()).build()?;
        let v = Spec::new(f).linear(1).build()?;
        ActorCritic::shared(trunk, p, v, head)
    };
    let cat = |n| PolicyHead::Categorical { actions: n };
    vec![
        Net {
            name: "MLP 8-64-64 tanh (2+1)",
            ac: mlp.unwrap(),
        },
        Net {
            name: "MLP 32-128-128 ELU (1+1)",
            ac: heads(elu_trunk.unwrap(), cat(1)).unwrap(),
        },
        Net {
            name: "grid CNN 3x10x10 (5+1)",
            ac: heads(grid.unwrap(), cat(5)).unwrap(),
        },
        Net {
            name: "Nature CNN 1x100x160 (3+1)",
            ac: heads(nature.unwrap(), cat(3)).unwrap(),
        },
    ]
}

fn train_ms(ac: &ActorCritic, batch: usize) -> Ms {
    let mut params = ac.init(0);
    let mut grads = vec![0.0; ac.num_params()];
    let mut adam = Adam::new(ac.num_params(), Adam::DEFAULT_EPS);
    let mut ws = ActorCriticWorkspace::new(ac);
    let obs = filler(batch * ac.obs_size(), 1);
    let d_pol = filler(batch * ac.head().size(), 2);
    let d_val = filler(batch, 3);
    median_ms(1.0, 2000, || {
        ws.forward(ac, &params, &obs, batch).unwrap();
        grads.fill(0.0);
        ws.backward(ac, &params, &d_pol, &d_val, &mut grads).unwrap();
        adam.step(&mut params, &grads, 1e-4).unwrap();
    })
}

fn infer_ms(ac: &ActorCritic, batch: usize) -> Ms {
    let params = ac.init(0);
    let mut ws = ActorCriticWorkspace::new(ac);
    let obs = filler(batch * ac.obs_size(), 1);
    median_ms(0.5, 20_000, || {
        black_box(ws.forward(ac, &params, &obs, batch).unwrap());
    })
}

/// PyTorch's (wall, CPU) milliseconds per row key, from `HIVE_TORCH_JSON` or (wall only) the foundation issue.
fn torch_figures() -> (HashMap<String, (f64, f64)>, &'static str) {
    if let Ok(path) = std::env::var("HIVE_TORCH_JSON") {
        match std::fs::read_to_string(&path).map(|s| serde_json::from_str::<HashMap<String, (f64, f64)>>(&s))
        {
            Ok(Ok(m)) => return (m, "measured by torch_nn.py (HIVE_TORCH_JSON)"),
            Ok(Err(e)) => eprintln!("ignoring {path}: {e}"),
            Err(e) => eprintln!("ignoring {path}: {e}"),
        }
    }
    let issue = [
        ("train MLP 8-64-64 tanh (2+1) b64", 0.69),
        ("train MLP 8-64-64 tanh (2+1) b512", 1.08),
        ("train MLP 32-128-128 ELU (1+1) b256", 1.45),
        ("train grid CNN 3x10x10 (5+1) b32", 3.59),
        ("train Nature CNN 1x100x160 (3+1) b64", 115.0),
        ("infer Nature CNN 1x100x160 (3+1) b1", 1.37),
        ("infer Nature CNN 1x100x160 (3+1) b64", 22.5),
        ("infer MLP 8-64-64 tanh (2+1) b1", 0.027),
    ];
    (
        issue
            .iter()
            .map(|&(k, v)| (k.to_string(), (v, f64::NAN)))
            .collect(),
        "from the foundation issue",
    )
}

fn main() {
    // `cargo bench -- <filter>` runs only the rows whose key contains the filter.
    let filter: Option<String> = std::env::args().skip(1).find(|a| !a.starts_with('-'));
    let (torch, source) = torch_figures();
    let nets = nets();
    let mut rows: Vec<(String, Box<dyn Fn() -> Ms + '_>)> = Vec::new();
    let train_batches = [vec![64, 512], vec![256], vec![32], vec![64]];
    for (net, batches) in nets.iter().zip(train_batches) {
        for b in batches {
            rows.push((
                format!("train {} b{b}", net.name),
                Box::new(move || train_ms(&net.ac, b)),
            ));
        }
    }
    for net in &nets {
        for b in [1, 8, 64] {
            rows.push((
                format!("infer {} b{b}", net.name),
                Box::new(move || infer_ms(&net.ac, b)),
            ));
        }
    }
    let mut measured: HashMap<String, (f64, f64)> = HashMap::new();
    println!("network library, 1 thread, medians in ms (wall / thread CPU time); torch {source}");
    println!(
        "| {:<40} | {:>8} | {:>8} | {:>8} | {:>8} | {:>7} | {:>7} |",
        "row", "hive", "hive cpu", "torch", "torch cpu", "x wall", "x cpu"
    );
    println!(
        "|{:-<42}|{:->10}|{:->10}|{:->10}|{:->11}|{:->9}|{:->9}|",
        "", "", "", "", "", "", ""
    );
    for (key, run) in rows {
        if filter.as_deref().is_some_and(|f| !key.contains(f)) {
            continue;
        }
        let ms = run();
        measured.insert(key.clone(), (ms.wall, ms.cpu));
        let fmt = |v: f64| {
            if v.is_nan() {
                "-".to_string()
            } else {
                format!("{v:.3}")
            }
        };
        let (tw, tc) = torch.get(&key).copied().unwrap_or((f64::NAN, f64::NAN));
        let ratio = |t: f64, h: f64| {
            if t.is_nan() {
                "-".to_string()
            } else {
                format!("{:.2}x", t / h)
            }
        };
        println!(
            "| {key:<40} | {:>8} | {:>8} | {:>8} | {:>9} | {:>7} | {:>7} |",
            fmt(ms.wall),
            fmt(ms.cpu),
            fmt(tw),
            fmt(tc),
            ratio(tw, ms.wall),
            ratio(tc, ms.cpu)
        );
    }
    // For compare_nn.py: the same {row: [wall, cpu]} shape torch_nn.py writes.
    if let Ok(path) = std::env::var("HIVE_BENCH_JSON") {
        let json = serde_json::to_string_pretty(&measured).expect("map of numbers");
        if let Err(e) = std::fs::write(&path, json) {
            eprintln!("cannot write {path}: {e}");
        }
    }
}
