//! The words in docs/ agree with the numbers beside them: tables written into the docs are
//! recomputed here from the committed CSVs they come from.

mod common;

/// The rows (cells trimmed, header and rule left out) of the table docs/results.md holds between
/// `<!-- NAME: SOURCE -->` and `<!-- /NAME -->`.
fn results_table(name: &str) -> Vec<Vec<String>> {
    let page = std::fs::read_to_string(common::repo().join("docs/results.md")).unwrap();
    let start = page.find(&format!("<!-- {name}: ")).unwrap_or_else(|| panic!("the {name} table's start marker"));
    let end = page[start..].find(&format!("<!-- /{name} -->")).unwrap_or_else(|| panic!("its end marker")) + start;
    page[start..end]
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| env"))
        .map(|l| l.trim_matches('|').split('|').map(|c| c.trim().to_string()).collect())
        .collect()
}

#[test]
fn the_learning_curve_table_agrees_with_curves_csv() {
    let root = common::repo();
    let table = results_table("curves");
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
            let (mean, lo, hi) = attune_study::stats::mean_ci95(v).unwrap();
            assert_eq!(row[2 + k], format!("{mean:.3} [{lo:.3}, {hi:.3}]"), "{} {} at M = {m}", row[0], row[1]);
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
        .filter_map(|l| l.split('|').nth(6)?.trim().parse().ok())
        .collect();
    assert_eq!(gaps.len(), 12, "3 environments x 4 feature sets at M_REW = 50");
    let (lo, hi) = gaps.iter().fold((f64::MAX, f64::MIN), |(a, b), &g| (a.min(g), b.max(g)));
    let quoted = format!("by {lo:+.3} to {hi:+.3} at M_REW = 50");
    assert!(page.contains(&quoted), "docs/results.md should say `{quoted}`");
}

/// The results.csv name of an environment as docs/results.md's tables label it.
fn env_of(label: &str) -> &'static str {
    match label {
        "Weighted Block" => "block",
        "Cup" => "cup",
        "Utensil" => "utensil",
        other => panic!("no environment labelled {other}"),
    }
}

/// A cell of a results.csv: environment, feature set, method, variant, M_REW.
type AccuracyCell = (String, String, String, String, usize);

/// Mean over seeds of reward accuracy per (env, feature set, method, variant, M_REW), from a
/// results.csv.
fn accuracy_means(csv: &str) -> std::collections::BTreeMap<(String, String, String, String, usize), f64> {
    let mut cells: std::collections::BTreeMap<(String, String, String, String, usize), Vec<f64>> = Default::default();
    let mut reader = csv::Reader::from_reader(csv.as_bytes());
    for record in reader.records() {
        let f = record.unwrap();
        if &f[7] != "reward_accuracy" {
            continue;
        }
        let key = (f[0].to_string(), f[2].to_string(), f[3].to_string(), f[4].to_string(), f[6].parse().unwrap());
        cells.entry(key).or_default().push(f[8].parse().unwrap());
    }
    cells.into_iter().map(|(k, v)| (k, v.iter().sum::<f64>() / v.len() as f64)).collect()
}

#[test]
fn the_query_savings_table_is_computed_from_results_csv() {
    let root = common::repo();
    let page = std::fs::read_to_string(root.join("docs/results.md")).unwrap();
    let table = results_table("savings");
    let means = accuracy_means(&std::fs::read_to_string(root.join("docs/results/perfect/results.csv")).unwrap());
    let budgets = [0usize, 5, 10, 20, 30, 50];
    let mut expected = Vec::new();
    let mut factors: Vec<f64> = Vec::new();
    let cells: std::collections::BTreeSet<(String, String)> =
        means.keys().map(|(e, fs, ..)| (e.clone(), fs.clone())).collect();
    for (env, fs) in &cells {
        let best = means
            .iter()
            .filter(|((e, f, method, variant, m), _)| {
                e == env && f == fs && method != "Calibrated Features" && variant == "fine-tuned" && *m == 50
            })
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map(|((.., method, _, _), &v)| (method.clone(), v))
            .unwrap();
        let curve: Vec<(usize, f64)> = budgets
            .iter()
            .filter_map(|&m| {
                Some((m, *means.get(&(env.clone(), fs.clone(), "Calibrated Features".into(), "frozen".into(), m))?))
            })
            .collect();
        let reach = attune_learn::queries_to_reach(&curve, best.1);
        factors.extend(reach.filter(|&m| m > 0.0).map(|m| 50.0 / m));
        let (at, factor) = match reach {
            Some(m) if m > 0.0 => (format!("{m:.1}"), format!("{:.1}x", 50.0 / m)),
            Some(_) => ("0".to_string(), "-".to_string()),
            None => ("not within 50".to_string(), "< 1x".to_string()),
        };
        expected.push(vec![env.clone(), fs.clone(), format!("{:.3} ({})", best.1, best.0), at, factor]);
    }
    let shown: Vec<Vec<String>> =
        table.iter().map(|r| vec![r[0].clone(), r[1].clone(), r[2].clone(), r[3].clone(), r[4].clone()]).collect();
    let as_rows = |t: &[Vec<String>]| t.iter().map(|r| format!("| {} |", r.join(" | "))).collect::<Vec<_>>().join("\n");
    assert_eq!(shown, expected, "docs/results.md's savings table should read:\n{}", as_rows(&expected));
    factors.sort_by(f64::total_cmp);
    assert_eq!(factors.len(), 12, "calibrated features reach the best baseline's M_REW 50 accuracy in every cell");
    let median = (factors[5] + factors[6]) / 2.0;
    let quoted = format!("from {:.1}x to {:.1}x, with a median of {median:.1}x", factors[0], factors[11]);
    assert!(page.contains(&quoted), "docs/results.md should say `{quoted}`");
    // where the savings are least: the Utensil single features, and all features at once
    let factor = |env: &str, fs: &str| -> f64 {
        let row = expected.iter().find(|r| r[0] == env && r[1] == fs).unwrap();
        row[4].trim_end_matches('x').parse().unwrap()
    };
    let utensil: Vec<f64> = ["human", "point", "stove"].iter().map(|fs| factor("utensil", fs)).collect();
    let (lo, hi) = utensil.iter().fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    let least = format!(
        "least for the Utensil features ({lo:.1}x-{hi:.1}x) and for all three features at once in Weighted Block ({:.1}x) and Utensil ({:.1}x); Cup's all-feature cell is {:.1}x.",
        factor("block", "all"),
        factor("utensil", "all"),
        factor("cup", "all")
    );
    let flat = page.split_whitespace().collect::<Vec<_>>().join(" ");
    assert!(flat.contains(&least), "docs/results.md should say `{least}`");
    assert!(factor("cup", "all") > median, "Cup's all-feature cell is above the median, so it is not among the least");
}

/// Checks the accuracy table `name` of docs/results.md (ours frozen against the best fine-tuned
/// baseline, per environment, feature set and M_REW 5, 10, 50) and the sentence after it
/// against `csv`.
fn accuracy_table_is(name: &str, csv: &str) {
    let root = common::repo();
    let text = std::fs::read_to_string(root.join(csv)).unwrap();
    let means = accuracy_means(&text);
    // per seed, for the paired intervals of the gaps
    let mut per_seed: std::collections::BTreeMap<AccuracyCell, Vec<(u64, f64)>> = Default::default();
    for record in csv::Reader::from_reader(text.as_bytes()).records() {
        let f = record.unwrap();
        if &f[7] == "reward_accuracy" {
            let key = (f[0].to_string(), f[2].to_string(), f[3].to_string(), f[4].to_string(), f[6].parse().unwrap());
            per_seed.entry(key).or_default().push((f[5].parse().unwrap(), f[8].parse().unwrap()));
        }
    }
    let rows = results_table(name);
    assert_eq!(rows.len(), 36, "3 environments x 4 feature sets x M_REW 5, 10, 50");
    let mut wins = 0;
    let mut intervals_above_zero = true;
    for row in &rows {
        let (env, fs, m): (String, String, usize) = {
            let env = env_of(&row[0]).to_string();
            (env, row[1].clone(), row[2].parse().unwrap())
        };
        let ours = means[&(env.clone(), fs.clone(), "Calibrated Features".into(), "frozen".into(), m)];
        let (method, best) = means
            .iter()
            .filter(|((e, f, method, variant, at), _)| {
                *e == env && *f == fs && method != "Calibrated Features" && variant == "fine-tuned" && *at == m
            })
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map(|((_, _, method, ..), &v)| (method.clone(), v))
            .unwrap();
        let seeds = |method: &str, variant: &str| {
            let mut v = per_seed[&(env.clone(), fs.clone(), method.to_string(), variant.to_string(), m)].clone();
            v.sort_by_key(|(seed, _)| *seed);
            v
        };
        let (a, b) = (seeds("Calibrated Features", "frozen"), seeds(&method, "fine-tuned"));
        assert_eq!(a.iter().map(|x| x.0).collect::<Vec<_>>(), b.iter().map(|x| x.0).collect::<Vec<_>>());
        assert_eq!(a.len(), 6, "6 seeds");
        let diffs: Vec<f64> = a.iter().zip(&b).map(|(x, y)| x.1 - y.1).collect();
        let (_, lo, hi) = attune_study::stats::mean_ci95(&diffs).unwrap();
        intervals_above_zero &= lo > 0.0;
        let expected = vec![
            row[0].clone(),
            fs.clone(),
            m.to_string(),
            format!("{ours:.3}"),
            format!("{best:.3} ({method})"),
            format!("{:+.3}", ours - best),
            format!("[{lo:+.3}, {hi:+.3}]"),
        ];
        assert_eq!(row, &expected, "docs/results.md's {name} table, {env} {fs} at M_REW {m}");
        wins += usize::from(m <= 10 && ours > best);
    }
    let page = std::fs::read_to_string(root.join("docs/results.md")).unwrap();
    let end = format!("<!-- /{name} -->");
    let after = &page[page.find(&end).unwrap() + end.len()..];
    let quoted = format!("Calibrated features beat the best baseline in {wins} of 24 cells at M_REW = 5 and 10.");
    assert!(after.trim_start().starts_with(&quoted), "after the {name} table docs/results.md should say `{quoted}`");
    let above = "Every gap's 95%\ninterval over the 6 seeds (paired by seed, Student's t with 5 degrees of freedom) lies above 0.";
    assert!(
        intervals_above_zero && after.trim_start()[quoted.len()..].trim_start().starts_with(above),
        "{name}: {above}"
    );
}

/// Checks the induced-trajectory table `name` of docs/results.md (M_REW = 10, mean over seeds;
/// ours frozen, the baselines fine-tuned) against `csv`.
fn trajectory_table_is(name: &str, csv: &str) {
    let text = std::fs::read_to_string(common::repo().join(csv)).unwrap();
    let mut cells: std::collections::BTreeMap<(String, String, String), Vec<(u64, f64)>> = Default::default();
    let mut reader = csv::Reader::from_reader(text.as_bytes());
    for record in reader.records() {
        let f = record.unwrap();
        let ours = &f[3] == "Calibrated Features";
        let variant_shown = if ours { "frozen" } else { "fine-tuned" };
        if &f[7] == "trajectory_reward" && &f[6] == "10" && &f[4] == variant_shown {
            cells
                .entry((f[0].to_string(), f[2].to_string(), f[3].to_string()))
                .or_default()
                .push((f[5].parse::<u64>().unwrap(), f[8].parse::<f64>().unwrap()));
        }
    }
    for v in cells.values_mut() {
        v.sort_by_key(|p| p.0);
    }
    let methods =
        ["Calibrated Features", "JointPref (10)", "JointPref (25)", "JointPref (50)", "SinglePref", "RandomInit"];
    let rows = results_table(name);
    assert_eq!(rows.len(), 12, "3 environments x 4 feature sets");
    let mut above = 0;
    for row in &rows {
        let env = env_of(&row[0]);
        let seeds = |method: &str| &cells[&(env.to_string(), row[1].clone(), method.to_string())];
        let mean = |method: &str| seeds(method).iter().map(|p| p.1).sum::<f64>() / seeds(method).len() as f64;
        for (k, method) in methods.iter().enumerate() {
            assert_eq!(row[2 + k], format!("{:.3}", mean(method)), "{name}: {} {} {method}", row[0], row[1]);
        }
        // the gap over the best baseline by mean, paired by seed, with its 95% interval
        let best = methods[1..].iter().max_by(|a, b| mean(a).total_cmp(&mean(b))).unwrap();
        let gaps: Vec<f64> = seeds(methods[0])
            .iter()
            .zip(seeds(best))
            .map(|(a, b)| {
                assert_eq!(a.0, b.0, "paired by seed");
                a.1 - b.1
            })
            .collect();
        let (g, lo, hi) = attune_study::stats::mean_ci95(&gaps).unwrap();
        assert_eq!(row[8], format!("{g:+.3} [{lo:+.3}, {hi:+.3}]"), "{name}: {} {} gap", row[0], row[1]);
        above += usize::from(lo > 0.0);
    }
    let page = std::fs::read_to_string(common::repo().join("docs/results.md")).unwrap();
    let end = format!("<!-- /{name} -->");
    let after = page[page.find(&end).unwrap() + end.len()..].trim_start();
    let quoted = format!("The gap's 95% interval over seeds lies above 0 in {above} of 12 cells");
    assert!(after.starts_with(&quoted), "after the {name} table docs/results.md should say `{quoted}`");
}

#[test]
fn freezing_is_better_for_calibrated_features_and_fine_tuning_for_the_baselines_as_said() {
    let root = common::repo();
    let page = std::fs::read_to_string(root.join("docs/results.md")).unwrap();
    assert!(page.contains("freezing is better for calibrated features, fine-tuning\nfor the baselines"));
    for csv in ["docs/results/perfect/results.csv", "docs/results/beta20/results.csv"] {
        let means = accuracy_means(&std::fs::read_to_string(root.join(csv)).unwrap());
        let (mut ours, mut theirs) = ((0, 0), (0, 0));
        for ((env, fs, method, variant, m), &frozen) in &means {
            if variant != "frozen" || *m == 0 {
                continue;
            }
            let tuned = means[&(env.clone(), fs.clone(), method.clone(), "fine-tuned".to_string(), *m)];
            let tally = if method == "Calibrated Features" { &mut ours } else { &mut theirs };
            *tally = (tally.0 + usize::from(frozen > tuned), tally.1 + 1);
        }
        assert_eq!(ours.0, ours.1, "{csv}: frozen calibrated features beat fine-tuned ones in every cell");
        assert!(theirs.0 * 10 <= theirs.1, "{csv}: frozen baselines win {} of {} cells", theirs.0, theirs.1);
    }
}

#[test]
fn the_trajectory_tables_are_the_csvs() {
    trajectory_table_is("trajectory", "docs/results/perfect/results.csv");
    trajectory_table_is("beta20-trajectory", "docs/results/beta20/results.csv");
}

#[test]
fn the_headline_accuracy_tables_are_the_csvs() {
    accuracy_table_is("headline", "docs/results/perfect/results.csv");
    accuracy_table_is("beta20-accuracy", "docs/results/beta20/results.csv");
}

#[test]
fn the_beta_20_gaps_are_the_csvs_and_do_not_shrink() {
    let root = common::repo();
    // per M_REW: calibrated (frozen) minus the best fine-tuned baseline, in every (env, feature set)
    let gaps = |path: &str| -> std::collections::BTreeMap<usize, Vec<f64>> {
        let means = accuracy_means(&std::fs::read_to_string(root.join(path)).unwrap());
        let cells: std::collections::BTreeSet<(String, String)> =
            means.keys().map(|(e, fs, ..)| (e.clone(), fs.clone())).collect();
        [5usize, 10, 50]
            .into_iter()
            .map(|m| {
                let g = cells
                    .iter()
                    .map(|(env, fs)| {
                        let ours = means[&(env.clone(), fs.clone(), "Calibrated Features".into(), "frozen".into(), m)];
                        let best = means
                            .iter()
                            .filter(|((e, f, method, variant, at), _)| {
                                e == env
                                    && f == fs
                                    && method != "Calibrated Features"
                                    && variant == "fine-tuned"
                                    && *at == m
                            })
                            .map(|(_, &v)| v)
                            .fold(f64::MIN, f64::max);
                        ours - best
                    })
                    .collect();
                (m, g)
            })
            .collect()
    };
    let (perfect, noisy) = (gaps("docs/results/perfect/results.csv"), gaps("docs/results/beta20/results.csv"));
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let mut expected = Vec::new();
    for (human, g) in [("perfect", &perfect), ("beta = 20", &noisy)] {
        for (m, v) in g {
            let (lo, hi) = v.iter().fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
            expected.push(vec![
                "all".to_string(),
                human.to_string(),
                m.to_string(),
                format!("{:+.3}", mean(v)),
                format!("{lo:+.3}"),
                format!("{hi:+.3}"),
            ]);
        }
    }
    assert_eq!(results_table("beta20-gaps"), expected);
    // the words: above the best baseline in every cell; the mean gap the same at 5 (to 0.005) and
    // larger at 10 and 50
    assert!(noisy.values().flatten().all(|&g| g > 0.0), "calibrated features above the best baseline everywhere");
    assert!((mean(&noisy[&5]) - mean(&perfect[&5])).abs() < 0.005);
    assert!(mean(&noisy[&10]) > mean(&perfect[&10]) && mean(&noisy[&50]) > mean(&perfect[&50]));
}

/// Mean over seeds per (env, epsilon, representation, m), from a representation.csv.
fn representation_means(path: &str) -> std::collections::BTreeMap<(String, String, String, usize), f64> {
    let text = std::fs::read_to_string(common::repo().join(path)).unwrap();
    let mut cells: std::collections::BTreeMap<(String, String, String, usize), Vec<f64>> = Default::default();
    let mut reader = csv::Reader::from_reader(text.as_bytes());
    for record in reader.records() {
        let f = record.unwrap();
        let key = (f[0].to_string(), f[1].to_string(), f[2].to_string(), f[5].parse().unwrap());
        cells.entry(key).or_default().push(f[6].parse().unwrap());
    }
    cells.into_iter().map(|(k, v)| (k, v.iter().sum::<f64>() / v.len() as f64)).collect()
}

/// The text between `<!-- NAME: ... -->` and `<!-- /NAME -->` in docs/results.md.
fn marked(name: &str) -> String {
    let page = std::fs::read_to_string(common::repo().join("docs/results.md")).unwrap();
    let start = page.find(&format!("<!-- {name}: ")).unwrap_or_else(|| panic!("the {name} start marker"));
    let end =
        page[start..].find(&format!("<!-- /{name} -->")).unwrap_or_else(|| panic!("the {name} end marker")) + start;
    page[start..end].split_whitespace().collect::<Vec<_>>().join(" ")
}

#[test]
fn the_epsilon_sweeps_spreads_are_the_csvs() {
    let means = representation_means("docs/results/epsilon/representation.csv");
    let spread = |calibrated: bool, ms: &[usize]| -> f64 {
        let mut worst = 0.0f64;
        let reps: std::collections::BTreeSet<&String> = means.keys().map(|k| &k.2).collect();
        for rep in reps.into_iter().filter(|r| r.starts_with("calibrated") == calibrated) {
            for &m in ms {
                let v: Vec<f64> = means.iter().filter(|(k, _)| &k.2 == rep && k.3 == m).map(|(_, &v)| v).collect();
                assert_eq!(v.len(), 3, "{rep} at {m}: three thresholds");
                let (lo, hi) = v.iter().fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
                worst = worst.max(hi - lo);
            }
        }
        worst
    };
    let quoted = format!(
        "MSE by at most {:.4} and a baseline's training-reward accuracy by at most {:.3}.",
        spread(true, &[100]),
        spread(false, &[100, 300])
    );
    assert!(marked("epsilon").contains(&quoted), "docs/results.md should say `{quoted}`");
}

#[test]
fn the_representation_curves_agree_with_the_headline_curves() {
    // at the experiment's epsilon the sweep draws the experiment's queries: the same points
    let curves = std::fs::read_to_string(common::repo().join("docs/results/perfect/curves.csv")).unwrap();
    let mut headline: std::collections::BTreeMap<(String, String, String, String), String> = Default::default();
    for line in curves.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        headline.insert((f[0].into(), f[1].into(), f[2].into(), f[3].into()), f[4].into());
    }
    for path in ["docs/results/epsilon/representation.csv", "docs/results/representation/representation.csv"] {
        let text = std::fs::read_to_string(common::repo().join(path)).unwrap();
        let mut checked = 0;
        for line in text.lines().skip(1) {
            let f: Vec<&str> = line.split(',').collect();
            let Some(feature) = f[2].strip_prefix("calibrated ") else { continue };
            if f[1] != "0.01" {
                continue;
            }
            let at = (f[0].to_string(), feature.to_string(), f[4].to_string(), f[5].to_string());
            assert_eq!(headline.get(&at), Some(&f[6].to_string()), "{path}: {feature}, seed {}, M = {}", f[4], f[5]);
            checked += 1;
        }
        let envs = if path.contains("epsilon") { 1 } else { 3 };
        assert_eq!(checked, envs * 3 * 6 * 6, "{path}: 3 features x 6 seeds x 6 query counts per environment");
    }
}

#[test]
fn the_baselines_curve_ranges_quoted_are_the_csvs() {
    let means = representation_means("docs/results/representation/representation.csv");
    let range = |m: usize| -> (f64, f64) {
        means
            .iter()
            .filter(|(k, _)| !k.2.starts_with("calibrated") && k.3 == m)
            .fold((f64::MAX, f64::MIN), |(a, b), (_, &v)| (a.min(v), b.max(v)))
    };
    let ((a, b), (c, d)) = (range(100), range(300));
    let quoted = format!(
        "After 100 pre-training queries the baselines' training heads order {a:.2}-{b:.2} of the test pairs as their training rewards do; after 300, {c:.2}-{d:.2}."
    );
    assert!(marked("baselines").contains(&quoted), "docs/results.md should say `{quoted}`");
    let page = std::fs::read_to_string(common::repo().join("docs/results.md")).unwrap();
    assert!(page.contains(&format!("only {a:.2}-{b:.2} training-reward accuracy")), "the reasons quote the same range");
}

/// The tables docs/analysis.md shows, from an analysis (the JSON `attune analyze` writes).
fn analysis_tables(a: &serde_json::Value) -> std::collections::BTreeMap<&'static str, String> {
    let f = |v: &serde_json::Value, d: usize| v.as_f64().map_or("-".to_string(), |x| format!("{x:.d$}"));
    let mut out = std::collections::BTreeMap::new();
    let mut anova = String::from(
        "| effect | df | F | p | p (Greenhouse-Geisser) | partial eta squared | generalised eta squared | Mauchly's W (p) |\n|---|---|---|---|---|---|---|---|\n",
    );
    for e in a["two_way_anova"]["effects"].as_array().unwrap() {
        let mauchly = if e["mauchly"].is_null() {
            "-".to_string()
        } else {
            format!("{} ({})", f(&e["mauchly"]["w"], 3), f(&e["mauchly"]["p"], 3))
        };
        anova += &format!(
            "| {} | {}, {} | {} | {} | {} | {} | {} | {mauchly} |\n",
            e["effect"].as_str().unwrap(),
            f(&e["df1"], 0),
            f(&e["df2"], 0),
            f(&e["f"], 2),
            f(&e["p"], 4),
            f(&e["p_gg"], 4),
            f(&e["partial_eta_squared"], 3),
            f(&e["generalized_eta_squared"], 3)
        );
    }
    out.insert("anova", anova);
    // The paper's F, its printed effect size, and the partial eta squared its F implies
    // (F df1 / (F df1 + df2)), beside attune's two kinds.
    let paper = [
        ("feature", 0.09, 1.0, 11.0, "0.0005"),
        ("query_count", 19.49, 3.0, 33.0, "0.427"),
        ("feature:query_count", 1.33, 3.0, 33.0, "0.0333"),
    ];
    let mut sizes = String::from(
        "| effect | paper: F | paper: printed eta squared | paper: partial eta squared from its F | attune: partial | attune: generalised |\n|---|---|---|---|---|---|\n",
    );
    for ((name, f_paper, df1, df2, printed), e) in paper.iter().zip(a["two_way_anova"]["effects"].as_array().unwrap()) {
        assert_eq!(e["effect"], *name);
        sizes += &format!(
            "| {name} | F({df1}, {df2}) = {f_paper} | {printed} | {:.3} | {} | {} |\n",
            f_paper * df1 / (f_paper * df1 + df2),
            f(&e["partial_eta_squared"], 3),
            f(&e["generalized_eta_squared"], 3)
        );
    }
    out.insert("effect-sizes", sizes);
    let m = &a["nasa_tlx_mean"];
    let subscales = ["Mental demand", "Physical demand", "Temporal demand", "Performance", "Effort", "Frustration"];
    let sample = |v: &serde_json::Value| format!("{} ({})", f(&v["mean"], 1), f(&v["sd"], 1));
    out.insert(
        "nasa-tlx-mean",
        format!(
            "| | raw NASA-TLX | mental | physical | temporal | performance | effort | frustration |\n|---|---|---|---|---|---|---|---|\n\
             | attune (simulated, modelled) | {} | {} |\n\
             | the paper | - | 8.0 (5.1) | 1.8 (1.9) | 9.6 (4.2) | 13.8 (3.3) | 8.0 (4.9) | 4.1 (3.6) |\n",
            sample(&m["raw"]),
            subscales.iter().map(|n| sample(&m["subscales"][*n])).collect::<Vec<_>>().join(" | ")
        ),
    );
    let mut times = String::from("| round | participants | minutes, mean (SD) |\n|---|---|---|\n");
    for r in a["time_per_round"].as_array().unwrap() {
        times += &format!(
            "| {} | {} | {} ({}) |\n",
            r["round"].as_str().unwrap(),
            r["n"],
            f(&r["mean_minutes"], 3),
            f(&r["sd_minutes"], 3)
        );
    }
    out.insert("time-per-round", times);
    let p = |v: &serde_json::Value| match v.as_f64() {
        Some(x) if x < 1e-4 => "< 0.0001".to_string(),
        _ => f(v, 4),
    };
    let test = |x: &serde_json::Value| format!("{} | {} | {}", f(&x["chi2"], 2), f(&x["df"], 0), p(&x["p"]));
    let mut friedman = String::from("| ranks of | chi-squared | df | p |\n|---|---|---|---|\n");
    for r in a["rounds"].as_array().unwrap() {
        friedman += &format!("| {} | {} |\n", r["round"].as_str().unwrap(), test(&r["ranking_friedman"]));
    }
    friedman += &format!("| both experimental rounds (mean rank per model) | {} |\n", test(&a["ranking_friedman"]));
    out.insert("friedman", friedman);
    let mut posthoc = String::from("| a | b | t | p | p (Bonferroni) |\n|---|---|---|---|---|\n");
    for t in a["posthoc"].as_array().unwrap() {
        posthoc += &format!(
            "| {} | {} | {} | {} | {} |\n",
            t["a"].as_str().unwrap(),
            t["b"].as_str().unwrap(),
            f(&t["t"], 2),
            f(&t["p"], 4),
            f(&t["p_bonferroni"], 4)
        );
    }
    out.insert("posthoc", posthoc);
    let mut models =
        String::from("| round | model | composite score, mean (SD) | rank, mean (SD) |\n|---|---|---|---|\n");
    let mut tlx = String::from(
        "| round | SUS, mean (SD) | raw NASA-TLX | mental | physical | temporal | performance | effort | frustration |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in a["rounds"].as_array().unwrap() {
        let round = r["round"].as_str().unwrap();
        for m in r["models"].as_array().unwrap() {
            let m = m.as_str().unwrap();
            let (c, k) = (&r["composite"][m], &r["ranking"][m]);
            models += &format!(
                "| {round} | {m} | {} ({}) | {} ({}) |\n",
                f(&c["mean"], 2),
                f(&c["sd"], 2),
                f(&k["mean"], 2),
                f(&k["sd"], 2)
            );
        }
        if r["sus"]["summary"]["n"].as_u64().unwrap_or(0) > 0 {
            let s = &r["nasa_tlx_subscales"];
            let sub = |name: &str| format!("{} ({})", f(&s[name]["mean"], 1), f(&s[name]["sd"], 1));
            tlx += &format!(
                "| {round} | {} ({}) | {} ({}) | {} | {} | {} | {} | {} | {} |\n",
                f(&r["sus"]["summary"]["mean"], 1),
                f(&r["sus"]["summary"]["sd"], 1),
                f(&r["nasa_tlx_raw"]["summary"]["mean"], 1),
                f(&r["nasa_tlx_raw"]["summary"]["sd"], 1),
                sub("Mental demand"),
                sub("Physical demand"),
                sub("Temporal demand"),
                sub("Performance"),
                sub("Effort"),
                sub("Frustration")
            );
        }
    }
    out.insert("models", models);
    out.insert("questionnaires", tlx);
    out
}

#[test]
fn the_simulated_study_analysis_is_its_bundles() {
    let root = common::repo();
    let dir = root.join("docs/analysis");
    // the committed analysis and Figure 6 are what `attune analyze` makes of the committed bundle
    let scratch = tempfile::tempdir().unwrap();
    let (json, svg) = (scratch.path().join("analysis.json"), scratch.path().join("figure-6.svg"));
    let run = common::attune()
        .arg("analyze")
        .arg(dir.join("bundle.zip"))
        .arg("--out")
        .arg(&json)
        .arg("--figure")
        .arg(&svg)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let committed = std::fs::read_to_string(dir.join("analysis.json")).unwrap();
    assert_eq!(std::fs::read_to_string(&json).unwrap(), committed, "docs/analysis/analysis.json is the bundle's");
    assert_eq!(std::fs::read(&svg).unwrap(), std::fs::read(dir.join("figure-6.svg")).unwrap());
    // and the page's tables are the analysis's
    let analysis: serde_json::Value = serde_json::from_str(&committed).unwrap();
    assert_eq!(analysis["participants"], 12);
    let page = std::fs::read_to_string(root.join("docs/analysis.md")).unwrap();
    for (name, table) in analysis_tables(&analysis) {
        let start = page
            .find(&format!("<!-- {name}: docs/analysis/analysis.json -->\n"))
            .unwrap_or_else(|| panic!("{name} start marker"));
        let body = &page[start..];
        let body = &body[body.find('\n').unwrap() + 1..];
        let end = body.find(&format!("<!-- /{name} -->")).unwrap_or_else(|| panic!("{name} end marker"));
        assert_eq!(&body[..end], table, "docs/analysis.md's {name} table should read:\n{table}");
    }
    // and so are the numbers its words quote
    let q = &analysis["two_way_anova"]["effects"][1];
    let f = |v: &serde_json::Value| v.as_f64().unwrap();
    let effect = format!(
        "F(3, 33) = {:.2}, Greenhouse-Geisser p = {:.4},\npartial eta squared {:.3}, generalised {:.3}",
        f(&q["f"]),
        f(&q["p_gg"]),
        f(&q["partial_eta_squared"]),
        f(&q["generalized_eta_squared"])
    );
    assert!(page.contains(&effect), "docs/analysis.md should say `{effect}`");
    let range = |base: bool| -> String {
        let v: Vec<f64> = ["human", "stove"]
            .iter()
            .flat_map(|round| {
                let r = analysis["rounds"].as_array().unwrap().iter().find(|r| r["round"] == *round).unwrap();
                r["composite"]
                    .as_object()
                    .unwrap()
                    .iter()
                    .filter(|(m, _)| (*m == "base") == base)
                    .map(|(_, s)| f(&s["mean"]))
                    .collect::<Vec<_>>()
            })
            .collect();
        let (lo, hi) = v.iter().fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        format!("{lo:.2}-{hi:.2}")
    };
    let quoted = format!("(composite {} against {} below)", range(true), range(false));
    assert!(
        page.split_whitespace().collect::<Vec<_>>().join(" ").contains(&quoted),
        "docs/analysis.md should say `{quoted}`"
    );
}

/// The rows of the table `page` (under docs/) holds between `<!-- NAME: ... -->` and
/// `<!-- /NAME -->`, header and rule left out.
fn table_in(page: &str, name: &str) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(common::repo().join("docs").join(page)).unwrap();
    let start = text.find(&format!("<!-- {name}: ")).unwrap_or_else(|| panic!("{page}: the {name} table"));
    let end = text[start..].find(&format!("<!-- /{name} -->")).unwrap_or_else(|| panic!("its end")) + start;
    text[start..end]
        .lines()
        .filter(|l| {
            l.starts_with("| ")
                && !l.starts_with("| env")
                && !l.starts_with("| rationality")
                && !l.starts_with("| scenario |")
        })
        .map(|l| l.trim_matches('|').split('|').map(|c| c.trim().to_string()).collect())
        .collect()
}

/// docs/results/active's CSVs, by cell: curves as (rationality, env, feature, selection, M) ->
/// [(seed, MSE, Spearman)], rewards as (rationality, env, feature, selection, queries, M_REW) ->
/// [(seed, accuracy)], both in seed order.
struct ActiveResults {
    /// (env, feature) in the order curves.csv lists them (the environments' own order).
    features: Vec<(String, String)>,
    curves: std::collections::BTreeMap<CurveCell, Vec<(u64, f64, f64)>>,
    rewards: std::collections::BTreeMap<RewardCell, Vec<(u64, f64)>>,
}

/// (rationality, env, feature, selection, M).
type CurveCell = (String, String, String, String, usize);
/// (rationality, env, feature, selection, queries, M_REW).
type RewardCell = (String, String, String, String, usize, usize);

/// The query counts of the curves, the reference M and the reach limit (60 of 100).
const ACTIVE_M: [usize; 8] = [10, 20, 30, 40, 50, 60, 80, 100];

impl ActiveResults {
    fn load() -> ActiveResults {
        let dir = common::repo().join("docs/results/active");
        let csv = std::fs::read_to_string(dir.join("curves.csv")).unwrap();
        let mut lines = csv.lines();
        assert_eq!(lines.next(), Some("rationality,env,feature,selection,seed,m,mse,spearman,fitted_mse"));
        let mut curves: std::collections::BTreeMap<_, Vec<(u64, f64, f64)>> = Default::default();
        let mut features: Vec<(String, String)> = Vec::new();
        for line in lines {
            let f: Vec<&str> = line.split(',').collect();
            if !features.contains(&(f[1].to_string(), f[2].to_string())) {
                features.push((f[1].to_string(), f[2].to_string()));
            }
            let key = (f[0].to_string(), f[1].to_string(), f[2].to_string(), f[3].to_string(), f[5].parse().unwrap());
            let (mse, spearman, fitted): (f64, f64, f64) =
                (f[6].parse().unwrap(), f[7].parse().unwrap(), f[8].parse().unwrap());
            assert!(fitted <= mse + 1e-12 && (-1.0..=1.0).contains(&spearman), "{line}");
            curves.entry(key).or_default().push((f[4].parse().unwrap(), mse, spearman));
        }
        let csv = std::fs::read_to_string(dir.join("rewards.csv")).unwrap();
        let mut lines = csv.lines();
        assert_eq!(lines.next(), Some("rationality,env,feature,selection,queries,seed,m_rew,accuracy"));
        let mut rewards: std::collections::BTreeMap<_, Vec<(u64, f64)>> = Default::default();
        for line in lines {
            let f: Vec<&str> = line.split(',').collect();
            let key = (
                f[0].to_string(),
                f[1].to_string(),
                f[2].to_string(),
                f[3].to_string(),
                f[4].parse().unwrap(),
                f[6].parse().unwrap(),
            );
            rewards.entry(key).or_default().push((f[5].parse().unwrap(), f[7].parse().unwrap()));
        }
        for v in curves.values_mut() {
            v.sort_by_key(|x| x.0);
        }
        for v in rewards.values_mut() {
            v.sort_by_key(|x| x.0);
        }
        assert!(curves.values().all(|v| v.len() == 6), "6 seeds in every curve cell");
        assert!(rewards.values().all(|v| v.len() == 6), "6 seeds in every reward cell");
        ActiveResults { features, curves, rewards }
    }

    fn features(&self) -> Vec<(String, String)> {
        self.features.clone()
    }

    fn strategies(&self) -> Vec<String> {
        let order = ["disagreement", "information", "deep_bald", "epig", "epig_diverse", "epig_mixed", "epig_context"];
        order.iter().filter(|s| self.curves.keys().any(|k| k.3 == **s)).map(|s| s.to_string()).collect()
    }

    /// One cell's values over seeds: MSE (`spearman` false) or Spearman.
    fn values(&self, r: &str, e: &str, f: &str, s: &str, m: usize, spearman: bool) -> Vec<(u64, f64)> {
        self.curves[&(r.into(), e.into(), f.into(), s.into(), m)]
            .iter()
            .map(|&(seed, mse, sp)| (seed, if spearman { sp } else { mse }))
            .collect()
    }

    fn mean(&self, r: &str, e: &str, f: &str, s: &str, m: usize, spearman: bool) -> f64 {
        let v = self.values(r, e, f, s, m, spearman);
        v.iter().map(|x| x.1).sum::<f64>() / v.len() as f64
    }

    /// Per-seed differences `s - uniform`.
    fn paired(&self, r: &str, e: &str, f: &str, s: &str, m: usize, spearman: bool) -> Vec<f64> {
        let u = self.values(r, e, f, "uniform", m, spearman);
        let v = self.values(r, e, f, s, m, spearman);
        assert!(u.iter().zip(&v).all(|(a, b)| a.0 == b.0), "the same seeds");
        v.iter().zip(&u).map(|(a, b)| a.1 - b.1).collect()
    }

    /// Queries to reach uniform's 100-query mean, on the mean curve (as a rising quality).
    fn reach(&self, r: &str, e: &str, f: &str, s: &str, spearman: bool) -> Option<f64> {
        let sign = if spearman { 1.0 } else { -1.0 };
        let target = sign * self.mean(r, e, f, "uniform", 100, spearman);
        let curve: Vec<(usize, f64)> =
            ACTIVE_M.iter().map(|&m| (m, sign * self.mean(r, e, f, s, m, spearman))).collect();
        attune_learn::queries_to_reach(&curve, target)
    }

    fn reward(&self, r: &str, e: &str, f: &str, s: &str, q: usize, m_rew: usize) -> Vec<(u64, f64)> {
        self.rewards[&(r.into(), e.into(), f.into(), s.into(), q, m_rew)].clone()
    }

    /// Per-seed reward accuracy of `s` at 50 queries less uniform's at `q`.
    fn reward_paired(&self, r: &str, e: &str, f: &str, s: &str, q: usize, m_rew: usize) -> Vec<f64> {
        let u = self.reward(r, e, f, "uniform", q, m_rew);
        self.reward(r, e, f, s, 50, m_rew).iter().zip(&u).map(|(a, b)| a.1 - b.1).collect()
    }
}

/// A table of docs/active.md without its header row (whose first cell names a column).
fn active_table(name: &str) -> Vec<Vec<String>> {
    table_in("active.md", name).into_iter().filter(|row| row[0] != "selection" && row[0] != "round").collect()
}

/// -1 worse than uniform beyond the 95% interval, 1 better, 0 within (`rising`: higher is better).
fn active_verdict(d: &[f64], rising: bool) -> i32 {
    let (_, lo, hi) = attune_study::stats::mean_ci95(d).unwrap();
    let (lo, hi) = if rising { (lo, hi) } else { (-hi, -lo) };
    if lo > 0.0 {
        1
    } else if hi < 0.0 {
        -1
    } else {
        0
    }
}

fn active_ci(d: &[f64], digits: usize) -> String {
    let (m, lo, hi) = attune_study::stats::mean_ci95(d).unwrap();
    format!("{m:+.digits$} [{lo:+.digits$}, {hi:+.digits$}]")
}

/// The best strategy as docs/active.md names it: `best = "NAME"` in its first code block line.
fn active_best(page: &str) -> String {
    page.split("Best strategy by the targets: `")
        .nth(1)
        .and_then(|t| t.split('`').next())
        .expect("the best strategy")
        .to_string()
}

#[test]
fn the_active_selection_tables_are_its_csvs() {
    let res = ActiveResults::load();
    let page = std::fs::read_to_string(common::repo().join("docs/active.md")).unwrap();
    let strategies = res.strategies();
    let features = res.features();
    assert_eq!((strategies.len(), features.len()), (7, 9));
    let mut keys: Vec<((usize, usize, usize), String)> = Vec::new();
    for r in ["perfect", "20"] {
        // targets: reach within 60 on each measure, worse at some M, rewards as good / worse
        let targets = active_table(&format!("targets-{r}"));
        assert_eq!(targets.len(), strategies.len(), "{r}");
        for (row, s) in targets.iter().zip(&strategies) {
            assert_eq!(&row[0], s);
            let within = |e: &str, f: &str, sp| res.reach(r, e, f, s, sp).is_some_and(|q| q <= 60.0);
            let count = |p: &dyn Fn(&str, &str) -> bool| features.iter().filter(|(e, f)| p(e, f)).count();
            let both = count(&|e, f| within(e, f, true) && within(e, f, false));
            let worse = count(&|e, f| {
                ACTIVE_M.iter().any(|&m| {
                    active_verdict(&res.paired(r, e, f, s, m, false), false) == -1
                        || active_verdict(&res.paired(r, e, f, s, m, true), true) == -1
                })
            });
            let cells: Vec<(String, String)> =
                features.iter().flat_map(|(e, f)| [5, 10].map(|m| (format!("{e}/{f}"), m.to_string()))).collect();
            let reward_d: Vec<Vec<f64>> =
                features.iter().flat_map(|(e, f)| [5, 10].map(|m| res.reward_paired(r, e, f, s, 100, m))).collect();
            assert_eq!(cells.len(), reward_d.len());
            let as_good = reward_d.iter().filter(|d| d.iter().sum::<f64>() >= 0.0).count();
            let rewards_worse = reward_d.iter().filter(|d| active_verdict(d, true) == -1).count();
            let expected = [
                count(&|e, f| within(e, f, true)),
                count(&|e, f| within(e, f, false)),
                both,
                worse,
                as_good,
                rewards_worse,
            ]
            .map(|n| n.to_string());
            assert_eq!(&row[1..], &expected[..], "targets-{r}: {s}");
            if keys.iter().all(|k| &k.1 != s) {
                keys.push(((0, 0, 0), s.clone()));
            }
            let k = keys.iter_mut().find(|k| &k.1 == s).unwrap();
            k.0 = (k.0.0 + both, k.0.1 + worse, k.0.2 + as_good);
        }
        // queries to reach uniform's 100-query Spearman / MSE
        let reach = active_table(&format!("reach-{r}"));
        assert_eq!(reach.len(), 9);
        for (row, (e, f)) in reach.iter().zip(&features) {
            assert_eq!((&row[0], &row[1]), (e, f));
            let uniform = format!(
                "{:.3} / {:.4}",
                res.mean(r, e, f, "uniform", 100, true),
                res.mean(r, e, f, "uniform", 100, false)
            );
            assert_eq!(row[2], uniform, "reach-{r} {e} {f}");
            for (k, s) in strategies.iter().enumerate() {
                let show = |q: Option<f64>| q.map_or(">100".to_string(), |q| format!("{q:.0}"));
                let cell = format!("{} / {}", show(res.reach(r, e, f, s, true)), show(res.reach(r, e, f, s, false)));
                assert_eq!(row[3 + k], cell, "reach-{r} {e} {f} {s}");
            }
        }
        // better / worse beyond the interval at equal M
        let equal = active_table(&format!("equal-{r}"));
        assert_eq!(equal.len(), 2 * strategies.len());
        for row in &equal {
            let spearman = row[1] == "Spearman";
            assert!(spearman || row[1] == "test MSE");
            for (k, &m) in ACTIVE_M.iter().enumerate() {
                let v: Vec<i32> = features
                    .iter()
                    .map(|(e, f)| active_verdict(&res.paired(r, e, f, &row[0], m, spearman), spearman))
                    .collect();
                let n = |x| v.iter().filter(|&&y| y == x).count();
                assert_eq!(row[2 + k], format!("{} / {}", n(1), n(-1)), "equal-{r} {row:?} at M {m}");
            }
        }
    }
    // the best strategy: most features reaching both, then fewest worse, then most reward cells
    let best = keys
        .iter()
        .filter(|k| k.0.0 > 0)
        .rev()
        .max_by_key(|k| (k.0.0, std::cmp::Reverse(k.0.1), k.0.2))
        .map(|k| k.1.clone())
        .unwrap_or_else(|| "uniform".into());
    assert_eq!(active_best(&page), best, "docs/active.md's best strategy");
    let protocol = std::fs::read_to_string(common::repo().join("studies/hri26-active.toml")).unwrap();
    let named: Vec<&str> =
        protocol.lines().filter_map(|l| l.strip_prefix("strategy = \"")).map(|l| l.trim_end_matches('"')).collect();
    assert_eq!(
        named,
        [best.as_str(), best.as_str()],
        "studies/hri26-active.toml runs the best strategy in both test rounds"
    );
    // the best strategy's paired differences at 50 and 100 queries, and its reward comparison
    for r in ["perfect", "20"] {
        let paired = active_table(&format!("paired-{r}"));
        assert_eq!(paired.len(), 9);
        for (row, (e, f)) in paired.iter().zip(&features) {
            let expected: Vec<String> = [50, 100]
                .into_iter()
                .flat_map(|m| {
                    [
                        active_ci(&res.paired(r, e, f, &best, m, true), 3),
                        active_ci(&res.paired(r, e, f, &best, m, false), 4),
                    ]
                })
                .collect();
            assert_eq!(&row[2..], &expected[..], "paired-{r} {e} {f}");
        }
        let rewards = active_table(&format!("reward-paired-{r}"));
        assert_eq!(rewards.len(), 18);
        for row in &rewards {
            let (e, f, m): (&str, &str, usize) = (&row[0], &row[1], row[2].parse().unwrap());
            let expected = [
                active_ci(&res.reward_paired(r, e, f, &best, 50, m), 3),
                active_ci(&res.reward_paired(r, e, f, &best, 100, m), 3),
            ];
            assert_eq!(&row[3..], &expected[..], "reward-paired-{r} {e} {f} {m}");
        }
    }
    let rewards = active_table("rewards-perfect");
    assert_eq!(rewards.len(), 18);
    for row in &rewards {
        let (e, f, m): (&str, &str, usize) = (&row[0], &row[1], row[2].parse().unwrap());
        let mean = |s: &str, q| {
            let v = res.reward("perfect", e, f, s, q, m);
            format!("{:.3}", v.iter().map(|x| x.1).sum::<f64>() / v.len() as f64)
        };
        let mut expected = vec![mean("uniform", 50), mean("uniform", 100)];
        expected.extend(strategies.iter().map(|s| mean(s, 50)));
        assert_eq!(&row[3..], &expected[..], "rewards-perfect {e} {f} {m}");
    }
}

/// Mean test MSE per (rationality, env, feature, selection, M) of the sweep before the field was
/// levelled (docs/results/active/before-level/curves.csv), with the per-seed values.
fn active_before() -> std::collections::BTreeMap<(String, String, String, String, usize), Vec<f64>> {
    let csv = std::fs::read_to_string(common::repo().join("docs/results/active/before-level/curves.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("rationality,env,feature,selection,seed,m,mse"));
    let mut cells: std::collections::BTreeMap<_, Vec<(u64, f64)>> = Default::default();
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        let key = (f[0].to_string(), f[1].to_string(), f[2].to_string(), f[3].to_string(), f[5].parse().unwrap());
        cells.entry(key).or_default().push((f[4].parse().unwrap(), f[6].parse().unwrap()));
    }
    cells
        .into_iter()
        .map(|(k, mut v)| {
            v.sort_by_key(|x| x.0);
            (k, v.into_iter().map(|x| x.1).collect())
        })
        .collect()
}

#[test]
fn the_active_sentences_are_its_csvs() {
    let res = ActiveResults::load();
    let before = active_before();
    let page = std::fs::read_to_string(common::repo().join("docs/active.md")).unwrap();
    let flat = page.split_whitespace().collect::<Vec<_>>().join(" ");
    let says = |quoted: String| assert!(flat.contains(&quoted), "docs/active.md should say `{quoted}`");
    let features = res.features();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    // the old spread at M = 10, and none on the level field
    let mut d: Vec<f64> = Vec::new();
    for (k, v) in &before {
        if k.3 != "uniform" && k.4 == 10 {
            let u = &before[&(k.0.clone(), k.1.clone(), k.2.clone(), "uniform".to_string(), 10)];
            d.extend(v.iter().zip(u).map(|(a, b)| a - b));
        }
    }
    let (m, sd) = attune_study::stats::mean_sd(&d).unwrap();
    assert!(m.is_finite());
    let (lo, hi) = d.iter().fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    says(format!("an SD of {sd:.4} (from {lo:+.3} to {hi:+.3},"));
    for (k, v) in &res.curves {
        if k.4 == 10 {
            assert_eq!(v, &res.curves[&(k.0.clone(), k.1.clone(), k.2.clone(), "uniform".to_string(), 10)], "{k:?}");
        }
    }
    says("on the level field it is 0 in every cell".into());
    // the scale in uniform Utensil point's error
    let fitted = |m: usize| {
        let csv = std::fs::read_to_string(common::repo().join("docs/results/active/curves.csv")).unwrap();
        let v: Vec<f64> = csv
            .lines()
            .filter(|l| l.starts_with("perfect,utensil,point,uniform,") && l.split(',').nth(5) == Some(&m.to_string()))
            .map(|l| l.split(',').nth(8).unwrap().parse().unwrap())
            .collect();
        mean(&v)
    };
    let (mse50, mse100) = (
        res.mean("perfect", "utensil", "point", "uniform", 50, false),
        res.mean("perfect", "utensil", "point", "uniform", 100, false),
    );
    says(format!(
        "has MSE {mse50:.4} and {mse100:.4} at 50 and 100 queries, but after the best monotone map {:.4} and {:.4}: more than half",
        fitted(50),
        fitted(100)
    ));
    assert!(fitted(100) < 0.5 * mse100);
    // `information` reaching uniform's 100-query MSE within 100, before and now
    let reach_before = |r: &str| {
        features
            .iter()
            .filter(|(e, f)| {
                let key = |s: &str, m: usize| (r.to_string(), e.clone(), f.clone(), s.to_string(), m);
                let curve: Vec<(usize, f64)> = [10, 25, 50, 100, 200, 300]
                    .into_iter()
                    .map(|m| (m, -mean(&before[&key("information", m)])))
                    .collect();
                attune_learn::queries_to_reach(&curve, -mean(&before[&key("uniform", 100)])).is_some_and(|q| q <= 100.0)
            })
            .count()
    };
    let reach_now = |r: &str| {
        features.iter().filter(|(e, f)| res.reach(r, e, f, "information", false).is_some_and(|q| q <= 100.0)).count()
    };
    says(format!(
        "within 100 queries on {} of 9 features with a perfect human and {} with beta 20; on the level field on {} and {}.",
        reach_before("perfect"),
        reach_before("20"),
        reach_now("perfect"),
        reach_now("20")
    ));
    // today's two strategies at equal queries
    let verdicts = |r: &str, s: &str, m: usize, spearman: bool| -> Vec<i32> {
        features.iter().map(|(e, f)| active_verdict(&res.paired(r, e, f, s, m, spearman), spearman)).collect()
    };
    let mut worst = 0;
    let mut better = Vec::new();
    for r in ["perfect", "20"] {
        for s in ["disagreement", "information"] {
            for m in ACTIVE_M {
                for sp in [false, true] {
                    worst = worst.max(verdicts(r, s, m, sp).iter().filter(|&&x| x == -1).count());
                }
                if m >= 50 {
                    better.push(verdicts(r, s, m, true).iter().filter(|&&x| x == 1).count());
                }
            }
        }
    }
    let worst = if worst == 1 { "1 feature".to_string() } else { format!("{worst} features") };
    says(format!(
        "beyond the 95% interval on more than {worst} at any M, and both are better on Spearman for {} to {} features at every M from 50 on",
        better.iter().min().unwrap(),
        better.iter().max().unwrap()
    ));
    // the sweep's time is the summary's
    let summary = std::fs::read_to_string(common::repo().join("docs/results/active/summary.md")).unwrap();
    let took = summary.split("` (").nth(1).and_then(|t| t.split(").").next()).unwrap();
    says(format!("beta 20 humans; {took};"));
    // the targets' sentences, from the targets tables
    let targets = |r: &str| -> Vec<(String, Vec<usize>)> {
        active_table(&format!("targets-{r}"))
            .into_iter()
            .map(|row| (row[0].clone(), row[1..].iter().map(|c| c.parse().unwrap()).collect()))
            .collect()
    };
    let (tp, t20) = (targets("perfect"), targets("20"));
    let most = |t: &[(String, Vec<usize>)]| t.iter().map(|x| x.1[2]).max().unwrap();
    says(format!(
        "at most {} of 9 features reach both within 60 queries with a perfect human, and {} with beta 20",
        most(&tp),
        most(&t20)
    ));
    let best = active_best(&page);
    let of = |t: &[(String, Vec<usize>)], s: &str| t.iter().find(|x| x.0 == s).unwrap().1.clone();
    let never: Vec<String> =
        tp.iter().filter(|x| x.1[3] == 0 && of(&t20, &x.0)[3] == 0).map(|x| format!("`{}`", x.0)).collect();
    let list = match never.split_last() {
        Some((last, [])) => last.clone(),
        Some((last, rest)) => format!("{} and {last}", rest.join(", ")),
        None => panic!("the page says some strategy meets the second target"),
    };
    if never.contains(&format!("`{best}`")) {
        says(format!("The second is met** by {list} (no feature worse"));
    } else {
        says(format!(
            "The second is met** by {list} (no feature worse beyond the interval at any M, with either human), not by `{best}` ({} with a perfect human, {} with beta 20)",
            of(&tp, &best)[3],
            of(&t20, &best)[3]
        ));
    }
    says(format!("in {} (perfect) and {} (beta 20) of 18 reward cells", of(&tp, &best)[4], of(&t20, &best)[4]));
    let above_50 = |r: &str| {
        features
            .iter()
            .flat_map(|(e, f)| [5, 10].map(|m| (e.clone(), f.clone(), m)))
            .filter(|(e, f, m)| {
                let a = res.reward(r, e, f, &best, 50, *m);
                let b = res.reward(r, e, f, "uniform", 50, *m);
                a.iter().zip(&b).map(|(x, y)| x.1 - y.1).sum::<f64>() > 0.0
            })
            .count()
    };
    says(format!("more accurate than over 50 uniform ones in {} and {} of 18", above_50("perfect"), above_50("20")));
    // what 50 more uniform queries give a reward
    let gains: Vec<f64> = features
        .iter()
        .flat_map(|(e, f)| [5, 10].map(|m| (e.clone(), f.clone(), m)))
        .map(|(e, f, m)| {
            let u = |q| mean(&res.reward("perfect", &e, &f, "uniform", q, m).iter().map(|x| x.1).collect::<Vec<_>>());
            u(100) - u(50)
        })
        .collect();
    let (lo, hi) = gains.iter().fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    says(format!("rises by {lo:.3} to {hi:.3} between 50 and 100 uniform queries"));
}

#[test]
fn the_personal_preference_table_is_its_csvs() {
    // (participant, round, model) -> (fit, group) of one study's walk
    let load = |name: &str| -> std::collections::BTreeMap<(String, String, String), (f64, String)> {
        let csv = std::fs::read_to_string(common::repo().join("docs/results/active/personal").join(name)).unwrap();
        let mut lines = csv.lines();
        assert_eq!(lines.next(), Some("participant,round,model,group,fit"));
        lines
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                ((f[0].into(), f[1].into(), f[2].into()), (f[4].parse().unwrap(), f[3].into()))
            })
            .collect()
    };
    let (uniform, active) = (load("hri26.csv"), load("hri26-active.csv"));
    let rows = active_table("personal");
    assert_eq!(rows.len(), 6);
    let mut sentence = Vec::new();
    for row in &rows {
        let (round, group) = (&row[0], &row[1]);
        let people: Vec<String> = uniform
            .iter()
            .filter(|(k, v)| &k.1 == round && k.2 == "100" && (group == "all" || &v.1 == group))
            .map(|(k, _)| k.0.clone())
            .collect();
        // the same people hold the same preference in both walks
        for p in &people {
            assert_eq!(
                uniform[&(p.clone(), round.clone(), "100".into())].1,
                active[&(p.clone(), round.clone(), "50".into())].1
            );
        }
        let mean = |d: &std::collections::BTreeMap<(String, String, String), (f64, String)>, m: &str| {
            format!(
                "{:.3}",
                people.iter().map(|p| d[&(p.clone(), round.clone(), m.to_string())].0).sum::<f64>()
                    / people.len() as f64
            )
        };
        let diffs: Vec<f64> = people
            .iter()
            .map(|p| {
                active[&(p.clone(), round.clone(), "50".into())].0
                    - uniform[&(p.clone(), round.clone(), "100".into())].0
            })
            .collect();
        let expected = [
            people.len().to_string(),
            mean(&uniform, "50"),
            mean(&uniform, "100"),
            mean(&active, "50"),
            mean(&active, "100"),
            active_ci(&diffs, 3),
        ];
        assert_eq!(&row[2..], &expected[..], "personal: {round} {group}");
        if group == "all" {
            assert!(
                diffs.iter().sum::<f64>() >= 0.0,
                "{round}: 50 active answers fit at least as well as 100 uniform ones"
            );
            sentence.push(format!("{round}: {}", expected[5]));
        }
    }
    let page = std::fs::read_to_string(common::repo().join("docs/active.md")).unwrap();
    let flat = page.split_whitespace().collect::<Vec<_>>().join(" ");
    let quoted = format!("on average in both rounds ({})", sentence.join("; "));
    assert!(flat.contains(&quoted), "docs/active.md should say `{quoted}`");
    // the choice times it quotes are BENCHMARKS.md's
    let bench = std::fs::read_to_string(common::repo().join("BENCHMARKS.md")).unwrap();
    let quoted = flat
        .split("(`attune bench choice`, [BENCHMARKS.md](../BENCHMARKS.md)): with `information`, ")
        .nth(1)
        .and_then(|t| t.split(" ms at the median").next())
        .unwrap();
    assert!(bench.contains(&format!("| information | {quoted} |")), "BENCHMARKS.md times information at {quoted} ms");
}

#[test]
fn the_crate_graph_is_the_one_documented() {
    use std::collections::{BTreeMap, BTreeSet};
    let root = common::repo();
    let page = std::fs::read_to_string(root.join("docs/architecture.md")).unwrap();
    let start =
        page.find("<!-- crates: server/*/Cargo.toml [dependencies] -->").expect("the crates table's start marker");
    let end = page.find("<!-- /crates -->").expect("its end marker");
    let mut documented = BTreeMap::new();
    for line in page[start..end].lines().filter(|l| l.starts_with("| `")) {
        let cells: Vec<&str> = line.trim_matches('|').split('|').map(str::trim).collect();
        let name = cells[0].split('`').nth(1).expect("a crate name in backticks").to_string();
        let uses: BTreeSet<String> =
            cells[2].split(", ").filter(|c| *c != "none").map(|c| c.trim_matches('`').to_string()).collect();
        documented.insert(name, uses);
    }
    let mut actual = BTreeMap::new();
    for dir in std::fs::read_dir(root.join("server")).unwrap() {
        let manifest = dir.unwrap().path().join("Cargo.toml");
        let Ok(text) = std::fs::read_to_string(&manifest) else { continue };
        let name = text
            .lines()
            .find_map(|l| l.strip_prefix("name = \""))
            .map(|n| n.trim_end_matches('"').to_string())
            .unwrap_or_else(|| panic!("{} names its package", manifest.display()));
        // the [dependencies] section only: what dev-dependencies pull in is not the crate's
        let deps = text.split("\n[dependencies]\n").nth(1).unwrap_or("").split("\n[").next().unwrap_or("");
        let uses: BTreeSet<String> = deps
            .lines()
            .filter_map(|l| l.split(['.', ' ', '=']).next())
            .filter(|d| d.starts_with("attune-"))
            .map(str::to_string)
            .collect();
        actual.insert(name, uses);
    }
    assert_eq!(documented, actual, "docs/architecture.md's crates table against server/*/Cargo.toml");
}

/// Robustness results by (scenario, env, arm, M_REW): (seed, accuracy) in seed order.
type RobustnessCells = std::collections::BTreeMap<(String, String, String, usize), Vec<(u64, f64)>>;

/// docs/results/robustness/results.csv by (scenario, env, arm, M_REW): (seed, accuracy) in seed
/// order.
fn robustness_cells() -> RobustnessCells {
    let csv = std::fs::read_to_string(common::repo().join("docs/results/robustness/results.csv")).unwrap();
    let mut cells = RobustnessCells::default();
    assert!(csv.starts_with("scenario,env,arm,seed,m_rew,reward_accuracy\n"));
    for record in csv::Reader::from_reader(csv.as_bytes()).records() {
        let f = record.unwrap();
        cells
            .entry((f[0].to_string(), f[1].to_string(), f[2].to_string(), f[4].parse().unwrap()))
            .or_default()
            .push((f[3].parse().unwrap(), f[5].parse().unwrap()));
    }
    for v in cells.values_mut() {
        v.sort_by_key(|p| p.0);
    }
    cells
}

fn is_baseline(arm: &str) -> bool {
    arm.starts_with("JointPref (") || arm == "SinglePref" || arm == "RandomInit"
}

/// The best baseline (highest mean over seeds) of a robustness cell.
fn robustness_best(cells: &RobustnessCells, s: &str, env: &str, m: usize) -> (String, f64) {
    cells
        .iter()
        .filter(|((sc, e, arm, mm), _)| sc == s && e == env && *mm == m && is_baseline(arm))
        .map(|((.., arm, _), v)| (arm.clone(), v.iter().map(|p| p.1).sum::<f64>() / v.len() as f64))
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap()
}

fn ci_text(values: &[f64], signed: bool) -> String {
    let (m, lo, hi) = attune_study::stats::mean_ci95(values).unwrap();
    if signed { format!("{m:+.3} [{lo:+.3}, {hi:+.3}]") } else { format!("{m:.3} [{lo:.3}, {hi:.3}]") }
}

#[test]
fn the_robustness_tables_are_results_csv() {
    let cells = robustness_cells();
    let seeds =
        |s: &str, env: &str, arm: &str, m: usize| cells[&(s.to_string(), env.to_string(), arm.to_string(), m)].clone();
    let vals = |v: Vec<(u64, f64)>| v.into_iter().map(|p| p.1).collect::<Vec<f64>>();
    let gaps = table_in("robustness.md", "gaps");
    assert!(!gaps.is_empty());
    for row in &gaps {
        let (s, env, m) = (row[0].as_str(), row[1].as_str(), row[2].parse::<usize>().unwrap());
        let (best, _) = robustness_best(&cells, s, env, m);
        let ours = seeds(s, env, "Calibrated Features", m);
        let theirs = seeds(s, env, &best, m);
        let gap: Vec<f64> = ours
            .iter()
            .zip(&theirs)
            .map(|(a, b)| {
                assert_eq!(a.0, b.0, "paired by seed");
                a.1 - b.1
            })
            .collect();
        let expected = vec![
            row[0].clone(),
            row[1].clone(),
            row[2].clone(),
            ci_text(&vals(ours), false),
            best,
            ci_text(&gap, true),
            ci_text(&vals(seeds(s, env, "Base features", m)), false),
            ci_text(&vals(seeds(s, env, "Ground-truth features", m)), false),
        ];
        assert_eq!(row, &expected, "docs/robustness.md's gaps row should read | {} |", expected.join(" | "));
    }
    let scenarios: std::collections::BTreeSet<&String> = cells.keys().map(|k| &k.0).collect();
    assert_eq!(gaps.len(), scenarios.len() * 3 * 3, "every scenario x environment x M_REW 5, 10, 50");

    let grid: std::collections::BTreeSet<usize> = cells.keys().filter(|k| k.0 == "paper").map(|k| k.3).collect();
    let comparisons = table_in("robustness.md", "comparisons");
    let arms: std::collections::BTreeSet<&String> = cells.keys().filter(|k| k.0 == "paper").map(|k| &k.2).collect();
    assert_eq!(comparisons.len(), 3 * arms.len(), "every environment x arm");
    for row in &comparisons {
        let mut expected = vec![row[0].clone(), row[1].clone()];
        expected.extend(grid.iter().map(|&m| {
            match cells.get(&("paper".to_string(), row[0].clone(), row[1].clone(), m)) {
                Some(v) => ci_text(&vals(v.clone()), false),
                None => "-".to_string(),
            }
        }));
        assert_eq!(row, &expected, "docs/robustness.md's comparisons row should read | {} |", expected.join(" | "));
    }

    let savings = table_in("robustness.md", "savings");
    let top = *grid.iter().max().unwrap();
    for env in ["block", "cup", "utensil"] {
        let envelope: Vec<(usize, f64)> =
            grid.iter().map(|&m| (m, robustness_best(&cells, "paper", env, m).1)).collect();
        let rows: Vec<&Vec<String>> = savings.iter().filter(|r| r[0] == env).collect();
        let budgets: Vec<usize> = grid.iter().copied().filter(|&m| 4 * m <= top).collect();
        assert_eq!(rows.len(), budgets.len(), "{env}: a row per budget up to a quarter of {top}");
        for (row, &m) in rows.iter().zip(&budgets) {
            let v = vals(seeds("paper", env, "Calibrated Features", m));
            let ours = v.iter().sum::<f64>() / v.len() as f64;
            let (at, factor) = match attune_learn::queries_to_reach(&envelope, ours) {
                Some(q) => (format!("{q:.1}"), format!("{:.1}x", q / m as f64)),
                None => (format!("> {top}"), format!("> {:.1}x", top as f64 / m as f64)),
            };
            let expected = vec![env.to_string(), m.to_string(), format!("{ours:.3}"), at, factor];
            assert_eq!(*row, &expected, "docs/robustness.md's savings row should read | {} |", expected.join(" | "));
        }
    }
}

#[test]
fn the_robustness_runner_reproduces_the_main_sweeps_exp_2_in_its_paper_scenario() {
    // The paper scenario draws every state, query and initialisation from the main runner's
    // streams: where both measured, the numbers are the same to the last digit.
    let cells = robustness_cells();
    let text = std::fs::read_to_string(common::repo().join("docs/results/perfect/results.csv")).unwrap();
    let mut compared = 0;
    for record in csv::Reader::from_reader(text.as_bytes()).records() {
        let f = record.unwrap();
        let ours = &f[3] == "Calibrated Features";
        if &f[2] != "all" || &f[7] != "reward_accuracy" || &f[4] != if ours { "frozen" } else { "fine-tuned" } {
            continue;
        }
        let (m, seed): (usize, u64) = (f[6].parse().unwrap(), f[5].parse().unwrap());
        let Some(v) = cells.get(&("paper".to_string(), f[0].to_string(), f[3].to_string(), m)) else { continue };
        let Some(&(_, value)) = v.iter().find(|p| p.0 == seed) else { continue };
        assert_eq!(value, f[8].parse::<f64>().unwrap(), "{} {} seed {seed} M_REW {m}", &f[0], &f[3]);
        compared += 1;
    }
    // 3 environments x 6 seeds x 6 methods x M_REW 5, 10, 20, 50
    assert_eq!(compared, 3 * 6 * 6 * 4);
}

/// The sentences docs/robustness.md states, computed from results.csv: each must be on the page.
fn robustness_sentences(cells: &RobustnessCells) -> (Vec<Vec<String>>, Vec<String>) {
    let mean = |s: &str, e: &str, a: &str, m: usize| {
        let v = &cells[&(s.to_string(), e.to_string(), a.to_string(), m)];
        v.iter().map(|p| p.1).sum::<f64>() / v.len() as f64
    };
    let gap_ci = |s: &str, e: &str, m: usize, seeds: u64| {
        let (best, _) = robustness_best(cells, s, e, m);
        let theirs = &cells[&(s.to_string(), e.to_string(), best, m)];
        let gaps: Vec<f64> = cells[&(s.to_string(), e.to_string(), "Calibrated Features".to_string(), m)]
            .iter()
            .filter(|p| p.0 < seeds)
            .map(|p| p.1 - theirs.iter().find(|t| t.0 == p.0).unwrap().1)
            .collect();
        attune_study::stats::mean_ci95(&gaps).unwrap()
    };
    let mut scenarios: Vec<String> = Vec::new();
    for k in cells.keys() {
        if !scenarios.contains(&k.0) {
            scenarios.push(k.0.clone());
        }
    }
    let order = ["paper", "product", "threshold", "misnamed", "missing", "interacting", "disagree-25", "disagree-50"];
    scenarios.sort_by_key(|s| order.iter().position(|o| o == s));
    let envs = ["block", "cup", "utensil"];
    let (mut above, mut includes, mut below, mut includes_at_six) = (0, 0, 0, 0);
    let mut table = Vec::new();
    for s in &scenarios {
        let mut n = 0;
        let mut at = [0.0; 3];
        let mut over_base = Vec::new();
        for e in envs {
            for (k, m) in [5, 10, 50].into_iter().enumerate() {
                let (g, lo, hi) = gap_ci(s, e, m, u64::MAX);
                at[k] += g / 3.0;
                if lo > 0.0 {
                    above += 1;
                    n += 1;
                } else if hi < 0.0 {
                    below += 1;
                } else {
                    includes += 1;
                }
                includes_at_six += usize::from(gap_ci(s, e, m, 6).1 <= 0.0);
                over_base.push(mean(s, e, "Calibrated Features", m) - mean(s, e, "Base features", m));
            }
        }
        table.push(vec![
            s.clone(),
            n.to_string(),
            format!("{:+.3}", at[0]),
            format!("{:+.3}", at[1]),
            format!("{:+.3}", at[2]),
            format!("{:+.3}", over_base.iter().sum::<f64>() / over_base.len() as f64),
        ]);
    }
    let total = above + includes + below;
    let mut said = vec![
        format!(
            "The gap's 95% interval lies above 0 in {above} of {total} cells, includes 0 in {includes} and lies below 0 in {below}."
        ),
        format!("With the first six seeds alone, {includes_at_six} of the {total} intervals include 0."),
    ];
    let missing_below = envs
        .iter()
        .flat_map(|e| [5, 10, 50].map(|m| (e, m)))
        .filter(|&(e, m)| mean("missing", e, "Calibrated Features", m) < mean("missing", e, "Base features", m))
        .count();
    said.push(format!("calibrated features fall below the base features in {missing_below} of 9 cells"));
    let grid: Vec<usize> = {
        let g: std::collections::BTreeSet<usize> = cells.keys().filter(|k| k.0 == "paper").map(|k| k.3).collect();
        g.into_iter().collect()
    };
    let top = *grid.last().unwrap();
    let paper = |a: &str, e: &str, m: usize| mean("paper", e, a, m);
    let has = |a: &str, e: &str, m: usize| cells.contains_key(&("paper".to_string(), e.to_string(), a.to_string(), m));
    let over = |a: &str, b: &str| -> Vec<f64> {
        envs.iter()
            .flat_map(|e| grid.iter().map(move |&m| (e, m)))
            .filter(|&(e, m)| has(a, e, m) && has(b, e, m))
            .map(|(e, m)| paper(a, e, m) - paper(b, e, m))
            .collect()
    };
    let range = |v: &[f64]| v.iter().fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    let count = |v: &[f64]| v.iter().filter(|&&x| x > 0.0).count();
    let cells_n = 3 * grid.len();
    let base = over("Calibrated Features", "Base features");
    let (lo, hi) = range(&base);
    said.push(format!(
        "Calibrated features beat the base features in {} of {cells_n} cells, by {lo:+.3} to {hi:+.3}.",
        count(&base)
    ));
    let oracle = over("Ground-truth features", "Calibrated Features");
    let at_top = |a: &str, b: &str, signed: bool| {
        envs.iter()
            .map(|e| {
                let d = paper(a, e, top) - paper(b, e, top);
                if signed { format!("{d:+.3}") } else { format!("{d:.3}") }
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    said.push(format!(
        "The ground-truth features beat calibrated features in {} of {cells_n} cells; at M_REW = {top} they are {} above them (Weighted Block, Cup, Utensil).",
        count(&oracle),
        at_top("Ground-truth features", "Calibrated Features", false)
    ));
    let tuned = over("Calibrated Features", "Calibrated Features, fine-tuned at 1e-3");
    said.push(format!(
        "Fine-tuned at 1e-3, calibrated features stay below the frozen ones in {} of {cells_n} cells; at M_REW = {top} by {}.",
        count(&tuned),
        at_top("Calibrated Features", "Calibrated Features, fine-tuned at 1e-3", true)
    ));
    let only = over("Reward only (3 M_REP + M_REW)", "Calibrated Features");
    let (lo, hi) = range(&only);
    said.push(format!(
        "The reward-only learner beats calibrated features in {} of {} cells, by {lo:+.3} to {hi:+.3}.",
        count(&only),
        only.len()
    ));
    let list = |a: &str, m: usize| envs.iter().map(|e| format!("{:.3}", paper(a, e, m))).collect::<Vec<_>>().join(", ");
    said.push(format!(
        "at 50 answers per reward (30 and M_REW = 20) calibrated features reach {}, against {} for RandomInit with 50 reward queries",
        list("Calibrated Features", 20),
        list("RandomInit", 50)
    ));
    let mut factors = Vec::new();
    let mut shape_holds = true;
    for e in envs {
        let envelope: Vec<(usize, f64)> = grid.iter().map(|&m| (m, robustness_best(cells, "paper", e, m).1)).collect();
        let mut per_m = Vec::new();
        for &m in grid.iter().filter(|&&m| 4 * m <= top) {
            let q = attune_learn::queries_to_reach(&envelope, paper("Calibrated Features", e, m))
                .expect("reached within the grid");
            factors.push(q / m as f64);
            per_m.push((m, q / m as f64));
        }
        let largest = per_m.iter().max_by(|a, b| a.1.total_cmp(&b.1)).unwrap().0;
        let smallest = per_m.iter().min_by(|a, b| a.1.total_cmp(&b.1)).unwrap().0;
        shape_holds &= (largest == 5 || largest == 10) && smallest == 50;
    }
    if shape_holds {
        said.push("In every environment the factor is largest at m = 5 or 10 and smallest at m = 50".into());
    } else {
        said.push("(the savings' shape sentence no longer holds: rewrite it)".into());
    }
    factors.sort_by(f64::total_cmp);
    let n = factors.len();
    let median = if n % 2 == 0 { (factors[n / 2 - 1] + factors[n / 2]) / 2.0 } else { factors[n / 2] };
    said.push(format!(
        "The savings run from {:.1}x to {:.1}x, with a median of {median:.1}x",
        factors[0],
        factors[n - 1]
    ));
    (table, said)
}

#[test]
fn the_robustness_sentences_and_scenario_table_are_results_csv() {
    let cells = robustness_cells();
    let (table, said) = robustness_sentences(&cells);
    let shown = table_in("robustness.md", "by-scenario");
    let as_rows = |t: &[Vec<String>]| t.iter().map(|r| format!("| {} |", r.join(" | "))).collect::<Vec<_>>().join("\n");
    assert_eq!(shown, table, "docs/robustness.md's by-scenario table should read:\n{}", as_rows(&table));
    let page = std::fs::read_to_string(common::repo().join("docs/robustness.md")).unwrap();
    let flat = page.split_whitespace().collect::<Vec<_>>().join(" ");
    let missing: Vec<&String> = said.iter().filter(|s| !flat.contains(s.as_str())).collect();
    assert!(
        missing.is_empty(),
        "docs/robustness.md should say:\n{}",
        missing.iter().map(|s| s.as_str()).collect::<Vec<_>>().join("\n")
    );
}

#[test]
fn the_learning_curve_prose_and_the_rationality_figures_are_computed() {
    // The curves table is checked against curves.csv above; the sentences after it quote its
    // 100- and 300-query columns, per feature or as a range over the environments.
    let table = results_table("curves");
    let at = |feature: &str, col: usize| -> Vec<f64> {
        // each cell is `mean [low, high]`: the prose quotes the mean
        table
            .iter()
            .filter(|r| r[1] == feature)
            .map(|r| r[col].split(' ').next().unwrap().parse::<f64>().unwrap())
            .collect()
    };
    let span = |v: &[f64]| {
        let (lo, hi) = v.iter().fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        if format!("{lo:.3}") == format!("{hi:.3}") { format!("{lo:.3}") } else { format!("{lo:.3}-{hi:.3}") }
    };
    let (m100, m300) = (5, 7);
    let page = std::fs::read_to_string(common::repo().join("docs/results.md")).unwrap();
    let flat = page.split_whitespace().collect::<Vec<_>>().join(" ");
    let said = [
        format!(
            "`stove` keeps falling from {} at 100 queries to {} at 300",
            span(&at("stove", m100)),
            span(&at("stove", m300))
        ),
        format!("`cup_angle` from {} to {}", span(&at("cup_angle", m100)), span(&at("cup_angle", m300))),
        format!("the two `laptop` features from {} to {}", span(&at("laptop", m100)), span(&at("laptop", m300))),
        format!(
            "Utensil `human` (the feature the paper's Appendix C.2 names as slow) from {} to {}",
            span(&at("human", m100)),
            span(&at("human", m300))
        ),
        format!("Weighted Block `table` ({} to {})", span(&at("table", m100)), span(&at("table", m300))),
        format!("Utensil `point` ({} to {})", span(&at("point", m100)), span(&at("point", m300))),
    ];
    for s in &said {
        assert!(flat.contains(s.as_str()), "docs/results.md should say `{s}`");
    }
    // Bradley-Terry at beta = 20 (and 5): the chance of the right answer for a difference d.
    let right = |beta: f64, d: f64| 100.0 / (1.0 + (-beta * d).exp());
    let bt = format!(
        "a difference of 0.05 in ground-truth value is answered correctly {:.0}% of the time, 0.1 {:.0}%, 0.2 {:.0}%",
        right(20.0, 0.05),
        right(20.0, 0.1),
        right(20.0, 0.2)
    );
    assert!(flat.contains(&bt), "docs/results.md should say `{bt}`");
    let five = format!(
        "a beta of 5 would still answer a difference of 0.2 wrongly {:.0}% of the time",
        100.0 - right(5.0, 0.2)
    );
    assert!(flat.contains(&five), "docs/results.md should say `{five}`");
}

/// The text of docs/analysis.md between `<!-- NAME: SOURCE -->` and `<!-- /NAME -->`.
fn analysis_marked(page: &str, name: &str, source: &str) -> String {
    let start = page.find(&format!("<!-- {name}: {source} -->\n")).unwrap_or_else(|| panic!("{name} start marker"));
    let body = &page[start..];
    let body = &body[body.find('\n').unwrap() + 1..];
    let end = body.find(&format!("<!-- /{name} -->")).unwrap_or_else(|| panic!("{name} end marker"));
    body[..end].to_string()
}

#[test]
fn the_simulated_reward_round_is_its_files() {
    use attune_study::stats::{mean_ci95, sign_test};
    let root = common::repo();
    let dir = root.join("docs/analysis/reward");
    let scratch = tempfile::tempdir().unwrap();
    let json = scratch.path().join("analysis.json");
    let run = common::attune().arg("analyze").arg(dir.join("bundle.zip")).arg("--out").arg(&json).output().unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let committed = std::fs::read_to_string(dir.join("analysis.json")).unwrap();
    assert_eq!(
        std::fs::read_to_string(&json).unwrap(),
        committed,
        "docs/analysis/reward/analysis.json is the bundle's"
    );
    let page = std::fs::read_to_string(root.join("docs/analysis.md")).unwrap();

    // behaviours.csv: per context and per participant, calibrated against base features
    let mut r = csv::Reader::from_path(dir.join("behaviours.csv")).unwrap();
    let rows: Vec<csv::StringRecord> = r.records().map(Result::unwrap).collect();
    assert_eq!(rows.len(), 48, "12 participants x 4 contexts");
    let f = |row: &csv::StringRecord, k: usize| row[k].parse::<f64>().unwrap();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let line = |label: String, pairs: &[(f64, f64)]| {
        let diff: Vec<f64> = pairs.iter().map(|(c, b)| c - b).collect();
        let (m, lo, hi) = mean_ci95(&diff).unwrap();
        let wins = diff.iter().filter(|&&d| d > 0.0).count();
        let decided = diff.iter().filter(|&&d| d != 0.0).count();
        let cal: Vec<f64> = pairs.iter().map(|p| p.0).collect();
        let base: Vec<f64> = pairs.iter().map(|p| p.1).collect();
        (
            format!(
                "| {label} | {:.3} | {:.3} | {m:+.3} [{lo:+.3}, {hi:+.3}] | {wins} of {decided} |\n",
                mean(&cal),
                mean(&base)
            ),
            m,
        )
    };
    let mut table = String::from(
        "| context | heat | sharpness | calibrated | base features | difference [95% interval] | calibrated better |\n|---|---|---|---|---|---|---|\n",
    );
    let mut by_context = Vec::new();
    for c in 0..4 {
        let here: Vec<&csv::StringRecord> = rows.iter().filter(|r| r[3] == *c.to_string()).collect();
        let pairs: Vec<(f64, f64)> = here.iter().map(|r| (f(r, 6), f(r, 7))).collect();
        let (text, m) = line(format!("{c} | {:.3} | {:.3}", f(here[0], 4), f(here[0], 5)), &pairs);
        table.push_str(&text);
        by_context.push(m);
    }
    let people: Vec<(f64, f64)> = (0..12)
        .map(|n| {
            let of: Vec<&csv::StringRecord> = rows.iter().filter(|r| r[1] == *n.to_string()).collect();
            (
                mean(&of.iter().map(|r| f(r, 6)).collect::<Vec<_>>()),
                mean(&of.iter().map(|r| f(r, 7)).collect::<Vec<_>>()),
            )
        })
        .collect();
    let (text, overall) = line("per participant | |".into(), &people);
    table.push_str(&text);
    assert_eq!(analysis_marked(&page, "reward-behaviours", "docs/analysis/reward/behaviours.csv"), table);
    let flat = page.split_whitespace().collect::<Vec<_>>().join(" ");
    for quoted in [
        format!("ahead by {overall:+.3}, with an interval that includes 0"),
        format!("the calibrated behaviour is better by {:+.3}", by_context[0]),
    ] {
        assert!(flat.contains(&quoted), "docs/analysis.md should say `{quoted}`");
    }

    // analysis.json: the choices
    let a: serde_json::Value = serde_json::from_str(&committed).unwrap();
    let round = &a["reward_rounds"][0];
    let n = |v: &serde_json::Value| v.as_u64().unwrap();
    let mut table = String::from(
        "| context | compared | calibrated | base features | equal | sign test p |\n|---|---|---|---|---|---|\n",
    );
    for (c, ctx) in round["contexts"].as_array().unwrap().iter().enumerate() {
        let (cal, cmp) = (n(&ctx["calibrated"]), n(&ctx["comparison"]));
        assert!((ctx["sign_test_p"].as_f64().unwrap() - sign_test(cal as usize, (cal + cmp) as usize)).abs() < 1e-12);
        table.push_str(&format!(
            "| {c} (heat {:.3}, sharpness {:.3}) | {} | {cal} | {cmp} | {} | {:.4} |\n",
            ctx["context"][0].as_f64().unwrap(),
            ctx["context"][1].as_f64().unwrap(),
            n(&ctx["compared"]),
            n(&ctx["equal"]),
            ctx["sign_test_p"].as_f64().unwrap()
        ));
    }
    let o = &round["overall"];
    table.push_str(&format!(
        "| participants | {} | {} | {} | {} | {:.4} |\n",
        n(&o["participants"]),
        n(&o["more_calibrated"]),
        n(&o["more_comparison"]),
        n(&o["even"]),
        o["sign_test_p"].as_f64().unwrap()
    ));
    assert_eq!(analysis_marked(&page, "reward-choices", "docs/analysis/reward/analysis.json"), table);
    let rating =
        format!("mean difference {:+.3}, calibrated minus base", o["rating_difference"]["mean"].as_f64().unwrap());
    assert!(flat.contains(&rating), "docs/analysis.md should say `{rating}`");
}
