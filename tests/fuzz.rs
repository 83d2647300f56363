//! Fuzzing the command line with bad input: generated configurations
//! (deleted keys, wrong types, out-of-range, non-finite and huge values,
//! duplicated list items, truncated and garbled files), generated bad
//! imported CSV files, damaged tables in the data folder and bad `predict`
//! inputs. Every attempt runs the real binary under a time and an address
//! space cap and must end with exit 0, or exit 2 and an `error:` message:
//! never a panic, an abort, a signal or a hang.
//!
//! The base study is the authors' tables, narrowed to one domain, one
//! oracle, two feedback types, one budget and two runs, so that an
//! accepted configuration runs the whole chain in about a second.

mod common;

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};

/// An attempt that runs longer is a hang.
const TIME_CAP: Duration = Duration::from_secs(120);
/// An error message is a few lines: more than this is a failure too (a
/// value of megabytes echoed back).
const MESSAGE_CAP: usize = 16 << 10;
/// The address-space cap (KiB, for `ulimit -v`): far above what the base
/// study needs, far below the allocations an unbounded setting asks for.
const MEMORY_CAP_KIB: u64 = 4 << 20;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The base configuration: tests/fixtures/authors.toml, narrowed, with
/// absolute import paths (the fuzzed files live in a scratch folder).
fn base_config() -> String {
    let mut s = fs::read_to_string(repo().join("tests/fixtures/authors.toml")).unwrap();
    let reference = repo().join("reference");
    for (from, to) in [
        ("../../reference", reference.to_str().unwrap()),
        (r#"domains = ["catcher", "flappy"]"#, r#"domains = ["catcher"]"#),
        (r#"oracles = ["strict", "lenient"]"#, r#"oracles = ["lenient"]"#),
        (
            r#"types = ["R-A", "R-AM", "D-A", "D-AM", "C"]"#,
            r#"types = ["R-AM", "C"]"#,
        ),
        (r#"methods = ["ds", "mv", "al"]"#, r#"methods = ["ds", "al"]"#),
        ("budgets = [250, 1000]", "budgets = [250]"),
        ("oil_episodes = 100", "oil_episodes = 20"),
    ] {
        assert!(s.contains(from), "the fixture no longer has {from}");
        s = s.replace(from, to);
    }
    s
}

/// The base configuration with Catcher's policy learnt by a short
/// Q-learning run (the configurations are fuzzed on this one, so that the
/// training settings are used).
fn learning_config() -> String {
    let base = base_config();
    let import = base
        .lines()
        .find(|l| l.starts_with("import = { source") && l.contains("catcher"))
        .unwrap()
        .to_string();
    let mut s = base.replacen(&format!("{import}\n"), "", 1);
    for (from, to) in [
        (
            "[train.catcher]\npolicy = \"import\"",
            "[train.catcher]\npolicy = \"q_learning\"",
        ),
        (
            "anneal_updates = 1000000\nmax_steps = 100\ncheck_every = 1000\nstable_checks = 10\nmax_episodes = 1000000",
            "anneal_updates = 10000\nmax_steps = 100\ncheck_every = 100\nstable_checks = 10\nmax_episodes = 3000",
        ),
    ] {
        assert!(s.contains(from), "the fixture no longer has {from}");
        s = s.replacen(from, to, 1);
    }
    s
}

/// How one attempt ended.
#[derive(Debug, PartialEq, Eq)]
enum End {
    Ok,
    Refused,
}

/// Runs the binary with `args` under the caps; `Err` describes a failure.
fn attempt(args: &[&std::ffi::OsStr]) -> Result<End, String> {
    let mut child = Command::new("sh")
        .arg("-c")
        .arg(format!("ulimit -v {MEMORY_CAP_KIB} && exec \"$0\" \"$@\""))
        .arg(env!("CARGO_BIN_EXE_blindspots"))
        .arg("-q")
        .args(args)
        .env("RAYON_NUM_THREADS", "1")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Drained while it runs, so a long message cannot block the child.
    let mut pipe = child.stderr.take().unwrap();
    let drain = std::thread::spawn(move || {
        let mut v = Vec::new();
        let _ = std::io::Read::read_to_end(&mut pipe, &mut v);
        v
    });
    let started = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if started.elapsed() > TIME_CAP {
            let _ = child.kill();
            let _ = child.wait();
            return Err(format!("still running after {} s", TIME_CAP.as_secs()));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let status = child.wait().unwrap();
    let stderr = drain.join().unwrap();
    let err = String::from_utf8_lossy(&stderr);
    if err.len() > MESSAGE_CAP {
        return Err(format!(
            "{} bytes of messages: {}",
            err.len(),
            blindspots::ui::clip(&err, 400)
        ));
    }
    if err.contains("panicked") || err.contains("RUST_BACKTRACE") {
        return Err(format!("panicked: {err}"));
    }
    match status.code() {
        Some(0) => Ok(End::Ok),
        Some(2) if err.contains("error:") || err.contains("error[") => Ok(End::Refused),
        Some(2) => Err(format!("exit 2 without an error message: {err}")),
        other => Err(format!("exit {other:?} (a signal or an abort): {err}")),
    }
}

/// The attempts' tally; failures keep what was tried.
#[derive(Default)]
struct Tally {
    ok: usize,
    refused: usize,
    failed: Vec<String>,
}

impl Tally {
    fn record(&mut self, what: &str, r: Result<End, String>) {
        match r {
            Ok(End::Ok) => self.ok += 1,
            Ok(End::Refused) => self.refused += 1,
            Err(e) => self.failed.push(format!("{what}: {e}")),
        }
    }
    fn tried(&self) -> usize {
        self.ok + self.refused + self.failed.len()
    }
}

/// A scratch folder, removed at the end.
struct Scratch(PathBuf);

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = fs::remove_dir_all(&self.0);
    }
}

/// Values put in place of a setting's value: wrong types, out of range,
/// not finite, huge, empty.
const VALUES: &[&str] = &[
    "\"x\"",
    "-1",
    "0",
    "1",
    "1.5",
    "-0.5",
    "nan",
    "inf",
    "-inf",
    "9223372036854775807",
    "18446744073709551616",
    "2147483648",
    "1e300",
    "[]",
    "true",
    "{ a = 1 }",
];

/// Every generated configuration: one line deleted, one value replaced, a
/// list item repeated, an unknown or repeated key, a truncated, garbled or
/// empty file.
fn configs(base: &str, rng: &mut rand_pcg::Pcg64) -> Vec<(String, Vec<u8>)> {
    let lines: Vec<&str> = base.lines().collect();
    let join = |ls: &[String]| ls.join("\n").into_bytes();
    let mut out = Vec::new();
    for (i, line) in lines.iter().enumerate() {
        let Some((key, value)) = line.split_once(" = ") else {
            continue;
        };
        if line.starts_with('#') {
            continue;
        }
        let mut ls: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
        ls.remove(i);
        out.push((format!("line {}: deleted", i + 1), join(&ls)));
        for v in VALUES {
            let mut ls: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
            ls[i] = format!("{key} = {v}");
            out.push((format!("line {}: {key} = {v}", i + 1), join(&ls)));
        }
        if let Some(items) = value.strip_prefix('[').and_then(|v| v.strip_suffix(']'))
            && let Some(first) = items.split(", ").next()
            && !first.is_empty()
        {
            let mut ls: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
            ls[i] = format!("{key} = [{items}, {first}]");
            out.push((format!("line {}: {key} lists {first} twice", i + 1), join(&ls)));
        }
        let mut ls: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
        ls.insert(i + 1, line.to_string());
        out.push((format!("line {}: {key} twice", i + 1), join(&ls)));
        let mut ls: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
        ls.insert(i + 1, format!("{key}_typo = 1"));
        out.push((format!("line {}: unknown key {key}_typo", i + 1), join(&ls)));
    }
    let bytes = base.as_bytes();
    for _ in 0..20 {
        let at = rng.random_range(0..bytes.len());
        out.push((format!("truncated at byte {at}"), bytes[..at].to_vec()));
    }
    for _ in 0..20 {
        let mut b = bytes.to_vec();
        let at = rng.random_range(0..b.len());
        b[at] = rng.random();
        out.push((format!("byte {at} replaced"), b));
    }
    out.push(("empty".into(), Vec::new()));
    out.push(("not UTF-8".into(), vec![0xff, 0xfe, b's', b'e', b'e', b'd']));
    out.push((
        "nested arrays 100000 deep".into(),
        format!("{base}\nx = {}{}", "[".repeat(100_000), "]".repeat(100_000)).into_bytes(),
    ));
    out.push((
        "a 4 MB string".into(),
        base.replacen("seed = 7", &format!("seed = \"{}\"", "s".repeat(4 << 20)), 1)
            .into_bytes(),
    ));
    out
}

/// Variants of a CSV file: truncated, a field or a byte replaced, a line
/// repeated, dropped or moved, an extra column, empty, binary.
fn csv_variants(text: &str, rng: &mut rand_pcg::Pcg64) -> Vec<(String, Vec<u8>)> {
    let lines: Vec<&str> = text.lines().collect();
    let mut out = Vec::new();
    for _ in 0..6 {
        let at = rng.random_range(0..text.len());
        out.push((format!("truncated at byte {at}"), text.as_bytes()[..at].to_vec()));
    }
    for v in ["nan", "inf", "-1e400", "abc", "", "1e18", "-5"] {
        let i = rng.random_range(0..lines.len());
        let mut ls: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
        let cut = ls[i].rfind(',').unwrap();
        ls[i] = format!("{},{v}", &ls[i][..cut]);
        out.push((
            format!("line {}: last field {v:?}", i + 1),
            ls.join("\n").into_bytes(),
        ));
    }
    for v in ["[0, 0, 25]", "[999, 0, 0]", "[0, 0]", "[a, b, c]", "0, 0, 0"] {
        let i = rng.random_range(0..lines.len());
        let mut ls: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
        let end = ls[i].find(']').map_or(0, |e| e + 1);
        ls[i] = format!("{v}{}", &ls[i][end..]);
        out.push((format!("line {}: state {v}", i + 1), ls.join("\n").into_bytes()));
    }
    let i = rng.random_range(0..lines.len());
    let mut ls: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
    ls.insert(i, ls[i].clone());
    out.push((format!("line {} twice", i + 1), ls.join("\n").into_bytes()));
    let mut ls = ls.clone();
    ls.remove(i);
    ls.remove(i);
    out.push((format!("line {} dropped", i + 1), ls.join("\n").into_bytes()));
    let mut ls: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
    ls.reverse();
    out.push(("lines reversed".into(), ls.join("\n").into_bytes()));
    let ls: Vec<String> = lines.iter().map(|l| format!("{l},1")).collect();
    out.push(("an extra column".into(), ls.join("\n").into_bytes()));
    out.push(("empty".into(), Vec::new()));
    out.push(("binary".into(), (0..4096).map(|_| rng.random()).collect()));
    out
}

#[test]
fn bad_input_of_every_kind_exits_0_or_2_with_a_message_never_a_crash_or_hang() {
    let started = Instant::now();
    let dir = std::env::temp_dir().join(format!("blindspots-fuzz-{}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    let scratch = Scratch(dir.clone());
    let mut rng = rand_pcg::Pcg64::seed_from_u64(20261218);
    let base = base_config();
    let cfg = dir.join("pipeline.toml");
    let data = dir.join("data");
    let os = |s: &Path| s.as_os_str().to_owned();
    let run_args = |cfg: &Path| -> Vec<std::ffi::OsString> {
        vec![
            "--config".into(),
            os(cfg),
            "--data".into(),
            os(&data),
            "--lock-timeout".into(),
            "5".into(),
            "run".into(),
        ]
    };
    let go = |args: &[std::ffi::OsString]| attempt(&args.iter().map(|a| a.as_os_str()).collect::<Vec<_>>());

    // The base study runs.
    fs::write(&cfg, &base).unwrap();
    assert_eq!(go(&run_args(&cfg)), Ok(End::Ok));

    let mut configs_tally = Tally::default();
    let learning = learning_config();
    for (what, text) in configs(&learning, &mut rng) {
        fs::write(&cfg, &text).unwrap();
        configs_tally.record(&format!("config, {what}"), go(&run_args(&cfg)));
    }

    // Configuration paths that are no TOML file.
    for path in [Path::new("/dev/zero"), dir.as_path(), &dir.join("missing.toml")] {
        configs_tally.record(&format!("--config {}", path.display()), go(&run_args(path)));
    }

    // Imported files, each in place of the authors' catcher files.
    let mut inputs_tally = Tally::default();
    let reference = repo().join("reference/authors/catcher");
    for (name, original) in [
        ("Q.csv", reference.join("source/Q.csv")),
        ("state_counts.csv", reference.join("visits/state_counts.csv")),
    ] {
        let text = fs::read_to_string(&original).unwrap();
        for (what, bytes) in csv_variants(&text, &mut rng) {
            let file = dir.join(format!("fuzzed-{name}"));
            fs::write(&file, &bytes).unwrap();
            let c = base.replacen(original.to_str().unwrap(), file.to_str().unwrap(), 1);
            assert_ne!(c, base);
            fs::write(&cfg, c).unwrap();
            inputs_tally.record(&format!("{name}, {what}"), go(&run_args(&cfg)));
        }
    }

    // Damaged tables and records in the data folder: a rerun mends them.
    fs::write(&cfg, &base).unwrap();
    let mut files = Vec::new();
    let mut stack = vec![data.clone()];
    while let Some(d) = stack.pop() {
        for e in fs::read_dir(&d).unwrap().flatten() {
            if e.path().is_dir() {
                stack.push(e.path());
            } else if !e.file_name().to_string_lossy().starts_with("lock") {
                files.push(e.path());
            }
        }
    }
    files.sort();
    for _ in 0..30 {
        let f = &files[rng.random_range(0..files.len())];
        let mut bytes = fs::read(f).unwrap_or_default();
        let what = if bytes.is_empty() || rng.random_bool(0.3) {
            bytes.truncate(bytes.len() / 2);
            "truncated"
        } else {
            for _ in 0..8 {
                let at = rng.random_range(0..bytes.len());
                bytes[at] = rng.random();
            }
            "8 bytes replaced"
        };
        fs::write(f, &bytes).unwrap();
        let r = go(&run_args(&cfg));
        inputs_tally.record(&format!("{}: {what}", f.display()), r);
    }

    // predict: damaged, mistyped and off-lattice state tables.
    use arrow_array::{ArrayRef, Float64Array, Int64Array, StringArray};
    assert_eq!(go(&run_args(&cfg)), Ok(End::Ok));
    let states = dir.join("states.parquet");
    let out = dir.join("predictions.parquet");
    let lattice = |n: i64| Int64Array::from_iter_values((0..200).map(move |i| (i * 7 % n) * 50));
    let good: Vec<(&str, ArrayRef)> = vec![
        ("player_x", Arc::new(lattice(10))),
        ("fruit_x", Arc::new(lattice(10))),
        ("fruit_y", Arc::new(lattice(9))),
    ];
    common::write_arrow(&states, &good);
    let good_bytes = fs::read(&states).unwrap();
    let mut tables: Vec<(String, Vec<u8>)> = Vec::new();
    for _ in 0..10 {
        let at = rng.random_range(0..good_bytes.len());
        tables.push((format!("truncated at byte {at}"), good_bytes[..at].to_vec()));
        let mut b = good_bytes.clone();
        for _ in 0..4 {
            let at = rng.random_range(0..b.len());
            b[at] = rng.random();
        }
        tables.push(("4 bytes replaced".into(), b));
    }
    let variants: Vec<(&str, Vec<(&str, ArrayRef)>)> = vec![
        ("a string column", {
            let mut v = good.clone();
            v[0] = (
                "player_x",
                Arc::new(StringArray::from_iter_values((0..200).map(|i| i.to_string()))),
            );
            v
        }),
        ("a column missing", good[..2].to_vec()),
        ("off the lattice", {
            let mut v = good.clone();
            v[2] = (
                "fruit_y",
                Arc::new(Float64Array::from_iter_values((0..200).map(|i| i as f64 * 3.3))),
            );
            v
        }),
        ("not finite", {
            let mut v = good.clone();
            v[1] = (
                "fruit_x",
                Arc::new(Float64Array::from_iter_values(
                    (0..200).map(|i| [f64::NAN, f64::INFINITY, -1e18, 0.0][i % 4]),
                )),
            );
            v
        }),
        ("no rows", good.iter().map(|(n, a)| (*n, a.slice(0, 0))).collect()),
    ];
    for (what, columns) in &variants {
        common::write_arrow(&states, columns);
        tables.push((what.to_string(), fs::read(&states).unwrap()));
    }
    for (what, bytes) in &tables {
        fs::write(&states, bytes).unwrap();
        for extra in [None, Some("--allow-unknown")] {
            let mut args = run_args(&cfg);
            args.pop();
            for a in [
                "predict",
                "--model",
                "domain=catcher/oracle=lenient/type=R-AM/method=ds",
                "--run",
                "1",
                "--budget",
                "250",
            ] {
                args.push(a.into());
            }
            args.extend(["--states".into(), os(&states), "--out".into(), os(&out)]);
            args.extend(extra.map(Into::into));
            inputs_tally.record(&format!("predict, states {what} {extra:?}"), go(&args));
        }
    }
    drop(scratch);

    let secs = started.elapsed().as_secs_f64();
    eprintln!(
        "fuzz: {} configs ({} exit 2, {} exit 0), {} bad inputs ({} exit 2, {} exit 0), {secs:.0} s",
        configs_tally.tried(),
        configs_tally.refused,
        configs_tally.ok,
        inputs_tally.tried(),
        inputs_tally.refused,
        inputs_tally.ok,
    );
    let failed: Vec<&String> = configs_tally.failed.iter().chain(&inputs_tally.failed).collect();
    assert!(
        failed.is_empty(),
        "{} attempts failed:\n{failed:#?}",
        failed.len()
    );
    assert!(
        configs_tally.tried() >= 300,
        "only {} configs",
        configs_tally.tried()
    );
    // The generator reaches both outcomes: it is not all refusals.
    assert!(configs_tally.ok > 0 && configs_tally.refused > 0);
    assert!(inputs_tally.ok > 0 && inputs_tally.refused > 0);
}
