//! Stage `report` of the feedback study: REPORT.md with the observers'
//! estimated reliabilities, the learning curve and the states most likely
//! to be blind spots, written to `<data>/report/`. The content is
//! `crate::report::feedback`'s.

use super::FeedbackConfig;
use super::tables::{EVALUATION, FEEDBACK, OBSERVERS, STATE_SCORES, STATES, TRUTH, read_states, read_truth};
use crate::pipeline::{Ctx, Outputs, Partition, Read, Stage};
use crate::report::feedback::{self as rep, DsRow, EvalRow, FeedbackReport, ObserverRow, TopRow};
use crate::study::model::ModelStudy;
use crate::study::{Method, tables};
use crate::table::{self, TableSpec};

pub struct Report;

/// The ds partition, when DS is among the methods.
fn ds_partitions(cfg: &FeedbackConfig, _: &Partition) -> Vec<Partition> {
    cfg.model_partitions()
        .into_iter()
        .filter(|p| p.get("method") == Method::Ds.name())
        .collect()
}

impl Stage<FeedbackConfig> for Report {
    fn name(&self) -> &'static str {
        "report"
    }
    fn about(&self) -> &'static str {
        "Write REPORT.md: the observers' estimated reliabilities, the learning curve, and where to ask for help"
    }
    fn version(&self) -> u32 {
        // 2: says when runs share their labels.
        // 3: a figure over one run has no standard error.
        // 4: very large or small feature values in powers of ten, small
        // weights in three digits, DS cells stopped unconverged named.
        4
    }
    fn headline(&self) -> Option<&'static str> {
        Some("REPORT.md")
    }
    fn files_about(&self) -> &'static str {
        "REPORT.md; learning_curve.png and .svg; observers.parquet, learning_curve_data.parquet and top_states.parquet"
    }
    fn partition_keys(&self) -> &'static [&'static str] {
        &[]
    }
    fn reads(&self) -> Vec<Read<FeedbackConfig>> {
        let every = |cfg: &FeedbackConfig, _: &Partition| cfg.model_partitions();
        vec![
            Read::keys(&STATES, &[]),
            Read::keys(&TRUTH, &[]),
            Read::keys(&FEEDBACK, &[]),
            Read::keys(&OBSERVERS, &[]),
            Read::with(&tables::DS_PARAMS, ds_partitions),
            Read::with(&EVALUATION, every),
            Read::with(&STATE_SCORES, every),
        ]
    }
    fn writes(&self) -> Vec<&'static TableSpec> {
        vec![]
    }
    fn uses_seed(&self) -> bool {
        false
    }
    fn partitions(&self, _: &FeedbackConfig) -> Vec<Partition> {
        vec![Partition::root()]
    }
    fn settings(&self, cfg: &FeedbackConfig, _: &Partition) -> serde_json::Value {
        serde_json::json!({ "top": cfg.report.top.0, "order": cfg.sample.order })
    }
    fn run(&self, ctx: &Ctx<'_, FeedbackConfig>) -> anyhow::Result<Outputs> {
        let cfg = ctx.cfg;
        let root = Partition::root();
        let states = read_states(ctx)?;
        let truth = read_truth(ctx, states.keys.len())?;
        let obs = ctx.read(&OBSERVERS, &root)?;
        let fb = ctx.read_columns(&FEEDBACK, &root, Some(&["sim_state_id", "observer", "label"]))?;
        // Each observer's labels against the truth: (blind, labelled 1), (safe, labelled 0).
        let mut rates = vec![[0u64; 4]; obs.len()];
        if let Some(t) = &truth {
            for i in 0..fb.len() {
                let (s, o, l) = (
                    fb.i32("sim_state_id")[i] as usize,
                    fb.i32("observer")[i] as usize,
                    fb.i32("label")[i] == 1,
                );
                let r = &mut rates[o];
                if t[s] {
                    r[0] += 1;
                    r[1] += l as u64;
                } else {
                    r[2] += 1;
                    r[3] += !l as u64;
                }
            }
        }
        let ratio = |a: u64, b: u64| (b > 0).then(|| a as f64 / b as f64);
        let observers = (0..obs.len())
            .map(|o| ObserverRow {
                name: obs.str("name")[o].clone(),
                n_labels: obs.i64("n_labels")[o],
                true_pi_1_1: ratio(rates[o][1], rates[o][0]),
                true_pi_0_0: ratio(rates[o][3], rates[o][2]),
            })
            .collect();
        let mut ds = Vec::new();
        let mut ds_unconverged = std::collections::BTreeSet::new();
        for p in ds_partitions(cfg, &root) {
            let f = ctx.read(&tables::DS_PARAMS, &p)?;
            for i in 0..f.len() {
                if !f.bool("converged")[i] {
                    ds_unconverged.insert((f.i32("budget")[i], f.i32("run")[i]));
                }
                ds.push(DsRow {
                    observer: f.str("observer")[i].clone(),
                    budget: f.i32("budget")[i],
                    pi_1_1: f.f64("pi_1_1")[i],
                    pi_0_0: f.f64("pi_0_0")[i],
                });
            }
        }
        let mut evaluation = Vec::new();
        let parts = cfg.model_partitions();
        for p in &parts {
            let f = ctx.read(&EVALUATION, p)?;
            for i in 0..f.len() {
                evaluation.push(EvalRow {
                    method: p.get("method").into(),
                    budget: f.i32("budget")[i],
                    cv_f1: f.opt_f64("cv_f1")[i],
                    f1: f.opt_f64("f1")[i],
                    query_rate: f.f64("query_rate")[i],
                    predicted_share: f.f64("predicted_share")[i],
                });
            }
        }
        // The states ranked by the first method's scores (DS when listed).
        let top_part = ds_partitions(cfg, &root)
            .into_iter()
            .next()
            .unwrap_or_else(|| parts[0].clone());
        let scores = ctx.read(&STATE_SCORES, &top_part)?;
        let (p, w) = (scores.f64("p_blind"), scores.f64("weight"));
        let mut order: Vec<usize> = (0..scores.len()).collect();
        order.sort_by(|&a, &b| (p[b] * w[b]).total_cmp(&(p[a] * w[a])).then(a.cmp(&b)));
        order.truncate(cfg.report.top.0 as usize);
        let space = &states.space;
        let top = order
            .into_iter()
            .map(|s| TopRow {
                key: states.keys[s].clone(),
                features: space.features(s).to_vec(),
                weight: w[s],
                p_blind: p[s],
                p_blind_se: scores.opt_f64("p_blind_se")[s],
                ask_share: scores.f64("ask_share")[s],
                blind: truth.as_ref().map(|t| t[s]),
            })
            .collect();
        let report = rep::build(&FeedbackReport {
            n_states: states.keys.len(),
            n_labels: fb.len(),
            runs: cfg.sample.runs.0,
            budgets: cfg.budgets().iter().map(|&b| b as i32).collect(),
            methods: cfg
                .aggregate
                .methods
                .iter()
                .map(|m| m.name().to_string())
                .collect(),
            same_labels: cfg.sample.order == super::Order::Time,
            has_truth: truth.is_some(),
            observers,
            ds,
            ds_unconverged: ds_unconverged.into_iter().collect(),
            evaluation,
            feature_names: cfg.input.features.clone(),
            top_method: top_part.get("method").into(),
            top,
        });
        let mut files = vec![("REPORT.md".to_string(), report.markdown.into_bytes())];
        for fig in report.figures {
            files.push((format!("{}.png", fig.name), fig.png));
            files.push((format!("{}.svg", fig.name), fig.svg.into_bytes()));
        }
        for t in &report.tables {
            files.push((
                format!("{}.parquet", t.name),
                table::encode(&crate::study::report::summary_frame(t)?),
            ));
        }
        Ok(Outputs {
            frames: Vec::new(),
            files,
        })
    }
}
