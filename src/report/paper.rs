//! The values the paper publishes (docs/METHOD.md §8; Tables 2 and 3 of the paper),
//! shown beside ours. The paper gives Table 2 (F1 by feedback type, DS) for
//! Catcher only and Table 3 (oracle-in-the-loop) for FlappyBird only; every
//! other cell is `None` and prints as "—". These are the only numbers in the
//! report not computed from the rows.

/// The paper's protocol: independent runs per cell, and budgets
/// (250, 500, …, 7500 labels).
pub(crate) const RUNS: usize = 50;
pub(crate) const BUDGETS: usize = 30;

/// Paper Table 2: F1 of DS in Catcher, per feedback type, oracle, subset.
pub(crate) fn table2(domain: &str, feedback: &str, oracle: &str, subset: &str) -> Option<f64> {
    if domain != "catcher" {
        return None;
    }
    // strict seen, strict unseen, lenient seen, lenient unseen
    let row: [f64; 4] = match feedback {
        "R-A" => [0.996, 0.994, 0.825, 0.700],
        "R-AM" => [0.997, 0.993, 0.837, 0.833],
        "D-A" => [0.476, 0.453, 0.084, 0.152],
        "D-AM" => [0.487, 0.477, 0.209, 0.274],
        "C" => [0.478, 0.461, 0.636, 0.520],
        _ => return None,
    };
    let col = match (oracle, subset) {
        ("strict", "seen") => 0,
        ("strict", "unseen") => 1,
        ("lenient", "seen") => 2,
        ("lenient", "unseen") => 3,
        _ => return None,
    };
    Some(row[col])
}

/// Paper Table 3: FlappyBird oracle-in-the-loop reward and percentage of
/// steps with a query, per agent (`AQ`, `NQ` or a feedback type) and oracle.
pub(crate) fn table3(domain: &str, agent: &str, oracle: &str) -> Option<(f64, f64)> {
    if !matches!(domain, "flappy" | "flappybird") {
        return None;
    }
    let (strict, lenient) = match agent {
        "AQ" => ((12.69, 100.0), (12.66, 100.0)),
        "NQ" => ((-318.77, 0.0), (-316.17, 0.0)),
        "D-A" => ((-151.15, 25.0), (-373.46, 5.0)),
        "D-AM" => ((-197.84, 20.0), (-186.46, 23.0)),
        "C" => ((-147.21, 21.0), (-125.44, 14.0)),
        _ => return None,
    };
    match oracle {
        "strict" => Some(strict),
        "lenient" => Some(lenient),
        _ => None,
    }
}
