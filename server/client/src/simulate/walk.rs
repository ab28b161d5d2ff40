//! One simulated participant's walk, from the join to the completion code (or to
//! `--max-answers`), and what every participant of a run shares ([`Walker`]).

use super::SimulateError;
use super::fits::{ModelFit, round_fits};
use super::respondent::{
    Experience, HARD_GAP, Preferences, SimulatedRespondent, TrueReward, feature_index, personal_value, preference_of,
    standard_normal, state_of,
};
use super::wire::{call, join_as_the_page_does, log_line};
use attune_http::participant::{AnswerAck, CompletionAck, CurrentStep, QueryView, RewardQueryView, StepView};
use attune_http::walk::{Move, answer_body, next_move, reward_answer_body};
use attune_sim::{Answer, SimulatedHuman};
use attune_study::protocol::RoundId;
use attune_study::screen::StepScreen;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use reqwest::Method;
use serde_json::json;
use std::collections::HashMap;
use std::sync::{Mutex, MutexGuard};
use std::time::Instant;

/// How a simulated participant rates the models it inspects.
#[derive(Clone, Debug)]
pub enum Ratings {
    /// Uniformly at random: a load generator's ratings, and a null for the analysis.
    Random,
    /// By fit: within each of the round's inspection contexts, 1 less the mean absolute
    /// difference between the model's values and the participant's own preference over the
    /// environment's states; a model whose mean over the contexts is `a` is rated
    /// `1 + 6 (2a - 1)` on average, with noise (SD 0.75) per item,
    /// S2 reversed (it is negatively worded), and ranked by `a`. The questionnaires then follow a
    /// model of the participant's experience.
    Fit {
        /// A researcher token, to look up which model is shown where.
        token: String,
    },
}

/// What a run measured.
#[derive(Debug, Default)]
pub(crate) struct Tally {
    pub(crate) answers: usize,
    pub(crate) latencies_ms: Vec<f64>,
    /// From sending an answer to having the next query (the step, then the query itself), when
    /// the answer led to another query.
    pub(crate) next_query_ms: Vec<f64>,
    pub(crate) finished: usize,
    /// Queries whose states were a near tie under the answering participant's preference, of
    /// all answered by attentive participants.
    pub(crate) hard: (usize, usize),
    /// With `--ratings fit`: every inspected model's fit to its participant's own preference,
    /// before the rating noise.
    pub(crate) fits: Vec<ModelFit>,
    /// Every participant who joined: seed, number, inattentive.
    pub(crate) people: Vec<(u64, i64, bool)>,
}

/// Whether participant `i` of a run answers at random: spread evenly, `share` of them.
pub(crate) fn is_inattentive(i: u64, share: f64) -> bool {
    ((i + 1) as f64 * share).floor() > (i as f64 * share).floor()
}

/// The external id of a simulated participant.
pub(crate) fn external_id(seed: u64, inattentive: bool) -> String {
    if inattentive { format!("sim-{seed}-inattentive") } else { format!("sim-{seed}") }
}

/// What every simulated participant of a run shares.
pub(crate) struct Walker {
    pub(crate) client: reqwest::Client,
    pub(crate) base: String,
    pub(crate) study: String,
    pub(crate) human: SimulatedHuman,
    pub(crate) prefs: Preferences,
    pub(crate) tally: Mutex<Tally>,
    pub(crate) ack_log: Option<Mutex<std::fs::File>>,
    pub(crate) max_answers: Option<u64>,
    pub(crate) think_ms: u64,
    pub(crate) ratings: Ratings,
    /// The researcher token pilot sessions are opened with, for `--pilot`.
    pub(crate) pilot_token: Option<String>,
    /// Whether participants hold personal preferences (`--preferences personal`).
    pub(crate) personal: bool,
}

impl Walker {
    /// The run's tally, locked.
    pub(crate) fn tally(&self) -> Result<MutexGuard<'_, Tally>, SimulateError> {
        self.tally.lock().map_err(|_| SimulateError::Poisoned { what: "tally" })
    }
}

/// One simulated participant in the middle of their walk.
struct Participant<'w> {
    w: &'w Walker,
    seed: u64,
    /// Their external id.
    id: String,
    inattentive: bool,
    /// Their session token and participant number.
    token: String,
    number: i64,
    respondent: SimulatedRespondent,
    answered: u64,
    /// When the last answer was sent, while the walk goes on from it to the next query.
    answer_sent: Option<Instant>,
    /// The reward round whose reward the respondent holds.
    reward_of: Option<RoundId>,
    /// The round whose queries the experience's near ties count.
    answering: Option<RoundId>,
    /// Per round: the shown models' fits, looked up once.
    fits: HashMap<RoundId, Vec<f64>>,
}

/// Whether a walk goes on after a move.
enum Next {
    Continue,
    Stop,
}

/// One simulated participant, from the join to the completion code (or to `--max-answers`).
pub(crate) async fn participant(w: &Walker, seed: u64, inattentive: bool) -> Result<(), SimulateError> {
    let mut p = Participant::join(w, seed, inattentive).await?;
    loop {
        let url = format!("{}/api/session/step?wait_ms=10000", w.base);
        let step: CurrentStep = call(&w.client, Method::GET, url, Some(&p.token), None).await?;
        if let Next::Stop = p.take(step.step).await? {
            return Ok(());
        }
    }
}

impl<'w> Participant<'w> {
    /// Joins the study (or opens a pilot session) and notes it in the ack log and the tally.
    async fn join(w: &'w Walker, seed: u64, inattentive: bool) -> Result<Participant<'w>, SimulateError> {
        let id = external_id(seed, inattentive);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let experience = matches!(w.ratings, Ratings::Fit { .. }).then(|| Experience {
            usability: standard_normal(&mut rng),
            workload: standard_normal(&mut rng),
            hard: (0, 0),
        });
        let respondent = SimulatedRespondent { rng, inattentive, fits: None, reward: None, experience };
        // A simulated participant sits at a desktop, which every shipped protocol accepts.
        let (token, number) = match &w.pilot_token {
            Some(researcher) => {
                let url = format!("{}/api/researcher/studies/{}/pilots", w.base, w.study);
                let pilot: attune_http::researcher::PilotSession =
                    call(&w.client, Method::POST, url, Some(researcher), None).await?;
                (pilot.token, pilot.participant)
            }
            None => {
                let join = json!({ "external_id": id, "device": "desktop" });
                let url = format!("{}/api/studies/{}/join", w.base, w.study);
                let joined = join_as_the_page_does(&w.client, &url, &join).await?;
                (joined.token, joined.participant)
            }
        };
        log_line(&w.ack_log, &format!("{id} {token} (join) -1 -\n"))?;
        w.tally()?.people.push((seed, number, inattentive));
        Ok(Participant {
            w,
            seed,
            id,
            inattentive,
            token,
            number,
            respondent,
            answered: 0,
            answer_sent: None,
            reward_of: None,
            answering: None,
            fits: HashMap::new(),
        })
    }

    /// Takes the step the server shows: prepares what the respondent needs for it, then makes
    /// the walk's move.
    async fn take(&mut self, step: StepView) -> Result<Next, SimulateError> {
        if !matches!(step.screen, StepScreen::Query { .. }) {
            self.answer_sent = None;
        }
        self.look_up_fits(&step.screen).await?;
        self.hold_reward(&step.screen)?;
        match next_move(&step, &mut self.respondent) {
            Move::AnswerReward => self.answer_reward_query().await,
            Move::Complete(c) => {
                let body =
                    serde_json::to_value(&c).map_err(|source| SimulateError::Json { what: "a completion", source })?;
                let url = format!("{}/api/session/steps", self.w.base);
                let _: CompletionAck = call(&self.w.client, Method::POST, url, Some(&self.token), Some(body)).await?;
                Ok(Next::Continue)
            }
            Move::Answer => self.answer_query().await,
            Move::Wait => Ok(Next::Continue), // the next step request waits on the server for the models
            Move::Done { .. } => {
                self.w.tally()?.finished += 1;
                Ok(Next::Stop)
            }
        }
    }

    /// With `--ratings fit`, on a Likert page or ranking: the shown models' fits (once a round).
    async fn look_up_fits(&mut self, screen: &StepScreen) -> Result<(), SimulateError> {
        if let (
            Ratings::Fit { token: researcher },
            StepScreen::Likert { round, .. } | StepScreen::Ranking { round, .. },
        ) = (&self.w.ratings, screen)
        {
            let id = round.round.id.clone();
            if !self.fits.contains_key(&id) {
                let f = round_fits(self.w, self.seed, self.number, round, researcher, &mut self.respondent.rng).await?;
                self.fits.insert(id.clone(), f);
            }
            self.respondent.fits = self.fits.get(&id).cloned();
        }
        Ok(())
    }

    /// In a reward round: the participant's own reward over it (drawn once a round).
    fn hold_reward(&mut self, screen: &StepScreen) -> Result<(), SimulateError> {
        if let StepScreen::RewardQuery { round, .. } | StepScreen::Behaviour { round, .. } = screen
            && self.reward_of.as_ref() != Some(&round.id)
        {
            let w = self.w;
            let truth = TrueReward::of(&w.prefs, w.personal, self.seed, round.environment, &round.features)?;
            self.respondent.reward = Some((truth, w.human));
            self.reward_of = Some(round.id.clone());
        }
        Ok(())
    }

    /// Whether `--max-answers` has been reached.
    fn answered_enough(&self) -> bool {
        self.w.max_answers.is_some_and(|m| self.answered >= m)
    }

    /// A reward query: compared by the participant's own reward (at random when inattentive).
    async fn answer_reward_query(&mut self) -> Result<Next, SimulateError> {
        if self.answered_enough() {
            return Ok(Next::Stop);
        }
        let w = self.w;
        let url = format!("{}/api/session/reward-query", w.base);
        let q: RewardQueryView = call(&w.client, Method::GET, url, Some(&self.token), None).await?;
        let rng = &mut self.respondent.rng;
        let answer = match (&self.respondent.reward, self.inattentive) {
            (Some((truth, human)), false) => {
                let [s1, s2] = q.states.as_slice() else { return Err(SimulateError::QueryStates(q.states.len())) };
                human.compare(truth.value(&state_of(s1)?), truth.value(&state_of(s2)?), rng)
            }
            _ => Answer::ALL[rng.random_range(0..3)],
        };
        let body = reward_answer_body(&q, answer, rng.random_range(800..4000));
        let body = serde_json::to_value(&body).map_err(|source| SimulateError::Json { what: "an answer", source })?;
        self.send_answer(body).await?;
        w.tally()?.answers += 1;
        Ok(Next::Continue)
    }

    /// A query of a feature: compared by the participant's preference, after their thinking
    /// time; timed from the previous answer and to its acknowledgement.
    async fn answer_query(&mut self) -> Result<Next, SimulateError> {
        if self.answered_enough() {
            return Ok(Next::Stop);
        }
        let w = self.w;
        let url = format!("{}/api/session/query", w.base);
        let q: QueryView = call(&w.client, Method::GET, url, Some(&self.token), None).await?;
        if let Some(sent) = self.answer_sent.take() {
            let ms = sent.elapsed().as_secs_f64() * 1e3;
            w.tally()?.next_query_ms.push(ms);
        }
        let (answer, hard) = query_answer(w, self.seed, &q, self.inattentive, &mut self.respondent.rng)?;
        self.count_near_tie(&q.round, hard)?;
        let body = answer_body(&q, answer, self.respondent.rng.random_range(800..4000));
        if w.think_ms > 0 {
            let ms = self.respondent.rng.random_range(w.think_ms / 2..=w.think_ms * 3 / 2);
            tokio::time::sleep(std::time::Duration::from_millis(ms)).await;
        }
        let t1 = Instant::now();
        self.answer_sent = Some(t1);
        let body = serde_json::to_value(&body).map_err(|source| SimulateError::Json { what: "an answer", source })?;
        self.send_answer(body).await?;
        let latency = t1.elapsed().as_secs_f64() * 1e3;
        let mut t = w.tally()?;
        t.answers += 1;
        t.latencies_ms.push(latency);
        Ok(Next::Continue)
    }

    /// Counts a query as a near tie or not, for the experience of its round and the run.
    fn count_near_tie(&mut self, round: &RoundId, hard: bool) -> Result<(), SimulateError> {
        if let Some(e) = self.respondent.experience.as_mut() {
            if self.answering.as_ref() != Some(round) {
                e.hard = (0, 0);
                self.answering = Some(round.clone());
            }
            e.hard = (e.hard.0 + usize::from(hard), e.hard.1 + 1);
        }
        if !self.inattentive {
            let mut t = self.w.tally()?;
            t.hard = (t.hard.0 + usize::from(hard), t.hard.1 + 1);
        }
        Ok(())
    }

    /// Sends an answer and logs its acknowledgement.
    async fn send_answer(&mut self, body: serde_json::Value) -> Result<(), SimulateError> {
        let w = self.w;
        let url = format!("{}/api/session/answer", w.base);
        let ack: AnswerAck = call(&w.client, Method::POST, url, Some(&self.token), Some(body)).await?;
        self.answered += 1;
        let acked = &ack.answer;
        let (id, token) = (&self.id, &self.token);
        log_line(&w.ack_log, &format!("{id} {token} {} {} {}\n", acked.round, acked.query_index, acked.answer.name()))
    }
}

/// A simulated participant's answer to a query (the simulated human's by their preference, or,
/// inattentive, any) and whether it was hard for them (the two states within [`HARD_GAP`]).
fn query_answer(
    w: &Walker,
    seed: u64,
    q: &QueryView,
    inattentive: bool,
    rng: &mut ChaCha8Rng,
) -> Result<(Answer, bool), SimulateError> {
    if inattentive {
        return Ok((Answer::ALL[rng.random_range(0..3)], false));
    }
    let states: Vec<attune_sim::State> = q.states.iter().map(|v| state_of(v)).collect::<Result<_, _>>()?;
    let [s1, s2] = states.as_slice() else { return Err(SimulateError::QueryStates(states.len())) };
    let index = feature_index(q.environment, q.feature)?;
    let norm = &w.prefs.get(&q.environment).ok_or(SimulateError::NoPreference(q.environment))?.normalization;
    let truth = preference_of(w.personal, seed, q.environment, index);
    let (v1, v2) = (personal_value(&truth, norm, index, s1), personal_value(&truth, norm, index, s2));
    let gap = (v1 - v2).abs();
    Ok((w.human.compare(v1, v2, rng), gap > SimulatedHuman::EPSILON && gap < HARD_GAP))
}
