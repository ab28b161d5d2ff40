//! The words in docs/ agree with the numbers beside them: tables written into the docs are
//! recomputed here from the committed CSVs they come from.

mod common;

#[test]
fn the_learning_curve_table_agrees_with_curves_csv() {
    let root = common::repo();
    let page = std::fs::read_to_string(root.join("docs/results.md")).unwrap();
    let start = page.find("<!-- curves: docs/results/perfect/curves.csv -->").expect("the table's start marker");
    let end = page[start..].find("<!-- /curves -->").expect("the table's end marker") + start;
    let table: Vec<Vec<String>> = page[start..end]
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| env"))
        .map(|l| l.trim_matches('|').split('|').map(|c| c.trim().to_string()).collect())
        .collect();
    let csv = std::fs::read_to_string(root.join("docs/results/perfect/curves.csv")).unwrap();
    let mut mse: std::collections::BTreeMap<(String, String, u32), Vec<f64>> = Default::default();
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        mse.entry((f[0].into(), f[1].into(), f[3].parse().unwrap())).or_default().push(f[4].parse().unwrap());
    }
    let features: std::collections::BTreeSet<(String, String)> =
        mse.keys().map(|(e, f, _)| (e.clone(), f.clone())).collect();
    assert_eq!(table.len(), features.len(), "a row for every environment and feature");
    for row in &table {
        for (k, m) in [10, 25, 50, 100, 200, 300].into_iter().enumerate() {
            let v = &mse[&(row[0].clone(), row[1].clone(), m)];
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            assert_eq!(row[2 + k], format!("{mean:.3}"), "{} {} at M = {m}", row[0], row[1]);
        }
    }
}

#[test]
fn the_m_rew_50_gaps_quoted_are_the_headline_tables() {
    let page = std::fs::read_to_string(common::repo().join("docs/results.md")).unwrap();
    let start = page.find("## Headline (perfect rationality").expect("the headline section");
    let end = page[start..].find("\n## ").map(|e| e + start).unwrap();
    let gaps: Vec<f64> = page[start..end]
        .lines()
        .filter(|l| l.starts_with("| ") && l.split('|').nth(3).is_some_and(|c| c.trim() == "50"))
        .filter_map(|l| l.trim_end().trim_end_matches('|').rsplit('|').next()?.trim().parse().ok())
        .collect();
    assert_eq!(gaps.len(), 12, "3 environments x 4 feature sets at M_REW = 50");
    let (lo, hi) = gaps.iter().fold((f64::MAX, f64::MIN), |(a, b), &g| (a.min(g), b.max(g)));
    let quoted = format!("by {lo:+.3} to {hi:+.3} at M_REW = 50");
    assert!(page.contains(&quoted), "docs/results.md should say `{quoted}`");
}
