//! The command line: global options, `run`, `status`, `dag`, `tables`, `gc`, and one
//! subcommand per stage, generated from the pipeline's stage list.
//!
//! This module (with `main.rs`) is the only one that knows clap. It turns
//! arguments into a [`Selection`] and calls the runner; it computes nothing.

use std::ffi::OsString;
use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::{ArgMatches, Args, Command, FromArgMatches};

use crate::pipeline::{DagFormat, Pipeline, PipelineConfig, Selection, Session};
use crate::ui::{Ui, Verbosity};

/// `print!`/`println!` to stdout that end the process quietly when stdout
/// is closed, as when piped into `head`, instead of panicking: with exit 0,
/// or with the code a command set before printing ([`EXIT_ON_CLOSED_OUT`]).
/// Any other write error (a full disk) is an error, exit 2.
macro_rules! out {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        if let Err(e) = write!(std::io::stdout(), $($t)*) {
            stdout_failed(&e);
        }
    }};
}

/// Ends the process after a failed write to stdout: quietly when the
/// reader went away (a closed pipe), else with the error and exit 2.
pub(crate) fn stdout_failed(e: &std::io::Error) -> ! {
    if e.kind() == std::io::ErrorKind::BrokenPipe {
        std::process::exit(EXIT_ON_CLOSED_OUT.load(std::sync::atomic::Ordering::Relaxed));
    }
    // Not eprintln!, which panics when stderr fails too (a full disk under
    // `> log 2>&1`).
    use std::io::Write as _;
    let _ = writeln!(std::io::stderr(), "error: cannot write to standard output: {e}");
    std::process::exit(Exit::Error.code().into())
}

/// The exit code when stdout closes under a command: `status` sets its own
/// (1 when stale) before it prints, so `status -v | head` keeps it.
static EXIT_ON_CLOSED_OUT: std::sync::atomic::AtomicI32 = std::sync::atomic::AtomicI32::new(0);
macro_rules! outln {
    ($($t:tt)*) => {
        out!("{}\n", format_args!($($t)*))
    };
}

/// How a command ended; its discriminant is the process's exit code.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Exit {
    /// Done (and, for `status`, everything fresh).
    Success = 0,
    /// `status` found stale partitions.
    Stale = 1,
    /// The command failed (bad input, a stage error), or its arguments did
    /// not parse.
    Error = 2,
}

impl Exit {
    pub fn code(self) -> u8 {
        self as u8
    }
}

impl From<Exit> for std::process::ExitCode {
    fn from(e: Exit) -> Self {
        std::process::ExitCode::from(e.code())
    }
}

#[derive(Args, Debug)]
struct Global {
    /// The study's configuration file
    #[arg(long, global = true, value_name = "PATH", default_value = "pipeline.toml")]
    config: PathBuf,
    /// The folder all tables and manifest records are written to (one study's: a folder
    /// another kind of study wrote is refused), relative to the working folder. By default
    /// data for pipeline.toml, data-<file stem> for another paper config (data-quick for
    /// studies/quick.toml), and for a feedback study data-<its config's folder name>, or
    /// data-<its file stem> for a config in the working folder
    #[arg(long, global = true, value_name = "DIR", default_value = "data")]
    data: PathBuf,
    /// Override a setting of the config file, e.g. --set model.n_configs=5 or
    /// --set model.calibration=nearest (repeatable; checked like the file)
    #[arg(long = "set", global = true, value_name = "KEY=VALUE", value_parser = parse_filter)]
    sets: Vec<(String, String)>,
    /// Seconds that `run`, a stage's command or `gc` waits for a partition or the folder
    /// another blindspots process holds before giving up with an error (naming the holder's
    /// pid for a partition; the folder is held by every run at once)
    #[arg(long, global = true, value_name = "SECONDS", allow_negative_numbers = true, default_value_t = crate::pipeline::LOCK_TIMEOUT.as_secs())]
    lock_timeout: u64,
    /// Refuse a run (`run`, or a stage's command) whose memory estimate exceeds this (e.g. 4G,
    /// 512M, 2.5GiB; `off` checks nothing); by default 80% of the machine's memory
    #[arg(long, global = true, value_name = "SIZE", default_value = "auto", value_parser = parse_memory)]
    max_memory: MaxMemory,
    /// Print only warnings and errors
    #[arg(short, long, global = true, conflicts_with = "verbose")]
    quiet: bool,
    /// More detail: every partition as it runs and why others are stale (run, status), what each table holds (tables), every file (gc)
    #[arg(short, long, global = true)]
    verbose: bool,
}

#[derive(Args, Debug)]
struct PartitionArgs {
    /// Only partitions with this key=value (e.g. domain=catcher; a feedback study: method=ds); repeatable: values of one key are alternatives (-p type=R-A -p type=C), different keys must all match
    #[arg(long = "partition", short = 'p', value_name = "KEY=VALUE", value_parser = parse_filter)]
    filters: Vec<(String, String)>,
    /// Rerun the selected partitions even when they are fresh
    #[arg(long)]
    force: bool,
    /// When a partition fails, go on with every partition that does not read
    /// it, and fail at the end naming each failure (as `make -k`)
    #[arg(long, short = 'k')]
    keep_going: bool,
    /// Run only the selected stage(s): refuse, exit 1, when a partition they
    /// read from is stale, instead of running it first
    #[arg(long)]
    single: bool,
    /// With --single (implied): the data folder holds only what the selection
    /// reads and their records (a cluster job without a shared filesystem,
    /// its inputs downloaded), so those are checked against their records
    /// and settings, but what they read in turn is not looked for
    #[arg(long)]
    isolated: bool,
    /// List what would run, per stage (with -v, every partition), and run nothing
    #[arg(long, short = 'n')]
    dry_run: bool,
}

/// A shardable stage's sharded runs (one partition as several jobs).
#[derive(Args, Debug)]
struct ShardArgs {
    /// Compute only shard K of N of each selected partition (0-based), into
    /// <data>/_shards/; implies --single. `--merge N` then makes the tables
    #[arg(long, value_name = "K/N", value_parser = parse_shard, conflicts_with_all = ["merge", "force"])]
    shard: Option<(u32, u32)>,
    /// Make each selected partition's tables from its N shards (each must be
    /// what the current inputs make), byte-identical to an unsharded run,
    /// and remove the shards; implies --single
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=10_000))]
    merge: Option<u32>,
}

fn parse_shard(s: &str) -> Result<(u32, u32), String> {
    let bad = || format!("expected K/N with 0 <= K < N <= 10000 (e.g. 3/10), got `{s}`");
    let (k, n) = s.split_once('/').ok_or_else(bad)?;
    let (k, n): (u32, u32) = (k.parse().map_err(|_| bad())?, n.parse().map_err(|_| bad())?);
    if k >= n || n > 10_000 {
        return Err(bad());
    }
    Ok((k, n))
}

#[derive(Args, Debug)]
struct RunArgs {
    /// Run this stage's stale partitions, after the stale partitions of
    /// earlier stages they read from (with --single: this stage only)
    #[arg(long, value_name = "STAGE")]
    stage: Option<String>,
    /// With --stage: also run every stage downstream of it
    #[arg(long, requires = "stage")]
    downstream: bool,
    #[command(flatten)]
    partitions: PartitionArgs,
}

#[derive(Args, Debug)]
struct StatusArgs {
    /// Print a JSON array of {stage, partition, fresh, reasons}
    #[arg(long)]
    json: bool,
}

#[derive(Args, Debug)]
struct TablesArgs {
    /// Print a JSON array of {table, stage, doc, keys, partitions, written, rows, bytes, unreadable, unreadable_files,
    /// altered_files (not what their run recorded), stray_files (Parquet files of no partition, which a glob over
    /// the table's folder reads too), glob (relative to --data), schema_keys, columns: [{name, type, nullable}]}
    #[arg(long)]
    json: bool,
}

#[derive(Args, Debug)]
struct SnakefileArgs {
    /// Write the Snakefile here instead of to stdout (a new or regular file: never one under --data,
    /// the config file or a file the study reads)
    #[arg(long, value_name = "PATH")]
    out: Option<PathBuf>,
    /// The program the jobs call [default: this one, by its absolute path]
    #[arg(long, value_name = "PATH")]
    program: Option<PathBuf>,
    /// For a cluster without a shared filesystem: the tables travel through
    /// Snakemake's default storage provider (S3, say; run it with
    /// --shared-fs-usage none), each job runs --isolated on its downloaded
    /// inputs, and --data must be a relative path (the objects' names)
    #[arg(long)]
    storage: bool,
}

#[derive(Args, Debug)]
struct GcArgs {
    /// List what would be removed (with -v, every file), and remove nothing
    #[arg(long, short = 'n')]
    dry_run: bool,
}

#[derive(Args, Debug)]
struct DagArgs {
    /// Output format
    #[arg(long, value_enum, default_value_t = DagArg::Mermaid)]
    format: DagArg,
}

/// `dag --format`: the pipeline's [`DagFormat`]s.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum DagArg {
    Mermaid,
    Dot,
}

impl From<DagArg> for DagFormat {
    fn from(a: DagArg) -> Self {
        match a {
            DagArg::Mermaid => DagFormat::Mermaid,
            DagArg::Dot => DagFormat::Dot,
        }
    }
}

/// `--max-memory`: a size, the default share of the machine's memory, or
/// no check.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum MaxMemory {
    Auto,
    Off,
    Bytes(u64),
}

impl MaxMemory {
    /// The limit in bytes; `Auto` is 80% of MemTotal (no check where
    /// /proc/meminfo cannot be read).
    fn bytes(self) -> Option<u64> {
        match self {
            MaxMemory::Off => None,
            MaxMemory::Bytes(b) => Some(b),
            MaxMemory::Auto => crate::ui::total_memory().map(|b| b / 10 * 8),
        }
    }
}

/// `4G`, `512M`, `2.5GiB`, `1e9` (bytes; K, M, G and T are powers of 1024),
/// `auto` or `off`.
fn parse_memory(s: &str) -> Result<MaxMemory, String> {
    let t = s.trim();
    match t.to_ascii_lowercase().as_str() {
        "auto" => return Ok(MaxMemory::Auto),
        "off" | "none" => return Ok(MaxMemory::Off),
        _ => {}
    }
    let lower = t.to_ascii_lowercase();
    let body = lower.trim_end_matches("ib").trim_end_matches('b');
    let (num, unit) = match body.char_indices().last() {
        Some((i, c)) if "kmgt".contains(c) => (&body[..i], c),
        _ => (body, ' '),
    };
    let power = match unit {
        'k' => 1,
        'm' => 2,
        'g' => 3,
        't' => 4,
        _ => 0,
    };
    match num.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(MaxMemory::Bytes(
            (v * 1024f64.powi(power)).min(u64::MAX as f64) as u64,
        )),
        _ => Err(format!(
            "expected a size such as 4G, 512M or 2.5GiB (or auto, off), got `{s}`"
        )),
    }
}

fn parse_filter(s: &str) -> Result<(String, String), String> {
    match s.split_once('=') {
        Some((k, v)) if !k.is_empty() && !v.is_empty() => Ok((k.to_string(), v.to_string())),
        _ => Err(format!(
            "expected KEY=VALUE (e.g. -p domain=catcher, --set model.n_configs=5), got `{s}`"
        )),
    }
}

/// Arguments of `blindspots predict`.
#[derive(Args, Debug)]
pub struct PredictArgs {
    /// The model partition, e.g. domain=catcher/oracle=strict/type=R-AM/method=ds (a feedback
    /// study: method=ds)
    #[arg(long, value_name = "PARTITION")]
    pub model: String,
    /// The run whose model to use
    #[arg(long, allow_negative_numbers = true)]
    pub run: i32,
    /// The budget whose model to use
    #[arg(long, allow_negative_numbers = true)]
    pub budget: i32,
    /// A table of states, Parquet or CSV (by the .csv ending): one numeric column per state
    /// component (a feedback study: per feature of input.features)
    #[arg(long, value_name = "PATH")]
    pub states: PathBuf,
    /// Where to write the predictions (Parquet, or CSV when the name ends in .csv): row, the state components (Int64 for integer
    /// input columns, Float64 for float ones), valid, sim_state_id, p_blind, blind_spot (a
    /// feedback study: row, the key column if any, the features, valid, p_blind, blind_spot).
    /// A new file or a regular file of yours: never the --states table, a file under --data, the
    /// config file, a file the study reads (a Q table, a feedback log), or a device
    #[arg(long, value_name = "PATH")]
    pub out: PathBuf,
    /// Accept rows that are no state of the simulator (off its lattice, not finite, or empty; a feedback
    /// study: a feature empty, not finite, or beyond the least or greatest value of the states
    /// file's): they get valid = false, p_blind null and
    /// blind_spot = true (ask for help), and in the paper's study sim_state_id = -1, instead of
    /// an error naming the first such row
    #[arg(long)]
    pub allow_unknown: bool,
}

/// Arguments of `blindspots compare`.
#[derive(Args, Debug)]
pub struct CompareArgs {
    /// The data folder of the other study (its report must have run)
    #[arg(value_name = "OTHER_DATA")]
    pub other: PathBuf,
    /// The other study's column heading [default: its folder's name]
    #[arg(long, value_name = "NAME")]
    pub label: Option<String>,
    /// This study's column heading
    #[arg(long, value_name = "NAME", default_value = "ours")]
    pub ours: String,
    /// Write the Markdown here instead of to stdout (a new or regular file: never one under --data,
    /// the config file or a file the study reads)
    #[arg(long, value_name = "PATH")]
    pub out: Option<PathBuf>,
}

/// The `predict` command's implementation, supplied by the study.
pub type PredictFn<C> = fn(&C, &std::path::Path, &Ui, &PredictArgs) -> anyhow::Result<Exit>;
/// The `compare` command's implementation, supplied by the study.
pub type CompareFn<C> = fn(&C, &std::path::Path, &Ui, &CompareArgs) -> anyhow::Result<Exit>;

/// Study-specific commands beyond the stages; `None` leaves one out.
pub struct Extras<C> {
    pub predict: Option<PredictFn<C>>,
    pub compare: Option<CompareFn<C>>,
    /// The commands of the other kind of study, and what to say of one
    /// given here (whose they are), in place of clap's nearest-name tip.
    pub elsewhere: (Vec<String>, &'static str),
}

impl<C> Default for Extras<C> {
    fn default() -> Self {
        Extras {
            predict: None,
            compare: None,
            elsewhere: (Vec::new(), ""),
        }
    }
}

fn build<C: PipelineConfig>(pipeline: &Pipeline<C>, about: &'static str, extras: &Extras<C>) -> Command {
    let mut cmd = Global::augment_args(
        Command::new(pipeline.program())
            .about(about)
            .version(env!("CARGO_PKG_VERSION"))
            .subcommand_required(true)
            .arg_required_else_help(true),
    )
    .mut_arg("data", |a| a.default_value(pipeline.default_data()));
    cmd = cmd
        .subcommand(RunArgs::augment_args(Command::new("run").about(
            "Run every stale partition in data-flow order (or one stage with --stage)",
        )))
        .subcommand(StatusArgs::augment_args(Command::new("status").about(
            "Say which partitions are stale and why, grouped by stage and reason (-v: every partition; -q: nothing, only the exit code); exit 0 when all are fresh, 1 otherwise",
        )))
        .subcommand(DagArgs::augment_args(
            Command::new("dag").about("Print the stage graph (Mermaid or Graphviz DOT)"),
        ))
        .subcommand(TablesArgs::augment_args(Command::new("tables").about(
            "List every table: the stage that writes it, its partitions (written of all), rows, size, and the glob to read it (-v: what it holds)",
        )))
        .subcommand(SnakefileArgs::augment_args(
            Command::new("snakefile")
                .about("Write the pipeline as a Snakemake workflow: one rule per stage, one job per partition")
                .long_about(
                    "Write the pipeline as a Snakemake workflow, for a cluster scheduler: one rule per stage, \
                     one job per partition (its keys are the wildcards), the same graph as `dag`. A job's \
                     inputs are the tables of the partitions it reads, their manifest records and the files \
                     it imports; its outputs are its tables, its record and (for a report) its folder. It \
                     runs `STAGE --single -p key=value`, so the manifest decides whether there is work (a \
                     fresh partition returns at once), and then touches its outputs for Snakemake's mtime \
                     rule (they are marked update(), so Snakemake keeps them for the job). Each rule \
                     declares threads (`--config threads=N`, default 4, for the stages that spread a \
                     partition over threads, else 1) and mem_mb from the stage's own estimate. The --config, \
                     --data and --set given here are passed to every job: run Snakemake from this folder. \
                     With --storage (no shared filesystem) the tables travel through Snakemake's default \
                     storage provider and each job runs --isolated on its downloaded inputs.",
                ),
        ))
        .subcommand(GcArgs::augment_args(
            Command::new("gc")
                .about("Remove what the config would not write: stray files in table folders, partitions it no longer has")
                .long_about(
                    "Remove what the config would not write: files in a table's or a stage's folder that no \
                     current partition wrote (a stray part-1.parquet, the tables of a dropped domain), the \
                     manifest records of partitions the config no longer has and the outputs they list, then \
                     the folders left empty, and the temporary files a killed write left. Nothing else under \
                     --data is touched, and links are removed as links. It waits while a run writes the \
                     folder (so no write is in progress while it looks; a run waits for it too); --dry-run \
                     lists what would go.",
                ),
        ));
    for (i, stage) in pipeline.stages().iter().enumerate() {
        let reads: Vec<&str> = pipeline.read_tables(i).iter().map(|t| t.name).collect();
        let writes: Vec<&str> = stage.writes().iter().map(|t| t.name).collect();
        let keys = crate::pipeline::keys_label(stage.partition_keys());
        let mut written = if writes.is_empty() {
            String::new()
        } else {
            format!(
                "{} (under DIR/<table>/<partition>/part-0.parquet)",
                writes.join(", ")
            )
        };
        if !stage.files_about().is_empty() {
            if !written.is_empty() {
                written.push_str("; ");
            }
            written.push_str(&format!("under DIR/{}/: {}", stage.name(), stage.files_about()));
        }
        if written.is_empty() {
            written.push('-');
        }
        let long = format!(
            "{}\n\nPartitions: {keys}\nReads: {}\nWrites: {written}\n\n\
             Runs the stage's stale partitions, after the stale partitions of earlier stages they read \
             from (as `dvc repro STAGE`); --single runs this stage only and refuses while what it reads is stale.",
            stage.about(),
            if reads.is_empty() {
                "-".into()
            } else {
                reads.join(", ")
            },
        );
        let mut sub = PartitionArgs::augment_args(Command::new(stage.name()));
        if stage.shardable() {
            sub = ShardArgs::augment_args(sub);
        }
        // `about` after `augment_args`, which would otherwise put the
        // structs' doc comments in its place.
        cmd = cmd.subcommand(sub.about(stage.about()).long_about(long));
    }
    if extras.predict.is_some() {
        // `about` after `augment_args`, which would otherwise put the
        // struct's doc comment in its place.
        let predict = PredictArgs::augment_args(Command::new("predict"))
            .about("Predict blind spots for a table of states with a fitted, calibrated model")
            .long_about(
                "Predict blind spots for a table of states with a fitted, calibrated model.\n\n\
                 Reads the model partition's `models`, `forest` and `thresholds` tables under --data, and a\n\
                 table (Parquet, or CSV by the .csv ending) with one numeric column per state component\n\
                 (Catcher: player_x, fruit_x, fruit_y; FlappyBird: next_pipe_bottom_y,\n\
                 next_pipe_dist_to_player, next_pipe_top_y, player_vel, player_y); other columns are\n\
                 ignored. In a feedback study (study = \"feedback\") one numeric column per feature of\n\
                 input.features.\n\
                 Writes P(blind spot) and the decision (ask for help when P >= threshold) per state to --out\n\
                 (Parquet, or CSV when its name ends in .csv).",
            );
        cmd = cmd.subcommand(predict);
    }
    if extras.compare.is_some() {
        let compare = CompareArgs::augment_args(Command::new("compare"))
            .about("Put another study's Tables 2 and 3 beside this one's and the paper's")
            .long_about(
                "Put another study's Tables 2 and 3 beside this one's and the paper's.\n\n\
                 Reads the report tables (report/table2.parquet, report/table3.parquet) of this study\n\
                 (its report must be fresh) and of OTHER_DATA (its tables must be those its report run\n\
                 recorded), and prints Markdown: per domain, every\n\
                 cell as ours, the other study's and the paper's value, then the cells where a study\n\
                 differs from the paper by more than max(0.05, 2 standard errors) for F1 (5 and 2 SE\n\
                 for reward, 5 points and 2 SE for % queries). For example, our policies beside the\n\
                 authors' Q tables:\n\n  \
                 blindspots --data data compare data-authors --label \"authors' tables\"",
            );
        cmd = cmd.subcommand(compare);
    }
    // The other kind of study's own commands, so that a user reading this
    // help learns they exist and how to reach them.
    let own: Vec<String> = cmd.get_subcommands().map(|s| s.get_name().to_string()).collect();
    let other: Vec<&str> = extras
        .elsewhere
        .0
        .iter()
        .filter(|n| !own.contains(n))
        .map(String::as_str)
        .collect();
    if !other.is_empty() {
        cmd = cmd.after_help(format!(
            "These are the commands of the study --config names. {} {} of {}: run them with --config naming such a file (its `--help` lists them).",
            other.iter().map(|n| format!("`{n}`")).collect::<Vec<_>>().join(", "),
            if other.len() == 1 { "is a command" } else { "are commands" },
            extras.elsewhere.1
        ));
    }
    cmd
}

/// The names of the extra commands `extras` adds.
fn extra_names<C>(extras: &Extras<C>) -> Vec<&'static str> {
    let mut v: Vec<&'static str> = extras.predict.map(|_| "predict").into_iter().collect();
    v.extend(extras.compare.map(|_| "compare"));
    v
}

/// Parses `args` and runs the command; errors are printed as their anyhow
/// chain.
pub fn main_with<C: PipelineConfig>(
    pipeline: &Pipeline<C>,
    about: &'static str,
    extras: &Extras<C>,
    args: impl IntoIterator<Item = OsString>,
) -> Exit {
    if let Some(s) = pipeline
        .stages()
        .iter()
        .find(|s| extra_names(extras).contains(&s.name()))
    {
        crate::ui::to_stderr(&format!("error: stage name `{}` is taken by a command", s.name()));
        return Exit::Error;
    }
    let matches = match build(pipeline, about, extras).try_get_matches_from(args) {
        Ok(m) => m,
        Err(e) => {
            if e.kind() == clap::error::ErrorKind::InvalidSubcommand
                && let Some(clap::error::ContextValue::String(name)) =
                    e.get(clap::error::ContextKind::InvalidSubcommand)
                && extras.elsewhere.0.contains(name)
            {
                crate::ui::to_stderr(&format!("error: `{name}` is a command of {}", extras.elsewhere.1));
                return Exit::Error;
            }
            let _ = e.print();
            return if e.use_stderr() {
                Exit::Error
            } else {
                Exit::Success
            };
        }
    };
    let ended = dispatch(pipeline, extras, &matches);
    // What is still buffered must reach stdout too, or the command failed
    // (a command that failed already says why).
    if let Err(e) = std::io::Write::flush(&mut std::io::stdout())
        && ended.is_ok()
    {
        stdout_failed(&e);
    }
    match ended {
        Ok(code) => code,
        Err(e) if e.is::<crate::pipeline::UpstreamStale>() => {
            crate::ui::to_stderr(&format!("refused: {e}"));
            Exit::Stale
        }
        Err(e) => {
            crate::ui::to_stderr(&format!("error: {e:#}"));
            Exit::Error
        }
    }
}

/// `tables` for people: one aligned line per table (with -v, its
/// description under it).
fn print_tables(rows: &[crate::pipeline::TableInfo], data: &std::path::Path, verbose: bool) {
    let name_w = rows.iter().map(|r| r.table.len()).max().unwrap_or(5).max(5);
    let stage_w = rows.iter().map(|r| r.stage.len()).max().unwrap_or(5).max(5);
    outln!(
        "{:name_w$}  {:stage_w$}  {:>10}  {:>12}  {:>9}  read with",
        "table",
        "stage",
        "partitions",
        "rows",
        "size"
    );
    for r in rows {
        let unreadable = match r.unreadable {
            0 => String::new(),
            n => format!(
                "  ({n} unreadable{})",
                if verbose { "" } else { ": -v names them" }
            ),
        };
        let altered = match r.altered_files.len() {
            0 => String::new(),
            n => format!(
                "  ({n} not what {} run recorded{})",
                if n == 1 { "its" } else { "their" },
                if verbose {
                    ""
                } else {
                    ": -v names them, `status` says why"
                }
            ),
        };
        let stray = match r.stray_files.len() {
            0 => String::new(),
            n => format!(
                "  ({} of no partition, which a glob over the table's folder reads too: {}`gc` removes {})",
                crate::ui::count(n, "file"),
                if verbose { "" } else { "-v names them, " },
                if n == 1 { "it" } else { "them" }
            ),
        };
        let per = if r.schema_keys.is_empty() {
            String::new()
        } else {
            format!(
                "  (columns differ by {}: one at a time)",
                r.schema_keys.join(" × ")
            )
        };
        outln!(
            "{:name_w$}  {:stage_w$}  {:>10}  {:>12}  {:>9}  {}{per}{unreadable}{altered}{stray}",
            r.table,
            r.stage,
            format!("{}/{}", r.written, r.partitions),
            r.rows,
            crate::pipeline::human_bytes(r.bytes),
            data.join(&r.glob).display()
        );
        if verbose {
            outln!("{:name_w$}  {}", "", r.doc);
            for (file, why) in &r.unreadable_files {
                let path = data.join(file).display().to_string();
                // The reason names the file already, mostly.
                let said = if why.contains(&path) {
                    why.clone()
                } else {
                    format!("{path}: {why}")
                };
                outln!("{:name_w$}  unreadable: {said}", "");
            }
            for file in &r.altered_files {
                outln!(
                    "{:name_w$}  not what its run recorded: {}",
                    "",
                    data.join(file).display()
                );
            }
            for file in &r.stray_files {
                outln!("{:name_w$}  of no partition: {}", "", data.join(file).display());
            }
        }
    }
    let total: u64 = rows.iter().map(|r| r.bytes).sum();
    outln!(
        "{} tables, {} on disk{}",
        rows.len(),
        crate::pipeline::human_bytes(total),
        if verbose {
            ""
        } else {
            " (`tables -v` says what each holds)"
        }
    );
}

/// `gc`: lists (at most 10 paths without -v) and, unless `dry_run`,
/// removes what the config would not write.
fn gc<C: PipelineConfig>(
    session: &Session<'_, C>,
    ui: &Ui,
    dry_run: bool,
    verbose: bool,
) -> anyhow::Result<Exit> {
    // No run may write while the garbage is found and removed: a run's
    // outputs are not in its record until it ends.
    let held = session.hold_for_gc(dry_run)?;
    session.refuse_foreign_files()?;
    let garbage = session.garbage();
    let n = garbage.files.len();
    // Without the lock (no manifest folder) nothing is removed: nothing
    // there is the tool's, and a run may be starting.
    if !session.data.exists() {
        ui.info(&format!(
            "nothing to remove: {} does not exist (nothing was written there)",
            session.data.display()
        ));
        return Ok(Exit::Success);
    }
    if n == 0 || held.is_none() {
        ui.info("nothing to remove: every file under the data folder's tables and records is the config's");
        return Ok(Exit::Success);
    }
    let verb = if dry_run { "would remove" } else { "remove" };
    let shown = if verbose { n } else { n.min(10) };
    for f in &garbage.files[..shown] {
        outln!("{verb}  {}", f.display());
    }
    if shown < n {
        outln!(
            "{:width$}  … and {} more (-v lists them)",
            "",
            n - shown,
            width = verb.len()
        );
    }
    let (files, size) = (
        crate::ui::count(n, "file"),
        crate::pipeline::human_bytes(garbage.bytes),
    );
    if dry_run {
        outln!("{files} ({size}) would be removed; run `gc` without --dry-run to remove them");
    } else {
        let folders = garbage.remove(&session.data)?;
        ui.info(&format!(
            "removed {files} ({size}) and {}",
            crate::ui::count(folders, "empty folder")
        ));
    }
    Ok(Exit::Success)
}

fn dispatch<C: PipelineConfig>(
    pipeline: &Pipeline<C>,
    extras: &Extras<C>,
    m: &ArgMatches,
) -> anyhow::Result<Exit> {
    let global = Global::from_arg_matches(m)?;
    let (name, sub) = m.subcommand().expect("subcommand_required");
    if name == "dag" {
        let args = DagArgs::from_arg_matches(sub)?;
        out!("{}", pipeline.dag(args.format.into()));
        return Ok(Exit::Success);
    }
    let ui = Ui::new(if global.quiet {
        Verbosity::Quiet
    } else if global.verbose {
        Verbosity::Verbose
    } else {
        Verbosity::Normal
    });
    let cfg: C = crate::config::load_with_sets(&global.config, &global.sets, C::finish)?;
    // The commands that write a file of the user's choosing never write
    // over the study's own inputs or into its data folder.
    let guard_out = |out: &std::path::Path| {
        crate::pipeline::check_out(out, &global.data, &global.config, &pipeline.external_files(&cfg))
    };
    if global.data.exists() && !global.data.is_dir() {
        bail!("--data {}: not a folder", global.data.display());
    }
    let session = Session {
        pipeline,
        cfg: &cfg,
        data: global.data.clone(),
        ui: &ui,
        lock_timeout: std::time::Duration::from_secs(global.lock_timeout),
    };
    // Every command that reads the data folder refuses the other kind of
    // study's (`dag` reads none).
    session.claim_data(false)?;
    if let ("predict", Some(predict)) = (name, extras.predict) {
        let args = PredictArgs::from_arg_matches(sub)?;
        let target = crate::pipeline::out_target(&args.out)?;
        if args.states.canonicalize().is_ok_and(|s| s == target) {
            bail!(
                "--out {}: is the --states table; write the predictions elsewhere",
                args.out.display()
            );
        }
        guard_out(&args.out)?;
        return predict(&cfg, &global.data, &ui, &args);
    }
    if let ("compare", Some(compare)) = (name, extras.compare) {
        let args = CompareArgs::from_arg_matches(sub)?;
        if let Some(out) = &args.out {
            guard_out(out)?;
        }
        return compare(&cfg, &global.data, &ui, &args);
    }
    let (selection, dry_run) = match name {
        "tables" => {
            let args = TablesArgs::from_arg_matches(sub)?;
            let rows = session.tables();
            if args.json {
                outln!(
                    "{}",
                    serde_json::to_string_pretty(&rows).context("tables as JSON")?
                );
            } else {
                print_tables(&rows, &global.data, global.verbose);
                if !global.data.exists() {
                    ui.info(&format!(
                        "{} does not exist: nothing was written there yet (`run` writes it)",
                        global.data.display()
                    ));
                }
            }
            return Ok(Exit::Success);
        }
        "snakefile" => {
            let args = SnakefileArgs::from_arg_matches(sub)?;
            let program = match args.program {
                Some(p) => p,
                None => std::env::current_exe().context("the path of this program")?,
            };
            let filesystem = if args.storage {
                crate::pipeline::Filesystem::Storage
            } else {
                crate::pipeline::Filesystem::Shared
            };
            // Under storage a job runs in a folder of its own: it finds the
            // config by its absolute path.
            let config = match filesystem {
                crate::pipeline::Filesystem::Storage => std::path::absolute(&global.config)
                    .with_context(|| format!("--config {}", global.config.display()))?,
                crate::pipeline::Filesystem::Shared => global.config.clone(),
            };
            let text = pipeline.snakefile(
                &cfg,
                &crate::pipeline::SnakefileOptions {
                    program,
                    config,
                    data: global.data.clone(),
                    sets: global.sets.clone(),
                    filesystem,
                },
            )?;
            match &args.out {
                Some(out) => {
                    guard_out(out)?;
                    crate::table::write_atomic(out, text.as_bytes())
                        .with_context(|| format!("--out {}", out.display()))?;
                }
                None => out!("{text}"),
            }
            return Ok(Exit::Success);
        }
        "gc" => {
            let args = GcArgs::from_arg_matches(sub)?;
            return gc(&session, &ui, args.dry_run, global.verbose);
        }
        "status" => {
            let args = StatusArgs::from_arg_matches(sub)?;
            // A folder `run` would refuse is named as such, not listed as
            // never run.
            session.refuse_foreign_folder()?;
            let rows = session.status();
            let all_fresh = rows.iter().all(|r| r.fresh);
            let code = if all_fresh { Exit::Success } else { Exit::Stale };
            EXIT_ON_CLOSED_OUT.store(code as i32, std::sync::atomic::Ordering::Relaxed);
            if args.json {
                outln!(
                    "{}",
                    serde_json::to_string_pretty(&rows).context("status as JSON")?
                );
            } else if global.verbose {
                for r in &rows {
                    if r.fresh {
                        outln!("fresh  {:<10} {}", r.stage, r.partition);
                    } else {
                        outln!("stale  {:<10} {}  ({})", r.stage, r.partition, r.why());
                    }
                }
                let stale = rows.iter().filter(|r| !r.fresh).count();
                crate::ui::to_stderr(&format!("{} partitions, {stale} stale", rows.len()));
            } else if !global.quiet {
                for line in crate::pipeline::status_lines(&rows) {
                    outln!("{line}");
                }
            }
            return Ok(code);
        }
        "run" => {
            let args = RunArgs::from_arg_matches(sub)?;
            if (args.partitions.single || args.partitions.isolated) && args.stage.is_none() {
                bail!("--single and --isolated need --stage (a whole `run` has nothing upstream)");
            }
            let selection = Selection {
                stage: args.stage,
                downstream: args.downstream,
                filters: args.partitions.filters,
                force: args.partitions.force,
                keep_going: args.partitions.keep_going,
                single: args.partitions.single || args.partitions.isolated,
                isolated: args.partitions.isolated,
                shard: None,
                max_memory: global.max_memory.bytes(),
            };
            (selection, args.partitions.dry_run)
        }
        stage => {
            let args = PartitionArgs::from_arg_matches(sub)?;
            let shard = match pipeline.index(stage).map(|i| pipeline.stages()[i].shardable()) {
                Some(true) => {
                    let s = ShardArgs::from_arg_matches(sub)?;
                    match (s.shard, s.merge) {
                        (Some((index, count)), _) => Some(crate::pipeline::ShardMode::Run { index, count }),
                        (None, Some(count)) => Some(crate::pipeline::ShardMode::Merge { count }),
                        (None, None) => None,
                    }
                }
                _ => None,
            };
            let selection = Selection {
                stage: Some(stage.to_string()),
                downstream: false,
                filters: args.filters,
                force: args.force,
                keep_going: args.keep_going,
                single: args.single || args.isolated || shard.is_some(),
                isolated: args.isolated,
                shard,
                max_memory: global.max_memory.bytes(),
            };
            (selection, args.dry_run)
        }
    };
    if dry_run {
        session.refuse_foreign_folder()?;
        let plan = session.dry_run(&selection)?;
        let total: usize = plan.iter().map(|(_, would, _)| would.len()).sum();
        for (stage, would, of) in plan.iter().filter(|(_, would, _)| !would.is_empty()) {
            outln!(
                "would run  {stage:<10} {} of {}",
                would.len(),
                crate::ui::count(*of, "partition")
            );
            let shown = if global.verbose {
                would.len()
            } else {
                would.len().min(3)
            };
            for p in &would[..shown] {
                outln!(
                    "             {}",
                    if p.path().is_empty() {
                        "(all)".into()
                    } else {
                        p.path()
                    }
                );
            }
            if shown < would.len() {
                outln!("             … and {} more (-v lists them)", would.len() - shown);
            }
        }
        // The same plan: its stale set is computed once.
        let peak = session.peak_of(&plan);
        outln!(
            "{}",
            match peak {
                None => "nothing to run: all selected partitions are fresh".to_string(),
                Some(p) => format!(
                    "{total} partitions would run; peak memory about {} (stage {}, {} at once){}",
                    crate::pipeline::human_bytes(p.bytes),
                    p.stage,
                    crate::ui::count(p.at_once, "partition"),
                    match selection.max_memory {
                        Some(max) if p.bytes > max =>
                            format!(", more than --max-memory {}", crate::pipeline::human_bytes(max)),
                        _ => String::new(),
                    }
                ),
            }
        );
        return Ok(Exit::Success);
    }
    let started = std::time::Instant::now();
    let summary = session.run(&selection)?;
    let peak = crate::ui::peak_memory().map_or(String::new(), |b| {
        format!(", peak memory {}", crate::pipeline::human_bytes(b))
    });
    ui.info(&format!(
        "{} ran, {} fresh ({:.2} s{peak})",
        crate::ui::count(summary.ran.len(), "partition"),
        summary.fresh,
        started.elapsed().as_secs_f64()
    ));
    Ok(Exit::Success)
}
