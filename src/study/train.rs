//! Stage `train`: the Q tables of every domain's source and target worlds.
//!
//! Per (domain, world) partition, the policy comes from tabular Q-learning
//! (docs/METHOD.md §3), exact value iteration (Catcher only, whose model is known), or
//! a user's Q table (the authors' CSV format or our own `q` Parquet schema).
//! For Catcher both learning methods always run so that the summary can say
//! how far Q-learning is from the exact answer. The RL itself lives in
//! `crate::rl`; this file only chooses, records and evaluates.

use std::path::Path;

use anyhow::{Context, anyhow, bail};

use super::domains::{DomainName, q_frame, q_from_columns};
use super::{PolicySource, StudyConfig, TrainDomain, tables};
use crate::domain::Domain;
use crate::pipeline::{Ctx, Outputs, Partition, Read, Stage};
use crate::rl;
use crate::table::{self, Column, Frame, TableSpec};

pub struct Train;

const WORLDS: [&str; 2] = ["source", "target"];

impl Stage<StudyConfig> for Train {
    fn name(&self) -> &'static str {
        "train"
    }
    fn about(&self) -> &'static str {
        "Learn (or import) the Q tables of each domain's source and target worlds"
    }
    fn version(&self) -> u32 {
        1
    }
    fn partition_keys(&self) -> &'static [&'static str] {
        &["domain", "world"]
    }
    fn reads(&self) -> Vec<Read<StudyConfig>> {
        vec![]
    }
    fn writes(&self) -> Vec<&'static TableSpec> {
        vec![&tables::Q, &tables::LEARNING_CURVE, &tables::TRAIN_SUMMARY]
    }
    fn partitions(&self, cfg: &StudyConfig) -> Vec<Partition> {
        cfg.domains
            .iter()
            .flat_map(|d| WORLDS.map(|w| Partition::new(&[("domain", d.name()), ("world", w)])))
            .collect()
    }
    fn settings(&self, cfg: &StudyConfig, part: &Partition) -> serde_json::Value {
        let d = part
            .get("domain")
            .parse::<DomainName>()
            .expect("partitions come from the config");
        let t = cfg.train.get(d);
        let policy = *t.policy.get_ref();
        let mut s = serde_json::json!({ "policy": policy, "eval_episodes": t.eval_episodes.0 });
        if policy == PolicySource::Import {
            s["import"] = import_path(t, part.get("world")).display().to_string().into();
            // The greedy evaluation episodes stop after this many steps.
            s["max_steps"] = t.q_learning.max_steps.into();
        } else {
            s["q_learning"] = serde_json::to_value(&t.q_learning).expect("plain data");
        }
        s
    }
    fn files(&self, cfg: &StudyConfig, part: &Partition) -> Vec<std::path::PathBuf> {
        let d = part
            .get("domain")
            .parse::<DomainName>()
            .expect("partitions come from the config");
        let t = cfg.train.get(d);
        match t.policy.get_ref() {
            PolicySource::Import => vec![import_path(t, part.get("world")).to_path_buf()],
            _ => vec![],
        }
    }
    fn run(&self, ctx: &Ctx<'_, StudyConfig>) -> anyhow::Result<Outputs> {
        let d = ctx.partition.get("domain").parse::<DomainName>()?;
        let t = ctx.cfg.train.get(d);
        let source_world = ctx.partition.get("world") == "source";
        crate::with_domain!(d, |source, target| {
            train_world(ctx, t, if source_world { &source } else { &target }).map(Outputs::from)
        })
    }
}

fn import_path<'a>(t: &'a TrainDomain, world: &str) -> &'a Path {
    let imp = t.import.as_ref().expect("checked when the config was loaded");
    if world == "source" {
        &imp.source
    } else {
        &imp.target
    }
}

/// A learned or imported Q table with what is known about how it was made.
struct Obtained {
    method: &'static str,
    q: Vec<f64>,
    learned: Option<rl::QLearned>,
    vs_vi: Option<(f64, f64, f64)>,
}

fn train_world<D: Domain>(ctx: &Ctx<'_, StudyConfig>, t: &TrainDomain, d: &D) -> anyhow::Result<Vec<Frame>> {
    let seed = ctx.seed();
    let obtained = match t.policy.get_ref() {
        PolicySource::Import => {
            let path = import_path(t, ctx.partition.get("world"));
            Obtained {
                method: "import",
                q: import_q(ctx, d, path)?,
                learned: None,
                vs_vi: None,
            }
        }
        policy => {
            let mut rng = seed.with("q_learning").rng();
            let learned = rl::q_learning(d, &d.all_starts(), &t.q_learning, &mut rng);
            let vi = d
                .model()
                .map(|m| rl::value_iteration(&m, t.q_learning.discount, 1e-12));
            let vs_vi = vi.as_ref().map(|vi| compare(&learned.q, vi, d.n_actions()));
            match (policy, vi) {
                (PolicySource::ValueIteration, Some(vi)) => Obtained {
                    method: "value_iteration",
                    q: vi,
                    learned: Some(learned),
                    vs_vi,
                },
                (PolicySource::ValueIteration, None) => {
                    anyhow::bail!("{} has no exact model for value iteration", d.name())
                }
                _ => Obtained {
                    method: "q_learning",
                    q: learned.q.clone(),
                    learned: Some(learned),
                    vs_vi,
                },
            }
        }
    };
    let greedy = rl::greedy(&obtained.q, d.n_actions());
    let episodes = t.eval_episodes.0;
    let rewards = rl::run_policy(
        d,
        |s| greedy[s],
        &d.all_starts(),
        episodes,
        t.q_learning.max_steps,
        &mut seed.with("eval").rng(),
    );
    let eval_reward = rewards.iter().sum::<f64>() / rewards.len() as f64;

    let curve = obtained
        .learned
        .as_ref()
        .filter(|_| obtained.method == "q_learning")
        .map_or(&[][..], |l| &l.curve[..]);
    let curve_frame = Frame::new(
        &tables::LEARNING_CURVE,
        vec![
            (
                "episode",
                Column::I64(curve.iter().map(|c| c.episode as i64).collect()),
            ),
            (
                "mean_reward",
                Column::F64(curve.iter().map(|c| c.mean_reward).collect()),
            ),
            (
                "changed",
                Column::I64(curve.iter().map(|c| c.changed as i64).collect()),
            ),
            (
                "greedy_reward",
                Column::OptF64(curve.iter().map(|c| c.greedy_reward).collect()),
            ),
        ],
    )?;
    let l = obtained
        .learned
        .as_ref()
        .filter(|_| obtained.method == "q_learning");
    let summary = Frame::new(
        &tables::TRAIN_SUMMARY,
        vec![
            ("method", Column::Str(vec![obtained.method.to_string()])),
            ("episodes", Column::I64(vec![l.map_or(0, |l| l.episodes as i64)])),
            ("updates", Column::I64(vec![l.map_or(0, |l| l.updates as i64)])),
            ("converged", Column::Bool(vec![l.is_none_or(|l| l.converged)])),
            (
                "selected_episode",
                Column::I64(vec![l.map_or(0, |l| l.selected_episode as i64)]),
            ),
            ("eval_episodes", Column::I64(vec![episodes as i64])),
            ("eval_reward", Column::F64(vec![eval_reward])),
            (
                "vi_max_abs_diff",
                Column::OptF64(vec![obtained.vs_vi.map(|c| c.0)]),
            ),
            (
                "vi_policy_agreement",
                Column::OptF64(vec![obtained.vs_vi.map(|c| c.1)]),
            ),
            (
                "vi_policy_optimal",
                Column::OptF64(vec![obtained.vs_vi.map(|c| c.2)]),
            ),
        ],
    )?;
    if let Some(l) = l {
        ctx.ui.detail(&format!(
            "  {} {}: {} episodes, converged {}, eval reward {eval_reward:.3}",
            d.name(),
            d.world().name(),
            l.episodes,
            l.converged
        ));
    }
    Ok(vec![q_frame(d, &obtained.q)?, curve_frame, summary])
}

/// (largest |Q − Q_vi|, share of states with the same greedy action, share
/// of states whose greedy action is optimal under Q_vi, ties included).
fn compare(q: &[f64], vi: &[f64], na: usize) -> (f64, f64, f64) {
    let max_diff = q.iter().zip(vi).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    let (g, gv) = (rl::greedy(q, na), rl::greedy(vi, na));
    let n = g.len() as f64;
    let agree = g.iter().zip(&gv).filter(|(a, b)| a == b).count() as f64 / n;
    let optimal = g
        .iter()
        .enumerate()
        .filter(|&(s, &a)| {
            let row = &vi[s * na..(s + 1) * na];
            let best = row.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            row[a] >= best - 1e-9
        })
        .count() as f64
        / n;
    (max_diff, agree, optimal)
}

/// Reads a user's Q table: our `q` Parquet schema (by extension) or the
/// authors' CSV format (docs/METHOD.md §9).
fn import_q<D: Domain>(ctx: &Ctx<'_, StudyConfig>, d: &D, path: &Path) -> anyhow::Result<Vec<f64>> {
    let bytes = ctx.read_file(path)?;
    let origin = path.display().to_string();
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("parquet"))
    {
        // The state components, `action` and `q`, of any integer (and for
        // `q` float) type, as Polars or pandas write them; the `q` table's
        // other columns (state_id, greedy_action, is_greedy) are derived
        // here, never read.
        let t = table::read_user_table(path, &bytes, &[])?;
        let ints = |name: &str, what: &str| -> anyhow::Result<Vec<i32>> {
            let expected = format!("integers ({what})");
            let c = t.require(name, what)?;
            let table::UserColumn::Int(v) = c else {
                bail!("{origin}: {}", t.not_numeric(name, c, &expected));
            };
            v.iter()
                .enumerate()
                .map(|(i, x)| match x.map(i32::try_from) {
                    Some(Ok(x)) => Ok(x),
                    Some(Err(_)) => bail!(
                        "{origin}: {}: column `{name}` is {}; expected {expected}",
                        t.place(i),
                        x.unwrap_or(0)
                    ),
                    None => bail!(
                        "{origin}: {}: column `{name}` is empty; expected {expected}",
                        t.place(i)
                    ),
                })
                .collect()
        };
        let what = format!("a {} state component", d.name());
        let comps: Vec<Vec<i32>> = d
            .component_names()
            .iter()
            .map(|n| ints(n, &what))
            .collect::<anyhow::Result<_>>()?;
        let actions = ints("action", "an action index")?;
        let values: Vec<f64> = match t.require("q", "the Q values")? {
            table::UserColumn::Float(v) => v.iter().copied().map(|x| x.unwrap_or(f64::NAN)).collect(),
            table::UserColumn::Int(v) => v.iter().map(|x| x.map_or(f64::NAN, |x| x as f64)).collect(),
            other => bail!("{origin}: {}", t.not_numeric("q", other, "numbers (Q values)")),
        };
        let comps: Vec<&[i32]> = comps.iter().map(Vec::as_slice).collect();
        q_from_columns(d, &comps, &actions, &values, &origin, &|i| t.place(i))
    } else {
        let text = String::from_utf8(bytes).with_context(|| format!("{origin}: not UTF-8 text"))?;
        rl::parse_reference_q(d, &text).map_err(|e| anyhow!("{origin}: {e}"))
    }
}
