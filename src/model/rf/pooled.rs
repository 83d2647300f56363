//! The bootstrap drawn per pooled row rather than per copy, for cells whose
//! rows have many copies each (all-labels cells: a state's labels of one
//! kind are one pooled row).
//!
//! A tree needs, per pooled row of `m` copies, two numbers of a draw of `N`
//! copies with replacement from `N`: the times its copies were drawn (`T`)
//! and how many distinct copies were drawn (`D`). Drawing all `N` copies
//! one by one costs `N` draws; this costs about one per pooled row:
//!
//! 1. **Poissonised first pass.** Give every copy an independent
//!    Poisson(λ) count, λ < 1. Conditioned on their sum `S`, such counts
//!    are multinomial: `S` draws with replacement from the `N` copies. The
//!    counts of a row's `m` copies are drawn at once, as one outcome
//!    `(T, D)` from a table of their exact joint law (an alias table, one
//!    per `m` up to [`CHUNK`]; a row of more copies is drawn in chunks,
//!    which are independent). If `S > N` (λ is chosen so that this is a
//!    4-sigma event), the pass is drawn again.
//! 2. **Top-up.** The other `N - S` draws are made one by one, uniform over
//!    the copies: a draw into row `r` adds 1 to `T_r`, and a distinct copy
//!    when it lands outside the `D_r` copies already drawn, which, the
//!    copies of a row being exchangeable, happens with probability
//!    `(m - D_r) / m`: exactly when its offset within the row is at least
//!    `D_r`.
//!
//! The result has the law of `N` draws with replacement, per row `(T, D)`
//! jointly, up to the rounding of the tables' probabilities (relative
//! error about 1e-15, so a total variation far below anything a forest
//! could show). The tables are built from `+ - * /` only, so they are the
//! same on every machine.

use std::sync::OnceLock;

use super::{Drawable, Stream};

/// Copies drawn at once at most: a row with more is drawn in chunks.
const CHUNK: usize = 16;

/// λ = 1 - step / STEPS.
const STEPS: u32 = 64;

/// The step `j` of λ = 1 - j / 64 for `n` copies: the smallest with
/// `N (1 - λ) >= 4 sqrt(N)`, so that the first pass exceeds `N` with
/// probability about 3e-5. (`j² N >= 16 · 64²`, in integers.)
fn lambda_step(n: u64) -> u32 {
    let target = 16 * u64::from(STEPS) * u64::from(STEPS);
    let mut j = 1u32;
    while u64::from(j) * u64::from(j) * n < target && j < STEPS - 1 {
        j += 1;
    }
    j
}

/// Whether drawing per pooled row is cheaper than drawing every copy: the
/// first pass draws once per chunk, the top-up about `j N / 64` times,
/// where the per-copy draw takes three copies per random number but then
/// counts each.
fn worthwhile(n: u64, chunks: usize) -> bool {
    let j = lambda_step(n);
    j <= STEPS / 2 && (chunks as u64 + u64::from(j) * n / u64::from(STEPS) + 32) * 2 < n
}

/// One outcome of an alias table: `own` with probability `accept / 2^shift`
/// of this slot, else `other`.
#[derive(Clone, Copy, Debug)]
struct Slot {
    accept: u64,
    own: u32,
    other: u32,
}

/// The joint law of `(T, D)` for `m` copies, as an alias table: outcome
/// `T << 8 | D`.
#[derive(Debug)]
struct Joint {
    shift: u32,
    mask: u64,
    slots: Vec<Slot>,
}

impl Joint {
    /// An alias table over `outcomes` (value, probability); the
    /// probabilities need not sum to 1.
    fn new(outcomes: &[(u32, f64)]) -> Joint {
        let k = outcomes.len().next_power_of_two().max(2);
        let total: f64 = outcomes.iter().map(|o| o.1).sum();
        let mut scaled: Vec<f64> = (0..k)
            .map(|i| outcomes.get(i).map_or(0.0, |o| o.1 * k as f64 / total))
            .collect();
        let value = |i: usize| outcomes.get(i).map_or(0, |o| o.0);
        let mut slots: Vec<Slot> = (0..k)
            .map(|i| Slot {
                accept: 0,
                own: value(i),
                other: value(i),
            })
            .collect();
        let shift = 64 - k.trailing_zeros();
        let one = 1u64 << shift;
        let (mut small, mut large): (Vec<usize>, Vec<usize>) = (0..k).partition(|&i| scaled[i] < 1.0);
        let mut accept = vec![1.0; k];
        while let (Some(&s), Some(&l)) = (small.last(), large.last()) {
            small.pop();
            accept[s] = scaled[s];
            slots[s].other = value(l);
            scaled[l] = (scaled[l] + scaled[s]) - 1.0;
            if scaled[l] < 1.0 {
                large.pop();
                small.push(l);
            }
        }
        // What is left (large slots, or small ones short only by rounding)
        // keeps its own outcome.
        for (slot, a) in slots.iter_mut().zip(&accept) {
            slot.accept = if *a >= 1.0 { one } else { (a * one as f64) as u64 };
        }
        Joint {
            shift,
            mask: one - 1,
            slots,
        }
    }

    /// The outcome for the random 64 bits `x`: the slot from the top bits,
    /// the choice within it from the others.
    #[inline]
    fn sample(&self, x: u64) -> u32 {
        let s = &self.slots[(x >> self.shift) as usize];
        if x & self.mask < s.accept { s.own } else { s.other }
    }
}

/// `e^-x` for `0 <= x <= 1` from its series, in `+ - * /` only (so the same
/// everywhere, unlike a libm's `exp`).
fn exp_neg(x: f64) -> f64 {
    let (mut sum, mut term) = (0.0, 1.0);
    for k in 1..=30 {
        sum += term;
        term *= -x / f64::from(k);
    }
    sum
}

/// The tables of step `j`, `m = 1..=CHUNK` at index `m - 1`, built once per
/// process.
fn tables(j: u32) -> &'static [Joint] {
    static TABLES: [OnceLock<Vec<Joint>>; STEPS as usize] = [const { OnceLock::new() }; STEPS as usize];
    TABLES[j as usize].get_or_init(|| build(f64::from(STEPS - j) / f64::from(STEPS)))
}

/// Largest `T` kept: for `m = 16` and λ < 1, `P(T > 96)` is below 1e-40.
const T_MAX: usize = 96;
/// Largest count of one copy kept: `λ^40 / 40!` is below 1e-47.
const K_MAX: usize = 40;
/// Outcomes less likely than this are left out (at most about 1e-22 of
/// probability in all).
const TINY: f64 = 1e-25;

/// Joint laws of `(T, D)` for `m = 1..=CHUNK` copies each Poisson(λ), by
/// adding one copy at a time: `p_m(t, d) = p_{m-1}(t, d) q_0 +
/// Σ_k p_{m-1}(t - k, d - 1) q_k`.
fn build(lambda: f64) -> Vec<Joint> {
    let mut q = Vec::with_capacity(K_MAX + 1);
    let mut term = exp_neg(lambda);
    for k in 0..=K_MAX {
        q.push(term);
        term *= lambda / (k + 1) as f64;
    }
    let width = CHUNK + 1;
    // p[t * width + d]
    let mut p = vec![0.0; (T_MAX + 1) * width];
    p[0] = 1.0;
    let mut out = Vec::with_capacity(CHUNK);
    for m in 1..=CHUNK {
        let mut next = vec![0.0; p.len()];
        for t in 0..=T_MAX {
            for d in 0..m {
                let v = p[t * width + d];
                if v == 0.0 {
                    continue;
                }
                next[t * width + d] += v * q[0];
                for (k, &qk) in q.iter().enumerate().skip(1).take_while(|&(k, _)| t + k <= T_MAX) {
                    next[(t + k) * width + d + 1] += v * qk;
                }
            }
        }
        p = next;
        let outcomes: Vec<(u32, f64)> = (0..=T_MAX)
            .flat_map(|t| (0..=m).map(move |d| (t, d)))
            .filter_map(|(t, d)| {
                let v = p[t * width + d];
                (v >= TINY).then_some(((t as u32) << 8 | d as u32, v))
            })
            .collect();
        out.push(Joint::new(&outcomes));
    }
    out
}

/// A bootstrap's draw per pooled row ([the module](self)).
pub(super) struct PooledDraw {
    /// Copies in all (`N`).
    n: u32,
    /// The step of λ.
    step: u32,
    /// (drawable row, copies) per chunk; the copies of rows the bootstrap
    /// draws but no tree reads (weight 0) are chunks of the last slot.
    chunks: Vec<(u32, u8)>,
    /// Per copy, its drawable row (the last slot for the others).
    row_of: Vec<u32>,
    /// Per drawable row, its first copy (0 for the last slot).
    first: Vec<u32>,
    /// Per drawable row and the last slot: times drawn, distinct copies
    /// drawn.
    pub(super) times: Vec<u32>,
    pub(super) distinct: Vec<u32>,
}

/// The chunks of a draw over `n` copies of which `rows` can be drawn into a
/// tree: (drawable row, copies) for each row's copies, at most [`CHUNK`]
/// to a chunk, then the other copies' (weight 0) under the slot after the
/// rows.
fn chunks_of(rows: &Drawable, n: u32) -> impl Iterator<Item = (u32, u8)> + '_ {
    let in_rows: u32 = rows.rows.iter().map(|r| r.c1 - r.c0).sum();
    let sink = (rows.rows.len() as u32, n - in_rows);
    let split = |(row, m): (u32, u32)| {
        (0..m.div_ceil(CHUNK as u32)).map(move |k| (row, (m - k * CHUNK as u32).min(CHUNK as u32) as u8))
    };
    rows.rows
        .iter()
        .enumerate()
        .map(|(i, r)| (i as u32, r.c1 - r.c0))
        .chain(std::iter::once(sink))
        .flat_map(split)
}

impl PooledDraw {
    /// Whether drawing `n` copies of which `rows` can be drawn into a tree
    /// is cheaper per pooled row (counted before anything is built).
    pub(super) fn worthwhile_for(rows: &Drawable, n: u32) -> bool {
        worthwhile(u64::from(n), chunks_of(rows, n).count())
    }

    /// The draw over `n` copies of which `rows` can be drawn into a tree.
    pub(super) fn new(rows: &Drawable, n: u32) -> PooledDraw {
        let sink = rows.rows.len() as u32;
        let mut row_of = vec![sink; n as usize];
        for (i, r) in rows.rows.iter().enumerate() {
            row_of[r.c0 as usize..r.c1 as usize].fill(i as u32);
        }
        PooledDraw {
            n,
            step: lambda_step(u64::from(n)),
            chunks: chunks_of(rows, n).collect(),
            row_of,
            first: rows.rows.iter().map(|r| r.c0).chain([0]).collect(),
            times: vec![0; rows.rows.len() + 1],
            distinct: vec![0; rows.rows.len() + 1],
        }
    }

    /// One bootstrap: `times` and `distinct` of every drawable row.
    pub(super) fn draw(&mut self, s: &mut Stream) {
        let tables = tables(self.step);
        let n = u64::from(self.n);
        let drawn = loop {
            self.times.fill(0);
            self.distinct.fill(0);
            let mut drawn = 0u64;
            for &(row, m) in &self.chunks {
                let o = tables[usize::from(m) - 1].sample(s.next_u64());
                self.times[row as usize] += o >> 8;
                self.distinct[row as usize] += o & 0xff;
                drawn += u64::from(o >> 8);
            }
            if drawn <= n {
                break drawn;
            }
        };
        let (times, distinct) = (&mut self.times, &mut self.distinct);
        let (row_of, first) = (&self.row_of, &self.first);
        super::uniform_draws(s, n as usize, (n - drawn) as usize, |c| {
            let r = row_of[c] as usize;
            times[r] += 1;
            distinct[r] += u32::from(c as u32 - first[r] >= distinct[r]);
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_table_is_the_joint_law_of_its_copies() {
        // T of m Poisson(λ) copies is Poisson(λ m); D is Binomial(m,
        // 1 - e^-λ). Read the tables' slots back into probabilities.
        for j in [1, 3, 20, 32] {
            let lambda = f64::from(STEPS - j) / f64::from(STEPS);
            for (i, joint) in tables(j).iter().enumerate() {
                let m = (i + 1) as f64;
                let k = joint.slots.len() as f64;
                let one = (joint.mask as f64) + 1.0;
                let (mut total, mut mean_t, mut mean_d) = (0.0, 0.0, 0.0);
                for s in &joint.slots {
                    let a = s.accept as f64 / one;
                    for (o, p) in [(s.own, a / k), (s.other, (1.0 - a) / k)] {
                        total += p;
                        mean_t += p * f64::from(o >> 8);
                        mean_d += p * f64::from(o & 0xff);
                    }
                }
                assert!((total - 1.0).abs() < 1e-12, "j {j} m {m}: {total}");
                assert!((mean_t - lambda * m).abs() < 1e-9, "j {j} m {m}: E T {mean_t}");
                let d = m * (1.0 - exp_neg(lambda));
                assert!((mean_d - d).abs() < 1e-9, "j {j} m {m}: E D {mean_d} vs {d}");
            }
        }
    }

    /// Per row of `copies` copies among `n`, the exact law of (times
    /// drawn, distinct copies drawn) under `n` draws with replacement:
    /// `T` is Binomial(n, m/n), and given `T = t` the distinct copies are
    /// those of `t` balls in `m` urns, `C(m, d) d! S(t, d) / m^t`.
    /// (Up to `t_max`; the rest is taken as 0.)
    fn exact_joint(n: usize, m: usize, t_max: usize) -> Vec<Vec<f64>> {
        let mut stirling = vec![vec![0.0f64; m + 1]; t_max + 1];
        stirling[0][0] = 1.0;
        for t in 1..=t_max {
            for d in 1..=m {
                stirling[t][d] = d as f64 * stirling[t - 1][d] + stirling[t - 1][d - 1];
            }
        }
        let choose = |a: usize, b: usize| (0..b).fold(1.0, |c, i| c * (a - i) as f64 / (i + 1) as f64);
        let fact = |a: usize| (1..=a).fold(1.0, |c, i| c * i as f64);
        let p = m as f64 / n as f64;
        (0..=t_max)
            .map(|t| {
                let pt = choose(n, t) * p.powi(t as i32) * (1.0 - p).powi((n - t) as i32);
                (0..=m)
                    .map(|d| pt * choose(m, d) * fact(d) * stirling[t][d] / (m as f64).powi(t as i32))
                    .collect()
            })
            .collect()
    }

    /// Whether `observed` counts fit the law `expected` (probabilities):
    /// Pearson's chi-square over the outcomes expected at least 5 times
    /// (the rest pooled), against its 1e-6 upper quantile.
    fn fits(observed: &[Vec<u64>], expected: &[Vec<f64>], draws: u64) -> Result<(), String> {
        let (mut chi, mut cells) = (0.0, 0usize);
        let (mut rest_o, mut rest_e) = (0.0, 0.0);
        for (o_row, e_row) in observed.iter().zip(expected) {
            for (&o, &p) in o_row.iter().zip(e_row) {
                let e = p * draws as f64;
                if e >= 5.0 {
                    chi += (o as f64 - e).powi(2) / e;
                    cells += 1;
                } else {
                    rest_o += o as f64;
                    rest_e += e;
                }
            }
        }
        if rest_e > 0.0 {
            chi += (rest_o - rest_e).powi(2) / rest_e.max(1.0);
            cells += 1;
        }
        let df = (cells - 1) as f64;
        // Wilson-Hilferty, z = 4.75.
        let a = 2.0 / (9.0 * df);
        let critical = df * (1.0 - a + 4.75 * a.sqrt()).powi(3);
        if chi < critical {
            Ok(())
        } else {
            Err(format!(
                "chi-square {chi:.1} over {cells} cells, critical {critical:.1}"
            ))
        }
    }

    /// The points of [`check_law`]: their copies, binned, and their pooled
    /// rows' copies.
    fn law_data(filler: u32) -> ([u32; 7], crate::model::rf::Binned, Vec<u64>) {
        let copies = [1u32, 3, 16, 21, 7, 5, filler];
        let x: Vec<f64> = (0..7).map(f64::from).collect();
        let y = [true, false, true, false, true, false, true];
        let w = [1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 1.0];
        let data = crate::model::rf::Binned::new(&x, 1, &y, &w).unwrap();
        let mult = data.pool_multiplicity(&copies);
        (copies, data, mult)
    }

    /// Draws `draws` bags over points of 1, 3, 16, 21 (two chunks) and 7
    /// copies, one of 5 copies of weight 0 (drawn, but never in a tree)
    /// and one of `filler` copies, per copy or per pooled row; checks each
    /// of the first five rows' (times, distinct) against its exact law and
    /// returns `N` and the covariance of the times of the rows of 16 and
    /// 21 copies.
    fn check_law(filler: u32, pooled: bool, draws: u64) -> (usize, f64) {
        use crate::model::rf::{Bag, Bootstrap};
        let (copies, data, mult) = law_data(filler);
        let n: usize = copies.iter().sum::<u32>() as usize;
        let mut row_of_point = [0usize; 7];
        for k in 0..7 {
            row_of_point[data.point_of(k)] = k;
        }
        let mut boot = Bootstrap::with_pooled(&data, &mult, Some(pooled));
        let mut bag = Bag::default();
        let mut seen: Vec<Vec<Vec<u64>>> = copies[..5]
            .iter()
            .map(|&m| vec![vec![0; m as usize + 1]; n + 1])
            .collect();
        let (mut sum_ab, mut sum_a, mut sum_b) = (0.0, 0.0, 0.0);
        for seed in 0..draws {
            boot.draw(seed, &mut bag);
            if let Some(p) = &boot.pooled {
                assert_eq!(p.times.iter().sum::<u32>() as usize, n, "every draw is N copies");
            }
            let mut times = [0u32; 5];
            for (&point, t) in bag.points.iter().zip(&bag.rows) {
                let k = row_of_point[point as usize];
                if k >= 5 {
                    continue;
                }
                let (time, distinct) = ((t.pos + t.neg) as u32, t.count);
                times[k] = time;
                seen[k][time as usize][distinct as usize] += 1;
            }
            // Rows never drawn are not in the bag.
            for (k, &t) in times.iter().enumerate() {
                if t == 0 {
                    seen[k][0][0] += 1;
                }
            }
            let (a, b) = (f64::from(times[2]), f64::from(times[3]));
            sum_ab += a * b;
            sum_a += a;
            sum_b += b;
        }
        for (k, &m) in copies[..5].iter().enumerate() {
            let exact = exact_joint(n, m as usize, 120);
            fits(&seen[k], &exact, draws)
                .unwrap_or_else(|e| panic!("N {n}, pooled {pooled}, row of {m} copies: {e}"));
        }
        let d = draws as f64;
        (n, sum_ab / d - (sum_a / d) * (sum_b / d))
    }

    #[test]
    fn both_draws_have_the_law_of_n_draws_with_replacement() {
        // 393 copies, λ = 51/64: drawn per pooled row unless told.
        let (_, data, mult) = law_data(340);
        assert!(
            crate::model::rf::Bootstrap::new(&data, &mult).pooled.is_some(),
            "393 copies in 29 chunks"
        );
        assert_eq!(lambda_step(393), 13);
        for pooled in [false, true] {
            let (n, cov) = check_law(340, pooled, 200_000);
            // The multinomial's negative dependence (independent Poisson
            // counts would have none): Cov(T_a, T_b) = -N p_a p_b = -0.855,
            // with a standard error of 0.04 here.
            let want = -(n as f64) * (16.0 / n as f64) * (21.0 / n as f64);
            assert!((cov - want).abs() < 0.25, "pooled {pooled}: cov {cov} vs {want}");
        }
        // As many copies as an all-labels fold at budget 7500 (λ = 60/64),
        // per pooled row.
        assert_eq!(lambda_step(6853), 4);
        check_law(6800, true, 50_000);
    }

    #[test]
    fn exp_neg_matches_the_library() {
        for x in [0.0, 1.0 / 64.0, 0.5, 63.0 / 64.0, 1.0] {
            assert!((exp_neg(x) - (-x).exp()).abs() < 1e-15, "{x}");
        }
    }

    #[test]
    fn lambda_leaves_four_deviations_below_n() {
        for n in [17u64, 100, 482, 7462, 100_000] {
            let j = lambda_step(n);
            let gap = n as f64 * f64::from(j) / 64.0;
            assert!(gap >= 4.0 * (n as f64).sqrt() || j == STEPS - 1, "n {n} j {j}");
            assert!(j == 1 || n as f64 * f64::from(j - 1) / 64.0 < 4.0 * (n as f64).sqrt());
        }
        // DS cells (one copy per row) are drawn per copy, all-labels cells
        // (about 7 per row) per row.
        assert!(!worthwhile(482, 482));
        assert!(worthwhile(7462, 1100));
    }
}
