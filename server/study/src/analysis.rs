//! The study's analysis, as in the paper's Section 5: SUS scores, raw NASA-TLX, the Likert items
//! by model with a one-way repeated-measures ANOVA across models (participants as subjects), and
//! mean ranks. Plain functions over plain numbers; the route gathers the stored answers.

use statrs::distribution::{ContinuousCDF, FisherSnedecor};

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
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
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
}
