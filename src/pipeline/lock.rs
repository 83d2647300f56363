//! One OS file lock per partition (`<record dir>/lock`): two processes never
//! run the same partition at once, and a killed process holds no lock. The
//! holder writes its process id into the file, so that a process waiting
//! for the lock can say who holds it.
//!
//! One more for the whole data folder (`_manifest/folder.lock`): every run
//! holds it shared, `gc` exclusively, so `gc` never takes the outputs of a
//! partition being written (not yet in its record) for garbage. A gate in
//! front of it (`_manifest/gc.lock`) lets a waiting `gc` in before runs
//! that come after it.

use std::fs;
use std::io::{Read, Seek, Write};
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::Context;

use crate::ui::Ui;

/// A held partition lock; released when dropped (or when the process dies).
pub(super) struct PartitionLock {
    _file: fs::File,
}

/// Whether this process has said that it waits for a partition.
static SAID_WAITING: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Who runs the partition whose lock is in `dir` now, if anybody does:
/// "pid 1234". Creates nothing.
pub(super) fn running(dir: &Path) -> Option<String> {
    refuse_link(&dir.join("lock")).ok()?;
    let mut file = fs::File::open(dir.join("lock")).ok()?;
    match file.try_lock_shared() {
        Ok(()) => None,
        Err(fs::TryLockError::WouldBlock) => Some(holder(&mut file)),
        Err(fs::TryLockError::Error(_)) => None,
    }
}

/// How often a waiting process tries the lock again.
const POLL: Duration = Duration::from_millis(100);

/// A lock file that is a symbolic link is refused: opening it would write
/// the pid wherever the link points, outside the data folder.
fn refuse_link(path: &Path) -> std::io::Result<()> {
    if fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_symlink()) {
        return Err(std::io::Error::other(
            "a symbolic link, where the tool keeps a lock file of its own; remove the link",
        ));
    }
    Ok(())
}

/// Opens (creating it if need be) the lock file at `path`, never through a
/// symbolic link.
fn open(path: &Path) -> std::io::Result<fs::File> {
    refuse_link(path)?;
    fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .read(true)
        .write(true)
        .open(path)
}

/// Writes this process's id into a held partition lock. Best effort: the
/// pid only serves messages.
fn write_pid(mut file: fs::File) -> PartitionLock {
    let _ = file.set_len(0).and_then(|()| {
        file.rewind()?;
        writeln!(file, "{}", std::process::id())
    });
    PartitionLock { _file: file }
}

/// Tries `file`'s lock (exclusive, or shared) until it is had, for at most
/// `timeout`. While it is held elsewhere, `waiting(file)` is called once,
/// after a first poll (so an instant's probe goes unsaid), and when the
/// time is up the error is `timed_out(file)`.
fn wait(
    file: &mut fs::File,
    path: &Path,
    exclusive: bool,
    timeout: Duration,
    mut waiting: impl FnMut(&mut fs::File),
    timed_out: impl Fn(&mut fs::File) -> anyhow::Error,
) -> anyhow::Result<()> {
    let started = Instant::now();
    let mut said = false;
    loop {
        let tried = if exclusive {
            file.try_lock()
        } else {
            file.try_lock_shared()
        };
        match tried {
            Ok(()) => return Ok(()),
            Err(fs::TryLockError::WouldBlock) => {
                if started.elapsed() >= timeout {
                    return Err(timed_out(file));
                }
                if !said && started.elapsed() >= POLL {
                    waiting(file);
                    said = true;
                }
                std::thread::sleep(POLL.min(timeout.saturating_sub(started.elapsed())));
            }
            Err(fs::TryLockError::Error(e)) => {
                return Err(e).with_context(|| format!("cannot lock {}", path.display()));
            }
        }
    }
}

/// Takes the lock in `dir`, waiting (and saying so, with the holder's
/// process id) while another process holds it, for at most `timeout`.
/// `label` names the partition in messages, `program` the tool.
pub(super) fn acquire(
    dir: &Path,
    label: &str,
    program: &str,
    timeout: Duration,
    ui: &Ui,
) -> anyhow::Result<PartitionLock> {
    fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let path = dir.join("lock");
    let mut file = open(&path).with_context(|| format!("cannot open lock {}", path.display()))?;
    let secs = timeout.as_secs();
    wait(
        &mut file,
        &path,
        true,
        timeout,
        |f| {
            // Once per process; each later wait only with -v.
            let text = format!(
                "waiting for {label}: another {program} process ({}) is running it (at most {secs} s, --lock-timeout)",
                holder(f)
            );
            if SAID_WAITING.swap(true, std::sync::atomic::Ordering::Relaxed) {
                ui.detail(&text);
            } else {
                ui.info(&format!("{text}; later waits are shown with -v"));
            }
        },
        |f| {
            anyhow::anyhow!(
                "{label}: another {program} process ({}) has held its lock for over {secs} s (--lock-timeout); wait for it to finish, or stop it",
                holder(f)
            )
        },
    )?;
    Ok(write_pid(file))
}

/// The data folder's lock, held shared by a run or exclusively by `gc`;
/// released when dropped.
pub struct FolderLock {
    _files: Vec<fs::File>,
}

/// The file of the data folder's lock.
pub(super) const FOLDER_LOCK: &str = "folder.lock";

/// The file of the gate before it: `gc` holds it while it waits for the
/// folder and while it works, and a run passes it (shared, for an instant)
/// before it takes the folder. So once `gc` waits, new runs wait behind
/// it, and runs that overlap without pause (cluster jobs) cannot keep it
/// out for ever; flock alone favours neither.
pub(super) const GATE_LOCK: &str = "gc.lock";

/// Takes the data folder's lock, shared (`exclusive = false`, a run) or
/// exclusive (`gc`), waiting for at most `timeout` (for the gate, and
/// again for the folder) while a holder of the other kind has it. With
/// `gate` false (`gc --dry-run`, which removes nothing) the gate is not
/// closed, so runs that come after it do not wait for it. On a folder
/// where the lock files cannot be created (a read-only one), nothing can
/// be written either, so no lock is needed.
pub(super) fn folder(
    data: &Path,
    exclusive: bool,
    gate: bool,
    program: &str,
    timeout: Duration,
    ui: &Ui,
) -> anyhow::Result<FolderLock> {
    let dir = data.join(crate::manifest::FOLDER);
    // Where the folder cannot be made, the lock files cannot either.
    let _ = fs::create_dir_all(&dir);
    let (shown, secs) = (data.display(), timeout.as_secs());
    let take = |name: &str, exclusive: bool, who: &str| -> anyhow::Result<Option<fs::File>> {
        let path = dir.join(name);
        refuse_link(&path).with_context(|| format!("lock {}", path.display()))?;
        let Ok(mut file) = open(&path).or_else(|_| fs::File::open(&path)) else {
            return Ok(None);
        };
        wait(
            &mut file,
            &path,
            exclusive,
            timeout,
            |_| {
                ui.info(&format!(
                    "{shown}: {who} of another {program} process is using the folder; waiting for it to end (at most {secs} s, --lock-timeout)"
                ))
            },
            |_| {
                anyhow::anyhow!(
                    "{shown}: {who} of another {program} process has held the folder for over {secs} s (--lock-timeout); wait for it to finish, or stop it"
                )
            },
        )?;
        Ok(Some(file))
    };
    // The gate is held exclusively only by gc, so whoever waits for it
    // waits for gc; a run lets go of it once it has the folder.
    let gate = if gate {
        take(GATE_LOCK, exclusive, "gc")?
    } else {
        None
    };
    let folder = take(FOLDER_LOCK, exclusive, if exclusive { "a run" } else { "gc" })?;
    let mut files: Vec<fs::File> = folder.into_iter().collect();
    if exclusive {
        files.extend(gate);
    }
    Ok(FolderLock { _files: files })
}

/// The lock in `dir` if it can be had at once (and its file opened), else
/// `None`: for work that is worth doing only when nobody else runs the
/// partition and the folder is writable.
pub(super) fn try_acquire(dir: &Path) -> Option<PartitionLock> {
    let file = open(&dir.join("lock")).ok()?;
    file.try_lock().ok()?;
    Some(write_pid(file))
}

/// "pid 1234", as far as the lock file says.
fn holder(file: &mut fs::File) -> String {
    let mut text = String::new();
    let pid = file
        .rewind()
        .and_then(|()| file.read_to_string(&mut text))
        .ok()
        .and_then(|_| text.trim().parse::<u32>().ok());
    match pid {
        Some(p) => format!("pid {p}"),
        None => "pid unknown".into(),
    }
}
