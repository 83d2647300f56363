//! The project's random forest on CSV files, through its linfa interface:
//! fit on a training file, print `P(blind spot)` of every row of a second
//! file, one per line. `tests/python/test_forest_parity.py` runs it beside
//! scikit-learn's `RandomForestClassifier`.
//!
//! ```text
//! cargo run --release --example forest -- TRAIN.csv TEST.csv [key=value ...]
//! ```
//!
//! TRAIN.csv: a header, then one row per sample: the feature columns, then
//! `y` (0/1) and `w` (sample weight). TEST.csv: the feature columns only.
//! Keys: n_estimators, criterion (gini|entropy), max_depth, min_samples_split,
//! min_samples_leaf, max_leaf_nodes, max_features (sqrt|all), bootstrap
//! (true|false), seed.

use std::process::ExitCode;

use anyhow::{Context, bail};
use blindspots::model::{Criterion, ForestError, MaxFeatures, RandomForest, RandomForestParams};
use linfa::Dataset;
use linfa::prelude::{Fit, Predict};
use ndarray::{Array1, Array2};

fn read_csv(path: &str) -> anyhow::Result<(Vec<String>, Vec<Vec<f64>>)> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {path}"))?;
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .with_context(|| format!("{path}: empty file"))?
        .split(',')
        .map(|s| s.trim().to_string())
        .collect();
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let row: Vec<f64> = line
            .split(',')
            .map(|v| v.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .with_context(|| format!("{path}:{}: expected numbers", i + 2))?;
        if row.len() != header.len() {
            bail!(
                "{path}:{}: {} values for {} columns",
                i + 2,
                row.len(),
                header.len()
            );
        }
        rows.push(row);
    }
    Ok((header, rows))
}

fn opt(v: &str) -> anyhow::Result<Option<usize>> {
    Ok(if v == "none" { None } else { Some(v.parse()?) })
}

fn run(args: &[String]) -> anyhow::Result<()> {
    let [train, test, settings @ ..] = args else {
        bail!("usage: forest TRAIN.csv TEST.csv [key=value ...]");
    };
    let mut params = RandomForestParams::new();
    for kv in settings {
        let (k, v) = kv
            .split_once('=')
            .with_context(|| format!("`{kv}`: expected key=value"))?;
        params = match k {
            "n_estimators" => params.n_estimators(v.parse()?),
            "criterion" => params.criterion(match v {
                "gini" => Criterion::Gini,
                "entropy" => Criterion::Entropy,
                _ => bail!("criterion `{v}`: expected gini or entropy"),
            }),
            "max_depth" => params.max_depth(opt(v)?),
            "min_samples_split" => params.min_samples_split(v.parse()?),
            "min_samples_leaf" => params.min_samples_leaf(v.parse()?),
            "max_leaf_nodes" => params.max_leaf_nodes(opt(v)?),
            "max_features" => params.max_features(match v {
                "sqrt" => MaxFeatures::Sqrt,
                "all" => MaxFeatures::All,
                _ => bail!("max_features `{v}`: expected sqrt or all"),
            }),
            "bootstrap" => params.bootstrap(v.parse()?),
            "seed" => params.seed(v.parse()?),
            _ => bail!("unknown key `{k}`"),
        };
    }
    let (header, rows) = read_csv(train)?;
    let d = header
        .len()
        .checked_sub(2)
        .filter(|&d| d > 0)
        .context("TRAIN.csv needs features, y and w")?;
    if header[d] != "y" || header[d + 1] != "w" {
        bail!("{train}: the last two columns must be `y` and `w`");
    }
    let x = Array2::from_shape_fn((rows.len(), d), |(i, j)| rows[i][j]);
    let y = Array1::from_iter(rows.iter().map(|r| r[d] == 1.0));
    let w = Array1::from_iter(rows.iter().map(|r| r[d + 1] as f32));
    let model: RandomForest = Fit::<_, _, ForestError>::fit(&params, &Dataset::new(x, y).with_weights(w))?;
    let (test_header, test_rows) = read_csv(test)?;
    if test_header.len() != d {
        bail!("{test}: {} columns, expected {d}", test_header.len());
    }
    let xt = Array2::from_shape_fn((test_rows.len(), d), |(i, j)| test_rows[i][j]);
    let p: Array1<f64> = model.predict(&xt);
    let mut out = String::with_capacity(p.len() * 20);
    for v in &p {
        out.push_str(&format!("{v:.17}\n"));
    }
    print!("{out}");
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
