//! The study's plots for the researcher console: every participant so far, gathered from the
//! store on each request and drawn by `attune-report` (see [`attune_report::figures`]).

use crate::error::AppError;
use crate::{AppState, StudyRuntime};
use attune_report::figures;
use attune_study::protocol::ModelVariant;
use attune_study::questionnaires::LIKERT_ITEMS;
use attune_study::step_key::StepKey;
use attune_study::step_payload::StepPayload;
use std::collections::BTreeMap;
use std::sync::Arc;

/// The plots a study has.
pub const PLOTS: &[&str] = &["response-times", "likert", "ranking", "figure-6"];

/// Per round, per model: each item's values.
type ByModel = BTreeMap<String, BTreeMap<ModelVariant, Vec<Vec<f64>>>>;

fn drawn(svg: Result<String, attune_report::PlotError>) -> Result<String, AppError> {
    svg.map_err(|e| AppError::Internal(e.to_string()))
}

/// A plot by name, as SVG text.
pub async fn plot(app: &AppState, study: &Arc<StudyRuntime>, name: &str) -> Result<String, AppError> {
    let store = &app.store;
    // Pilots are never plotted.
    let people: Vec<_> = store.participants(study.id).await?.into_iter().filter(|p| !p.pilot).collect();
    let rounds: Vec<String> = study.protocol.rounds.iter().map(|r| r.id.to_string()).collect();
    match name {
        "response-times" => {
            // round -> query index -> times (s)
            let mut times: BTreeMap<String, BTreeMap<i64, Vec<f64>>> = BTreeMap::new();
            for p in &people {
                for a in store.answers(p.id).await? {
                    times
                        .entry(a.round.to_string())
                        .or_default()
                        .entry(a.query_index)
                        .or_default()
                        .push(a.server_ms as f64 / 1e3);
                }
            }
            drawn(figures::response_times(&rounds, &times, people.len()))
        }
        "likert" => {
            let mut ratings = ByModel::new();
            for p in &people {
                for (step, payload) in store.completed_steps(p.id).await? {
                    if let (StepKey::Likert { round, .. }, StepPayload::Rating { model, values }) = (step, payload) {
                        let items = ratings.entry(round.to_string()).or_default().entry(model).or_default();
                        items.resize(LIKERT_ITEMS.len(), Vec::new());
                        for (item, v) in items.iter_mut().zip(&values) {
                            item.push(*v as f64);
                        }
                    }
                }
            }
            let labels: Vec<String> = (1..=LIKERT_ITEMS.len()).map(|k| format!("S{k}")).collect();
            drawn(figures::bars(
                &rounds,
                &ratings,
                &labels,
                (1.0, 7.0),
                "rating (1-7; S2 negatively worded)",
                people.len(),
            ))
        }
        "ranking" => {
            let mut ranks = ByModel::new();
            for p in &people {
                for (step, payload) in store.completed_steps(p.id).await? {
                    if let (StepKey::Ranking { round }, StepPayload::Ranks { ranks: given }) = (step, payload) {
                        for r in given {
                            let items = ranks.entry(round.to_string()).or_default().entry(r.model).or_default();
                            items.resize(1, Vec::new());
                            items[0].push(r.rank as f64);
                        }
                    }
                }
            }
            let models = study.protocol.rounds.iter().map(|r| r.models_after.len() + 1).max().unwrap_or(4);
            let range = (0.0, models as f64 + 0.5);
            drawn(figures::bars(&rounds, &ranks, &["mean rank".to_string()], range, "rank (1 = best)", people.len()))
        }
        "figure-6" => drawn(figures::figure_6(&crate::researcher::study_analysis(app, study, false).await?)),
        other => Err(AppError::NotFound(format!("no plot `{other}` (plots: {})", PLOTS.join(", ")))),
    }
}
