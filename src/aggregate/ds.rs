//! Dawid-Skene EM (Dawid & Skene 1979) for K classes and several observers,
//! plus the constrained variant used for feedback without action-mismatch
//! noise (docs/METHOD.md §5).
//!
//! Model: item `i` has a hidden class `j` drawn from `prior`; observer `o`
//! reports label `l` with probability `confusion[o][j][l]`, independently
//! per label. EM starts from each item's pooled label fractions, then
//! alternates M-step (prior = mean posterior, confusion = row-normalised
//! posterior-weighted counts) and E-step (posterior ∝ prior × Π pi^count,
//! in log space with log-sum-exp, so hundreds of labels on one item cannot
//! underflow). EM works on the distinct count rows of [`Counts`], weighted
//! by how many items share each, and all buffers are allocated once before
//! the loop. This file
//! does no IO, draws no random numbers and knows nothing about blind spots
//! beyond "class 0 = safe, class 1 = blind spot" in the constrained variant.
//!
//! Numerical conventions (each chosen so that no NaN can arise):
//! - `log 0 = -inf` is used as is. Only non-zero counts are visited, so the
//!   product `0 × log 0` never occurs; a class whose log-joint is `-inf`
//!   gets posterior exactly 0 after log-sum-exp.
//! - A confusion row with zero posterior mass (no label of that observer
//!   falls on an item with mass in that class) is set to uniform `1/K`. Any
//!   row maximises the EM objective there (its weight is 0), so this keeps
//!   EM's monotonicity and avoids a 0/0.
//! - An item without labels starts from the uniform posterior; afterwards
//!   its posterior equals the prior and it adds `log Σ prior = 0` to the
//!   log-likelihood. It still counts in the prior's mean, as in the model.
//! - Zero items: empty posterior, uniform prior and rows, no iteration.

use super::counts::Counts;

/// Options of [`dawid_skene`]. `Default` gives docs/METHOD.md §5's classic DS.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DsOptions {
    /// Maximum number of EM iterations (one M-step + one E-step each).
    /// With at least one item, at least one iteration runs: 0 behaves as 1.
    pub max_iter: usize,
    /// Convergence threshold on both `Σ|Δprior|` and `Σ|Δconfusion|`
    /// between consecutive M-steps. 0 disables early stopping.
    pub tol: f64,
    /// Constrained DS (needs K >= 2): every observer's class-0 row is fixed
    /// to "always label 0", and items with a reviewed 1 are fixed to class 1.
    pub constrained: bool,
    /// Classic DS only: also fix items with a reviewed 1 to class 1 (a
    /// semi-supervised DS, useful when mixed feedback contains verified
    /// positives). Always on when `constrained` is set. Default off, which
    /// is the plain 1979 model.
    pub clamp_reviewed: bool,
}

impl Default for DsOptions {
    fn default() -> Self {
        DsOptions {
            max_iter: 100,
            tol: 1e-5,
            constrained: false,
            clamp_reviewed: false,
        }
    }
}

/// Output of [`dawid_skene`].
#[derive(Clone, Debug, PartialEq)]
pub struct DsResult {
    /// `n_items × K`, row-major: `posterior[i * K + j] = P(class j | labels of i)`,
    /// computed from the final `prior` and `confusion`.
    pub posterior: Vec<f64>,
    /// `K` class probabilities.
    pub prior: Vec<f64>,
    /// `n_observers × K × K`: `confusion[(o * K + j) * K + l] = P(label l | class j)`
    /// for observer `o`.
    pub confusion: Vec<f64>,
    /// Number of EM iterations run.
    pub iterations: usize,
    /// Log-likelihood of the final parameters (last entry of the trace).
    pub log_likelihood: f64,
    /// Log-likelihood of the parameters of each iteration's M-step.
    ///
    /// For an unclamped item this is the observed-data (marginal)
    /// `log Σ_j prior_j Π_{o,l} pi[o][j][l]^n`; for a clamped item (class
    /// known to be 1) it is `log(prior_1 Π pi[o][1][l]^n)`, the likelihood of
    /// observing that class and its labels. In the constrained variant an
    /// item with a label 1 has zero likelihood under class 0, so both forms
    /// coincide for every item whose reviewed 1 is among its counts.
    pub log_likelihood_trace: Vec<f64>,
    /// True when the tolerance was met before `max_iter`.
    pub converged: bool,
}

impl DsResult {
    /// Number of classes.
    pub fn k(&self) -> usize {
        self.prior.len()
    }

    /// Number of items.
    pub fn n_items(&self) -> usize {
        self.posterior.len() / self.k()
    }

    /// `P(class j | labels of item i)`.
    pub fn p(&self, item: usize, class: usize) -> f64 {
        self.posterior[item * self.k() + class]
    }

    /// Observer `o`'s `P(label l | class j)`.
    pub fn pi(&self, observer: usize, class: usize, label: usize) -> f64 {
        let k = self.k();
        self.confusion[(observer * k + class) * k + label]
    }

    /// Per item, `P(class 1)` (= P(blind spot) in the study).
    ///
    /// # Panics
    /// If K < 2.
    pub fn p_blind(&self) -> Vec<f64> {
        assert!(self.k() >= 2, "p_blind needs K >= 2");
        self.posterior.chunks_exact(self.k()).map(|row| row[1]).collect()
    }

    /// Per item, the most probable class (ties to the lowest class, so for
    /// K = 2 an item is 1 only when `P(1) > 0.5`) and its posterior
    /// probability as the confidence.
    pub fn hard_labels(&self) -> Vec<(u16, f64)> {
        self.posterior
            .chunks_exact(self.k())
            .map(|row| {
                let mut best = 0;
                for (j, &p) in row.iter().enumerate() {
                    if p > row[best] {
                        best = j;
                    }
                }
                (best as u16, row[best])
            })
            .collect()
    }
}

/// Runs Dawid-Skene EM on `counts`.
///
/// `reviewed_positive[i]` says whether item `i` has a reviewed label-1
/// observation; it is used only when `opts.constrained` or
/// `opts.clamp_reviewed` is set. An empty slice means "none".
///
/// # Panics
/// If `reviewed_positive` is neither empty nor `n_items` long, or if the
/// constrained variant (or clamping with some reviewed positive) is asked
/// for with K < 2.
pub fn dawid_skene(counts: &Counts, reviewed_positive: &[bool], opts: &DsOptions) -> DsResult {
    let n = counts.n_items();
    let k = counts.k();
    let n_obs = counts.n_observers();
    assert!(
        reviewed_positive.is_empty() || reviewed_positive.len() == n,
        "reviewed_positive has {} entries for {n} items",
        reviewed_positive.len()
    );
    let clamp = opts.constrained || opts.clamp_reviewed;
    let clamped: Vec<bool> = (0..n)
        .map(|i| clamp && reviewed_positive.get(i).copied().unwrap_or(false))
        .collect();
    assert!(
        !opts.constrained || k >= 2,
        "constrained Dawid-Skene needs K >= 2"
    );
    assert!(
        k >= 2 || !clamped.iter().any(|&c| c),
        "clamping to class 1 needs K >= 2"
    );

    let uniform = 1.0 / k as f64;
    if n == 0 {
        let mut confusion = vec![uniform; n_obs * k * k];
        if opts.constrained {
            fix_safe_rows(&mut confusion, n_obs, k);
        }
        return DsResult {
            posterior: Vec::new(),
            prior: vec![uniform; k],
            confusion,
            iterations: 0,
            log_likelihood: 0.0,
            log_likelihood_trace: Vec::new(),
            converged: true,
        };
    }

    // EM runs per pattern (distinct count row, see `Counts`): items with
    // equal rows have equal posteriors. Each pattern has a free group
    // (posterior estimated) and a clamped group (posterior fixed to class 1).
    let n_pat = counts.n_patterns();
    let mut w_free = vec![0.0f64; n_pat];
    let mut w_clamped = vec![0.0f64; n_pat];
    for (i, &c) in clamped.iter().enumerate() {
        let p = counts.item_pattern(i);
        if c {
            w_clamped[p] += 1.0;
        } else {
            w_free[p] += 1.0;
        }
    }

    // Initial posterior: pooled label fractions (docs/METHOD.md §5, DS 1979 eq. 3.1).
    let mut post = vec![0.0f64; n_pat * k];
    for (p, row) in post.chunks_exact_mut(k).enumerate() {
        let (cells, cnts) = counts.pattern_row(p);
        let total: u32 = cnts.iter().sum();
        if total == 0 {
            row.fill(uniform);
            continue;
        }
        for (&c, &m) in cells.iter().zip(cnts) {
            row[c as usize % k] += f64::from(m);
        }
        for x in row.iter_mut() {
            *x /= f64::from(total);
        }
    }

    let kk = k * k;
    let mut prior = vec![0.0f64; k];
    let mut prior_old = vec![0.0f64; k];
    let mut conf = vec![0.0f64; n_obs * kk];
    let mut conf_old = vec![0.0f64; n_obs * kk];
    let mut log_prior = vec![0.0f64; k];
    let mut log_conf = vec![0.0f64; n_obs * kk];
    let mut weight = vec![0.0f64; k];
    let mut lj = vec![0.0f64; k];
    let max_iter = opts.max_iter.max(1);
    let mut trace = Vec::with_capacity(max_iter);
    let mut converged = false;
    let mut iterations = 0;

    for it in 1..=max_iter {
        iterations = it;

        // M-step: posterior-weighted counts, then normalise.
        prior.fill(0.0);
        conf.fill(0.0);
        for p in 0..n_pat {
            // Expected number of this pattern's items in each class.
            for (j, w) in weight.iter_mut().enumerate() {
                *w = w_free[p] * post[p * k + j];
            }
            if k >= 2 {
                weight[1] += w_clamped[p];
            }
            for (acc, &w) in prior.iter_mut().zip(&weight) {
                *acc += w;
            }
            let (cells, cnts) = counts.pattern_row(p);
            for (&c, &m) in cells.iter().zip(cnts) {
                let (o, l) = (c as usize / k, c as usize % k);
                let base = o * kk + l;
                let m = f64::from(m);
                for (j, &w) in weight.iter().enumerate() {
                    conf[base + j * k] += w * m;
                }
            }
        }
        for p in prior.iter_mut() {
            *p /= n as f64;
        }
        for row in conf.chunks_exact_mut(k) {
            let s: f64 = row.iter().sum();
            if s > 0.0 {
                for x in row.iter_mut() {
                    *x /= s;
                }
            } else {
                row.fill(uniform);
            }
        }
        if opts.constrained {
            fix_safe_rows(&mut conf, n_obs, k);
        }

        // E-step in log space; its normaliser is the item's log-likelihood.
        for (lp, &p) in log_prior.iter_mut().zip(&prior) {
            *lp = p.ln();
        }
        for (lc, &c) in log_conf.iter_mut().zip(&conf) {
            *lc = c.ln();
        }
        let mut ll = 0.0;
        for p in 0..n_pat {
            lj.copy_from_slice(&log_prior);
            let (cells, cnts) = counts.pattern_row(p);
            for (&c, &m) in cells.iter().zip(cnts) {
                let (o, l) = (c as usize / k, c as usize % k);
                let base = o * kk + l;
                let m = f64::from(m);
                for (j, x) in lj.iter_mut().enumerate() {
                    // m > 0, so a zero probability gives -inf, never NaN.
                    *x += m * log_conf[base + j * k];
                }
            }
            // Guarded: 0 * -inf would be NaN.
            if w_clamped[p] > 0.0 {
                ll += w_clamped[p] * lj[1];
            }
            if w_free[p] == 0.0 {
                continue;
            }
            let row = &mut post[p * k..(p + 1) * k];
            let mx = lj.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            if mx == f64::NEG_INFINITY {
                // Unreachable in exact arithmetic: the class holding most of
                // this pattern's posterior gave all its labels positive
                // mass. Kept so a pathological input yields -inf, not NaN.
                debug_assert!(false, "pattern {p} has zero likelihood under every class");
                ll = f64::NEG_INFINITY;
                row.fill(uniform);
                continue;
            }
            let mut s = 0.0;
            for x in lj.iter_mut() {
                *x = (*x - mx).exp();
                s += *x;
            }
            ll += w_free[p] * (mx + s.ln());
            for (q, &e) in row.iter_mut().zip(&lj) {
                *q = e / s;
            }
        }
        trace.push(ll);

        if it > 1 {
            let d_prior: f64 = prior.iter().zip(&prior_old).map(|(a, b)| (a - b).abs()).sum();
            let d_conf: f64 = conf.iter().zip(&conf_old).map(|(a, b)| (a - b).abs()).sum();
            if d_prior < opts.tol && d_conf < opts.tol {
                converged = true;
                break;
            }
        }
        prior_old.copy_from_slice(&prior);
        conf_old.copy_from_slice(&conf);
    }

    // Expand pattern posteriors to items.
    let mut posterior = vec![0.0f64; n * k];
    for (i, row) in posterior.chunks_exact_mut(k).enumerate() {
        if clamped[i] {
            row[1] = 1.0;
        } else {
            let p = counts.item_pattern(i);
            row.copy_from_slice(&post[p * k..(p + 1) * k]);
        }
    }

    DsResult {
        posterior,
        prior,
        confusion: conf,
        iterations,
        log_likelihood: *trace.last().expect("at least one iteration ran"),
        log_likelihood_trace: trace,
        converged,
    }
}

/// Sets every observer's class-0 row to "label 0 with certainty".
fn fix_safe_rows(conf: &mut [f64], n_obs: usize, k: usize) {
    for o in 0..n_obs {
        let row = &mut conf[o * k * k..o * k * k + k];
        row.fill(0.0);
        row[0] = 1.0;
    }
}
