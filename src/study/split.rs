//! Stage `split`: the per-run split of the world into what feedback may see
//! and what only evaluation sees (docs/METHOD.md §4.1), stored so that collection,
//! seen/unseen evaluation and oracle-in-the-loop all use the same split.
//!
//! A run's split is drawn from the global seed and the run number alone, so
//! every feedback type and budget of the run shares it, as in the paper.

use super::domains::DomainName;
use super::{StudyConfig, tables};
use crate::domain::Domain;
use crate::feedback;
use crate::pipeline::{Ctx, Outputs, Partition, Read, Stage};
use crate::table::{Column, Frame, TableSpec};

pub struct Split;

impl Stage<StudyConfig> for Split {
    fn name(&self) -> &'static str {
        "split"
    }
    fn about(&self) -> &'static str {
        "Draw each run's split of the world: open start options and the random-feedback state cap"
    }
    fn version(&self) -> u32 {
        1
    }
    fn partition_keys(&self) -> &'static [&'static str] {
        &["domain"]
    }
    fn reads(&self) -> Vec<Read<StudyConfig>> {
        vec![]
    }
    fn writes(&self) -> Vec<&'static TableSpec> {
        vec![&tables::SPLITS]
    }
    fn partitions(&self, cfg: &StudyConfig) -> Vec<Partition> {
        cfg.domains
            .iter()
            .map(|d| Partition::new(&[("domain", d.name())]))
            .collect()
    }
    fn settings(&self, cfg: &StudyConfig, _: &Partition) -> serde_json::Value {
        serde_json::json!({ "runs": cfg.split.runs.0, "percent_data": cfg.split.percent_data.0 })
    }
    fn run(&self, ctx: &Ctx<'_, StudyConfig>) -> anyhow::Result<Outputs> {
        let d = ctx.partition.get("domain").parse::<DomainName>()?;
        let cfg = &ctx.cfg.split;
        crate::with_domain!(d, |source, _target| {
            let splits: Vec<feedback::Split> = (0..cfg.runs.0)
                .map(|run| feedback::split(&source, cfg.percent_data.0, &mut run_seed(ctx, run).rng()))
                .collect();
            Ok(vec![splits_frame(&source, &splits)?].into())
        })
    }
}

/// The seed of a run's split: the global seed and the run, nothing else.
fn run_seed(ctx: &Ctx<'_, StudyConfig>, run: u64) -> crate::seed::SeedPath {
    ctx.global_seed().with("split").with_u64(run)
}

fn splits_frame<D: Domain>(source: &D, splits: &[feedback::Split]) -> anyhow::Result<Frame> {
    let n = source.n_start_options();
    let (mut run, mut start, mut open, mut cap) = (vec![], vec![], vec![], vec![]);
    for (r, s) in splits.iter().enumerate() {
        for o in 0..n {
            run.push(r as i32);
            start.push(o as i32);
            open.push(s.open_starts.contains(&o));
            cap.push(s.max_sim_states as i32);
        }
    }
    Ok(Frame::new(
        &tables::SPLITS,
        vec![
            ("run", Column::I32(run)),
            ("start", Column::I32(start)),
            ("open", Column::Bool(open)),
            ("max_sim_states", Column::I32(cap)),
        ],
    )?)
}

/// Reads the splits table back: one `feedback::Split` per run, in run order.
pub fn splits_from_frame(f: &Frame, origin: &str) -> anyhow::Result<Vec<feedback::Split>> {
    let mut out: Vec<feedback::Split> = Vec::new();
    for i in 0..f.len() {
        let run = f.i32("run")[i];
        if run < 0 || run as usize > out.len() {
            anyhow::bail!("{origin}: row {i}: column `run` is {run}; runs must be listed in order from 0");
        }
        if run as usize == out.len() {
            out.push(feedback::Split {
                open_starts: vec![],
                max_sim_states: f.i32("max_sim_states")[i].max(0) as usize,
            });
        }
        if f.bool("open")[i] {
            out[run as usize].open_starts.push(f.i32("start")[i] as usize);
        }
    }
    Ok(out)
}
