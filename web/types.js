// @ts-check
// The JSON the pages read from the server and send to it, as types for TypeScript's checker
// (web/jsconfig.json, run by web/tests/typecheck.test.mjs). Nothing imports this file at run
// time: modules name these types in `@import` comments.
//
// Every type the server's OpenAPI document describes is an alias of the type openapi-typescript
// generated from it (web/api/openapi.d.ts, from the committed document web/api/openapi.json):
// no field of the server's is written here, so a field renamed, retyped or made nullable in Rust
// is a type error in the module that reads it. scripts/web-types writes the document and the
// types again; server/app/tests/openapi_document.rs and web/tests/openapi.test.mjs fail until it
// has. An alias keeps the name the modules use: the schema's own, but for `Camera`, the render
// stream's messages and the steps one by one (the document has one union of all the steps, and
// one of all the messages). A field the document does not require is optional in the generated
// types, and a nullable one `| null`; every `Option` of the server's is both, since the document
// does not say whether the server leaves it out or sends null (it does either, field by field),
// so a module tests such a field with `== null`.
//
// The render stream is a WebSocket, no operation of the document, but its messages both ways are
// among the document's schemas (`ClientMessage`, `ServerMessage`), so they are aliases too, as
// are the interaction events an answer carries (`InteractionEvent`). No wire type is written by
// hand.

export {};

/** @import { components } from './api/openapi' */
/** @typedef {components['schemas']} Schemas */

// ---- the participant API --------------------------------------------------------------------

/** @typedef {Schemas['Device']} Device */
/** @typedef {Schemas['StudyInfo']} StudyInfo `GET /api/studies/{slug}` */
/** @typedef {Schemas['Join']} Join `POST /api/studies/{slug}/join`'s body */
/** @typedef {Schemas['Joined']} Joined its reply */
/** @typedef {Schemas['ScreenedOutIds']} ScreenedOutIds `POST /api/studies/{slug}/screened-out`'s body */
/** @typedef {Schemas['EndPage']} EndPage its reply, and a participant's last step */
/** @typedef {Schemas['Outcome']} Outcome */
/** @typedef {Schemas['RoundInfo']} RoundInfo */
/** @typedef {Schemas['RewardRoundInfo']} RewardRoundInfo */
/** @typedef {Schemas['WorkedExample']} WorkedExample */
/** @typedef {Schemas['QuizItem']} QuizItem */
/** @typedef {Schemas['QuizTry']} QuizTry */
/** @typedef {Schemas['ContextValue']} ContextValue */

/** @typedef {Schemas['StepView']} StepView the step a participant is on */
/** @typedef {Schemas['StepKind']} StepKind */
/** @typedef {Schemas['CurrentStep']} CurrentStep `GET /api/session/step`, and each `step` event of `GET /api/session/events` */
/** @typedef {Extract<StepView, { kind: 'consent' }>} ConsentStep */
/** @typedef {Extract<StepView, { kind: 'instructions' }>} InstructionsStep */
/** @typedef {Extract<StepView, { kind: 'comprehension' }>} ComprehensionStep */
/** @typedef {Extract<StepView, { kind: 'preference' }>} PreferenceStep */
/** @typedef {Extract<StepView, { kind: 'attention_check' }>} AttentionCheckStep */
/** @typedef {Extract<StepView, { kind: 'query' }>} QueryStep */
/** @typedef {Extract<StepView, { kind: 'questionnaire' }>} QuestionnaireStep */
/** @typedef {Extract<StepView, { kind: 'break' }>} BreakStep */
/** @typedef {Extract<StepView, { kind: 'likert' }>} LikertStep */
/** @typedef {Extract<StepView, { kind: 'ranking' }>} RankingStep */
/** @typedef {Extract<StepView, { kind: 'reward_query' }>} RewardQueryStep */
/** @typedef {Extract<StepView, { kind: 'reward_break' }>} RewardBreakStep */
/** @typedef {Extract<StepView, { kind: 'behaviour' }>} BehaviourStep */
/** @typedef {Extract<StepView, { kind: 'done' }>} DoneStep */

/** @typedef {Schemas['QueryView']} QueryView `GET /api/session/query` */
/** @typedef {Schemas['RewardQueryView']} RewardQueryView `GET /api/session/reward-query` */
/** @typedef {Schemas['Answer']} Answer */
/** @typedef {Schemas['Via']} Via how a state was shown or an answer given */
/** @typedef {Schemas['AnswerBody']} AnswerBody `POST /api/session/answer`'s body */
/** @typedef {Schemas['AnswerAck']} AnswerAck its reply */
/** @typedef {Schemas['AnswerRecord']} AnswerRecord */
/** @typedef {Schemas['Completion']} Completion `POST /api/session/steps`'s body: one of a kind per step kind, told apart by `kind` */
/** @typedef {Schemas['BehaviourEventBody']} BehaviourEventBody */
/** @typedef {Schemas['BehaviourAction']} BehaviourAction what a participant did to a behaviour: its `kind` */
/** @typedef {Schemas['CompletionAck']} CompletionAck its reply, and `POST /api/session/decline`'s and `withdraw`'s */
/** @typedef {Schemas['Withdrawal']} Withdrawal `POST /api/session/withdraw`'s body */
/** @typedef {Schemas['ErrorBody']} ErrorBody a refusal's body (with a 4xx or 5xx) */

// ---- the render stream (/api/stream): what the server sends --------------------------------

/** @typedef {Schemas['ServerMessage']} StreamMessage */
/** @typedef {Extract<StreamMessage, { type: 'ready' }>} ReadyMessage */
/** @typedef {Extract<StreamMessage, { type: 'frame' }>} FrameMessage the next binary message is its picture */
/** @typedef {Extract<StreamMessage, { type: 'error' }>} StreamError */
/** @typedef {Extract<StreamMessage, { type: 'unavailable' }>} StreamUnavailable */
/** @typedef {Extract<StreamMessage, { type: 'closing' }>} StreamClosing */
/** @typedef {Schemas['FrameLimits']} FrameLimits */
/** @typedef {Schemas['CameraRequest']} Camera degrees, degrees, metres: a frame's camera, and a view's */
/** @typedef {Schemas['ImageFormat']} ImageFormat */
/** @typedef {Schemas['RewardVariant']} RewardVariant */

// ---- the researcher API ---------------------------------------------------------------------

/** @typedef {Schemas['ServerLoad']} ServerLoad `GET /api/researcher/server` */
/** @typedef {Schemas['Studies']} Studies `GET /api/researcher/studies` */
/** @typedef {Schemas['StudyOverview']} StudyOverview */
/** @typedef {Schemas['RoundOverview']} RoundOverview */
/** @typedef {Schemas['TokenView']} TokenView */
/** @typedef {Schemas['Role']} Role */
/** @typedef {Schemas['Participants']} Participants `GET .../participants` */
/** @typedef {Schemas['ParticipantOverview']} ParticipantOverview */
/** @typedef {Schemas['StepSummary']} StepSummary */
/** @typedef {Schemas['ConditionNames']} ConditionNames */
/** @typedef {Schemas['OutcomeCount']} OutcomeCount */
/** @typedef {Schemas['JoinBursts']} JoinBursts */
/** @typedef {Schemas['ScreeningCount']} ScreeningCount */
/** @typedef {Schemas['ParticipantQuality']} ParticipantQuality */
/** @typedef {Schemas['Tally']} Tally */
/** @typedef {Schemas['Balance']} Balance `GET .../balance` */
/** @typedef {Schemas['ConditionCount']} ConditionCount */
/** @typedef {Schemas['Jobs']} Jobs `GET .../jobs` */
/** @typedef {Schemas['JobView']} JobView */
/** @typedef {Schemas['ResponseTimes']} ResponseTimes `GET .../response-times` */
/** @typedef {Schemas['RoundTimes']} RoundTimes */
/** @typedef {Schemas['Summary']} Summary */
/** @typedef {Schemas['AuditLog']} AuditLog `GET .../audit` */
/** @typedef {Schemas['AuditEntry']} AuditEntry */
/** @typedef {Schemas['PilotSession']} PilotSession `POST .../pilots` */
/** @typedef {Schemas['ErasedPilots']} ErasedPilots `DELETE .../pilots` */
/** @typedef {Schemas['NewResumeCode']} NewResumeCode `POST .../participants/{number}/resume-code` */
/** @typedef {Schemas['ParticipantAnswers']} ParticipantAnswers `GET .../participants/{number}/answers` */
/** @typedef {Schemas['Models']} Models `GET .../participants/{number}/models` */
/** @typedef {Schemas['ModelView']} ModelView */
/** @typedef {Schemas['ParticipantRewards']} ParticipantRewards `GET .../participants/{number}/rewards` */
/** @typedef {Schemas['RewardRoundView']} RewardRoundView */
/** @typedef {Schemas['RewardView']} RewardView */
/** @typedef {Schemas['FeatureRead']} FeatureRead */
/** @typedef {Schemas['ContextView']} ContextView */
/** @typedef {Schemas['BehaviourView']} BehaviourView */
/** @typedef {Schemas['ChoiceView']} ChoiceView */
/** @typedef {Schemas['WarmStartView']} WarmStartView `GET .../warm-start` */
/** @typedef {Schemas['PriorView']} PriorView */
/** @typedef {Schemas['WarmModelView']} WarmModelView */
/** @typedef {Schemas['Analysis']} Analysis `GET .../analysis` */
/** @typedef {Schemas['RoundAnalysis']} RoundAnalysis */
/** @typedef {Schemas['Sample']} Sample */
/** @typedef {Schemas['Scores']} Scores */
/** @typedef {Schemas['LikertItem']} LikertItem */
/** @typedef {Schemas['RmAnova']} RmAnova */
/** @typedef {Schemas['Friedman']} Friedman */
/** @typedef {Schemas['Effect']} Effect */
/** @typedef {Schemas['PostHoc']} PostHoc */
/** @typedef {Schemas['RewardRoundAnalysis']} RewardRoundAnalysis */
/** @typedef {Schemas['ContextChoices']} ContextChoices */
/** @typedef {Schemas['OverallChoices']} OverallChoices */

// ---- the render stream: what the page sends --------------------------------------------------
// One `Show` schema serves both viewers, its fields for the other one optional; the server takes
// from a participant only their own query's states, models and behaviours (by position), and from
// a researcher any participant's (by study, participant and round). The aliases below pick each
// viewer's fields out of the generated variant, with those made required: no field is written here.

/**
 * `T` with the fields `K` present and not null.
 * @template T
 * @template {keyof T} K
 * @typedef {Omit<T, K> & { [P in K]-?: NonNullable<T[P]> }} Given
 */

/** @typedef {Schemas['ClientMessage']} ClientMessage */
/** @typedef {Schemas['AuthMessage']} AuthMessage the first message, with a session or researcher token */
/** @typedef {Schemas['CameraPreset']} CameraPreset a named camera of a view */
/** @typedef {Schemas['Show']} Show what a view asks the stream to draw */
/** @typedef {Extract<Show, { kind: 'state' }>} StateShow a state (1 or 2) of the participant's current query */
/** @typedef {Extract<Show, { kind: 'model' }>} AnyModelShow */
/** @typedef {Extract<Show, { kind: 'behaviour' }>} AnyBehaviourShow */
/** @typedef {Pick<Given<AnyModelShow, 'position'>, 'kind' | 'position' | 'context'>} ModelShow the participant's k-th model of the round, in a context (its index) */
/**
 * @typedef {Pick<Given<AnyModelShow, 'study' | 'participant' | 'round' | 'n_answers'>,
 *   'kind' | 'study' | 'participant' | 'round' | 'n_answers' | 'context'>} LearnedShow a participant's learned model, for a researcher
 */
/** @typedef {Extract<Show, { kind: 'base' }>} BaseShow a round's base feature, for a researcher */
/**
 * @typedef {Pick<Given<AnyBehaviourShow, 'which'>, 'kind' | 'which' | 'frame'>} BehaviourShow frame `frame` (from 0)
 *   of the behaviour shown as Behaviour `which` on the participant's current comparison
 */
/**
 * @typedef {Pick<Given<AnyBehaviourShow, 'study' | 'participant' | 'round' | 'context' | 'reward'>,
 *   'kind' | 'study' | 'participant' | 'round' | 'context' | 'reward' | 'frame'>} RewardBehaviourShow a frame of a
 *   participant's behaviour, for a researcher
 */
/** @typedef {StateShow | ModelShow | BehaviourShow} ParticipantShow */
/** @typedef {LearnedShow | BaseShow | RewardBehaviourShow} ResearcherShow */

/**
 * A view asked for: `seq` comes back in its frame; `preset` overrides `camera`. `S` narrows what
 * it shows to one viewer's.
 * @template {Show} [S=Show]
 * @typedef {Omit<Schemas['ViewMessage'], 'show'> & { show: S }} ViewMessage
 */

/**
 * What the participant did on the query screen before answering, sent with the answer (at
 * most 1000); `t_ms` counts from the query screen being drawn.
 * @typedef {Schemas['InteractionEvent']} InteractionEvent
 */
