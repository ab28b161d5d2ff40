//! Query choices: the pair active selection chose for each of a participant's queries.

use crate::participants::ParticipantId;
use crate::{Store, StoreError};
use attune_learn::selection::Strategy;
use attune_study::protocol::RoundId;
use sqlx::Row;

/// A pair chosen for a participant's query by active selection (see migration 0006).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct QueryChoice {
    /// Round id.
    pub round: RoundId,
    /// The new query it is for (0-based among the round's new queries).
    pub query: i64,
    /// State 1 and state 2, as indices into the round's candidate states.
    pub states: (i64, i64),
    /// The strategy that chose it (uniform for a fallback).
    pub strategy: Strategy,
    /// Its score under the strategy (none for a uniform draw).
    pub score: Option<f64>,
    /// Whether a uniform draw stood in because the strategy had not chosen in time.
    pub fallback: bool,
    /// When it was stored.
    pub chosen_ms: i64,
}

impl Store {
    /// Stores the pair chosen for a participant's query unless one is stored already; returns
    /// the stored one (the first choice wins, so a late background choice never replaces the
    /// pair a participant was shown).
    pub async fn record_choice(
        &self,
        participant: ParticipantId,
        choice: &QueryChoice,
    ) -> Result<QueryChoice, StoreError> {
        {
            let _gate = self.gate().await;
            sqlx::query(
                "INSERT INTO query_choices (participant_id, round, query, first_state, second_state, strategy, score, fallback, chosen_ms) \
                 VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9) ON CONFLICT (participant_id, round, query) DO NOTHING",
            )
            .bind(participant)
            .bind(choice.round.as_str())
            .bind(choice.query)
            .bind(choice.states.0)
            .bind(choice.states.1)
            .bind(choice.strategy.name())
            .bind(choice.score)
            .bind(i64::from(choice.fallback))
            .bind(choice.chosen_ms)
            .execute(&self.pool)
            .await?;
        }
        self.choices(participant)
            .await?
            .into_iter()
            .find(|c| c.round == choice.round && c.query == choice.query)
            .ok_or_else(|| StoreError::Unavailable("a stored choice did not read back".into()))
    }

    /// The pairs chosen for a participant's queries, by round and query.
    pub async fn choices(&self, participant: ParticipantId) -> Result<Vec<QueryChoice>, StoreError> {
        let rows = sqlx::query(
            "SELECT round, query, first_state, second_state, strategy, score, fallback, chosen_ms FROM query_choices \
             WHERE participant_id = $1 ORDER BY round, query",
        )
        .bind(participant)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                Ok(QueryChoice {
                    round: crate::round_of(r, "round")?,
                    query: r.try_get("query")?,
                    states: (r.try_get("first_state")?, r.try_get("second_state")?),
                    strategy: crate::parsed(r, "strategy")?,
                    score: r.try_get("score")?,
                    fallback: r.try_get::<i64, _>("fallback")? != 0,
                    chosen_ms: r.try_get("chosen_ms")?,
                })
            })
            .collect::<Result<_, sqlx::Error>>()
            .map_err(StoreError::from)
    }
}
