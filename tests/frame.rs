//! The stage frame's guarantees, exercised with test-only stages.
//!
//! Three stages (`gen` per group, `square` per group, `sum` over all groups)
//! stand in for the study so that the manifest's promises can be checked
//! without the cost of real stages: freshness by content not time, exact
//! reruns after a setting change, early cutoff, atomic outputs under SIGKILL,
//! damaged files and records, concurrent runs, and thread-count determinism.
//! Child processes re-run this test binary in "child mode" (the ignored test
//! `child_entry`) so that real processes can be killed and raced.

use std::collections::BTreeMap;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, SystemTime};

use blindspots::cli;
use blindspots::manifest::{self, Loaded};
use blindspots::pipeline::{
    Ctx, Outputs, Partition, Pipeline, PipelineConfig, Read, Selection, Session, Stage,
};
use blindspots::table::{self, Column, DType, Frame, TableSpec, col};
use blindspots::ui::Ui;
use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct TestConfig {
    seed: u64,
    /// Test knob: each stage sleeps this long (not part of any stage's settings).
    #[serde(default)]
    delay_ms: u64,
    /// Test knob: where stages append "stage partition" when they run.
    #[serde(default)]
    log: Option<PathBuf>,
    /// Test knob: `square` panics on this group.
    #[serde(default)]
    panic_group: Option<String>,
    /// Test knob: `gen` fails (an error, not a panic) on this group.
    #[serde(default)]
    fail_group: Option<String>,
    generate: GenConfig,
    sum: SumConfig,
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct GenConfig {
    groups: Vec<String>,
    n: u64,
    /// Values are clamped at `cap`; a cap above every value changes nothing.
    cap: f64,
    offset: BTreeMap<String, f64>,
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct SumConfig {
    factor: f64,
}

impl PipelineConfig for TestConfig {
    fn seed(&self) -> u64 {
        self.seed
    }
}

static VALUES: TableSpec = TableSpec {
    name: "values",
    doc: "Random values per group.",
    columns: &[col("i", DType::I64, "index"), col("v", DType::F64, "value")],
};
static SQUARES: TableSpec = TableSpec {
    name: "squares",
    doc: "Squares of the values.",
    columns: &[
        col("i", DType::I64, "index"),
        col("v2", DType::F64, "value squared"),
    ],
};
static TOTALS: TableSpec = TableSpec {
    name: "totals",
    doc: "Sum of squares per group, times a factor.",
    columns: &[
        col("group", DType::Str, "group"),
        col("total", DType::F64, "total"),
    ],
};

fn note(ctx_cfg: &TestConfig, stage: &str, part: &Partition) {
    if ctx_cfg.delay_ms > 0 {
        std::thread::sleep(Duration::from_millis(ctx_cfg.delay_ms));
    }
    log_line(ctx_cfg, &format!("{stage} {part}"));
}

/// Appends `line` to the config's log, if it names one.
fn log_line(ctx_cfg: &TestConfig, line: &str) {
    if let Some(log) = &ctx_cfg.log {
        let mut f = fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(log)
            .unwrap();
        // One write per line: O_APPEND keeps concurrent writers' lines whole.
        f.write_all(format!("{line}\n").as_bytes()).unwrap();
    }
}

struct Gen;
impl Stage<TestConfig> for Gen {
    fn name(&self) -> &'static str {
        "gen"
    }
    fn about(&self) -> &'static str {
        "Draw random values"
    }
    fn version(&self) -> u32 {
        std::env::var("GEN_VERSION")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(1)
    }
    fn partition_keys(&self) -> &'static [&'static str] {
        &["group"]
    }
    fn reads(&self) -> Vec<Read<TestConfig>> {
        vec![]
    }
    fn writes(&self) -> Vec<&'static TableSpec> {
        vec![&VALUES]
    }
    fn partitions(&self, cfg: &TestConfig) -> Vec<Partition> {
        cfg.generate
            .groups
            .iter()
            .map(|g| Partition::new(&[("group", g)]))
            .collect()
    }
    /// A thousand bytes per value, as a stage's estimate.
    fn memory(&self, cfg: &TestConfig, _: &Partition) -> u64 {
        cfg.generate.n * 1000
    }
    fn settings(&self, cfg: &TestConfig, part: &Partition) -> serde_json::Value {
        let g = part.get("group");
        serde_json::json!({"n": cfg.generate.n, "cap": cfg.generate.cap, "offset": cfg.generate.offset.get(g).copied().unwrap_or(0.0)})
    }
    fn done(&self, cfg: &TestConfig) {
        log_line(cfg, "gen: done");
    }
    fn run(&self, ctx: &Ctx<'_, TestConfig>) -> anyhow::Result<Outputs> {
        note(ctx.cfg, "gen", ctx.partition);
        if ctx.cfg.fail_group.as_deref() == Some(ctx.partition.get("group")) {
            anyhow::bail!("planted failure in gen");
        }
        let offset = ctx
            .cfg
            .generate
            .offset
            .get(ctx.partition.get("group"))
            .copied()
            .unwrap_or(0.0);
        let seed = ctx.seed();
        // Parallel draws, each from its own seed: the order threads take the
        // cells in must not matter.
        let v: Vec<f64> = (0..ctx.cfg.generate.n)
            .into_par_iter()
            .map(|i| (seed.with_u64(i).rng().random::<f64>() + offset).min(ctx.cfg.generate.cap))
            .collect();
        let i = (0..v.len() as i64).collect();
        Ok(vec![Frame::new(
            &VALUES,
            vec![("i", Column::I64(i)), ("v", Column::F64(v))],
        )?]
        .into())
    }
}

struct Square;
impl Stage<TestConfig> for Square {
    fn name(&self) -> &'static str {
        "square"
    }
    fn about(&self) -> &'static str {
        "Square the values"
    }
    fn version(&self) -> u32 {
        1
    }
    fn partition_keys(&self) -> &'static [&'static str] {
        &["group"]
    }
    fn reads(&self) -> Vec<Read<TestConfig>> {
        vec![Read::same(&VALUES)]
    }
    fn writes(&self) -> Vec<&'static TableSpec> {
        vec![&SQUARES]
    }
    fn partitions(&self, cfg: &TestConfig) -> Vec<Partition> {
        Gen.partitions(cfg)
    }
    fn settings(&self, _: &TestConfig, _: &Partition) -> serde_json::Value {
        serde_json::json!({})
    }
    fn done(&self, cfg: &TestConfig) {
        log_line(cfg, "square: done");
    }
    fn run(&self, ctx: &Ctx<'_, TestConfig>) -> anyhow::Result<Outputs> {
        note(ctx.cfg, "square", ctx.partition);
        if ctx.cfg.panic_group.as_deref() == Some(ctx.partition.get("group")) {
            panic!("planted panic in square");
        }
        let f = ctx.read(&VALUES, ctx.partition)?;
        let v2 = f.f64("v").par_iter().map(|v| v * v).collect();
        Ok(vec![Frame::new(
            &SQUARES,
            vec![("i", Column::I64(f.i64("i").to_vec())), ("v2", Column::F64(v2))],
        )?]
        .into())
    }
}

struct Sum;
impl Stage<TestConfig> for Sum {
    fn name(&self) -> &'static str {
        "sum"
    }
    fn about(&self) -> &'static str {
        "Sum the squares"
    }
    fn version(&self) -> u32 {
        1
    }
    fn partition_keys(&self) -> &'static [&'static str] {
        &[]
    }
    fn reads(&self) -> Vec<Read<TestConfig>> {
        // Every group's squares.
        vec![Read::with(&SQUARES, |cfg, _| Gen.partitions(cfg))]
    }
    fn writes(&self) -> Vec<&'static TableSpec> {
        vec![&TOTALS]
    }
    fn partitions(&self, _: &TestConfig) -> Vec<Partition> {
        vec![Partition::root()]
    }
    fn settings(&self, cfg: &TestConfig, _: &Partition) -> serde_json::Value {
        serde_json::json!({"factor": cfg.sum.factor})
    }
    fn done(&self, cfg: &TestConfig) {
        log_line(cfg, "sum: done");
    }
    fn run(&self, ctx: &Ctx<'_, TestConfig>) -> anyhow::Result<Outputs> {
        note(ctx.cfg, "sum", ctx.partition);
        let mut groups = Vec::new();
        let mut totals = Vec::new();
        for p in Gen.partitions(ctx.cfg) {
            let f = ctx.read(&SQUARES, &p)?;
            groups.push(p.get("group").to_string());
            totals.push(f.f64("v2").iter().sum::<f64>() * ctx.cfg.sum.factor);
        }
        // Beside the table, one text file per group (as `report` writes
        // files): a group dropped from the config drops its file.
        let files = groups
            .iter()
            .zip(&totals)
            .map(|(g, t)| (format!("total-{g}.txt"), format!("{t}\n").into_bytes()))
            .collect();
        Ok(Outputs {
            frames: vec![
                Frame::new(
                    &TOTALS,
                    vec![("group", Column::Str(groups)), ("total", Column::F64(totals))],
                )?
                .into(),
            ],
            files,
        })
    }
}

fn test_pipeline() -> Pipeline<TestConfig> {
    Pipeline::new("blindspots", vec![Box::new(Gen), Box::new(Square), Box::new(Sum)]).unwrap()
}

const CONFIG: &str = r#"# a test study
seed = 42

[generate]
groups = ["a", "b"]
n = 2000
cap = 1000.0
offset = { a = 1.0, b = 2.0 }

[sum]
factor = 1.0
"#;

/// A scratch study: a folder with a config file and a data folder.
struct Study {
    dir: PathBuf,
}

impl Study {
    fn new(name: &str) -> Study {
        let dir = std::env::temp_dir().join(format!("blindspots-frame-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        let s = Study { dir };
        s.write_config(CONFIG);
        s
    }
    fn config_path(&self) -> PathBuf {
        self.dir.join("pipeline.toml")
    }
    fn data(&self) -> PathBuf {
        self.dir.join("data")
    }
    fn log(&self) -> PathBuf {
        self.dir.join("runs.log")
    }
    fn write_config(&self, text: &str) {
        fs::write(self.config_path(), text).unwrap();
    }
    fn config(&self) -> TestConfig {
        blindspots::config::load(&self.config_path()).unwrap()
    }
    /// Runs the selection in-process and returns the partitions that ran.
    fn run_with(&self, sel: &Selection) -> Vec<String> {
        let p = test_pipeline();
        let cfg = self.config();
        let ui = Ui::silent();
        let s = Session {
            pipeline: &p,
            cfg: &cfg,
            data: self.data(),
            ui: &ui,
            lock_timeout: blindspots::pipeline::LOCK_TIMEOUT,
        };
        s.run(sel)
            .unwrap()
            .ran
            .into_iter()
            .map(|(st, pa)| format!("{st} {pa}"))
            .collect()
    }
    fn run(&self) -> Vec<String> {
        self.run_with(&Selection::default())
    }
    fn status(&self) -> Vec<blindspots::pipeline::Status> {
        let p = test_pipeline();
        let cfg = self.config();
        let ui = Ui::silent();
        Session {
            pipeline: &p,
            cfg: &cfg,
            data: self.data(),
            ui: &ui,
            lock_timeout: blindspots::pipeline::LOCK_TIMEOUT,
        }
        .status()
    }
    fn stale(&self) -> Vec<String> {
        self.status()
            .into_iter()
            .filter(|s| !s.fresh)
            .map(|s| format!("{} {} {}", s.stage, s.partition, s.why()))
            .collect()
    }
    fn file(&self, table: &str, part: &str) -> PathBuf {
        let mut p = self.data().join(table);
        if !part.is_empty() {
            p = p.join(part);
        }
        p.join("part-0.parquet")
    }
    /// Every Parquet file under data/, relative path -> bytes.
    fn snapshot(&self) -> BTreeMap<String, Vec<u8>> {
        let mut out = BTreeMap::new();
        let mut stack = vec![self.data()];
        while let Some(d) = stack.pop() {
            for e in fs::read_dir(&d).unwrap().flatten() {
                let p = e.path();
                if p.is_dir() {
                    stack.push(p);
                } else if p.extension().is_some_and(|x| x == "parquet") {
                    out.insert(
                        p.strip_prefix(self.data()).unwrap().display().to_string(),
                        fs::read(&p).unwrap(),
                    );
                }
            }
        }
        out
    }
    /// Spawns this test binary in child mode running `args` on this study.
    fn child(&self, args: &[&str], envs: &[(&str, &str)]) -> Command {
        let mut c = Command::new(std::env::current_exe().unwrap());
        c.args([
            "child_entry",
            "--exact",
            "--ignored",
            "--nocapture",
            "--test-threads=1",
        ])
        .env("BLINDSPOTS_FRAME_CHILD", args.join("\u{1f}"))
        .current_dir(&self.dir)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
        for (k, v) in envs {
            c.env(k, v);
        }
        c
    }
}

impl Drop for Study {
    fn drop(&mut self) {
        let _ = fs::remove_dir_all(&self.dir);
    }
}

/// Child mode: runs the CLI on the test pipeline and exits with its code.
#[test]
#[ignore = "entry point for child processes spawned by the other tests"]
fn child_entry() {
    let Ok(args) = std::env::var("BLINDSPOTS_FRAME_CHILD") else {
        return;
    };
    let mut argv = vec!["blindspots".to_string()];
    argv.extend(args.split('\u{1f}').map(str::to_string));
    let code = cli::main_with(
        &test_pipeline(),
        "test study",
        &cli::Extras::default(),
        argv.into_iter().map(Into::into),
    );
    if std::env::var_os("BLINDSPOTS_COUNT_HASHES").is_some() {
        eprintln!("files hashed: {}", manifest::files_hashed());
    }
    std::process::exit(i32::from(code.code()));
}

const ALL: [&str; 5] = [
    "gen group=a",
    "gen group=b",
    "square group=a",
    "square group=b",
    "sum (all)",
];

#[test]
fn a_second_run_does_nothing() {
    let s = Study::new("noop");
    assert_eq!(s.run(), ALL);
    assert!(s.stale().is_empty(), "{:?}", s.stale());
    assert!(s.run().is_empty());
}

#[test]
fn a_no_op_run_hashes_nothing() {
    // Run in a child process so no other test touches the hash counter.
    let s = Study::new("nohash");
    assert_eq!(s.run(), ALL);
    let out = s
        .child(&["-v", "run"], &[("BLINDSPOTS_COUNT_HASHES", "1")])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("0 partitions ran, 5 fresh"), "{err}");
    assert!(err.contains("files hashed: 0"), "{err}");
}

#[test]
fn comments_key_order_and_unrelated_keys_rerun_nothing() {
    let s = Study::new("comments");
    s.run();
    let edited = CONFIG
        .replace("# a test study", "# a test study, now with a longer comment")
        .replace("n = 2000\ncap = 1000.0", "cap = 1000.0 # same\nn = 2000")
        .replace("seed = 42", "seed = 42\ndelay_ms = 1");
    s.write_config(&edited);
    assert!(s.stale().is_empty(), "{:?}", s.stale());
    assert!(s.run().is_empty());
    // Another stage's section: only that stage reruns.
    s.write_config(&edited.replace("factor = 1.0", "factor = 2.0"));
    assert_eq!(s.stale(), vec!["sum  settings changed: factor: 1.0 → 2.0"]);
    assert_eq!(s.run(), vec!["sum (all)"]);
}

#[test]
fn touch_reruns_nothing_but_an_edit_with_old_mtime_does() {
    let s = Study::new("touch");
    s.run();
    let f = s.file("values", "group=a");
    let later = SystemTime::now() + Duration::from_secs(3600);
    fs::File::options()
        .write(true)
        .open(&f)
        .unwrap()
        .set_modified(later)
        .unwrap();
    assert!(s.stale().is_empty(), "{:?}", s.stale());
    assert!(s.run().is_empty());

    // Edit a byte, keep the size, restore the old mtime.
    let old_mtime = fs::metadata(&f).unwrap().modified().unwrap();
    let mut bytes = fs::read(&f).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x5a;
    fs::write(&f, &bytes).unwrap();
    fs::File::options()
        .write(true)
        .open(&f)
        .unwrap()
        .set_modified(old_mtime)
        .unwrap();
    assert_eq!(fs::metadata(&f).unwrap().modified().unwrap(), old_mtime);
    let stale = s.stale();
    assert!(
        stale[0].starts_with("gen group=a output values/group=a/part-0.parquet altered"),
        "{stale:?}"
    );
    // The rerun restores the same bytes, so nothing downstream reruns.
    assert_eq!(s.run(), vec!["gen group=a"]);
}

#[test]
fn one_setting_reruns_exactly_its_partitions_and_downstream() {
    let s = Study::new("setting");
    s.run();
    s.write_config(&CONFIG.replace("a = 1.0", "a = 1.5"));
    let stale = s.stale();
    assert_eq!(stale.len(), 3, "{stale:?}");
    assert!(
        stale[0].starts_with("gen group=a settings changed: offset"),
        "{stale:?}"
    );
    assert!(
        stale[1].contains("square group=a upstream gen group=a is stale"),
        "{stale:?}"
    );
    assert_eq!(s.run(), vec!["gen group=a", "square group=a", "sum (all)"]);
}

#[test]
fn identical_outputs_stop_the_cascade() {
    let s = Study::new("cutoff");
    s.run();
    let before = s.snapshot();
    // Every value is far below either cap, so gen writes the same bytes.
    s.write_config(&CONFIG.replace("cap = 1000.0", "cap = 2000.0"));
    assert_eq!(s.run(), vec!["gen group=a", "gen group=b"]);
    assert_eq!(s.snapshot(), before);
    assert!(s.stale().is_empty());
}

#[test]
fn a_logic_version_bump_reruns_the_stage() {
    let s = Study::new("version");
    s.run();
    let out = s.child(&["run"], &[("GEN_VERSION", "2")]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("2 partitions ran, 3 fresh"), "{err}");
}

#[test]
fn a_damaged_record_is_stale_and_rerun_not_a_crash() {
    let s = Study::new("record");
    s.run();
    let rec = manifest::record_path(&s.data(), "square", "group=b");
    fs::write(&rec, "{ not json").unwrap();
    let stale = s.stale();
    assert_eq!(stale.len(), 2, "{stale:?}");
    assert!(stale[0].contains("manifest record damaged"), "{stale:?}");
    assert!(
        stale[1].starts_with("sum  upstream square group=b is stale"),
        "{stale:?}"
    );
    assert_eq!(s.run(), vec!["square group=b"]);
    fs::write(&rec, "").unwrap();
    assert_eq!(s.run(), vec!["square group=b"]);
}

#[test]
fn a_corrupt_or_foreign_input_is_named_in_the_error() {
    let s = Study::new("corrupt");
    s.run();
    let f = s.file("values", "group=a");
    let bytes = fs::read(&f).unwrap();
    fs::write(&f, &bytes[..bytes.len() / 3]).unwrap();
    // gen's record made to vouch for the damaged file (as for damage the
    // manifest cannot see), so `square` runs and reads it: a clear error,
    // exit 2.
    let Loaded::Found(honest) = manifest::load(&s.data(), "gen", "group=a") else {
        panic!("gen's record");
    };
    let vouch = |f: &Path| {
        let mut record = honest.clone();
        let (hash, stat) = manifest::hash_file(f).unwrap();
        for e in record.outputs.iter_mut().filter(|e| f.ends_with(&e.path)) {
            e.hash = hash.clone();
            e.stat = stat;
        }
        manifest::store(&s.data(), &record).unwrap();
    };
    vouch(&f);
    let out = s
        .child(&["square", "--force", "-p", "group=a"], &[])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("values/group=a/part-0.parquet") && err.contains("not a readable Parquet"),
        "{err}"
    );
    // A table with the wrong schema: the error names the column.
    let other = Frame::new(
        &SQUARES,
        vec![("i", Column::I64(vec![1])), ("v2", Column::F64(vec![1.0]))],
    )
    .unwrap();
    table::write_atomic(&f, &table::encode(&other)).unwrap();
    vouch(&f);
    let out = s
        .child(&["square", "--force", "-p", "group=a"], &[])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("column `v` is missing"), "{err}");
    manifest::store(&s.data(), &honest).unwrap();
    // A full run repairs it: gen sees its output altered and reruns; its
    // bytes come out as before, so square stays fresh.
    assert_eq!(s.run(), vec!["gen group=a"]);
    assert!(s.stale().is_empty());
}

#[test]
fn bad_config_and_bad_arguments_exit_2_with_the_position() {
    let s = Study::new("badcfg");
    s.write_config(&CONFIG.replace("n = 2000", "n = 2000\nnn = 3"));
    let out = s.child(&["status"], &[]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("pipeline.toml:7:1") && err.contains("unknown field `nn`"),
        "{err}"
    );
    s.write_config(CONFIG);
    let out = s
        .child(&["run", "--stage", "gen", "-p", "group=z"], &[])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("`group` takes: a, b"), "{err}");
    assert!(
        !s.data().join("values").exists(),
        "nothing written on a rejected run"
    );
    // A misspelt stage gets a suggestion.
    let out = s.child(&["run", "--stage", "squar"], &[]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("no stage named `squar`; stages are: gen, square, sum; did you mean `square`?"),
        "{err}"
    );
    // One key's values are alternatives; one that matches nothing is
    // still named.
    let out = s
        .child(&["run", "--stage", "gen", "-p", "group=a", "-p", "group=z"], &[])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("--partition group=z: no partition matches"), "{err}");
    let out = s
        .child(
            &["-v", "run", "--stage", "gen", "-p", "group=a", "-p", "group=b"],
            &[],
        )
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(err.contains("gen: 2 of 2 partitions ran"), "{err}");

    // A run filtered to group a after a change to both groups brings a up
    // to date, but not `sum`, which would add a's new squares to b's old
    // ones: it is skipped, and said so.
    s.run();
    s.write_config(&CONFIG.replace("n = 2000", "n = 2001"));
    let out = s.child(&["run", "-p", "group=a"], &[]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(
        err.contains("skipped 1 partition that read stale partitions -p leaves out: sum (all) (it reads square group=b)"),
        "{err}"
    );
    let stale = s.stale();
    assert!(stale.iter().any(|p| p.starts_with("sum")), "{stale:?}");
    assert!(
        !stale
            .iter()
            .any(|p| p.starts_with("gen group=a") || p.starts_with("square group=a")),
        "{stale:?}"
    );
    assert_eq!(s.run(), vec!["gen group=b", "square group=b", "sum (all)"]);
    // So where a stage selection covers what it reads: square's group b is
    // its own stage's, outside the filter.
    s.write_config(&CONFIG.replace("n = 2000", "n = 2002"));
    let out = s
        .child(
            &["run", "--stage", "square", "--downstream", "-p", "group=a"],
            &[],
        )
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(
        err.contains("skipped 1 partition that read stale partitions -p leaves out: sum (all) (it reads square group=b)"),
        "{err}"
    );
}

#[test]
fn status_exit_code_and_json() {
    let s = Study::new("status");
    // The JSON array as the child printed it (the child's test harness
    // prints its own text around it, "test child_entry ... " on the line
    // where the array opens).
    let status_json = |s: &Study| {
        let out = s
            .child(&["status", "--json"], &[])
            .stdout(Stdio::piped())
            .output()
            .unwrap();
        let text = String::from_utf8(out.stdout).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        let start = lines.iter().position(|l| l.ends_with('[')).expect("a JSON array");
        let end = lines.iter().rposition(|l| *l == "]").expect("a JSON array");
        let body = format!("[\n{}", lines[start + 1..=end].join("\n"));
        let rows: Vec<serde_json::Value> = serde_json::from_str(&body).unwrap();
        (out.status.code(), rows)
    };
    let (code, rows) = status_json(&s);
    assert_eq!(code, Some(1));
    // Every partition, in data-flow order, stale because never run.
    let names: Vec<String> = rows
        .iter()
        .map(|r| {
            format!(
                "{} {}",
                r["stage"].as_str().unwrap(),
                r["partition"].as_str().unwrap()
            )
        })
        .collect();
    assert_eq!(
        names,
        [
            "gen group=a",
            "gen group=b",
            "square group=a",
            "square group=b",
            "sum "
        ]
    );
    for r in &rows {
        assert_eq!(r["fresh"], false, "{r}");
        assert!(
            r["reasons"].as_array().unwrap().iter().any(|x| x == "never run"),
            "{r}"
        );
    }
    // As text: per stage, grouped by reason; -v per partition; -q silent.
    let text = |args: &[&str]| {
        let out = s.child(args, &[]).stdout(Stdio::piped()).output().unwrap();
        (out.status.code(), String::from_utf8(out.stdout).unwrap())
    };
    let (code, out) = text(&["status"]);
    assert_eq!(code, Some(1));
    for line in [
        "stale  gen        2 of 2 partitions",
        "         2 × never run  (e.g. group=a)",
        "stale  sum        1 of 1 partition",
        "5 of 5 partitions stale",
    ] {
        assert!(out.contains(line), "{line:?} not in {out}");
    }
    assert!(!out.contains("group=b"), "{out}");
    let (_, out) = text(&["status", "-v"]);
    assert!(out.contains("stale  gen        group=b  (never run)"), "{out}");
    let (code, out) = text(&["status", "-q"]);
    assert_eq!(code, Some(1));
    assert!(!out.contains("stale"), "{out}");
    s.run();
    let (code, rows) = status_json(&s);
    assert_eq!(code, Some(0));
    assert_eq!(rows.len(), 5);
    for r in &rows {
        assert_eq!(r["fresh"], true, "{r}");
        assert!(r["reasons"].as_array().unwrap().is_empty(), "{r}");
    }
    let (code, out) = text(&["status"]);
    assert_eq!(code, Some(0));
    assert!(out.contains("all 5 partitions are fresh"), "{out}");
    assert!(!out.contains("fresh  gen"), "{out}");
}

#[test]
fn a_stage_runs_what_it_reads_first_or_refuses_with_single() {
    let s = Study::new("upstream");
    let stage = |name: &str| Some(name.to_string());
    let only_a = vec![("group".to_string(), "a".to_string())];
    // --single on a new study: refused, naming the stale inputs, exit 1,
    // nothing run.
    let out = s.child(&["square", "--single"], &[]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("2 partitions the selection reads from are stale")
            && err.contains("gen group=a")
            && err.contains("gen group=b"),
        "{err}"
    );
    assert!(!s.data().join("values").exists(), "{err}");
    // A dry run lists the stage and what it reads, and runs nothing.
    let out = s
        .child(&["square", "--dry-run"], &[])
        .stdout(Stdio::piped())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0));
    for line in [
        "would run  gen        2 of 2 partitions",
        "would run  square     2 of 2 partitions",
        "4 partitions would run",
    ] {
        assert!(text.contains(line), "{line:?} not in {text}");
    }
    assert!(!text.contains("would run  sum"), "{text}");
    assert!(!s.data().join("values").exists(), "{text}");
    // Without it, one stage (filtered) runs the partitions it reads first,
    // and nothing else.
    assert_eq!(
        s.run_with(&Selection {
            stage: stage("square"),
            filters: only_a.clone(),
            ..Default::default()
        }),
        vec!["gen group=a", "square group=a"]
    );
    // sum reads both squares: b's chain runs first; --force reruns only
    // the selected stage.
    assert_eq!(
        s.run_with(&Selection {
            stage: stage("sum"),
            force: true,
            ..Default::default()
        }),
        vec!["gen group=b", "square group=b", "sum (all)"]
    );
    // A changed setting upstream: the stage is not reported fresh.
    s.write_config(&CONFIG.replace("n = 2000", "n = 2500"));
    let out = s.child(&["sum", "--single"], &[]).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert_eq!(
        s.run_with(&Selection {
            stage: stage("sum"),
            ..Default::default()
        }),
        vec![
            "gen group=a",
            "gen group=b",
            "square group=a",
            "square group=b",
            "sum (all)"
        ]
    );
    let out = s.child(&["sum", "--single"], &[]).output().unwrap();
    assert_eq!(out.status.code(), Some(0));
}

#[test]
fn stage_selection_downstream_and_force() {
    let s = Study::new("select");
    let stage = |name: &str| Some(name.to_string());
    assert_eq!(
        s.run_with(&Selection {
            stage: stage("gen"),
            ..Default::default()
        }),
        vec!["gen group=a", "gen group=b"]
    );
    assert_eq!(
        s.run_with(&Selection {
            stage: stage("square"),
            downstream: true,
            ..Default::default()
        }),
        vec!["square group=a", "square group=b", "sum (all)"]
    );
    let only_b = vec![("group".to_string(), "b".to_string())];
    assert_eq!(
        s.run_with(&Selection {
            stage: stage("gen"),
            filters: only_b.clone(),
            force: true,
            ..Default::default()
        }),
        vec!["gen group=b"]
    );
    // A filter leaves partitions without its key (sum's) selected.
    assert_eq!(
        s.run_with(&Selection {
            stage: stage("square"),
            downstream: true,
            filters: only_b,
            force: true,
            ..Default::default()
        }),
        vec!["square group=b", "sum (all)"]
    );
    // A stage that is not in the pipeline is an error naming the stages.
    let p = test_pipeline();
    let cfg = s.config();
    let ui = Ui::silent();
    let session = Session {
        pipeline: &p,
        cfg: &cfg,
        data: s.data(),
        ui: &ui,
        lock_timeout: blindspots::pipeline::LOCK_TIMEOUT,
    };
    let err = session
        .run(&Selection {
            stage: stage("nope"),
            ..Default::default()
        })
        .unwrap_err();
    assert!(err.to_string().contains("stages are: gen, square, sum"), "{err}");
}

#[test]
fn a_stage_is_told_once_when_its_partitions_have_ended_before_the_next_starts() {
    // What a stage keeps between its partitions (aggregate's observation
    // tables) is dropped there, so later stages do not carry it.
    let s = Study::new("done");
    let log = s.log();
    s.write_config(&CONFIG.replace("seed = 42", &format!("seed = 42\nlog = {log:?}")));
    s.run();
    let lines: Vec<String> = fs::read_to_string(&log)
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect();
    let at = |l: &str| {
        lines
            .iter()
            .position(|x| x == l)
            .unwrap_or_else(|| panic!("{l}: {lines:?}"))
    };
    for stage in ["gen", "square", "sum"] {
        let done = format!("{stage}: done");
        assert_eq!(lines.iter().filter(|l| **l == done).count(), 1, "{lines:?}");
        let ends = lines
            .iter()
            .rposition(|l| l.starts_with(&format!("{stage} ")))
            .unwrap();
        assert!(ends < at(&done), "{lines:?}");
    }
    assert!(at("gen: done") < at("square group=a") && at("gen: done") < at("square group=b"));
    assert!(at("square: done") < at("sum (all)"), "{lines:?}");
}

#[test]
fn tables_are_identical_whatever_the_thread_count() {
    let one = Study::new("threads1");
    let two = Study::new("threads2");
    for (s, n) in [(&one, "1"), (&two, "2")] {
        let out = s.child(&["run"], &[("RAYON_NUM_THREADS", n)]).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    }
    let a = one.snapshot();
    assert_eq!(a.len(), 5);
    assert_eq!(a, two.snapshot());
    // And the same as an in-process run with the default pool.
    let three = Study::new("threads-default");
    three.run();
    assert_eq!(a, three.snapshot());
}

#[test]
fn sigkill_at_random_moments_never_leaves_a_partial_file_taken_as_fresh() {
    let reference = Study::new("kill-ref");
    reference.run();
    let expected = reference.snapshot();

    // Every write pauses halfway (the engine's test seam), so that writes
    // take a good share of a run and many kills land while a temporary
    // file is half written; kills are spread over a whole run.
    let pause = [("BLINDSPOTS_TEST_WRITE_PAUSE_MS", "20")];
    let config = |offset: &str| CONFIG.replace("a = 1.0", offset);
    let s = Study::new("kill");
    s.write_config(&config("a = 1.0"));
    let started = std::time::Instant::now();
    let out = s.child(&["-q", "run"], &pause).output().unwrap();
    assert!(out.status.success());
    let whole = started.elapsed().as_millis() as u64;
    let mut rng = blindspots::seed::SeedPath::new(7).rng();
    let rounds = 30;
    let mut mid_write = 0;
    for round in 0..rounds {
        // Vary a setting so that every round has work to redo.
        s.write_config(&config(if round % 2 == 0 { "a = 1.25" } else { "a = 1.0" }));
        let mut child = s.child(&["-q", "run"], &pause).spawn().unwrap();
        std::thread::sleep(Duration::from_millis(rng.random_range(0..whole.max(1))));
        let _ = child.kill();
        let _ = child.wait();
        // A temporary file left behind: the kill landed mid-write.
        if walk(&s.data()).iter().any(|p| p.contains(".tmp.")) {
            mid_write += 1;
        }
        // Every Parquet file in place is whole, and every partition the
        // manifest calls fresh has exactly its recorded outputs.
        for (path, bytes) in s.snapshot() {
            let spec: &'static TableSpec = match path.split('/').next().unwrap() {
                "values" => &VALUES,
                "squares" => &SQUARES,
                _ => &TOTALS,
            };
            table::decode(Path::new(&path), &bytes, spec).unwrap_or_else(|e| panic!("round {round}: {e}"));
        }
        for st in s.status().into_iter().filter(|st| st.fresh) {
            let Ok(text) = fs::read_to_string(manifest::record_path(&s.data(), &st.stage, &st.partition))
            else {
                panic!("fresh partition without record")
            };
            let rec: manifest::Record = serde_json::from_str(&text).unwrap();
            for o in rec.outputs {
                let (h, _) = manifest::hash_file(&s.data().join(&o.path)).unwrap();
                assert_eq!(h, o.hash, "round {round}: {} fresh with other bytes", o.path);
            }
        }
    }
    eprintln!("{mid_write} of {rounds} kills landed mid-write (a run takes {whole} ms)");
    // Writes take about 10 × 20 ms of a run: most kills land in one.
    assert!(
        mid_write >= rounds / 4,
        "only {mid_write} of {rounds} kills landed while a file was being written"
    );
    s.write_config(CONFIG);
    s.run();
    assert!(s.stale().is_empty());
    assert_eq!(s.snapshot(), expected);
    // No temporary file survives the completed run.
    let leftovers: Vec<_> = walk(&s.data())
        .into_iter()
        .filter(|p| p.contains(".tmp."))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

fn walk(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in fs::read_dir(&d).into_iter().flatten().flatten() {
            if e.path().is_dir() {
                stack.push(e.path());
            } else {
                out.push(e.path().display().to_string());
            }
        }
    }
    out
}

#[test]
fn two_runs_at_once_never_run_a_partition_twice() {
    let s = Study::new("race");
    let log = s.log();
    s.write_config(&CONFIG.replace(
        "seed = 42",
        &format!("seed = 42\ndelay_ms = 150\nlog = {:?}", log),
    ));
    let a = s.child(&["run"], &[]).spawn().unwrap();
    std::thread::sleep(Duration::from_millis(30));
    let b = s.child(&["run"], &[]).spawn().unwrap();
    let (a, b) = (a.wait_with_output().unwrap(), b.wait_with_output().unwrap());
    assert!(a.status.success() && b.status.success());
    let lines: Vec<String> = fs::read_to_string(&log)
        .unwrap()
        .lines()
        .filter(|l| !l.ends_with(": done"))
        .map(str::to_string)
        .collect();
    let mut sorted = lines.clone();
    sorted.sort();
    assert_eq!(sorted, ALL, "each partition ran exactly once: {lines:?}");
    let err = format!(
        "{}{}",
        String::from_utf8_lossy(&a.stderr),
        String::from_utf8_lossy(&b.stderr)
    );
    // The waiting process names the holder, once (the next waits only
    // with -v).
    assert!(err.contains("waiting for gen group="), "{err}");
    assert!(err.contains("process (pid "), "{err}");
    assert_eq!(err.matches("waiting for").count(), 1, "{err}");

    // A process killed while holding a lock leaves nothing held.
    s.write_config(
        &CONFIG
            .replace("seed = 42", "seed = 42\ndelay_ms = 2000")
            .replace("a = 1.0", "a = 3.0"),
    );
    let mut c = s.child(&["run"], &[]).spawn().unwrap();
    std::thread::sleep(Duration::from_millis(300));
    c.kill().unwrap();
    c.wait().unwrap();
    s.write_config(&CONFIG.replace("a = 1.0", "a = 3.0"));
    assert_eq!(s.run(), vec!["gen group=a", "square group=a", "sum (all)"]);
}

#[test]
fn a_held_lock_names_its_holder_and_is_waited_for_at_most_the_timeout() {
    let s = Study::new("held");
    s.write_config(CONFIG);
    // Another process (here: this one) holds gen group=a's lock.
    let dir = s.data().join("_manifest/gen/group=a");
    fs::create_dir_all(&dir).unwrap();
    let mut lock = fs::File::create(dir.join("lock")).unwrap();
    lock.lock().unwrap();
    use std::io::Write;
    writeln!(lock, "4242").unwrap();
    // `status` says so, beside why the partition is stale.
    let stale = s.stale();
    assert!(
        stale
            .iter()
            .any(|l| l == "gen group=a never run; being run now (by pid 4242)"),
        "{stale:?}"
    );
    let started = std::time::Instant::now();
    let out = s.child(&["run", "--lock-timeout", "1"], &[]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("waiting for gen group=a: another blindspots process (pid 4242) is running it (at most 1 s")
            && err.contains("gen group=a: another blindspots process (pid 4242) has held its lock for over 1 s (--lock-timeout)"),
        "{err}"
    );
    assert!(started.elapsed() < Duration::from_secs(60));
    // The stage's other partition ran; gen group=a did not, nor did the
    // stages after the failed one.
    assert!(s.file("values", "group=b").exists() && !s.file("values", "group=a").exists());
    drop(lock);
    assert_eq!(
        s.run(),
        vec!["gen group=a", "square group=a", "square group=b", "sum (all)"]
    );
}

#[test]
fn a_run_never_builds_on_what_another_configs_run_rewrote_meanwhile() {
    // Run B (this config) must rerun square group=a, and waits for its lock
    // (held here) after planning; meanwhile run A, with another n, rewrites
    // gen group=a. B then stops rather than square A's values.
    let s = Study::new("rewritten");
    s.run();
    fs::remove_file(s.file("squares", "group=a")).unwrap();
    let dir = s.data().join("_manifest/square/group=a");
    let lock = fs::File::open(dir.join("lock")).unwrap();
    lock.lock().unwrap();
    let mut b = s.child(&["run"], &[]).spawn().unwrap();
    let mut err_b = b.stderr.take().unwrap();
    // B says it waits once it has planned and reached the lock.
    let mut said = Vec::new();
    let mut byte = [0u8; 1];
    use std::io::Read;
    while !String::from_utf8_lossy(&said).contains("waiting for square group=a") {
        assert_eq!(
            err_b.read(&mut byte).unwrap(),
            1,
            "{}",
            String::from_utf8_lossy(&said)
        );
        said.push(byte[0]);
    }
    let a = s
        .child(&["--set", "generate.n=2001", "gen", "-p", "group=a"], &[])
        .output()
        .unwrap();
    assert!(a.status.success(), "{}", String::from_utf8_lossy(&a.stderr));
    drop(lock);
    let status = b.wait().unwrap();
    err_b.read_to_end(&mut said).unwrap();
    let err = String::from_utf8_lossy(&said);
    assert_eq!(status.code(), Some(2), "{err}");
    assert!(
        err.contains("square group=a: it reads gen group=a, which is stale (setting")
            && err.contains("not what this config makes, since it ran"),
        "{err}"
    );
    assert!(!s.file("squares", "group=a").exists());
    // Once A is done, B's config runs through (square's bytes come out as
    // before, so sum stays fresh).
    assert_eq!(s.run(), vec!["gen group=a", "square group=a"]);
    assert!(s.stale().is_empty());
}

#[test]
fn a_symlink_out_of_the_data_folder_is_refused_and_nothing_written_through_it() {
    // A table folder and the manifest folder, each a symlink to a folder
    // outside --data: the run refuses, naming the link, and writes nothing
    // there.
    for link in ["values", "_manifest"] {
        let s = Study::new(&format!("symlink-{}", link.trim_start_matches('_')));
        let outside = s.dir.join("outside");
        fs::create_dir_all(&outside).unwrap();
        fs::create_dir_all(s.data()).unwrap();
        std::os::unix::fs::symlink(&outside, s.data().join(link)).unwrap();
        let out = s.child(&["run"], &[]).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{link}: {err}");
        assert!(
            err.contains(&format!("data/{link} leads to {}", outside.display()))
                && err.contains("outside the data folder"),
            "{link}: {err}"
        );
        let written: Vec<_> = fs::read_dir(&outside)
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .collect();
        assert!(
            written.is_empty(),
            "{link}: written through the symlink: {written:?}"
        );
    }
}

#[test]
fn a_lock_file_that_is_a_symlink_is_refused_and_its_target_left_alone() {
    // A partition's lock, and the folder's and gc's locks, each a symlink to
    // a file outside --data: opening it would write the pid there. The run
    // refuses, naming the link, even with every partition fresh.
    let s = Study::new("lock-link");
    s.run();
    let outside = s.dir.join("outside");
    fs::create_dir_all(&outside).unwrap();
    let manifest = s.data().join("_manifest");
    for lock in [
        manifest.join("gen/group=a/lock"),
        manifest.join("folder.lock"),
        manifest.join("gc.lock"),
    ] {
        let target = outside.join("precious");
        fs::write(&target, "precious\n").unwrap();
        let _ = fs::remove_file(&lock);
        std::os::unix::fs::symlink(&target, &lock).unwrap();
        let args: &[&str] = if lock.ends_with("gen/group=a/lock") {
            &["run", "--force"]
        } else {
            &["run"]
        };
        let out = s.child(args, &[]).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{}: {err}", lock.display());
        assert!(
            err.contains("a symbolic link, where the tool keeps a lock file of its own; remove the link"),
            "{err}"
        );
        assert_eq!(fs::read_to_string(&target).unwrap(), "precious\n");
        assert_eq!(fs::read_dir(&outside).unwrap().count(), 1, "{err}");
        fs::remove_file(&lock).unwrap();
    }
    assert!(s.run().is_empty());
}

#[test]
fn status_calls_a_partition_stale_when_a_folder_it_writes_leads_out_of_the_data_folder() {
    // After a run, a table folder is moved out of --data and linked back:
    // its tables and records are intact, but `run` refuses to write
    // through the link, so `status` must not call those partitions fresh.
    let s = Study::new("symlink-status");
    s.run();
    assert!(s.stale().is_empty());
    let outside = s.dir.join("outside-values");
    fs::rename(s.data().join("values"), &outside).unwrap();
    std::os::unix::fs::symlink(&outside, s.data().join("values")).unwrap();
    let stale = s.stale();
    assert!(
        stale.iter().any(|l| l.starts_with("gen group=a")
            && l.contains(&format!("data/values leads to {}", outside.display()))
            && l.contains("outside the data folder")),
        "{stale:?}"
    );
    // Every partition that writes `values`, and those downstream of it.
    assert!(stale.iter().any(|l| l.starts_with("gen group=b")), "{stale:?}");
    let out = s.child(&["status"], &[]).output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = s.child(&["run"], &[]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    // With the folder back in place, all is fresh again and nothing reruns.
    fs::remove_file(s.data().join("values")).unwrap();
    fs::rename(&outside, s.data().join("values")).unwrap();
    assert!(s.stale().is_empty(), "{:?}", s.stale());
    assert!(s.run().is_empty());
}

#[test]
fn a_stray_file_in_a_partition_folder_is_stale_and_a_rerun_removes_it() {
    let s = Study::new("stray");
    s.run();
    let before = s.snapshot();
    let part = s.file("values", "group=a");
    let stray = part.with_file_name("part-1.parquet");
    fs::copy(&part, &stray).unwrap();
    // A temporary file of a write in progress is not a stray, nor is what
    // a file browser leaves in a folder it shows.
    fs::write(part.with_file_name(".part-0.parquet.tmp.99999"), b"x").unwrap();
    fs::write(part.with_file_name(".DS_Store"), b"x").unwrap();
    fs::write(s.file("values", "group=b").with_file_name("Thumbs.db"), b"x").unwrap();
    assert_eq!(
        s.stale(),
        vec![
            "gen group=a unexpected file values/group=a/part-1.parquet (not written by this partition's run; a rerun or gc removes it)",
            "square group=a upstream gen group=a is stale",
            "sum  upstream square group=a is stale",
        ]
    );
    // The rerun writes the same values, so nothing downstream reruns.
    assert_eq!(s.run(), vec!["gen group=a"]);
    assert!(!stray.exists());
    assert_eq!(s.snapshot(), before);
    assert!(s.stale().is_empty(), "{:?}", s.stale());
}

#[test]
fn a_damaged_record_never_leads_a_run_or_gc_outside_the_data_folder() {
    let s = Study::new("outside");
    s.run();
    // Files of the user's beside the data folder, and a folder inside it
    // that is a link to them.
    let outside = s.dir.join("outside");
    fs::create_dir_all(&outside).unwrap();
    let victims: Vec<PathBuf> = ["a.txt", "b.txt", "c.txt"]
        .iter()
        .map(|n| outside.join(n))
        .collect();
    for v in &victims {
        fs::write(v, b"keep").unwrap();
    }
    std::os::unix::fs::symlink(&outside, s.data().join("lnk")).unwrap();
    let record_path = manifest::record_path(&s.data(), "sum", "");
    let with_outputs = |paths: &[String]| -> String {
        let mut r: serde_json::Value =
            serde_json::from_str(&fs::read_to_string(&record_path).unwrap()).unwrap();
        let outputs = r["outputs"].as_array_mut().unwrap();
        let first = outputs[0].clone();
        for p in paths {
            let mut e = first.clone();
            e["path"] = serde_json::Value::String(p.clone());
            outputs.push(e);
        }
        serde_json::to_string_pretty(&r).unwrap()
    };
    let exists = || victims.iter().all(|v| v.exists());

    // A record naming a file through the link: a rerun that no longer
    // writes it leaves it.
    fs::write(&record_path, with_outputs(&["lnk/a.txt".to_string()])).unwrap();
    s.write_config(&CONFIG.replace("factor = 1.0", "factor = 2.0"));
    s.run();
    assert!(exists(), "a run removed a file through a link");

    // A record naming a path out of the folder is damaged: stale, saying
    // so, and nothing it names is read or removed.
    let out_paths = [victims[1].display().to_string(), "../outside/c.txt".to_string()];
    fs::write(&record_path, with_outputs(&out_paths)).unwrap();
    let out = s
        .child(&["-v", "status"], &[])
        .stdout(Stdio::piped())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("is no path inside the data folder"), "{text}");
    s.run();
    assert!(exists(), "a run removed a file out of the data folder");

    // gc of a record the config no longer has leaves them too.
    let old = s.data().join("_manifest/old/record.json");
    fs::create_dir_all(old.parent().unwrap()).unwrap();
    let mut all = out_paths.to_vec();
    all.push("lnk/a.txt".into());
    fs::write(&old, with_outputs(&all)).unwrap();
    let out = s.child(&["gc"], &[]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(!old.exists());
    assert!(exists(), "gc removed a file out of the data folder");
}

#[test]
fn gc_removes_what_the_config_no_longer_writes_and_nothing_else() {
    let s = Study::new("gc");
    s.run();
    // Drop group b; leave a stray file, a record of a stage this pipeline
    // does not have with its output, the temporary files of a killed write
    // (no write is in progress while gc holds the folder) and a file of the
    // user's outside the tables' folders.
    s.write_config(&CONFIG.replace(r#"groups = ["a", "b"]"#, r#"groups = ["a"]"#));
    s.run();
    let mut kept = s.snapshot();
    kept.retain(|k, _| !k.contains("group=b"));
    let stray = s.file("squares", "group=a").with_file_name("part-1.parquet");
    fs::write(&stray, b"stray").unwrap();
    let old = s.data().join("_manifest/old/record.json");
    fs::create_dir_all(old.parent().unwrap()).unwrap();
    let record = fs::read_to_string(manifest::record_path(&s.data(), "sum", ""))
        .unwrap()
        .replace("totals/part-0.parquet", "old_table/part-0.parquet");
    fs::write(&old, record).unwrap();
    fs::create_dir_all(s.data().join("old_table")).unwrap();
    fs::write(s.data().join("old_table/part-0.parquet"), b"old").unwrap();
    let temporary = s.data().join("values/group=a/.part-0.parquet.tmp.99999");
    fs::write(&temporary, b"x").unwrap();
    let temporary_record = s.data().join("_manifest/gen/group=a/.record.json.tmp.99999");
    fs::write(&temporary_record, b"x").unwrap();
    let mine = s.data().join("notes.txt");
    fs::write(&mine, b"mine").unwrap();
    let expected: Vec<String> = [
        "_manifest/gen/group=a/.record.json.tmp.99999",
        "_manifest/gen/group=b/lock",
        "_manifest/gen/group=b/record.json",
        "_manifest/old/record.json",
        "_manifest/square/group=b/lock",
        "_manifest/square/group=b/record.json",
        "old_table/part-0.parquet",
        "squares/group=a/part-1.parquet",
        "squares/group=b/part-0.parquet",
        "values/group=a/.part-0.parquet.tmp.99999",
        "values/group=b/part-0.parquet",
    ]
    .iter()
    .map(|p| format!("data/{p}"))
    .collect();
    // The lines naming a path (in child mode the test harness's own text
    // may start the first line).
    let listed = |out: &std::process::Output, verb: &str| -> Vec<String> {
        let mut v: Vec<String> = String::from_utf8_lossy(&out.stdout)
            .lines()
            .filter_map(|l| {
                l.find(&format!("{verb}  "))
                    .map(|i| l[i + verb.len()..].trim().to_string())
            })
            .collect();
        v.sort();
        v
    };
    let dry = s
        .child(&["-v", "gc", "--dry-run"], &[])
        .stdout(Stdio::piped())
        .output()
        .unwrap();
    assert_eq!(
        dry.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&dry.stderr)
    );
    assert_eq!(listed(&dry, "would remove"), expected);
    assert!(stray.exists() && s.data().join("values/group=b").exists());
    let out = s
        .child(&["-v", "gc"], &[])
        .stdout(Stdio::piped())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert_eq!(listed(&out, "remove"), expected);
    assert!(err.contains("removed 11 files"), "{err}");
    for gone in [
        "values/group=b",
        "squares/group=b",
        "_manifest/gen/group=b",
        "_manifest/old",
        "old_table",
    ] {
        assert!(!s.data().join(gone).exists(), "{gone} left behind");
    }
    assert!(!temporary.exists() && !temporary_record.exists() && mine.exists());
    let after = s.snapshot();
    assert_eq!(after.keys().collect::<Vec<_>>(), kept.keys().collect::<Vec<_>>());
    assert!(after == kept, "a kept table changed");
    assert!(s.stale().is_empty(), "{:?}", s.stale());
    let again = s.child(&["gc"], &[]).output().unwrap();
    assert!(String::from_utf8_lossy(&again.stderr).contains("nothing to remove"));
}

#[test]
fn a_file_that_is_there_but_cannot_be_read_is_not_called_missing() {
    // A table file turned into a folder (as root, permissions cannot make a
    // file unreadable): `status` says it cannot be read, and why.
    let s = Study::new("unreadable");
    s.run();
    let table = s.file("values", "group=a");
    fs::remove_file(&table).unwrap();
    fs::create_dir(&table).unwrap();
    let stale = s.stale();
    assert!(
        stale.iter().any(|l| l.starts_with("gen group=a")
            && l.contains("cannot read values/group=a/part-0.parquet: not a regular file")),
        "{stale:?}"
    );
    assert!(!stale.iter().any(|l| l.contains("missing")), "{stale:?}");
}

#[test]
fn a_fresh_partition_is_passed_without_its_lock() {
    // A run over a folder it cannot write (read-only, say) succeeds when
    // everything is fresh: here gen group=a's lock cannot be opened (it is
    // a folder), and only a stale partition needs it.
    let s = Study::new("fresh-no-lock");
    s.run();
    // A killed write's temporary file in a fresh partition is removed by
    // the next run, which finds the partition's lock free.
    let temporary = s.data().join("values/group=b/.part-0.parquet.tmp.99999");
    fs::write(&temporary, b"x").unwrap();
    // Rewriting every file with the same bytes changes their stats (as a
    // copy or a restore does): the partitions are fresh after a rehash.
    for f in walk(&s.data())
        .iter()
        .filter(|f| f.ends_with(".parquet") || f.ends_with(".txt"))
    {
        let bytes = fs::read(f).unwrap();
        fs::remove_file(f).unwrap();
        fs::write(f, bytes).unwrap();
    }
    let lock = s.data().join("_manifest/gen/group=a/lock");
    fs::remove_file(&lock).unwrap();
    fs::create_dir(&lock).unwrap();
    assert!(s.run().is_empty());
    assert!(!temporary.exists());
    s.write_config(&CONFIG.replace("a = 1.0", "a = 1.5"));
    let out = s.child(&["run"], &[]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("cannot open lock") && err.contains("group=a/lock"),
        "{err}"
    );
}

#[test]
fn gc_never_removes_the_outputs_of_a_run_in_progress() {
    // gc over and over while a run writes (every write paused halfway):
    // `sum`'s text files are in no record until its run ends, and gc must
    // not take them for garbage.
    let s = Study::new("gc-race");
    let pause = [("BLINDSPOTS_TEST_WRITE_PAUSE_MS", "20")];
    let mut run = s.child(&["-q", "run"], &pause).spawn().unwrap();
    let mut rounds = 0;
    while run.try_wait().unwrap().is_none() {
        let gc = s.child(&["-q", "gc"], &[]).output().unwrap();
        assert!(gc.status.success(), "{}", String::from_utf8_lossy(&gc.stderr));
        rounds += 1;
    }
    assert!(run.wait().unwrap().success());
    assert!(rounds >= 1);
    assert!(s.stale().is_empty(), "after {rounds} gc runs: {:?}", s.stale());
    assert!(s.data().join("sum/total-a.txt").exists());

    // While a run holds the folder, gc waits for it at most --lock-timeout.
    let lock = fs::File::open(s.data().join("_manifest/folder.lock")).unwrap();
    lock.lock_shared().unwrap();
    let out = s.child(&["gc", "--lock-timeout", "1"], &[]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("a run of another blindspots process has held the folder for over 1 s"),
        "{err}"
    );
    drop(lock);

    // Runs that overlap without pause cannot keep gc out: once gc waits
    // for the folder, a run that comes after it waits for gc.
    let lock = fs::File::open(s.data().join("_manifest/folder.lock")).unwrap();
    lock.lock_shared().unwrap();
    let mut gc = s.child(&["-q", "gc"], &[]).spawn().unwrap();
    let gate = s.data().join("_manifest/gc.lock");
    let closed = (0..200).any(|_| {
        std::thread::sleep(std::time::Duration::from_millis(50));
        fs::File::open(&gate).is_ok_and(|g| g.try_lock_shared().is_err())
    });
    assert!(closed, "gc never stood at the gate");
    let out = s.child(&["run", "--lock-timeout", "1"], &[]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("gc of another blindspots process has held the folder for over 1 s"),
        "{err}"
    );
    assert!(
        gc.try_wait().unwrap().is_none(),
        "gc went on while a run held the folder"
    );
    drop(lock);
    assert!(gc.wait().unwrap().success());
    // A dry run of gc removes nothing, and does not close the gate: a run
    // that comes while it waits goes ahead.
    let lock = fs::File::open(s.data().join("_manifest/folder.lock")).unwrap();
    lock.lock_shared().unwrap();
    let mut dry = s.child(&["-q", "gc", "--dry-run"], &[]).spawn().unwrap();
    std::thread::sleep(std::time::Duration::from_millis(300));
    let out = s.child(&["run", "--lock-timeout", "1"], &[]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    drop(lock);
    assert!(dry.wait().unwrap().success());
    let out = s.child(&["-q", "run"], &[]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));

    // The lock files themselves are no garbage.
    let out = s.child(&["gc", "--dry-run"], &[]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("nothing to remove"), "{err}");
}

#[test]
fn a_run_over_max_memory_is_refused_before_anything_runs() {
    // gen's estimate is 2 MB a partition (n = 2000), over the base of
    // 48 MiB: 54.3 MB with both partitions at once, 52.3 MB one at a time.
    let s = Study::new("memory");
    let limit = ["--max-memory", "51MiB"];
    let out = s
        .child(&[&limit[..], &["run"]].concat(), &[("RAYON_NUM_THREADS", "2")])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("this run needs about 52 MiB at its peak, more than --max-memory 51 MiB: about 48 MiB for the process, and stage gen runs 2 partitions at once, the largest needing about 1.9 MiB"),
        "{err}"
    );
    // This pipeline names no settings that size its study.
    assert!(!err.contains("shrink the study"), "{err}");
    assert!(
        !s.data().exists(),
        "a refused run writes nothing, not even its folder"
    );
    // The dry run says the same.
    let dry = s
        .child(
            &[&limit[..], &["run", "-n"]].concat(),
            &[("RAYON_NUM_THREADS", "2")],
        )
        .stdout(Stdio::piped())
        .output()
        .unwrap();
    assert!(
        String::from_utf8_lossy(&dry.stdout).contains("5 partitions would run; peak memory about 52 MiB (stage gen, 2 partitions at once), more than --max-memory 51 MiB"),
        "{}",
        String::from_utf8_lossy(&dry.stdout)
    );
    // One partition at a time fits; so does any run with the check off.
    let one = s
        .child(&[&limit[..], &["run"]].concat(), &[("RAYON_NUM_THREADS", "1")])
        .output()
        .unwrap();
    assert_eq!(
        one.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&one.stderr)
    );
    s.write_config(&CONFIG.replace("n = 2000", "n = 2001"));
    let off = s
        .child(&["--max-memory", "off", "run"], &[("RAYON_NUM_THREADS", "2")])
        .output()
        .unwrap();
    assert_eq!(
        off.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&off.stderr)
    );
    // Nothing to run needs nothing.
    let fresh = s.child(&["--max-memory", "1K", "run"], &[]).output().unwrap();
    assert_eq!(
        fresh.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&fresh.stderr)
    );
    // A size that is none.
    let bad = s.child(&["--max-memory", "lots", "run"], &[]).output().unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("expected a size such as 4G, 512M or 2.5GiB"));
}

#[test]
fn a_misspelt_partition_key_or_value_is_named_with_the_valid_ones_and_the_nearest() {
    let s = Study::new("typo");
    let says = |args: &[&str]| {
        let out = s.child(args, &[]).output().unwrap();
        assert_eq!(out.status.code(), Some(2));
        String::from_utf8_lossy(&out.stderr).trim().to_string()
    };
    assert_eq!(
        says(&["run", "-p", "grop=a"]),
        "error: --partition grop=a: no selected stage has the key `grop` (keys: group); did you mean `group`?"
    );
    assert_eq!(
        says(&["square", "-p", "group=c"]),
        "error: --partition group=c: no partition matches (`group` takes: a, b)"
    );
}

#[test]
fn tables_lists_each_table_with_its_partitions_rows_and_size() {
    let s = Study::new("tables");
    let json = |s: &Study| -> serde_json::Value {
        let out = s
            .child(&["tables", "--json"], &[])
            .stdout(Stdio::piped())
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(0));
        // In child mode the test harness's own lines come first.
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        serde_json::from_str(&text[text.find('[').unwrap()..text.rfind(']').unwrap() + 1]).unwrap()
    };
    let before = json(&s);
    assert_eq!(before[0]["table"], "values");
    assert_eq!(before[0]["written"], 0);
    assert_eq!(before[0]["partitions"], 2);
    s.run();
    let after = json(&s);
    let names: Vec<&str> = after
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["table"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["values", "squares", "totals"]);
    // n = 2000 values per group, two groups; one total per group.
    for (t, rows) in [(0, 4000), (1, 4000), (2, 2)] {
        assert_eq!(after[t]["written"], after[t]["partitions"]);
        assert_eq!(after[t]["rows"], rows, "{}", after[t]);
        assert_eq!(after[t]["unreadable"], 0);
        assert_eq!(after[t]["altered_files"], serde_json::json!([]), "{}", after[t]);
        assert_eq!(after[t]["stray_files"], serde_json::json!([]), "{}", after[t]);
    }
    // Copies the glob would read, beside a partition's file and at the
    // table's root, are named as of no partition (a non-Parquet file,
    // which no glob reads, is not).
    let group_a = s.file("values", "group=a");
    let root = group_a.parent().unwrap().parent().unwrap().to_path_buf();
    fs::copy(&group_a, group_a.with_file_name("part-1.parquet")).unwrap();
    fs::copy(&group_a, root.join("extra.parquet")).unwrap();
    fs::write(root.join("notes.txt"), "mine").unwrap();
    let stray = json(&s);
    assert_eq!(
        stray[0]["stray_files"],
        serde_json::json!(["values/extra.parquet", "values/group=a/part-1.parquet"])
    );
    assert_eq!(stray[0]["rows"], 4000);
    for f in [
        group_a.with_file_name("part-1.parquet"),
        root.join("extra.parquet"),
        root.join("notes.txt"),
    ] {
        fs::remove_file(f).unwrap();
    }
    // A readable table swapped in for another partition's is no longer
    // what its run recorded, and is named as such.
    fs::copy(s.file("squares", "group=b"), s.file("squares", "group=a")).unwrap();
    let swapped = json(&s);
    assert_eq!(swapped[1]["rows"], 4000);
    assert_eq!(
        swapped[1]["altered_files"],
        serde_json::json!(["squares/group=a/part-0.parquet"])
    );
    let bytes: u64 = ["group=a", "group=b"]
        .iter()
        .map(|p| fs::metadata(s.file("values", p)).unwrap().len())
        .sum();
    assert_eq!(after[0]["bytes"], bytes);
    assert_eq!(after[0]["glob"], "values/**/*.parquet");
    assert_eq!(after[2]["glob"], "totals/part-0.parquet");
    // A damaged file is counted as such, not as rows.
    fs::write(s.file("values", "group=a"), b"not parquet").unwrap();
    let damaged = json(&s);
    assert_eq!(damaged[0]["rows"], 2000);
    assert_eq!(damaged[0]["unreadable"], 1);
    assert_eq!(damaged[0]["altered_files"][0], "values/group=a/part-0.parquet");
    // And named, with why.
    let named = &damaged[0]["unreadable_files"][0];
    assert_eq!(named[0], "values/group=a/part-0.parquet", "{named}");
    assert!(
        named[1].as_str().unwrap().contains("not a readable Parquet file"),
        "{named}"
    );
}

#[test]
fn dag_draws_every_stage_and_table_edge_in_mermaid_and_dot() {
    let p = test_pipeline();
    assert_eq!(
        p.dag(blindspots::pipeline::DagFormat::Mermaid),
        "flowchart LR\n  gen[\"gen<br/><small>group</small>\"]\n  square[\"square<br/><small>group</small>\"]\n  \
         sum[\"sum<br/><small>one partition</small>\"]\n  gen -->|values| square\n  square -->|squares| sum\n"
    );
    assert_eq!(
        p.dag(blindspots::pipeline::DagFormat::Dot),
        "digraph blindspots {\n  rankdir=LR;\n  \"gen\" [shape=box, label=\"gen\\ngroup\"];\n  \
         \"square\" [shape=box, label=\"square\\ngroup\"];\n  \"sum\" [shape=box, label=\"sum\\none partition\"];\n  \
         \"gen\" -> \"square\" [label=\"values\"];\n  \"square\" -> \"sum\" [label=\"squares\"];\n}\n"
    );
    // The command prints the same text.
    let s = Study::new("dag");
    let out = s
        .child(&["dag", "--format", "dot"], &[])
        .stdout(Stdio::piped())
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stdout).contains(&p.dag(blindspots::pipeline::DagFormat::Dot)));
}

#[test]
fn a_panicking_stage_is_that_partitions_error_and_writes_nothing() {
    let s = Study::new("panic");
    s.write_config(&CONFIG.replace("seed = 42", "seed = 42\npanic_group = \"b\""));
    let out = s.child(&["run"], &[]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("square group=b") && err.contains("planted panic in square"),
        "{err}"
    );
    // Nothing of that partition is written, not even its record; the other
    // group's ran; the stage after it did not.
    assert!(!s.file("squares", "group=b").exists());
    assert!(!manifest::record_path(&s.data(), "square", "group=b").exists());
    assert!(s.file("squares", "group=a").exists());
    assert!(!s.file("totals", "").exists());
    s.write_config(CONFIG);
    assert_eq!(s.run(), vec!["square group=b", "sum (all)"]);
}

#[test]
fn keep_going_runs_what_does_not_read_a_failed_partition_and_names_both() {
    // Three groups; gen fails on b. Without -k the run stops after gen:
    // the other groups' squares wait. With -k they are made, and only what
    // reads gen b (square b, then sum) is left out, and said so.
    let config = CONFIG
        .replace(r#"groups = ["a", "b"]"#, r#"groups = ["a", "b", "c"]"#)
        .replace("seed = 42", "seed = 42\nfail_group = \"b\"");
    let s = Study::new("keep-going");
    s.write_config(&config);
    let out = s.child(&["run"], &[]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("planted failure in gen"));
    assert!(!s.file("squares", "group=a").exists());

    let out = s.child(&["run", "--keep-going"], &[]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("gen group=b") && err.contains("planted failure in gen"),
        "{err}"
    );
    assert!(
        err.contains("1 partition failed (each error is above): gen group=b; 2 partitions not run because they read what failed: square group=b, sum (all)"),
        "{err}"
    );
    for g in ["a", "c"] {
        assert!(s.file("squares", &format!("group={g}")).exists());
    }
    assert!(!s.file("values", "group=b").exists() && !s.file("totals", "").exists());
    // What ran is committed: once b is mended, only b and what reads it run.
    s.write_config(&config.replace("fail_group = \"b\"", ""));
    assert_eq!(s.run(), vec!["gen group=b", "square group=b", "sum (all)"]);
}

#[test]
fn a_file_a_rerun_no_longer_writes_is_removed() {
    let s = Study::new("dropped");
    s.run();
    let file = |g: &str| s.data().join(format!("sum/total-{g}.txt"));
    assert!(file("a").exists() && file("b").exists());
    s.write_config(&CONFIG.replace(r#"groups = ["a", "b"]"#, r#"groups = ["a"]"#));
    assert_eq!(s.run(), vec!["sum (all)"]);
    assert!(file("a").exists());
    assert!(!file("b").exists(), "sum's run no longer writes total-b.txt");
    assert!(s.stale().is_empty(), "{:?}", s.stale());
}

/// A stage that spreads each partition over the pool (as fit does) and
/// counts how many of its partitions are in flight at once.
struct Wide;
static WIDE_IN_FLIGHT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
static WIDE_MAX: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

impl Stage<TestConfig> for Wide {
    fn name(&self) -> &'static str {
        "wide"
    }
    fn about(&self) -> &'static str {
        "Work spread over every thread"
    }
    fn version(&self) -> u32 {
        1
    }
    fn partition_keys(&self) -> &'static [&'static str] {
        &["group"]
    }
    fn reads(&self) -> Vec<Read<TestConfig>> {
        vec![]
    }
    fn writes(&self) -> Vec<&'static TableSpec> {
        vec![&VALUES]
    }
    fn partitions(&self, _: &TestConfig) -> Vec<Partition> {
        (0..12)
            .map(|g| Partition::new(&[("group", &g.to_string())]))
            .collect()
    }
    fn settings(&self, _: &TestConfig, _: &Partition) -> serde_json::Value {
        serde_json::json!({})
    }
    fn parallel_inside(&self) -> bool {
        true
    }
    fn run(&self, _: &Ctx<'_, TestConfig>) -> anyhow::Result<Outputs> {
        use std::sync::atomic::Ordering::SeqCst;
        let now = WIDE_IN_FLIGHT.fetch_add(1, SeqCst) + 1;
        WIDE_MAX.fetch_max(now, SeqCst);
        // Nested parallel work: a thread waiting in a join steals whatever
        // is queued, other partitions included, unless the engine holds
        // them back.
        (0..64)
            .into_par_iter()
            .for_each(|_| std::thread::sleep(Duration::from_millis(1)));
        WIDE_IN_FLIGHT.fetch_sub(1, SeqCst);
        Ok(vec![Frame::new(
            &VALUES,
            vec![("i", Column::I64(vec![0])), ("v", Column::F64(vec![0.0]))],
        )?]
        .into())
    }
}

#[test]
fn a_stage_parallel_inside_runs_at_most_one_partition_per_thread() {
    let s = Study::new("wide");
    let p = Pipeline::new("blindspots", vec![Box::new(Wide) as Box<dyn Stage<TestConfig>>]).unwrap();
    let cfg = s.config();
    let ui = Ui::silent();
    let session = Session {
        pipeline: &p,
        cfg: &cfg,
        data: s.data(),
        ui: &ui,
        lock_timeout: blindspots::pipeline::LOCK_TIMEOUT,
    };
    let pool = rayon::ThreadPoolBuilder::new().num_threads(4).build().unwrap();
    let summary = pool.install(|| session.run(&Selection::default())).unwrap();
    assert_eq!(summary.ran.len(), 12);
    let max = WIDE_MAX.load(std::sync::atomic::Ordering::SeqCst);
    assert!((1..=4).contains(&max), "{max} partitions in flight on 4 threads");
}

/// A stage that reads and writes what it is told, under any name (for the
/// graph checks).
struct Named(&'static str, Vec<&'static TableSpec>, Vec<&'static TableSpec>);
impl Stage<TestConfig> for Named {
    fn name(&self) -> &'static str {
        self.0
    }
    fn about(&self) -> &'static str {
        "A stage for the graph checks"
    }
    fn version(&self) -> u32 {
        1
    }
    fn partition_keys(&self) -> &'static [&'static str] {
        &[]
    }
    fn reads(&self) -> Vec<Read<TestConfig>> {
        self.1.iter().map(|&t| Read::same(t)).collect()
    }
    fn writes(&self) -> Vec<&'static TableSpec> {
        self.2.clone()
    }
    fn partitions(&self, _: &TestConfig) -> Vec<Partition> {
        vec![Partition::root()]
    }
    fn settings(&self, _: &TestConfig, _: &Partition) -> serde_json::Value {
        serde_json::json!({})
    }
    fn run(&self, _: &Ctx<'_, TestConfig>) -> anyhow::Result<Outputs> {
        unreachable!("never run")
    }
}

#[test]
fn the_stage_graph_is_checked_when_the_pipeline_is_built() {
    let build = |stages: Vec<Named>| {
        let boxed: Vec<Box<dyn Stage<TestConfig>>> = stages
            .into_iter()
            .map(|s| Box::new(s) as Box<dyn Stage<TestConfig>>)
            .collect();
        Pipeline::new("test", boxed).err().map(|e| e.to_string())
    };
    let gen_ = || Named("gen", vec![], vec![&VALUES]);
    let square = || Named("square", vec![&VALUES], vec![&SQUARES]);
    assert_eq!(build(vec![gen_(), square()]), None);
    // A table read before (or without) its writer.
    assert_eq!(
        build(vec![square(), gen_()]).as_deref(),
        Some("stage `square` reads table `values`, which no earlier stage writes")
    );
    // Two writers of one table.
    assert_eq!(
        build(vec![gen_(), Named("again", vec![], vec![&VALUES])]).as_deref(),
        Some("table `values` is written by both `gen` and `again`")
    );
    // Two stages of one name, and a stage named like a command of the frame.
    assert_eq!(
        build(vec![gen_(), Named("gen", vec![], vec![&SQUARES])]).as_deref(),
        Some("stage name `gen` is taken")
    );
    for command in blindspots::pipeline::COMMANDS {
        assert_eq!(
            build(vec![Named(command, vec![], vec![&VALUES])]),
            Some(format!("stage name `{command}` is taken"))
        );
    }
    // A stage's folder is another stage's table's folder (its own table's
    // is fine), or the manifest's or the shards'.
    assert_eq!(
        build(vec![gen_(), Named("values", vec![], vec![&SQUARES])]).as_deref(),
        Some("stage `values` has the name of table `values`, which `gen` writes")
    );
    assert_eq!(build(vec![Named("values", vec![], vec![&VALUES])]), None);
    for reserved in ["_manifest", "_shards"] {
        assert_eq!(
            build(vec![Named(reserved, vec![], vec![&VALUES])]),
            Some(format!(
                "`{reserved}` is the name of the tool's own folder: no stage or table may take it"
            ))
        );
    }
    // `predict` is the study's command, not the frame's: the frame accepts
    // the name, and the command line refuses it only when the study adds
    // that command.
    let p = Pipeline::new(
        "test",
        vec![Box::new(Named("predict", vec![], vec![&VALUES])) as Box<dyn Stage<TestConfig>>],
    )
    .unwrap();
    let none = cli::Extras::default();
    assert_eq!(
        cli::main_with(&p, "t", &none, ["test", "dag"].map(Into::into)),
        cli::Exit::Success
    );
    fn predict(_: &TestConfig, _: &Path, _: &Ui, _: &cli::PredictArgs) -> anyhow::Result<cli::Exit> {
        Ok(cli::Exit::Success)
    }
    let with_predict = cli::Extras {
        predict: Some(predict as cli::PredictFn<TestConfig>),
        ..Default::default()
    };
    assert_eq!(
        cli::main_with(&p, "t", &with_predict, ["test", "dag"].map(Into::into)),
        cli::Exit::Error
    );
}

/// `snakefile` has the pipeline's graph: a rule per stage, a job per
/// partition, each job's inputs exactly the tables of the partitions it
/// reads and their records, its outputs its own tables and record (kept
/// in place on a shared filesystem), every record in `rule all`, and each
/// job one `--single` run of its partition with the global options it was
/// generated with (`--isolated` under storage, where an absolute data
/// folder is refused).
#[test]
fn the_snakefile_has_the_pipelines_graph_one_job_per_partition() {
    use blindspots::pipeline::{Filesystem, SnakefileOptions};
    let s = Study::new("snakefile");
    let p = test_pipeline();
    let data = PathBuf::from("study-data");
    let options = |filesystem| SnakefileOptions {
        program: PathBuf::from("/opt/bin/blindspots"),
        config: s.config_path(),
        data: data.clone(),
        sets: vec![("gen.n".into(), "3".into())],
        filesystem,
    };
    let text = p.snakefile(&s.config(), &options(Filesystem::Shared)).unwrap();
    let rec = |stage: &str, part: &str| manifest::record_path(&data, stage, part).display().to_string();
    let table = |name: &str, part: &str| format!("study-data/{name}/{part}part-0.parquet");
    // The entries of one dictionary of the Snakefile: key -> its line.
    let dict = |text: &str, name: &str| -> BTreeMap<String, String> {
        let start = text
            .find(&format!("\n{name} = {{\n"))
            .unwrap_or_else(|| panic!("{name} in:\n{text}"));
        text[start..]
            .lines()
            .skip(2)
            .take_while(|l| *l != "}")
            .map(|l| {
                let (k, v) = l.trim().split_once(": ").unwrap();
                (k.trim_matches('"').to_string(), v.to_string())
            })
            .collect()
    };
    for stage in ["gen", "square", "sum"] {
        assert!(text.contains(&format!("\nrule {stage}:\n")), "{text}");
    }
    let square = dict(&text, "INPUTS_square");
    assert_eq!(square.keys().collect::<Vec<_>>(), ["group=a", "group=b"]);
    for g in ["a", "b"] {
        let part = format!("group={g}");
        let want = format!(
            "[{:?}, {:?}],",
            rec("gen", &part),
            table("values", &format!("{part}/"))
        );
        assert_eq!(square[&part], want);
    }
    let sum = dict(&text, "INPUTS_sum");
    let want = format!(
        "[{:?}, {:?}, {:?}, {:?}],",
        rec("square", "group=a"),
        table("squares", "group=a/"),
        rec("square", "group=b"),
        table("squares", "group=b/")
    );
    assert_eq!(sum[""], want);
    // Every partition's record is a target, and is some rule's output.
    let all: Vec<&str> = text
        .split("\nALL = [\n")
        .nth(1)
        .unwrap()
        .split("\n]")
        .next()
        .unwrap()
        .lines()
        .collect();
    assert_eq!(all.len(), ALL.len(), "{all:?}");
    let outputs = format!(
        "output: update({:?}), update({:?})",
        rec("square", "group={group}"),
        table("squares", "group={group}/")
    );
    assert!(text.contains(&outputs), "{outputs} in:\n{text}");
    // One --single run of the job's partition, with the given options, on
    // the data folder its record lies in.
    assert!(text.contains("--set gen.n=3"), "{text}");
    assert!(
        text.contains(
            "{BLINDSPOTS} --data {params.data:q} -q square --single -p group={wildcards.group} && "
        ),
        "{text}"
    );
    assert!(
        text.contains("params: data=lambda wc, output: data_of(output[0], 4)"),
        "{text}"
    );
    assert!(
        text.contains("BLINDSPOTS = \"/opt/bin/blindspots --config "),
        "{text}"
    );

    // Each job's params fingerprint what its record holds, so Snakemake
    // reruns the jobs whose settings changed, and only those.
    s.write_config(&CONFIG.replace("factor = 1.0", "factor = 2.0"));
    let changed = p.snakefile(&s.config(), &options(Filesystem::Shared)).unwrap();
    assert_eq!(dict(&changed, "SETTINGS_gen"), dict(&text, "SETTINGS_gen"));
    assert_eq!(dict(&changed, "SETTINGS_square"), dict(&text, "SETTINGS_square"));
    assert_ne!(dict(&changed, "SETTINGS_sum"), dict(&text, "SETTINGS_sum"));
    s.write_config(CONFIG);

    // Under storage: the same graph, plain outputs, isolated jobs.
    let stored = p.snakefile(&s.config(), &options(Filesystem::Storage)).unwrap();
    assert_eq!(dict(&stored, "INPUTS_sum"), sum);
    assert!(!stored.contains("update("), "{stored}");
    assert!(
        stored.contains("-q square --single --isolated -p group={wildcards.group} && "),
        "{stored}"
    );
    let mut abs = options(Filesystem::Storage);
    abs.data = s.data();
    let err = p.snakefile(&s.config(), &abs).unwrap_err().to_string();
    assert!(err.contains("relative path"), "{err}");
}

/// `--isolated` (a cluster job without a shared filesystem): a folder
/// holding only the tables a partition reads and their records runs it,
/// with the tables of a full run, where plain `--single` refuses (what
/// those partitions read is not there); a table read that differs from
/// its record is still refused.
#[test]
fn an_isolated_job_runs_on_what_it_reads_alone() {
    let full = Study::new("isolated-full");
    full.run();
    let job = Study::new("isolated-job");
    let copy = |rel: &str| {
        let to = job.data().join(rel);
        fs::create_dir_all(to.parent().unwrap()).unwrap();
        fs::copy(full.data().join(rel), to).unwrap();
    };
    for g in ["a", "b"] {
        copy(&format!("_manifest/square/group={g}/record.json"));
        copy(&format!("squares/group={g}/part-0.parquet"));
    }
    let single = job.child(&["sum", "--single"], &[]).output().unwrap();
    assert_eq!(single.status.code(), Some(1), "{single:?}");
    let isolated = job.child(&["sum", "--isolated"], &[]).output().unwrap();
    assert!(isolated.status.success(), "{isolated:?}");
    let totals = "totals/part-0.parquet";
    assert_eq!(
        fs::read(job.data().join(totals)).unwrap(),
        fs::read(full.data().join(totals)).unwrap()
    );

    // A read table that is not what its record says: refused, named.
    let squares = job.data().join("squares/group=b/part-0.parquet");
    let mut bytes = fs::read(&squares).unwrap();
    bytes.push(0);
    fs::write(&squares, bytes).unwrap();
    let refused = job
        .child(&["sum", "--isolated", "--force"], &[])
        .output()
        .unwrap();
    assert_eq!(refused.status.code(), Some(1), "{refused:?}");
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(err.contains("square group=b"), "{err}");
}
