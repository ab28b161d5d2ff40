//! Participants: enrolment (new or resumed, with their condition number), the participant
//! records, and when each was last active.

use crate::credentials::{self, CredentialKey};
use crate::{Backend, Store, StoreError};
use attune_study::counterbalance::ConditionNames;
use attune_study::devices::Device;
use attune_study::outcome::Outcome;
use sqlx::Row;
use sqlx::any::AnyRow;

/// Participants who hold one of the study's places and its condition number, with `$2` the time
/// before which a starter counts as idle: those who completed, and those who started (gave
/// consent), have not ended and were active since. A join takes no place (a crowd that joins and
/// never consents keeps no one out); a starter who goes idle gives theirs to the next to start.
/// Pilots hold none (they take turns among themselves).
const HOLDS_A_PLACE: &str = "pilot = 0 AND started_ms IS NOT NULL AND (outcome = 'completed' \
     OR (outcome IS NULL AND (started_ms > $2 OR last_active_ms > $2)))";

/// A participant to add: everything [`Store::create_participant`] stores but the join number.
#[derive(Clone, Copy, Debug)]
pub struct NewParticipant<'a> {
    /// The study's row id.
    pub study: StudyId,
    /// The session token's hash (the token itself is never stored).
    pub token_hash: &'a str,
    /// An id given in the join link (e.g. a Prolific id); unique within the study. Joining again
    /// with it alone resumes no one: ids are seen by others (messages, spreadsheets, `P01`), so
    /// the join must also carry the participant's resume code (see [`Enrolment`]).
    pub external_id: Option<&'a str>,
    /// The recruiting platform's ids of this submission (Prolific's STUDY_ID and SESSION_ID).
    pub recruiter: RecruiterIds<'a>,
    /// A key the joining client made for this join: repeating the join with it and the same
    /// external id (a retry after a lost response) returns the participant it enrolled, until
    /// they start. Stored as its keyed hash only.
    pub join_key: Option<&'a str>,
    /// The resume code the join gives, for continuing on another device.
    pub resume_code: Option<&'a str>,
    /// The most participants the study takes (`Some(0)`: no one new); a join while that many
    /// hold places fails with [`StoreError::Full`], one that resumes still succeeds.
    pub max_participants: Option<i64>,
    /// The kind of device, as the page reported it.
    pub device: Option<Device>,
    /// The screen, `WIDTHxHEIGHT@DENSITY` in CSS pixels, as the page reported it.
    pub screen: Option<&'a str>,
    /// Shown when the participant finishes.
    pub completion_code: &'a str,
    /// How long a starter may go without a request before their place and condition number go
    /// to the next one to start (ms): those who finish stay balanced when others drop out.
    pub idle_after_ms: i64,
    /// A researcher trying the study: they walk the real flow, but take no place under
    /// `max_participants` and no condition number from the participants (pilots are given the
    /// conditions in turn among themselves).
    pub pilot: bool,
}

/// The recruiting platform's ids of a submission, besides the participant's own (`external_id`):
/// with them a submission on the platform is matched to its record.
#[derive(Clone, Copy, Debug, Default)]
pub struct RecruiterIds<'a> {
    /// The platform's id of the study (Prolific's `STUDY_ID`).
    pub study: Option<&'a str>,
    /// The platform's id of this submission (Prolific's `SESSION_ID`).
    pub session: Option<&'a str>,
}

/// Wrong resume codes a participant's external id may be given before resuming by code is
/// locked for them. Their own browser goes on regardless (its token and join key need no code).
pub const RESUME_TRIES: i64 = 5;

/// What a join did. A join resumes a participant only by what their own browser holds (the
/// join's key) or what only they can see (their resume code): an external id alone names them
/// but never hands over their session.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Enrolment {
    /// A new participant.
    New(Participant),
    /// The participant this join's key enrolled (a retried join), or the one its external id
    /// names with their resume code (another device): their session token is now the join's,
    /// and the old one no longer works.
    Resumed(Participant),
    /// The external id names a participant and the join brought no resume code: nothing changed.
    ResumeCodeNeeded,
    /// The resume code is not the participant's; `tries_left` more before it is locked.
    WrongResumeCode {
        /// Wrong codes still allowed.
        tries_left: i64,
    },
    /// [`RESUME_TRIES`] wrong codes were given for this participant: they go on only in the
    /// browser they joined from.
    ResumeLocked,
    /// The participant has finished (told only to a join that brought their key or their
    /// resume code). Their completion code was shown in the browser they used and is never shown
    /// to another.
    Finished,
}

impl Enrolment {
    /// The participant the join is now the session of, if any.
    pub fn participant(&self) -> Option<&Participant> {
        match self {
            Enrolment::New(p) | Enrolment::Resumed(p) => Some(p),
            _ => None,
        }
    }
}

/// A participant's row id: the store's key for them, which every table that belongs to a
/// participant refers to. It is not their number (their place in the study's join order, which
/// researchers see) and never leaves the server; the type keeps the two from being swapped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, sqlx::Type)]
#[sqlx(transparent)]
pub struct ParticipantId(i64);

/// The bare row id, for messages that say it is one ("participant row 5").
impl std::fmt::Display for ParticipantId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// A study's row id: the store's key for a study, which participants, priors and screenings
/// refer to. Not its slug (which people read); the type keeps it from being taken for a
/// participant's row id or number.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, sqlx::Type)]
#[sqlx(transparent)]
pub struct StudyId(pub(crate) i64);

/// The bare row id, for messages ("study 3 has no pseudonym key").
impl std::fmt::Display for StudyId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)
    }
}

impl StudyId {
    /// The row id as a number, for PostgreSQL's advisory locks and logs.
    pub fn get(self) -> i64 {
        self.0
    }
}

impl ParticipantId {
    /// The row id as a number: for seeds drawn per participant (which must not change) and logs.
    pub fn get(self) -> i64 {
        self.0
    }
}

/// A participant as stored.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Participant {
    /// Row id.
    pub id: ParticipantId,
    /// The study's row id.
    pub study: StudyId,
    /// Join order within the study (0-based).
    pub number: i64,
    /// What the counterbalancing is keyed on: the smallest number no participant who completed
    /// or is still active holds, when they started (see [`Store::start_participant`]); before
    /// that, the number they would take if they started then.
    pub condition_number: i64,
    /// An id given in the join link (e.g. a Prolific id).
    pub external_id: Option<String>,
    /// What the participant enters on another device to continue there: derived from the
    /// server's key, never stored (empty for a tombstone).
    pub resume_code: String,
    /// The assigned condition, once they have one: pilots are given theirs when they join,
    /// participants when they start ([`Store::start_participant`]).
    pub condition: Option<ConditionNames>,
    /// Shown when the participant finishes.
    pub completion_code: String,
    /// When they joined.
    pub joined_ms: i64,
    /// When they finished.
    pub finished_ms: Option<i64>,
    /// When they started (gave consent), and so took a place: `None` before.
    pub started_ms: Option<i64>,
    /// The kind of device joined from, as the page reported it.
    pub device: Option<Device>,
    /// The screen joined from, `WIDTHxHEIGHT@DENSITY` in CSS pixels, as the page reported it.
    pub screen: Option<String>,
    /// The recruiting platform's id of the study (Prolific's `STUDY_ID`), as the join gave it.
    pub recruiter_study: Option<String>,
    /// The recruiting platform's id of the submission (Prolific's `SESSION_ID`), as the join gave it.
    pub recruiter_session: Option<String>,
    /// A researcher trying the study, left out of every count, the analysis and the exports.
    pub pilot: bool,
    /// How their part ended, once it has.
    pub ending: Option<Ending>,
    /// How many participants (pilots left out) had completed the study when they joined: what
    /// decides whether a round with a warm start starts them from the crowd. `None` for those
    /// who joined before it was recorded.
    pub earlier_completed: Option<i64>,
}

/// How and when a participant's part in a study ended, and the code their end page gave.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Ending {
    /// How it ended.
    pub outcome: Outcome,
    /// When (Unix ms).
    pub at_ms: i64,
    /// The code shown for it, if the protocol gives the outcome one.
    pub code: Option<String>,
}

/// Why someone was turned away before they joined.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Screening {
    /// Their kind of device is not one the study accepts.
    Device,
    /// The study has all the participants it enrols.
    Full,
    /// The study is closed to new participants.
    Closed,
}

impl Screening {
    /// Every reason.
    pub const ALL: [Screening; 3] = [Screening::Device, Screening::Full, Screening::Closed];

    /// The store's and the API's name.
    pub fn name(self) -> &'static str {
        match self {
            Screening::Device => "device",
            Screening::Full => "full",
            Screening::Closed => "closed",
        }
    }
}

fn ending_from(row: &AnyRow) -> Result<Option<Ending>, StoreError> {
    let outcome: Option<String> = row.try_get("outcome")?;
    let Some(outcome) = outcome else { return Ok(None) };
    let outcome = outcome.parse::<Outcome>().map_err(|e| StoreError::Corrupt(e.to_string()))?;
    let at_ms: Option<i64> = row.try_get("outcome_ms")?;
    let at_ms = at_ms.ok_or_else(|| StoreError::Corrupt(format!("an outcome `{outcome}` without its time")))?;
    Ok(Some(Ending { outcome, at_ms, code: row.try_get("outcome_code")? }))
}

/// What a start did (see [`Store::start_participant`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Start {
    /// The participant took a place and this condition number.
    Started {
        /// Their condition number.
        condition_number: i64,
    },
    /// They had started before (a retried consent): nothing changed.
    AlreadyStarted,
    /// Every place is held: they did not start.
    Full,
}

/// What `condition_json` holds before a participant has a condition.
const NO_CONDITION: &str = "{}";

fn participant_from(key: &CredentialKey, row: &AnyRow) -> Result<Participant, StoreError> {
    let pilot: i64 = row.try_get("pilot")?;
    let id: i64 = row.try_get("id")?;
    let nonce: Option<String> = row.try_get("resume_nonce")?;
    Ok(Participant {
        resume_code: nonce.map(|n| key.resume_code(id, &n)).unwrap_or_default(),
        started_ms: row.try_get("started_ms")?,
        pilot: pilot != 0,
        ending: ending_from(row)?,
        id: row.try_get("id")?,
        study: row.try_get("study_id")?,
        number: row.try_get("number")?,
        condition_number: row.try_get("condition_number")?,
        external_id: row.try_get("external_id")?,
        condition: {
            let text: String = row.try_get("condition_json")?;
            // `{}`: enrolled, not yet given a condition.
            if text == NO_CONDITION {
                None
            } else {
                Some(crate::json_of(&text, format_args!("participant row {id}: their condition"))?)
            }
        },
        completion_code: row.try_get("completion_code")?,
        joined_ms: row.try_get("joined_ms")?,
        finished_ms: row.try_get("finished_ms")?,
        device: {
            let device: Option<String> = row.try_get("device")?;
            device.map(|d| d.parse::<Device>()).transpose().map_err(|e| StoreError::Corrupt(e.to_string()))?
        },
        screen: row.try_get("screen")?,
        recruiter_study: row.try_get("recruiter_study")?,
        recruiter_session: row.try_get("recruiter_session")?,
        earlier_completed: row.try_get("earlier_completed")?,
    })
}

const PARTICIPANT_COLUMNS: &str = "id, study_id, number, condition_number, external_id, resume_nonce, condition_json, completion_code, joined_ms, finished_ms, started_ms, device, screen, recruiter_study, recruiter_session, pilot, outcome, outcome_ms, outcome_code, earlier_completed";

impl Store {
    /// Adds a participant with the next join number of the study.
    pub async fn create_participant(&self, new: &NewParticipant<'_>) -> Result<Participant, StoreError> {
        match self.enrol(new).await? {
            Enrolment::New(p) | Enrolment::Resumed(p) => Ok(p),
            other => Err(StoreError::Conflict(format!("the join enrolled no one: {other:?}"))),
        }
    }

    /// Enrols a participant, or resumes the one this join's key enrolled before, or the one its
    /// external id names when it brings their resume code: then their session token becomes
    /// `new.token_hash` (the old token stops working) and nothing else about them changes, their
    /// number and condition least of all. See [`Enrolment`] for the joins that change nothing.
    ///
    /// A join takes no place: the participant takes one when they start
    /// ([`Store::start_participant`]). Until then their condition number is the one they would
    /// take if they started now.
    pub async fn enrol(&self, new: &NewParticipant<'_>) -> Result<Enrolment, StoreError> {
        let join_key = new.join_key.map(|k| self.key.join_key(new.study, new.external_id, k));
        let _gate = self.gate().await;
        // A join reads who holds which condition number and then inserts: the two must not
        // interleave with another join of the study. SQLite serialises writers (and the gate
        // above serialises this process); PostgreSQL takes a transaction-scoped lock on the study.
        let mut tx = self.pool.begin().await?;
        if self.backend == Backend::Postgres {
            sqlx::query("SELECT pg_advisory_xact_lock($1)").bind(new.study).execute(&mut *tx).await?;
        }
        // A join's own key (with the external id it came with) names the participant it made, so
        // it wins over the external id.
        let resumed = match &join_key {
            Some(key) => self.resume_by_join_key(&mut tx, new, key).await?,
            None => None,
        };
        let resumed = match (resumed, new.external_id) {
            (None, Some(id)) => self.resume_by_external_id(&mut tx, new, id, join_key.as_deref()).await?,
            (resumed, _) => resumed,
        };
        if let Some(enrolment) = resumed {
            // Finished: nothing was written, and the commit has nothing to keep.
            tx.commit().await?;
            return Ok(enrolment);
        }
        // A join that brings a resume code asks to continue: for an id that never took part
        // (or none) it is a code that resumes no one, never a new participant.
        if new.resume_code.is_some() {
            return Ok(Enrolment::WrongResumeCode { tries_left: RESUME_TRIES });
        }
        let condition_number = self.condition_number_for(&mut tx, new).await?;
        let participant = self.insert_participant(&mut tx, new, join_key.as_deref(), condition_number).await?;
        tx.commit().await?;
        Ok(Enrolment::New(participant))
    }

    /// The participant a retried join's key (`key`, keyed) made, now the session of the join's
    /// token; `Finished` if they have finished; `None`: the key names no one.
    async fn resume_by_join_key(
        &self,
        tx: &mut sqlx::Transaction<'_, sqlx::Any>,
        new: &NewParticipant<'_>,
        key: &str,
    ) -> Result<Option<Enrolment>, StoreError> {
        let found = sqlx::query(&format!(
            "SELECT {PARTICIPANT_COLUMNS} FROM participants WHERE study_id = $1 AND join_key = $2"
        ))
        .bind(new.study)
        .bind(key)
        .fetch_optional(&mut **tx)
        .await?;
        let Some(row) = found else { return Ok(None) };
        let participant = participant_from(&self.key, &row)?;
        if participant.finished_ms.is_some() || participant.ending.is_some() {
            return Ok(Some(Enrolment::Finished));
        }
        sqlx::query("UPDATE participants SET token_hash = $1 WHERE id = $2")
            .bind(new.token_hash)
            .bind(participant.id)
            .execute(&mut **tx)
            .await?;
        Ok(Some(Enrolment::Resumed(participant)))
    }

    /// What a join with external id `id` does to the participant it names, by the resume code
    /// the join brings (see [`Enrolment`]); `None`: the id names no one.
    async fn resume_by_external_id(
        &self,
        tx: &mut sqlx::Transaction<'_, sqlx::Any>,
        new: &NewParticipant<'_>,
        id: &str,
        join_key: Option<&str>,
    ) -> Result<Option<Enrolment>, StoreError> {
        let found = sqlx::query(&format!(
            "SELECT {PARTICIPANT_COLUMNS}, resume_failures, legacy_resume_hash FROM participants \
             WHERE study_id = $1 AND external_key = $2"
        ))
        .bind(new.study)
        .bind(id)
        .fetch_optional(&mut **tx)
        .await?;
        let Some(row) = found else { return Ok(None) };
        let participant = participant_from(&self.key, &row)?;
        let failures: i64 = row.try_get("resume_failures")?;
        let legacy: Option<String> = row.try_get("legacy_resume_hash")?;
        let right = |code: &str| {
            same_code(code, &participant.resume_code)
                || legacy.as_deref().is_some_and(|stored| {
                    let hashed = self.key.legacy_resume_code(participant.id.0, &credentials::normalised(code));
                    same_code(&hashed, stored)
                })
        };
        // Whether the id took part is told only to a join that brings their code: without
        // one, a finished participant and one still going get the same answer.
        let outcome = match new.resume_code {
            _ if failures >= RESUME_TRIES => Enrolment::ResumeLocked,
            None => Enrolment::ResumeCodeNeeded,
            Some(code) if right(code) => {
                if participant.finished_ms.is_some() || participant.ending.is_some() {
                    Enrolment::Finished
                } else {
                    // The new device's key now names them too, so its retried join finds
                    // them; the right code gives back the tries wrong ones took.
                    sqlx::query(
                        "UPDATE participants SET token_hash = $1, join_key = $2, resume_failures = 0 WHERE id = $3",
                    )
                    .bind(new.token_hash)
                    .bind(participant.started_ms.is_none().then_some(join_key).flatten())
                    .bind(participant.id)
                    .execute(&mut **tx)
                    .await?;
                    Enrolment::Resumed(participant)
                }
            }
            Some(_) => {
                sqlx::query("UPDATE participants SET resume_failures = resume_failures + 1 WHERE id = $1")
                    .bind(participant.id)
                    .execute(&mut **tx)
                    .await?;
                match RESUME_TRIES - failures - 1 {
                    0 => Enrolment::ResumeLocked,
                    tries_left => Enrolment::WrongResumeCode { tries_left },
                }
            }
        };
        Ok(Some(outcome))
    }

    /// The condition number a new participant would take: pilots theirs in turn among
    /// themselves, participants the smallest no one holds ([`StoreError::Full`] when every
    /// place is held).
    async fn condition_number_for(
        &self,
        tx: &mut sqlx::Transaction<'_, sqlx::Any>,
        new: &NewParticipant<'_>,
    ) -> Result<i64, StoreError> {
        if new.pilot {
            let row = sqlx::query("SELECT COUNT(*) AS n FROM participants WHERE study_id = $1 AND pilot <> 0")
                .bind(new.study)
                .fetch_one(&mut **tx)
                .await?;
            return Ok(row.try_get::<i64, _>("n")?);
        }
        let held = held_places(tx, new.study, new.idle_after_ms, None, self.now_ms()).await?;
        if let Some(cap) = new.max_participants
            && held.len() as i64 >= cap
        {
            return Err(StoreError::Full(format!("{} places held, at most {cap}", held.len())));
        }
        Ok((0..).find(|n| !held.contains(n)).unwrap_or(0))
    }

    /// Inserts a new participant with the next join number.
    async fn insert_participant(
        &self,
        tx: &mut sqlx::Transaction<'_, sqlx::Any>,
        new: &NewParticipant<'_>,
        join_key: Option<&str>,
        condition_number: i64,
    ) -> Result<Participant, StoreError> {
        let nonce = credentials::random_hex(16);
        let row = sqlx::query(&format!(
            "INSERT INTO participants (study_id, number, condition_number, token_hash, external_id, external_key, join_key, condition_json, completion_code, joined_ms, device, screen, resume_nonce, recruiter_study, recruiter_session, pilot, earlier_completed) \
             SELECT $1, COALESCE(MAX(number) + 1, 0), $2, $3, $4, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, \
             (SELECT COUNT(*) FROM participants WHERE study_id = $1 AND pilot = 0 AND outcome = 'completed') \
             FROM participants WHERE study_id = $1 \
             RETURNING {PARTICIPANT_COLUMNS}"
        ))
        .bind(new.study)
        .bind(condition_number)
        .bind(new.token_hash)
        .bind(new.external_id)
        .bind(join_key)
        .bind(NO_CONDITION)
        .bind(new.completion_code)
        .bind(self.now_ms())
        .bind(new.device.map(Device::name))
        .bind(new.screen)
        .bind(&nonce)
        .bind(new.recruiter.study)
        .bind(new.recruiter.session)
        .bind(i64::from(new.pilot))
        .fetch_one(&mut **tx)
        .await?;
        participant_from(&self.key, &row)
    }

    /// Starts a participant (they gave consent, `consent` being what the step stores): they
    /// take a place under `max_participants` and the smallest condition number that no one who
    /// completed or is still active holds, their condition becomes `condition(number)` and
    /// their join key is cleared (its job, finding them again for a retried join, ends once
    /// their page has used the token it gave). One transaction, in turn with the study's joins,
    /// so two starters never take the last place or the same number. Pilots keep the number
    /// their join gave them and take no place.
    pub async fn start_participant(
        &self,
        participant: &Participant,
        max_participants: Option<i64>,
        idle_after_ms: i64,
        consent: &attune_study::step_payload::StepPayload,
        condition: &(dyn Fn(i64) -> ConditionNames + Sync),
    ) -> Result<Start, StoreError> {
        let consent = serde_json::to_string(consent).map_err(|e| StoreError::Unavailable(e.to_string()))?;
        let _gate = self.gate().await;
        let mut tx = self.pool.begin().await?;
        if self.backend == Backend::Postgres {
            sqlx::query("SELECT pg_advisory_xact_lock($1)").bind(participant.study).execute(&mut *tx).await?;
        }
        let row = sqlx::query("SELECT started_ms, outcome FROM participants WHERE id = $1")
            .bind(participant.id)
            .fetch_one(&mut *tx)
            .await?;
        let started: Option<i64> = row.try_get("started_ms")?;
        let outcome: Option<String> = row.try_get("outcome")?;
        if started.is_some() {
            return Ok(Start::AlreadyStarted);
        }
        if outcome.is_some() {
            return Err(StoreError::Ended);
        }
        let condition_number = if participant.pilot {
            participant.condition_number
        } else {
            let held =
                held_places(&mut tx, participant.study, idle_after_ms, Some(participant.id), self.now_ms()).await?;
            if let Some(cap) = max_participants
                && held.len() as i64 >= cap
            {
                return Ok(Start::Full);
            }
            (0..).find(|n| !held.contains(n)).unwrap_or(0)
        };
        let now = self.now_ms();
        let names = crate::json_text(&condition(condition_number), "a condition")?;
        sqlx::query(
            "UPDATE participants SET started_ms = $1, condition_number = $2, condition_json = $3, join_key = NULL \
             WHERE id = $4",
        )
        .bind(now)
        .bind(condition_number)
        .bind(&names)
        .bind(participant.id)
        .execute(&mut *tx)
        .await?;
        sqlx::query(
            "INSERT INTO step_completions (participant_id, step, payload, completed_ms) VALUES ($1, $2, $3, $4) \
             ON CONFLICT (participant_id, step) DO NOTHING",
        )
        .bind(participant.id)
        .bind(attune_study::step_key::StepKey::Consent.to_string())
        .bind(consent)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(Start::Started { condition_number })
    }

    /// How many of a study's places are held now: by those who completed, and by those who
    /// started (gave consent), have not ended and made a request within `idle_after_ms`. One
    /// count, not a row each (the public study page asks on every visit).
    pub async fn places_held(&self, study: StudyId, idle_after_ms: i64) -> Result<i64, StoreError> {
        let row =
            sqlx::query(&format!("SELECT COUNT(*) AS n FROM participants WHERE study_id = $1 AND {HOLDS_A_PLACE}"))
                .bind(study)
                .bind(self.now_ms() - idle_after_ms)
                .fetch_one(&self.pool)
                .await?;
        Ok(row.try_get("n")?)
    }

    /// Hashes the resume codes stored as given before migration 0016 with this store's key, and
    /// gives their participants a derived code too (shown from now on; the old one still works).
    pub(crate) async fn seal_legacy_resume_codes(&self) -> Result<(), StoreError> {
        let _gate = self.gate().await;
        let mut tx = self.pool.begin().await?;
        let rows = sqlx::query("SELECT id, resume_code FROM participants WHERE resume_code IS NOT NULL")
            .fetch_all(&mut *tx)
            .await?;
        for row in rows {
            let id: i64 = row.try_get("id")?;
            let code: String = row.try_get("resume_code")?;
            sqlx::query(
                "UPDATE participants SET legacy_resume_hash = $1, resume_code = NULL, \
                 resume_nonce = COALESCE(resume_nonce, $2) WHERE id = $3",
            )
            .bind(self.key.legacy_resume_code(id, &credentials::normalised(&code)))
            .bind(credentials::random_hex(16))
            .bind(id)
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(())
    }

    /// Replaces a participant's condition (it depends on the join number, known after insert).
    pub async fn set_condition(
        &self,
        participant: ParticipantId,
        condition: &ConditionNames,
    ) -> Result<(), StoreError> {
        let names = crate::json_text(condition, "a condition")?;
        let _gate = self.gate().await;
        sqlx::query("UPDATE participants SET condition_json = $1 WHERE id = $2")
            .bind(&names)
            .bind(participant)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// A participant by their row id.
    pub async fn participant_by_id(&self, participant: ParticipantId) -> Result<Option<Participant>, StoreError> {
        let row = sqlx::query(&format!("SELECT {PARTICIPANT_COLUMNS} FROM participants WHERE id = $1"))
            .bind(participant)
            .fetch_optional(&self.pool)
            .await?;
        row.as_ref().map(|r| participant_from(&self.key, r)).transpose()
    }

    /// The study row id of a participant.
    pub async fn participants_study(&self, participant: ParticipantId) -> Result<StudyId, StoreError> {
        let row = sqlx::query("SELECT study_id FROM participants WHERE id = $1")
            .bind(participant)
            .fetch_one(&self.pool)
            .await?;
        Ok(row.try_get("study_id")?)
    }

    /// Ends a participant's part in the study with `outcome` and the code their end page shows,
    /// the first time only: the ending stored first is returned, whatever this call asked. From
    /// then on the database refuses every write for them ([`StoreError::Ended`]).
    ///
    /// A participant who declines consent keeps nothing but the outcome: their ids, device and
    /// screen are cleared with it (before consent nothing else was stored).
    pub async fn end_participant(
        &self,
        participant: ParticipantId,
        outcome: Outcome,
        code: Option<&str>,
    ) -> Result<Ending, StoreError> {
        let _gate = self.gate().await;
        let now = self.now_ms();
        let forget = if outcome == Outcome::Declined {
            ", external_id = NULL, external_key = NULL, device = NULL, screen = NULL, recruiter_study = NULL, recruiter_session = NULL"
        } else {
            ""
        };
        sqlx::query(&format!(
            "UPDATE participants SET outcome = $1, outcome_ms = $2, outcome_code = $3, \
             finished_ms = CASE WHEN $1 = 'completed' THEN $2 ELSE finished_ms END, join_key = NULL{forget} \
             WHERE id = $4 AND outcome IS NULL"
        ))
        .bind(outcome.name())
        .bind(now)
        .bind(code)
        .bind(participant)
        .execute(&self.pool)
        .await?;
        self.ending_of(participant)
            .await?
            .ok_or_else(|| StoreError::Conflict(format!("participant row {participant} does not exist")))
    }

    /// How a participant's part ended, read now (a session read a moment ago may predate it).
    pub async fn ending_of(&self, participant: ParticipantId) -> Result<Option<Ending>, StoreError> {
        let row = sqlx::query("SELECT outcome, outcome_ms, outcome_code FROM participants WHERE id = $1")
            .bind(participant)
            .fetch_optional(&self.pool)
            .await?;
        Ok(row.as_ref().map(ending_from).transpose()?.flatten())
    }

    /// Counts someone turned away before joining, keeping only why and when.
    pub async fn record_screening(&self, study: StudyId, why: Screening) -> Result<(), StoreError> {
        let _gate = self.gate().await;
        sqlx::query("INSERT INTO screenings (study_id, reason, at_ms) VALUES ($1, $2, $3)")
            .bind(study)
            .bind(why.name())
            .bind(self.now_ms())
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// How many were turned away before joining, by reason (every reason, zeros included).
    pub async fn screenings(&self, study: StudyId) -> Result<Vec<(Screening, i64)>, StoreError> {
        let rows = sqlx::query("SELECT reason, COUNT(*) AS n FROM screenings WHERE study_id = $1 GROUP BY reason")
            .bind(study)
            .fetch_all(&self.pool)
            .await?;
        let mut counts: Vec<(Screening, i64)> = Screening::ALL.iter().map(|&s| (s, 0)).collect();
        for row in rows {
            let reason: String = row.try_get("reason")?;
            let n: i64 = row.try_get("n")?;
            if let Some(c) = counts.iter_mut().find(|(s, _)| s.name() == reason) {
                c.1 = n;
            }
        }
        Ok(counts)
    }

    /// The participant holding a session token (by its hash).
    pub async fn participant_by_token(&self, token_hash: &str) -> Result<Option<Participant>, StoreError> {
        let row = sqlx::query(&format!("SELECT {PARTICIPANT_COLUMNS} FROM participants WHERE token_hash = $1"))
            .bind(token_hash)
            .fetch_optional(&self.pool)
            .await?;
        row.as_ref().map(|r| participant_from(&self.key, r)).transpose()
    }

    /// Every participant of a study, in join order.
    pub async fn participants(&self, study: StudyId) -> Result<Vec<Participant>, StoreError> {
        let rows =
            sqlx::query(&format!("SELECT {PARTICIPANT_COLUMNS} FROM participants WHERE study_id = $1 ORDER BY number"))
                .bind(study)
                .fetch_all(&self.pool)
                .await?;
        rows.iter().map(|r| participant_from(&self.key, r)).collect::<Result<_, _>>()
    }

    /// The participant of a study whom an external id (a Prolific id) names, if any.
    pub async fn participant_by_external_id(
        &self,
        study: StudyId,
        id: &str,
    ) -> Result<Option<Participant>, StoreError> {
        let row = sqlx::query(&format!(
            "SELECT {PARTICIPANT_COLUMNS} FROM participants WHERE study_id = $1 AND external_key = $2"
        ))
        .bind(study)
        .bind(id)
        .fetch_optional(&self.pool)
        .await?;
        row.as_ref().map(|r| participant_from(&self.key, r)).transpose()
    }

    /// One participant of a study by join order (`number`), if there is one.
    pub async fn participant_by_number(&self, study: StudyId, number: i64) -> Result<Option<Participant>, StoreError> {
        let row =
            sqlx::query(&format!("SELECT {PARTICIPANT_COLUMNS} FROM participants WHERE study_id = $1 AND number = $2"))
                .bind(study)
                .bind(number)
                .fetch_optional(&self.pool)
                .await?;
        row.as_ref().map(|r| participant_from(&self.key, r)).transpose()
    }

    /// Gives a participant who lost their resume code, or locked it with wrong tries, a new code
    /// and all their tries back, with the audit log's line (one transaction), and returns the
    /// code. The old code stops working; the participant's own browser is not affected.
    pub async fn reset_resume_code(
        &self,
        study_slug: &str,
        participant: &Participant,
        by: &crate::Actor,
    ) -> Result<String, StoreError> {
        let nonce = credentials::random_hex(16);
        let _gate = self.gate().await;
        let mut tx = self.pool.begin().await?;
        sqlx::query(
            "UPDATE participants SET resume_nonce = $1, legacy_resume_hash = NULL, resume_failures = 0 WHERE id = $2",
        )
        .bind(&nonce)
        .bind(participant.id.0)
        .execute(&mut *tx)
        .await?;
        let detail = format!("participant {}: a new resume code", participant.number);
        crate::audit::append(
            &mut *tx,
            self.now_ms(),
            by,
            Some(study_slug),
            crate::AuditAction::ResumeCodeReset,
            &detail,
        )
        .await?;
        tx.commit().await?;
        Ok(self.key.resume_code(participant.id.0, &nonce))
    }
}

/// Whether a resume code given matches the participant's: case and the separators people type
/// (spaces, dashes) aside, compared in time that does not depend on where they differ. An empty
/// stored code (none was ever made) matches nothing.
fn same_code(given: &str, stored: &str) -> bool {
    let norm = |s: &str| -> Vec<u8> {
        s.bytes().filter(|b| b.is_ascii_alphanumeric()).map(|b| b.to_ascii_uppercase()).collect()
    };
    let (a, b) = (norm(given), norm(stored));
    if b.is_empty() || a.len() != b.len() {
        return false;
    }
    a.iter().zip(&b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// The condition numbers of a study's held places (see [`HOLDS_A_PLACE`]), `except` one
/// participant (the one starting).
async fn held_places(
    tx: &mut sqlx::Transaction<'_, sqlx::Any>,
    study: StudyId,
    idle_after_ms: i64,
    except: Option<ParticipantId>,
    now_ms: i64,
) -> Result<std::collections::HashSet<i64>, StoreError> {
    let rows = sqlx::query(&format!(
        "SELECT condition_number FROM participants WHERE study_id = $1 AND {HOLDS_A_PLACE} AND id <> $3"
    ))
    .bind(study)
    .bind(now_ms - idle_after_ms)
    .bind(except.map_or(-1, |p| p.0))
    .fetch_all(&mut **tx)
    .await?;
    rows.iter().map(|r| Ok(r.try_get("condition_number")?)).collect()
}
