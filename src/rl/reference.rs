//! Parsers for the authors' published tables (docs/METHOD.md §9): `Q.csv` lines
//! `[c0, c1, ...],action,q` and `state_counts.csv` lines `[c0, c1, ...],count`.
//! They map states onto a domain's dense ids and reject anything that does
//! not fit the domain, naming the line. Parsing only: reading the file is the
//! caller's job.

use crate::domain::Domain;

/// Q table (`n_states * n_actions`, row-major) from a `Q.csv` text: one
/// line per state and action, every one present (the authors' files list
/// all of them), so that an empty or truncated file is refused rather than
/// read as zeros.
pub fn parse_reference_q<D: Domain>(d: &D, text: &str) -> Result<Vec<f64>, String> {
    let n_actions = d.n_actions();
    let mut q = vec![0.0f64; d.n_states() * n_actions];
    let mut seen = vec![false; q.len()];
    // Each cell's line, for the gap check below.
    let mut line_of = vec![0usize; q.len()];
    for (n, line) in numbered_lines(text) {
        let (id, rest) = parse_state(d, n, line)?;
        let fields: Vec<&str> = rest.split(',').map(str::trim).collect();
        let [action, value] = fields[..] else {
            return Err(format!(
                "line {n}: expected `,action,q` after the state, found `,{rest}`"
            ));
        };
        let a: usize = action.parse().ok().filter(|&a| a < n_actions).ok_or_else(|| {
            format!(
                "line {n}: expected an action {}, found `{action}`",
                crate::ui::actions(n_actions)
            )
        })?;
        let v: f64 = value
            .parse()
            .ok()
            .filter(|v: &f64| v.is_finite())
            .ok_or_else(|| format!("line {n}: expected a finite Q value, found `{value}`"))?;
        let i = id * n_actions + a;
        if std::mem::replace(&mut seen[i], true) {
            return Err(format!(
                "line {n}: expected one line per state and action, found a second for {:?} action {a}",
                d.state(id)
            ));
        }
        q[i] = v;
        line_of[i] = n;
    }
    if let Some(i) = seen.iter().position(|&s| !s) {
        return Err(format!(
            "expected one line per state and action ({} lines), found {}; the first missing is state {:?} action {}",
            seen.len(),
            seen.iter().filter(|&&s| s).count(),
            d.state(i / n_actions),
            i % n_actions
        ));
    }
    if let Some((cells, message)) = infinite_gap(d, &q) {
        return Err(format!(
            "line {}: {message}",
            cells.map(|c| line_of[c]).into_iter().max().expect("two cells")
        ));
    }
    Ok(q)
}

/// The first state whose Q values are each finite but so far apart that
/// their gap is not (beyond `f64::MAX`: the oracle's gaps would be
/// infinite): its highest and lowest cells, and what is wrong, for the
/// caller to place by the later of the two cells' lines or rows.
pub fn infinite_gap<D: Domain>(d: &D, q: &[f64]) -> Option<([usize; 2], String)> {
    let na = d.n_actions();
    let (s, hi, lo) = q.chunks(na).enumerate().find_map(|(s, row)| {
        let hi = (0..row.len()).max_by(|&a, &b| row[a].total_cmp(&row[b]))?;
        let lo = (0..row.len()).min_by(|&a, &b| row[a].total_cmp(&row[b]))?;
        (!(row[hi] - row[lo]).is_finite()).then_some((s, hi, lo))
    })?;
    let message = format!(
        "state {:?} has Q values {:e} (action {hi}) and {:e} (action {lo}), whose gap is beyond the largest number; expected Q values less than {:e} apart within a state",
        d.state(s),
        q[s * na + hi],
        q[s * na + lo],
        f64::MAX
    );
    Some(([s * na + hi, s * na + lo], message))
}

/// Visit counts per state of `source` from a `state_counts.csv` text: one
/// line per state, every one present (unvisited ones with count 0, as in
/// the authors' files).
pub fn parse_reference_visits<D: Domain>(source: &D, text: &str) -> Result<Vec<u64>, String> {
    let mut counts = vec![0u64; source.n_states()];
    let mut seen = vec![false; counts.len()];
    // Counts are stored as Int64, and their sum makes the weights.
    let mut total: i64 = 0;
    for (n, line) in numbered_lines(text) {
        let (id, rest) = parse_state(source, n, line)?;
        let c = rest.trim();
        let count: i64 = c.parse().ok().filter(|&v: &i64| v >= 0).ok_or_else(|| {
            format!(
                "line {n}: expected a non-negative integer count (at most {}), found `{c}`",
                i64::MAX
            )
        })?;
        total = total
            .checked_add(count)
            .ok_or_else(|| format!("line {n}: the counts so far add up to more than {}", i64::MAX))?;
        counts[id] = count as u64;
        if std::mem::replace(&mut seen[id], true) {
            return Err(format!(
                "line {n}: expected one line per state, found a second for {:?}",
                source.state(id)
            ));
        }
    }
    if let Some(i) = seen.iter().position(|&s| !s) {
        return Err(format!(
            "expected one line per state ({} lines), found {}; the first missing is state {:?}",
            seen.len(),
            seen.iter().filter(|&&s| s).count(),
            source.state(i)
        ));
    }
    if total == 0 {
        return Err(
            "every count is 0; expected visit counts with a positive sum (they weigh the states)".into(),
        );
    }
    Ok(counts)
}

/// Non-blank lines with their 1-based line numbers.
fn numbered_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty())
}

/// Parse the leading `[c0, c1, ...],` of a line into a state id; returns the
/// text after the comma.
fn parse_state<'a, D: Domain>(d: &D, n: usize, line: &'a str) -> Result<(usize, &'a str), String> {
    let names = d.component_names();
    let body = line
        .strip_prefix('[')
        .ok_or_else(|| format!("line {n}: expected `[` opening the state, found `{line}`"))?;
    let (inside, rest) = body
        .split_once(']')
        .ok_or_else(|| format!("line {n}: expected `]` closing the state"))?;
    let rest = rest
        .strip_prefix(',')
        .ok_or_else(|| format!("line {n}: expected `,` after the state's `]`"))?;
    let comps = inside
        .split(',')
        .map(|c| {
            let c = c.trim();
            c.parse::<i32>()
                .map_err(|_| format!("line {n}: expected an integer state component, found `{c}`"))
        })
        .collect::<Result<Vec<i32>, String>>()?;
    if comps.len() != names.len() {
        return Err(format!(
            "line {n}: expected {} state components ({}), found {}",
            names.len(),
            names.join(", "),
            comps.len()
        ));
    }
    let id = d.state_id(&comps).ok_or_else(|| {
        format!(
            "line {n}: expected a state of {} {}, found {comps:?}",
            d.name(),
            d.world().name()
        )
    })?;
    Ok((id, rest))
}
