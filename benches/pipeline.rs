//! Benchmarks, run on purpose with `make bench` (never by `make test`).
//!
//! Prints throughput figures for the hot parts of the stages that exist:
//! tabular Q-learning (updates per second, per domain and world), the visit
//! count, a whole `run` of the shipped pipeline.toml into a scratch folder,
//! and a no-op `run` on that finished study (the manifest's fast path).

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
    for w in [World::Source, World::Target] {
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

    let data = std::env::temp_dir().join(format!("blindspots-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&data);
    let pipeline = study::pipeline().unwrap();
    let ui = Ui::silent();
    let session = Session {
        pipeline: &pipeline,
        cfg: &cfg,
        data: data.clone(),
        ui: &ui,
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
    model_cells(&data);
    let _ = std::fs::remove_dir_all(&data);
}

/// One model cell (oversample + search + refit + calibrate) at budgets 250
/// and 7500, from the aggregated Catcher R-AM labels, extrapolated to the
/// protocol's 90,000 cells on 2 cores.
fn model_cells(data: &std::path::Path) {
    use blindspots::model::{self, CalibrationRule, OversampleMode, Rows};
    use blindspots::study::tables;
    let comps = ["player_x", "fruit_x", "fruit_y"];
    let spec = tables::LABELS.with_components(&comps);
    let f = blindspots::table::read(
        &data.join("labels/domain=catcher/oracle=strict/type=R-AM/method=ds/part-0.parquet"),
        spec,
    )
    .unwrap();
    let mut per_cell = Vec::new();
    for budget in [250, 7500] {
        let idx: Vec<usize> = (0..f.len())
            .filter(|&i| f.i32("budget")[i] == budget && f.i32("run")[i] == 0)
            .collect();
        let rows = Rows {
            x: idx
                .iter()
                .flat_map(|&i| comps.map(|c| f64::from(f.i32(c)[i])))
                .collect(),
            n_features: 3,
            y: idx.iter().map(|&i| f.i32("label")[i] == 1).collect(),
            w: idx.iter().map(|&i| f.f64("weight")[i]).collect(),
            state: idx.iter().map(|&i| f.i32("sim_state_id")[i] as u32).collect(),
        };
        let visit = vec![1.0 / rows.len() as f64; rows.len()];
        let reps = 3;
        let started = Instant::now();
        for r in 0..reps {
            let mut rng = SeedPath::new(r).rng();
            let prep = model::prepare(&rows, OversampleMode::Ours, &mut rng);
            let (m, _) =
                model::fit_prepared(&rows, &prep, &visit, 10, &Default::default(), &mut rng).unwrap();
            let _ = model::calibrate_prepared(&rows, &prep, &m, CalibrationRule::Authors);
        }
        let secs = started.elapsed().as_secs_f64() / reps as f64;
        per_cell.push(secs);
        println!(
            "model cell, budget {budget}: {} rows, {:.1} ms per cell",
            rows.len(),
            secs * 1e3
        );
    }
    let mean = per_cell.iter().sum::<f64>() / per_cell.len() as f64;
    println!(
        "projected model learning, 90,000 cells on 2 cores: {:.0} min (mean of the two cells)",
        mean * 90_000.0 / 2.0 / 60.0
    );
}
