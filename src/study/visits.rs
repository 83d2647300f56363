//! Stage `visits`: how often pi_sim visits each simulator state when it acts
//! in the real (target) world, the weights of every F1 in the study (docs/METHOD.md §3).
//!
//! Per domain: pi_sim, read off the source Q table, runs greedily in the
//! target world from all starts; or the counts come from a user's file in
//! the authors' `state_counts.csv` format.

use anyhow::anyhow;

use super::domains::{DomainName, component_columns, q_from_frame, spec_for};
use super::{StudyConfig, tables};
use crate::domain::Domain;
use crate::pipeline::{Ctx, Outputs, Partition, Read, Stage};
use crate::rl;
use crate::table::{Column, Frame, TableSpec};

pub struct Visits;

fn source_q(domain: &str) -> Partition {
    Partition::new(&[("domain", domain), ("world", "source")])
}

impl Stage<StudyConfig> for Visits {
    fn name(&self) -> &'static str {
        "visits"
    }
    fn about(&self) -> &'static str {
        "Count pi_sim's visits per simulator state in the target world (the F1 weights)"
    }
    fn version(&self) -> u32 {
        1
    }
    fn partition_keys(&self) -> &'static [&'static str] {
        &["domain"]
    }
    fn reads(&self) -> Vec<Read<StudyConfig>> {
        // The source Q table, unless the visit counts are imported.
        vec![Read::with(&tables::Q, |cfg, part| {
            let d = part
                .get("domain")
                .parse::<DomainName>()
                .expect("partitions come from the config");
            match cfg.visits.import.get(&d) {
                Some(_) => vec![],
                None => vec![source_q(d.name())],
            }
        })]
    }
    fn writes(&self) -> Vec<&'static TableSpec> {
        vec![&tables::VISITS]
    }
    fn partitions(&self, cfg: &StudyConfig) -> Vec<Partition> {
        cfg.domains
            .iter()
            .map(|d| Partition::new(&[("domain", d.name())]))
            .collect()
    }
    fn settings(&self, cfg: &StudyConfig, part: &Partition) -> serde_json::Value {
        let d = part
            .get("domain")
            .parse::<DomainName>()
            .expect("partitions come from the config");
        match cfg.visits.import.get(&d) {
            Some(p) => serde_json::json!({ "import": p.display().to_string() }),
            None => {
                serde_json::json!({ "episodes": cfg.visits.episodes.0, "max_steps": cfg.visits.max_steps.0 })
            }
        }
    }
    fn files(&self, cfg: &StudyConfig, part: &Partition) -> Vec<std::path::PathBuf> {
        let d = part
            .get("domain")
            .parse::<DomainName>()
            .expect("partitions come from the config");
        cfg.visits.import.get(&d).cloned().into_iter().collect()
    }
    fn run(&self, ctx: &Ctx<'_, StudyConfig>) -> anyhow::Result<Outputs> {
        let d = ctx.partition.get("domain").parse::<DomainName>()?;
        crate::with_domain!(d, |source, target| visits(ctx, d, &source, &target)).map(Outputs::from)
    }
}

fn visits<D: Domain>(
    ctx: &Ctx<'_, StudyConfig>,
    name: DomainName,
    source: &D,
    target: &D,
) -> anyhow::Result<Vec<Frame>> {
    let counts = match ctx.cfg.visits.import.get(&name) {
        Some(path) => {
            let text = String::from_utf8(ctx.read_file(path)?)
                .map_err(|e| anyhow!("{}: not UTF-8 text ({e})", path.display()))?;
            rl::parse_reference_visits(source, &text).map_err(|e| anyhow!("{}: {e}", path.display()))?
        }
        None => {
            let part = source_q(name.name());
            let spec = spec_for(&tables::Q, source);
            let q = q_from_frame(
                source,
                &ctx.read(spec, &part)?,
                &ctx.path_of(spec, &part).display().to_string(),
            )?;
            let pi_sim = rl::greedy(&q, source.n_actions());
            let v = &ctx.cfg.visits;
            rl::visit_counts(
                source,
                target,
                &pi_sim,
                v.episodes.0,
                v.max_steps.0 as usize,
                &mut ctx.seed().rng(),
            )
        }
    };
    Ok(vec![visits_frame(source, &counts)?])
}

pub fn visits_frame<D: Domain>(source: &D, counts: &[u64]) -> anyhow::Result<Frame> {
    let total = counts.iter().sum::<u64>().max(1) as f64;
    let ids = 0..source.n_states();
    let mut cols = vec![(
        "sim_state_id",
        Column::I32(ids.clone().map(|s| s as i32).collect()),
    )];
    cols.extend(component_columns(source, ids));
    cols.push(("count", Column::I64(counts.iter().map(|&c| c as i64).collect())));
    cols.push((
        "weight",
        Column::F64(counts.iter().map(|&c| c as f64 / total).collect()),
    ));
    Ok(Frame::new(spec_for(&tables::VISITS, source), cols)?)
}
