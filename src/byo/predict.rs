//! `blindspots predict` in the feedback study: for a table of states (the
//! feature columns of `input.features`, Parquet or CSV), P(blind spot) from
//! a fitted model and whether the agent should ask for help there.

use std::path::Path;

use anyhow::{Context, bail};

use super::FeedbackConfig;
use crate::cli::{Exit, PredictArgs};
use crate::study::model::ModelStudy;
use crate::study::predict::{
    Decisions, Features, check_data_folder, check_model_partition, load_model, parse_partition,
};
use crate::table::{self, Column, DType, UserColumn};
use crate::ui::Ui;

/// Per feature, the least and the greatest value of the study's states (the
/// `states` table `ingest` wrote): beyond them a forest only repeats its
/// edge, so a state there is one the model knows nothing of.
fn feature_ranges(cfg: &FeedbackConfig, data: &Path) -> anyhow::Result<Vec<(f64, f64)>> {
    let spec = super::tables::states_spec(cfg);
    let path = crate::pipeline::table_path(data, spec, &crate::pipeline::Partition::root());
    let f = table::read(&path, spec).with_context(|| {
        format!(
            "{}: the study's states (`blindspots ingest` writes them)",
            path.display()
        )
    })?;
    Ok(super::feature_names(cfg)
        .iter()
        .map(|n| {
            let v = f.f64(n);
            (
                v.iter().copied().fold(f64::INFINITY, f64::min),
                v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            )
        })
        .collect())
}

pub fn predict(cfg: &FeedbackConfig, data: &Path, ui: &Ui, a: &PredictArgs) -> anyhow::Result<Exit> {
    let part = parse_partition(&a.model, FeedbackConfig::KEYS)?;
    check_data_folder(data)?;
    check_model_partition(super::status(cfg, data, ui)?, FeedbackConfig::KEYS, ui, &part)?;
    let names = &cfg.input.features;
    let model = load_model(data, &part, names.len(), a)?;
    let bytes = table::read_input_file(&a.states)?;
    let t = table::read_user_table(&a.states, &bytes, &super::ingest::text_columns(cfg, false))?;
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    let features = Features::read(
        &t,
        &names,
        &format!(
            "numbers, the feature columns of input.features ({})",
            names.join(", ")
        ),
        a.allow_unknown,
    )?;
    let cols = &features.cols;
    let range = feature_ranges(cfg, data)?;
    let n = t.n_rows;
    let mut decisions = Decisions::with_capacity(n, names.len());
    let mut x = vec![0.0; names.len()];
    for i in 0..n {
        let mut ok = true;
        for (c, col) in cols.iter().enumerate() {
            match col[i] {
                Some(v) if v.is_finite() && (range[c].0..=range[c].1).contains(&v) => x[c] = v,
                Some(v) if v.is_finite() => {
                    if !a.allow_unknown {
                        bail!(
                            "{}: {}: column `{}` is {}, outside the states file's {} to {}; the model knows nothing there: \
                             expected a value in that range, or pass --allow-unknown to mark such rows valid = false",
                            t.origin,
                            t.place(i),
                            names[c],
                            crate::ui::number(v),
                            crate::ui::number(range[c].0),
                            crate::ui::number(range[c].1)
                        );
                    }
                    ok = false;
                }
                other => {
                    if !a.allow_unknown {
                        bail!(
                            "{}: {}: column `{}` is {}; expected a finite number, or pass --allow-unknown to mark such rows valid = false",
                            t.origin,
                            t.place(i),
                            names[c],
                            other.map_or("empty".to_string(), crate::ui::number)
                        );
                    }
                    ok = false;
                }
            }
        }
        if ok {
            decisions.score(&x);
        } else {
            decisions.unknown();
        }
    }
    let key = super::KEY_NAMES
        .into_iter()
        .chain(cfg.input.columns.key.as_deref())
        .rev()
        .find_map(|k| Some((k, t.column(k)?)));
    let mut specs = vec![("row".to_string(), DType::I64, false)];
    let mut columns = vec![Column::I64((0..n as i64).collect())];
    if let Some((k, c)) = key {
        // The key keeps its type where the output has one (an integer key
        // of a Parquet file stays an integer, so the predictions join back
        // onto the file), else it is the text the file shows.
        let empty = (0..n).find(|&i| c.is_null(i));
        if let Some(i) = empty {
            bail!(
                "{}: {}: column `{k}` is empty; give every row a key, or drop the column",
                t.origin,
                t.place(i)
            );
        }
        let (dtype, column) = match c {
            UserColumn::Int(v) => (DType::I64, Column::I64(v.iter().flatten().copied().collect())),
            UserColumn::Float(v) => (DType::F64, Column::F64(v.iter().flatten().copied().collect())),
            UserColumn::Str(v) => (DType::Str, Column::Str(v.iter().flatten().cloned().collect())),
            other => (DType::Str, Column::Str((0..n).map(|i| other.show(i)).collect())),
        };
        specs.push((k.to_string(), dtype, false));
        columns.push(column);
    }
    features.into_columns(&names, &mut specs, &mut columns);
    decisions.write(
        a,
        ui,
        (specs, columns),
        None,
        [
            "row the model knows nothing of",
            "rows the model knows nothing of",
        ],
        &model,
    )
}
