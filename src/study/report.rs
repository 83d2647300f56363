//! Stage `report`: the paper's tables, figures and claims from every
//! `metrics` and `oil` partition, written to `<data>/report/`: REPORT.md,
//! each figure as PNG and SVG, and the data behind each table and figure as
//! Parquet. The content is computed by `crate::report`.

use super::domains::DomainName;
use super::{StudyConfig, tables};
use crate::domain::Domain;
use crate::pipeline::{Ctx, Outputs, Partition, Read, Stage};
use crate::report::{self as rep, Cell, MetricRow, OilRow, ReportSettings};
use crate::table::{self, Column, DType, Frame, TableSpec};

pub struct Report;

impl Stage<StudyConfig> for Report {
    fn name(&self) -> &'static str {
        "report"
    }
    fn about(&self) -> &'static str {
        "Write REPORT.md with the paper's Tables 2-3, Figures 4-6, F1 by feedback type and its claims, checked"
    }
    fn version(&self) -> u32 {
        // 2: degenerate runs counted per cell; Figure 5; F1 by feedback type.
        // 3: a cell of one defined run among several has no standard error
        // and decides no claim.
        3
    }
    fn headline(&self) -> Option<&'static str> {
        Some("REPORT.md")
    }
    fn files_about(&self) -> &'static str {
        "REPORT.md; figure4_<domain>, figure5_<domain>, figure6_<domain> and figure_f1_<domain> as .png and .svg, with the data behind each \
         (figure*_data.parquet); table2.parquet, table3.parquet and claims.parquet (each claim part's verdict)"
    }
    fn partition_keys(&self) -> &'static [&'static str] {
        &[]
    }
    fn reads(&self) -> Vec<Read<StudyConfig>> {
        // Every evaluate partition's tables.
        let mut v: Vec<Read<StudyConfig>> = [&tables::METRICS, &tables::OIL]
            .map(|t| Read::with(t, |cfg, _| super::evaluate::Evaluate.partitions(cfg)))
            .into();
        v.push(Read::with(&tables::COVERAGE, |cfg, _| {
            super::coverage::Coverage.partitions(cfg)
        }));
        v
    }
    fn writes(&self) -> Vec<&'static TableSpec> {
        vec![]
    }
    fn uses_seed(&self) -> bool {
        false
    }
    fn partitions(&self, _: &StudyConfig) -> Vec<Partition> {
        vec![Partition::root()]
    }
    fn settings(&self, cfg: &StudyConfig, _: &Partition) -> serde_json::Value {
        let r = &cfg.report;
        serde_json::json!({
            "table_budget": r.table_budget.map(|b| b.0),
            "claim_k": r.claim_k,
            "wide_margin": r.wide_margin,
            "far_less_ratio": r.far_less_ratio.0,
        })
    }
    fn run(&self, ctx: &Ctx<'_, StudyConfig>) -> anyhow::Result<Outputs> {
        let (mut metrics, mut oil) = (Vec::new(), Vec::new());
        for p in super::evaluate::Evaluate.partitions(ctx.cfg) {
            let (d, o, t, m) = (p.get("domain"), p.get("oracle"), p.get("type"), p.get("method"));
            let f = ctx.read(&tables::METRICS, &p)?;
            for i in 0..f.len() {
                metrics.push(MetricRow {
                    domain: d.into(),
                    oracle: o.into(),
                    feedback: t.into(),
                    method: m.into(),
                    run: f.i32("run")[i],
                    budget: f.i32("budget")[i],
                    subset: f.str("subset")[i].clone(),
                    f1: f.opt_f64("f1")[i],
                    precision: f.opt_f64("precision")[i],
                    recall: f.opt_f64("recall")[i],
                    accuracy: f.opt_f64("accuracy")[i],
                    average_precision: f.opt_f64("average_precision")[i],
                    mse: f.opt_f64("mse")[i],
                    n_flagged: f.i32("n_flagged")[i],
                    n_states: f.i32("n_states")[i],
                });
            }
            let f = ctx.read(&tables::OIL, &p)?;
            for i in 0..f.len() {
                oil.push(OilRow {
                    domain: d.into(),
                    oracle: o.into(),
                    feedback: t.into(),
                    run: f.i32("run")[i],
                    budget: f.i32("budget")[i],
                    agent: f.str("agent")[i].clone(),
                    reward: f.f64("reward")[i],
                    query_rate: f.f64("query_rate")[i],
                });
            }
        }
        let coverage = read_coverage(ctx)?;
        let r = &ctx.cfg.report;
        let settings = ReportSettings {
            table_budget: r.table_budget.map(|b| b.0 as i32),
            claim_k: r.claim_k,
            wide_margin: r.wide_margin,
            far_less_ratio: r.far_less_ratio.0,
        };
        let report = rep::build(&metrics, &oil, &coverage, &settings);
        let mut files = vec![("REPORT.md".to_string(), report.markdown.into_bytes())];
        for fig in report.figures {
            files.push((format!("{}.png", fig.name), fig.png));
            files.push((format!("{}.svg", fig.name), fig.svg.into_bytes()));
        }
        for t in &report.tables {
            files.push((format!("{}.parquet", t.name), table::encode(&summary_frame(t)?)));
        }
        Ok(Outputs {
            frames: Vec::new(),
            files,
        })
    }
}

/// Every `coverage` partition at the table budget (the configured one, else
/// the largest budget), for Figure 5.
fn read_coverage(ctx: &Ctx<'_, StudyConfig>) -> anyhow::Result<Vec<rep::CoverageSet>> {
    let budgets = ctx.cfg.collect.budgets.values();
    let Some(budget) = ctx
        .cfg
        .report
        .table_budget
        .map(|b| b.0)
        .or_else(|| budgets.iter().copied().max())
    else {
        return Ok(Vec::new());
    };
    let mut out = Vec::new();
    for p in super::coverage::Coverage.partitions(ctx.cfg) {
        let d = p.get("domain").parse::<DomainName>()?;
        let sim: &[&str] = crate::with_domain!(d, |source, _target| source.component_names());
        let f = ctx.read(tables::COVERAGE.with_components(sim), &p)?;
        // The simulator's components, then the hidden feature.
        let mut comps = sim.to_vec();
        comps.push("hidden");
        let cols: Vec<&[i32]> = comps.iter().map(|c| f.i32(c)).collect();
        let states = (0..f.len())
            .filter(|&i| i64::from(f.i32("budget")[i]) == budget as i64)
            .map(|i| rep::CoverageState {
                state: cols.iter().map(|c| c[i]).collect(),
                observations: f.i64("observations")[i],
                blind: f.bool("blind")[i],
            })
            .collect();
        out.push(rep::CoverageSet {
            domain: p.get("domain").into(),
            oracle: p.get("oracle").into(),
            feedback: p.get("type").into(),
            budget: budget as i32,
            components: comps.iter().map(|c| c.to_string()).collect(),
            states,
        });
    }
    Ok(out)
}

/// A report summary table as a frame, its column types read off its cells.
pub(crate) fn summary_frame(t: &rep::SummaryTable) -> anyhow::Result<Frame> {
    let mut specs = Vec::new();
    let mut cols = Vec::new();
    for (c, name) in t.columns.iter().enumerate() {
        let cells = t.rows.iter().map(|r| &r[c]);
        let dtype = match t.rows.first().map(|r| &r[c]) {
            Some(Cell::Str(_)) | None => DType::Str,
            Some(Cell::Int(_)) => DType::I64,
            Some(Cell::Float(_)) => DType::F64,
        };
        let column = match dtype {
            DType::Str => Column::Str(
                cells
                    .map(|x| match x {
                        Cell::Str(s) => Ok(s.clone()),
                        _ => Err(anyhow::anyhow!("{}: column `{name}` mixes types", t.name)),
                    })
                    .collect::<anyhow::Result<_>>()?,
            ),
            DType::I64 => Column::I64(
                cells
                    .map(|x| match x {
                        Cell::Int(v) => Ok(*v),
                        _ => Err(anyhow::anyhow!("{}: column `{name}` mixes types", t.name)),
                    })
                    .collect::<anyhow::Result<_>>()?,
            ),
            _ => Column::OptF64(
                cells
                    .map(|x| match x {
                        Cell::Float(v) => Ok(*v),
                        _ => Err(anyhow::anyhow!("{}: column `{name}` mixes types", t.name)),
                    })
                    .collect::<anyhow::Result<_>>()?,
            ),
        };
        specs.push((name.clone(), dtype, dtype == DType::F64));
        cols.push(column);
    }
    let spec = table::dynamic_spec(&t.name, &specs);
    Ok(Frame::new(
        spec,
        spec.columns.iter().map(|c| c.name).zip(cols).collect(),
    )?)
}
