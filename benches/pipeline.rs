//! Benchmarks, run on purpose with `make bench` (never by `make test`).
//!
//! Prints throughput figures for the hot parts of the stages: tabular
//! Q-learning (updates per second, per domain and world), the visit count,
//! Dawid-Skene on one cell; then every stage of the shipped pipeline.toml,
//! measured, on a sample of its protocol: all domains, oracles, types,
//! methods and budgets, `BENCH_RUNS` runs (default 5 of 50), one process
//! per stage, into a scratch folder (or `BENCH_DATA`), with `predict` and a
//! no-op run of the whole study; one table of stage × time × cells/s ×
//! peak memory, also written to target/bench/pipeline.json; and model
//! learning per tree and per cell (Catcher R-AM, DS and all-labels, at the
//! largest budget or at `BENCH_BUDGET`), ours next to linfa-trees, and per
//! learner an all-labels cell's time against a DS cell's (the two cells
//! timed in turns, rep by rep, so that the machine's load falls on both
//! alike).

use std::time::Instant;

use blindspots::domain::{Catcher, Domain, Flappy, World};
use blindspots::pipeline::{PipelineConfig, Selection, Session};
use blindspots::rl;
use blindspots::seed::SeedPath;
use blindspots::study::{self, StudyConfig};
use blindspots::ui::Ui;

fn q_learning<D: Domain>(d: &D, params: &rl::QParams) {
    let started = Instant::now();
    let learned = rl::q_learning(d, &d.all_starts(), params, &mut SeedPath::new(1).rng());
    let secs = started.elapsed().as_secs_f64();
    println!(
        "q_learning {:>7} {:<6}: {:>9} updates in {:>6.3} s = {:>6.1} M updates/s ({} episodes, converged {})",
        d.name(),
        d.world().name(),
        learned.updates,
        secs,
        learned.updates as f64 / secs / 1e6,
        learned.episodes,
        learned.converged
    );
}

fn main() {
    let cfg_path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("pipeline.toml");
    let cfg: StudyConfig =
        blindspots::config::load_with(&cfg_path, StudyConfig::finish).expect("pipeline.toml");
    // BENCH_ONLY=model (with BENCH_DATA of an earlier run): only the model
    // figures, for profiling.
    let only_model =
        std::env::var("BENCH_ONLY").is_ok_and(|v| ["model", "tree", "ds", "al"].contains(&v.as_str()));
    for w in [World::Source, World::Target].into_iter().filter(|_| !only_model) {
        q_learning(
            &Catcher::new(w),
            &cfg.train
                .get(blindspots::study::domains::DomainName::Catcher)
                .q_learning,
        );
        q_learning(
            &Flappy::new(w),
            &cfg.train
                .get(blindspots::study::domains::DomainName::Flappy)
                .q_learning,
        );
    }

    let (s, t) = (Catcher::new(World::Source), Catcher::new(World::Target));
    let pi = rl::greedy(&rl::value_iteration(&s.model().unwrap(), 0.9, 1e-12), 3);
    let started = Instant::now();
    let counts = rl::visit_counts(&s, &t, &pi, 10_000, 100, &mut SeedPath::new(2).rng());
    let secs = started.elapsed().as_secs_f64();
    let steps: u64 = counts.iter().sum();
    println!(
        "visit_counts catcher: 10000 episodes, {steps} steps in {secs:.4} s = {:.1} M steps/s",
        steps as f64 / secs / 1e6
    );

    dawid_skene_timing();

    // BENCH_DATA=DIR keeps the study in DIR between runs (the stages are
    // then timed only where they are stale); by default a scratch folder.
    let keep = std::env::var_os("BENCH_DATA").map(std::path::PathBuf::from);
    let data = keep
        .clone()
        .unwrap_or_else(|| std::env::temp_dir().join(format!("blindspots-bench-{}", std::process::id())));
    if keep.is_none() {
        let _ = std::fs::remove_dir_all(&data);
    }
    let runs: u64 = std::env::var("BENCH_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5);
    // BENCH_BUDGET=N: the model cells at budget N (one of pipeline.toml's)
    // rather than the largest.
    let budgets = cfg.collect.budgets.values();
    let budget = match std::env::var("BENCH_BUDGET") {
        Err(_) => *budgets.iter().max().expect("pipeline.toml lists budgets"),
        Ok(v) => match v.parse::<u64>() {
            Ok(b) if budgets.contains(&b) => b,
            _ => {
                eprintln!("BENCH_BUDGET={v}: not one of pipeline.toml's budgets ({budgets:?})");
                std::process::exit(2);
            }
        },
    };
    if !only_model {
        let mut rows = stages(&cfg_path, &data, runs, &cfg);
        noop(&cfg, &data, runs);
        largest_partition(&cfg_path, &data, runs);
        if let Some(row) = predict(&cfg_path, &data, runs, &cfg) {
            rows.push(row);
        }
        print_table(&rows, runs, &cfg);
        write_json(&rows, runs);
    }
    model_cells(&data, budget as i32);
    if keep.is_none() {
        let _ = std::fs::remove_dir_all(&data);
    }
}

/// One stage's (or command's) figures, measured on the sampled study.
struct Row {
    stage: String,
    partitions: usize,
    /// (budget, run) cells over those partitions (0 for stages before
    /// collect, which have none).
    cells: u64,
    seconds: f64,
    /// Peak resident memory of the process, as it printed it.
    peak: String,
    peak_mib: f64,
}

/// The study `pipeline.toml` with `split.runs = runs` (every domain,
/// oracle, type, budget and method; fewer runs), run stage by stage, one
/// process each, into `data`.
fn stages(cfg_path: &std::path::Path, data: &std::path::Path, runs: u64, cfg: &StudyConfig) -> Vec<Row> {
    let pipeline = study::pipeline().unwrap();
    let budgets = cfg.collect.budgets.values().len() as u64;
    let mut rows = Vec::new();
    for stage in pipeline.stages() {
        let started = Instant::now();
        let out = tool(cfg_path, data, runs)
            .args([stage.name(), "--single"])
            .output()
            .unwrap();
        let seconds = started.elapsed().as_secs_f64();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{} failed: {err}", stage.name());
        // "N partitions ran, M fresh (T s, peak memory X)"
        let last = err.lines().last().unwrap_or("");
        let ran: usize = last.split(' ').next().and_then(|n| n.parse().ok()).unwrap_or(0);
        let peak = last
            .split("peak memory ")
            .nth(1)
            .map(|p| p.trim_end_matches(')').to_string())
            .unwrap_or_default();
        let cells = if pipeline.index(stage.name()) >= pipeline.index("collect") && stage.name() != "report" {
            ran as u64 * budgets * runs
        } else {
            0
        };
        rows.push(Row {
            stage: stage.name().to_string(),
            partitions: ran,
            cells,
            seconds,
            peak_mib: mib(&peak),
            peak,
        });
    }
    rows
}

/// The blindspots binary on the sampled study.
fn tool(cfg_path: &std::path::Path, data: &std::path::Path, runs: u64) -> std::process::Command {
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_blindspots"));
    c.arg("--config")
        .arg(cfg_path)
        .arg("--data")
        .arg(data)
        .args(["--set", &format!("split.runs={runs}")]);
    c
}

/// "1.5 GiB" → 1536 (MiB).
fn mib(text: &str) -> f64 {
    let mut it = text.split(' ');
    let v: f64 = it.next().and_then(|v| v.parse().ok()).unwrap_or(0.0);
    match it.next() {
        Some("KiB") => v / 1024.0,
        Some("MiB") => v,
        Some("GiB") => v * 1024.0,
        Some("TiB") => v * 1024.0 * 1024.0,
        _ => v / 1024.0 / 1024.0,
    }
}

/// The peak memory of one partition per stage, the largest (FlappyBird,
/// strict, R-AM, all-labels), each rerun alone in its own process: what a
/// cluster job of that stage needs.
fn largest_partition(cfg_path: &std::path::Path, data: &std::path::Path, runs: u64) {
    let filters = ["-p", "domain=flappy", "-p", "oracle=strict", "-p", "type=R-AM"];
    let mut line =
        format!("largest partition (FlappyBird strict R-AM al, split.runs = {runs}), peak memory alone:");
    for stage in [
        "collect",
        "aggregate",
        "oversample",
        "fit",
        "calibrate",
        "evaluate",
    ] {
        let method: &[&str] = if stage == "collect" {
            &[]
        } else {
            &["-p", "method=al"]
        };
        let out = tool(cfg_path, data, runs)
            .args([stage, "--single", "--force"])
            .args(filters)
            .args(method)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{stage} failed: {err}");
        let peak = err
            .lines()
            .last()
            .and_then(|l| l.split("peak memory ").nth(1))
            .map_or("?".to_string(), |p| p.trim_end_matches(')').to_string());
        line += &format!(" {stage} {peak};");
    }
    println!("{line}");
}

/// A no-op run of the whole study (everything fresh): the manifest's fast
/// path, in process.
fn noop(cfg: &StudyConfig, data: &std::path::Path, runs: u64) {
    let mut cfg = cfg.clone();
    cfg.split.runs = blindspots::config::Positive(runs);
    let pipeline = study::pipeline().unwrap();
    let ui = Ui::silent();
    let session = Session {
        pipeline: &pipeline,
        cfg: &cfg,
        data: data.to_path_buf(),
        ui: &ui,
        lock_timeout: blindspots::pipeline::LOCK_TIMEOUT,
    };
    let reps = 20;
    let hashed_before = blindspots::manifest::files_hashed();
    let started = Instant::now();
    let mut fresh = 0;
    for _ in 0..reps {
        let s = session.run(&Selection::default()).unwrap();
        assert!(s.ran.is_empty());
        fresh = s.fresh;
    }
    println!(
        "no-op run ({fresh} partitions, all fresh): {:.1} ms per run, {} files hashed in {reps} runs",
        started.elapsed().as_secs_f64() * 1e3 / reps as f64,
        blindspots::manifest::files_hashed() - hashed_before
    );
}

/// `predict` on every Catcher simulator state with the strict R-AM DS model
/// of run 0 at the largest budget.
fn predict(cfg_path: &std::path::Path, data: &std::path::Path, runs: u64, cfg: &StudyConfig) -> Option<Row> {
    use blindspots::table::{Column, DType, Frame, dynamic_spec, encode};
    let s = Catcher::new(World::Source);
    let names = s.component_names();
    let spec = dynamic_spec(
        "states",
        &names
            .iter()
            .map(|n| (n.to_string(), DType::I64, false))
            .collect::<Vec<_>>(),
    );
    let states: Vec<Vec<i64>> = (0..s.n_states())
        .map(|i| s.state(i).iter().map(|&v| i64::from(v)).collect())
        .collect();
    let frame = Frame::new(
        spec,
        (0..names.len())
            .map(|c| {
                (
                    spec.columns[c].name,
                    Column::I64(states.iter().map(|st| st[c]).collect()),
                )
            })
            .collect(),
    )
    .ok()?;
    let input = data.join("bench-states.parquet");
    std::fs::write(&input, encode(&frame)).ok()?;
    let out = std::env::temp_dir().join(format!("blindspots-bench-predict-{}.parquet", std::process::id()));
    let budget = cfg.collect.budgets.values().into_iter().max()?.to_string();
    let started = Instant::now();
    let res = std::process::Command::new(env!("CARGO_BIN_EXE_blindspots"))
        .arg("--config")
        .arg(cfg_path)
        .arg("--data")
        .arg(data)
        .args(["--set", &format!("split.runs={runs}")])
        .args([
            "predict",
            "--model",
            "domain=catcher/oracle=strict/type=R-AM/method=ds",
            "--run",
            "0",
        ])
        .args(["--budget", &budget, "--states"])
        .arg(&input)
        .arg("--out")
        .arg(&out)
        .output()
        .ok()?;
    let seconds = started.elapsed().as_secs_f64();
    let _ = std::fs::remove_file(&out);
    let _ = std::fs::remove_file(&input);
    assert!(res.status.success(), "{}", String::from_utf8_lossy(&res.stderr));
    Some(Row {
        stage: "predict (cells = states)".to_string(),
        partitions: 1,
        cells: states.len() as u64,
        seconds,
        peak: String::new(),
        peak_mib: 0.0,
    })
}

fn print_table(rows: &[Row], runs: u64, cfg: &StudyConfig) {
    let budgets = cfg.collect.budgets.values().len();
    println!(
        "\nstages of pipeline.toml with split.runs = {runs} (the protocol has {}): every domain, oracle, type, \
         method and all {budgets} budgets, one process per stage, {} threads",
        cfg.split.runs.0,
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    println!("| stage | partitions | cells | seconds | cells/s | peak memory |");
    println!("|---|---:|---:|---:|---:|---:|");
    for r in rows {
        let rate = if r.cells > 0 && r.seconds > 0.0 {
            format!("{:.0}", r.cells as f64 / r.seconds)
        } else {
            "—".into()
        };
        println!(
            "| {} | {} | {} | {:.2} | {rate} | {} |",
            r.stage,
            r.partitions,
            r.cells,
            r.seconds,
            if r.peak.is_empty() { "—" } else { &r.peak }
        );
    }
    let total: f64 = rows.iter().map(|r| r.seconds).sum();
    println!("| total | | | {total:.2} | | |\n");
}

/// The table as JSON in target/bench/pipeline.json, for comparing runs.
fn write_json(rows: &[Row], runs: u64) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/bench");
    let _ = std::fs::create_dir_all(&dir);
    let stages: Vec<serde_json::Value> = rows
        .iter()
        .map(|r| {
            serde_json::json!({
                "stage": r.stage, "partitions": r.partitions, "cells": r.cells,
                "seconds": r.seconds, "peak_mib": r.peak_mib,
            })
        })
        .collect();
    let doc = serde_json::json!({
        "runs": runs,
        "threads": std::thread::available_parallelism().map_or(1, |n| n.get()),
        "stages": stages,
    });
    let path = dir.join("pipeline.json");
    std::fs::write(&path, serde_json::to_string_pretty(&doc).unwrap()).unwrap();
    println!("written: {}", path.display());
}

/// Dawid-Skene on one cell's worth of labels (900 states, 7500 labels):
/// classic, classic for all 100 iterations, constrained, and the count
/// table it starts from.
fn dawid_skene_timing() {
    use blindspots::aggregate::{Counts, DsOptions, Obs, dawid_skene};
    use rand::{Rng, SeedableRng};
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0x5eed_0007);
    let n_items = 900;
    let blind: Vec<bool> = (0..n_items).map(|_| rng.random_bool(0.5)).collect();
    let obs: Vec<Obs> = (0..7500)
        .map(|_| {
            let item = rng.random_range(0..n_items as u32);
            let p1 = if blind[item as usize] { 0.8 } else { 0.1 };
            Obs {
                item,
                observer: 0,
                label: u16::from(rng.random_bool(p1)),
                reviewed: false,
            }
        })
        .collect();
    let (c, rev) = Counts::from_observations(n_items, 2, 1, obs.iter().copied());
    for (name, opts) in [
        ("classic", DsOptions::default()),
        (
            "classic, 100 iterations",
            DsOptions {
                tol: 0.0,
                ..DsOptions::default()
            },
        ),
        (
            "constrained",
            DsOptions {
                constrained: true,
                ..DsOptions::default()
            },
        ),
    ] {
        let mut iters = 0;
        let t = time_median(200, |_| {
            iters = std::hint::black_box(dawid_skene(&c, &rev, &opts)).iterations;
        });
        println!(
            "dawid_skene {name} (900 items, 7500 labels): {:.1} µs median, {iters} iterations",
            t * 1e6
        );
    }
    let t = time_median(200, |_| {
        std::hint::black_box(Counts::from_observations(n_items, 2, 1, obs.iter().copied()));
    });
    println!(
        "Counts::from_observations (7500 labels): {:.1} µs median",
        t * 1e6
    );
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Median seconds of `reps` calls of `f`.
fn time_median(reps: usize, f: impl FnMut(usize)) -> f64 {
    median(times(reps, f))
}

/// Seconds of each of `reps` calls of `f` (call `r` gets `r`).
fn times(reps: usize, mut f: impl FnMut(usize)) -> Vec<f64> {
    (0..reps)
        .map(|r| {
            let started = Instant::now();
            f(r);
            started.elapsed().as_secs_f64()
        })
        .collect()
}

/// The training rows of one (budget, run) cell of a `labels` partition,
/// one per `labels` row (al copies pooled, as the model stages hold them),
/// with each row's copies.
fn cell_rows(data: &std::path::Path, partition: &str, budget: i32) -> (blindspots::model::Rows, Vec<u32>) {
    use blindspots::study::tables;
    let comps = ["player_x", "fruit_x", "fruit_y"];
    let spec = tables::LABELS.with_components(&comps);
    let f = blindspots::table::read(&data.join(format!("labels/{partition}/part-0.parquet")), spec).unwrap();
    let mut rows = blindspots::model::Rows {
        n_features: 3,
        ..Default::default()
    };
    let mut copies = Vec::new();
    for i in (0..f.len()).filter(|&i| f.i32("budget")[i] == budget && f.i32("run")[i] == 0) {
        rows.x.extend(comps.map(|c| f64::from(f.i32(c)[i])));
        rows.y.push(f.i32("label")[i] == 1);
        rows.w.push(f.f64("weight")[i]);
        rows.state.push(f.i32("sim_state_id")[i] as u32);
        copies.push(f.i32("copies")[i] as u32);
    }
    (rows, copies)
}

/// `rows` with every copy its own row (what `prepare` draws roles for).
fn expand(rows: &blindspots::model::Rows, copies: &[u32]) -> blindspots::model::Rows {
    let mut out = blindspots::model::Rows {
        n_features: rows.n_features,
        ..Default::default()
    };
    for (i, &c) in copies.iter().enumerate() {
        for _ in 0..c {
            out.x.extend_from_slice(rows.row(i));
            out.y.push(rows.y[i]);
            out.w.push(rows.w[i]);
            out.state.push(rows.state[i]);
        }
    }
    out
}

/// One tree and one model cell (oversample + search + refit + calibrate)
/// on Catcher R-AM labels at the largest budget, the project's forest next
/// to linfa-trees on the same rows in the same run.
fn model_cells(data: &std::path::Path, budget: i32) {
    use blindspots::model::{
        self, CalibrationRule, Grower, Learner, LearnerSettings, MaxFeatures, OversampleMode, TreeParams, rf,
    };
    let (ds, _) = cell_rows(data, "domain=catcher/oracle=strict/type=R-AM/method=ds", budget);
    let prep = model::prepare(&ds, OversampleMode::Ours, &mut SeedPath::new(1).rng());
    // Per tree of a 100-tree forest (the search's forests are that size),
    // so that scratch space is reused as in the stage.
    let hundred = TreeParams {
        n_estimators: 100,
        ..TreeParams::DEFAULT
    };
    let binned = rf::Binned::from_rows(&ds).unwrap();
    // BENCH_ONLY=tree: only our tree, ten times as often (for profiling).
    let only_tree = std::env::var("BENCH_ONLY").is_ok_and(|v| v == "tree");
    // BENCH_ONLY=ds or al: only our model cell of that method, ten times
    // as often.
    let only_cell = std::env::var("BENCH_ONLY")
        .ok()
        .filter(|v| ["ds", "al"].contains(&v.as_str()));
    let reps = if only_tree { 201 } else { 21 };
    if only_cell.is_none() {
        let ours = time_median(reps, |r| {
            std::hint::black_box(rf::fit(
                &binned,
                &prep.final_mult,
                &hundred,
                MaxFeatures::Sqrt,
                true,
                r as u64,
            ));
        }) / 100.0;
        if only_tree {
            println!(
                "one tree (bootstrap + grow, per tree of 100): forest {:.1} us (median of {reps} forests)",
                ours * 1e6
            );
            return;
        }
        let linfa = time_median(reps, |r| {
            let mut rng = SeedPath::new(r as u64).rng();
            std::hint::black_box(model::fit_forest_with(
                &ds,
                &prep.final_mult,
                &hundred,
                Grower::PerNode,
                &mut rng,
            ));
        }) / 100.0;
        println!(
            "one tree (bootstrap + grow, per tree of 100), Catcher R-AM ds budget {budget}, {} unique rows: forest {:.1} us, linfa-trees {:.1} us (median of {reps} forests; {:.0}x)",
            binned.n_points(),
            ours * 1e6,
            linfa * 1e6,
            linfa / ours
        );
    }
    // The cells' inputs, per method.
    let methods: Vec<&str> = ["ds", "al"]
        .into_iter()
        .filter(|&m| only_cell.as_ref().is_none_or(|c| c == m))
        .collect();
    let inputs: Vec<_> = methods
        .iter()
        .map(|method| {
            let (rows, copies) = cell_rows(
                data,
                &format!("domain=catcher/oracle=strict/type=R-AM/method={method}"),
                budget,
            );
            let each = expand(&rows, &copies);
            let visit = vec![1.0 / rows.len() as f64; rows.len()];
            (rows, copies, each, visit)
        })
        .collect();
    // Per learner, (method, median, fastest) of its cells, for the ratio line.
    let mut cells: Vec<(Learner, &str, f64, f64)> = Vec::new();
    let mut lines: Vec<String> = inputs
        .iter()
        .zip(&methods)
        .map(|((rows, _, each, _), method)| {
            format!(
                "model cell, Catcher R-AM {method} budget {budget}, {} rows ({} distinct):",
                each.len(),
                rows.len()
            )
        })
        .collect();
    for learner in [Learner::Forest, Learner::LinfaTrees]
        .into_iter()
        .filter(|&l| l == Learner::Forest || std::env::var_os("BENCH_SKIP_LINFA").is_none())
    {
        let settings = LearnerSettings {
            learner,
            max_features: MaxFeatures::Sqrt,
        };
        let reps = match learner {
            // BENCH_REPS=N overrides (e.g. a few under valgrind).
            Learner::Forest if only_cell.is_some() => std::env::var("BENCH_REPS")
                .ok()
                .and_then(|v| v.parse().ok())
                .unwrap_or(151),
            Learner::Forest => 51,
            Learner::LinfaTrees => 3,
        };
        // The methods' cells take turns, rep by rep, so that the machine's
        // load falls on both alike and their ratio means something.
        let mut all = vec![Vec::with_capacity(reps); methods.len()];
        for r in 0..reps {
            for ((rows, copies, each, visit), times) in inputs.iter().zip(&mut all) {
                let started = Instant::now();
                let mut rng = SeedPath::new(r as u64).rng();
                // As the stages do: roles per copy, summed per row.
                let prep = model::prepare(each, OversampleMode::Ours, &mut rng).pooled(copies);
                let (m, _) = model::fit_prepared(rows, &prep, visit, 10, &settings, &mut rng).unwrap();
                std::hint::black_box(model::calibrate_prepared(
                    rows,
                    &prep,
                    &m,
                    CalibrationRule::Authors,
                ));
                times.push(started.elapsed().as_secs_f64());
            }
        }
        for ((method, times), line) in methods.iter().zip(all).zip(&mut lines) {
            let fastest = times.iter().copied().fold(f64::INFINITY, f64::min);
            let t = median(times);
            cells.push((learner, method, t, fastest));
            *line += &format!(
                " {} {:.1} ms (median of {reps}, fastest {:.1});",
                learner.name(),
                t * 1e3,
                fastest * 1e3
            );
        }
    }
    for (method, mut line) in methods.iter().zip(lines) {
        // linfa-trees against ours on this method's rows.
        let of = |l: Learner| cells.iter().find(|c| c.0 == l && c.1 == *method).map(|c| c.2);
        if let (Some(ours), Some(linfa)) = (of(Learner::Forest), of(Learner::LinfaTrees)) {
            line += &format!(" {:.0}x", linfa / ours);
        }
        println!("{line}");
    }
    // An al cell against a DS cell, per learner (both measured in this run).
    for learner in [Learner::Forest, Learner::LinfaTrees] {
        let of = |m: &str| cells.iter().find(|c| c.0 == learner && c.1 == m);
        if let (Some(ds), Some(al)) = (of("ds"), of("al")) {
            println!(
                "al cell / DS cell, {}: {:.1}x by median, {:.1}x by fastest",
                learner.name(),
                al.2 / ds.2,
                al.3 / ds.3
            );
        }
    }
}
