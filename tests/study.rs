//! The study's stages through the real `blindspots` binary: the policies
//! make sense, the authors' tables import and give docs/METHOD.md §9's blind-spot
//! counts, tables are bit-identical whatever the thread count, and bad
//! input gets a clear error with exit code 2.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::Arc;

mod common;

use blindspots::study::tables;
use blindspots::table::{self, TableSpec};
use common::write_arrow;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn fixture(name: &str) -> PathBuf {
    repo().join("tests/fixtures").join(name)
}

/// A scratch folder for test `name`, removed at the end.
fn scratch(name: &str) -> common::Dir {
    common::Dir::new("study", name)
}

fn blindspots(config: &Path, data: &Path, args: &[&str], threads: Option<&str>) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_blindspots"));
    c.arg("--config").arg(config).arg("--data").arg(data).args(args);
    if let Some(n) = threads {
        c.env("RAYON_NUM_THREADS", n);
    }
    c.output().unwrap()
}

fn run_ok(config: &Path, data: &Path) {
    let out = blindspots(config, data, &["-q", "run"], None);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

fn read(data: &Path, spec: &'static TableSpec, comps: Option<&[&'static str]>, part: &str) -> table::Frame {
    let spec = comps.map_or(spec, |c| spec.with_components(c));
    table::read(&data.join(spec.name).join(part).join("part-0.parquet"), spec).unwrap()
}

fn blind_counts(data: &Path) -> BTreeMap<String, i64> {
    let mut out = BTreeMap::new();
    for d in ["catcher", "flappy"] {
        for o in ["strict", "lenient"] {
            let part = format!("domain={d}/oracle={o}");
            let f = read(data, &tables::ORACLE_SUMMARY, None, &part);
            out.insert(format!("{d} {o}"), f.i64("n_sim_blind")[0]);
        }
    }
    out
}

const CATCHER_SOURCE: &[&str] = &["player_x", "fruit_x", "fruit_y"];
const FLAPPY_SOURCE: &[&str] = &[
    "next_pipe_bottom_y",
    "next_pipe_dist_to_player",
    "next_pipe_top_y",
    "player_vel",
    "player_y",
];

#[test]
fn the_authors_tables_import_and_give_the_spec_blind_spot_counts() {
    let dir = scratch("authors");
    run_ok(&fixture("authors.toml"), &dir.0);
    let counts = blind_counts(&dir.0);
    // docs/METHOD.md §9: 450 strict and 121 lenient simulator blind spots of 900.
    assert_eq!(counts["catcher strict"], 450, "{counts:?}");
    assert_eq!(counts["catcher lenient"], 121, "{counts:?}");
    let truth = read(
        &dir.0,
        &tables::TRUTH_SIM,
        Some(CATCHER_SOURCE),
        "domain=catcher/oracle=strict",
    );
    assert_eq!(truth.len(), 900);
    // Imported visit counts are the authors' own: their file's counts sum
    // to 81,009 (`awk -F, '{s += $NF} END {print s}'` on
    // reference/authors/catcher/visits/state_counts.csv; our simulated
    // counts never equal it), over all 900 states.
    // FlappyBird's file sums to 585,065 over its 420 lines, likewise.
    for (domain, comps, sum, states) in [
        ("catcher", CATCHER_SOURCE, 81_009, 900),
        ("flappy", FLAPPY_SOURCE, 585_065, 420),
    ] {
        let v = read(&dir.0, &tables::VISITS, Some(comps), &format!("domain={domain}"));
        assert_eq!(v.i64("count").iter().sum::<i64>(), sum, "{domain}");
        assert_eq!(v.len(), states, "{domain}");
        assert!((v.f64("weight").iter().sum::<f64>() - 1.0).abs() < 1e-9);
        for world in ["source", "target"] {
            let s = read(
                &dir.0,
                &tables::TRAIN_SUMMARY,
                None,
                &format!("domain={domain}/world={world}"),
            );
            assert_eq!(s.str("method")[0], "import", "{domain} {world}");
        }
    }
    // The imported FlappyBird policies behave as docs/METHOD.md §9 says: pi_real
    // passes the pipe (+10, and some altitude reward).
    let s = read(&dir.0, &tables::TRAIN_SUMMARY, None, "domain=flappy/world=target");
    assert!(s.f64("eval_reward")[0] > 10.0, "{}", s.f64("eval_reward")[0]);
    // A new seed reruns the stages that draw random numbers; `oracle`
    // draws none (nor does an import change with the seed), so it stays
    // fresh: its settings do not hold the seed, and its inputs, the
    // imported tables, come out byte-identical.
    let out = blindspots(
        &fixture("authors.toml"),
        &dir.0,
        &["--set", "seed=8", "run"],
        None,
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let ran = stages_that_ran(&out);
    let ran_stage = |name: &str| ran.iter().any(|s| s == name);
    assert!(ran_stage("split") && ran_stage("collect"), "{}", stderr(&out));
    assert!(!ran_stage("oracle"), "{}", stderr(&out));
    // Our own `q` tables import as well as the authors' CSV: Catcher's,
    // imported back from the Parquet files just written, give the same Q
    // table bytes and the same blind spots.
    let q = |d: &Path, world: &str| {
        fs::read(d.join(format!("q/domain=catcher/world={world}/part-0.parquet"))).unwrap()
    };
    let copies = scratch("authors-parquet");
    for world in ["source", "target"] {
        fs::write(copies.0.join(format!("{world}.parquet")), q(&dir.0, world)).unwrap();
    }
    let text = fs::read_to_string(fixture("authors.toml"))
        .unwrap()
        .replace("../../reference", repo().join("reference").to_str().unwrap())
        .replacen(
            &format!(
                "import = {{ source = \"{0}/authors/catcher/source/Q.csv\", target = \"{0}/authors/catcher/target/Q.csv\" }}",
                repo().join("reference").display()
            ),
            "import = { source = \"source.parquet\", target = \"target.parquet\" }",
            1,
        );
    assert!(text.contains("source.parquet"));
    let cfg = write(&copies.0, "parquet.toml", &text);
    let data = copies.0.join("data");
    run_ok(&cfg, &data);
    for world in ["source", "target"] {
        assert_eq!(q(&data, world), q(&dir.0, world), "{world}");
    }
    let again = blind_counts(&data);
    assert_eq!((again["catcher strict"], again["catcher lenient"]), (450, 121));
    // As Polars would write them: Int64 components and actions, and only
    // the columns a Q table needs (state_id, greedy_action and is_greedy
    // are derived, not read). The same Q tables result.
    use blindspots::table::{Column, DType, Frame, UserColumn, dynamic_spec, encode, read_user_table};
    for world in ["source", "target"] {
        let path = copies.0.join(format!("{world}.parquet"));
        let t = read_user_table(&path, &fs::read(&path).unwrap(), &[]).unwrap();
        // The components (the target's end with `type`) and the action.
        let names: Vec<&str> = t
            .names()
            .into_iter()
            .filter(|n| !["state_id", "q", "greedy_action", "is_greedy"].contains(n))
            .collect();
        let mut cols: Vec<(String, DType, bool)> =
            names.iter().map(|n| (n.to_string(), DType::I64, false)).collect();
        cols.push(("q".into(), DType::F64, false));
        let spec = dynamic_spec("q", &cols);
        let mut columns: Vec<(&str, Column)> = Vec::new();
        for n in names {
            let Some(UserColumn::Int(v)) = t.column(n) else {
                panic!("{n}")
            };
            columns.push((n, Column::I64(v.iter().map(|x| x.unwrap()).collect())));
        }
        let Some(UserColumn::Float(v)) = t.column("q") else {
            panic!("q")
        };
        columns.push(("q", Column::F64(v.iter().map(|x| x.unwrap()).collect())));
        fs::write(&path, encode(&Frame::new(spec, columns).unwrap())).unwrap();
    }
    run_ok(&cfg, &data);
    for world in ["source", "target"] {
        assert_eq!(q(&data, world), q(&dir.0, world), "{world}, from Int64 columns");
    }
}

#[test]
fn our_own_policies_make_sense_and_tables_do_not_depend_on_threads() {
    let one = scratch("threads1");
    let two = scratch("threads2");
    for (d, n) in [(&one, "1"), (&two, "2")] {
        let args: &[&str] = if n == "1" { &["-q", "run"] } else { &["run"] };
        let out = blindspots(&fixture("small.toml"), &d.0, args, Some(n));
        assert!(out.status.success(), "{}", stderr(&out));
        if n == "2" {
            // One line per stage, none per partition, and where the report is.
            let err = stderr(&out);
            let report = d.0.join("report").join("REPORT.md");
            assert!(err.contains("stage  fit: "), "{err}");
            assert!(err.contains(&format!("report: {}", report.display())), "{err}");
            assert!(report.exists());
            assert!(!err.contains("ran    "), "{err}");
        }
    }
    let files = |d: &Path| {
        let mut m = BTreeMap::new();
        let mut stack = vec![d.to_path_buf()];
        while let Some(p) = stack.pop() {
            for e in fs::read_dir(&p).unwrap().flatten() {
                if e.path().is_dir() {
                    // Manifest records hold file stats, which differ by design.
                    if e.file_name() != "_manifest" {
                        stack.push(e.path());
                    }
                } else {
                    m.insert(
                        e.path().strip_prefix(d).unwrap().to_path_buf(),
                        fs::read(e.path()).unwrap(),
                    );
                }
            }
        }
        m
    };
    let a = files(&one.0);
    let mut per_table: BTreeMap<String, usize> = BTreeMap::new();
    for p in a.keys() {
        *per_table
            .entry(
                p.components()
                    .next()
                    .unwrap()
                    .as_os_str()
                    .to_string_lossy()
                    .into(),
            )
            .or_default() += 1;
    }
    // One file per table and partition: 2 domains × 2 worlds (train),
    // × 2 oracles (oracle), × 5 types (collect), × 3 methods (aggregate and
    // after); the report: REPORT.md, 8 figures (4, 5, 6 and F1 by type,
    // per domain) as PNG and SVG, their 8 data tables, tables 2, 3, claims.
    let expected: BTreeMap<String, usize> = [
        ("q", 4),
        ("learning_curve", 4),
        ("train_summary", 4),
        ("visits", 2),
        ("acceptable", 4),
        ("truth_real", 4),
        ("truth_sim", 4),
        ("oracle_summary", 4),
        ("splits", 2),
        ("observations", 20),
        ("coverage", 20),
        ("labels", 60),
        ("ds_params", 60),
        ("aggregate_quality", 60),
        ("roles", 60),
        ("search_log", 60),
        ("models", 60),
        ("forest", 60),
        ("thresholds", 60),
        ("metrics", 60),
        ("oil", 60),
        ("report", 1 + 8 * 2 + 8 + 3),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    assert_eq!(per_table, expected);
    assert!(a == files(&two.0), "outputs differ between 1 and 2 threads");

    // Catcher: Q-learning converges to value iteration's optimal policy (its
    // greedy action is optimal in more than 99% of states), so it catches
    // good fruit wherever catching is possible.
    let s = read(
        &one.0,
        &tables::TRAIN_SUMMARY,
        None,
        "domain=catcher/world=source",
    );
    assert!(s.bool("converged")[0]);
    assert!(s.opt_f64("vi_policy_optimal")[0].unwrap() > 0.99);
    assert!(s.opt_f64("vi_max_abs_diff")[0].unwrap() < 0.01);
    let t = read(
        &one.0,
        &tables::TRAIN_SUMMARY,
        None,
        "domain=catcher/world=target",
    );
    assert!(t.opt_f64("vi_policy_optimal")[0].unwrap() > 0.99);
    // The target policy avoids bad fruit: under a bad fruit it would lose
    // 100, so a positive mean reward means it stays away.
    assert!(t.f64("eval_reward")[0] > 0.0);
    // FlappyBird: the source policy passes the pipe (+10) nearly always.
    let f = read(&one.0, &tables::TRAIN_SUMMARY, None, "domain=flappy/world=source");
    assert!(f.f64("eval_reward")[0] > 9.0, "{}", f.f64("eval_reward")[0]);
    let curve = read(
        &one.0,
        &tables::LEARNING_CURVE,
        None,
        "domain=flappy/world=source",
    );
    assert!(!curve.is_empty());
    // Ground truth from our own Catcher policies equals the authors' (docs/METHOD.md §9).
    let counts = blind_counts(&one.0);
    assert_eq!(
        (counts["catcher strict"], counts["catcher lenient"]),
        (450, 121),
        "{counts:?}"
    );
    check_observation_counts(&one.0);
    check_predict(&one.0);
    check_report_help(&one.0);
    check_compare(&one.0, &two.0);
    // README: changing `[model] calibration` reruns calibrate, evaluate and
    // report, and nothing else.
    let out = blindspots(
        &fixture("small.toml"),
        &one.0,
        &["--set", "model.calibration=nearest", "run"],
        None,
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let ran = stages_that_ran(&out);
    assert_eq!(ran, ["calibrate", "evaluate", "report"], "{}", stderr(&out));
    assert!(
        stderr(&out).contains("stage  calibrate: 60 of 60 partitions ran"),
        "{}",
        stderr(&out)
    );
    // collect.max_steps bounds feedback episodes: it makes the trajectory
    // types' collect partitions stale, not the random types'.
    let out = blindspots(
        &fixture("small.toml"),
        &one.0,
        &[
            "--set",
            "model.calibration=nearest",
            "--set",
            "collect.max_steps=99",
            "status",
            "--json",
        ],
        None,
    );
    let rows: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let stale: Vec<&str> = rows
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["stage"] == "collect" && r["fresh"] == false)
        .map(|r| r["partition"].as_str().unwrap())
        .collect();
    assert_eq!(stale.len(), 12, "{stale:?}");
    assert!(
        stale.iter().all(|p| ["D-A", "D-AM", "C"]
            .iter()
            .any(|t| p.ends_with(&format!("type={t}")))),
        "{stale:?}"
    );
}

/// Every (budget, run) cell is present; random types give exactly B
/// observations and trajectory types at least B, less than B + one episode.
fn check_observation_counts(data: &Path) {
    for (domain, comps, episode_len) in [
        ("catcher", CATCHER_SOURCE, 9usize),
        ("flappy", FLAPPY_SOURCE, 100),
    ] {
        for t in ["R-A", "R-AM", "D-A", "D-AM", "C"] {
            let part = format!("domain={domain}/oracle=lenient/type={t}");
            let f = read(data, &tables::OBSERVATIONS, Some(comps), &part);
            let mut per_cell: BTreeMap<(i32, i32), usize> = BTreeMap::new();
            for (&b, &r) in f.i32("budget").iter().zip(f.i32("run")) {
                *per_cell.entry((b, r)).or_default() += 1;
            }
            assert_eq!(per_cell.len(), 2 * 2, "{part}: {per_cell:?}");
            for (&(b, _), &n) in &per_cell {
                let b = b as usize;
                if t.starts_with('R') {
                    assert_eq!(n, b, "{part}");
                } else {
                    assert!(n >= b && n < b + episode_len, "{part}: {n} for budget {b}");
                }
            }
            let reviewed = f.bool("reviewed");
            let am = t.ends_with("AM");
            assert_eq!(reviewed.iter().all(|&r| r), !am, "{part}: reviewed flags");
            check_coverage(data, comps, &part, &f);
        }
    }
}

/// `coverage` (Figure 5's counts) is `observations` counted: per budget and
/// real state, the observations summed over runs and the runs that saw it;
/// every real state is listed, with the simulator state it projects to and
/// its ground truth.
fn check_coverage(data: &Path, comps: &'static [&'static str], part: &str, obs: &table::Frame) {
    let cov = read(data, &tables::COVERAGE, Some(comps), part);
    let mut count: BTreeMap<(i32, i32), i64> = BTreeMap::new();
    let mut runs: BTreeMap<(i32, i32), std::collections::BTreeSet<i32>> = BTreeMap::new();
    for ((&b, &r), &s) in obs
        .i32("budget")
        .iter()
        .zip(obs.i32("run"))
        .zip(obs.i32("real_state_id"))
    {
        *count.entry((b, s)).or_default() += 1;
        runs.entry((b, s)).or_default().insert(r);
    }
    let oracle = part.rsplit_once('/').unwrap().0;
    let target: Vec<&'static str> = comps.iter().copied().chain(["type"]).collect();
    let truth = read(data, &tables::TRUTH_REAL, Some(&target), oracle);
    let n_real = truth.len();
    let budgets: std::collections::BTreeSet<i32> = obs.i32("budget").iter().copied().collect();
    assert_eq!(
        cov.len(),
        budgets.len() * n_real,
        "{part}: a row per budget and real state"
    );
    for i in 0..cov.len() {
        let key = (cov.i32("budget")[i], cov.i32("real_state_id")[i]);
        let s = key.1 as usize;
        assert_eq!(
            cov.i64("observations")[i],
            count.get(&key).copied().unwrap_or(0),
            "{part} {key:?}"
        );
        assert_eq!(
            cov.i32("runs")[i] as usize,
            runs.get(&key).map_or(0, |r| r.len()),
            "{part} {key:?}"
        );
        assert_eq!(truth.i32("real_state_id")[s], key.1);
        assert_eq!(
            cov.i32("sim_state_id")[i],
            truth.i32("sim_state_id")[s],
            "{part} {key:?}"
        );
        assert_eq!(cov.bool("blind")[i], truth.bool("blind")[s], "{part} {key:?}");
    }
}

/// `predict` on a user's table: one prediction per row, the decision is
/// P >= the calibrated threshold, and a table without the state columns is
/// refused with the column named.
fn check_predict(data: &Path) {
    use blindspots::table::{Column, DType, Frame, dynamic_spec, encode};
    let spec = dynamic_spec(
        "states",
        &[
            ("player_x", DType::I64, false),
            ("fruit_x", DType::I64, false),
            ("fruit_y", DType::I64, false),
        ]
        .map(|(n, t, b)| (n.to_string(), t, b)),
    );
    let states: Vec<[i64; 3]> = (0..900)
        .map(|s| [s / 90 * 50, s / 9 % 10 * 50, s % 9 * 50])
        .collect();
    let frame = Frame::new(
        spec,
        (0..3)
            .map(|c| {
                (
                    spec.columns[c].name,
                    Column::I64(states.iter().map(|s| s[c]).collect()),
                )
            })
            .collect(),
    )
    .unwrap();
    let input = data.join("states.parquet");
    fs::write(&input, encode(&frame)).unwrap();
    let out = data.parent().unwrap().join("predictions.parquet");
    let model = "domain=catcher/oracle=strict/type=R-A/method=ds";
    let args = ["predict", "--model", model, "--run", "1", "--budget", "1000"];
    let mut full: Vec<&str> = args.to_vec();
    let (input_s, out_s) = (input.display().to_string(), out.display().to_string());
    full.extend(["--states", &input_s, "--out", &out_s]);
    let res = blindspots(&fixture("small.toml"), data, &full, None);
    assert!(res.status.success(), "{}", stderr(&res));
    assert!(!stderr(&res).contains("stale"), "{}", stderr(&res));
    // The same states in a zstd-compressed file give the same predictions.
    {
        use parquet::basic::{Compression, ZstdLevel};
        let zstd = data.join("states-zstd.parquet");
        let columns: Vec<(&str, arrow_array::ArrayRef)> = (0..3)
            .map(|c| {
                let a: arrow_array::ArrayRef = Arc::new(arrow_array::Int64Array::from_iter_values(
                    states.iter().map(|s| s[c]),
                ));
                (spec.columns[c].name, a)
            })
            .collect();
        let props = parquet::file::properties::WriterProperties::builder()
            .set_compression(Compression::ZSTD(ZstdLevel::try_new(3).unwrap()))
            .build();
        common::write_arrow_with(&zstd, &columns, Some(props));
        let meta = parquet::file::reader::FileReader::metadata(
            &parquet::file::reader::SerializedFileReader::new(fs::File::open(&zstd).unwrap()).unwrap(),
        )
        .row_group(0)
        .column(0)
        .compression();
        assert!(matches!(meta, Compression::ZSTD(_)), "{meta:?}");
        let zout = data.parent().unwrap().join("predictions-zstd.parquet");
        let mut z: Vec<String> = args.iter().map(|a| a.to_string()).collect();
        z.extend([
            "--states".into(),
            zstd.display().to_string(),
            "--out".into(),
            zout.display().to_string(),
        ]);
        let zargs: Vec<&str> = z.iter().map(String::as_str).collect();
        let res = blindspots(&fixture("small.toml"), data, &zargs, None);
        assert!(res.status.success(), "{}", stderr(&res));
        assert_eq!(fs::read(&zout).unwrap(), fs::read(&out).unwrap());
        // And so do they as CSV.
        let csv = data.join("states.csv");
        let text: String = std::iter::once("fruit_y,player_x,fruit_x\n".to_string())
            .chain(states.iter().map(|s| format!("{},{},{}\n", s[2], s[0], s[1])))
            .collect();
        fs::write(&csv, text).unwrap();
        let cout = data.parent().unwrap().join("predictions-csv.parquet");
        let mut c: Vec<&str> = args.to_vec();
        let (csv_s, cout_s) = (csv.display().to_string(), cout.display().to_string());
        c.extend(["--states", &csv_s, "--out", &cout_s]);
        let res = blindspots(&fixture("small.toml"), data, &c, None);
        assert!(res.status.success(), "{}", stderr(&res));
        assert_eq!(fs::read(&cout).unwrap(), fs::read(&out).unwrap());
        fs::write(&csv, "fruit_y,player_x,fruit_x\n0,0,0\n50,x,0\n").unwrap();
        let res = blindspots(&fixture("small.toml"), data, &c, None);
        assert_eq!(res.status.code(), Some(2), "{}", stderr(&res));
        assert!(
            stderr(&res).contains("states.csv: line 3: column `player_x` is \"x\" (a string column)"),
            "{}",
            stderr(&res)
        );
        // A CSV row that is no state is named by its line.
        fs::write(&csv, "fruit_y,player_x,fruit_x\n0,0,0\n\n50,12.5,0\n").unwrap();
        let res = blindspots(&fixture("small.toml"), data, &c, None);
        assert_eq!(res.status.code(), Some(2), "{}", stderr(&res));
        assert!(
            stderr(&res)
                .contains("states.csv: line 4: (player_x 12.5, fruit_x 0, fruit_y 50) is not a state"),
            "{}",
            stderr(&res)
        );
        // --states must be a regular file: a device would be read for ever.
        let mut c: Vec<&str> = args.to_vec();
        c.extend(["--states", "/dev/zero", "--out", &cout_s]);
        let res = blindspots(&fixture("small.toml"), data, &c, None);
        assert_eq!(res.status.code(), Some(2), "{}", stderr(&res));
        assert!(
            stderr(&res).contains("/dev/zero: not a regular file"),
            "{}",
            stderr(&res)
        );
    }
    // --out never replaces the input, a pipeline table, or a device: a
    // link to /dev/null, so that a failure replaces the link, not the
    // machine's device.
    let device = data.parent().unwrap().join("device-link");
    let _ = fs::remove_file(&device);
    std::os::unix::fs::symlink("/dev/null", &device).unwrap();
    let device_s = device.display().to_string();
    let table = data.join("q/domain=catcher/world=source/part-0.parquet");
    let before = fs::read(&table).unwrap();
    for (target, says) in [
        (input_s.as_str(), "is the --states table"),
        (table.to_str().unwrap(), "is inside the data folder"),
        (device_s.as_str(), "is not a regular file"),
    ] {
        let mut args: Vec<&str> = args.to_vec();
        args.extend(["--states", &input_s, "--out", target]);
        let res = blindspots(&fixture("small.toml"), data, &args, None);
        assert_eq!(res.status.code(), Some(2), "{target}: {}", stderr(&res));
        assert!(stderr(&res).contains(says), "{target}: {}", stderr(&res));
    }
    assert_eq!(fs::read(&table).unwrap(), before);
    // Nor the config file (a copy, so that a failure cannot touch the
    // fixture).
    let own = write(
        data.parent().unwrap(),
        "own-config.toml",
        &fs::read_to_string(fixture("small.toml")).unwrap(),
    );
    let own_before = fs::read(&own).unwrap();
    let own_s = own.display().to_string();
    let mut onto_config: Vec<&str> = args.to_vec();
    onto_config.extend(["--states", &input_s, "--out", &own_s]);
    let data_s = data.display().to_string();
    // Nor a device, for compare and snakefile too.
    let (config_says, device_says) = ("is the study's config file", "is not a regular file");
    for (args, says) in [
        (onto_config, config_says),
        (vec!["compare", &data_s, "--out", &own_s], config_says),
        (vec!["snakefile", "--out", &own_s], config_says),
        (vec!["compare", &data_s, "--out", &device_s], device_says),
        (vec!["snakefile", "--out", &device_s], device_says),
    ] {
        let res = blindspots(&own, data, &args, None);
        assert_eq!(res.status.code(), Some(2), "{args:?}: {}", stderr(&res));
        assert!(stderr(&res).contains(says), "{args:?}: {}", stderr(&res));
        assert_eq!(fs::read(&own).unwrap(), own_before, "{args:?}");
        assert!(fs::symlink_metadata(&device).unwrap().file_type().is_symlink());
    }
    // A model partition the study does not have is named, with what each
    // key takes.
    let mut misspelt = full.clone();
    misspelt[2] = "domain=catcher/oracle=strict/type=RAM/method=ds";
    let res = blindspots(&fixture("small.toml"), data, &misspelt, None);
    assert_eq!(res.status.code(), Some(2));
    assert!(
        stderr(&res).contains("not a model partition of this study")
            && stderr(&res).contains("type: R-A, R-AM, D-A, D-AM, C"),
        "{}",
        stderr(&res)
    );
    // A config the model no longer matches: it is used, with a warning.
    let changed = fs::read_to_string(fixture("small.toml"))
        .unwrap()
        .replace("calibration = \"authors\"", "calibration = \"nearest\"");
    let changed_cfg = write(data, "changed.toml", &changed);
    let res = blindspots(&changed_cfg, data, &full, None);
    assert!(res.status.success(), "{}", stderr(&res));
    assert!(
        stderr(&res)
            .contains("the model domain=catcher/oracle=strict/type=R-A/method=ds is stale (calibrate: ")
            && stderr(&res).contains("settings changed: calibration")
            && stderr(&res).matches("is stale").count() == 1,
        "{}",
        stderr(&res)
    );
    // The predictions' schema, given fruit_y's type (the other state
    // columns are integers throughout).
    let pspec = |y: DType| {
        dynamic_spec(
            "predictions",
            &[
                ("row", DType::I64, false),
                ("player_x", DType::I64, false),
                ("fruit_x", DType::I64, false),
                ("fruit_y", y, false),
                ("valid", DType::Bool, false),
                ("sim_state_id", DType::I32, false),
                ("p_blind", DType::F64, true),
                ("blind_spot", DType::Bool, false),
            ]
            .map(|(n, t, b)| (n.to_string(), t, b)),
        )
    };
    let pred = table::read(&out, pspec(DType::I64)).unwrap();
    assert_eq!(pred.len(), 900);
    // Integer input columns come back as integers, unchanged.
    assert!((0..900).all(|i| pred.i64("fruit_y")[i] == states[i][2]));
    // Every lattice state maps back to its own id (states listed in id order).
    assert!(
        pred.i32("sim_state_id")
            .iter()
            .enumerate()
            .all(|(i, &s)| s == i as i32)
    );
    assert!(pred.bool("valid").iter().all(|&v| v));
    let t = read(data, &tables::THRESHOLDS, None, model);
    let row = (0..t.len())
        .find(|&i| t.i32("run")[i] == 1 && t.i32("budget")[i] == 1000)
        .unwrap();
    let threshold = t.f64("threshold")[row];
    for (p, b) in pred.opt_f64("p_blind").iter().zip(pred.bool("blind_spot")) {
        let p = p.expect("a P for every valid state");
        assert!((0.0..=1.0).contains(&p));
        assert_eq!(*b, p >= threshold);
    }
    let decisions = pred.bool("blind_spot").to_vec();

    // Any integer or float type is read, with the same decisions.
    use arrow_array::{ArrayRef, Float32Array, Float64Array, Int16Array, UInt16Array};
    let col = |c: usize| states.iter().map(move |s| s[c]);
    let typed: Vec<(&str, ArrayRef)> = vec![
        (
            "player_x",
            Arc::new(Int16Array::from_iter_values(col(0).map(|v| v as i16))),
        ),
        (
            "fruit_x",
            Arc::new(UInt16Array::from_iter_values(col(1).map(|v| v as u16))),
        ),
        (
            "fruit_y",
            Arc::new(Float32Array::from_iter_values(col(2).map(|v| v as f32))),
        ),
    ];
    write_arrow(&input, &typed);
    let res = blindspots(&fixture("small.toml"), data, &full, None);
    assert!(res.status.success(), "{}", stderr(&res));
    let pred = table::read(&out, pspec(DType::F64)).unwrap();
    assert_eq!(pred.bool("blind_spot"), &decisions[..]);
    assert!((0..900).all(|i| pred.f64("fruit_y")[i] == states[i][2] as f64));

    // States no simulator has: refused with the row and its values, or with
    // --allow-unknown marked invalid and never called safe.
    let odd = [f64::NAN, f64::INFINITY, 12.5, -1.0, 1e18];
    let mut ys: Vec<f64> = col(2).map(|v| v as f64).collect();
    for (k, &v) in odd.iter().enumerate() {
        ys[100 * k + 7] = v;
    }
    let with_odd = |ys: &[f64]| -> Vec<(&str, ArrayRef)> {
        vec![
            (
                "player_x",
                Arc::new(Int16Array::from_iter_values(col(0).map(|v| v as i16))),
            ),
            (
                "fruit_x",
                Arc::new(UInt16Array::from_iter_values(col(1).map(|v| v as u16))),
            ),
            ("fruit_y", Arc::new(Float64Array::from(ys.to_vec()))),
        ]
    };
    write_arrow(&input, &with_odd(&ys));
    let res = blindspots(&fixture("small.toml"), data, &full, None);
    assert_eq!(res.status.code(), Some(2), "{}", stderr(&res));
    assert!(
        stderr(&res)
            .contains("row 7: (player_x 0, fruit_x 0, fruit_y NaN) is not a state of the catcher simulator")
            && stderr(&res).contains("--allow-unknown"),
        "{}",
        stderr(&res)
    );
    for (k, v) in odd.iter().enumerate().skip(1) {
        let mut one = col(2).map(|v| v as f64).collect::<Vec<_>>();
        one[3] = *v;
        write_arrow(&input, &with_odd(&one));
        let res = blindspots(&fixture("small.toml"), data, &full, None);
        assert_eq!(res.status.code(), Some(2), "{k}: {}", stderr(&res));
        assert!(
            stderr(&res).contains(&format!("row 3: (player_x 0, fruit_x 0, fruit_y {v})")),
            "{}",
            stderr(&res)
        );
    }
    write_arrow(&input, &with_odd(&ys));
    let mut lenient = full.clone();
    lenient.push("--allow-unknown");
    let res = blindspots(&fixture("small.toml"), data, &lenient, None);
    assert!(res.status.success(), "{}", stderr(&res));
    assert!(
        stderr(&res).contains("5 states unknown to the simulator"),
        "{}",
        stderr(&res)
    );
    let pred = table::read(&out, pspec(DType::F64)).unwrap();
    for (i, &decision) in decisions.iter().enumerate() {
        let odd_row = i % 100 == 7 && i / 100 < odd.len();
        assert_eq!(pred.bool("valid")[i], !odd_row, "row {i}");
        if odd_row {
            assert_eq!(pred.i32("sim_state_id")[i], -1);
            assert_eq!(pred.opt_f64("p_blind")[i], None);
            assert!(
                pred.bool("blind_spot")[i],
                "row {i}: an unknown state is not called safe"
            );
        } else {
            assert_eq!(pred.bool("blind_spot")[i], decision, "row {i}");
        }
    }
    // A column name given twice is ambiguous.
    let mut twice = with_odd(&col(2).map(|v| v as f64).collect::<Vec<_>>());
    twice.push((
        "fruit_x",
        Arc::new(Int16Array::from_iter_values(col(1).map(|v| v as i16))),
    ));
    write_arrow(&input, &twice);
    let res = blindspots(&fixture("small.toml"), data, &full, None);
    assert_eq!(res.status.code(), Some(2), "{}", stderr(&res));
    assert!(
        stderr(&res).contains("column `fruit_x` appears twice (columns 2 and 4)"),
        "{}",
        stderr(&res)
    );
    fs::write(&input, encode(&frame)).unwrap();

    // A model whose tables are not those its run wrote is refused: a forest
    // with bytes flipped, or one swapped in from another partition.
    let forest = data.join(format!("forest/{model}/part-0.parquet"));
    let good = fs::read(&forest).unwrap();
    let mut flipped = good.clone();
    let mid = flipped.len() / 2;
    for b in &mut flipped[mid..mid + 64] {
        *b ^= 0x5a;
    }
    let other = fs::read(data.join("forest/domain=catcher/oracle=strict/type=R-AM/method=ds/part-0.parquet"))
        .unwrap();
    for (what, bytes) in [("flipped", flipped), ("swapped", other)] {
        fs::write(&forest, &bytes).unwrap();
        let res = blindspots(&fixture("small.toml"), data, &full, None);
        assert_eq!(res.status.code(), Some(2), "{what}: {}", stderr(&res));
        assert!(
            stderr(&res).contains("the fit tables do not match the record of the run that wrote them")
                && stderr(&res).contains("altered since it was written"),
            "{what}: {}",
            stderr(&res)
        );
    }
    fs::write(&forest, &good).unwrap();
    let res = blindspots(&fixture("small.toml"), data, &full, None);
    assert!(res.status.success(), "restored: {}", stderr(&res));

    // A table without the state columns.
    let bad_spec = dynamic_spec("bad", &[("player_x".to_string(), DType::I64, false)]);
    let bad = Frame::new(bad_spec, vec![("player_x", Column::I64(vec![0]))]).unwrap();
    fs::write(&input, encode(&bad)).unwrap();
    let res = blindspots(&fixture("small.toml"), data, &full, None);
    assert_eq!(res.status.code(), Some(2));
    assert!(
        stderr(&res).contains("no column `fruit_x` (numbers, the catcher state components"),
        "{}",
        stderr(&res)
    );

    // An empty cell is refused with its line, or with --allow-unknown is a
    // row the model knows nothing of (as in a feedback study); the column
    // is then written as floats, null there.
    let csv = data
        .parent()
        .unwrap()
        .join(format!("gaps-{}.csv", std::process::id()));
    fs::write(&csv, "player_x,fruit_x,fruit_y\n0,0,50\n0,,50\n").unwrap();
    let mut with_csv: Vec<&str> = full.clone();
    let at = with_csv.iter().position(|&a| a == "--states").unwrap();
    with_csv[at + 1] = csv.to_str().unwrap();
    let res = blindspots(&fixture("small.toml"), data, &with_csv, None);
    assert_eq!(res.status.code(), Some(2));
    assert!(
        stderr(&res).contains(": line 3: column `fruit_x` is empty")
            && stderr(&res).contains("--allow-unknown"),
        "{}",
        stderr(&res)
    );
    // A component too large to be held exactly as a number is refused, or
    // with --allow-unknown off the lattice too, and written back as it came.
    fs::write(
        &csv,
        "player_x,fruit_x,fruit_y\n0,0,50\n0,,50\n9007199254740993,0,50\n",
    )
    .unwrap();
    let res = blindspots(&fixture("small.toml"), data, &with_csv, None);
    assert_eq!(res.status.code(), Some(2));
    assert!(
        stderr(&res).contains(": line 4: column `player_x` is 9007199254740993, too large"),
        "{}",
        stderr(&res)
    );
    with_csv.push("--allow-unknown");
    let res = blindspots(&fixture("small.toml"), data, &with_csv, None);
    assert!(res.status.success(), "{}", stderr(&res));
    let t = table::read_user_table(&out, &fs::read(&out).unwrap(), &[]).unwrap();
    assert_eq!(
        t.column("valid"),
        Some(&table::UserColumn::Bool(vec![
            Some(true),
            Some(false),
            Some(false)
        ]))
    );
    assert_eq!(
        t.column("fruit_x"),
        Some(&table::UserColumn::Float(vec![Some(0.0), None, Some(0.0)]))
    );
    assert_eq!(
        t.column("player_x"),
        Some(&table::UserColumn::Int(vec![
            Some(0),
            Some(0),
            Some(9007199254740993)
        ]))
    );
    fs::remove_file(&csv).unwrap();
}

#[test]
fn status_keeps_its_exit_code_when_its_output_cannot_be_written() {
    // As under `status -v | head -1`: the reader is gone, and the code
    // still says stale (1), not 0. (Its end is closed before the command
    // starts, so there is no race.)
    let dir = scratch("closed-out");
    let command = |args: &[&str], stdout: Stdio| {
        Command::new(env!("CARGO_BIN_EXE_blindspots"))
            .arg("--config")
            .arg(fixture("small.toml"))
            .arg("--data")
            .arg(dir.0.join("data"))
            .args(args)
            .stdout(stdout)
            .output()
            .unwrap()
    };
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let out = command(&["-v", "status"], writer.into());
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert_eq!(stderr(&out), "");
    // A write that fails otherwise (a full disk: /dev/full fails every
    // write) is an error, exit 2, and says so.
    for args in [&["-v", "status"][..], &["dag"], &["status", "--json"]] {
        let full = fs::OpenOptions::new().write(true).open("/dev/full").unwrap();
        let out = command(args, full.into());
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
        assert!(
            stderr(&out).contains("cannot write to standard output: No space left on device"),
            "{args:?}: {}",
            stderr(&out)
        );
    }
}

#[test]
fn every_stages_help_says_what_the_stage_does() {
    // The summary of each stage in the top-level help is its own `--help`'s
    // first line (not an argument group's doc comment), and the page gives
    // its partitions.
    let dir = scratch("help");
    let top = blindspots(&fixture("small.toml"), &dir.0, &["--help"], None);
    let top = String::from_utf8_lossy(&top.stdout).into_owned();
    let stages = [
        "train",
        "visits",
        "oracle",
        "split",
        "collect",
        "coverage",
        "aggregate",
        "oversample",
        "fit",
        "calibrate",
        "evaluate",
        "report",
    ];
    for stage in stages {
        let summary = top
            .lines()
            .find_map(|l| l.trim_start().strip_prefix(stage).filter(|r| r.starts_with(' ')))
            .unwrap_or_else(|| panic!("{stage} in the help: {top}"))
            .trim();
        let page = blindspots(&fixture("small.toml"), &dir.0, &[stage, "--help"], None);
        let page = String::from_utf8_lossy(&page.stdout).into_owned();
        assert_eq!(page.lines().next(), Some(summary), "{stage}");
        assert!(page.contains("\nPartitions: "), "{stage}: {page}");
    }
}

/// `report --help` says what the stage writes: every file of a real
/// report folder is named, or matches a pattern it names.
fn check_report_help(data: &Path) {
    let out = blindspots(&fixture("small.toml"), data, &["report", "--help"], None);
    let help = String::from_utf8_lossy(&out.stdout).into_owned();
    let writes = help.lines().find(|l| l.starts_with("Writes: ")).unwrap();
    let mut names: Vec<String> = fs::read_dir(data.join("report"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names.len(), 28, "{names:?}");
    for name in names {
        let covered = writes.contains(&name)
            || ["figure4_", "figure5_", "figure6_", "figure_f1_"]
                .iter()
                .any(|f| name.starts_with(f))
                && (name.ends_with("_data.parquet") && writes.contains("figure*_data.parquet")
                    || [".png", ".svg"]
                        .iter()
                        .any(|x| name.ends_with(x) && writes.contains(x)));
        assert!(covered, "{name} is not in `report --help`: {writes}");
    }
}

/// `compare` puts two studies' Tables 2 and 3 side by side: of identical
/// studies, every cell twice; a stale report, a folder without a report,
/// another study's report tables that are not what its run recorded, or
/// `--out` under `--data` is refused.
fn check_compare(one: &Path, two: &Path) {
    let small = fixture("small.toml");
    let other = two.to_str().unwrap();
    let out = blindspots(&small, one, &["compare", other, "--label", "twin"], None);
    assert!(out.status.success(), "{}", stderr(&out));
    let md = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(md.starts_with("# ours beside twin and the paper"), "{md}");
    let row = md
        .lines()
        .find(|l| l.starts_with("| R-AM |"))
        .unwrap_or_else(|| panic!("no R-AM row:\n{md}"));
    // Strict seen: ours, twin, paper.
    let cells: Vec<&str> = row.split(" | ").collect();
    assert_eq!(cells[1], cells[2], "{row}");
    assert_eq!(cells[3], "0.997", "{row}");
    assert!(md.contains("## Cells that differ from the paper"), "{md}");
    // Each of our cells reads as the report prints it: standard error, or
    // "(1 run)", and the degenerate runs in brackets. Rows of Tables 2 and
    // 3 in the same order: the report's value columns are 1, 3, 5, ...,
    // compare's ours 1, 4, 7, ...
    let report = fs::read_to_string(one.join("report/REPORT.md")).unwrap();
    let rows = |text: &str| -> Vec<Vec<String>> {
        text.lines()
            .skip_while(|l| !l.starts_with("## Table 2"))
            .take_while(|l| !l.starts_with("## ") || l.starts_with("## Table"))
            .filter(|l| {
                l.starts_with("| ")
                    && !["| Feedback", "| Agent", "| ---"]
                        .iter()
                        .any(|h| l.starts_with(h))
            })
            .map(|l| l.split(" | ").map(str::to_string).collect())
            .collect()
    };
    let (printed, compared) = (rows(&report), rows(&md));
    assert_eq!(printed.len(), compared.len(), "{report}\n{md}");
    for (p, c) in printed.iter().zip(&compared) {
        for k in 0..4 {
            assert_eq!(p[1 + 2 * k], c[1 + 3 * k], "{p:?} vs {c:?}");
        }
    }
    // Every deviation is listed for both studies, or for neither.
    let ours = md
        .lines()
        .filter(|l| l.starts_with("- ") && l.contains(": ours "))
        .count();
    let twin = md
        .lines()
        .filter(|l| l.starts_with("- ") && l.contains(": twin "))
        .count();
    assert_eq!(ours, twin, "{md}");
    // --out writes the same text; under --data it is refused.
    let file = one.parent().unwrap().join("compare.md");
    let f = file.to_str().unwrap();
    let res = blindspots(
        &small,
        one,
        &["compare", other, "--label", "twin", "--out", f],
        None,
    );
    assert!(res.status.success(), "{}", stderr(&res));
    assert_eq!(fs::read_to_string(&file).unwrap(), md);
    let inside = one.join("compare.md");
    let res = blindspots(
        &small,
        one,
        &["compare", other, "--out", inside.to_str().unwrap()],
        None,
    );
    assert_eq!(res.status.code(), Some(2));
    assert!(
        stderr(&res).contains("inside the data folder"),
        "{}",
        stderr(&res)
    );
    assert!(!inside.exists());
    // A folder with no report names the record it lacks.
    let empty = one.parent().unwrap().join("no-report");
    fs::create_dir_all(&empty).unwrap();
    let res = blindspots(&small, one, &["compare", empty.to_str().unwrap()], None);
    assert_eq!(res.status.code(), Some(2));
    assert!(
        stderr(&res).contains("no record of a report run") && stderr(&res).contains("record.json"),
        "{}",
        stderr(&res)
    );
    // The other study's tables must be the ones its report run recorded:
    // its report and record copied, then Table 3 put where Table 2 was.
    let swapped = one.parent().unwrap().join("swapped");
    for dir in ["report", "_manifest/report"] {
        fs::create_dir_all(swapped.join(dir)).unwrap();
    }
    let from = Path::new(other);
    for f in [
        "report/table2.parquet",
        "report/table3.parquet",
        "_manifest/report/record.json",
    ] {
        fs::copy(from.join(f), swapped.join(f)).unwrap();
    }
    let res = blindspots(&small, one, &["compare", swapped.to_str().unwrap()], None);
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    fs::copy(
        swapped.join("report/table3.parquet"),
        swapped.join("report/table2.parquet"),
    )
    .unwrap();
    let res = blindspots(&small, one, &["compare", swapped.to_str().unwrap()], None);
    assert_eq!(res.status.code(), Some(2));
    assert!(
        stderr(&res)
            .contains("table2.parquet: is not what its run wrote (altered, swapped or copied in since)"),
        "{}",
        stderr(&res)
    );
    // A feedback study's folder is named as such.
    let feedback = one.parent().unwrap().join("feedback-data");
    fs::create_dir_all(feedback.join("_manifest")).unwrap();
    fs::write(feedback.join("_manifest/study"), "feedback\n").unwrap();
    let res = blindspots(&small, one, &["compare", feedback.to_str().unwrap()], None);
    assert_eq!(res.status.code(), Some(2));
    assert!(
        stderr(&res).contains("holds the tables of a feedback study"),
        "{}",
        stderr(&res)
    );
    // This study's report must be fresh under the config given.
    let res = blindspots(
        &small,
        one,
        &["--set", "model.calibration=nearest", "compare", other],
        None,
    );
    assert_eq!(res.status.code(), Some(2));
    assert!(stderr(&res).contains("is stale"), "{}", stderr(&res));
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    fs::write(&p, text).unwrap();
    p
}

/// The stages a run's output says ran ("stage  NAME: …" lines), in order.
fn stages_that_ran(out: &Output) -> Vec<String> {
    stderr(out)
        .lines()
        .filter_map(|l| {
            l.strip_prefix("stage  ")
                .and_then(|l| l.split(':').next())
                .map(str::to_string)
        })
        .collect()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn bad_configuration_is_rejected_with_its_position() {
    let dir = scratch("badcfg");
    let small = fs::read_to_string(fixture("small.toml")).unwrap();
    let data = dir.0.join("data");

    let cfg = write(
        &dir.0,
        "typo.toml",
        &small.replace("episodes = 2000", "episode = 2000"),
    );
    let out = blindspots(&cfg, &data, &["run"], None);
    assert_eq!(out.status.code(), Some(2));
    let line = small.lines().position(|l| l == "episodes = 2000").unwrap() + 1;
    assert!(
        stderr(&out).contains(&format!("typo.toml:{line}:1: unknown field `episode`, expected")),
        "{}",
        stderr(&out)
    );

    let cfg = write(
        &dir.0,
        "vi.toml",
        &small.replacen(
            "policy = \"q_learning\"\neval_episodes = 200\n\n[train.flappy.q",
            "policy = \"value_iteration\"\neval_episodes = 200\n\n[train.flappy.q",
            1,
        ),
    );
    let out = blindspots(&cfg, &data, &["run"], None);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("FlappyBird has no exact model"),
        "{}",
        stderr(&out)
    );

    // A domain left out needs no settings; one listed needs them all, and
    // the error points at `domains`.
    let mut in_flappy = false;
    let no_flappy: String = small
        .lines()
        .filter(|l| {
            if l.starts_with('[') {
                in_flappy = l.starts_with("[train.flappy");
            }
            !in_flappy
        })
        .map(|l| format!("{l}\n"))
        .collect::<String>()
        .replace(
            "lenient_percentile = { catcher = 0.95, flappy = 0.7 }",
            "lenient_percentile = { catcher = 0.95 }",
        );
    let cfg = write(&dir.0, "both.toml", &no_flappy);
    let out = blindspots(&cfg, &data, &["run", "--dry-run"], None);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out)
            .contains("both.toml:3:11: `domains` lists \"flappy\" but there is no [train.flappy] table"),
        "{}",
        stderr(&out)
    );
    let cfg = write(
        &dir.0,
        "catcher.toml",
        &no_flappy.replace("domains = [\"catcher\", \"flappy\"]", "domains = [\"catcher\"]"),
    );
    let out = blindspots(&cfg, &data, &["run", "--dry-run"], None);
    assert!(out.status.success(), "{}", stderr(&out));

    // Budgets in either form: the value at fault, and what is accepted.
    let budgets = small.lines().find(|l| l.starts_with("budgets = ")).unwrap();
    for (value, says) in [
        (
            "[250, 0]",
            "0 is not allowed here: expected a whole number of at least 1",
        ),
        (
            "[250, 2.5]",
            "floating point `2.5`, expected a whole number of at least 1",
        ),
        (
            "\"lots\"",
            "expected a list of budgets, e.g. [250, 500, 1000], or a range",
        ),
        (
            "{ start = 250, stop = 500, stp = 5 }",
            "unknown field `stp`, expected one of `start`, `stop`, `step`",
        ),
        ("{ start = 250, stop = 500 }", "missing field `step`"),
    ] {
        let cfg = write(
            &dir.0,
            "b.toml",
            &small.replace(budgets, &format!("budgets = {value}")),
        );
        let out = blindspots(&cfg, &data, &["run"], None);
        assert_eq!(out.status.code(), Some(2), "{value}");
        assert!(
            stderr(&out).contains("b.toml:") && stderr(&out).contains(says),
            "{value}: {}",
            stderr(&out)
        );
    }

    let cfg = write(&dir.0, "p.toml", &small.replace("catcher = 0.95", "catcher = 95"));
    let out = blindspots(&cfg, &data, &["run"], None);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("strictly between 0 and 1"),
        "{}",
        stderr(&out)
    );

    let cfg = write(
        &dir.0,
        "domain.toml",
        &small.replace(
            "domains = [\"catcher\", \"flappy\"]",
            "domains = [\"catcher\", \"pong\"]",
        ),
    );
    let out = blindspots(&cfg, &data, &["run"], None);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("unknown variant `pong`, expected `catcher` or `flappy`"),
        "{}",
        stderr(&out)
    );
    // A list item twice, or sizes no machine holds: refused, exit 2, at
    // the line of the value at fault (the `to` line holding `at`).
    for (from, to, says) in [
        (
            "domains = [\"catcher\", \"flappy\"]",
            "domains = [\"catcher\", \"flappy\", \"catcher\"]",
            "`domains` lists catcher twice",
        ),
        (
            "budgets = [250, 1000]",
            "budgets = [250, 1000, 250]",
            "`collect.budgets` lists 250 twice",
        ),
        (
            "budgets = [250, 1000]",
            "budgets = [250, 2147483648]",
            "more than the 10000000",
        ),
        (
            "runs = 2",
            "runs = 3000000000",
            "split.runs = 3000000000: at most 100000",
        ),
        (
            "[train.catcher.q_learning]\ndiscount = 0.9",
            "[train.catcher.q_learning]\ndiscount = 1.5",
            "train.catcher.q_learning.discount = 1.5: expected a number in [0, 1]",
        ),
        (
            "[train.catcher.q_learning]\ndiscount = 0.9\nlr_start = 0.5",
            "[train.catcher.q_learning]\ndiscount = 0.9\nlr_start = nan",
            "train.catcher.q_learning.lr_start = NaN: expected a number in (0, 1]",
        ),
        (
            "claim_k = 1.0",
            "claim_k = -1.0",
            "report.claim_k = -1: expected a finite number of at least 0",
        ),
        (
            "claim_k = 1.0",
            "claim_k = inf",
            "report.claim_k = inf: expected a finite number of at least 0",
        ),
        (
            "wide_margin = 0.1",
            "wide_margin = 1.5",
            "report.wide_margin = 1.5: an F1 margin, at most 1",
        ),
        (
            "tol = 1e-5",
            "tol = inf",
            "aggregate.tol = inf: expected a finite number above 0",
        ),
        (
            "claim_k = 1.0",
            "claim_k = 1.0\ntable_budget = 999",
            "report.table_budget = 999: not one of collect.budgets ([250, 1000])",
        ),
        (
            "n_configs = 2",
            "n_configs = 9223372036854775807",
            "the search space holds 576 configurations",
        ),
        (
            "max_episodes = 1000000",
            "max_episodes = 0",
            "train.catcher.q_learning.max_episodes = 0: expected an integer in [1, 100000000]",
        ),
        (
            "budgets = [250, 1000]",
            "budgets = [1000, 250]",
            "collect.budgets: 250 after 1000; list the budgets in increasing order",
        ),
        (
            "[visits]\nepisodes = 2000",
            "[visits]\nepisodes = 1000000000",
            "visits.episodes = 1000000000: at most 100000000",
        ),
        (
            "policy = \"q_learning\"\neval_episodes = 200\n\n[train.catcher.q",
            "policy = \"q_learning\"\nimport = { source = \"a.csv\", target = \"b.csv\" }\neval_episodes = 200\n\n[train.catcher.q",
            "train.catcher.import: policy = \"q_learning\" does not read it",
        ),
        // Found by tests/fuzz.rs: a panic (max_steps), an abort on a 16 GiB
        // trace (max_iter), a buffer of curve_window rewards.
        (
            "budgets = [250, 1000]\nmax_steps = 100",
            "budgets = [250, 1000]\nmax_steps = 2147483648",
            "collect.max_steps = 2147483648: at most 1000000",
        ),
        (
            "max_iter = 100",
            "max_iter = 2147483648",
            "aggregate.max_iter = 2147483648: at most 100000",
        ),
        (
            "curve_window = 100",
            "curve_window = 9223372036854775807",
            "train.catcher.q_learning.curve_window = 9223372036854775807: expected an integer in [1, 1000000]",
        ),
    ] {
        let text = small.replacen(from, to, 1);
        assert_ne!(text, small, "{from}");
        let cfg = write(&dir.0, "sizes.toml", &text);
        let out = blindspots(&cfg, &data, &["run"], None);
        assert_eq!(out.status.code(), Some(2), "{to}: {}", stderr(&out));
        assert!(stderr(&out).contains(says), "{to}: {}", stderr(&out));
        // The line of the value at fault: the first one `to` changed.
        let line = text.lines().zip(small.lines()).position(|(a, b)| a != b).unwrap() + 1;
        assert!(
            stderr(&out).contains(&format!("sizes.toml:{line}:")),
            "{to}: line {line}: {}",
            stderr(&out)
        );
    }
    // percent_data may open the whole world.
    let cfg = write(
        &dir.0,
        "all.toml",
        &small.replace("percent_data = 0.8", "percent_data = 1.0"),
    );
    let out = blindspots(&cfg, &data, &["status", "-q"], None);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    // `status -q` says it by its exit code alone.
    assert!(out.stdout.is_empty() && out.stderr.is_empty(), "{}", stderr(&out));
    assert!(!data.exists(), "a rejected configuration writes nothing");
}

#[test]
fn bad_imported_tables_are_named_with_the_line() {
    let dir = scratch("badimport");
    let data = dir.0.join("data");
    let authors = fs::read_to_string(fixture("authors.toml")).unwrap();
    let reference = repo().join("reference/authors");
    let good = fs::read_to_string(reference.join("catcher/source/Q.csv")).unwrap();
    let mut lines: Vec<&str> = good.lines().collect();
    lines[4] = "[0, 0, 0],9,1.5";
    write(&dir.0, "Q.csv", &(lines.join("\n") + "\n"));
    let abs = |p: &str| reference.join(p).display().to_string();
    let cfg = authors
        .replace(
            "../../reference/authors/catcher/source/Q.csv",
            &dir.0.join("Q.csv").display().to_string(),
        )
        .replace(
            "../../reference/authors/catcher/target/Q.csv",
            &abs("catcher/target/Q.csv"),
        )
        .replace(
            "../../reference/authors/flappy/source/Q.csv",
            &abs("flappy/source/Q.csv"),
        )
        .replace(
            "../../reference/authors/flappy/target/Q.csv",
            &abs("flappy/target/Q.csv"),
        )
        .replace(
            "../../reference/authors/catcher/visits/state_counts.csv",
            &abs("catcher/visits/state_counts.csv"),
        )
        .replace(
            "../../reference/authors/flappy/visits/state_counts.csv",
            &abs("flappy/visits/state_counts.csv"),
        );
    let cfg = write(&dir.0, "import.toml", &cfg);
    let out = blindspots(&cfg, &data, &["run"], None);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert!(err.contains("Q.csv") && err.contains("line 5"), "{err}");

    // An empty or truncated Q table is refused, not read as zeros.
    let truncated = good.lines().take(2000).collect::<Vec<_>>().join("\n");
    for (text, found) in [("", "found 0"), (truncated.as_str(), "found 2000")] {
        write(&dir.0, "Q.csv", text);
        let out = blindspots(&cfg, &data, &["run", "--stage", "train"], None);
        assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
        let err = stderr(&out);
        assert!(
            err.contains("Q.csv: expected one line per state and action (2700 lines)") && err.contains(found),
            "{err}"
        );
    }

    fs::remove_file(dir.0.join("Q.csv")).unwrap();
    let out = blindspots(&cfg, &data, &["run", "--stage", "train"], None);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("Q.csv is missing"), "{}", stderr(&out));
    // Said before anything runs, naming what reads it, by a dry run too.
    for args in [&["run"][..], &["run", "--dry-run"]] {
        let out = blindspots(&cfg, &data, args, None);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(
            err.contains("Q.csv is missing (read by train domain=catcher/world=")
                && err.contains("nothing ran"),
            "{err}"
        );
    }
    // With --keep-going the partitions that read it fail, FlappyBird's run.
    let out = blindspots(&cfg, &data, &["run", "--stage", "train", "--keep-going"], None);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("the partitions that read them will fail")
            && err.contains("failed (each error is above): train domain=catcher/world="),
        "{err}"
    );
    assert!(
        data.join("q/domain=flappy/world=source/part-0.parquet").exists(),
        "{err}"
    );

    // A device as the Q table (read for ever) or a folder: refused at once.
    for (path, says) in [
        ("/dev/zero", "not a regular file"),
        ("/tmp", "not a regular file"),
    ] {
        let cfg = write(
            &dir.0,
            "device.toml",
            &fs::read_to_string(&cfg)
                .unwrap()
                .replace(&dir.0.join("Q.csv").display().to_string(), path),
        );
        let out = blindspots_within(&cfg, &data, &["run", "--stage", "train"], 120);
        assert_eq!(out.status.code(), Some(2), "{path}: {}", stderr(&out));
        assert!(
            stderr(&out).contains(&format!("{path} is {says}")),
            "{path}: {}",
            stderr(&out)
        );
    }

    // A visit-count file that is not text names the file.
    let visits = dir.0.join("state_counts.csv");
    fs::write(&visits, [0xff, 0xfe, 0x00, 0x41]).unwrap();
    let cfg = write(
        &dir.0,
        "visits.toml",
        &fs::read_to_string(&cfg)
            .unwrap()
            .replace(
                &dir.0.join("Q.csv").display().to_string(),
                &abs("catcher/source/Q.csv"),
            )
            .replace(
                &abs("catcher/visits/state_counts.csv"),
                &visits.display().to_string(),
            ),
    );
    let out = blindspots(&cfg, &data, &["run", "--stage", "visits"], None);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains(&format!("{}: not UTF-8 text", visits.display())),
        "{}",
        stderr(&out)
    );
}

/// [`blindspots`], killed (and failed) if it runs longer than `secs`.
fn blindspots_within(config: &Path, data: &Path, args: &[&str], secs: u64) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_blindspots"))
        .arg("--config")
        .arg(config)
        .arg("--data")
        .arg(data)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(secs);
    while child.try_wait().unwrap().is_none() {
        if std::time::Instant::now() > deadline {
            child.kill().unwrap();
            panic!("blindspots {args:?} still running after {secs} s");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    child.wait_with_output().unwrap()
}

#[test]
fn data_readme_documents_every_table() {
    let expected = blindspots::study::data_readme();
    let path = repo().join("data/README.md");
    if std::env::var_os("BLINDSPOTS_UPDATE_DOCS").is_some() {
        fs::write(&path, &expected).unwrap();
    }
    let actual = fs::read_to_string(&path).unwrap_or_default();
    assert!(
        actual == expected,
        "data/README.md is out of date: regenerate it with `BLINDSPOTS_UPDATE_DOCS=1 cargo test --test study data_readme`"
    );
}

#[test]
fn output_into_a_closed_pipe_ends_quietly() {
    // As `blindspots dag | head -1` once the reader is gone: exit 0, no
    // panic message.
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let out = Command::new(env!("CARGO_BIN_EXE_blindspots"))
        .args(["--config"])
        .arg(fixture("small.toml"))
        .arg("dag")
        .stdout(writer)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(stderr(&out).is_empty(), "{}", stderr(&out));
}

/// Without --data, pipeline.toml's tables go to `data`, and another
/// config's to `data-<its stem>`: a second study never writes over the
/// shipped one's tables.
#[test]
fn a_config_other_than_pipeline_toml_has_a_data_folder_of_its_own() {
    let dir = scratch("default-data");
    let text = fs::read_to_string(fixture("small.toml")).unwrap();
    for name in ["pipeline.toml", "small.toml"] {
        fs::write(dir.0.join(name), &text).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_blindspots"))
            .current_dir(&dir.0)
            .args(["--config", name, "-q", "train"])
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", stderr(&out));
    }
    assert!(dir.0.join("data/q").is_dir());
    assert!(dir.0.join("data-small/q").is_dir());
    assert_eq!(
        fs::read_dir(&dir.0)
            .unwrap()
            .filter(|e| e.as_ref().unwrap().path().is_dir())
            .count(),
        2
    );
}

#[test]
fn the_quick_study_is_pipeline_toml_with_fewer_runs_and_budgets() {
    // studies/quick.toml says it is a copy of pipeline.toml but for these
    // two settings: an edit to one file alone shows here.
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let read = |p: &str| -> toml::Table {
        toml::from_str(&fs::read_to_string(root.join(p)).unwrap()).unwrap_or_else(|e| panic!("{p}: {e}"))
    };
    let (mut full, mut quick) = (read("pipeline.toml"), read("studies/quick.toml"));
    for t in [&mut full, &mut quick] {
        for (section, key) in [("split", "runs"), ("collect", "budgets")] {
            let s = t.get_mut(section).and_then(|s| s.as_table_mut()).unwrap();
            assert!(s.remove(key).is_some(), "no {section}.{key}");
        }
    }
    assert_eq!(full, quick);
}
