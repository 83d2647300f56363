//! `blindspots predict`: the learned model put to use. For a table of
//! simulator states, P(blind spot) from a fitted forest and the decision the
//! agent acts on: ask the oracle for help where P reaches the calibrated
//! threshold. Reads the model's tables directly (no stage runs).

use std::path::Path;

use anyhow::{Context, bail};

use super::domains::DomainName;
use super::store::models_from;
use super::{CellKey, StudyConfig, tables};
use crate::cli::{Exit, PredictArgs};
use crate::domain::Domain;
use crate::model::Model;
use crate::pipeline::{Partition, table_path};
use crate::table::{self, Column, DType, Frame};
use crate::ui::Ui;

const KEYS: [&str; 4] = ["domain", "oracle", "type", "method"];

/// Parses `domain=catcher/oracle=strict/type=R-AM/method=ds` (the study's
/// model partition keys `keys`, in order).
pub(crate) fn parse_partition(s: &str, keys_expected: &[&str]) -> anyhow::Result<Partition> {
    let mut pairs = Vec::new();
    for part in s.split('/') {
        let (k, v) = part
            .split_once('=')
            .with_context(|| format!("--model {s}: expected KEY=VALUE parts separated by /"))?;
        pairs.push((k, v));
    }
    let keys: Vec<&str> = pairs.iter().map(|(k, _)| *k).collect();
    if keys != keys_expected {
        match keys_expected {
            [one] => bail!("--model {s}: expected one part, {one}=VALUE"),
            _ => bail!(
                "--model {s}: expected the keys {} in that order",
                keys_expected.join(", ")
            ),
        }
    }
    Ok(Partition::new(&pairs))
}

pub fn predict(cfg: &StudyConfig, data: &Path, ui: &Ui, a: &PredictArgs) -> anyhow::Result<Exit> {
    let part = parse_partition(&a.model, &KEYS)?;
    check_data_folder(data)?;
    check_model_partition(super::status(cfg, data, ui)?, &KEYS, ui, &part)?;
    let d = part.get("domain").parse::<DomainName>()?;
    crate::with_domain!(d, |source, _target| predict_with(&source, data, ui, a, &part))
}

/// A model is read from a data folder a run wrote: one that is not there
/// is named as such (rather than every model in it being "not fitted").
pub(crate) fn check_data_folder(data: &Path) -> anyhow::Result<()> {
    if !data.is_dir() {
        bail!(
            "--data {}: no such folder; expected the data folder a run of this study wrote (`blindspots run` writes it)",
            data.display()
        );
    }
    Ok(())
}

/// The model partition must be one of the study's, and its `fit` and
/// `calibrate` tables those their runs recorded (not damaged, swapped or
/// missing). A stale model (the config or an upstream table changed since)
/// is used, with a warning saying why.
/// `status` is every partition's status; `keys` the model partitions' keys.
pub(crate) fn check_model_partition(
    status: Vec<crate::pipeline::Status>,
    keys: &[&str],
    ui: &Ui,
    part: &Partition,
) -> anyhow::Result<()> {
    let path = part.path();
    let rows: Vec<_> = status
        .into_iter()
        .filter(|r| r.stage == "fit" || r.stage == "calibrate")
        .collect();
    if !rows.iter().any(|r| r.partition == path) {
        let mut values: Vec<Vec<String>> = vec![Vec::new(); keys.len()];
        for r in rows.iter().filter(|r| r.stage == "fit") {
            for (k, kv) in r.partition.split('/').enumerate() {
                let v = kv.split_once('=').map_or(kv, |(_, v)| v).to_string();
                if !values[k].contains(&v) {
                    values[k].push(v);
                }
            }
        }
        let takes: Vec<String> = keys
            .iter()
            .zip(&values)
            .map(|(k, v)| format!("{k}: {}", v.join(", ")))
            .collect();
        bail!(
            "--model {path}: not a model partition of this study ({})",
            takes.join("; ")
        );
    }
    // Tables that are not what the run that wrote them recorded (damaged,
    // swapped, removed, or never written by a run) are refused: the
    // decisions read off them would be no model's.
    for r in rows.iter().filter(|r| r.partition == path) {
        let broken: Vec<String> = r
            .reasons
            .iter()
            .filter(|why| why.outputs_untrusted())
            .map(ToString::to_string)
            .collect();
        if r.reasons
            .iter()
            .any(|why| matches!(why, crate::pipeline::StaleReason::NeverRun))
        {
            bail!(
                "--model {path}: not fitted yet (`{}` has never run for it); `blindspots run` (or `blindspots calibrate`) fits it",
                r.stage
            );
        }
        if !broken.is_empty() {
            bail!(
                "--model {path}: the {} tables do not match the record of the run that wrote them ({}); `blindspots run` rebuilds them",
                r.stage,
                broken.join("; ")
            );
        }
    }
    // One warning, with each stale stage's first reasons.
    let stale: Vec<String> = rows
        .iter()
        .filter(|r| r.partition == path && !r.fresh)
        .map(|r| {
            let why: Vec<String> = r.reasons.iter().take(2).map(ToString::to_string).collect();
            let more = if r.reasons.len() > 2 { "; …" } else { "" };
            format!("{}: {}{more}", r.stage, why.join("; "))
        })
        .collect();
    if !stale.is_empty() {
        ui.warn(&format!(
            "the model {path} is stale ({}); its decisions may not be what the current config and tables make: `blindspots status` says what changed, `blindspots run` updates it",
            stale.join("; ")
        ));
    }
    Ok(())
}

/// The calibrated model of run `a.run`, budget `a.budget` of the model
/// partition `part`, read from its tables under `data`.
pub(crate) fn load_model(
    data: &Path,
    part: &Partition,
    n_features: usize,
    a: &PredictArgs,
) -> anyhow::Result<Model> {
    let read = |spec: &'static crate::table::TableSpec| -> anyhow::Result<Frame> {
        let p = table_path(data, spec, part);
        if !p.exists() {
            bail!(
                "{}: missing; run `blindspots run` (or `blindspots calibrate`) to fit the model first",
                p.display()
            );
        }
        Ok(table::read(&p, spec)?)
    };
    let models = read(&tables::MODELS)?;
    let thresholds = read(&tables::THRESHOLDS)?;
    let forest = table_path(data, &tables::FOREST, part);
    if !forest.exists() {
        bail!(
            "{}: missing; run `blindspots run` (or `blindspots calibrate`) to fit the model first",
            forest.display()
        );
    }
    let origin = forest.display().to_string();
    let all = models_from(n_features, &models, forest, &origin)?;
    let key = CellKey {
        budget: a.budget,
        run: a.run,
    };
    if !all.keys().any(|k| *k == key) {
        let mut budgets: Vec<i32> = all.keys().map(|k| k.budget).collect();
        budgets.dedup();
        bail!(
            "{origin}: no model for run {} budget {}; budgets are {:?} and runs 0 to {}",
            a.run,
            a.budget,
            budgets,
            all.keys().map(|k| k.run).max().unwrap_or(0)
        );
    }
    let fitted = all.fitted(key)?;
    let row = (0..thresholds.len())
        .find(|&i| thresholds.i32("budget")[i] == a.budget && thresholds.i32("run")[i] == a.run)
        .with_context(|| {
            format!(
                "no threshold for run {} budget {}; run `blindspots calibrate`",
                a.run, a.budget
            )
        })?;
    Ok(fitted.with_threshold(thresholds.f64("threshold")[row]))
}

/// `predict`'s decisions row by row, and the output both studies share:
/// their rows' own columns, then `valid`, `p_blind` and `blind_spot`.
pub(crate) struct Decisions {
    p: Vec<Option<f64>>,
    ask: Vec<bool>,
    valid: Vec<bool>,
    n_unknown: usize,
    /// The scored rows' features, row-major, predicted together when the
    /// decisions are written.
    x: Vec<f64>,
    n_features: usize,
}

impl Decisions {
    pub(crate) fn with_capacity(n: usize, n_features: usize) -> Self {
        Decisions {
            p: Vec::with_capacity(n),
            ask: Vec::with_capacity(n),
            valid: Vec::with_capacity(n),
            n_unknown: 0,
            x: Vec::with_capacity(n * n_features),
            n_features,
        }
    }

    /// A row the model scores: its P, and whether the agent asks for help
    /// (P reaches the calibrated threshold), once all rows are in.
    pub(crate) fn score(&mut self, x: &[f64]) {
        assert_eq!(x.len(), self.n_features, "one value per feature");
        self.x.extend_from_slice(x);
        self.p.push(None);
        self.ask.push(false);
        self.valid.push(true);
    }

    /// The scored rows' P and decisions.
    fn decide(&mut self, model: &Model) {
        let p = model.predict_many(&self.x, self.n_features);
        let valid = self.valid.iter().enumerate().filter(|(_, v)| **v);
        for ((i, _), &prob) in valid.zip(&p) {
            self.p[i] = Some(prob);
            self.ask[i] = prob >= model.threshold;
        }
    }

    /// A row unknown to the model (`--allow-unknown`): no P, so never
    /// called safe; the agent asks for help there.
    pub(crate) fn unknown(&mut self) {
        self.n_unknown += 1;
        self.p.push(None);
        self.ask.push(true);
        self.valid.push(false);
    }

    /// Writes `head` (the rows' own columns: `specs` beside `columns`),
    /// `valid`, `after_valid` (a study's own), `p_blind` and `blind_spot`
    /// to `--out`, atomically, and says what it wrote; `unknown` names
    /// the rows `Decisions::unknown` marked (one, several).
    pub(crate) fn write(
        mut self,
        a: &PredictArgs,
        ui: &Ui,
        head: (Vec<(String, DType, bool)>, Vec<Column>),
        after_valid: Option<(&str, DType, Column)>,
        unknown: [&str; 2],
        model: &Model,
    ) -> anyhow::Result<Exit> {
        self.decide(model);
        let (mut specs, mut columns) = head;
        let n = self.valid.len();
        let n_ask = self
            .ask
            .iter()
            .zip(&self.valid)
            .filter(|&(&b, &v)| b && v)
            .count();
        specs.push(("valid".to_string(), DType::Bool, false));
        columns.push(Column::Bool(self.valid));
        if let Some((name, dtype, column)) = after_valid {
            specs.push((name.to_string(), dtype, false));
            columns.push(column);
        }
        specs.extend([
            ("p_blind".to_string(), DType::F64, true),
            ("blind_spot".to_string(), DType::Bool, false),
        ]);
        columns.extend([Column::OptF64(self.p), Column::Bool(self.ask)]);
        let spec = table::dynamic_spec("predictions", &specs);
        let frame = Frame::new(spec, spec.columns.iter().map(|c| c.name).zip(columns).collect())?;
        table::write_atomic(&a.out, &table::encode_for(&a.out, &frame))
            .with_context(|| format!("cannot write {}", a.out.display()))?;
        let unknown = match self.n_unknown {
            0 => String::new(),
            1 => format!(", 1 {} (valid = false; ask for help there)", unknown[0]),
            k => format!(", {k} {} (valid = false; ask for help there)", unknown[1]),
        };
        ui.info(&format!(
            "wrote {} to {}: {} (ask for help where P >= {:.4}){unknown}",
            crate::ui::count(n, "prediction"),
            a.out.display(),
            crate::ui::count(n_ask, "predicted blind spot"),
            model.threshold
        ));
        Ok(Exit::Success)
    }
}

fn predict_with<D: Domain>(
    source: &D,
    data: &Path,
    ui: &Ui,
    a: &PredictArgs,
    part: &Partition,
) -> anyhow::Result<Exit> {
    let model = load_model(data, part, source.component_names().len(), a)?;

    let names = source.component_names();
    let expected = format!(
        "numbers, the {} state components {}",
        source.name(),
        names.join(", ")
    );
    let bytes = table::read_input_file(&a.states)?;
    let t = table::read_user_table(&a.states, &bytes, &[])?;
    let features = Features::read(&t, names, &expected, a.allow_unknown)?;
    let n = t.n_rows;
    let mut x = vec![0.0; names.len()];
    let mut decisions = Decisions::with_capacity(n, names.len());
    let mut ids = Vec::with_capacity(n);
    for i in 0..n {
        let mut empty = None;
        for (c, col) in features.cols.iter().enumerate() {
            x[c] = col[i].unwrap_or(f64::NAN);
            if col[i].is_none() {
                empty = empty.or(Some(c));
            }
        }
        let comps: Option<Vec<i32>> = x
            .iter()
            .map(|&v| {
                (v.is_finite() && v.fract() == 0.0 && v.abs() <= f64::from(i32::MAX)).then_some(v as i32)
            })
            .collect();
        let Some(id) = comps.and_then(|c| source.state_id(&c)) else {
            if !a.allow_unknown {
                if let Some(c) = empty {
                    bail!(
                        "{}: {}: column `{}` is empty; expected {expected}, or pass --allow-unknown to mark such rows valid = false",
                        t.origin,
                        t.place(i),
                        names[c]
                    );
                }
                bail!(
                    "{}: {}: {} is not a state of the {} simulator ({}); give the simulator's states, or pass --allow-unknown to mark such rows valid = false",
                    t.origin,
                    t.place(i),
                    describe_state(names, &x),
                    source.name(),
                    lattice(source)
                );
            }
            ids.push(-1);
            decisions.unknown();
            continue;
        };
        ids.push(id as i32);
        decisions.score(&x);
    }
    let (mut specs, mut columns) = (
        vec![("row".to_string(), DType::I64, false)],
        vec![Column::I64((0..n as i64).collect())],
    );
    features.into_columns(names, &mut specs, &mut columns);
    decisions.write(
        a,
        ui,
        (specs, columns),
        Some(("sim_state_id", DType::I32, Column::I32(ids))),
        [
            "state unknown to the simulator",
            "states unknown to the simulator",
        ],
        &model,
    )
}

/// The state components or features of a table of states a user brought,
/// as numbers, `None` where a cell is empty (CSV) or null (Parquet).
pub(crate) struct Features {
    pub cols: Vec<Vec<Option<f64>>>,
    /// Per column, its integers when it came as integers (written back as
    /// they came, even those too large for `cols` to hold exactly).
    ints: Vec<Option<Vec<Option<i64>>>>,
}

impl Features {
    /// Columns `names` of `t`: integer or float columns of any width, each
    /// integer within 2^53 (so that it is the float the model compares),
    /// or with `lenient` (--allow-unknown) NaN beyond, a row the model
    /// knows nothing of; `expected` says in errors what they are.
    pub(crate) fn read(
        t: &table::UserTable,
        names: &[&str],
        expected: &str,
        lenient: bool,
    ) -> anyhow::Result<Features> {
        let mut out = Features {
            cols: Vec::with_capacity(names.len()),
            ints: Vec::with_capacity(names.len()),
        };
        for &n in names {
            let c = t.require(n, expected)?;
            out.ints.push(match c {
                table::UserColumn::Int(v) => Some(v.clone()),
                _ => None,
            });
            out.cols.push(match c {
                table::UserColumn::Int(v) => v
                    .iter()
                    .enumerate()
                    .map(|(i, x)| {
                        x.map(|x| match exact(t, n, i, x) {
                            Err(_) if lenient => Ok(f64::NAN),
                            other => other,
                        })
                        .transpose()
                    })
                    .collect::<anyhow::Result<_>>()?,
                table::UserColumn::Float(v) => v.clone(),
                other => bail!("{}: {}", t.origin, t.not_numeric(n, other, expected)),
            });
        }
        Ok(out)
    }

    /// The columns as predict writes them: integers (without gaps) as
    /// Int64, else Float64, null where a cell was empty.
    pub(crate) fn into_columns(
        self,
        names: &[&str],
        specs: &mut Vec<(String, DType, bool)>,
        columns: &mut Vec<Column>,
    ) {
        for ((name, col), ints) in names.iter().zip(self.cols).zip(self.ints) {
            if let Some(ints) = ints.filter(|v| v.iter().all(Option::is_some)) {
                specs.push((name.to_string(), DType::I64, false));
                columns.push(Column::I64(ints.into_iter().flatten().collect()));
            } else {
                specs.push((name.to_string(), DType::F64, true));
                columns.push(Column::OptF64(col));
            }
        }
    }
}

/// Integer `x` of row `i` of column `name` as the float a model compares,
/// refused where that float would not be `x` (beyond 2^53 in magnitude:
/// 2^53 + 1 and 2^53 would be one state).
pub(crate) fn exact(t: &table::UserTable, name: &str, i: usize, x: i64) -> anyhow::Result<f64> {
    const EXACT: u64 = 1 << 53;
    if x.unsigned_abs() > EXACT {
        bail!(
            "{}: {}: column `{name}` is {x}, too large to be held exactly as a number; expected integers of at most 2^53 = {EXACT} in magnitude",
            t.origin,
            t.place(i)
        );
    }
    Ok(x as f64)
}

/// `(player_x 12.5, fruit_x 0, fruit_y NaN)`.
fn describe_state(names: &[&str], x: &[f64]) -> String {
    let parts: Vec<String> = names.iter().zip(x).map(|(n, v)| format!("{n} {v}")).collect();
    format!("({})", parts.join(", "))
}

/// The values each component takes in the simulator, shortened:
/// `player_x takes 0, 50, …, 450 (10 values)`.
fn lattice<D: Domain>(d: &D) -> String {
    let names = d.component_names();
    let mut values: Vec<Vec<i32>> = vec![Vec::new(); names.len()];
    for id in 0..d.n_states() {
        for (c, &v) in d.state(id).iter().enumerate() {
            values[c].push(v);
        }
    }
    let parts: Vec<String> = names
        .iter()
        .zip(values)
        .map(|(n, mut v)| {
            v.sort_unstable();
            v.dedup();
            let shown = match v.len() {
                0..=4 => v.iter().map(ToString::to_string).collect::<Vec<_>>().join(", "),
                k => format!("{}, {}, …, {} ({k} values)", v[0], v[1], v[k - 1]),
            };
            format!("{n} takes {shown}")
        })
        .collect();
    parts.join("; ")
}
