//! One OS file lock per partition (`<record dir>/lock`): two processes never
//! run the same partition at once, and a killed process holds no lock.

use std::fs;
use std::path::Path;

use anyhow::Context;

use crate::ui::Ui;

/// A held partition lock; released when dropped (or when the process dies).
pub(super) struct PartitionLock {
    _file: fs::File,
}

/// Takes the lock in `dir`, waiting (and saying so) while another process
/// holds it. `label` names the partition in messages, `program` the tool.
pub(super) fn acquire(dir: &Path, label: &str, program: &str, ui: &Ui) -> anyhow::Result<PartitionLock> {
    fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let path = dir.join("lock");
    let file = fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .with_context(|| format!("cannot open lock {}", path.display()))?;
    match file.try_lock() {
        Ok(()) => {}
        Err(fs::TryLockError::WouldBlock) => {
            ui.info(&format!(
                "waiting for {label}: another {program} process is running it"
            ));
            file.lock()
                .with_context(|| format!("cannot lock {}", path.display()))?;
        }
        Err(fs::TryLockError::Error(e)) => {
            return Err(e).with_context(|| format!("cannot lock {}", path.display()));
        }
    }
    Ok(PartitionLock { _file: file })
}
