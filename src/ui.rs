//! Messages and progress bars on stderr, at the verbosity the user chose.
//!
//! Progress bars show only when stderr is a terminal and the user did not ask
//! for quiet; messages go to stderr so stdout stays clean for `status --json`
//! and `dag`. Nothing here affects what the pipeline computes.

use std::io::IsTerminal;
use std::sync::Mutex;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Verbosity {
    Quiet,
    Normal,
    Verbose,
}

pub struct Ui {
    pub verbosity: Verbosity,
    bars: bool,
    /// The run's progress line while it is drawn: messages are printed
    /// above it rather than through it.
    line: Mutex<Option<ProgressBar>>,
}

impl Ui {
    pub fn new(verbosity: Verbosity) -> Self {
        Ui {
            verbosity,
            bars: verbosity > Verbosity::Quiet && std::io::stderr().is_terminal(),
            line: Mutex::new(None),
        }
    }

    /// A silent interface, for tests and library use.
    pub fn silent() -> Self {
        Ui {
            verbosity: Verbosity::Quiet,
            bars: false,
            line: Mutex::new(None),
        }
    }

    /// Prints a line to stderr, above the progress line if one is drawn.
    fn say(&self, text: &str) {
        let line = self.line.lock().unwrap_or_else(|e| e.into_inner());
        match line.as_ref() {
            Some(bar) => bar.suspend(|| to_stderr(text)),
            None => to_stderr(text),
        }
    }

    /// A progress message (shown unless `-q`).
    pub fn info(&self, msg: &str) {
        if self.verbosity >= Verbosity::Normal {
            self.say(msg);
        }
    }

    /// A detail (shown with `-v`).
    pub fn detail(&self, msg: &str) {
        if self.verbosity >= Verbosity::Verbose {
            self.say(msg);
        }
    }

    /// A warning (always shown).
    pub fn warn(&self, msg: &str) {
        self.say(&format!("warning: {msg}"));
    }

    /// An error the command goes on after (always shown).
    pub fn error(&self, msg: &str) {
        self.say(&format!("error: {msg}"));
    }

    /// The one progress line of a run over `work` units: done of total,
    /// elapsed, and the time left at the rate of the work already done;
    /// hidden when not on a terminal. Messages print above it until
    /// [`Ui::end_line`].
    pub fn run_line(&self, work: u64) -> ProgressBar {
        if !self.bars {
            return ProgressBar::hidden();
        }
        let bar = ProgressBar::with_draw_target(Some(work.max(1)), ProgressDrawTarget::stderr());
        bar.set_style(
            ProgressStyle::with_template(
                "run [{bar:20}] {percent:>3}% {elapsed_precise} eta {eta:>4}  {wide_msg}",
            )
            .expect("static template")
            .progress_chars("=> "),
        );
        *self.line.lock().unwrap_or_else(|e| e.into_inner()) = Some(bar.clone());
        bar
    }

    /// Clears the run's progress line.
    pub fn end_line(&self) {
        if let Some(bar) = self.line.lock().unwrap_or_else(|e| e.into_inner()).take() {
            bar.finish_and_clear();
        }
    }
}

/// The actions `0..n` as alternatives, for messages: `0, 1 or 2`, `0 or
/// 1`, `0`, or `none`.
pub fn actions(n: usize) -> String {
    let all: Vec<String> = (0..n).map(|a| a.to_string()).collect();
    match all.split_last() {
        None => "none".into(),
        Some((last, [])) => last.clone(),
        Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
    }
}

/// A user's number as people read it, in its shortest exact form: a whole
/// number without decimals (`240`), and in powers of ten from 10^15 up and
/// below 10^-4 (`0.25`, `1.5e308`, `3.7e-12`).
pub fn number(x: f64) -> String {
    if x.is_finite() && x != 0.0 && (x.abs() >= 1e15 || x.abs() < 1e-4) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

/// `n` and a noun, plural unless `n` is 1: `1 partition`, `3 partitions`.
pub fn count(n: usize, noun: &str) -> String {
    if n == 1 {
        format!("1 {noun}")
    } else {
        format!("{n} {noun}s")
    }
}

/// `text` cut to `width` characters, with `…` where it was cut (for one
/// line of a message).
pub fn clip(text: &str, width: usize) -> String {
    if text.chars().count() <= width {
        return text.to_string();
    }
    let mut out: String = text.chars().take(width.saturating_sub(1)).collect();
    out.push('…');
    out
}

/// The process's peak resident memory so far (VmHWM), where the system
/// says it.
pub fn peak_memory() -> Option<u64> {
    proc_bytes("/proc/self/status", "VmHWM:")
}

/// The machine's memory (MemTotal), where the system says it.
pub fn total_memory() -> Option<u64> {
    proc_bytes("/proc/meminfo", "MemTotal:")
}

/// A `key  N kB` line of a /proc file, in bytes.
fn proc_bytes(path: &str, key: &str) -> Option<u64> {
    let text = std::fs::read_to_string(path).ok()?;
    let kib: u64 = text
        .lines()
        .find_map(|l| l.strip_prefix(key))?
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some(kib * 1024)
}

/// Writes a line to stderr, whatever becomes of it: a closed pipe (`2>&1 |
/// head`) or a full disk under it does not stop the work (`eprintln!`
/// would panic).
pub fn to_stderr(text: &str) {
    use std::io::Write as _;
    let _ = writeln!(std::io::stderr(), "{text}");
}

#[cfg(test)]
mod tests {
    #[test]
    fn numbers_read_as_written_and_extremes_in_powers_of_ten() {
        let shown: Vec<String> = [240.0, -3.0, 0.25, 1.5e308, 3.729362286387872e-12, 1e15, 0.0]
            .into_iter()
            .map(super::number)
            .collect();
        assert_eq!(
            shown,
            [
                "240",
                "-3",
                "0.25",
                "1.5e308",
                "3.729362286387872e-12",
                "1e15",
                "0"
            ]
        );
    }
}
