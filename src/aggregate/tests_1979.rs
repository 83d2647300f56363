//! Reproduction of the worked example of Dawid & Skene (1979),
//! "Maximum Likelihood Estimation of Observer Error-Rates Using the EM
//! Algorithm", Applied Statistics 28(1): 20-28, Table 1: 45 patients rated
//! on a 4-point scale by 5 anaesthetists, observer 1 rating every patient
//! three times. Test-only; the data are facts transcribed from that table.
//!
//! Data source: the paper's Table 1 as shipped in the public repository
//! `dallascard/dawid_skene` (MIT, commit 9f49db72b6e2d7b3162d9c9247be3b68575cc263,
//! `dawid_skene.py::generate_sample_data`); the rows we could see of other
//! public copies of the table agree with it.
//!
//! Expected values: produced by running that implementation (numpy, float64)
//! on the data with its defaults, which are the paper's method and docs/METHOD.md §5's:
//! initialisation by pooled label fractions (paper eq. 3.1), M-step eqs.
//! 2.3-2.4, E-step eq. 2.5, stop when the summed absolute change of both the
//! class marginals and the error rates is below 1e-5. It reports the
//! log-likelihood of each M-step's parameters, as we do. Values were printed
//! to 9 decimals. We could not read the paper's own printed estimates in
//! this environment; rounded to two decimals the prior below is
//! (0.40, 0.42, 0.11, 0.07).

use super::*;

/// Table 1, classes 1..=4 as printed: `[obs1 x3, obs2, obs3, obs4, obs5]`.
const TABLE_1: [[u16; 7]; 45] = [
    [1, 1, 1, 1, 1, 1, 1], // patient 1
    [3, 3, 3, 4, 3, 3, 4], // patient 2
    [1, 1, 2, 2, 1, 2, 2], // patient 3
    [2, 2, 2, 3, 1, 2, 1], // patient 4
    [2, 2, 2, 3, 2, 2, 2], // patient 5
    [2, 2, 2, 3, 3, 2, 2], // patient 6
    [1, 2, 2, 2, 1, 1, 1], // patient 7
    [3, 3, 3, 3, 4, 3, 3], // patient 8
    [2, 2, 2, 2, 2, 2, 3], // patient 9
    [2, 3, 2, 2, 2, 2, 3], // patient 10
    [4, 4, 4, 4, 4, 4, 4], // patient 11
    [2, 2, 2, 3, 3, 4, 3], // patient 12
    [1, 1, 1, 1, 1, 1, 1], // patient 13
    [2, 2, 2, 3, 2, 1, 2], // patient 14
    [1, 2, 1, 1, 1, 1, 1], // patient 15
    [1, 1, 1, 2, 1, 1, 1], // patient 16
    [1, 1, 1, 1, 1, 1, 1], // patient 17
    [1, 1, 1, 1, 1, 1, 1], // patient 18
    [2, 2, 2, 2, 2, 2, 1], // patient 19
    [2, 2, 2, 1, 3, 2, 2], // patient 20
    [2, 2, 2, 2, 2, 2, 2], // patient 21
    [2, 2, 2, 2, 2, 2, 1], // patient 22
    [2, 2, 2, 3, 2, 2, 2], // patient 23
    [2, 2, 1, 2, 2, 2, 2], // patient 24
    [1, 1, 1, 1, 1, 1, 1], // patient 25
    [1, 1, 1, 1, 1, 1, 1], // patient 26
    [2, 3, 2, 2, 2, 2, 2], // patient 27
    [1, 1, 1, 1, 1, 1, 1], // patient 28
    [1, 1, 1, 1, 1, 1, 1], // patient 29
    [1, 1, 2, 1, 1, 2, 1], // patient 30
    [1, 1, 1, 1, 1, 1, 1], // patient 31
    [3, 3, 3, 3, 2, 3, 3], // patient 32
    [1, 1, 1, 1, 1, 1, 1], // patient 33
    [2, 2, 2, 2, 2, 2, 2], // patient 34
    [2, 2, 2, 3, 2, 3, 2], // patient 35
    [4, 3, 3, 4, 3, 4, 3], // patient 36
    [2, 2, 1, 2, 2, 3, 2], // patient 37
    [2, 3, 2, 3, 2, 3, 3], // patient 38
    [3, 3, 3, 3, 4, 3, 2], // patient 39
    [1, 1, 1, 1, 1, 1, 1], // patient 40
    [1, 1, 1, 1, 1, 1, 1], // patient 41
    [1, 2, 1, 2, 1, 1, 1], // patient 42
    [2, 3, 2, 2, 2, 2, 2], // patient 43
    [1, 2, 1, 1, 1, 1, 1], // patient 44
    [2, 2, 2, 2, 2, 2, 2], // patient 45
];

// Expected values (source: see the file's opening comment).
const REF_ITERATIONS: usize = 15;
const REF_LOG_LIKELIHOOD_TRACE: [f64; 15] = [
    -205.091138294,
    -194.550952357,
    -193.159445492,
    -192.942423964,
    -192.909310160,
    -192.897593567,
    -192.893351421,
    -192.891803040,
    -192.891229496,
    -192.891014022,
    -192.890932178,
    -192.890900851,
    -192.890888800,
    -192.890884150,
    -192.890882351,
];
const REF_PRIOR: [f64; 4] = [0.399554754, 0.421983443, 0.111795137, 0.066666667];
const REF_CONFUSION: [[[f64; 4]; 4]; 5] = [
    [
        [0.889488348, 0.110511652, 0.000000000, 0.000000000],
        [0.070585441, 0.876379950, 0.053034609, 0.000000000],
        [0.000000000, 0.338821241, 0.661178759, 0.000000000],
        [0.000000000, 0.000000000, 0.555555556, 0.444444444],
    ],
    [
        [0.834214082, 0.165785918, 0.000000000, 0.000000000],
        [0.052706697, 0.632946116, 0.314347186, 0.000000000],
        [0.000000000, 0.000000000, 1.000000000, 0.000000000],
        [0.000000000, 0.000000000, 0.000000000, 1.000000000],
    ],
    [
        [1.000000000, 0.000000000, 0.000000000, 0.000000000],
        [0.106377849, 0.788299333, 0.105322819, 0.000000000],
        [0.000000000, 0.403671505, 0.198775919, 0.397552575],
        [0.000000000, 0.000000000, 0.666666667, 0.333333333],
    ],
    [
        [0.944430040, 0.055569960, 0.000000000, 0.000000000],
        [0.053671509, 0.842626747, 0.103701647, 0.000000098],
        [0.000000000, 0.000000000, 0.801224081, 0.198775919],
        [0.000000000, 0.000000000, 0.333333333, 0.666666667],
    ],
    [
        [1.000000000, 0.000000000, 0.000000000, 0.000000000],
        [0.159039209, 0.734520422, 0.106440369, 0.000000000],
        [0.000000000, 0.209113538, 0.790886462, 0.000000000],
        [0.000000000, 0.000000000, 0.333333333, 0.666666667],
    ],
];
const REF_POSTERIOR: [[f64; 4]; 45] = [
    [0.999999968, 0.000000032, 0.000000000, 0.000000000],
    [0.000000000, 0.000000000, 0.000000000, 1.000000000],
    [0.000000001, 0.999999999, 0.000000000, 0.000000000],
    [0.000000000, 1.000000000, 0.000000000, 0.000000000],
    [0.000000000, 1.000000000, 0.000000000, 0.000000000],
    [0.000000000, 1.000000000, 0.000000000, 0.000000000],
    [0.981020305, 0.018979695, 0.000000000, 0.000000000],
    [0.000000000, 0.000000000, 1.000000000, 0.000000000],
    [0.000000000, 1.000000000, 0.000000000, 0.000000000],
    [0.000000000, 1.000000000, 0.000000000, 0.000000000],
    [0.000000000, 0.000000000, 0.000000000, 1.000000000],
    [0.000000000, 0.000000719, 0.999999281, 0.000000000],
    [0.999999968, 0.000000032, 0.000000000, 0.000000000],
    [0.000000000, 1.000000000, 0.000000000, 0.000000000],
    [0.999996796, 0.000003204, 0.000000000, 0.000000000],
    [0.999998063, 0.000001937, 0.000000000, 0.000000000],
    [0.999999968, 0.000000032, 0.000000000, 0.000000000],
    [0.999999968, 0.000000032, 0.000000000, 0.000000000],
    [0.000000000, 1.000000000, 0.000000000, 0.000000000],
    [0.000000000, 1.000000000, 0.000000000, 0.000000000],
    [0.000000000, 1.000000000, 0.000000000, 0.000000000],
    [0.000000000, 1.000000000, 0.000000000, 0.000000000],
    [0.000000000, 1.000000000, 0.000000000, 0.000000000],
    [0.000000000, 1.000000000, 0.000000000, 0.000000000],
    [0.999999968, 0.000000032, 0.000000000, 0.000000000],
    [0.999999968, 0.000000032, 0.000000000, 0.000000000],
    [0.000000000, 1.000000000, 0.000000000, 0.000000000],
    [0.999999968, 0.000000032, 0.000000000, 0.000000000],
    [0.999999968, 0.000000032, 0.000000000, 0.000000000],
    [0.999145876, 0.000854124, 0.000000000, 0.000000000],
    [0.999999968, 0.000000032, 0.000000000, 0.000000000],
    [0.000000000, 0.000020830, 0.999979170, 0.000000000],
    [0.999999968, 0.000000032, 0.000000000, 0.000000000],
    [0.000000000, 1.000000000, 0.000000000, 0.000000000],
    [0.000000000, 0.947995340, 0.052004660, 0.000000000],
    [0.000000000, 0.000000000, 0.000000000, 1.000000000],
    [0.000000000, 1.000000000, 0.000000000, 0.000000000],
    [0.000000000, 0.021200536, 0.978799464, 0.000000000],
    [0.000000000, 0.000000000, 1.000000000, 0.000000000],
    [0.999999968, 0.000000032, 0.000000000, 0.000000000],
    [0.999999968, 0.000000032, 0.000000000, 0.000000000],
    [0.999806439, 0.000193561, 0.000000000, 0.000000000],
    [0.000000000, 1.000000000, 0.000000000, 0.000000000],
    [0.999996796, 0.000003204, 0.000000000, 0.000000000],
    [0.000000000, 1.000000000, 0.000000000, 0.000000000],
];

fn table_counts() -> Counts {
    let obs = TABLE_1.iter().enumerate().flat_map(|(i, row)| {
        row.iter().enumerate().map(move |(c, &label)| Obs {
            item: i as u32,
            // Columns 0..3 are observer 1's three ratings.
            observer: c.saturating_sub(2) as u16,
            label: label - 1,
            reviewed: false,
        })
    });
    Counts::from_observations(45, 4, 5, obs).0
}

#[test]
fn table_1_is_transcribed_as_315_ratings() {
    let c = table_counts();
    assert_eq!(c.n_labels(), 315);
    // Patient 3: observer 1 said 1, 1, 2; observers 2..5 said 2, 1, 2, 2.
    assert_eq!(c.count(2, 0, 0), 2);
    assert_eq!(c.count(2, 0, 1), 1);
    assert_eq!(c.pooled(2), vec![3, 4, 0, 0]);
}

/// Tolerance 1e-6 on every estimate: both programs run the same algorithm
/// in float64 from the same start, so they differ only by rounding order
/// (products vs. log-sum-exp, ~1e-12 per step) and by the 9-decimal print
/// (5e-10). A different initialisation or update would move estimates by
/// far more; one iteration more or less would move them by less than 1e-5
/// in total, which is why the iteration count is checked exactly too.
#[test]
fn reproduces_dawid_skene_1979_estimates() {
    const TOL: f64 = 1e-6;
    let r = dawid_skene(&table_counts(), &[], &DsOptions::default());
    assert!(r.converged);
    assert_eq!(r.iterations, REF_ITERATIONS);
    assert_eq!(r.log_likelihood_trace.len(), REF_ITERATIONS);
    for (got, want) in r.log_likelihood_trace.iter().zip(REF_LOG_LIKELIHOOD_TRACE) {
        assert!((got - want).abs() < TOL, "log-likelihood {got} vs {want}");
    }
    for (j, want) in REF_PRIOR.iter().enumerate() {
        assert!(
            (r.prior[j] - want).abs() < TOL,
            "prior[{j}] {} vs {want}",
            r.prior[j]
        );
    }
    for (o, m) in REF_CONFUSION.iter().enumerate() {
        for (j, row) in m.iter().enumerate() {
            for (l, want) in row.iter().enumerate() {
                let got = r.pi(o, j, l);
                assert!((got - want).abs() < TOL, "pi[{o}][{j}][{l}] {got} vs {want}");
            }
        }
    }
    for (i, row) in REF_POSTERIOR.iter().enumerate() {
        for (j, want) in row.iter().enumerate() {
            let got = r.p(i, j);
            assert!(
                (got - want).abs() < TOL,
                "patient {} class {j}: {got} vs {want}",
                i + 1
            );
        }
    }
    // The estimated classes: patients 2, 11 and 36 are class 4, patient 35
    // is class 2 although observers 2 and 4 rated it 3.
    let labels: Vec<u16> = r.hard_labels().iter().map(|&(l, _)| l).collect();
    assert_eq!(labels[1], 3);
    assert_eq!(labels[10], 3);
    assert_eq!(labels[35], 3);
    assert_eq!(labels[34], 1);
}
