//! The feedback study (`study = "feedback"`) through the real binary, on
//! the shipped icy-gridworld example: it runs from the repository alone,
//! recovers the observers' reliabilities and the blind spots the generator
//! planted, reads crowd-kit's columns as its own, predicts, and refuses bad
//! input naming the file, line and column.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

#[allow(dead_code)] // its Arrow writers are for the study tests
mod common;

use blindspots::byo::tables as byo_tables;
use blindspots::study::tables;
use blindspots::table::{self, TableSpec};

fn example() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/icy-gridworld")
}

/// A scratch folder for test `name`, removed at the end.
fn scratch(name: &str) -> common::Dir {
    common::Dir::new("feedback", name)
}

fn blindspots(config: &Path, data: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_blindspots"))
        .arg("--config")
        .arg(config)
        .arg("--data")
        .arg(data)
        .args(args)
        .output()
        .unwrap()
}

fn run_ok(config: &Path, data: &Path, args: &[&str]) {
    let mut all = vec!["-q"];
    all.extend(args);
    all.push("run");
    let out = blindspots(config, data, &all);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

fn read(data: &Path, spec: &'static TableSpec, part: &str) -> table::Frame {
    let dir = data.join(spec.name);
    let dir = if part.is_empty() { dir } else { dir.join(part) };
    table::read(&dir.join("part-0.parquet"), spec).unwrap()
}

fn labels_spec() -> &'static TableSpec {
    tables::LABELS.with_components(&[])
}

/// observers.csv: name -> (sensitivity, specificity) the generator used.
fn planted_observers() -> BTreeMap<String, (f64, f64)> {
    let text = fs::read_to_string(example().join("observers.csv")).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0].to_string(), (f[1].parse().unwrap(), f[2].parse().unwrap()))
        })
        .collect()
}

fn mean(xs: &[f64]) -> f64 {
    xs.iter().sum::<f64>() / xs.len() as f64
}

#[test]
fn the_example_recovers_its_observers_and_blind_spots() {
    let dir = scratch("example");
    let config = example().join("study.toml");
    let data = dir.0.join("data");
    run_ok(&config, &data, &[]);
    assert!(data.join("report/REPORT.md").is_file());
    assert!(data.join("report/learning_curve.png").is_file());

    // DS's confusion per observer at the full budget: within 0.05 of the
    // reliability the generator planted (3000 labels, 439 to 1043 per
    // observer, so the sampling error alone is up to about 0.03).
    let params = read(&data, &tables::DS_PARAMS, "method=ds");
    // The report names the cells whose EM stopped unconverged.
    let unconverged: std::collections::BTreeSet<(i32, i32)> = (0..params.len())
        .filter(|&i| !params.bool("converged")[i])
        .map(|i| (params.i32("budget")[i], params.i32("run")[i]))
        .collect();
    let report = fs::read_to_string(data.join("report/REPORT.md")).unwrap();
    assert_eq!(
        report.contains(&format!(
            "without converging in {} of 25 cells",
            unconverged.len()
        )),
        !unconverged.is_empty(),
        "{unconverged:?}"
    );
    let planted = planted_observers();
    assert_eq!(planted.len(), 4);
    for (name, (sens, spec)) in &planted {
        let rows: Vec<usize> = (0..params.len())
            .filter(|&i| &params.str("observer")[i] == name && params.i32("budget")[i] == 3000)
            .collect();
        assert_eq!(rows.len(), 5, "{name}: one row per run");
        let got_sens = mean(&rows.iter().map(|&i| params.f64("pi_1_1")[i]).collect::<Vec<_>>());
        let got_spec = mean(&rows.iter().map(|&i| params.f64("pi_0_0")[i]).collect::<Vec<_>>());
        assert!(
            (got_sens - sens).abs() < 0.05 && (got_spec - spec).abs() < 0.05,
            "{name}: estimated sensitivity {got_sens:.3}, specificity {got_spec:.3}; planted {sens}, {spec}"
        );
    }

    // The model finds the planted blind spots: visit-weighted F1 against
    // `blind` at the full budget (0.91 when measured), and DS at least as
    // good as all-labels, which trusts the guesser as much as the expert.
    let f1 = |m: &str| {
        let e = read(&data, &byo_tables::EVALUATION, &format!("method={m}"));
        let v: Vec<f64> = (0..e.len())
            .filter(|&i| e.i32("budget")[i] == 3000)
            .map(|i| e.opt_f64("f1")[i].unwrap())
            .collect();
        assert_eq!(v.len(), 5);
        mean(&v)
    };
    let (ds, al) = (f1("ds"), f1("al"));
    assert!(ds > 0.85, "DS F1 {ds:.3}");
    assert!(ds > al, "DS F1 {ds:.3} against AL {al:.3}");

    // The example's README quotes the report's learning curve as it is.
    let readme = fs::read_to_string(example().join("README.md")).unwrap();
    let readme = readme.split_whitespace().collect::<Vec<_>>().join(" ");
    let curve_f1 = |m: &str, budget: i32| {
        let row = format!("| {m} | {budget} | ");
        let line = report
            .lines()
            .find(|l| l.starts_with(&row))
            .unwrap_or_else(|| panic!("no learning-curve row {row} in REPORT.md"));
        line[row.len()..].split(" |").next().unwrap().to_string()
    };
    for (m, budget, quoted) in [
        ("ds", 250, "DS {} at 250 labels"),
        ("ds", 3000, ", {} at 3000;"),
        ("al", 3000, "all-labels {} at 3000"),
    ] {
        let said = quoted.replace("{}", &curve_f1(m, budget));
        assert!(
            readme.contains(&said),
            "examples/icy-gridworld/README.md should say `{said}`"
        );
    }

    // A rerun has nothing to do.
    let out = blindspots(&config, &data, &["run"]);
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("0 partitions ran, 17 fresh"));

    // crowd-kit's `task, worker, label` in time order are the same labels.
    let ck = dir.0.join("data-crowdkit");
    run_ok(
        &config,
        &ck,
        &["--set", "input.feedback=\"feedback_crowdkit.csv\""],
    );
    for m in ["ds", "mv", "al"] {
        let part = format!("labels/method={m}/part-0.parquet");
        assert_eq!(
            fs::read(data.join(&part)).unwrap(),
            fs::read(ck.join(&part)).unwrap(),
            "{part} differs between our columns and crowd-kit's"
        );
    }
    let part = "ds_params/method=ds/part-0.parquet";
    assert_eq!(
        fs::read(data.join(part)).unwrap(),
        fs::read(ck.join(part)).unwrap()
    );

    check_random_order(&config, &dir.0);
    check_shards(&config, &data, &dir.0);
    check_predict(&config, &data, &dir.0);
}

/// `sample.order = "random"`: each run draws its own labels, a run's
/// budgets are nested, every method sees the same labels, and the tables do
/// not depend on the thread count.
fn check_random_order(config: &Path, dir: &Path) {
    let set = ["--set", "sample.order=\"random\""];
    let (one, two) = (dir.join("random-1"), dir.join("random-2"));
    for (data, threads) in [(&one, "1"), (&two, "2")] {
        let out = Command::new(env!("CARGO_BIN_EXE_blindspots"))
            .arg("--config")
            .arg(config)
            .arg("--data")
            .arg(data)
            .args(set)
            .args(["-q", "run"])
            .env("RAYON_NUM_THREADS", threads)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    }
    for t in ["labels", "roles", "forest", "thresholds", "evaluation"] {
        for m in ["ds", "mv", "al"] {
            let part = format!("{t}/method={m}/part-0.parquet");
            assert_eq!(
                fs::read(one.join(&part)).unwrap(),
                fs::read(two.join(&part)).unwrap(),
                "{part}"
            );
        }
    }
    // Which states each (budget, run) cell's labels touch, from mv's labels
    // (one row per labelled state).
    let labels = read(&one, labels_spec(), "method=mv");
    let mut touched: BTreeMap<(i32, i32), Vec<i32>> = BTreeMap::new();
    for i in 0..labels.len() {
        touched
            .entry((labels.i32("budget")[i], labels.i32("run")[i]))
            .or_default()
            .push(labels.i32("sim_state_id")[i]);
    }
    assert_ne!(
        touched[&(250, 0)],
        touched[&(250, 1)],
        "runs draw their own labels"
    );
    for run in 0..5 {
        let small = &touched[&(250, run)];
        let big = &touched[&(500, run)];
        assert!(
            small.iter().all(|s| big.contains(s)),
            "run {run}: budget 250's states within 500's"
        );
    }
    let n_labels = |m: &str| -> i64 {
        let l = read(&one, labels_spec(), &format!("method={m}"));
        (0..l.len())
            .filter(|&i| l.i32("budget")[i] == 250 && l.i32("run")[i] == 3)
            .map(|i| i64::from(l.i32("n_labels")[i]))
            .sum()
    };
    assert_eq!(n_labels("ds"), 250);
    assert_eq!(n_labels("mv"), 250);
}

/// `fit` as three shards and a merge gives the unsharded tables, byte for
/// byte; a merge before its shards is refused, naming the one missing.
fn check_shards(config: &Path, data: &Path, dir: &Path) {
    let sharded = dir.join("data-shards");
    let part = ["-p", "method=al"];
    run_ok(config, &sharded, &["--set", "aggregate.methods=[\"al\"]"]);
    let record = sharded.join("_manifest/fit/method=al/record.json");
    fs::remove_file(&record).unwrap();
    let set = ["--set", "aggregate.methods=[\"al\"]"];
    let fit = |extra: &[&str]| {
        let mut args = set.to_vec();
        args.extend(["-q", "fit"]);
        args.extend(part);
        args.extend(extra);
        blindspots(config, &sharded, &args)
    };
    let early = fit(&["--merge", "3"]);
    let err = String::from_utf8_lossy(&early.stderr);
    assert_eq!(early.status.code(), Some(2), "{err}");
    assert!(
        err.contains("shard 0 of 3 is not ready") && err.contains("--shard 0/3"),
        "{err}"
    );
    for k in 0..3 {
        let out = fit(&["--shard", &format!("{k}/3")]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    }
    let out = fit(&["--merge", "3"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for t in ["forest", "models", "search_log"] {
        let p = format!("{t}/method=al/part-0.parquet");
        assert_eq!(
            fs::read(data.join(&p)).unwrap(),
            fs::read(sharded.join(&p)).unwrap(),
            "{p}"
        );
    }
    assert!(!sharded.join("_shards").exists(), "the merged shards are removed");
    let status = blindspots(config, &sharded, &[set[0], set[1], "status"]);
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
}

/// `predict` with run 0's model at budget 3000 on `states`, read back.
fn predict(config: &Path, data: &Path, states: &Path, out: &Path) -> table::UserTable {
    let run = predict_run(config, data, states, out);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    table::read_user_table(out, &fs::read(out).unwrap(), &[]).unwrap()
}

/// The `predict` run of [`predict`], whatever its outcome.
fn predict_run(config: &Path, data: &Path, states: &Path, out: &Path) -> Output {
    predict_run_with(config, data, states, out, &[])
}

/// [`predict_run`] with `extra` options.
fn predict_run_with(config: &Path, data: &Path, states: &Path, out: &Path, extra: &[&str]) -> Output {
    predict_run_at("3000", config, data, states, out, extra)
}

/// [`predict_run_with`] with the model of `budget` (run 0, method=ds).
fn predict_run_at(
    budget: &str,
    config: &Path,
    data: &Path,
    states: &Path,
    out: &Path,
    extra: &[&str],
) -> Output {
    let mut args = vec![
        "predict",
        "--model",
        "method=ds",
        "--run",
        "0",
        "--budget",
        budget,
    ];
    args.extend(extra);
    args.extend([
        "--states",
        states.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    blindspots(config, data, &args)
}

fn check_predict(config: &Path, data: &Path, dir: &Path) {
    let states = example().join("states.csv");
    let t = predict(config, data, &states, &dir.join("predictions.parquet"));
    assert_eq!(t.n_rows, 432);
    // The key column is kept, and the decisions are mostly the truth's.
    let Some(table::UserColumn::Str(keys)) = t.column("key") else {
        panic!("a key column")
    };
    assert_eq!(keys[0].as_deref(), Some("x0-y0-s0"));
    // Integer features stay integers.
    assert!(
        matches!(t.column("x"), Some(table::UserColumn::Int(_))),
        "{:?}",
        t.column("x")
    );
    let Some(table::UserColumn::Bool(ask)) = t.column("blind_spot") else {
        panic!("blind_spot")
    };
    let truth = read(data, &byo_tables::TRUTH, "");
    let hits = (0..432)
        .filter(|&s| ask[s] == Some(truth.bool("blind")[s]))
        .count();
    assert!(hits > 400, "{hits} of 432 states decided as the truth says");
    // The same states without a key column, by their features only.
    let no_key = dir.join("features.csv");
    let text = fs::read_to_string(&states).unwrap();
    let stripped: String = text
        .lines()
        .map(|l| l.split(',').skip(1).take(3).collect::<Vec<_>>().join(",") + "\n")
        .collect();
    fs::write(&no_key, stripped).unwrap();
    let t2 = predict(config, data, &no_key, &dir.join("predictions2.parquet"));
    assert_eq!(t2.column("p_blind"), t.column("p_blind"));
    // `--out` ending in .csv writes CSV, with the same values to the bit.
    let t3 = predict(config, data, &states, &dir.join("predictions.csv"));
    assert!(
        fs::read(dir.join("predictions.csv"))
            .unwrap()
            .starts_with(b"row,key,x,y,speed,valid,p_blind")
    );
    assert_eq!(t3.names(), t.names());
    for c in ["row", "key", "x", "speed", "valid", "p_blind", "blind_spot"] {
        assert_eq!(t3.column(c), t.column(c), "{c}");
    }
    // A value that is no number is named with its line.
    let bad = write(dir, "bad.csv", "x,y,speed\n0,0,0\n1,zz,0\n");
    let out_path = dir.join("predictions3.parquet");
    predict_refused(
        config,
        data,
        &bad,
        &out_path,
        "bad.csv: line 3: column `y` is \"zz\" (a string column)",
    );
    // A data folder that is not there is named as such.
    let nowhere = dir.join("no-such-data");
    let run = predict_run(
        config,
        &nowhere,
        &example().join("states.csv"),
        &dir.join("p.csv"),
    );
    let err = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(2), "{err}");
    assert!(err.contains("no-such-data: no such folder"), "{err}");
    assert!(!nowhere.exists() && !dir.join("p.csv").exists(), "{err}");
    // An --out that names a folder (not there yet) is refused as such.
    let good = write(dir, "good.csv", "x,y,speed\n0,0,0\n");
    let folder = PathBuf::from(format!("{}/", dir.join("new-folder").display()));
    predict_refused(
        config,
        data,
        &good,
        &folder,
        "names a folder (it ends in a path separator); expected a file's path",
    );
    // A state beyond the states file's values is one the model knows
    // nothing of: refused, or with --allow-unknown never called safe.
    let far = write(dir, "far.csv", "x,y,speed\n0,0,0\n100,0,0\n");
    predict_refused(
        config,
        data,
        &far,
        &out_path,
        "far.csv: line 3: column `x` is 100, outside the states file's 0 to",
    );
    let far_out = dir.join("far-out.csv");
    let run = predict_run_with(config, data, &far, &far_out, &["--allow-unknown"]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let t4 = table::read_user_table(&far_out, &fs::read(&far_out).unwrap(), &[]).unwrap();
    assert_eq!(
        t4.column("valid"),
        Some(&table::UserColumn::Bool(vec![Some(true), Some(false)]))
    );
    assert_eq!(t4.column("blind_spot").map(|c| c.is_null(1)), Some(false));
    let Some(table::UserColumn::Bool(ask)) = t4.column("blind_spot") else {
        panic!("blind_spot")
    };
    assert_eq!(ask[1], Some(true));
    // So is a column of strings with no rows, by its type.
    let empty = dir.join("empty.parquet");
    let spec = table::dynamic_spec(
        "st",
        &[
            ("x".into(), table::DType::Str, false),
            ("y".into(), table::DType::I64, false),
            ("speed".into(), table::DType::I64, false),
        ],
    );
    let frame = table::Frame::new(
        spec,
        vec![
            ("x", table::Column::Str(vec![])),
            ("y", table::Column::I64(vec![])),
            ("speed", table::Column::I64(vec![])),
        ],
    )
    .unwrap();
    fs::write(&empty, table::encode(&frame)).unwrap();
    predict_refused(
        config,
        data,
        &empty,
        &out_path,
        "empty.parquet: column `x` is a string column; expected numbers",
    );
}

/// `predict` on `states` fails with exit 2, saying `says`, and writes
/// nothing to `out`.
fn predict_refused(config: &Path, data: &Path, states: &Path, out: &Path, says: &str) {
    let run = predict_run(config, data, states, out);
    let err = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(2), "{err}");
    assert!(err.contains(says), "expected {says:?} in: {err}");
    assert!(!out.exists());
}

/// Writes `name` in `dir` and returns its path.
fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    fs::write(&p, text).unwrap();
    p
}

/// A small study over `states` and `feedback` text in `dir`.
fn small_study(dir: &Path, states: &str, feedback: &str, extra: &str) -> PathBuf {
    write(dir, "states.csv", states);
    write(dir, "feedback.csv", feedback);
    let example = fs::read_to_string(example().join("study.toml")).unwrap();
    let text = example
        .replace("budgets = [250, 500, 1000, 2000, 3000]", "budgets = [2, 4]")
        .replace("runs = 5", "runs = 2")
        + extra;
    write(dir, "study.toml", &text)
}

fn refused(config: &Path, data: &Path, needles: &[&str]) {
    let out = blindspots(config, data, &["-q", "run"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    for n in needles {
        assert!(err.contains(n), "expected {n:?} in: {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
    // Nothing of ingest was written.
    assert!(!data.join("states").exists(), "{err}");
}

/// The stages that ran, from `run`'s summary lines ("stage  fit: 3 of 3
/// partitions ran").
fn stages_that_ran(out: &Output) -> Vec<String> {
    String::from_utf8_lossy(&out.stderr)
        .lines()
        .filter_map(|l| l.strip_prefix("stage "))
        .filter(|l| !l.contains(": 0 of"))
        .filter_map(|l| l.trim().split(':').next().map(str::to_string))
        .collect()
}

/// Editing a setting or the user's files reruns what depends on it, and
/// nothing else.
#[test]
fn a_change_reruns_only_what_depends_on_it() {
    let dir = scratch("rerun");
    for f in ["states.csv", "feedback.csv", "study.toml"] {
        fs::copy(example().join(f), dir.0.join(f)).unwrap();
    }
    let config = dir.0.join("study.toml");
    let data = dir.0.join("data");
    let run = |args: &[&str]| {
        let mut all = args.to_vec();
        all.push("run");
        let out = blindspots(&config, &data, &all);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        stages_that_ran(&out)
    };
    assert_eq!(run(&[]).len(), 7);
    assert_eq!(run(&["--set", "report.top=5"]), ["report"]);
    assert_eq!(
        run(&["--set", "report.top=5", "--set", "model.calibration=\"nearest\""]),
        ["calibrate", "evaluate", "report"]
    );
    // One label flipped in the user's feedback file: everything from
    // ingest on, as the file is an input of ingest.
    let text = fs::read_to_string(dir.0.join("feedback.csv")).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let last = lines.len() - 1;
    let flipped = match lines[last].strip_suffix(",1") {
        Some(head) => format!("{head},0"),
        None => format!("{},1", lines[last].strip_suffix(",0").unwrap()),
    };
    lines[last] = flipped;
    fs::write(dir.0.join("feedback.csv"), lines.join("\n") + "\n").unwrap();
    let ran = run(&["--set", "report.top=5", "--set", "model.calibration=\"nearest\""]);
    assert_eq!(ran[..2], ["ingest", "aggregate"], "{ran:?}");
}

#[test]
fn a_folder_the_tool_never_wrote_is_not_taken_with_the_users_files_in_it() {
    // `--data` given a folder of the user's that holds files where tables
    // go: a run or gc would remove them as strays, so both refuse, naming
    // them, and leave the folder as it was.
    let dir = scratch("foreign");
    let data = dir.0.join("mine");
    let states = "key,x,y,speed\na,0,0,0\nb,1,0,0\nc,2,0,1\n";
    let config = small_study(&dir.0, states, "key,label\na,1\nb,0\nc,1\na,0\n", "");
    // gc on a folder that is not there creates nothing (had it left a
    // lock in `_manifest`, the guard below would have taken the folder for
    // the tool's).
    for args in [&["gc", "--dry-run"][..], &["gc"]] {
        let out = blindspots(&config, &data, args);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        assert!(!data.exists(), "{args:?} created {}", data.display());
    }
    fs::create_dir_all(data.join("report")).unwrap();
    fs::write(data.join("report/notes.md"), "mine\n").unwrap();
    fs::write(data.join("README.md"), "mine too\n").unwrap();
    // (A dry run and status say so too, rather than list as never run
    // what `run` would refuse to run.)
    for args in [
        &["run"][..],
        &["run", "--dry-run"],
        &["status"],
        &["gc"],
        &["gc", "--dry-run"],
    ] {
        let out = blindspots(&config, &data, args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains("holds no records of this tool") && err.contains("report/notes.md"),
            "{args:?}: {err}"
        );
        assert!(data.join("report/notes.md").exists() && !data.join("_manifest").exists());
    }
    // A file beside the tables' folders is no obstacle: the run takes the
    // folder, and a later gc keeps that file.
    fs::remove_dir_all(data.join("report")).unwrap();
    run_ok(&config, &data, &[]);
    let out = blindspots(&config, &data, &["gc"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(fs::read_to_string(data.join("README.md")).unwrap(), "mine too\n");
    // A damaged study marker is named as damaged, with the way out.
    fs::write(data.join("_manifest/study"), "").unwrap();
    let out = blindspots(&config, &data, &["status"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("_manifest/study: damaged: it holds \"\"") && err.contains("remove that file"),
        "{err}"
    );
    fs::remove_file(data.join("_manifest/study")).unwrap();
    run_ok(&config, &data, &[]);
}

#[test]
fn predict_and_snakefile_never_write_over_the_studys_inputs() {
    // The study's own files: its config, its states and its feedback log.
    // Each command that writes a file of the user's choosing refuses them
    // before it reads anything, and leaves them as they were.
    let dir = scratch("out-guard");
    let data = dir.0.join("data");
    let states = "key,x,y,speed\na,0,0,0\nb,1,0,0\nc,2,0,1\n";
    let config = small_study(&dir.0, states, "key,label\na,1\nb,0\nc,1\n", "");
    let predict = ["predict", "--model", "method=ds", "--run", "0", "--budget", "2"];
    let states_path = dir.0.join("states.csv");
    for (name, says) in [
        ("study.toml", "is the study's config file"),
        ("states.csv", "a file the study reads"),
        ("feedback.csv", "a file the study reads"),
    ] {
        let target = dir.0.join(name);
        let before = fs::read(&target).unwrap();
        let t = target.to_str().unwrap();
        let mut p: Vec<&str> = predict.to_vec();
        // --states elsewhere, so that only the new guard can refuse.
        let other = dir.0.join("other.csv");
        fs::write(&other, states).unwrap();
        p.extend(["--states", other.to_str().unwrap(), "--out", t]);
        for args in [p, vec!["snakefile", "--out", t]] {
            let out = blindspots(&config, &data, &args);
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
            assert!(err.contains(says), "{args:?}: {err}");
            assert_eq!(fs::read(&target).unwrap(), before, "{args:?} wrote over {name}");
        }
    }
    assert!(states_path.exists());
}

#[test]
fn freshness_does_not_depend_on_the_working_directory_or_the_configs_spelling() {
    // The manifest records the study's input files by one resolved path,
    // so a run from one folder is fresh seen from any other.
    let dir = scratch("cwd");
    let states = "key,x,y,speed\na,0,0,0\nb,1,0,0\nc,2,0,1\nd,3,0,1\n";
    let feedback = "key,label\na,1\nb,0\nc,1\nd,0\na,1\nc,1\n";
    let config = small_study(&dir.0, states, feedback, "");
    run_ok(&config, &dir.0.join("data"), &[]);
    fs::create_dir_all(dir.0.join("elsewhere")).unwrap();
    for (cwd, config, data) in [
        (dir.0.clone(), "study.toml", "data"),
        (dir.0.join("data"), "../study.toml", "."),
        (dir.0.join("elsewhere"), "../elsewhere/../study.toml", "../data"),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_blindspots"))
            .current_dir(&cwd)
            .args(["--config", config, "--data", data, "status"])
            .output()
            .unwrap();
        let said = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success() && said.contains("are fresh"),
            "from {}, --config {config}: {said}{}",
            cwd.display(),
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

#[test]
fn bad_input_files_are_refused_naming_the_file_and_line() {
    let dir = scratch("bad");
    let data = dir.0.join("data");
    let states = "key,x,y,speed\na,0,0,0\nb,1,0,0\nc,2,0,1\n";
    let fb = "key,label,observer\na,1,ann\nb,0,ann\nc,1,bob\na,0,bob\n";

    let c = small_study(&dir.0, states, "key,label\na,1\nb,2\nc,0\na,1\n", "");
    refused(
        &c,
        &data,
        &["feedback.csv: line 3: column `label` is 2; expected 0 or 1"],
    );

    let c = small_study(&dir.0, states, "key,label\na,1\nzz,0\nc,0\na,1\n", "");
    refused(
        &c,
        &data,
        &["feedback.csv: line 3: column `key` is \"zz\", which is no state's key"],
    );
    // A time that is none, among numbers or among ISO dates: its own line.
    let c = small_study(
        &dir.0,
        states,
        "time,key,label\n1.5,a,1\n2,b,0\nyesterday,c,1\n",
        "",
    );
    refused(
        &c,
        &data,
        &["feedback.csv: line 4: column `time` is \"yesterday\""],
    );
    let c = small_study(
        &dir.0,
        states,
        "time,key,label\n2024-05-01,a,1\n12345,b,0\n2024-05-02,c,1\n",
        "",
    );
    refused(
        &c,
        &data,
        &[
            "feedback.csv: line 3: column `time` is \"12345\", no ISO 8601 date-time as the times before it are",
        ],
    );
    // A log appended twice (times and all) is taken, with a warning.
    let twice = "time,key,label\n1,a,1\n2,b,0\n3,c,1\n";
    let c = small_study(&dir.0, states, &format!("{twice}{}", &twice[14..]), "");
    let out = blindspots(&c, &data, &["ingest"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("3 labels equal to an earlier one in time, state, observer, label and review"),
        "{err}"
    );
    // Without times, or with an episode or a day for a time, repeated
    // labels are ordinary (AL counts them).
    for fb in [
        "key,label\na,1\nb,0\na,1\nb,0\n",
        "episode,key,label\n1,a,1\n1,b,0\n1,a,1\n1,b,0\n",
        "time,key,label\n2024-05-01,a,1\n2024-05-01,b,0\n2024-05-01,a,1\n2024-05-01,b,0\n",
    ] {
        let c = small_study(&dir.0, states, fb, "");
        let out = blindspots(&c, &data, &["ingest"]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        assert!(
            !String::from_utf8_lossy(&out.stderr).contains("earlier one"),
            "{fb}"
        );
    }
    fs::remove_dir_all(&data).unwrap();
    // Every label that names no state is counted, the second named.
    let c = small_study(&dir.0, states, "key,label\na,1\nzz,0\nc,0\nyy,1\nxx,1\n", "");
    refused(
        &c,
        &data,
        &[
            "line 3: column `key` is \"zz\"",
            "; 2 more labels name no state either (the next at line 5)",
        ],
    );
    let c = small_study(
        &dir.0,
        states,
        "x,y,speed,label\n0,0,0,1\n7,0,0.5,1\n2,0,1,0\n1,0,0,0\n",
        "",
    );
    refused(
        &c,
        &data,
        &["feedback.csv: line 3: features (x = 7, y = 0, speed = 0.5) match no state"],
    );

    let c = small_study(&dir.0, "key,x,y,speed\na,0,0,0\nb,one,0,0\n", fb, "");
    refused(
        &c,
        &data,
        &["states.csv: line 3: column `x` is \"one\"", "expected a number"],
    );

    // An integer the model's floats cannot hold exactly (2^53 + 1 would be
    // the state 2^53) is refused.
    let c = small_study(
        &dir.0,
        "key,x,y,speed\na,0,0,0\nb,9007199254740993,0,0\nc,2,0,1\n",
        fb,
        "",
    );
    refused(
        &c,
        &data,
        &["states.csv: line 3: column `x` is 9007199254740993, too large to be held exactly"],
    );

    let c = small_study(&dir.0, "key,x,y,speed\na,0,0,0\na,1,0,0\n", fb, "");
    refused(
        &c,
        &data,
        &["states.csv: line 3: key \"a\" again (first at line 2)"],
    );

    let c = small_study(&dir.0, "key,x,y\na,0,0\n", fb, "");
    refused(&c, &data, &["states.csv: no column `speed` (input.features.2)"]);

    let c = small_study(&dir.0, states, "key,label\na,1\nb,0\nc,1\n", "");
    refused(&c, &data, &["feedback.csv: 3 labels, fewer than the budget of 4"]);

    let c = small_study(&dir.0, states, "key,verdict\na,1\n", "");
    refused(
        &c,
        &data,
        &["feedback.csv: no label column", "input.columns.label"],
    );

    // A feedback config with a misspelt kind, or a value out of range, is
    // read as a feedback config, and the fault named at its line.
    for (from, to, says) in [
        (
            "study = \"feedback\"",
            "study = \"Feedback\"",
            "unknown variant `Feedback`",
        ),
        (
            "top = 15",
            "top = 99999999999999999999",
            "99999999999999999999 is not allowed here: expected a whole number of at least 1",
        ),
        // Budgets are checked as the paper study checks its own.
        (
            "budgets = [2, 4]",
            "budgets = [4, 2]",
            "sample.budgets: 2 after 4; list the budgets in increasing order",
        ),
        (
            "budgets = [2, 4]",
            "budgets = [2, 2]",
            "`sample.budgets` lists 2 twice",
        ),
        // A `study` naming neither study is named, not a later key.
        (
            "study = \"feedback\"",
            "study = \"feedbak\"",
            ":15:9: `study` is \"feedbak\": expected \"paper\"",
        ),
        (
            "study = \"feedback\"",
            "study = 1",
            ":15:9: `study` is 1: expected \"paper\"",
        ),
        (
            "study = \"feedback\"",
            "[study]\nkind = \"feedback\"",
            ":15:1: `study` is a table: expected \"paper\"",
        ),
        // No `study` at all, in a file with a feedback study's [input].
        (
            "study = \"feedback\"",
            "",
            "no `study` key, and an [input] table: a feedback study's file starts with study = \"feedback\"",
        ),
    ] {
        let c = small_study(&dir.0, states, fb, "");
        fs::write(&c, fs::read_to_string(&c).unwrap().replace(from, to)).unwrap();
        let out = blindspots(&c, &data, &["ingest"]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(err.contains("study.toml:") && err.contains(says), "{err}");
        // Help needs no config.
        let help = blindspots(&c, &data, &["--help"]);
        assert_eq!(
            help.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&help.stderr)
        );
    }

    // P's standard error over runs: none over one run (null, not a 0 that
    // reads as certainty), and the report says "(1 run)".
    for runs in ["2", "1"] {
        let c = small_study(&dir.0, states, fb, "");
        run_ok(&c, &data, &["--set", &format!("sample.runs={runs}")]);
        let scores = read(&data, &blindspots::byo::tables::STATE_SCORES, "method=ds");
        let se = scores.opt_f64("p_blind_se");
        let report = fs::read_to_string(data.join("report/REPORT.md")).unwrap();
        if runs == "1" {
            assert!(se.iter().all(Option::is_none), "{se:?}");
            assert!(report.contains(" (1 run) |"), "{report}");
        } else {
            assert!(se.iter().all(Option::is_some), "{se:?}");
            assert!(!report.contains(" (1 run) |"), "{report}");
        }
        let _ = fs::remove_dir_all(&data);
    }

    // A run whose stderr fails (a full disk under `2> log`, or a closed
    // pipe) does its work all the same: its messages are not the work.
    let c = small_study(&dir.0, states, fb, "");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_blindspots"))
        .args([
            "--config",
            c.to_str().unwrap(),
            "--data",
            data.to_str().unwrap(),
            "run",
        ])
        .stderr(fs::OpenOptions::new().write(true).open("/dev/full").unwrap())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0));
    let status = blindspots(&c, &data, &["status"]);
    assert_eq!(
        status.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let _ = fs::remove_dir_all(&data);

    // A run over --max-memory names the feedback study's own size
    // settings; under the process's own need, only a larger limit helps.
    let c = example().join("study.toml");
    for (limit, says) in [
        (
            "50M",
            "select fewer (-p key=value), shrink the study (sample.runs, sample.budgets), or raise --max-memory",
        ),
        (
            "1K",
            "the tool reserves 48 MiB for the process itself; raise --max-memory",
        ),
    ] {
        let out = blindspots(&c, &data, &["--max-memory", limit, "run"]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(err.contains(says), "{limit}: {err}");
        assert!(!data.join("states").exists(), "{err}");
    }

    // A wrong key in the config is named with its line.
    let c = small_study(&dir.0, states, fb, "\n[input.colums]\nkey = \"k\"\n");
    let out = blindspots(&c, &data, &["run"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("study.toml:") && err.contains("colums"), "{err}");

    // A Parquet file with a string column where a label is expected.
    let pq = dir.0.join("feedback.parquet");
    let spec = table::dynamic_spec(
        "fb",
        &[
            ("key".into(), table::DType::Str, false),
            ("label".into(), table::DType::Str, false),
        ],
    );
    let frame = table::Frame::new(
        spec,
        vec![
            (
                "key",
                table::Column::Str(vec!["a".into(), "b".into(), "c".into(), "a".into()]),
            ),
            (
                "label",
                table::Column::Str(vec!["1".into(), "0".into(), "yes".into(), "1".into()]),
            ),
        ],
    )
    .unwrap();
    fs::write(&pq, table::encode(&frame)).unwrap();
    let c = small_study(&dir.0, states, fb, "");
    let text = fs::read_to_string(&c)
        .unwrap()
        .replace("feedback = \"feedback.csv\"", "feedback = \"feedback.parquet\"");
    fs::write(&c, text).unwrap();
    // Strings "0" and "1" are labels; the value at fault is named at its row.
    refused(
        &c,
        &data,
        &["feedback.parquet: row 2: column `label` is \"yes\"; expected 0 or 1"],
    );
    // A Parquet key is read as a CSV field is: spaces around it are no part
    // of it, and a blank one is empty.
    let frame = table::Frame::new(
        spec,
        vec![
            (
                "key",
                table::Column::Str(vec![" a ".into(), "b".into(), "   ".into(), "a".into()]),
            ),
            (
                "label",
                table::Column::Str(vec!["1".into(), "0".into(), "1".into(), "1".into()]),
            ),
        ],
    )
    .unwrap();
    fs::write(&pq, table::encode(&frame)).unwrap();
    refused(&c, &data, &["feedback.parquet: row 2: column `key` is empty"]);
    // So in a CSV file, where one such value makes the column strings.
    let c = small_study(&dir.0, states, "key,label\na,1\nb,0\nc,yes\na,1\n", "");
    refused(
        &c,
        &data,
        &["feedback.csv: line 4: column `label` is \"yes\"; expected 0 or 1"],
    );

    // A feature column the tool reads as something else, or writes beside
    // the features, is refused at its line of the config.
    for name in ["weight", "key", "blind", "valid"] {
        let c = small_study(&dir.0, states, fb, "");
        let text = fs::read_to_string(&c).unwrap().replace(
            "features = [\"x\", \"y\", \"speed\"]",
            &format!("features = [\"x\", \"{name}\"]"),
        );
        fs::write(&c, text).unwrap();
        refused(
            &c,
            &data,
            &["study.toml:", &format!("`{name}` cannot be a feature")],
        );
    }

    // So is a key named like a column predict writes beside it.
    let c = small_study(&dir.0, states, fb, "\n[input.columns]\nkey = \"row\"\n");
    refused(
        &c,
        &data,
        &[
            "study.toml:",
            "the key cannot be named `row`: `predict` writes a column `row`",
        ],
    );

    // Labels all of one kind run, with a warning, and a model that asks
    // nowhere has a query rate of 0 (not -0, which prints as "-0.000").
    let c = small_study(&dir.0, states, "key,label\na,0\nb,0\nc,0\na,0\n", "");
    let out = blindspots(&c, &data, &["-q", "run"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("feedback.csv: every label is 0, so the model learns no blind spot anywhere"),
        "{err}"
    );
    let e = read(&data, &byo_tables::EVALUATION, "method=ds");
    assert!(
        e.f64("query_rate").iter().all(|q| q.to_bits() == 0),
        "{:?}",
        e.f64("query_rate")
    );
    let _ = fs::remove_dir_all(&data);

    // Keys are the text in the files: `007` and `7` are two states, and
    // `007` is not the key `7`.
    let padded = "key,x,y,speed\n007,0,0,0\n7,1,0,0\n010,2,0,1\n";
    let c = small_study(&dir.0, padded, "key,label\n007,1\n7,0\n010,1\n007,1\n", "");
    run_ok(&c, &data, &[]);
    let states_table = data.join("states/part-0.parquet");
    let s = table::read_user_table(&states_table, &fs::read(&states_table).unwrap(), &[]).unwrap();
    let keys = |v: &[&str]| table::UserColumn::Str(v.iter().map(|k| Some(k.to_string())).collect());
    assert_eq!(s.column("key"), Some(&keys(&["007", "7", "010"])));
    let _ = fs::remove_dir_all(&data);
    let c = small_study(&dir.0, padded, "key,label\n007,1\n10,0\n010,1\n007,1\n", "");
    refused(
        &c,
        &data,
        &["feedback.csv: line 3: column `key` is \"10\", which is no state's key"],
    );
    // Where the states' keys are integers (Parquet, as Polars writes a CSV
    // it read), a feedback key is found by its value: `0240` is 240.
    let int_states = dir.0.join("int-states.parquet");
    let spec = table::dynamic_spec(
        "st",
        &["key", "x", "y", "worker"].map(|n| (n.to_string(), table::DType::I64, false)),
    );
    let frame = table::Frame::new(
        spec,
        vec![
            ("key", table::Column::I64(vec![240, 7, 10])),
            ("x", table::Column::I64(vec![0, 1, 2])),
            ("y", table::Column::I64(vec![0, 0, 0])),
            ("worker", table::Column::I64(vec![0, 0, 1])),
        ],
    )
    .unwrap();
    fs::write(&int_states, table::encode(&frame)).unwrap();
    // (And a feature may be named like crowd-kit's observer column: the
    // states file has no observers.)
    let c = small_study(&dir.0, states, "key,label\n0240,1\n7,0\n010,1\n240,1\n", "");
    let text = fs::read_to_string(&c)
        .unwrap()
        .replace("states = \"states.csv\"", "states = \"int-states.parquet\"")
        .replace(
            "features = [\"x\", \"y\", \"speed\"]",
            "features = [\"x\", \"y\", \"worker\"]",
        );
    fs::write(&c, text).unwrap();
    run_ok(&c, &data, &[]);
    let labels = read(&data, labels_spec(), "method=ds");
    let mut seen: Vec<i32> = labels.i32("sim_state_id").to_vec();
    seen.sort();
    seen.dedup();
    assert_eq!(seen, [0, 1, 2]);
    // predict keeps the integer key an integer, so its output joins back
    // onto the states file (a text key would not join an integer one).
    let out = dir.0.join("int-predictions.parquet");
    let p = predict_run_at("4", &c, &data, &int_states, &out, &[]);
    assert!(p.status.success(), "{}", String::from_utf8_lossy(&p.stderr));
    let t = table::read_user_table(&out, &fs::read(&out).unwrap(), &[]).unwrap();
    assert_eq!(
        t.column("key"),
        Some(&table::UserColumn::Int(vec![Some(240), Some(7), Some(10)]))
    );
    let _ = fs::remove_dir_all(&data);

    // States keyed `id` and a crowd-kit file keyed `task`: `key` names the
    // states' column and the feedback file's, unless `feedback_key` names
    // the feedback file's.
    let id_states = states.replacen("key", "id", 1);
    let ck = "task,worker,label\na,ann,1\nb,ann,0\nc,bob,1\na,bob,0\n";
    let c = small_study(&dir.0, &id_states, ck, "\n[input.columns]\nkey = \"id\"\n");
    refused(
        &c,
        &data,
        &[
            "feedback.csv: no key column (`id` (input.columns.key), or input.columns.feedback_key) and no feature column `x`",
            "its columns are task, worker, label (if `task` is the key, set input.columns.feedback_key = \"task\")",
        ],
    );
    // Without the configured key column, labels name their states by their
    // features, as without the default names.
    let by_features = "x,y,speed,label\n0,0,0,1\n1,0,0,0\n2,0,1,1\n0,0,0,0\n";
    let c = small_study(
        &dir.0,
        &id_states,
        by_features,
        "\n[input.columns]\nkey = \"id\"\n",
    );
    run_ok(&c, &data, &[]);
    let matched = read(&data, labels_spec(), "method=ds");
    let _ = fs::remove_dir_all(&data);
    let c = small_study(&dir.0, states, "key,label\na,1\nb,0\nc,1\na,0\n", "");
    run_ok(&c, &data, &[]);
    assert_eq!(read(&data, labels_spec(), "method=ds"), matched);
    let _ = fs::remove_dir_all(&data);
    // A feature named `time` (or `episode`, `observer`, ...), in labels
    // matched by their features, is the state's, not the label's time: the
    // labels keep file order (sorted by it, the first two would differ).
    let timed = "key,x,y,time\na,0,0,2\nb,1,0,1\nc,2,0,0\n";
    let features = |c: &Path| {
        let text = fs::read_to_string(c).unwrap().replace(
            "features = [\"x\", \"y\", \"speed\"]",
            "features = [\"x\", \"y\", \"time\"]",
        );
        fs::write(c, text).unwrap();
    };
    let c = small_study(
        &dir.0,
        timed,
        "x,y,time,label\n0,0,2,1\n1,0,1,0\n2,0,0,1\n0,0,2,0\n",
        "",
    );
    features(&c);
    run_ok(&c, &data, &[]);
    let by_features = read(&data, labels_spec(), "method=ds");
    let _ = fs::remove_dir_all(&data);
    let c = small_study(&dir.0, timed, "key,label\na,1\nb,0\nc,1\na,0\n", "");
    features(&c);
    run_ok(&c, &data, &[]);
    assert_eq!(read(&data, labels_spec(), "method=ds"), by_features);
    let _ = fs::remove_dir_all(&data);
    // A feature named `label` is not the labels' column either, and the
    // error says so.
    let c = small_study(
        &dir.0,
        "key,x,y,label\na,0,0,2\nb,1,0,1\n",
        "x,y,label\n0,0,2\n1,0,1\n",
        "",
    );
    let text = fs::read_to_string(&c).unwrap().replace(
        "features = [\"x\", \"y\", \"speed\"]",
        "features = [\"x\", \"y\", \"label\"]",
    );
    fs::write(&c, text).unwrap();
    refused(
        &c,
        &data,
        &[
            "feedback.csv: no label column: `label` is a feature (input.features), so it is not taken for the labels; name their column in input.columns.label",
        ],
    );
    let extra = "\n[input.columns]\nkey = \"id\"\nfeedback_key = \"task\"\n";
    let c = small_study(&dir.0, &id_states, ck, extra);
    run_ok(&c, &data, &[]);
    let keyed = read(&data, labels_spec(), "method=ds");
    let _ = fs::remove_dir_all(&data);
    let c = small_study(
        &dir.0,
        states,
        "key,observer,label\na,ann,1\nb,ann,0\nc,bob,1\na,bob,0\n",
        "",
    );
    run_ok(&c, &data, &[]);
    assert_eq!(read(&data, labels_spec(), "method=ds"), keyed);
    let _ = fs::remove_dir_all(&data);
    let c = small_study(
        &dir.0,
        states,
        ck,
        "\n[input.columns]\nfeedback_key = \"worker\"\n",
    );
    refused(
        &c,
        &data,
        &["feedback.csv: line 2: column `worker` is \"ann\", which is no state's key"],
    );

    // And the good small study runs, with observers and without truth.
    let c = small_study(&dir.0, states, fb, "");
    run_ok(&c, &data, &[]);
    let obs = read(&data, &byo_tables::OBSERVERS, "");
    assert_eq!(obs.str("name"), ["ann", "bob"]);
    assert_eq!(obs.i64("n_labels"), [2, 2]);
    let e = read(&data, &byo_tables::EVALUATION, "method=ds");
    assert!(e.opt_f64("f1").iter().all(Option::is_none), "no truth, no F1");
    let labels = read(&data, labels_spec(), "method=ds");
    // The folder is the feedback study's: the paper's study refuses to run
    // or collect garbage in it, and the feedback study refuses a folder of
    // the paper's (records of stages it does not have, from before the
    // marker).
    let paper = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/small.toml");
    let states_csv = dir.0.join("states.csv").display().to_string();
    let out_file = dir.0.join("p.parquet").display().to_string();
    let predict = [
        "predict",
        "--model",
        "domain=catcher/oracle=strict/type=R-AM/method=ds",
        "--run",
        "0",
        "--budget",
        "2",
        "--states",
        &states_csv,
        "--out",
        &out_file,
    ];
    let other = dir.0.join("other").display().to_string();
    for cmd in [
        &["run"][..],
        &["gc"],
        &["status"],
        &["run", "--dry-run"],
        &["tables"],
        &["snakefile"],
        &predict,
        &["compare", &other],
    ] {
        let out = blindspots(&paper, &data, cmd);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{cmd:?}: {err}");
        assert!(
            err.contains("holds the tables of a feedback study"),
            "{cmd:?}: {err}"
        );
    }
    let legacy = dir.0.join("legacy");
    fs::create_dir_all(legacy.join("_manifest/train")).unwrap();
    let out = blindspots(&c, &legacy, &["run"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("holds records of stage `train`"), "{err}");
    assert!(!legacy.join("states").exists());

    // Budget 4 holds all four labels, on states a, b and c: one DS row each.
    let rows: Vec<i32> = (0..labels.len())
        .filter(|&i| labels.i32("budget")[i] == 4 && labels.i32("run")[i] == 0)
        .map(|i| labels.i32("sim_state_id")[i])
        .collect();
    assert_eq!(rows, [0, 1, 2]);
}

#[test]
fn a_command_of_the_other_kind_of_study_is_named_as_such() {
    let dir = scratch("elsewhere");
    let data = dir.0.join("data");
    let config = example().join("study.toml");
    let out = blindspots(&config, &data, &["compare", "other"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("`compare` is a command of the paper's study"),
        "{err}"
    );
    let paper = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("pipeline.toml");
    let out = blindspots(&paper, &data, &["ingest"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("`ingest` is a command of a feedback study"), "{err}");
    // Each kind's --help names the other kind's commands, and where they are.
    let out = blindspots(&paper, &data, &["--help"]);
    let help = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success());
    assert!(
        help.contains("`ingest` is a command of a feedback study"),
        "{help}"
    );
    let out = blindspots(&config, &data, &["--help"]);
    let help = String::from_utf8_lossy(&out.stdout);
    assert!(
        help.contains("`train`, `visits`") && help.contains("are commands of the paper's study"),
        "{help}"
    );
    assert!(!data.exists(), "nothing is written");
}

#[test]
fn tables_lists_a_feedback_studys_own_columns() {
    // The tables shared with the paper's study have no simulator state
    // components here, and `states` has the config's features.
    let dir = scratch("tables-columns");
    let out = blindspots(
        &example().join("study.toml"),
        &dir.0.join("data"),
        &["tables", "--json"],
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let columns = |table: &str| -> Vec<String> {
        let t = v
            .as_array()
            .unwrap()
            .iter()
            .find(|t| t["table"] == table)
            .unwrap();
        t["columns"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c["name"].as_str().unwrap().to_string())
            .collect()
    };
    let labels = columns("labels");
    assert!(labels.iter().all(|c| !c.starts_with('<')), "{labels:?}");
    assert!(labels.contains(&"sim_state_id".to_string()), "{labels:?}");
    let states = columns("states");
    assert_eq!(&states[2..5], ["x", "y", "speed"], "{states:?}");
}

/// Observers with a single label each (a crowd of one-off workers) tell
/// Dawid-Skene nothing: the run warns, and `aggregate.min_observer_labels`
/// pools them into one observer, which here is exactly the observer they
/// were split from.
#[test]
fn one_off_observers_are_warned_of_and_pooled_on_request() {
    let dir = scratch("one-off");
    for f in ["states.csv", "study.toml"] {
        fs::copy(example().join(f), dir.0.join(f)).unwrap();
    }
    let config = dir.0.join("study.toml");
    // The example's feedback, and the same with each of guesser's labels
    // from an observer of its own.
    let text = fs::read_to_string(example().join("feedback.csv")).unwrap();
    let mut n = 0;
    let split: Vec<String> = text
        .lines()
        .map(|l| {
            if l.ends_with(",guesser,1") || l.ends_with(",guesser,0") {
                n += 1;
                l.replace(",guesser,", &format!(",guesser-{n},"))
            } else {
                l.to_string()
            }
        })
        .collect();
    assert!(n > 500, "{n}");
    let run = |feedback: &str, data: &str, set: &[&str]| {
        fs::write(dir.0.join("feedback.csv"), feedback).unwrap();
        let data = dir.0.join(data);
        let mut args = vec!["-q"];
        for s in set {
            args.extend(["--set", s]);
        }
        args.extend(["run", "--stage", "aggregate"]);
        let out = blindspots(&config, &data, &args);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        (data, String::from_utf8_lossy(&out.stderr).to_string())
    };
    let (whole, said) = run(&text, "whole", &[]);
    assert!(!said.contains("min_observer_labels"), "{said}");
    let (lonely, said) = run(&(split.join("\n") + "\n"), "lonely", &[]);
    assert!(
        said.contains("of the labels come from observers with no other label there")
            && said.contains("set aggregate.min_observer_labels"),
        "{said}"
    );
    let (pooled, said) = run(
        &(split.join("\n") + "\n"),
        "pooled",
        &["aggregate.min_observer_labels=2"],
    );
    assert!(!said.contains("min_observer_labels"), "{said}");
    let labels = |data: &Path| read(data, labels_spec(), "method=ds");
    let (a, b, c) = (labels(&whole), labels(&lonely), labels(&pooled));
    assert_eq!(a.i32("label"), c.i32("label"));
    for (x, y) in a.f64("p_blind").iter().zip(c.f64("p_blind")) {
        assert!((x - y).abs() < 1e-9, "{x} against {y}");
    }
    // Unpooled, the one-off labels carry nothing, and DS labels differ.
    assert_ne!(a.f64("p_blind"), b.f64("p_blind"));
    // Every one-off observer has the pooled confusion: guesser's.
    let params = |data: &Path| read(data, &tables::DS_PARAMS, "method=ds");
    let (p, q) = (params(&whole), params(&pooled));
    let guesser: Vec<f64> = (0..p.len())
        .filter(|&i| p.str("observer")[i] == "guesser")
        .map(|i| p.f64("pi_1_1")[i])
        .collect();
    let one_off: Vec<f64> = (0..q.len())
        .filter(|&i| q.str("observer")[i] == "guesser-1")
        .map(|i| q.f64("pi_1_1")[i])
        .collect();
    assert_eq!(guesser.len(), one_off.len());
    for (x, y) in guesser.iter().zip(&one_off) {
        assert!((x - y).abs() < 1e-9, "{x} against {y}");
    }
}
