//! Statistical test helpers shared by the test suites: this crate's unit tests, and tests/,
//! which compile this file in as a module of their own (`tests/common`), so that it needs
//! nothing of the crate and the crate ships none of it.
//!
//! * Special functions: `ln_gamma`, regularized incomplete gamma, `erfc`,
//!   normal CDF and the χ² survival function.
//! * Pearson χ² goodness-of-fit tests in the manner of Mitsuba 3's `chi2.py`:
//!   a generic one that pools low-expectation cells, a discrete one (e.g. light
//!   selection against its pmf), and histogram tests of 2D samplers on the
//!   sphere ([`SphericalChi2`]) and on a rectangle ([`PlanarChi2`]) against the
//!   numerically integrated pdf.
//! * z-tests for Monte Carlo means, including the per-pixel image comparison
//!   with Šidák correction used by Mitsuba's render regression tests.
//!
//! Everything is deterministic (seeded [`Pcg32`]), so a given test either
//! always passes or always fails. Typical use:
//!
//! ```text
//! let report = SphericalChi2::default().run(|u| Some(sample_dir(u)), |d| pdf(d) as f64);
//! assert!(report.passed, "{report}");
//! ```

use glam::{Vec2, Vec3A};
use std::f64::consts::{PI, SQRT_2};
use std::fmt;

/// Significance level for tests that have no reason to pick another.
pub const DEFAULT_ALPHA: f64 = 0.01;
/// Minimum expected count of a χ² cell: below it the χ² approximation of the
/// statistic breaks down, so such cells are pooled.
pub const DEFAULT_MIN_EXPECTED: f64 = 5.0;

// ---------------------------------------------------------------------------
// Special functions
// ---------------------------------------------------------------------------

/// Iteration cap of the incomplete-gamma expansions; both need O(√a) terms,
/// so this covers a (= dof/2) far beyond any histogram size.
const MAX_ITER: usize = 100_000;

/// ln Γ(x) for x > 0 (Lanczos, g = 7, 9 terms: ~1e-15 relative).
pub fn ln_gamma(x: f64) -> f64 {
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection: the Lanczos sum is accurate only for x >= 0.5.
        (PI / (PI * x).sin()).ln() - ln_gamma(1.0 - x)
    } else {
        let x = x - 1.0;
        let t = x + 7.5;
        let sum = C[1..].iter().enumerate().fold(C[0], |s, (i, c)| s + c / (x + (i + 1) as f64));
        0.5 * (2.0 * PI).ln() + (x + 0.5) * t.ln() - t + sum.ln()
    }
}

/// Regularized incomplete gamma functions (P(a, x), Q(a, x) = 1 − P).
/// Each is computed directly where it is small, so both tails keep their
/// relative accuracy.
fn gamma_pq(a: f64, x: f64) -> (f64, f64) {
    let in_domain = a > 0.0 && x >= 0.0;
    if !in_domain {
        return (f64::NAN, f64::NAN);
    }
    if x == 0.0 {
        return (0.0, 1.0);
    }
    if x == f64::INFINITY {
        return (1.0, 0.0);
    }
    // x^a e^-x / Γ(a), the prefactor of both expansions, in log space to
    // avoid overflow for large a.
    let prefactor = (a * x.ln() - x - ln_gamma(a)).exp();
    if x < a + 1.0 {
        // Power series for P; converges quickly below the mode.
        let (mut term, mut sum, mut denom) = (1.0 / a, 1.0 / a, a);
        for _ in 0..MAX_ITER {
            denom += 1.0;
            term *= x / denom;
            sum += term;
            if term < sum * f64::EPSILON {
                break;
            }
        }
        let p = (prefactor * sum).min(1.0);
        (p, 1.0 - p)
    } else {
        // Continued fraction for Q (modified Lentz); converges quickly above the mode.
        const TINY: f64 = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / TINY;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..MAX_ITER {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < TINY {
                d = TINY;
            }
            c = b + an / c;
            if c.abs() < TINY {
                c = TINY;
            }
            d = 1.0 / d;
            let delta = d * c;
            h *= delta;
            if (delta - 1.0).abs() < f64::EPSILON {
                break;
            }
        }
        let q = (prefactor * h).min(1.0);
        (1.0 - q, q)
    }
}

/// Regularized lower incomplete gamma P(a, x) = γ(a, x) / Γ(a); NaN unless a > 0, x >= 0.
pub fn gamma_p(a: f64, x: f64) -> f64 {
    gamma_pq(a, x).0
}

/// Regularized upper incomplete gamma Q(a, x) = 1 − P(a, x); NaN unless a > 0, x >= 0.
pub fn gamma_q(a: f64, x: f64) -> f64 {
    gamma_pq(a, x).1
}

/// Complementary error function, relative accuracy ~1e-13 even deep in the
/// tail (erfc(x) = Q(1/2, x²) for x >= 0).
pub fn erfc(x: f64) -> f64 {
    if x < 0.0 {
        2.0 - erfc(-x)
    } else {
        gamma_q(0.5, x * x)
    }
}

/// Standard normal CDF Φ(z); accurate relative to its value in the lower tail.
pub fn normal_cdf(z: f64) -> f64 {
    0.5 * erfc(-z / SQRT_2)
}

/// Two-sided p-value of a standard normal score: P(|Z| >= |z|).
pub fn two_sided_p_value(z: f64) -> f64 {
    erfc(z.abs() / SQRT_2)
}

/// χ² survival function P(χ²_dof >= x); NaN unless dof > 0.
pub fn chi2_sf(x: f64, dof: f64) -> f64 {
    gamma_q(0.5 * dof, 0.5 * x.max(0.0))
}

/// Per-test significance level such that `n_tests` independent tests together
/// reject a true hypothesis with probability `alpha` (Šidák correction).
pub fn sidak_alpha(alpha: f64, n_tests: usize) -> f64 {
    // 1 − (1 − α)^(1/n), written with ln_1p/exp_m1 to stay exact for tiny α/n.
    -((-alpha).ln_1p() / n_tests.max(1) as f64).exp_m1()
}

// ---------------------------------------------------------------------------
// Pearson χ² test
// ---------------------------------------------------------------------------

/// Result of a Pearson χ² test.
#[derive(Clone, Debug, PartialEq)]
pub struct Chi2Outcome {
    /// Σ (O − E)² / E over the cells left after pooling; infinite when
    /// observations fall in a cell whose expectation is 0.
    pub statistic: f64,
    /// Cells after pooling, minus one.
    pub dof: usize,
    /// P(χ²_dof >= statistic): 0 for impossible observations, NaN when
    /// `dof == 0` or an input is negative or not finite.
    pub p_value: f64,
    /// Input cells with expectation below the threshold that were pooled.
    pub pooled_cells: usize,
}

impl Chi2Outcome {
    /// Whether the null hypothesis survives at significance `alpha`
    /// (a NaN p-value never does).
    pub fn passes(&self, alpha: f64) -> bool {
        self.p_value >= alpha
    }
}

/// Pearson χ² test of observed against expected counts.
///
/// As in Mitsuba, cells are visited in order of increasing expectation and
/// those below `min_expected` are pooled into groups that each reach it; a
/// final incomplete group joins the last pool (or the smallest regular cell)
/// instead of being dropped. Cells with zero expectation and no observations
/// are ignored. Panics if the slices differ in length.
pub fn chi2_test(observed: &[f64], expected: &[f64], min_expected: f64) -> Chi2Outcome {
    assert_eq!(observed.len(), expected.len(), "chi2_test: observed and expected differ in length");
    let invalid = |v: f64| !(v.is_finite() && v >= 0.0);
    if observed.iter().chain(expected).any(|&v| invalid(v)) {
        return Chi2Outcome { statistic: f64::NAN, dof: 0, p_value: f64::NAN, pooled_cells: 0 };
    }
    let mut order: Vec<usize> = (0..expected.len()).filter(|&i| expected[i] > 0.0).collect();
    order.sort_by(|&i, &j| expected[i].total_cmp(&expected[j]));

    // Low cells form a prefix of `order`, so pools land at the front of `cells`.
    let mut cells: Vec<(f64, f64)> = Vec::with_capacity(order.len());
    let (mut pool, mut pools, mut pooled_cells) = ((0.0, 0.0), 0usize, 0);
    for i in order {
        let cell = (observed[i], expected[i]);
        if cell.1 >= min_expected {
            cells.push(cell);
            continue;
        }
        pool = (pool.0 + cell.0, pool.1 + cell.1);
        pooled_cells += 1;
        if pool.1 >= min_expected {
            cells.push(pool);
            pools += 1;
            pool = (0.0, 0.0);
        }
    }
    if pool.1 > 0.0 {
        match cells.get_mut(pools.saturating_sub(1)) {
            Some(cell) => *cell = (cell.0 + pool.0, cell.1 + pool.1),
            None => cells.push(pool),
        }
    }

    let dof = cells.len().saturating_sub(1);
    let impossible = observed.iter().zip(expected).any(|(&o, &e)| e == 0.0 && o > 0.0);
    let (statistic, p_value) = if impossible {
        (f64::INFINITY, 0.0)
    } else {
        let statistic: f64 = cells.iter().map(|&(o, e)| (o - e) * (o - e) / e).sum();
        let p_value = if dof == 0 { f64::NAN } else { chi2_sf(statistic, dof as f64) };
        (statistic, p_value)
    };
    Chi2Outcome { statistic, dof, p_value, pooled_cells }
}

/// χ² test of how often each of a finite set of outcomes was drawn in `n`
/// trials against its probability `pmf[i]` (expected count `n · pmf[i]`).
pub fn chi2_discrete(counts: &[u64], pmf: &[f64], n: u64) -> Chi2Outcome {
    let observed: Vec<f64> = counts.iter().map(|&c| c as f64).collect();
    let expected: Vec<f64> = pmf.iter().map(|&p| p * n as f64).collect();
    chi2_test(&observed, &expected, DEFAULT_MIN_EXPECTED)
}

// ---------------------------------------------------------------------------
// Deterministic RNG
// ---------------------------------------------------------------------------

/// PCG32 (O'Neill's XSH-RR): tiny, fast and statistically solid, so test
/// outcomes depend only on the seed.
#[derive(Clone, Debug)]
pub struct Pcg32 {
    state: u64,
    inc: u64,
}

impl Pcg32 {
    /// Generator for `seed` on PCG's default stream.
    pub fn new(seed: u64) -> Self {
        let mut rng = Pcg32 { state: 0, inc: (0xda3e_39cb_94b9_5bdb << 1) | 1 };
        rng.next_u32();
        rng.state = rng.state.wrapping_add(seed);
        rng.next_u32();
        rng
    }

    pub fn next_u32(&mut self) -> u32 {
        let old = self.state;
        self.state = old.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(self.inc);
        ((((old >> 18) ^ old) >> 27) as u32).rotate_right((old >> 59) as u32)
    }

    /// Uniform in [0, 1) on the 2^-24 grid, so it never rounds up to 1.
    pub fn next_f32(&mut self) -> f32 {
        (self.next_u32() >> 8) as f32 * (1.0 / (1u32 << 24) as f32)
    }

    /// Uniform in [0, 1) with 53 random bits.
    pub fn next_f64(&mut self) -> f64 {
        let bits = (u64::from(self.next_u32()) << 21) ^ u64::from(self.next_u32() >> 11);
        bits as f64 * (1.0 / (1u64 << 53) as f64)
    }

    pub fn next_2d(&mut self) -> [f32; 2] {
        [self.next_f32(), self.next_f32()]
    }

    /// Standard normal variate (Box–Muller; the second variate is discarded for simplicity).
    pub fn next_normal(&mut self) -> f64 {
        let radius = (-2.0 * (1.0 - self.next_f64()).ln()).sqrt();
        radius * (2.0 * PI * self.next_f64()).cos()
    }
}

// ---------------------------------------------------------------------------
// Histogram χ² tests of 2D samplers
// ---------------------------------------------------------------------------

/// Cells are integrated over an inset by this fraction of their size, so a
/// pdf discontinuity lying on a cell edge (e.g. the horizon) is never
/// evaluated on the edge itself, where rounding would pick its side.
const INSET: f64 = 1e-4;
/// Refinement levels of the adaptive cell integration; bounds the cost along
/// pdf discontinuities, where the error then shrinks to ~2^-depth of a sub-cell.
const MAX_DEPTH: u32 = 8;
/// Slack for accepting sampled points just outside the domain (f32 rounding).
const DOMAIN_SLACK: f64 = 1e-4;
/// A pdf integrating to more than 1 + this is reported as a problem.
const INTEGRAL_TOLERANCE: f64 = 1e-3;

/// Histogram layout: `rows × cols` equal cells over `u × v` in the
/// parametrisation where samples are binned. Cells are row-major, rows along `v`.
#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    pub cols: usize,
    pub rows: usize,
    pub u: [f64; 2],
    pub v: [f64; 2],
    /// Axis names for diagnostics, `[u, v]`.
    pub names: [&'static str; 2],
}

impl Grid {
    fn cell_size(&self) -> [f64; 2] {
        [(self.u[1] - self.u[0]) / self.cols as f64, (self.v[1] - self.v[0]) / self.rows as f64]
    }

    /// Row-major cell containing a parameter point; points on or just past an
    /// edge go to the nearest cell.
    pub fn cell_of(&self, uv: [f64; 2]) -> usize {
        // `as usize` saturates negative values to 0.
        let bin = |x: f64, [lo, hi]: [f64; 2], n: usize| (((x - lo) / (hi - lo) * n as f64) as usize).min(n - 1);
        bin(uv[1], self.v, self.rows) * self.cols + bin(uv[0], self.u, self.cols)
    }

    /// Lower corner of a cell.
    pub fn cell_origin(&self, cell: usize) -> [f64; 2] {
        let size = self.cell_size();
        let (row, col) = (cell / self.cols, cell % self.cols);
        [self.u[0] + col as f64 * size[0], self.v[0] + row as f64 * size[1]]
    }
}

/// Result of a histogram χ² test ([`SphericalChi2`], [`PlanarChi2`]).
/// `Display` prints a summary, problems and, on failure, the worst cells.
#[derive(Clone, Debug)]
pub struct Chi2Report {
    /// Statistic, degrees of freedom and p-value.
    pub outcome: Chi2Outcome,
    /// Per-test significance level after Šidák correction.
    pub alpha: f64,
    /// No problems and p-value >= `alpha`.
    pub passed: bool,
    /// ∫ pdf over the domain: ≈ 1, or the acceptance probability of a sampler
    /// that may fail; compare with `accepted_fraction`.
    pub integral: f64,
    /// Fraction of sampler calls that returned a point.
    pub accepted_fraction: f64,
    /// Defects that fail the test whatever the p-value: NaN, infinite or
    /// negative pdf values, samples outside the domain or where the pdf is 0.
    pub problems: Vec<String>,
    pub grid: Grid,
    /// Sample count per cell.
    pub observed: Vec<f64>,
    /// samples × ∫ pdf over each cell.
    pub expected: Vec<f64>,
    /// pdf evaluations spent on the integration.
    pub pdf_evaluations: usize,
}

impl Chi2Report {
    /// The `count` cells contributing most to the statistic, one per line, for debugging.
    pub fn worst_cells(&self, count: usize) -> String {
        let score = |i: usize| {
            let (o, e) = (self.observed[i], self.expected[i]);
            if e > 0.0 {
                (o - e) * (o - e) / e
            } else if o == 0.0 && e == 0.0 {
                0.0
            } else {
                f64::INFINITY
            }
        };
        let mut cells: Vec<usize> = (0..self.observed.len()).collect();
        cells.sort_by(|&a, &b| score(b).total_cmp(&score(a)));
        let size = self.grid.cell_size();
        let [u_name, v_name] = self.grid.names;
        cells
            .iter()
            .take(count)
            .map(|&i| {
                let [u, v] = self.grid.cell_origin(i);
                format!(
                    "  {u_name} [{:.4}, {:.4}) × {v_name} [{:.4}, {:.4}): observed {}, expected {:.2}, (o-e)²/e {:.2}",
                    u,
                    u + size[0],
                    v,
                    v + size[1],
                    self.observed[i],
                    self.expected[i],
                    score(i)
                )
            })
            .collect::<Vec<_>>()
            .join("\n")
    }
}

impl fmt::Display for Chi2Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let o = &self.outcome;
        writeln!(
            f,
            "chi2 test {}: statistic {:.2}, dof {}, p-value {:.3e} (alpha {:.3e}), {} cells pooled",
            if self.passed { "passed" } else { "FAILED" },
            o.statistic,
            o.dof,
            o.p_value,
            self.alpha,
            o.pooled_cells
        )?;
        writeln!(f, "pdf integral {:.6}, accepted fraction {:.6}", self.integral, self.accepted_fraction)?;
        for problem in &self.problems {
            writeln!(f, "problem: {problem}")?;
        }
        if !self.passed {
            writeln!(f, "worst cells:\n{}", self.worst_cells(8))?;
        }
        Ok(())
    }
}

/// Settings common to the histogram tests.
struct Settings {
    samples: usize,
    seed: u64,
    alpha: f64,
    n_tests: usize,
    integration_res: usize,
}

/// Plain 3×3-node Simpson estimate over a rectangle of size `size`.
fn simpson9(f3: &[[f64; 3]; 3], size: [f64; 2]) -> f64 {
    const W: [f64; 3] = [1.0, 4.0, 1.0];
    let sum: f64 = (0..3).flat_map(|j| (0..3).map(move |i| (j, i))).map(|(j, i)| W[j] * W[i] * f3[j][i]).sum();
    sum * size[0] * size[1] / 36.0
}

/// Adaptive 2D Simpson on a rectangle whose 3×3 node values `f3` and estimate
/// `coarse` are known: the four quadrant estimates are accepted once they
/// agree with `coarse` to within `tol`, otherwise each quadrant is refined.
/// Children get half (not a quarter) of the tolerance so that refinement along
/// a discontinuity curve terminates.
fn refine(f: &mut impl FnMut(f64, f64) -> f64, lo: [f64; 2], size: [f64; 2], f3: &[[f64; 3]; 3], coarse: f64, tol: f64, depth: u32) -> f64 {
    let mut f5 = [[0.0; 5]; 5];
    for (j, row) in f5.iter_mut().enumerate() {
        for (i, value) in row.iter_mut().enumerate() {
            *value = if i % 2 == 0 && j % 2 == 0 { f3[j / 2][i / 2] } else { f(lo[0] + i as f64 * size[0] / 4.0, lo[1] + j as f64 * size[1] / 4.0) };
        }
    }
    let half = [size[0] / 2.0, size[1] / 2.0];
    let quadrants = [(0, 0), (0, 1), (1, 0), (1, 1)].map(|(qj, qi)| {
        let q3: [[f64; 3]; 3] = std::array::from_fn(|j| std::array::from_fn(|i| f5[2 * qj + j][2 * qi + i]));
        ([lo[0] + qi as f64 * half[0], lo[1] + qj as f64 * half[1]], q3, simpson9(&q3, half))
    });
    let fine: f64 = quadrants.iter().map(|q| q.2).sum();
    // False for a NaN difference or tolerance too: the caller reports bad pdf values.
    let refine_further = depth > 0 && (fine - coarse).abs() > tol;
    if !refine_further {
        return fine;
    }
    quadrants.iter().map(|(q_lo, q3, estimate)| refine(f, *q_lo, half, q3, *estimate, tol / 2.0, depth - 1)).sum()
}

/// ∫ f over one cell: `res × res` sub-rectangles, each refined adaptively to
/// an error well below the cell's sampling noise (√E), at most 1e-4 relative,
/// and never finer than 1e-3 expected samples.
fn integrate_cell(f: &mut impl FnMut(f64, f64) -> f64, lo: [f64; 2], size: [f64; 2], res: usize, samples: f64) -> f64 {
    let lo = [lo[0] + INSET * size[0], lo[1] + INSET * size[1]];
    let scale = 1.0 / ((1.0 - 2.0 * INSET) * (1.0 - 2.0 * INSET));
    let sub = [size[0] * (1.0 - 2.0 * INSET) / res as f64, size[1] * (1.0 - 2.0 * INSET) / res as f64];
    let coarse: Vec<([f64; 2], [[f64; 3]; 3], f64)> = (0..res * res)
        .map(|k| {
            let sub_lo = [lo[0] + (k % res) as f64 * sub[0], lo[1] + (k / res) as f64 * sub[1]];
            let f3 = std::array::from_fn(|j| std::array::from_fn(|i| f(sub_lo[0] + i as f64 * sub[0] / 2.0, sub_lo[1] + j as f64 * sub[1] / 2.0)));
            (sub_lo, f3, simpson9(&f3, sub))
        })
        .collect();
    let expected_count = coarse.iter().map(|c| c.2).sum::<f64>() * scale * samples;
    let tol_count = (0.01 * expected_count.max(1.0).sqrt()).min(1e-4 * expected_count).max(1e-3);
    let tol = tol_count / (samples * scale * (res * res) as f64);
    let integral: f64 = coarse.iter().map(|(sub_lo, f3, estimate)| refine(f, *sub_lo, sub, f3, *estimate, tol, MAX_DEPTH)).sum();
    integral * scale
}

/// The histogram test shared by the domains: `to_param` maps a sample into
/// the grid's parametrisation (None: outside the domain, described by
/// `outside`), `from_param` maps back for evaluating the pdf, whose density
/// is with respect to the parameter measure du dv.
fn run_grid<P: Copy>(
    grid: Grid,
    s: &Settings,
    mut sample: impl FnMut([f32; 2]) -> Option<P>,
    pdf: impl Fn(P) -> f64,
    to_param: impl Fn(P) -> Option<[f64; 2]>,
    from_param: impl Fn([f64; 2]) -> P,
    outside: &str,
) -> Chi2Report {
    let valid = |density: f64| density.is_finite() && density >= 0.0;
    let cells = grid.rows * grid.cols;

    let mut rng = Pcg32::new(s.seed);
    let mut observed = vec![0.0; cells];
    let (mut accepted, mut outside_count, mut bad_at_samples, mut zero_at_samples) = (0usize, 0usize, 0usize, 0usize);
    for _ in 0..s.samples {
        let Some(point) = sample(rng.next_2d()) else {
            continue;
        };
        accepted += 1;
        let density = pdf(point);
        if !valid(density) {
            bad_at_samples += 1;
        } else if density == 0.0 {
            zero_at_samples += 1;
        }
        match to_param(point) {
            Some(uv) => observed[grid.cell_of(uv)] += 1.0,
            None => outside_count += 1,
        }
    }

    let (mut evaluations, mut bad_at_nodes) = (0usize, 0usize);
    let mut density_at = |u: f64, v: f64| {
        let density = pdf(from_param([u, v]));
        evaluations += 1;
        bad_at_nodes += usize::from(!valid(density));
        density
    };
    let samples = s.samples as f64;
    let (size, res) = (grid.cell_size(), s.integration_res.max(1));
    let fractions: Vec<f64> = (0..cells).map(|cell| integrate_cell(&mut density_at, grid.cell_origin(cell), size, res, samples.max(1.0))).collect();
    let integral: f64 = fractions.iter().sum();
    let expected: Vec<f64> = fractions.iter().map(|p| p * samples).collect();
    let outcome = chi2_test(&observed, &expected, DEFAULT_MIN_EXPECTED);

    let mut problems = Vec::new();
    if bad_at_nodes > 0 {
        problems.push(format!("pdf is NaN, infinite or negative at {bad_at_nodes} of {evaluations} integration points"));
    }
    if bad_at_samples > 0 {
        problems.push(format!("pdf is NaN, infinite or negative at {bad_at_samples} sampled points"));
    }
    if zero_at_samples > 0 {
        problems.push(format!("pdf is 0 at {zero_at_samples} sampled points (the sampler should fail there)"));
    }
    if outside_count > 0 {
        problems.push(format!("{outside_count} samples are {outside}"));
    }
    let stray: f64 = observed.iter().zip(&expected).filter(|&(_, &e)| e == 0.0).map(|(o, _)| o).sum();
    if stray > 0.0 {
        problems.push(format!("{stray} samples landed in cells where the pdf integrates to 0"));
    }
    if integral > 1.0 + INTEGRAL_TOLERANCE {
        problems.push(format!("pdf integrates to {integral} > 1"));
    }
    // Invalid pdf values already explain a degenerate outcome.
    if outcome.dof == 0 && bad_at_nodes == 0 {
        problems.push("fewer than two cells expect samples: no degrees of freedom".to_string());
    }

    let alpha = sidak_alpha(s.alpha, s.n_tests);
    Chi2Report {
        passed: problems.is_empty() && outcome.passes(alpha),
        outcome,
        alpha,
        integral,
        accepted_fraction: accepted as f64 / samples,
        problems,
        grid,
        observed,
        expected,
        pdf_evaluations: evaluations,
    }
}

/// χ² test of a sampler of unit directions against its solid-angle pdf, like
/// Mitsuba's `ChiSquareTest` with `SphericalDomain`: samples are binned in
/// (φ, cos θ) about +z, where cells have equal solid angle, and the pdf is
/// integrated over each cell. Failed samples (None) are simply missing, so
/// such a sampler's pdf integrates to its acceptance probability.
#[derive(Clone, Debug)]
pub struct SphericalChi2 {
    /// Rows in cos θ ∈ [−1, 1]; even keeps the horizon on a cell edge.
    pub theta_bins: usize,
    /// Columns in φ ∈ [−π, π].
    pub phi_bins: usize,
    pub samples: usize,
    pub seed: u64,
    /// Family-wise significance level, split over `n_tests` by Šidák.
    pub alpha: f64,
    pub n_tests: usize,
    /// Sub-cells per axis where adaptive integration of each cell starts
    /// (25 pdf evaluations per sub-cell at least).
    pub integration_res: usize,
}

impl Default for SphericalChi2 {
    fn default() -> Self {
        SphericalChi2 { theta_bins: 32, phi_bins: 64, samples: 1_000_000, seed: 0, alpha: DEFAULT_ALPHA, n_tests: 1, integration_res: 4 }
    }
}

impl SphericalChi2 {
    fn settings(&self) -> Settings {
        Settings { samples: self.samples, seed: self.seed, alpha: self.alpha, n_tests: self.n_tests, integration_res: self.integration_res }
    }

    /// Runs the test: `sample` maps uniform `[0, 1)²` to a unit direction
    /// (or None), `pdf` is its density per steradian.
    pub fn run(&self, sample: impl FnMut([f32; 2]) -> Option<Vec3A>, pdf: impl Fn(Vec3A) -> f64) -> Chi2Report {
        let grid = Grid { cols: self.phi_bins.max(1), rows: self.theta_bins.max(1), u: [-PI, PI], v: [-1.0, 1.0], names: ["phi", "cos_theta"] };
        let to_param = |d: Vec3A| {
            let d = d.as_dvec3();
            let len = d.length();
            // dφ dcosθ is the solid-angle measure, so the pdf needs no Jacobian.
            ((len - 1.0).abs() <= DOMAIN_SLACK).then(|| [d.y.atan2(d.x), (d.z / len).clamp(-1.0, 1.0)])
        };
        let from_param = |[phi, cos_theta]: [f64; 2]| {
            let sin_theta = (1.0 - cos_theta * cos_theta).max(0.0).sqrt();
            Vec3A::new((sin_theta * phi.cos()) as f32, (sin_theta * phi.sin()) as f32, cos_theta as f32)
        };
        run_grid(grid, &self.settings(), sample, pdf, to_param, from_param, "not unit directions")
    }
}

/// χ² test of a sampler of points in the rectangle `[min, max]` (e.g. a
/// triangle or light in its parametrisation) against its area pdf; otherwise
/// as [`SphericalChi2`].
#[derive(Clone, Debug)]
pub struct PlanarChi2 {
    pub x_bins: usize,
    pub y_bins: usize,
    pub min: Vec2,
    pub max: Vec2,
    pub samples: usize,
    pub seed: u64,
    /// Family-wise significance level, split over `n_tests` by Šidák.
    pub alpha: f64,
    pub n_tests: usize,
    /// Sub-cells per axis where adaptive integration of each cell starts.
    pub integration_res: usize,
}

impl Default for PlanarChi2 {
    fn default() -> Self {
        PlanarChi2 {
            x_bins: 40,
            y_bins: 40,
            min: Vec2::ZERO,
            max: Vec2::ONE,
            samples: 1_000_000,
            seed: 0,
            alpha: DEFAULT_ALPHA,
            n_tests: 1,
            integration_res: 4,
        }
    }
}

impl PlanarChi2 {
    fn settings(&self) -> Settings {
        Settings { samples: self.samples, seed: self.seed, alpha: self.alpha, n_tests: self.n_tests, integration_res: self.integration_res }
    }

    /// Runs the test: `sample` maps uniform `[0, 1)²` to a point (or None),
    /// `pdf` is its density per unit area of the rectangle.
    pub fn run(&self, sample: impl FnMut([f32; 2]) -> Option<Vec2>, pdf: impl Fn(Vec2) -> f64) -> Chi2Report {
        let (lo, hi) = (self.min.as_dvec2(), self.max.as_dvec2());
        let grid = Grid { cols: self.x_bins.max(1), rows: self.y_bins.max(1), u: [lo.x, hi.x], v: [lo.y, hi.y], names: ["x", "y"] };
        let slack = (hi - lo) * DOMAIN_SLACK;
        let to_param = |p: Vec2| {
            let p = p.as_dvec2();
            (p.cmpge(lo - slack).all() && p.cmple(hi + slack).all()).then_some([p.x, p.y])
        };
        let from_param = |[x, y]: [f64; 2]| Vec2::new(x as f32, y as f32);
        run_grid(grid, &self.settings(), sample, pdf, to_param, from_param, "outside the rectangle")
    }
}

// ---------------------------------------------------------------------------
// Mean comparisons
// ---------------------------------------------------------------------------

/// A Monte Carlo estimate of a mean with its standard error.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeanEstimate {
    pub mean: f64,
    pub std_err: f64,
}

impl MeanEstimate {
    /// Mean and standard error of i.i.d. values (Welford's update, which
    /// avoids the cancellation of Σx² − n·mean²); NaN error for fewer than 2.
    pub fn from_samples(values: impl IntoIterator<Item = f64>) -> Self {
        let (mut n, mut mean, mut m2) = (0.0, 0.0, 0.0);
        for x in values {
            n += 1.0;
            let delta = x - mean;
            mean += delta / n;
            m2 += delta * (x - mean);
        }
        let std_err = if n < 2.0 { f64::NAN } else { (m2 / (n - 1.0) / n).sqrt() };
        MeanEstimate { mean: if n == 0.0 { f64::NAN } else { mean }, std_err }
    }
}

/// `difference / std_err`, where an exact (zero-error) match scores 0.
fn score(difference: f64, std_err: f64) -> f64 {
    if difference == 0.0 && std_err == 0.0 {
        0.0
    } else {
        difference / std_err
    }
}

/// z-score of an estimate against an exactly known value.
pub fn z_score(a: &MeanEstimate, expected: f64) -> f64 {
    score(a.mean - expected, a.std_err)
}

/// z-score of the difference of two independent estimates.
pub fn z_two(a: &MeanEstimate, b: &MeanEstimate) -> f64 {
    score(a.mean - b.mean, a.std_err.hypot(b.std_err))
}

/// Two-sided p-value that two independent per-pixel estimates (means and
/// variances of the means) agree. Zero total variance passes (p = 1) only on
/// equal values; non-finite means or invalid variances give p = 0.
pub fn pixel_p_value(mean_a: f64, var_a: f64, mean_b: f64, var_b: f64) -> f64 {
    let variance = var_a + var_b;
    if !(mean_a.is_finite() && mean_b.is_finite() && var_a >= 0.0 && var_b >= 0.0 && variance.is_finite()) {
        return 0.0;
    }
    if variance == 0.0 {
        return if mean_a == mean_b { 1.0 } else { 0.0 };
    }
    two_sided_p_value((mean_a - mean_b) / variance.sqrt())
}

/// Result of [`pixel_z_test`].
#[derive(Clone, Debug, PartialEq)]
pub struct PixelZTest {
    /// Smallest per-pixel p-value (1 for an empty image).
    pub min_p_value: f64,
    /// Pixel index with `min_p_value`.
    pub worst_pixel: Option<usize>,
    /// Pixels whose p-value is below `alpha_per_pixel`.
    pub failing_pixels: usize,
    /// Šidák-corrected per-pixel significance level.
    pub alpha_per_pixel: f64,
    pub passed: bool,
}

impl fmt::Display for PixelZTest {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "pixel z-test {}: {} failing pixels, min p-value {:.3e} at pixel {:?} (per-pixel alpha {:.3e})",
            if self.passed { "passed" } else { "FAILED" },
            self.failing_pixels,
            self.min_p_value,
            self.worst_pixel,
            self.alpha_per_pixel
        )
    }
}

/// Per-pixel two-sided z-test of two images given per-pixel means and
/// variances of those means (as in Mitsuba's render regression tests): the
/// images agree at family-wise level `alpha` if no pixel's p-value falls
/// below the Šidák-corrected level. Panics if the slices differ in length.
pub fn pixel_z_test(mean_a: &[f64], var_a: &[f64], mean_b: &[f64], var_b: &[f64], alpha: f64) -> PixelZTest {
    let n = mean_a.len();
    assert!(var_a.len() == n && mean_b.len() == n && var_b.len() == n, "pixel_z_test: images differ in size");
    let alpha_per_pixel = sidak_alpha(alpha, n);
    let (mut min_p_value, mut worst_pixel, mut failing_pixels) = (1.0, None, 0);
    for i in 0..n {
        let p = pixel_p_value(mean_a[i], var_a[i], mean_b[i], var_b[i]);
        if p < alpha_per_pixel {
            failing_pixels += 1;
        }
        if worst_pixel.is_none() || p < min_p_value {
            (min_p_value, worst_pixel) = (p, Some(i));
        }
    }
    PixelZTest { min_p_value, worst_pixel, failing_pixels, alpha_per_pixel, passed: failing_pixels == 0 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f32::consts::PI as PI32;

    fn assert_rel(actual: f64, expected: f64, tol: f64) {
        let rel = ((actual - expected) / expected).abs();
        assert!(rel <= tol, "{actual:e} vs {expected:e}: relative error {rel:e} > {tol:e}");
    }

    #[test]
    fn ln_gamma_known_values() {
        assert_rel(ln_gamma(0.5), PI.sqrt().ln(), 1e-14);
        assert_rel(ln_gamma(5.0), 24f64.ln(), 1e-14);
        assert_rel(ln_gamma(100.0), 359.134_205_369_575_4, 1e-14);
        assert_rel(ln_gamma(0.1), 2.252_712_651_734_206, 1e-14);
    }

    #[test]
    fn chi2_sf_matches_tables() {
        // (dof, x, P(χ² >= x)); references from mpmath at 30 digits.
        let table = [
            (1.0, 3.841, 0.050_013_683_763_956_7),
            (10.0, 18.307, 0.050_000_589_091_398_12),
            (10.0, 23.209, 0.010_000_865_814_740_759),
            (3.0, 0.5, 0.918_891_411_654_675_9),
            (50.0, 20.0, 0.999_953_050_618_573_2),
            (100.0, 124.342, 0.050_000_715_769_971_77),
            (1000.0, 1074.679, 0.050_000_986_595_394_85),
            (5000.0, 5300.0, 0.001_595_824_944_134_730_6),
        ];
        for (dof, x, p) in table {
            assert_rel(chi2_sf(x, dof), p, 1e-10);
        }
        // Closed forms for even dof, far into the tail.
        for x in [0.001, 1.0, 60.0, 700.0] {
            assert_rel(chi2_sf(x, 2.0), (-x / 2.0).exp(), 1e-12);
            assert_rel(chi2_sf(x, 4.0), (-x / 2.0).exp() * (1.0 + x / 2.0), 1e-12);
        }
        assert_eq!(chi2_sf(0.0, 7.0), 1.0);
        assert_eq!(chi2_sf(f64::INFINITY, 7.0), 0.0);
        assert!(chi2_sf(1.0, 0.0).is_nan());
        assert_rel(gamma_p(3.5, 2.0) + gamma_q(3.5, 2.0), 1.0, 1e-15);
    }

    #[test]
    fn normal_cdf_tails() {
        // References from mpmath at 30 digits.
        let table = [
            (-1.0, 0.158_655_253_931_457_05),
            (-1.96, 0.024_997_895_148_220_436),
            (-5.0, 2.866_515_718_791_939e-7),
            (-10.0, 7.619_853_024_160_526e-24),
            (-20.0, 2.753_624_118_606_233_7e-89),
            (-37.0, 5.725_571_222_524_577e-300),
            (0.5, 0.691_462_461_274_013_1),
            (3.0, 0.998_650_101_968_369_9),
        ];
        for (z, p) in table {
            assert_rel(normal_cdf(z), p, 1e-12);
        }
        for (x, e) in
            [(0.1, 0.887_537_083_981_715), (1.0, 0.157_299_207_050_285_13), (2.0, 0.004_677_734_981_047_266), (26.0, 5.663_192_408_856_143e-296)]
        {
            assert_rel(erfc(x), e, 1e-12);
        }
        assert_rel(two_sided_p_value(-1.96), 2.0 * 0.024_997_895_148_220_436, 1e-12);
    }

    #[test]
    fn sidak_correction() {
        assert_rel(sidak_alpha(0.01, 1), 0.01, 1e-15);
        let per_test = sidak_alpha(0.01, 10_000);
        assert_rel((1.0 - per_test).powi(10_000), 0.99, 1e-9);
        assert_rel(sidak_alpha(1e-12, 1000), 1e-15, 1e-9);
    }

    #[test]
    fn chi2_test_statistic_and_pooling() {
        let outcome = chi2_test(&[10.0, 20.0, 30.0], &[20.0, 20.0, 20.0], 5.0);
        assert_eq!((outcome.statistic, outcome.dof, outcome.pooled_cells), (10.0, 2, 0));
        assert_rel(outcome.p_value, (-5.0f64).exp(), 1e-13);

        // Five cells of expectation 1 pool into one; zero/zero cells are ignored.
        let outcome = chi2_test(&[0.0, 2.0, 1.0, 1.0, 0.0, 0.0, 12.0, 8.0], &[1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 10.0, 10.0], 5.0);
        assert_eq!((outcome.dof, outcome.pooled_cells), (2, 5));
        assert_rel(outcome.statistic, 1.0 / 5.0 + 0.4 + 0.4, 1e-14);

        // The incomplete remainder (3) joins the pool (3 + 3) rather than vanishing.
        let outcome = chi2_test(&[1.0, 2.0, 6.0, 10.0], &[3.0, 3.0, 3.0, 10.0], 5.0);
        assert_eq!((outcome.dof, outcome.pooled_cells), (1, 3));
        assert_eq!(outcome.statistic, 0.0);

        // Observations where none are expected refute outright; bad input never passes.
        let outcome = chi2_test(&[1.0, 10.0, 10.0], &[0.0, 10.0, 10.0], 5.0);
        assert_eq!((outcome.statistic, outcome.p_value), (f64::INFINITY, 0.0));
        assert!(!chi2_test(&[1.0, 2.0], &[f64::NAN, 2.0], 5.0).passes(0.01));
        assert!(!chi2_test(&[10.0], &[10.0], 5.0).passes(0.01));
    }

    #[test]
    fn discrete_test_checks_frequencies() {
        let pmf = [0.1, 0.2, 0.3, 0.4];
        let mut rng = Pcg32::new(7);
        let n = 100_000;
        let mut counts = [0u64; 4];
        for _ in 0..n {
            let mut u = rng.next_f64();
            let i = pmf.iter().position(|&p| {
                u -= p;
                u < 0.0
            });
            counts[i.unwrap_or(3)] += 1;
        }
        let alpha = sidak_alpha(DEFAULT_ALPHA, 2);
        assert!(chi2_discrete(&counts, &pmf, n).passes(alpha));
        let wrong = chi2_discrete(&counts, &[0.11, 0.19, 0.3, 0.4], n);
        assert!(wrong.p_value < alpha, "{wrong:?}");
    }

    fn cosine_hemisphere(u: [f32; 2]) -> Option<Vec3A> {
        let (r, phi) = (u[0].sqrt(), 2.0 * PI32 * u[1]);
        Some(Vec3A::new(r * phi.cos(), r * phi.sin(), (1.0 - u[0]).sqrt()))
    }

    fn cosine_pdf(d: Vec3A) -> f64 {
        (d.z.max(0.0) as f64) / PI
    }

    fn uniform_sphere(u: [f32; 2]) -> Option<Vec3A> {
        let z = 1.0 - 2.0 * u[0];
        let (r, phi) = ((1.0 - z * z).max(0.0).sqrt(), 2.0 * PI32 * u[1]);
        Some(Vec3A::new(r * phi.cos(), r * phi.sin(), z))
    }

    #[test]
    fn spherical_accepts_correct_samplers() {
        let test = SphericalChi2 { n_tests: 3, ..Default::default() };
        let report = test.run(cosine_hemisphere, cosine_pdf);
        assert!(report.passed, "{report}");
        assert!((report.integral - 1.0).abs() < 1e-6, "{report}");

        let report = test.run(uniform_sphere, |_| 1.0 / (4.0 * PI));
        assert!(report.passed, "{report}");

        // Rejection leaves samples missing; the pdf then integrates to the acceptance rate.
        let upper = |u| uniform_sphere(u).filter(|d| d.z > 0.0);
        let report = test.run(upper, |d| if d.z > 0.0 { 1.0 / (4.0 * PI) } else { 0.0 });
        assert!(report.passed, "{report}");
        assert!((report.integral - 0.5).abs() < 1e-6 && (report.accepted_fraction - 0.5).abs() < 0.01, "{report}");
    }

    #[test]
    fn spherical_rejects_subtle_errors() {
        let test = SphericalChi2 { n_tests: 3, ..Default::default() };
        let tilted = |d: Vec3A| cosine_pdf(d) * (1.0 + 0.1 * d.z as f64) / (1.0 + 0.1 * 2.0 / 3.0);
        let report = test.run(cosine_hemisphere, tilted);
        assert!(!report.passed && report.problems.is_empty(), "{report}");
        assert!((report.integral - 1.0).abs() < 1e-6, "{report}");

        // r = u^0.515 instead of u^0.5: a slightly wrong warp.
        let warped = |u: [f32; 2]| cosine_hemisphere([u[0].powf(1.03), u[1]]);
        let report = test.run(warped, cosine_pdf);
        assert!(!report.passed && report.problems.is_empty(), "{report}");

        // Dropping 2% of samples while the pdf claims full mass.
        let mut rng = Pcg32::new(1);
        let lossy = |u| cosine_hemisphere(u).filter(|_| rng.next_f32() >= 0.02);
        let report = test.run(lossy, cosine_pdf);
        assert!(!report.passed && report.problems.is_empty(), "{report}");
    }

    #[test]
    fn spherical_flags_invalid_pdfs() {
        let test = SphericalChi2 { samples: 100_000, ..Default::default() };
        let nan_near_pole = |d: Vec3A| if d.z > 0.99 { f64::NAN } else { cosine_pdf(d) };
        let report = test.run(cosine_hemisphere, nan_near_pole);
        assert!(!report.passed && report.problems.len() == 2, "{report}");

        let negative = |d: Vec3A| cosine_pdf(d) - 1e-3;
        assert!(!test.run(cosine_hemisphere, negative).passed);

        // Samples below the horizon where the pdf says none can go.
        let hemisphere = |d: Vec3A| if d.z > 0.0 { 1.0 / (2.0 * PI) } else { 0.0 };
        let report = test.run(uniform_sphere, hemisphere);
        assert!(!report.passed && report.outcome.statistic == f64::INFINITY, "{report}");

        let report = test.run(|u| cosine_hemisphere(u).map(|d| d * 1.1), cosine_pdf);
        assert!(!report.passed && report.problems.iter().any(|p| p.contains("not unit")), "{report}");
    }

    #[test]
    fn spherical_p_values_are_calibrated() {
        // Under the null hypothesis p-values are uniform: mean 1/2, sd 0.065 over 20 runs.
        let p_values: Vec<f64> = (0..20)
            .map(|seed| {
                let test = SphericalChi2 { theta_bins: 16, phi_bins: 32, samples: 50_000, seed, ..Default::default() };
                test.run(uniform_sphere, |_| 1.0 / (4.0 * PI)).outcome.p_value
            })
            .collect();
        let mean = p_values.iter().sum::<f64>() / p_values.len() as f64;
        assert!((mean - 0.5).abs() < 0.2, "{p_values:?}");
    }

    fn triangle_pdf(p: Vec2) -> f64 {
        if p.x + p.y <= 1.0 {
            2.0
        } else {
            0.0
        }
    }

    #[test]
    fn planar_checks_triangle_sampling() {
        let test = PlanarChi2 { n_tests: 2, ..Default::default() };
        // Folding the square onto the triangle is uniform; the pdf's diagonal
        // edge needs the adaptive integration to be resolved.
        let folded = |[u, v]: [f32; 2]| Some(if u + v > 1.0 { Vec2::new(1.0 - u, 1.0 - v) } else { Vec2::new(u, v) });
        let report = test.run(folded, triangle_pdf);
        assert!(report.passed, "{report}");
        assert!((report.integral - 1.0).abs() < 1e-4, "{report}");

        // The classic mistake (x = u, y = v (1 − u)) crowds the corner at x = 1.
        let naive = |[u, v]: [f32; 2]| Some(Vec2::new(u, v * (1.0 - u)));
        let report = test.run(naive, triangle_pdf);
        assert!(!report.passed && report.problems.is_empty(), "{report}");

        let report = test.run(|u| Some(Vec2::new(u[0] * 2.0, u[1])), |_| 1.0);
        assert!(report.problems.iter().any(|p| p.contains("outside")), "{report}");
    }

    #[test]
    fn mean_helpers() {
        let estimate = MeanEstimate::from_samples([1.0, 2.0, 3.0, 4.0]);
        assert_rel(estimate.mean, 2.5, 1e-15);
        assert_rel(estimate.std_err, (5.0f64 / 3.0 / 4.0).sqrt(), 1e-14);
        assert_rel(z_score(&estimate, 2.0), 0.5 / estimate.std_err, 1e-14);
        let other = MeanEstimate { mean: 1.5, std_err: estimate.std_err };
        assert_rel(z_two(&estimate, &other), 1.0 / (estimate.std_err * SQRT_2), 1e-14);
        let exact = MeanEstimate { mean: 1.0, std_err: 0.0 };
        assert_eq!(z_score(&exact, 1.0), 0.0);
        assert_eq!(z_score(&exact, 0.0), f64::INFINITY);
        assert!(MeanEstimate::from_samples([1.0]).std_err.is_nan());
    }

    #[test]
    fn pixel_z_test_catches_one_biased_pixel() {
        let n = 10_000;
        let mut rng = Pcg32::new(3);
        let truth: Vec<f64> = (0..n).map(|_| rng.next_f64() * 10.0).collect();
        let sigma: Vec<f64> = (0..n).map(|_| 0.01 + rng.next_f64() * 0.1).collect();
        let variance: Vec<f64> = sigma.iter().map(|s| s * s).collect();
        let mut noisy = || -> Vec<f64> { truth.iter().zip(&sigma).map(|(t, s)| t + s * rng.next_normal()).collect() };
        let (a, mut b) = (noisy(), noisy());

        let result = pixel_z_test(&a, &variance, &b, &variance, DEFAULT_ALPHA);
        assert!(result.passed, "{result}");

        let biased = 4321;
        b[biased] += 8.0 * (2.0 * variance[biased]).sqrt();
        let result = pixel_z_test(&a, &variance, &b, &variance, DEFAULT_ALPHA);
        assert!(!result.passed && result.failing_pixels == 1 && result.worst_pixel == Some(biased), "{result}");
    }

    #[test]
    fn pixel_z_test_zero_variance_rules() {
        let zero = [0.0; 3];
        assert!(pixel_z_test(&[1.0, 2.0, 3.0], &zero, &[1.0, 2.0, 3.0], &zero, 0.01).passed);
        let result = pixel_z_test(&[1.0, 2.0, 3.0], &zero, &[1.0, 2.5, 3.0], &zero, 0.01);
        assert_eq!((result.failing_pixels, result.worst_pixel, result.passed), (1, Some(1), false));
        assert!(!pixel_z_test(&[f64::NAN], &[1.0], &[0.0], &[1.0], 0.01).passed);
    }
}
