//! Tests of the report on synthetic rows whose summaries are known by hand:
//! table cells (means and standard errors), every figure (SVG text with its
//! axis labels, PNG bytes that decode to the expected size and are not
//! blank), each claim coming out both ways, valid Markdown tables, and no
//! panic on missing domains, oracles, types or budgets.

use super::*;

const BUDGETS: [i32; 3] = [250, 500, 1000];
/// Per-run offsets: mean 0, and for any cell mean ± sem is known exactly.
const JITTER: [f64; 4] = [0.01, -0.01, 0.02, -0.02];

/// Knobs of the synthetic study, so tests can doctor one effect at a time.
#[derive(Clone, Copy)]
struct Knobs {
    ds: f64,
    mv: f64,
    al: f64,
    /// Subtracted for trajectory types (D-A, D-AM, C).
    bias_drop: f64,
    /// Subtracted for the lenient oracle.
    lenient_drop: f64,
    model_reward: f64,
    never_reward: f64,
    model_query: f64,
}

const GOOD: Knobs = Knobs {
    ds: 0.9,
    mv: 0.6,
    al: 0.4,
    bias_drop: 0.3,
    lenient_drop: 0.1,
    model_reward: -150.0,
    never_reward: -318.0,
    model_query: 0.2,
};

fn metric_rows(domains: &[&str], k: Knobs) -> Vec<MetricRow> {
    let mut out = Vec::new();
    for d in domains {
        for o in ["strict", "lenient"] {
            for t in ["R-A", "R-AM", "D-A", "D-AM", "C"] {
                for (m, base) in [("ds", k.ds), ("mv", k.mv), ("al", k.al)] {
                    for (run, j) in JITTER.iter().enumerate() {
                        for b in BUDGETS {
                            for sub in ["seen", "unseen", "all"] {
                                let mut f = base + j;
                                if t.starts_with('D') || t == "C" {
                                    f -= k.bias_drop;
                                }
                                if o == "lenient" {
                                    f -= k.lenient_drop;
                                }
                                f += f64::from(b) / 1e5;
                                out.push(MetricRow {
                                    domain: d.to_string(),
                                    oracle: o.into(),
                                    feedback: t.into(),
                                    method: m.into(),
                                    run: run as i32,
                                    budget: b,
                                    subset: sub.into(),
                                    f1: Some(f.clamp(0.0, 1.0)),
                                    precision: None,
                                    recall: Some(0.5),
                                    accuracy: Some(0.9),
                                    average_precision: None,
                                    mse: Some(0.1),
                                    n_flagged: 3,
                                    n_states: 10,
                                });
                            }
                        }
                    }
                }
            }
        }
    }
    out
}

/// Model, AQ and NQ rows; AQ and NQ are repeated for every feedback type,
/// as a study that evaluates them alongside each model would write them.
fn oil_rows(domains: &[&str], k: Knobs) -> Vec<OilRow> {
    let mut out = Vec::new();
    for d in domains {
        for o in ["strict", "lenient"] {
            for t in ["D-A", "D-AM", "C"] {
                for (run, j) in JITTER.iter().enumerate() {
                    for b in BUDGETS {
                        for (agent, reward, q) in [
                            ("model", k.model_reward + 100.0 * j, k.model_query + j),
                            ("always", 12.7 + j, 1.0),
                            ("never", k.never_reward + 100.0 * j, 0.0),
                        ] {
                            out.push(OilRow {
                                domain: d.to_string(),
                                oracle: o.into(),
                                feedback: t.into(),
                                run: run as i32,
                                budget: b,
                                agent: agent.into(),
                                reward,
                                query_rate: q,
                            });
                        }
                    }
                }
            }
        }
    }
    out
}

fn settings() -> ReportSettings {
    ReportSettings {
        table_budget: None,
        claim_k: 1.0,
        wide_margin: 0.1,
        far_less_ratio: 0.5,
    }
}

fn table<'a>(r: &'a Report, name: &str) -> &'a SummaryTable {
    r.tables
        .iter()
        .find(|t| t.name == name)
        .unwrap_or_else(|| panic!("no table {name}"))
}

fn col(t: &SummaryTable, c: &str) -> usize {
    t.columns
        .iter()
        .position(|x| x == c)
        .unwrap_or_else(|| panic!("no column {c}"))
}

fn s(x: &str) -> Cell {
    Cell::Str(x.into())
}

/// The rows of `t` whose string columns match all of `keys`.
fn find<'a>(t: &'a SummaryTable, keys: &[(&str, &str)]) -> Vec<&'a Vec<Cell>> {
    t.rows
        .iter()
        .filter(|r| keys.iter().all(|(c, v)| r[col(t, c)] == s(v)))
        .collect()
}

fn float(c: &Cell) -> Option<f64> {
    match c {
        Cell::Float(x) => *x,
        other => panic!("not a float: {other:?}"),
    }
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-9
}

/// The "**Verdict: ...**" line of claim `c`.
fn verdict(md: &str, c: usize) -> String {
    let head = format!("### Claim {c}:");
    let rest = &md[md.find(&head).unwrap_or_else(|| panic!("no claim {c}"))..];
    let v = &rest[rest.find("**Verdict: ").unwrap() + 11..];
    v[..v.find("**").unwrap()].to_string()
}

#[test]
fn table2_cells_by_hand() {
    // Two runs of one cell: 0.8 and 0.9 -> mean 0.85, sd sqrt(0.005),
    // sem sqrt(0.005)/sqrt(2) = 0.05. A second budget below it is ignored.
    let row = |run, budget, f1| MetricRow {
        domain: "catcher".into(),
        oracle: "strict".into(),
        feedback: "R-AM".into(),
        method: "ds".into(),
        run,
        budget,
        subset: "unseen".into(),
        f1,
        precision: None,
        recall: None,
        accuracy: None,
        average_precision: None,
        mse: None,
        n_flagged: 1,
        n_states: 2,
    };
    let rows = vec![
        row(0, 1000, Some(0.8)),
        row(1, 1000, Some(0.9)),
        row(2, 1000, None), // undefined: left out, not counted as 0
        row(0, 500, Some(0.1)),
    ];
    let r = build(&rows, &[], &[], &settings());
    let t2 = table(&r, "table2");
    let hit = find(
        t2,
        &[
            ("domain", "catcher"),
            ("feedback", "R-AM"),
            ("oracle", "strict"),
            ("subset", "unseen"),
        ],
    );
    assert_eq!(hit.len(), 1);
    assert_eq!(hit[0][col(t2, "budget")], Cell::Int(1000));
    assert!(close(float(&hit[0][col(t2, "mean")]).unwrap(), 0.85));
    assert!(close(float(&hit[0][col(t2, "sem")]).unwrap(), 0.05));
    assert_eq!(hit[0][col(t2, "n")], Cell::Int(2));
    assert_eq!(float(&hit[0][col(t2, "paper")]), Some(0.993));
    // A cell without rows: no value, but the paper's value is still there.
    let empty = find(
        t2,
        &[("feedback", "D-A"), ("oracle", "lenient"), ("subset", "seen")],
    );
    assert_eq!(float(&empty[0][col(t2, "mean")]), None);
    assert_eq!(float(&empty[0][col(t2, "paper")]), Some(0.084));
    assert!(
        r.markdown
            .contains("| R-AM | — | 0.997 | 0.850 ± 0.050 [1 undef] | 0.993 |"),
        "{}",
        r.markdown
    );
    // A fixed table budget picks that budget instead.
    let r = build(
        &rows,
        &[],
        &[],
        &ReportSettings {
            table_budget: Some(500),
            ..settings()
        },
    );
    let t2 = table(&r, "table2");
    let hit = find(
        t2,
        &[("feedback", "R-AM"), ("oracle", "strict"), ("subset", "unseen")],
    );
    assert!(close(float(&hit[0][col(t2, "mean")]).unwrap(), 0.1));
    // One run at that budget: no standard error.
    assert_eq!(float(&hit[0][col(t2, "sem")]), None);
}

#[test]
fn table3_cells_by_hand() {
    let rows = oil_rows(&["flappy"], GOOD);
    let r = build(&[], &rows, &[], &settings());
    let t3 = table(&r, "table3");
    // Model rewards -150 + 100 * JITTER = [-149, -151, -148, -152]: mean
    // -150, sd sqrt(10/3), sem sqrt(10/3)/2. Query 20 + 100 * JITTER %.
    let sem = (10.0f64 / 3.0).sqrt() / 2.0;
    let m = find(t3, &[("agent", "C"), ("oracle", "lenient")]);
    assert_eq!(m.len(), 1);
    assert!(close(float(&m[0][col(t3, "reward_mean")]).unwrap(), -150.0));
    assert!(close(float(&m[0][col(t3, "reward_sem")]).unwrap(), sem));
    assert!(close(float(&m[0][col(t3, "query_pct_mean")]).unwrap(), 20.0));
    assert!(close(float(&m[0][col(t3, "query_pct_sem")]).unwrap(), sem));
    assert_eq!(float(&m[0][col(t3, "paper_reward")]), Some(-125.44));
    // AQ is repeated for three types per run; it still counts 4 runs:
    // 12.7 + JITTER -> mean 12.7, sem sqrt(0.001/3)/2.
    let aq = find(t3, &[("agent", "AQ"), ("oracle", "strict")]);
    assert_eq!(aq[0][col(t3, "n")], Cell::Int(4));
    assert!(close(float(&aq[0][col(t3, "reward_mean")]).unwrap(), 12.7));
    assert!(close(
        float(&aq[0][col(t3, "reward_sem")]).unwrap(),
        (0.001f64 / 3.0).sqrt() / 2.0
    ));
    assert!(close(float(&aq[0][col(t3, "query_pct_mean")]).unwrap(), 100.0));
    assert!(
        r.markdown
            .contains(&format!("| C | {:.2} ± {sem:.2} | -147.21 |", -150.0)),
        "{}",
        r.markdown
    );
    assert!(
        r.markdown
            .contains("| AQ | 12.70 ± 0.01 | 12.69 | 100.0 ± 0.0 | 100 |")
    );
}

fn png_size(png: &[u8]) -> (u32, u32) {
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
    assert_eq!(&png[12..16], b"IHDR");
    let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    (be(&png[16..20]), be(&png[20..24]))
}

/// Catcher coverage of one oracle and type on a 2 × 2 × 2 × 2 corner of
/// the lattice: player_x {0, 50}, fruit_x {250, 300}, fruit_y {0, 50},
/// type {0, 1}. A state's observations are 1 + player_x/50 + 2·(fruit_x
/// = 300) + 4·fruit_y/50 + 100·type, so the type-1 states (not drawn)
/// would show if they were counted. Blind: every bad-fruit state at
/// (0, 250), and one of the two at (50, 250).
fn coverage_set(oracle: &str, feedback: &str) -> CoverageSet {
    let mut states = Vec::new();
    for px in [0, 50] {
        for fx in [250, 300] {
            for fy in [0, 50] {
                for ty in [0, 1] {
                    let obs = 1 + px / 50 + 2 * i64::from(fx == 300) + 4 * fy / 50 + 100 * ty;
                    let blind = ty == 0 && fx == 250 && (px == 0 || fy == 0);
                    states.push(CoverageState {
                        state: vec![px as i32, fx, fy as i32, ty as i32],
                        observations: obs,
                        blind,
                    });
                }
            }
        }
    }
    CoverageSet {
        domain: "catcher".into(),
        oracle: oracle.into(),
        feedback: feedback.into(),
        budget: 1000,
        components: ["player_x", "fruit_x", "fruit_y", "type"]
            .map(String::from)
            .to_vec(),
        states,
    }
}

#[test]
fn figure5_counts_the_bad_fruit_states_by_hand() {
    let sets = [coverage_set("strict", "C"), coverage_set("strict", "D-A")];
    let r = build(&[], &[], &sets, &settings());
    let d = table(&r, "figure5_catcher_data");
    assert_eq!(d.rows.len(), 8, "2 panels × 2 player_x × 2 fruit_x");
    let cell = |px: i64, fx: i64| {
        let hit: Vec<_> = d
            .rows
            .iter()
            .filter(|r| {
                r[col(d, "type")] == s("C")
                    && r[col(d, "player_x")] == Cell::Int(px)
                    && r[col(d, "fruit_x")] == Cell::Int(fx)
            })
            .collect();
        assert_eq!(hit.len(), 1);
        let int = |c: &str| match hit[0][col(d, c)] {
            Cell::Int(v) => v,
            ref other => panic!("{c}: {other:?}"),
        };
        (int("observations"), int("states"), int("blind_states"))
    };
    // Summed over fruit_y, type-0 states only: (1 + 0 + 0) + (1 + 0 + 4).
    assert_eq!(cell(0, 250), (6, 2, 2));
    assert_eq!(cell(50, 250), (8, 2, 1));
    assert_eq!(cell(0, 300), (10, 2, 0));
    assert_eq!(cell(50, 300), (12, 2, 0));
    let f = r
        .figures
        .iter()
        .find(|f| f.name == "figure5_catcher")
        .expect("figure 5");
    for l in ["player_x", "fruit_x", "Strict, C", "Strict, D-A", "darkest = 12"] {
        assert!(f.svg.contains(l), "figure 5 lacks {l}");
    }
    assert!(r.markdown.contains("](figure5_catcher.png)"));
}

#[test]
fn degenerate_runs_are_counted_beside_the_mean_they_affect() {
    let doms = ["catcher"];
    let mut rows = metric_rows(&doms, GOOD);
    // Strict R-A, DS, budget 1000: run 0 flags nothing (its F1 undefined on
    // seen states), run 1 flags every state.
    for r in rows.iter_mut().filter(|r| {
        (
            r.oracle.as_str(),
            r.feedback.as_str(),
            r.method.as_str(),
            r.budget,
        ) == ("strict", "R-A", "ds", 1000)
    }) {
        match r.run {
            0 => {
                r.n_flagged = 0;
                if r.subset == "seen" {
                    r.f1 = None;
                }
            }
            1 => r.n_flagged = r.n_states,
            _ => {}
        }
    }
    let r = build(&rows, &[], &[], &settings());
    let line = r
        .markdown
        .lines()
        .find(|l| l.starts_with("| R-A |") && l.contains('['))
        .unwrap_or_else(|| panic!("no bracket in Table 2:\n{}", r.markdown));
    let cells: Vec<&str> = line.split(" | ").collect();
    // Strict seen: one run without F1, both degenerate runs; strict unseen:
    // the two degenerate runs only.
    assert!(cells[1].ends_with("[1 none, 1 all, 1 undef]"), "{line}");
    assert!(cells[3].ends_with("[1 none, 1 all]"), "{line}");
    assert!(!cells[5].contains('['), "lenient is not degenerate: {line}");
    assert!(
        r.markdown
            .contains("In brackets, the runs of a cell that are degenerate")
    );
    let t2 = table(&r, "table2");
    let hit = find(
        t2,
        &[("feedback", "R-A"), ("oracle", "strict"), ("subset", "seen")],
    );
    assert_eq!(hit[0][col(t2, "runs_flagging_none")], Cell::Int(1));
    assert_eq!(hit[0][col(t2, "runs_f1_undefined")], Cell::Int(1));
    assert_eq!(hit[0][col(t2, "n")], Cell::Int(JITTER.len() as i64 - 1));
    // Without degenerate runs there are no brackets and no legend.
    let clean = build(&metric_rows(&doms, GOOD), &[], &[], &settings());
    assert!(!clean.markdown.contains("In brackets"));
}

#[test]
fn every_figure_is_drawn() {
    let doms = ["catcher", "flappy"];
    let cov = [coverage_set("strict", "C"), coverage_set("lenient", "C")];
    let r = build(
        &metric_rows(&doms, GOOD),
        &oil_rows(&doms, GOOD),
        &cov,
        &settings(),
    );
    let names: Vec<&str> = r.figures.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "figure4_catcher",
            "figure4_flappy",
            "figure_f1_catcher",
            "figure_f1_flappy",
            "figure5_catcher",
            "figure6_catcher",
            "figure6_flappy"
        ]
    );
    for f in &r.figures {
        assert!(
            f.svg.starts_with("<svg") && f.svg.trim_end().ends_with("</svg>"),
            "{}",
            f.name
        );
        let labels: &[&str] = if f.name.starts_with("figure4") {
            &[
                "Budget (oracle labels)",
                "F1 on seen states",
                "DS (Dawid–Skene)",
                "R-AM, Strict",
                "D-AM, Lenient",
            ]
        } else if f.name.starts_with("figure_f1") {
            &[
                "Budget (oracle labels)",
                "F1 on unseen states",
                "Lenient, seen states",
                "D-AM",
            ]
        } else if f.name.starts_with("figure5") {
            &[
                "player_x",
                "fruit_x",
                "Strict, C",
                "Lenient, C",
                "outline: blind spot",
            ]
        } else {
            &[
                "Budget (oracle labels)",
                "Reward per episode",
                "% steps queried",
                "NQ reward",
                "Lenient, D-AM",
            ]
        };
        for l in labels {
            assert!(f.svg.contains(l), "{} lacks {l}", f.name);
        }
        // The PNG decodes, with the size its header states, and shows text
        // and lines (dark pixels) on a white page.
        let (w, h) = png_size(&f.png);
        let dec = png::Decoder::new(std::io::Cursor::new(&f.png));
        let mut reader = dec.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().expect("PNG size")];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (w, h));
        // Figure 5 has a narrower panel per feedback type (one here).
        let min_w = if f.name.starts_with("figure5") { 300 } else { 800 };
        assert!(w >= min_w && h >= 500, "{}: {w}x{h}", f.name);
        let px = &buf[..info.buffer_size()];
        let dark = px.chunks(3).filter(|p| p.iter().all(|&c| c < 100)).count();
        let white = px.chunks(3).filter(|p| p.iter().all(|&c| c == 255)).count();
        assert!(dark > 2000, "{}: {dark} dark pixels", f.name);
        // A heatmap is mostly shaded; a line chart mostly white.
        let min_white = if f.name.starts_with("figure5") {
            px.len() / 3 / 10
        } else {
            px.len() / 3 / 2
        };
        assert!(white > min_white, "{}: a white page", f.name);
        assert!(r.markdown.contains(&format!("]({}.png)", f.name)));
        // Each figure has its data table.
        let data = table(&r, &format!("{}_data", f.name));
        assert!(!data.rows.is_empty());
    }
    // Figure 4 data: DS, strict, R-AM, seen, budget 1000: 0.9 + 0.01 +
    // JITTER -> mean 0.91, sem sqrt(0.001/3)/2.
    let d = table(&r, "figure4_catcher_data");
    let hit = find(d, &[("oracle", "strict"), ("type", "R-AM"), ("method", "ds")]);
    assert_eq!(hit.len(), BUDGETS.len());
    let last = hit
        .iter()
        .find(|x| x[col(d, "budget")] == Cell::Int(1000))
        .unwrap();
    assert!(close(float(&last[col(d, "mean")]).unwrap(), 0.91));
    assert!(close(
        float(&last[col(d, "sem")]).unwrap(),
        (0.001f64 / 3.0).sqrt() / 2.0
    ));
}

#[test]
fn claims_reproduced_on_good_rows() {
    let doms = ["catcher", "flappy"];
    let r = build(
        &metric_rows(&doms, GOOD),
        &oil_rows(&doms, GOOD),
        &[],
        &settings(),
    );
    for c in 1..=4 {
        assert!(
            verdict(&r.markdown, c).starts_with("reproduced"),
            "claim {c}: {}",
            verdict(&r.markdown, c)
        );
    }
    // Claim 1: 2 domains x 2 types x 2 oracles parts, all with data.
    assert!(verdict(&r.markdown, 1).contains("8 of 8 parts hold"));
    // The numbers compared are in the text (DS 0.91 vs MV 0.61 at budget 1000).
    assert!(
        r.markdown.contains("DS 0.9100 ± 0.0091 vs MV 0.6100 ± 0.0091"),
        "{}",
        r.markdown
    );
    let t = table(&r, "claims");
    assert!(t.rows.iter().all(|row| row[col(t, "verdict")] != s("no data")));
    // The paper's own Table 3 fails claim 4 for lenient D-A (-373.46 < NQ).
    let p = find(t, &[("domain", "flappy"), ("oracle", "lenient")])
        .into_iter()
        .find(|row| matches!(&row[col(t, "comparison")], Cell::Str(x) if x.starts_with("D-A model")))
        .unwrap();
    assert_eq!(p[col(t, "paper")], s("not reproduced"));
}

#[test]
fn one_defined_run_has_no_standard_error_and_decides_no_claim() {
    let doms = ["catcher", "flappy"];
    let mut rows = metric_rows(&doms, GOOD);
    // Catcher, strict, R-AM, MV on seen states at the table budget: only
    // run 0 defined (F1 undefined in the other three).
    let cell = |r: &MetricRow| {
        r.domain == "catcher"
            && r.oracle == "strict"
            && r.feedback == "R-AM"
            && r.subset == "seen"
            && r.budget == 1000
    };
    for r in rows
        .iter_mut()
        .filter(|r| cell(r) && r.method == "mv" && r.run > 0)
    {
        r.f1 = None;
    }
    // And DS there too, so that Table 2 shows the cell.
    for r in rows
        .iter_mut()
        .filter(|r| cell(r) && r.method == "ds" && r.run > 0)
    {
        r.f1 = None;
    }
    let r = build(&rows, &oil_rows(&doms, GOOD), &[], &settings());
    // Table 2: the mean, "(1 run)" for the standard error, no `sem` in the
    // table (rather than a 0 that reads as certainty), n = 1.
    let ds = GOOD.ds + JITTER[0] + 1000.0 / 1e5;
    assert!(
        r.markdown
            .contains(&format!("| R-AM | {ds:.3} (1 run) [3 undef] |")),
        "{}",
        r.markdown
    );
    let t2 = table(&r, "table2");
    let hit = find(
        t2,
        &[
            ("domain", "catcher"),
            ("feedback", "R-AM"),
            ("oracle", "strict"),
            ("subset", "seen"),
        ],
    );
    assert!(close(float(&hit[0][col(t2, "mean")]).unwrap(), ds));
    assert_eq!(float(&hit[0][col(t2, "sem")]), None);
    assert_eq!(hit[0][col(t2, "n")], Cell::Int(1));
    // Claim 1's Catcher strict R-AM part is left unchecked, and said to be.
    let v = verdict(&r.markdown, 1);
    assert!(v.contains("7 of 7 parts hold; 1 on one run"), "{v}");
    let t = table(&r, "claims");
    let parts: Vec<_> = t
        .rows
        .iter()
        .filter(|row| {
            row[col(t, "claim")] == Cell::Int(1)
                && row[col(t, "domain")] == s("catcher")
                && row[col(t, "oracle")] == s("strict")
                && matches!(&row[col(t, "comparison")], Cell::Str(x) if x.starts_with("R-AM"))
        })
        .collect();
    assert_eq!(parts.len(), 1);
    assert_eq!(parts[0][col(t, "verdict")], s("one run"));
    // Claim 2 compares DS on seen states of R-AM with D-AM: unchecked too.
    assert!(
        verdict(&r.markdown, 2).contains("1 on one run"),
        "{}",
        verdict(&r.markdown, 2)
    );
    // A study of one run compares its means plainly: every part checked.
    let one: Vec<MetricRow> = metric_rows(&doms, GOOD)
        .into_iter()
        .filter(|r| r.run == 0)
        .collect();
    let oil: Vec<OilRow> = oil_rows(&doms, GOOD).into_iter().filter(|r| r.run == 0).collect();
    let r = build(&one, &oil, &[], &settings());
    for c in 1..=4 {
        assert!(
            !verdict(&r.markdown, c).contains("one run"),
            "claim {c}: {}",
            verdict(&r.markdown, c)
        );
    }
    assert!(
        verdict(&r.markdown, 1).contains("8 of 8 parts hold"),
        "{}",
        verdict(&r.markdown, 1)
    );
}

#[test]
fn each_claim_can_fail() {
    let doms = ["catcher", "flappy"];
    let run = |k: Knobs| build(&metric_rows(&doms, k), &oil_rows(&doms, k), &[], &settings()).markdown;
    // 1. DS loses to MV.
    let md = run(Knobs {
        ds: 0.6,
        mv: 0.9,
        ..GOOD
    });
    assert!(
        verdict(&md, 1).starts_with("not reproduced"),
        "{}",
        verdict(&md, 1)
    );
    // 1'. DS wins, but not by the wide margin on random data: R-AM parts
    // fail, D-AM parts hold.
    let md = run(Knobs {
        ds: 0.65,
        mv: 0.6,
        ..GOOD
    });
    assert!(
        verdict(&md, 1).starts_with("not reproduced (4 of 8"),
        "{}",
        verdict(&md, 1)
    );
    // 2. Trajectory data scores higher than random.
    let md = run(Knobs {
        bias_drop: -0.05,
        ..GOOD
    });
    assert!(
        verdict(&md, 2).starts_with("not reproduced"),
        "{}",
        verdict(&md, 2)
    );
    assert!(verdict(&md, 3).starts_with("reproduced"));
    // 3. Lenient scores higher than strict.
    let md = run(Knobs {
        lenient_drop: -0.05,
        ..GOOD
    });
    assert!(
        verdict(&md, 3).starts_with("not reproduced"),
        "{}",
        verdict(&md, 3)
    );
    // A drop within one standard error does not count either.
    let md = run(Knobs {
        lenient_drop: 0.005,
        ..GOOD
    });
    assert!(
        verdict(&md, 3).starts_with("not reproduced"),
        "{}",
        verdict(&md, 3)
    );
    // 4. The model earns less than never-query ...
    let md = run(Knobs {
        model_reward: -400.0,
        ..GOOD
    });
    assert!(
        verdict(&md, 4).starts_with("not reproduced"),
        "{}",
        verdict(&md, 4)
    );
    // ... or queries more than half as often as always-query.
    let md = run(Knobs {
        model_query: 0.6,
        ..GOOD
    });
    assert!(
        verdict(&md, 4).starts_with("not reproduced"),
        "{}",
        verdict(&md, 4)
    );
    assert!(verdict(&md, 1).starts_with("reproduced"));
}

#[test]
fn missing_data_does_not_panic() {
    // One domain only, OIL without baselines, and nothing at all.
    let metrics = metric_rows(&["catcher"], GOOD);
    let oil: Vec<OilRow> = oil_rows(&["catcher"], GOOD)
        .into_iter()
        .filter(|r| r.agent == "model" && r.oracle == "strict")
        .collect();
    let r = build(&metrics, &oil, &[], &settings());
    assert!(r.figures.iter().all(|f| f.name.ends_with("catcher")));
    assert!(r.figures.iter().any(|f| f.name == "figure6_catcher"));
    assert!(!r.markdown.contains("FlappyBird:"));
    let t3 = table(&r, "table3");
    let nq = find(t3, &[("agent", "NQ"), ("oracle", "strict")]);
    assert_eq!(float(&nq[0][col(t3, "reward_mean")]), None);
    assert!(
        verdict(&r.markdown, 4).starts_with("not checked"),
        "{}",
        verdict(&r.markdown, 4)
    );

    let r = build(&[], &[], &[], &settings());
    assert!(r.figures.is_empty());
    assert!(r.markdown.contains("No classifier rows"));
    assert!(verdict(&r.markdown, 1).starts_with("not checked"));

    // A domain with only strict rows and one method: partial claims.
    let strict: Vec<MetricRow> = metrics
        .iter()
        .filter(|m| m.oracle == "strict" && m.method == "ds" && m.budget == 250)
        .cloned()
        .collect();
    let r = build(&strict, &[], &[], &settings());
    assert!(verdict(&r.markdown, 1).starts_with("not checked"));
    assert!(
        verdict(&r.markdown, 2).contains("without data"),
        "{}",
        verdict(&r.markdown, 2)
    );
    // Figure 4 and F1 by feedback type; no OIL rows, no coverage.
    assert_eq!(r.figures.len(), 2);
    // A budget that no row has: every cell "—", no panic.
    let r = build(
        &metrics,
        &oil,
        &[],
        &ReportSettings {
            table_budget: Some(12345),
            ..settings()
        },
    );
    assert!(r.markdown.contains("at budget 12345"));
}

/// Every line of every pipe table has the header's number of cells, and the
/// second line of each table is the delimiter row.
#[test]
fn markdown_tables_are_well_formed() {
    let doms = ["catcher", "flappy"];
    let r = build(
        &metric_rows(&doms, GOOD),
        &oil_rows(&doms, GOOD),
        &[],
        &settings(),
    );
    let cells = |l: &str| l.replace("\\|", "").matches('|').count();
    let mut in_table = None;
    let mut tables = 0;
    for (i, l) in r.markdown.lines().enumerate() {
        match (l.starts_with('|'), in_table) {
            (true, None) => {
                in_table = Some(cells(l));
                tables += 1;
                let next = r.markdown.lines().nth(i + 1).unwrap();
                assert!(
                    next.split('|').all(|c| c.trim().is_empty() || c.trim() == "---"),
                    "{next}"
                );
            }
            (true, Some(n)) => assert_eq!(cells(l), n, "line {i}: {l}"),
            (false, _) => in_table = None,
        }
    }
    // Tables 2 and 3 per domain, and one per claim.
    assert_eq!(tables, 2 + 2 + 4);
}

#[test]
fn output_is_deterministic() {
    let doms = ["catcher"];
    let (m, o) = (metric_rows(&doms, GOOD), oil_rows(&doms, GOOD));
    assert_eq!(build(&m, &o, &[], &settings()), build(&m, &o, &[], &settings()));
}

#[test]
fn a_study_smaller_than_the_papers_says_so_beside_every_paper_column_and_verdict() {
    let doms = ["catcher", "flappy"];
    let r = build(
        &metric_rows(&doms, GOOD),
        &oil_rows(&doms, GOOD),
        &[],
        &settings(),
    );
    // 4 runs and 3 budgets here.
    assert!(r.markdown.contains(
        "This study is smaller than the paper's protocol: 4 runs per cell (the paper: 50) and 3 budgets (the paper: 30)."
    ));
    // Every table heading (Tables 2 and 3, each domain) names the paper's runs.
    let headings: Vec<&str> = r
        .markdown
        .lines()
        .filter(|l| l.starts_with("### ") && l.contains(" at budget "))
        .collect();
    assert_eq!(headings.len(), 4, "{headings:?}");
    assert!(
        headings.iter().all(|h| h.ends_with("runs (the paper: 50)")),
        "{headings:?}"
    );
    // Every claim verdict gives the size it was checked at.
    let verdicts: Vec<&str> = r
        .markdown
        .lines()
        .filter(|l| l.starts_with("**Verdict:"))
        .collect();
    assert_eq!(verdicts.len(), 4);
    assert!(
        verdicts
            .iter()
            .all(|v| v.ends_with("(at 4 runs and 3 budgets; the paper: 50 and 30).**")),
        "{verdicts:?}"
    );
    // At the paper's size there is nothing to say.
    assert_eq!(md::smaller_than_paper(50, 30), None);
    assert_eq!(md::runs([50, 50]), "n = 50 runs");
    assert_eq!(md::runs([3, 50]), "n = 3–50 runs");
    assert_eq!(md::runs([3, 49]), "n = 3–49 runs (the paper: 50)");
}
