//! `--ratings fit`: how well each model a participant inspects agrees with their own preference,
//! looked up with the researcher API (which models are shown where, and the trained ones).

use super::SimulateError;
use super::respondent::{Preference, feature_index, personal_value, preference_of, standard_normal};
use super::walk::Walker;
use super::wire::call;
use attune_http::researcher::{Models, Participants, Studies};
use attune_learn::CalibratedFeature;
use attune_sim::State;
use attune_study::protocol::ModelVariant;
use attune_study::screen::RoundInfo;
use rand_chacha::ChaCha8Rng;
use reqwest::Method;

/// How well one shown model agrees with its participant's own preference across the round's
/// inspection contexts, as `--ratings fit` measured it before the rating noise.
#[derive(Clone, Debug)]
pub struct ModelFit {
    /// The simulated participant's seed: the same person (and preference) in every study run
    /// with the same `--seed`.
    pub participant: u64,
    /// The round's id.
    pub round: String,
    /// `base` or the answers the model was trained on.
    pub model: String,
    /// `shared` (the general preference) or `variant`.
    pub group: &'static str,
    /// 1 less the mean absolute difference from the participant's preference, over the contexts.
    pub fit: f64,
}

/// Each shown model's fit for a round (in the order the participant sees them), looked up with
/// the researcher API: which models are shown, and the trained ones themselves.
pub(crate) async fn round_fits(
    w: &Walker,
    seed: u64,
    number: i64,
    round: &RoundInfo,
    token: &str,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<f64>, SimulateError> {
    let shown = shown_models(w, number, round, token).await?;
    let networks = trained_networks(w, number, round, token, &shown).await?;
    let env = round.round.environment;
    let index = feature_index(env, round.round.feature)?;
    let pref = w.prefs.get(&env).ok_or(SimulateError::NoPreference(env))?;
    let truth = preference_of(w.personal, seed, env, index);
    let per_model = closeness(round, pref, &truth, index, &networks)?;
    record_fits(w, seed, round, &truth, &shown, &per_model)?;
    // a little noise in the judgement, as a person looking at a cloud of dots has
    let fits = per_model.iter().map(|a| (mean(a) + 0.02 * standard_normal(rng)).clamp(0.0, 1.0)).collect();
    Ok(fits)
}

fn mean(a: &[f64]) -> f64 {
    a.iter().sum::<f64>() / a.len().max(1) as f64
}

/// The models participant `number` is shown in `round`, in the order shown: their condition's
/// order less the models they skipped.
async fn shown_models(
    w: &Walker,
    number: i64,
    round: &RoundInfo,
    token: &str,
) -> Result<Vec<ModelVariant>, SimulateError> {
    let (base, study) = (&w.base, &w.study);
    let round_id = &round.round.id;
    let studies: Studies =
        call(&w.client, Method::GET, format!("{base}/api/researcher/studies"), Some(token), None).await?;
    let rounds = &studies
        .studies
        .iter()
        .find(|s| s.slug == *study)
        .ok_or_else(|| SimulateError::StudyNotListed { study: study.clone() })?
        .rounds;
    let k = rounds
        .iter()
        .position(|r| r.round.id == *round_id)
        .ok_or_else(|| SimulateError::NoRound { round: round_id.to_string() })?;
    let url = format!("{base}/api/researcher/studies/{study}/participants");
    let people: Participants = call(&w.client, Method::GET, url, Some(token), None).await?;
    let me = people
        .participants
        .iter()
        .find(|p| p.number == number)
        .ok_or(SimulateError::ParticipantNotListed { number })?;
    let skipped: Vec<ModelVariant> =
        me.skipped_models.iter().filter(|m| m.round == *round_id).map(|m| m.model).collect();
    let order =
        me.condition.as_ref().and_then(|c| c.model_orders.get(k)).ok_or(SimulateError::NoModelOrder { number })?;
    Ok(order.iter().copied().filter(|m| !skipped.contains(m)).collect())
}

/// The shown models as networks: `None` for the base feature, the trained ones read back.
async fn trained_networks(
    w: &Walker,
    number: i64,
    round: &RoundInfo,
    token: &str,
    shown: &[ModelVariant],
) -> Result<Vec<Option<CalibratedFeature>>, SimulateError> {
    let round_id = &round.round.id;
    let url = format!("{}/api/researcher/studies/{}/participants/{number}/models", w.base, w.study);
    let models: Models = call(&w.client, Method::GET, url, Some(token), None).await?;
    let mut networks = Vec::new();
    for model in shown {
        networks.push(match model {
            ModelVariant::BaseFeature => None,
            ModelVariant::Trained(n) => {
                let stored =
                    models.models.iter().find(|m| m.round == *round_id && m.n_answers == *n as i64).ok_or_else(
                        || SimulateError::NoModel { model: model.to_string(), round: round_id.to_string() },
                    )?;
                let json = serde_json::to_string(&stored.model)
                    .map_err(|source| SimulateError::Json { what: "a model", source })?;
                Some(CalibratedFeature::from_json(&json).map_err(SimulateError::Model)?)
            }
        });
    }
    Ok(networks)
}

/// Per model, per inspection context: how close its values are to the participant's preference.
///
/// A person judges a model in the contexts the page lets them pick, by how close its colours
/// (values in [0, 1]) are to what they want there: 1 less the mean absolute difference from
/// their own preference over the states shown, averaged over the contexts. Within one context
/// most preferences are monotone in the base feature, so an ordering of pairs would find the
/// base feature perfect; closeness sees what calibration changes, how much the feature
/// matters in each context.
fn closeness(
    round: &RoundInfo,
    pref: &Preference,
    truth: &attune_sim::PersonalTruth,
    index: usize,
    networks: &[Option<CalibratedFeature>],
) -> Result<Vec<Vec<f64>>, SimulateError> {
    let env = round.round.environment;
    let element = env
        .context_index(round.round.context)
        .ok_or(SimulateError::NoContext { env, context: round.round.context.name() })?;
    let contexts = if round.round.context_values.is_empty() { vec![0.5] } else { round.round.context_values.clone() };
    let mut per_model: Vec<Vec<f64>> = vec![Vec::new(); networks.len()];
    for &c in &contexts {
        let states: Vec<State> = pref
            .states
            .iter()
            .map(|s| {
                let mut s = *s;
                s.context[element] = c as f32;
                s
            })
            .collect();
        let truth_here: Vec<f64> =
            states.iter().map(|s| personal_value(truth, &pref.normalization, index, s)).collect();
        for (k, network) in networks.iter().enumerate() {
            let values: Vec<f32> = match network {
                None => states.iter().map(|s| pref.normalization.normalized(s)[index] as f32).collect(),
                Some(cf) => cf.evaluate(&states),
            };
            let off: f64 =
                values.iter().zip(&truth_here).map(|(&v, &t)| (f64::from(v).clamp(0.0, 1.0) - t).abs()).sum();
            per_model[k].push(1.0 - off / truth_here.len().max(1) as f64);
        }
    }
    Ok(per_model)
}

/// Keeps each shown model's fit, before the rating noise, for the summary and `--fits`.
fn record_fits(
    w: &Walker,
    seed: u64,
    round: &RoundInfo,
    truth: &attune_sim::PersonalTruth,
    shown: &[ModelVariant],
    per_model: &[Vec<f64>],
) -> Result<(), SimulateError> {
    let group = if truth.variant == attune_sim::Variant::General { "shared" } else { "variant" };
    let mut t = w.tally()?;
    for (model, a) in shown.iter().zip(per_model) {
        let model = match model {
            ModelVariant::BaseFeature => "base".to_string(),
            ModelVariant::Trained(n) => n.to_string(),
        };
        t.fits.push(ModelFit { participant: seed, round: round.round.id.to_string(), model, group, fit: mean(a) });
    }
    Ok(())
}

/// Per round and model, the mean fit of the inspected models to their participants' own
/// preferences, over everyone and per group: one line each.
pub(crate) fn fit_lines(fits: &[ModelFit]) -> Vec<String> {
    let mut keys: Vec<(String, String)> = fits.iter().map(|f| (f.round.clone(), f.model.clone())).collect();
    keys.sort_by(|a, b| {
        a.0.cmp(&b.0).then(a.1.parse::<u32>().unwrap_or(u32::MAX).cmp(&b.1.parse().unwrap_or(u32::MAX)))
    });
    keys.dedup();
    let mut lines = Vec::new();
    for (round, model) in keys {
        let mean = |group: Option<&str>| {
            let v: Vec<f64> = fits
                .iter()
                .filter(|f| f.round == round && f.model == model && group.is_none_or(|g| f.group == g))
                .map(|f| f.fit)
                .collect();
            if v.is_empty() {
                "-".to_string()
            } else {
                format!("{:.3} (n {})", v.iter().sum::<f64>() / v.len() as f64, v.len())
            }
        };
        lines.push(format!(
            "fit to own preference: round {round}, model {model}: {}; shared {}; variant {}",
            mean(None),
            mean(Some("shared")),
            mean(Some("variant"))
        ));
    }
    lines
}

/// The fits as the `--fits` CSV (`participant, round, model, group, fit`).
pub(crate) fn fits_csv(fits: &[ModelFit]) -> Result<String, SimulateError> {
    Ok(attune_report::csv_document(
        &["participant", "round", "model", "group", "fit"],
        fits.iter().map(|f| {
            vec![f.participant.to_string(), f.round.clone(), f.model.clone(), f.group.to_string(), f.fit.to_string()]
        }),
    )?)
}
