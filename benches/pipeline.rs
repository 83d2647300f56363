//! Benchmarks, run on purpose with `make bench` (never by `make test`).
//!
//! Prints throughput figures for the hot parts of the stages: tabular
//! Q-learning (updates per second, per domain and world), the visit count,
//! the stages of the shipped pipeline.toml from `train` to `aggregate` on
//! its full protocol (into a scratch folder, or `BENCH_DATA`), a no-op
//! `aggregate` on that study (the manifest's fast path), and model learning
//! per tree and per cell (Catcher R-AM, DS and all-labels, at the largest
//! budget), ours next to linfa-trees. The later stages are timed by
//! `make all` itself (its per-stage lines), not here.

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
        q_learning(&Catcher::new(w), &cfg.train.catcher.q_learning);
        q_learning(&Flappy::new(w), &cfg.train.flappy.q_learning);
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

    // BENCH_DATA=DIR keeps the study in DIR between runs (the stages are
    // then timed only where they are stale); by default a scratch folder.
    let keep = std::env::var_os("BENCH_DATA").map(std::path::PathBuf::from);
    let data = keep
        .clone()
        .unwrap_or_else(|| std::env::temp_dir().join(format!("blindspots-bench-{}", std::process::id())));
    if keep.is_none() {
        let _ = std::fs::remove_dir_all(&data);
    }
    let pipeline = study::pipeline().unwrap();
    let ui = Ui::silent();
    let session = Session {
        pipeline: &pipeline,
        cfg: &cfg,
        data: data.clone(),
        ui: &ui,
        lock_timeout: blindspots::pipeline::LOCK_TIMEOUT,
    };
    // The full protocol of pipeline.toml, stage by stage up to aggregation
    // (model learning on the full protocol takes hours: one cell is timed
    // below instead).
    for stage in ["train", "visits", "oracle", "split", "collect", "aggregate"] {
        let started = Instant::now();
        let summary = session
            .run(&Selection {
                stage: Some(stage.into()),
                ..Default::default()
            })
            .unwrap();
        println!(
            "stage {stage:<10} full protocol: {:>3} partitions in {:>7.3} s",
            summary.ran.len(),
            started.elapsed().as_secs_f64()
        );
    }
    let reps = 20;
    let hashed_before = blindspots::manifest::files_hashed();
    let started = Instant::now();
    for _ in 0..reps {
        let s = session
            .run(&Selection {
                stage: Some("aggregate".into()),
                ..Default::default()
            })
            .unwrap();
        assert!(s.ran.is_empty());
    }
    println!(
        "no-op run of aggregate (60 partitions): {:.3} ms per run, {} files hashed in {reps} runs",
        started.elapsed().as_secs_f64() * 1e3 / reps as f64,
        blindspots::manifest::files_hashed() - hashed_before
    );
    model_cells(
        &data,
        cfg.collect.budgets.values().into_iter().max().unwrap() as i32,
    );
    if keep.is_none() {
        let _ = std::fs::remove_dir_all(&data);
    }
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
/// al copies expanded as the fit stage does.
fn cell_rows(data: &std::path::Path, partition: &str, budget: i32) -> blindspots::model::Rows {
    use blindspots::study::tables;
    let comps = ["player_x", "fruit_x", "fruit_y"];
    let spec = tables::LABELS.with_components(&comps);
    let f = blindspots::table::read(&data.join(format!("labels/{partition}/part-0.parquet")), spec).unwrap();
    let mut rows = blindspots::model::Rows {
        n_features: 3,
        ..Default::default()
    };
    for i in (0..f.len()).filter(|&i| f.i32("budget")[i] == budget && f.i32("run")[i] == 0) {
        for _ in 0..f.i32("copies")[i] {
            rows.x.extend(comps.map(|c| f64::from(f.i32(c)[i])));
            rows.y.push(f.i32("label")[i] == 1);
            rows.w.push(f.f64("weight")[i]);
            rows.state.push(f.i32("sim_state_id")[i] as u32);
        }
    }
    rows
}

/// One tree and one model cell (oversample + search + refit + calibrate)
/// on Catcher R-AM labels at the largest budget, the project's forest next
/// to linfa-trees on the same rows in the same run.
fn model_cells(data: &std::path::Path, budget: i32) {
    use blindspots::model::{
        self, CalibrationRule, Grower, Learner, LearnerSettings, MaxFeatures, OversampleMode, TreeParams, rf,
    };
    let ds = cell_rows(data, "domain=catcher/oracle=strict/type=R-AM/method=ds", budget);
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
    for method in ["ds", "al"]
        .into_iter()
        .filter(|&m| only_cell.as_ref().is_none_or(|c| c == m))
    {
        let rows = cell_rows(
            data,
            &format!("domain=catcher/oracle=strict/type=R-AM/method={method}"),
            budget,
        );
        let visit = vec![1.0 / rows.len() as f64; rows.len()];
        let mut line = format!(
            "model cell, Catcher R-AM {method} budget {budget}, {} rows:",
            rows.len()
        );
        let mut medians = Vec::new();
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
                Learner::Forest => 15,
                Learner::LinfaTrees => 3,
            };
            let all = times(reps, |r| {
                let mut rng = SeedPath::new(r as u64).rng();
                let prep = model::prepare(&rows, OversampleMode::Ours, &mut rng);
                let (m, _) = model::fit_prepared(&rows, &prep, &visit, 10, &settings, &mut rng).unwrap();
                std::hint::black_box(model::calibrate_prepared(
                    &rows,
                    &prep,
                    &m,
                    CalibrationRule::Authors,
                ));
            });
            let fastest = all.iter().copied().fold(f64::INFINITY, f64::min);
            let t = median(all);
            medians.push(t);
            line += &format!(
                " {} {:.1} ms (median of {reps}, fastest {:.1});",
                learner.name(),
                t * 1e3,
                fastest * 1e3
            );
        }
        if medians.len() == 2 {
            line += &format!(" {:.0}x", medians[1] / medians[0]);
        }
        println!("{line}");
    }
}
