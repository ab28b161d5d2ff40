//! docs/warm-start.md agrees with docs/results/warm-start's CSVs: every table and every figure
//! its sentences quote is recomputed here from them.

mod common;

use attune_study::stats::mean_ci95;
use std::collections::BTreeMap;

/// (rationality, env, feature, group, method, k) -> [(seed, mse, spearman)] in seed order.
type Points = BTreeMap<(String, String, String, String, String, usize), Vec<(u64, f64, f64)>>;

const K: [usize; 10] = [0, 5, 10, 20, 30, 40, 50, 60, 80, 100];
const KINDS: [&str; 3] = ["pretrained", "meta", "outputs"];
const RATIONALITIES: [&str; 2] = ["perfect", "20"];

fn points() -> Points {
    let mut out = Points::new();
    for name in ["curves.csv", "kinds.csv"] {
        let path = common::repo().join("docs/results/warm-start").join(name);
        let mut reader = csv::Reader::from_path(&path).unwrap();
        assert_eq!(
            reader.headers().unwrap().iter().collect::<Vec<_>>(),
            ["rationality", "env", "feature", "group", "method", "seed", "k", "mse", "spearman"]
        );
        for r in reader.records() {
            let r = r.unwrap();
            let key = (r[0].into(), r[1].into(), r[2].into(), r[3].into(), r[4].into(), r[6].parse().unwrap());
            out.entry(key).or_default().push((r[5].parse().unwrap(), r[7].parse().unwrap(), r[8].parse().unwrap()));
        }
    }
    for v in out.values_mut() {
        v.sort_by_key(|x| x.0);
    }
    out
}

fn page() -> String {
    std::fs::read_to_string(common::repo().join("docs/warm-start.md")).unwrap()
}

/// The rows of the table between `<!-- NAME: ... -->` and `<!-- /NAME -->`, header and rule out.
fn table(name: &str) -> Vec<Vec<String>> {
    let text = page();
    let start = text.find(&format!("<!-- {name}: ")).unwrap_or_else(|| panic!("the {name} table"));
    let end = text[start..].find(&format!("<!-- /{name} -->")).unwrap() + start;
    text[start..end]
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("|---"))
        .skip(1)
        .map(|l| l.trim_matches('|').split('|').map(|c| c.trim().to_string()).collect())
        .collect()
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Every (env, feature) in curves.csv's order.
fn features(p: &Points) -> Vec<(String, String)> {
    let path = common::repo().join("docs/results/warm-start/curves.csv");
    let mut out: Vec<(String, String)> = Vec::new();
    for r in csv::Reader::from_path(path).unwrap().records() {
        let r = r.unwrap();
        let f = (r[1].to_string(), r[2].to_string());
        if !out.contains(&f) {
            out.push(f);
        }
    }
    assert_eq!(out.len(), 9, "every feature of the three environments: {p:?}", p = p.len());
    out
}

/// One cell's values over seeds: measure 0 MSE, 1 Spearman.
fn values(p: &Points, cell: (&str, &str, &str, &str), method: &str, k: usize, measure: usize) -> Vec<(u64, f64)> {
    let key = (cell.0.into(), cell.1.into(), cell.2.into(), cell.3.into(), method.into(), k);
    p[&key].iter().map(|&(s, m, sp)| (s, if measure == 0 { m } else { sp })).collect()
}

/// As a quality that rises when better.
fn rising(measure: usize, x: f64) -> f64 {
    if measure == 0 { -x } else { x }
}

fn reach(p: &Points, cell: (&str, &str, &str, &str), method: &str, measure: usize) -> Option<f64> {
    let m = |method: &str, k: usize| mean(&values(p, cell, method, k, measure).iter().map(|x| x.1).collect::<Vec<_>>());
    let target = rising(measure, m("scratch", 100));
    let curve: Vec<(usize, f64)> = K.iter().map(|&k| (k, rising(measure, m(method, k)))).collect();
    attune_learn::queries_to_reach(&curve, target)
}

/// Per-seed quality gains of `method` over scratch.
fn gains(p: &Points, cell: (&str, &str, &str, &str), method: &str, k: usize, measure: usize) -> Vec<f64> {
    let base = values(p, cell, "scratch", k, measure);
    values(p, cell, method, k, measure)
        .iter()
        .map(|&(s, v)| {
            let b = base.iter().find(|x| x.0 == s).unwrap().1;
            rising(measure, v) - rising(measure, b)
        })
        .collect()
}

/// Worse than scratch beyond the 95% interval at some k and measure; the largest mean MSE deficit.
fn worst(p: &Points, cell: (&str, &str, &str, &str), method: &str) -> (bool, Option<(usize, f64)>) {
    let mut worse = false;
    let mut deepest: Option<(usize, f64)> = None;
    for k in K {
        for measure in [0, 1] {
            let (m, _, hi) = mean_ci95(&gains(p, cell, method, k, measure)).unwrap();
            worse |= hi < 0.0;
            if measure == 0 && m < 0.0 && deepest.is_none_or(|d| m < d.1) {
                deepest = Some((k, m));
            }
        }
    }
    (worse, deepest)
}

#[test]
fn the_warm_start_tables_are_its_csvs() {
    let p = points();
    let feats = features(&p);
    // the kinds against the targets, over both humans
    let kinds = table("kinds");
    let mut standing = Vec::new();
    for (row, kind) in kinds.iter().zip(KINDS) {
        let (mut reached, mut never_worse) = (0, 0);
        for r in RATIONALITIES {
            for (env, f) in &feats {
                let within = |m| reach(&p, (r, env, f, "shared"), kind, m).is_some_and(|q| q <= 30.0);
                reached += usize::from(within(0) && within(1));
                never_worse += usize::from(!worst(&p, (r, env, f, "variant"), kind).0);
            }
        }
        let all: Vec<f64> = p.iter().filter(|(k, _)| k.4 == kind).flat_map(|(_, v)| v.iter().map(|x| x.1)).collect();
        assert_eq!(
            row[..],
            [kind.to_string(), reached.to_string(), never_worse.to_string(), format!("{:.4}", mean(&all))]
        );
        standing.push((kind, reached + never_worse, mean(&all)));
    }
    // the best by the rule is the one curves.csv calls warm, and the page says so
    let best = standing
        .iter()
        .fold(None::<&(&str, usize, f64)>, |b, s| match b {
            Some(b) if (b.1, -b.2) >= (s.1, -s.2) => Some(b),
            _ => Some(s),
        })
        .unwrap()
        .0;
    assert_eq!(best, "pretrained");
    assert!(page().contains(&format!("`{best}` is kept (`warm` in `curves.csv`")));
    for (key, v) in p.iter().filter(|(k, _)| k.4 == "warm") {
        let mut same = key.clone();
        same.4 = best.to_string();
        assert_eq!(&p[&same], v, "warm is the best kind's rows");
    }
    // every kind's mean MSE per group and k
    let rows = table("kind-means");
    let mut i = 0;
    for group in ["shared", "variant"] {
        for method in ["pretrained", "meta", "outputs", "scratch", "population"] {
            let cells: Vec<String> = K
                .iter()
                .map(|&k| {
                    let v: Vec<f64> = p
                        .iter()
                        .filter(|(key, _)| key.3 == group && key.4 == method && key.5 == k)
                        .flat_map(|(_, v)| v.iter().map(|x| x.1))
                        .collect();
                    format!("{:.3}", mean(&v))
                })
                .collect();
            assert_eq!(rows[i][..2], [group.to_string(), method.to_string()]);
            assert_eq!(rows[i][2..], cells[..], "kind-means {group} {method}");
            i += 1;
        }
    }
    for r in RATIONALITIES {
        // the targets per feature
        let rows = table(&format!("targets-{r}"));
        assert_eq!(rows.len(), feats.len());
        for (row, (env, f)) in rows.iter().zip(&feats) {
            let shared = (r, env.as_str(), f.as_str(), "shared");
            let at = |m| mean(&values(&p, shared, "scratch", 100, m).iter().map(|x| x.1).collect::<Vec<_>>());
            let show = |q: Option<f64>| q.map_or(">100".to_string(), |q| format!("{q:.0}"));
            let reaches =
                |method| format!("{} / {}", show(reach(&p, shared, method, 1)), show(reach(&p, shared, method, 0)));
            let (worse, deepest) = worst(&p, (r, env, f, "variant"), "warm");
            let expected = [
                env.clone(),
                f.clone(),
                format!("{:.3} / {:.4}", at(1), at(0)),
                reaches("warm"),
                reaches("population"),
                deepest.map_or("none".into(), |(k, m)| format!("{:.4} at k {k}", -m)),
                if worse { "yes" } else { "no" }.to_string(),
            ];
            assert_eq!(row[..], expected[..], "targets-{r}");
        }
        // the curves' means
        let rows = table(&format!("means-{r}"));
        let mut i = 0;
        for group in ["shared", "variant"] {
            for method in ["warm", "scratch", "population"] {
                for (measure, label) in [(0, "test MSE"), (1, "Spearman")] {
                    let cells: Vec<String> = K
                        .iter()
                        .map(|&k| {
                            let v: Vec<f64> = p
                                .iter()
                                .filter(|(key, _)| key.0 == r && key.3 == group && key.4 == method && key.5 == k)
                                .flat_map(|(_, v)| v.iter().map(|x| if measure == 0 { x.1 } else { x.2 }))
                                .collect();
                            format!("{:.3}", mean(&v))
                        })
                        .collect();
                    assert_eq!(rows[i][..3], [group.to_string(), method.to_string(), label.to_string()]);
                    assert_eq!(rows[i][3..], cells[..], "means-{r} {group} {method} {label}");
                    i += 1;
                }
            }
        }
    }
}

#[test]
fn the_warm_start_sentences_are_its_csvs() {
    let p = points();
    let text = page().split_whitespace().collect::<Vec<_>>().join(" ");
    let mean_of = |group: &str, method: &str, k: usize| {
        let v: Vec<f64> = p
            .iter()
            .filter(|(key, _)| key.3 == group && key.4 == method && key.5 == k)
            .flat_map(|(_, v)| v.iter().map(|x| x.1))
            .collect();
        format!("{:.3}", mean(&v))
    };
    let said = format!(
        "`pretrained` start's MSE for the shared group rises from {} (the population feature) to {}, and `meta`'s to {}",
        mean_of("shared", "population", 0),
        mean_of("shared", "pretrained", 5),
        mean_of("shared", "meta", 5)
    );
    assert!(text.contains(&said), "{said}");
    assert!(text.contains(&format!("rises only to {}", mean_of("shared", "outputs", 5))));
    // outputs behind scratch for variants: in how many cells, and by how much at most
    let feats = features(&p);
    let mut behind = 0;
    let mut deepest = (0.0, String::new());
    for r in RATIONALITIES {
        for (env, f) in &feats {
            let cell = (r, env.as_str(), f.as_str(), "variant");
            behind += usize::from(worst(&p, cell, "outputs").0);
            for k in K {
                let d = -mean(&gains(&p, cell, "outputs", k, 0));
                if d > deepest.0 {
                    let human = if r == "perfect" { "perfect human" } else { "Bradley-Terry human" };
                    let feature = if f == "cup_angle" { "the cup angle".to_string() } else { f.clone() };
                    deepest = (d, format!("{feature}, {human}, k = {k}"));
                }
            }
        }
    }
    let said = format!(
        "in {behind} of the 18 (feature, human) cells, by up to {:.3} MSE on average ({})",
        deepest.0, deepest.1
    );
    assert!(text.contains(&said), "{said}");
    // the cup angle: how many queries its shared group needs, and why
    let needed: Vec<f64> = RATIONALITIES
        .iter()
        .flat_map(|r| [0, 1].map(|m| reach(&p, (r, "cup", "cup_angle", "shared"), "warm", m).unwrap()))
        .collect();
    let (lo, hi) = needed.iter().fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    assert!(text.contains(&format!("needs {lo:.0} to {hi:.0} queries")), "{lo} {hi}");
    let cup = |method: &str, k: usize| {
        mean(
            &values(&p, ("perfect", "cup", "cup_angle", "shared"), method, k, 0)
                .iter()
                .map(|x| x.1)
                .collect::<Vec<_>>(),
        )
    };
    let said = format!(
        "population feature's MSE for them is {:.3} against from scratch's {:.3} at 100, perfect human",
        cup("population", 0),
        cup("scratch", 100)
    );
    assert!(text.contains(&said), "{said}");
    // every other feature's shared group is reached by the crowd alone at k = 0
    for r in RATIONALITIES {
        for (env, f) in feats.iter().filter(|(_, f)| f != "cup_angle") {
            for m in [0, 1] {
                assert_eq!(reach(&p, (r, env, f, "shared"), "population", m), Some(0.0), "{r} {env} {f}");
            }
        }
    }
}

#[test]
fn the_bundle_table_is_its_csv() {
    let path = common::repo().join("docs/results/warm-start/bundle-agreement.csv");
    let mut reader = csv::Reader::from_path(&path).unwrap();
    assert_eq!(
        reader.headers().unwrap().iter().collect::<Vec<_>>(),
        ["participant", "round", "method", "k", "agreement", "held_out"]
    );
    let rows: Vec<(String, String, usize, f64, usize)> = reader
        .records()
        .map(|r| {
            let r = r.unwrap();
            (r[1].into(), r[2].into(), r[3].parse().unwrap(), r[4].parse().unwrap(), r[5].parse().unwrap())
        })
        .collect();
    let ks = [0, 5, 10, 15, 20, 25];
    for row in table("bundle") {
        let (round, method) = (&row[0], &row[1]);
        let cells: Vec<String> = ks
            .iter()
            .map(|&k| {
                let v: Vec<f64> = rows
                    .iter()
                    .filter(|x| &x.0 == round && &x.1 == method && x.2 == k && x.4 > 0)
                    .map(|x| x.3)
                    .collect();
                let (m, lo, hi) = mean_ci95(&v).unwrap();
                format!("{m:.3} [{lo:.3}, {hi:.3}]")
            })
            .collect();
        assert_eq!(row[3..], cells[..], "{round} {method}");
        // the crowd alone orders the held-out answers best in every round, as the page says
        let best = |k: usize| {
            ["pretrained", "meta", "outputs", "scratch"].iter().all(|m| {
                let of = |method: &str| {
                    mean(
                        &rows
                            .iter()
                            .filter(|x| &x.0 == round && x.1 == method && x.2 == k)
                            .map(|x| x.3)
                            .collect::<Vec<_>>(),
                    )
                };
                of("population") >= of(m)
            })
        };
        assert!(ks.iter().all(|&k| best(k)), "{round}");
    }
}
