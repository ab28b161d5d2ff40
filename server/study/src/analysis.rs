//! The study's analysis, as in the paper's Section 5: SUS scores, raw NASA-TLX, the Likert items
//! by model with a one-way repeated-measures ANOVA across models (participants as subjects), and
//! mean ranks; and the paper's own analysis of the composite Likert score: a two-way
//! repeated-measures ANOVA (feature x query count) with partial and generalised eta squared,
//! Mauchly's test and the Greenhouse-Geisser correction, Bonferroni-corrected paired post-hoc
//! tests and a Friedman test on the rankings (checked against pingouin in `tests/rm_anova.rs`). Plain functions over plain numbers; the route gathers
//! the stored answers.

use statrs::distribution::{ChiSquared, ContinuousCDF, FisherSnedecor, StudentsT};

/// The System Usability Scale score (0-100) of ten ratings 1-5: odd items contribute `v - 1`,
/// even (negatively worded) items `5 - v`, the sum times 2.5. `None` unless there are ten values
/// in range.
pub fn sus_score(values: &[i64]) -> Option<f64> {
    if values.len() != 10 || values.iter().any(|v| !(1..=5).contains(v)) {
        return None;
    }
    let sum: i64 = values.iter().enumerate().map(|(i, &v)| if i % 2 == 0 { v - 1 } else { 5 - v }).sum();
    Some(sum as f64 * 2.5)
}

/// Raw NASA-TLX (0-100): the mean of the six subscales (each 0-20) times 5. `None` unless there
/// are six values in range.
pub fn tlx_raw(values: &[i64]) -> Option<f64> {
    if values.len() != 6 || values.iter().any(|v| !(0..=20).contains(v)) {
        return None;
    }
    Some(values.iter().sum::<i64>() as f64 / 6.0 * 5.0)
}

/// A one-way repeated-measures ANOVA.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RmAnova {
    /// Subjects with a value in every condition (the others are left out).
    pub subjects: usize,
    /// Conditions compared.
    pub conditions: usize,
    /// F statistic (conditions against the subject-by-condition residual).
    pub f: f64,
    /// Degrees of freedom of the conditions (k - 1).
    pub df_conditions: f64,
    /// Degrees of freedom of the residual ((n - 1)(k - 1)).
    pub df_error: f64,
    /// P(F' >= F) under the null hypothesis of equal condition means.
    pub p: f64,
    /// Partial eta squared: SS_conditions / (SS_conditions + SS_error).
    pub partial_eta_squared: f64,
}

/// One-way repeated-measures ANOVA over `rows` (one per subject, one value per condition, in
/// the same condition order). `None` with fewer than 2 subjects or conditions, rows of unequal
/// length, or no residual variance (F undefined). No sphericity correction is applied.
pub fn rm_anova(rows: &[Vec<f64>]) -> Option<RmAnova> {
    let n = rows.len();
    let k = rows.first()?.len();
    if n < 2 || k < 2 || rows.iter().any(|r| r.len() != k) {
        return None;
    }
    let grand = rows.iter().flatten().sum::<f64>() / (n * k) as f64;
    let cond_means: Vec<f64> = (0..k).map(|j| rows.iter().map(|r| r[j]).sum::<f64>() / n as f64).collect();
    let subj_means: Vec<f64> = rows.iter().map(|r| r.iter().sum::<f64>() / k as f64).collect();
    let ss_total: f64 = rows.iter().flatten().map(|x| (x - grand).powi(2)).sum();
    let ss_cond = n as f64 * cond_means.iter().map(|m| (m - grand).powi(2)).sum::<f64>();
    let ss_subj = k as f64 * subj_means.iter().map(|m| (m - grand).powi(2)).sum::<f64>();
    let ss_err = (ss_total - ss_cond - ss_subj).max(0.0);
    let (df1, df2) = ((k - 1) as f64, ((n - 1) * (k - 1)) as f64);
    if ss_err <= 1e-12 * ss_total.max(1.0) {
        return None;
    }
    let f = (ss_cond / df1) / (ss_err / df2);
    let p = FisherSnedecor::new(df1, df2).ok().map(|d| d.sf(f))?;
    Some(RmAnova {
        subjects: n,
        conditions: k,
        f,
        df_conditions: df1,
        df_error: df2,
        p,
        partial_eta_squared: ss_cond / (ss_cond + ss_err),
    })
}

/// The paper's composite Likert score: the mean of the four items (1-7), S2 (negatively worded)
/// reversed as `8 - v`. `None` unless there are four values in range.
pub fn likert_composite(values: &[i64]) -> Option<f64> {
    if values.len() != 4 || values.iter().any(|v| !(1..=7).contains(v)) {
        return None;
    }
    let sum: i64 = values.iter().enumerate().map(|(i, &v)| if i == 1 { 8 - v } else { v }).sum();
    Some(sum as f64 / 4.0)
}

/// One effect of a two-way repeated-measures ANOVA.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Effect {
    /// `feature`, `query_count` or `feature:query_count` (the names the caller gives).
    pub effect: String,
    /// Degrees of freedom of the effect.
    pub df1: f64,
    /// Degrees of freedom of its error term (the effect by subject interaction).
    pub df2: f64,
    /// F statistic.
    pub f: f64,
    /// P(F' >= F), uncorrected.
    pub p: f64,
    /// The p value with both degrees of freedom scaled by the Greenhouse-Geisser epsilon.
    pub p_gg: f64,
    /// SS_effect / (SS_effect + SS_error).
    pub partial_eta_squared: f64,
    /// Generalised eta squared (Olejnik and Algina 2003, Bakeman 2005): SS_effect / (SS_effect +
    /// SS_subjects + every error term's SS), pingouin's `ng2`. Unlike the partial, it does not
    /// grow with the design's other factors, so it compares across designs; the paper's printed
    /// values agree with it, not with the partial (docs/analysis.md).
    pub generalized_eta_squared: f64,
    /// Greenhouse-Geisser epsilon (1 for an effect with one degree of freedom).
    pub gg_epsilon: f64,
    /// Mauchly's test of sphericity of the effect (`None` with one degree of freedom, where
    /// sphericity holds by construction, or too few subjects).
    pub mauchly: Option<Mauchly>,
}

/// Mauchly's test of sphericity.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Mauchly {
    /// W statistic (1: spherical).
    pub w: f64,
    /// Its chi-squared approximation.
    pub chi2: f64,
    /// Degrees of freedom of the approximation.
    pub dof: f64,
    /// P value: small says sphericity does not hold (read `p_gg` then).
    pub p: f64,
}

/// A two-way repeated-measures ANOVA: main effects of A and B and their interaction.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TwoWayRmAnova {
    /// Subjects with a value in every cell (the others are left out).
    pub subjects: usize,
    /// A, B, A:B.
    pub effects: Vec<Effect>,
}

/// Orthonormal contrasts of `k` levels (Helmert): `k - 1` rows, each orthogonal to the constant.
fn contrasts(k: usize) -> Vec<Vec<f64>> {
    (1..k)
        .map(|i| {
            let norm = ((i * (i + 1)) as f64).sqrt();
            (0..k)
                .map(|j| {
                    if j < i {
                        1.0 / norm
                    } else if j == i {
                        -(i as f64) / norm
                    } else {
                        0.0
                    }
                })
                .collect()
        })
        .collect()
}

/// The covariance matrix (over subjects, n - 1 denominator) of each subject's scores under the
/// contrasts `c` of their cell values `y`.
fn contrast_covariance(y: &[Vec<f64>], c: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let scores: Vec<Vec<f64>> =
        y.iter().map(|row| c.iter().map(|ci| ci.iter().zip(row).map(|(a, b)| a * b).sum()).collect()).collect();
    let (n, p) = (scores.len() as f64, c.len());
    let means: Vec<f64> = (0..p).map(|i| scores.iter().map(|s| s[i]).sum::<f64>() / n).collect();
    (0..p)
        .map(|i| {
            (0..p)
                .map(|j| scores.iter().map(|s| (s[i] - means[i]) * (s[j] - means[j])).sum::<f64>() / (n - 1.0))
                .collect()
        })
        .collect()
}

/// The determinant of a small square matrix (Gaussian elimination with partial pivoting).
fn determinant(mut m: Vec<Vec<f64>>) -> f64 {
    let n = m.len();
    let mut det = 1.0;
    for col in 0..n {
        let Some(pivot) = (col..n).max_by(|&a, &b| m[a][col].abs().total_cmp(&m[b][col].abs())) else { return 0.0 };
        if m[pivot][col] == 0.0 {
            return 0.0;
        }
        if pivot != col {
            m.swap(pivot, col);
            det = -det;
        }
        det *= m[col][col];
        let (top, rest) = m.split_at_mut(col + 1);
        let pivot_row = &top[col];
        for row in rest {
            let factor = row[col] / pivot_row[col];
            for (x, p) in row[col..].iter_mut().zip(&pivot_row[col..]) {
                *x -= factor * p;
            }
        }
    }
    det
}

/// Greenhouse-Geisser epsilon and Mauchly's test of a covariance matrix of `p` contrasts over
/// `n` subjects.
fn sphericity(s: &[Vec<f64>], n: usize) -> (f64, Option<Mauchly>) {
    let p = s.len();
    if p < 2 {
        return (1.0, None);
    }
    let trace: f64 = (0..p).map(|i| s[i][i]).sum();
    let trace_sq: f64 = (0..p).flat_map(|i| (0..p).map(move |j| (i, j))).map(|(i, j)| s[i][j] * s[j][i]).sum();
    let epsilon = (trace * trace / (p as f64 * trace_sq)).clamp(1.0 / p as f64, 1.0);
    let mauchly = (n > p).then(|| {
        let pf = p as f64;
        let w = determinant(s.to_vec()) / (trace / pf).powi(p as i32);
        // The chi-squared approximation with its second-order term, as R's ezANOVA (and
        // pingouin) compute it: d = p contrasts, k = p + 1 levels.
        let m = (n - 1) as f64;
        let f = 1.0 - (2.0 * pf * pf + pf + 2.0) / (6.0 * pf * m);
        let chi2 = -m * f * w.ln();
        let dof = pf * (pf + 1.0) / 2.0 - 1.0;
        let w2 = (pf + 2.0) * (pf - 1.0) * (pf - 2.0) * (2.0 * pf.powi(3) + 6.0 * pf * pf + 3.0 * (pf + 1.0) + 2.0)
            / (288.0 * (m * pf * f).powi(2));
        let tail = |dof: f64| ChiSquared::new(dof).map(|d| d.sf(chi2)).unwrap_or(f64::NAN);
        let (p1, p2) = (tail(dof), tail(dof + 4.0));
        Mauchly { w, chi2, dof, p: p1 + w2 * (p2 - p1) }
    });
    (epsilon, mauchly)
}

/// Two-way repeated-measures ANOVA. `y[s][i][j]`: subject `s`'s value at level `i` of A and `j`
/// of B (every subject every cell); `names`: A's, B's and the interaction's names. `None` with
/// fewer than 2 subjects or levels, ragged data, or an error term without variance.
// The sums of squares index cells, levels and subjects as the textbook formulas do.
#[allow(clippy::needless_range_loop)]
pub fn two_way_rm_anova(y: &[Vec<Vec<f64>>], names: [&str; 3]) -> Option<TwoWayRmAnova> {
    let n = y.len();
    let a = y.first()?.len();
    let b = y.first()?.first()?.len();
    if n < 2 || a < 2 || b < 2 || y.iter().any(|s| s.len() != a || s.iter().any(|r| r.len() != b)) {
        return None;
    }
    let (nf, af, bf) = (n as f64, a as f64, b as f64);
    let g = y.iter().flatten().flatten().sum::<f64>() / (nf * af * bf);
    let m_a: Vec<f64> = (0..a).map(|i| y.iter().map(|s| s[i].iter().sum::<f64>()).sum::<f64>() / (nf * bf)).collect();
    let m_b: Vec<f64> =
        (0..b).map(|j| y.iter().map(|s| (0..a).map(|i| s[i][j]).sum::<f64>()).sum::<f64>() / (nf * af)).collect();
    let m_s: Vec<f64> = y.iter().map(|s| s.iter().flatten().sum::<f64>() / (af * bf)).collect();
    let m_ab = |i: usize, j: usize| y.iter().map(|s| s[i][j]).sum::<f64>() / nf;
    let m_as = |s: usize, i: usize| y[s][i].iter().sum::<f64>() / bf;
    let m_bs = |s: usize, j: usize| (0..a).map(|i| y[s][i][j]).sum::<f64>() / af;
    let mut ss = [0.0f64; 6]; // A, B, AB, AS, BS, ABS
    ss[0] = nf * bf * m_a.iter().map(|m| (m - g).powi(2)).sum::<f64>();
    ss[1] = nf * af * m_b.iter().map(|m| (m - g).powi(2)).sum::<f64>();
    for i in 0..a {
        for j in 0..b {
            ss[2] += nf * (m_ab(i, j) - m_a[i] - m_b[j] + g).powi(2);
        }
    }
    for s in 0..n {
        for i in 0..a {
            ss[3] += bf * (m_as(s, i) - m_a[i] - m_s[s] + g).powi(2);
        }
        for j in 0..b {
            ss[4] += af * (m_bs(s, j) - m_b[j] - m_s[s] + g).powi(2);
        }
        for i in 0..a {
            for j in 0..b {
                let r = y[s][i][j] - m_ab(i, j) - m_as(s, i) - m_bs(s, j) + m_a[i] + m_b[j] + m_s[s] - g;
                ss[5] += r * r;
            }
        }
    }
    let ss_subjects = af * bf * m_s.iter().map(|m| (m - g).powi(2)).sum::<f64>();
    let ss_all_errors = ss[3] + ss[4] + ss[5];
    let (ca, cb) = (contrasts(a), contrasts(b));
    // Each subject's cell values averaged over B (for A), over A (for B), and all cells (A:B).
    let over_b: Vec<Vec<f64>> = (0..n).map(|s| (0..a).map(|i| m_as(s, i)).collect()).collect();
    let over_a: Vec<Vec<f64>> = (0..n).map(|s| (0..b).map(|j| m_bs(s, j)).collect()).collect();
    let cells: Vec<Vec<f64>> = y.iter().map(|s| s.iter().flatten().copied().collect()).collect();
    let cab: Vec<Vec<f64>> = ca
        .iter()
        .flat_map(|x| cb.iter().map(move |z| x.iter().flat_map(|p| z.iter().map(move |q| p * q)).collect()))
        .collect();
    let terms = [
        (names[0], ss[0], ss[3], af - 1.0, contrast_covariance(&over_b, &ca)),
        (names[1], ss[1], ss[4], bf - 1.0, contrast_covariance(&over_a, &cb)),
        (names[2], ss[2], ss[5], (af - 1.0) * (bf - 1.0), contrast_covariance(&cells, &cab)),
    ];
    let mut effects = Vec::new();
    for (name, ss_effect, ss_error, df1, cov) in terms {
        let df2 = df1 * (nf - 1.0);
        if ss_error <= 1e-12 * (ss_effect + ss_error).max(1.0) {
            return None;
        }
        let f = (ss_effect / df1) / (ss_error / df2);
        let sf = |d1: f64, d2: f64| FisherSnedecor::new(d1, d2).ok().map(|d| d.sf(f));
        let (gg_epsilon, mauchly) = sphericity(&cov, n);
        effects.push(Effect {
            effect: name.to_string(),
            df1,
            df2,
            f,
            p: sf(df1, df2)?,
            p_gg: sf(df1 * gg_epsilon, df2 * gg_epsilon)?,
            partial_eta_squared: ss_effect / (ss_effect + ss_error),
            generalized_eta_squared: ss_effect / (ss_effect + ss_subjects + ss_all_errors),
            gg_epsilon,
            mauchly,
        });
    }
    Some(TwoWayRmAnova { subjects: n, effects })
}

/// A Friedman test: do the conditions' ranks differ across subjects?
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Friedman {
    /// The statistic (pingouin's `Q`), corrected for ties.
    pub chi2: f64,
    /// Degrees of freedom: conditions less one.
    pub df: f64,
    /// P(chi-squared with `df` >= `chi2`).
    pub p: f64,
}

/// The Friedman test of `rows[s][k]`: subject `s`'s value (a rank, or anything ranked within
/// the subject) of condition `k`, as pingouin's `friedman` computes it (ranks within each
/// subject, ties given their mean rank, the statistic corrected for ties). `None` with fewer
/// than 2 subjects or conditions, ragged rows, or every subject tied throughout.
pub fn friedman(rows: &[Vec<f64>]) -> Option<Friedman> {
    let n = rows.len();
    let k = rows.first()?.len();
    if n < 2 || k < 2 || rows.iter().any(|r| r.len() != k || r.iter().any(|v| !v.is_finite())) {
        return None;
    }
    let mut rank_sums = vec![0.0f64; k];
    let mut ties = 0.0f64;
    for row in rows {
        let mut order: Vec<usize> = (0..k).collect();
        order.sort_by(|&a, &b| row[a].total_cmp(&row[b]));
        let mut i = 0;
        while i < k {
            let mut j = i;
            while j + 1 < k && row[order[j + 1]] == row[order[i]] {
                j += 1;
            }
            // positions i..=j hold one value: each gets the mean of ranks i+1..=j+1
            let mean_rank = (i + j) as f64 / 2.0 + 1.0;
            for &c in &order[i..=j] {
                rank_sums[c] += mean_rank;
            }
            let t = (j - i + 1) as f64;
            ties += t * t * t - t;
            i = j + 1;
        }
    }
    let (nf, kf) = (n as f64, k as f64);
    let q = 12.0 / (nf * kf * (kf + 1.0)) * rank_sums.iter().map(|r| r * r).sum::<f64>() - 3.0 * nf * (kf + 1.0);
    let correction = 1.0 - ties / (nf * kf * (kf * kf - 1.0));
    if correction <= 0.0 {
        return None;
    }
    let chi2 = q / correction;
    let df = kf - 1.0;
    let p = ChiSquared::new(df).ok()?.sf(chi2);
    Some(Friedman { chi2, df, p })
}

/// A paired t-test between two conditions, with its Bonferroni-corrected p value.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PostHoc {
    /// The first condition's name.
    pub a: String,
    /// The second's.
    pub b: String,
    /// t statistic of `a - b` (n - 1 degrees of freedom).
    pub t: f64,
    /// Two-sided p value, uncorrected.
    pub p: f64,
    /// `p` times the number of comparisons, at most 1.
    pub p_bonferroni: f64,
}

/// Paired t-tests between every two conditions (`rows`: one per subject, a value per condition,
/// in the order of `names`), Bonferroni-corrected for their number. Pairs without variance in
/// their differences are left out.
pub fn paired_posthoc(rows: &[Vec<f64>], names: &[&str]) -> Vec<PostHoc> {
    let n = rows.len();
    let k = names.len();
    if n < 2 || rows.iter().any(|r| r.len() != k) {
        return Vec::new();
    }
    let m = (k * (k - 1) / 2) as f64;
    let Ok(t_dist) = StudentsT::new(0.0, 1.0, (n - 1) as f64) else { return Vec::new() };
    let mut out = Vec::new();
    for i in 0..k {
        for j in i + 1..k {
            let d: Vec<f64> = rows.iter().map(|r| r[i] - r[j]).collect();
            let Some((mean, sd)) = crate::stats::mean_sd(&d) else { continue };
            if sd <= 0.0 {
                continue;
            }
            let t = mean / (sd / (n as f64).sqrt());
            let p = 2.0 * t_dist.sf(t.abs());
            out.push(PostHoc { a: names[i].into(), b: names[j].into(), t, p, p_bonferroni: (p * m).min(1.0) });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sus_scores_by_the_standard_rule() {
        assert_eq!(sus_score(&[3; 10]), Some(50.0));
        assert_eq!(sus_score(&[5, 1, 5, 1, 5, 1, 5, 1, 5, 1]), Some(100.0));
        assert_eq!(sus_score(&[1, 5, 1, 5, 1, 5, 1, 5, 1, 5]), Some(0.0));
        assert_eq!(sus_score(&[4, 2, 4, 2, 4, 2, 4, 2, 4, 3]), Some(72.5));
        assert_eq!(sus_score(&[3; 9]), None);
        assert_eq!(sus_score(&[6, 3, 3, 3, 3, 3, 3, 3, 3, 3]), None);
    }

    #[test]
    fn raw_tlx_is_the_mean_subscale_on_0_to_100() {
        assert_eq!(tlx_raw(&[0; 6]), Some(0.0));
        assert_eq!(tlx_raw(&[20; 6]), Some(100.0));
        assert_eq!(tlx_raw(&[10, 4, 8, 2, 6, 0]), Some(25.0));
        assert_eq!(tlx_raw(&[21, 0, 0, 0, 0, 0]), None);
    }

    #[test]
    fn repeated_measures_anova_matches_a_hand_computation() {
        // SS_conditions 14/3, SS_subjects 6, SS_total 12, SS_error 4/3: F = (7/3)/(1/3) = 7 on
        // (2, 4) degrees of freedom, p = (1 + 2 * 7 / 4)^-2 = 0.049383 (the F(2, d) tail).
        let rows = vec![vec![1.0, 2.0, 3.0], vec![2.0, 3.0, 4.0], vec![3.0, 5.0, 4.0]];
        let a = rm_anova(&rows).unwrap();
        assert!((a.f - 7.0).abs() < 1e-9, "{a:?}");
        assert_eq!((a.df_conditions, a.df_error), (2.0, 4.0));
        assert!((a.p - 4.5f64.powi(-2)).abs() < 1e-6, "{a:?}");
        assert!((a.partial_eta_squared - (14.0 / 3.0) / (14.0 / 3.0 + 4.0 / 3.0)).abs() < 1e-9);
        // undefined cases
        assert!(rm_anova(&[vec![1.0, 2.0]]).is_none(), "one subject");
        assert!(rm_anova(&[vec![1.0, 2.0], vec![2.0, 3.0]]).is_none(), "no residual variance");
        assert!(rm_anova(&[vec![1.0, 2.0], vec![2.0]]).is_none(), "ragged");
    }

    #[test]
    fn the_composite_likert_score_reverses_s2() {
        assert_eq!(likert_composite(&[7, 1, 7, 7]), Some(7.0), "S2 = 1 (disagree with a negative) is the best");
        assert_eq!(likert_composite(&[1, 7, 1, 1]), Some(1.0));
        assert_eq!(likert_composite(&[5, 2, 6, 5]), Some((5.0 + 6.0 + 6.0 + 5.0) / 4.0));
        assert_eq!(likert_composite(&[5, 2, 6]), None);
        assert_eq!(likert_composite(&[0, 2, 6, 5]), None);
    }

    #[test]
    fn the_two_way_anova_of_a_small_table_by_hand() {
        // 3 subjects x A (2 levels) x B (2 levels), y[s][a][b]. Grand mean 17/4. Sums of squares:
        // A 75/4 (level means 3, 11/2), B 147/4 (5/2, 6), subjects 31/2, A:B 27/4, and each
        // error term (A x S, B x S, A x B x S) 3/2, with 2 degrees of freedom: F_A = (75/4) /
        // (3/4) = 25, F_B = 49, F_AB = 9; partial eta squared SS / (SS + SS_error): 25/27, 49/51,
        // 9/11. With one numerator degree of freedom F(1, 2) is t(2) squared, whose tail is
        // closed: p = 1 - t / sqrt(2 + t^2), so p_A = 1 - 5/sqrt(27), p_B = 1 - 7/sqrt(51),
        // p_AB = 1 - 3/sqrt(11). Two-level factors are spherical: epsilon 1, no Mauchly test.
        let y = vec![
            vec![vec![1.0, 3.0], vec![2.0, 6.0]],
            vec![vec![2.0, 4.0], vec![3.0, 7.0]],
            vec![vec![3.0, 5.0], vec![4.0, 11.0]],
        ];
        let aov = two_way_rm_anova(&y, ["a", "b", "a:b"]).unwrap();
        let want = [
            (25.0, 25.0 / 27.0, 1.0 - 5.0 / 27f64.sqrt()),
            (49.0, 49.0 / 51.0, 1.0 - 7.0 / 51f64.sqrt()),
            (9.0, 9.0 / 11.0, 1.0 - 3.0 / 11f64.sqrt()),
        ];
        for (e, (f, eta, p)) in aov.effects.iter().zip(want) {
            assert_eq!((e.df1, e.df2, e.gg_epsilon, e.mauchly), (1.0, 2.0, 1.0, None), "{}", e.effect);
            assert!((e.f - f).abs() < 1e-9, "{}: F {} by hand {f}", e.effect, e.f);
            assert!((e.partial_eta_squared - eta).abs() < 1e-12, "{}: eta {}", e.effect, e.partial_eta_squared);
            assert!((e.p - p).abs() < 1e-9 && (e.p_gg - p).abs() < 1e-9, "{}: p {} by hand {p}", e.effect, e.p);
        }
    }

    #[test]
    fn a_two_level_factor_gives_f_equal_to_the_paired_t_squared_and_no_sphericity_question() {
        // 4 subjects x A (2 levels) x B (3 levels)
        let y = vec![
            vec![vec![1.0, 2.0, 4.0], vec![2.0, 3.0, 3.0]],
            vec![vec![2.0, 2.5, 5.0], vec![3.0, 5.0, 4.0]],
            vec![vec![3.0, 4.0, 4.5], vec![3.5, 4.0, 6.0]],
            vec![vec![1.5, 3.0, 3.0], vec![2.0, 2.0, 5.5]],
        ];
        let aov = two_way_rm_anova(&y, ["a", "b", "a:b"]).unwrap();
        let means: Vec<Vec<f64>> = y.iter().map(|s| s.iter().map(|r| r.iter().sum::<f64>() / 3.0).collect()).collect();
        let post = paired_posthoc(&means, &["a1", "a2"]);
        let a = &aov.effects[0];
        assert!((a.f - post[0].t.powi(2)).abs() < 1e-9, "F {} against t^2 {}", a.f, post[0].t.powi(2));
        assert!((a.p - post[0].p).abs() < 1e-9, "the same test, the same p");
        assert_eq!((a.df1, a.df2, a.gg_epsilon, a.mauchly), (1.0, 3.0, 1.0, None));
        assert_eq!((aov.effects[1].df1, aov.effects[1].df2), (2.0, 6.0));
        for e in &aov.effects[1..] {
            assert!((1.0 / e.df1..=1.0).contains(&e.gg_epsilon), "epsilon within its bounds: {e:?}");
        }
        assert!(two_way_rm_anova(&y[..1], ["a", "b", "a:b"]).is_none(), "one subject");
    }
}
