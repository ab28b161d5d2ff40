//! Who a join lets in: a new participant while the study takes them, the same participant again
//! (by their browser's join key or their resume code), or one answer for every join that does
//! neither, so that a stranger learns nothing of who took part.
//!
//! The caller has checked the join's shape (its ids printable, its key and code well formed)
//! and the rates; this decides against the protocol and the store, and records why a join was
//! turned away (the console counts those, nothing else is kept of them).

use crate::{ServiceError, StudyRuntime};
use attune_store::{Participant, RecruiterIds, Screening, Store, StoreError};
use attune_study::devices::Device;
use attune_study::protocol::Enrolment;

/// A join, as the study takes it.
#[derive(Clone, Copy, Debug)]
pub struct JoinRequest<'a> {
    /// The recruiter's id of the participant.
    pub external_id: Option<&'a str>,
    /// The recruiter's ids of the study and the submission.
    pub recruiter: RecruiterIds<'a>,
    /// The key the participant's browser keeps, to come back without a code.
    pub join_key: Option<&'a str>,
    /// A resume code, to go on on another device.
    pub resume_code: Option<&'a str>,
    /// The kind of device, as the page decided it.
    pub device: Option<Device>,
    /// The screen, as stored (`WIDTHxHEIGHT@DENSITY`).
    pub screen: Option<&'a str>,
}

/// Whom a join let in.
#[derive(Debug)]
pub enum Enrolled {
    /// Someone new.
    New(Participant),
    /// Someone who joined before, on this browser or with their resume code.
    Resumed(Participant),
}

/// Why a join was turned away, in the words the participant reads.
#[derive(Debug, thiserror::Error)]
pub enum JoinRefused {
    /// The study takes no one new (and the join did not resume).
    #[error("this study is closed to new participants; if you took part before, enter your resume code to go on")]
    Closed,
    /// The study has its participants (and the join did not resume).
    #[error("this study has all the participants it needs; if you took part before, enter your resume code to go on")]
    Full,
    /// The device is not one the protocol accepts.
    #[error("this study cannot be done on a {device}; please open the link on {accepted}")]
    Device {
        /// The device that joined.
        device: Device,
        /// What to use instead, in words.
        accepted: String,
    },
    /// A code that does not resume: wrong, locked, or of an id that never took part (one
    /// answer for all three).
    #[error(
        "that code does not continue this id's study here. Check it and try again: after a few wrong codes, \
         continuing on another device is locked (then go on on the device you started on, or write to the \
         researcher)"
    )]
    WrongResumeCode,
    /// The id joined before, from another browser: it needs its resume code.
    #[error(
        "this id has joined the study before: to continue on this device, enter the resume code the study \
         shows on the device you joined from (or go on there)"
    )]
    ResumeCodeNeeded,
    /// The id's part has ended (told only to a join that brings the right code).
    #[error("this id's part in the study has ended; its code was shown on the device it took part on")]
    AlreadyFinished,
    /// The store failed.
    #[error(transparent)]
    Store(#[from] StoreError),
}

/// Turns away a device the protocol does not accept (counted, nothing else kept): checked
/// before anything of the join is read further, so a refused device leaves nothing behind.
pub async fn admit_device(store: &Store, study: &StudyRuntime, device: Option<Device>) -> Result<(), JoinRefused> {
    let devices = &study.protocol.devices;
    match device {
        Some(d) if !devices.accepts(d) => {
            store.record_screening(study.id, Screening::Device).await?;
            Err(JoinRefused::Device { device: d, accepted: devices.in_words() })
        }
        _ => Ok(()),
    }
}

/// Enrols a join into `study` with the session token's hash `token_hash`, or says why not (its
/// device admitted by [`admit_device`] before).
pub async fn enrol(
    store: &Store,
    study: &StudyRuntime,
    join: &JoinRequest<'_>,
    token_hash: &str,
) -> Result<Enrolled, JoinRefused> {
    let closed = study.protocol.enrolment == Enrolment::Closed;
    let max_participants = match study.protocol.enrolment {
        Enrolment::Open { max_participants } => max_participants.map(i64::from),
        Enrolment::Closed => Some(0),
    };
    let idle_after_ms = study.protocol.idle_after.as_millis() as i64;
    let code: String = crate::new_token().chars().take(10).collect::<String>().to_uppercase();
    let enrolment = store
        .enrol(&attune_store::NewParticipant {
            study: study.id,
            token_hash,
            external_id: join.external_id,
            recruiter: join.recruiter,
            join_key: join.join_key,
            resume_code: join.resume_code,
            max_participants,
            device: join.device,
            screen: join.screen,
            completion_code: &code,
            idle_after_ms,
            pilot: false,
        })
        .await;
    // On a study that takes no one new, every join that does not resume gets one answer, whether
    // or not its id took part: a list of ids tells a stranger nothing.
    let over = || async {
        let why = if closed { Screening::Closed } else { Screening::Full };
        store.record_screening(study.id, why).await?;
        Ok::<_, JoinRefused>(if closed { JoinRefused::Closed } else { JoinRefused::Full })
    };
    let enrolment = match enrolment {
        Ok(e) => e,
        Err(StoreError::Full(_)) if join.resume_code.is_some() => return Err(JoinRefused::WrongResumeCode),
        Err(StoreError::Full(_)) => return Err(over().await?),
        Err(other) => return Err(other.into()),
    };
    match enrolment {
        attune_store::Enrolment::New(p) => Ok(Enrolled::New(p)),
        attune_store::Enrolment::Resumed(p) => Ok(Enrolled::Resumed(p)),
        attune_store::Enrolment::ResumeCodeNeeded => {
            let full = match max_participants {
                Some(cap) => store.places_held(study.id, idle_after_ms).await? >= cap,
                None => false,
            };
            Err(if full { over().await? } else { JoinRefused::ResumeCodeNeeded })
        }
        attune_store::Enrolment::WrongResumeCode { .. } | attune_store::Enrolment::ResumeLocked => {
            Err(JoinRefused::WrongResumeCode)
        }
        attune_store::Enrolment::Finished => Err(JoinRefused::AlreadyFinished),
    }
}

pub use attune_study::counterbalance::ConditionNames;

/// Enrols a pilot of `study` (a researcher trying it): the real flow, no place and no condition
/// number of the participants'. Its number and session token.
pub async fn enrol_pilot(store: &Store, study: &StudyRuntime) -> Result<(i64, String), ServiceError> {
    let token = crate::new_token();
    let enrolment = store
        .enrol(&attune_store::NewParticipant {
            study: study.id,
            token_hash: &token_hash(&token),
            external_id: None,
            recruiter: attune_store::RecruiterIds::default(),
            join_key: None,
            resume_code: None,
            max_participants: None,
            device: None,
            screen: None,
            completion_code: &crate::ending::new_completion_code(),
            idle_after_ms: study.protocol.idle_after.as_millis() as i64,
            pilot: true,
        })
        .await?;
    let attune_store::Enrolment::New(p) = enrolment else {
        return Err(ServiceError::Failed("a pilot's new token resumed someone".into()));
    };
    set_condition_names(store, &study.protocol, &p).await?;
    Ok((p.number, token))
}

/// Stores the condition names of a pilot just enrolled (their condition follows from the
/// number enrolment gave them).
pub async fn set_condition_names(
    store: &Store,
    protocol: &attune_study::protocol::Protocol,
    p: &attune_store::Participant,
) -> Result<(), StoreError> {
    store.set_condition(p.id, &condition_names(protocol, p.condition_number)).await?;
    Ok(())
}

/// The condition of condition number `number`, as stored with a participant.
pub fn condition_names(protocol: &attune_study::protocol::Protocol, number: i64) -> ConditionNames {
    ConditionNames::of(protocol, &attune_study::counterbalance::Condition::assign(protocol, number as u32))
}

/// The hash a session token is stored as (SHA-256, hex): a leaked database opens no session.
pub fn token_hash(token: &str) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(token.as_bytes()).iter().map(|b| format!("{b:02x}")).collect()
}
