//! `status` for people: one line when everything is fresh; otherwise, per
//! stage, how many partitions are stale and why, the reasons grouped by
//! kind with a count and an example partition, each line kept short.
//! (`status -v` lists every partition; `status --json` gives everything.)

use super::fresh::StaleReason;
use super::session::Status;

/// Longest reason printed, in characters (the rest is cut with `…`).
const WIDTH: usize = 90;

/// What a reason says once the partition-specific part is dropped, so that
/// the same cause in many partitions is one line: the table of a changed
/// input or output rather than its file, the stage of a stale upstream
/// partition rather than the partition.
fn kind(r: &StaleReason) -> String {
    // A table input is named by its path under the data folder; a file of
    // the user's by its resolved path, shown by its file name.
    let table = |name: &str| {
        let path = std::path::Path::new(name);
        if path.is_absolute() {
            path.file_name()
                .map_or(name.into(), |f| f.to_string_lossy().into_owned())
        } else {
            name.split('/').next().unwrap_or(name).to_string()
        }
    };
    match r {
        StaleReason::RecordDamaged(_) => "manifest record damaged".to_string(),
        StaleReason::InputMissing(n) => format!("input {} missing", table(n)),
        StaleReason::NewInput(n) => format!("new input {}", table(n)),
        StaleReason::InputChanged(n) => format!("input {} changed", table(n)),
        StaleReason::InputUnused(n) => format!("input {} no longer used", table(n)),
        StaleReason::OutputMissing(n) => format!("output {} missing", table(n)),
        StaleReason::OutputUnrecorded(n) => format!("output {} not recorded", table(n)),
        StaleReason::OutputAltered(n) => format!(
            "output {} altered since it was written (edited, or a run was stopped while rewriting its partition)",
            table(n)
        ),
        StaleReason::UnexpectedFile(n) => {
            format!(
                "unexpected file in {} (a rerun or gc removes it; -v names it)",
                table(n)
            )
        }
        StaleReason::InputUnreadable(n, _) | StaleReason::OutputUnreadable(n, _) => {
            format!("cannot read {} (-v says why)", table(n))
        }
        StaleReason::Running(_) => "being run now by another process".to_string(),
        StaleReason::LeadsOutside(_) => {
            "a folder it writes leads outside the data folder, so run refuses it (-v names it)".to_string()
        }
        StaleReason::UpstreamStale { stage, .. } => format!("upstream {stage} is stale"),
        other => other.to_string(),
    }
}

/// The lines of `status` without `-v`, in stage order.
pub fn status_lines(rows: &[Status]) -> Vec<String> {
    let stale = rows.iter().filter(|r| !r.fresh).count();
    if stale == 0 {
        return vec![format!("all {} partitions are fresh", rows.len())];
    }
    // Stages in the order their rows come (data-flow order).
    let mut stages: Vec<&str> = Vec::new();
    for r in rows {
        if !stages.contains(&r.stage.as_str()) {
            stages.push(&r.stage);
        }
    }
    let mut lines = Vec::new();
    let mut fresh_stages = Vec::new();
    for stage in stages {
        let of_stage: Vec<&Status> = rows.iter().filter(|r| r.stage == stage).collect();
        let stale_here: Vec<&Status> = of_stage.iter().copied().filter(|r| !r.fresh).collect();
        if stale_here.is_empty() {
            fresh_stages.push(stage);
            continue;
        }
        lines.push(format!(
            "stale  {stage:<10} {} of {}",
            stale_here.len(),
            crate::ui::count(of_stage.len(), "partition")
        ));
        // Reason kinds by first appearance, with their partitions.
        let mut groups: Vec<(String, usize, &str)> = Vec::new();
        for r in &stale_here {
            let mut seen: Vec<String> = Vec::new();
            // A partition never run needs no other reason (its stale
            // upstream ones would only repeat the stages above).
            let never = [StaleReason::NeverRun];
            let reasons: &[StaleReason] = if r.reasons.contains(&StaleReason::NeverRun) {
                &never
            } else {
                &r.reasons
            };
            for reason in reasons {
                let k = kind(reason);
                if seen.contains(&k) {
                    continue;
                }
                match groups.iter_mut().find(|g| g.0 == k) {
                    Some(g) => g.1 += 1,
                    None => groups.push((k.clone(), 1, &r.partition)),
                }
                seen.push(k);
            }
        }
        for (k, n, example) in groups {
            let example = if example.is_empty() { "all" } else { example };
            let k = crate::ui::clip(&k, WIDTH);
            lines.push(if n == 1 {
                format!("         {k}  ({example})")
            } else {
                format!("         {n} × {k}  (e.g. {example})")
            });
        }
    }
    if !fresh_stages.is_empty() {
        lines.push(format!("fresh  {}", fresh_stages.join(", ")));
    }
    lines.push(format!(
        "{} of {} partitions stale (`status -v` lists each, `status --json` gives everything)",
        stale,
        rows.len()
    ));
    lines
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::Partition;

    fn row(stage: &str, partition: &str, reasons: Vec<StaleReason>) -> Status {
        Status {
            stage: stage.into(),
            partition: partition.into(),
            fresh: reasons.is_empty(),
            reasons,
        }
    }

    #[test]
    fn all_fresh_is_one_line() {
        let rows = vec![row("a", "k=1", vec![]), row("b", "", vec![])];
        assert_eq!(status_lines(&rows), ["all 2 partitions are fresh"]);
    }

    #[test]
    fn a_partition_never_run_is_summed_up_by_that_alone() {
        let upstream = StaleReason::UpstreamStale {
            stage: "train".into(),
            partition: Partition(vec![("k".into(), "1".into())]),
        };
        let rows = vec![
            row("train", "k=1", vec![StaleReason::NeverRun]),
            row("visits", "k=1", vec![StaleReason::NeverRun, upstream.clone()]),
            row("visits", "k=2", vec![upstream]),
        ];
        assert_eq!(
            status_lines(&rows),
            [
                "stale  train      1 of 1 partition",
                "         never run  (k=1)",
                "stale  visits     2 of 2 partitions",
                "         never run  (k=1)",
                "         upstream train is stale  (k=2)",
                "3 of 3 partitions stale (`status -v` lists each, `status --json` gives everything)",
            ]
        );
    }

    #[test]
    fn stale_partitions_are_grouped_by_stage_and_reason() {
        let changed = |k: &str| {
            StaleReason::SettingsChanged(vec![crate::manifest::SettingChange {
                key: k.into(),
                old: Some("not_exceeding".into()),
                new: Some("nearest".into()),
            }])
        };
        let upstream = |p: &str| StaleReason::UpstreamStale {
            stage: "fit".into(),
            partition: Partition(vec![("k".into(), p.into())]),
        };
        let rows = vec![
            row(
                "train",
                "k=1",
                vec![StaleReason::InputChanged("/home/me/study/states.csv".into())],
            ),
            row("visits", "k=1", vec![]),
            row("fit", "k=1", vec![changed("model.calibration")]),
            row("fit", "k=2", vec![changed("model.calibration")]),
            row("fit", "k=3", vec![]),
            row(
                "evaluate",
                "k=1",
                vec![
                    upstream("1"),
                    StaleReason::InputChanged("models/k=1/part-0.parquet".into()),
                ],
            ),
            row("evaluate", "k=2", vec![upstream("2")]),
            row(
                "report",
                "",
                vec![StaleReason::OutputMissing("report/REPORT.md".into())],
            ),
            row(
                "gen",
                "k=1",
                vec![StaleReason::UnexpectedFile("values/k=1/part-1.parquet".into())],
            ),
            row(
                "gen",
                "k=2",
                vec![StaleReason::UnexpectedFile("values/k=2/notes.txt".into())],
            ),
        ];
        assert_eq!(
            status_lines(&rows),
            [
                "stale  train      1 of 1 partition",
                "         input states.csv changed  (k=1)",
                "stale  fit        2 of 3 partitions",
                "         2 × settings changed: model.calibration: \"not_exceeding\" → \"nearest\"  (e.g. k=1)",
                "stale  evaluate   2 of 2 partitions",
                "         2 × upstream fit is stale  (e.g. k=1)",
                "         input models changed  (k=1)",
                "stale  report     1 of 1 partition",
                "         output report missing  (all)",
                "stale  gen        2 of 2 partitions",
                "         2 × unexpected file in values (a rerun or gc removes it; -v names it)  (e.g. k=1)",
                "fresh  visits",
                "8 of 10 partitions stale (`status -v` lists each, `status --json` gives everything)",
            ]
        );
    }

    #[test]
    fn a_long_reason_is_cut() {
        let keys: Vec<crate::manifest::SettingChange> = (0..200)
            .map(|i| crate::manifest::SettingChange {
                key: format!("setting_{i}"),
                old: Some(i.into()),
                new: None,
            })
            .collect();
        let rows = vec![row("s", "k=1", vec![StaleReason::SettingsChanged(keys)])];
        let lines = status_lines(&rows);
        let reason = lines[1].trim_start().strip_suffix("  (k=1)").unwrap();
        assert!(reason.ends_with('…'), "{}", lines[1]);
        assert_eq!(reason.chars().count(), WIDTH);
    }
}
