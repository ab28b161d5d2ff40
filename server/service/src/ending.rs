//! How a participant's part ends: the code their end page shows, the page itself, and when
//! their time has run out.

use crate::{ServiceError, Session};
use attune_store::{Ending, Participant, Store};
use attune_study::flow::Step;
use attune_study::outcome::{CompletionCode, Outcome, RedirectValues};
use attune_study::protocol::Protocol;
use attune_study::screen::EndPage;

/// The code the end page of `outcome` shows (`[completion.codes]` of the protocol), if any.
pub fn outcome_code(protocol: &Protocol, outcome: Outcome, p: &Participant) -> Option<String> {
    match protocol.completion.code(outcome)? {
        CompletionCode::Fixed(code) => Some(code.clone()),
        CompletionCode::Generated if outcome == Outcome::Completed => Some(p.completion_code.clone()),
        CompletionCode::Generated => Some(new_completion_code()),
    }
}

/// A code made for one participant: ten letters and digits, unguessable.
pub fn new_completion_code() -> String {
    crate::new_token().chars().filter(char::is_ascii_alphanumeric).take(10).collect::<String>().to_uppercase()
}

/// Ends the participant's part with `outcome`, with its code (the first ending stands: a second
/// returns it).
pub async fn end(store: &Store, s: &Session, outcome: Outcome) -> Result<Ending, ServiceError> {
    let code = outcome_code(&s.study.protocol, outcome, &s.participant);
    Ok(store.end_participant(s.participant.id, outcome, code.as_deref()).await?)
}

/// The end page of a participant whose part has ended.
pub fn end_page(s: &Session, ending: Ending) -> EndPage {
    let p = &s.participant;
    let ids = RedirectValues {
        code: None,
        external_id: p.external_id.as_deref(),
        study_id: p.recruiter_study.as_deref(),
        session_id: p.recruiter_session.as_deref(),
    };
    let mut page = EndPage::of(&s.study.protocol, ending.outcome, ending.code, ids);
    // Someone who joined is screened out only by the comprehension quiz, and what they gave is
    // kept (unlike those turned away before joining).
    if ending.outcome == Outcome::ScreenedOut {
        page.message = "The answers to the questions on the instructions were not right within the tries the study \
                        gives, so it ends here. Thank you for your time: please go back to the recruiter with the code."
            .into();
    }
    page
}

/// The moment a participant's time runs out, if the study has a limit.
pub fn deadline_ms(s: &Session) -> Option<i64> {
    s.study.protocol.time_limit.map(|limit| s.participant.joined_ms + limit.as_millis() as i64)
}

/// Whether the participant is past their study's time limit and not in the middle of a query
/// that was served in time (an answer begun is never cut: they finish it, then the study ends).
pub async fn out_of_time(store: &Store, s: &Session, step: &Step) -> Result<bool, ServiceError> {
    let Some(deadline) = deadline_ms(s) else { return Ok(false) };
    if store.now_ms() <= deadline {
        return Ok(false);
    }
    let begun = match *step {
        Step::Query { round, index } => Some((&s.study.protocol.rounds[round].id, index)),
        Step::RewardQuery { round, index } => Some((&s.study.protocol.reward_rounds[round].id, index)),
        _ => None,
    };
    if let Some((id, index)) = begun
        && let Some(served) = store.served_at(s.participant.id, id, index as i64).await?
        && served <= deadline
    {
        return Ok(false);
    }
    Ok(true)
}
