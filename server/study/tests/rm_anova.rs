//! The two-way repeated-measures ANOVA (partial and generalised eta squared), Mauchly's test, the
//! Greenhouse-Geisser correction, the Bonferroni-corrected post-hoc tests and the Friedman test on
//! rankings against pingouin on the same data
//! (`fixtures/rm_anova.json`, made by `fixtures/rm_anova.py`, which says how to rerun it).

use attune_study::analysis::{friedman, paired_posthoc, two_way_rm_anova};
use serde_json::Value;

fn close(a: f64, b: f64, what: &str) {
    assert!((a - b).abs() <= 1e-9 * b.abs().max(1.0), "{what}: attune {a}, pingouin {b}");
}

#[test]
fn every_statistic_matches_pingouin() {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/rm_anova.json")).unwrap();
    let fx: Value = serde_json::from_str(&text).unwrap();
    let names = |k: &str| -> Vec<String> {
        fx[k].as_array().unwrap().iter().map(|v| v.as_str().unwrap().to_string()).collect()
    };
    let (features, counts) = (names("features"), names("query_counts"));
    let rows = fx["data"].as_array().unwrap();
    let subjects = rows.iter().map(|r| r["subject"].as_u64().unwrap()).max().unwrap() as usize + 1;
    let mut y = vec![vec![vec![f64::NAN; counts.len()]; features.len()]; subjects];
    for r in rows {
        let f = features.iter().position(|x| x == r["feature"].as_str().unwrap()).unwrap();
        let c = counts.iter().position(|x| x == r["query_count"].as_str().unwrap()).unwrap();
        y[r["subject"].as_u64().unwrap() as usize][f][c] = r["score"].as_f64().unwrap();
    }
    let aov = two_way_rm_anova(&y, ["feature", "query_count", "feature:query_count"]).unwrap();
    assert_eq!(aov.subjects, 12);
    for (ours, theirs) in aov.effects.iter().zip(fx["effects"].as_array().unwrap()) {
        assert_eq!(ours.effect, theirs["effect"].as_str().unwrap());
        for (value, key) in [
            (ours.df1, "df1"),
            (ours.df2, "df2"),
            (ours.f, "f"),
            (ours.p, "p"),
            (ours.p_gg, "p_gg"),
            (ours.partial_eta_squared, "partial_eta_squared"),
            (ours.generalized_eta_squared, "generalized_eta_squared"),
            (ours.gg_epsilon, "gg_epsilon"),
        ] {
            close(value, theirs[key].as_f64().unwrap(), &format!("{} {key}", ours.effect));
        }
    }
    let mauchly = aov.effects[1].mauchly.expect("query count has 3 degrees of freedom");
    let m = &fx["mauchly_query_count"];
    close(mauchly.w, m["w"].as_f64().unwrap(), "Mauchly W");
    close(mauchly.chi2, m["chi2"].as_f64().unwrap(), "Mauchly chi2");
    close(mauchly.dof, m["dof"].as_f64().unwrap(), "Mauchly dof");
    close(mauchly.p, m["p"].as_f64().unwrap(), "Mauchly p");
    assert!(aov.effects[0].mauchly.is_none(), "a two-level factor is spherical by construction");
    // post-hoc: each subject's score per query count, averaged over the features
    let by_count: Vec<Vec<f64>> =
        y.iter().map(|s| (0..counts.len()).map(|c| (s[0][c] + s[1][c]) / 2.0).collect()).collect();
    let names: Vec<&str> = counts.iter().map(String::as_str).collect();
    let post = paired_posthoc(&by_count, &names);
    let theirs = fx["posthoc"].as_array().unwrap();
    assert_eq!(post.len(), theirs.len());
    for ours in &post {
        // pingouin names a pair in its own order; the same pair the other way round has -t
        let (theirs, sign) = theirs
            .iter()
            .find_map(|t| match (t["a"].as_str().unwrap(), t["b"].as_str().unwrap()) {
                (a, b) if (a, b) == (ours.a.as_str(), ours.b.as_str()) => Some((t, 1.0)),
                (a, b) if (b, a) == (ours.a.as_str(), ours.b.as_str()) => Some((t, -1.0)),
                _ => None,
            })
            .unwrap_or_else(|| panic!("pingouin has no pair {} - {}", ours.a, ours.b));
        close(ours.t, sign * theirs["t"].as_f64().unwrap(), &format!("{} - {} t", ours.a, ours.b));
        close(ours.p, theirs["p"].as_f64().unwrap(), &format!("{} - {} p", ours.a, ours.b));
        close(ours.p_bonferroni, theirs["p_bonferroni"].as_f64().unwrap(), &format!("{} - {} p_bonf", ours.a, ours.b));
    }
    // the Friedman test on the rankings of the four models by the same subjects
    let mut ranks = vec![vec![f64::NAN; counts.len()]; subjects];
    for r in fx["ranks"].as_array().unwrap() {
        let c = counts.iter().position(|x| x == r["model"].as_str().unwrap()).unwrap();
        ranks[r["subject"].as_u64().unwrap() as usize][c] = r["rank"].as_f64().unwrap();
    }
    let fr = friedman(&ranks).unwrap();
    let theirs = &fx["friedman"];
    close(fr.chi2, theirs["chi2"].as_f64().unwrap(), "Friedman chi2");
    close(fr.df, theirs["df"].as_f64().unwrap(), "Friedman df");
    close(fr.p, theirs["p"].as_f64().unwrap(), "Friedman p");
    // with ties: the composite scores rounded, ranked within each subject
    let mut tied = vec![vec![f64::NAN; counts.len()]; subjects];
    for r in fx["tied_scores"].as_array().unwrap() {
        let c = counts.iter().position(|x| x == r["query_count"].as_str().unwrap()).unwrap();
        tied[r["subject"].as_u64().unwrap() as usize][c] = r["score"].as_f64().unwrap();
    }
    assert!(tied.iter().any(|r| (1..r.len()).any(|j| r[..j].contains(&r[j]))), "the fixture has ties");
    let fr = friedman(&tied).unwrap();
    let theirs = &fx["friedman_tied"];
    close(fr.chi2, theirs["chi2"].as_f64().unwrap(), "Friedman chi2 with ties");
    close(fr.p, theirs["p"].as_f64().unwrap(), "Friedman p with ties");
}
