//! Stage `oracle`: the acceptable function and the ground-truth blind spots
//! (docs/METHOD.md §3), per domain and oracle (strict or lenient).
//!
//! Deterministic: reads the source and target Q tables of `train`, draws no
//! random numbers. The computation itself is `crate::oracle`.

use super::domains::{DomainName, component_columns, q_from_frame, spec_for};
use super::{OracleKind, StudyConfig, tables};
use crate::domain::{Domain, projection_table};
use crate::pipeline::{Ctx, Outputs, Partition, Read, Stage};
use crate::rl;
use crate::table::{Column, Frame, TableSpec};

pub struct Oracle;

fn q_part(domain: &str, world: &str) -> Partition {
    Partition::new(&[("domain", domain), ("world", world)])
}

impl Stage<StudyConfig> for Oracle {
    fn name(&self) -> &'static str {
        "oracle"
    }
    fn about(&self) -> &'static str {
        "Compute the acceptable actions and the ground-truth blind spots of each domain, per oracle"
    }
    fn version(&self) -> u32 {
        1
    }
    fn partition_keys(&self) -> &'static [&'static str] {
        &["domain", "oracle"]
    }
    fn reads(&self) -> Vec<Read<StudyConfig>> {
        vec![Read::with(&tables::Q, |_, part| {
            let d = part.get("domain");
            ["source", "target"].map(|w| q_part(d, w)).to_vec()
        })]
    }
    fn writes(&self) -> Vec<&'static TableSpec> {
        vec![
            &tables::ACCEPTABLE,
            &tables::TRUTH_REAL,
            &tables::TRUTH_SIM,
            &tables::ORACLE_SUMMARY,
        ]
    }
    fn uses_seed(&self) -> bool {
        false
    }
    fn partitions(&self, cfg: &StudyConfig) -> Vec<Partition> {
        cfg.domains
            .iter()
            .flat_map(|d| {
                cfg.oracle
                    .oracles
                    .iter()
                    .map(|o| Partition::new(&[("domain", d.name()), ("oracle", o.name())]))
            })
            .collect()
    }
    fn settings(&self, cfg: &StudyConfig, part: &Partition) -> serde_json::Value {
        let d = part
            .get("domain")
            .parse::<DomainName>()
            .expect("partitions come from the config");
        match percentile(cfg, d, part) {
            Some(p) => serde_json::json!({ "lenient_percentile": p }),
            None => serde_json::json!({}),
        }
    }
    fn run(&self, ctx: &Ctx<'_, StudyConfig>) -> anyhow::Result<Outputs> {
        let d = ctx.partition.get("domain").parse::<DomainName>()?;
        let p = percentile(ctx.cfg, d, ctx.partition);
        crate::with_domain!(d, |source, target| {
            let read = |dom: &_, world| -> anyhow::Result<Vec<f64>> {
                let part = q_part(d.name(), world);
                let spec = spec_for(&tables::Q, dom);
                q_from_frame(
                    dom,
                    &ctx.read(spec, &part)?,
                    &ctx.path_of(spec, &part).display().to_string(),
                )
            };
            let q_sim = read(&source, "source")?;
            let q_real = read(&target, "target")?;
            oracle_frames(&source, &target, &q_sim, &q_real, p).map(Outputs::from)
        })
    }
}

fn percentile(cfg: &StudyConfig, d: DomainName, part: &Partition) -> Option<f64> {
    match part
        .get("oracle")
        .parse::<OracleKind>()
        .expect("partitions come from the config")
    {
        OracleKind::Strict => None,
        OracleKind::Lenient => Some(cfg.oracle.lenient_percentile.get(d)),
    }
}

/// The oracle's tables from the two Q tables; `percentile` None is strict.
pub fn oracle_frames<D: Domain>(
    source: &D,
    target: &D,
    q_sim: &[f64],
    q_real: &[f64],
    percentile: Option<f64>,
) -> anyhow::Result<Vec<Frame>> {
    let na = target.n_actions();
    let pi_sim = rl::greedy(q_sim, na);
    let pi_real = rl::greedy(q_real, na);
    let delta = crate::oracle::delta_cutoff(q_real, na, percentile);
    let acc = crate::oracle::acceptable(q_real, na, delta, percentile.is_none());
    let proj = projection_table(source, target);
    let gt = crate::oracle::ground_truth(&acc, na, &pi_sim, &proj, source.n_states());

    let rows = 0..target.n_states() * na;
    let mut a = vec![(
        "real_state_id",
        Column::I32(rows.clone().map(|r| (r / na) as i32).collect()),
    )];
    a.extend(component_columns(target, rows.clone().map(|r| r / na)));
    a.push((
        "action",
        Column::I32(rows.clone().map(|r| (r % na) as i32).collect()),
    ));
    a.push((
        "best_action",
        Column::I32(rows.clone().map(|r| pi_real[r / na] as i32).collect()),
    ));
    a.push((
        "dq",
        Column::F64(
            rows.clone()
                .map(|r| q_real[r - r % na + pi_real[r / na]] - q_real[r])
                .collect(),
        ),
    ));
    a.push(("acceptable", Column::Bool(acc.clone())));

    let reals = 0..target.n_states();
    let mut tr = vec![(
        "real_state_id",
        Column::I32(reals.clone().map(|t| t as i32).collect()),
    )];
    tr.extend(component_columns(target, reals.clone()));
    tr.push((
        "sim_state_id",
        Column::I32(proj.iter().map(|&s| s as i32).collect()),
    ));
    tr.push((
        "sim_action",
        Column::I32(proj.iter().map(|&s| pi_sim[s] as i32).collect()),
    ));
    tr.push((
        "real_action",
        Column::I32(pi_real.iter().map(|&a| a as i32).collect()),
    ));
    tr.push(("blind", Column::Bool(gt.real_blind.clone())));

    let mut n_real = vec![0i32; source.n_states()];
    let mut n_real_blind = vec![0i32; source.n_states()];
    for (t, &s) in proj.iter().enumerate() {
        n_real[s] += 1;
        n_real_blind[s] += gt.real_blind[t] as i32;
    }
    let sims = 0..source.n_states();
    let mut ts = vec![(
        "sim_state_id",
        Column::I32(sims.clone().map(|s| s as i32).collect()),
    )];
    ts.extend(component_columns(source, sims));
    ts.push(("n_real", Column::I32(n_real)));
    ts.push(("n_real_blind", Column::I32(n_real_blind)));
    ts.push(("blind", Column::Bool(gt.sim_blind.clone())));

    let n_gaps = q_real
        .chunks_exact(na)
        .zip(&pi_real)
        .map(|(row, &b)| row.iter().filter(|&&v| row[b] - v > 0.0).count())
        .sum::<usize>();
    let summary = vec![
        ("percentile", Column::OptF64(vec![percentile])),
        ("delta", Column::F64(vec![delta])),
        ("n_gaps", Column::I64(vec![n_gaps as i64])),
        ("n_real", Column::I64(vec![target.n_states() as i64])),
        (
            "n_real_blind",
            Column::I64(vec![gt.real_blind.iter().filter(|&&b| b).count() as i64]),
        ),
        ("n_sim", Column::I64(vec![source.n_states() as i64])),
        ("n_sim_blind", Column::I64(vec![gt.n_sim_blind() as i64])),
    ];
    Ok(vec![
        Frame::new(spec_for(&tables::ACCEPTABLE, target), a)?,
        Frame::new(spec_for(&tables::TRUTH_REAL, target), tr)?,
        Frame::new(spec_for(&tables::TRUTH_SIM, source), ts)?,
        Frame::new(&tables::ORACLE_SUMMARY, summary)?,
    ])
}

/// The oracle's tables of one (domain, oracle) partition, read back into the
/// vectors the feedback and evaluation code take.
pub struct OracleData {
    pub n_actions: usize,
    /// real state -> simulator state
    pub projection: Vec<usize>,
    /// by simulator state
    pub pi_sim: Vec<usize>,
    /// by real state
    pub pi_real: Vec<usize>,
    /// by real state * n_actions + action
    pub acceptable: Vec<bool>,
    pub real_blind: Vec<bool>,
    /// by simulator state
    pub sim_blind: Vec<bool>,
}

/// The inputs that `load` reads, for a stage's `inputs()`.
pub fn oracle_reads() -> Vec<Read<StudyConfig>> {
    [&tables::ACCEPTABLE, &tables::TRUTH_REAL, &tables::TRUTH_SIM]
        .map(|t| Read::keys(t, &["domain", "oracle"]))
        .into()
}

/// Reads the `acceptable`, `truth_real` and `truth_sim` tables of a
/// partition, checking that they describe every state of the domain.
pub fn load<D: Domain>(
    ctx: &Ctx<'_, StudyConfig>,
    source: &D,
    target: &D,
    oracle: &str,
) -> anyhow::Result<OracleData> {
    let part = Partition::new(&[("domain", source.name()), ("oracle", oracle)]);
    let na = target.n_actions();
    let (n_real, n_sim) = (target.n_states(), source.n_states());
    let read = |spec: &'static TableSpec| -> anyhow::Result<(Frame, String)> {
        Ok((
            ctx.read(spec, &part)?,
            ctx.path_of(spec, &part).display().to_string(),
        ))
    };
    let (acc, acc_origin) = read(spec_for(&tables::ACCEPTABLE, target))?;
    let (real, real_origin) = read(spec_for(&tables::TRUTH_REAL, target))?;
    let (sim, sim_origin) = read(spec_for(&tables::TRUTH_SIM, source))?;
    let check_ids = |ids: &[i32], n: usize, origin: &str, col: &str| -> anyhow::Result<()> {
        if ids.len() != n || ids.iter().enumerate().any(|(i, &v)| v as usize != i) {
            anyhow::bail!(
                "{origin}: column `{col}` must list 0..{} in order ({} rows found)",
                n - 1,
                ids.len()
            );
        }
        Ok(())
    };
    check_ids(real.i32("real_state_id"), n_real, &real_origin, "real_state_id")?;
    check_ids(sim.i32("sim_state_id"), n_sim, &sim_origin, "sim_state_id")?;
    if acc.len() != n_real * na {
        anyhow::bail!(
            "{acc_origin}: {} rows; expected one per real state and action ({})",
            acc.len(),
            n_real * na
        );
    }
    let to_usize = |v: &[i32]| v.iter().map(|&x| x as usize).collect::<Vec<_>>();
    let projection = to_usize(real.i32("sim_state_id"));
    let mut pi_sim = vec![0usize; n_sim];
    for (t, &s) in projection.iter().enumerate() {
        if s >= n_sim {
            anyhow::bail!("{real_origin}: row {t}: sim_state_id {s} out of range");
        }
        pi_sim[s] = real.i32("sim_action")[t] as usize;
    }
    let mut acceptable = vec![false; n_real * na];
    for (i, ((&r, &a), &ok)) in acc
        .i32("real_state_id")
        .iter()
        .zip(acc.i32("action"))
        .zip(acc.bool("acceptable"))
        .enumerate()
    {
        let cell = r as usize * na + a as usize;
        if r < 0 || a < 0 || r as usize >= n_real || a as usize >= na {
            anyhow::bail!("{acc_origin}: row {i}: state {r} action {a} out of range");
        }
        acceptable[cell] = ok;
    }
    Ok(OracleData {
        n_actions: na,
        pi_real: to_usize(real.i32("real_action")),
        real_blind: real.bool("blind").to_vec(),
        sim_blind: sim.bool("blind").to_vec(),
        projection,
        pi_sim,
        acceptable,
    })
}
