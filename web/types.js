// @ts-check
// The JSON the pages read from the server and send to it, as JSDoc types for TypeScript's checker
// (web/jsconfig.json, run by web/tests/typecheck.test.mjs). Nothing imports this file at run
// time: modules name these types in `@import` comments. The fields are the server's, as
// server/http/src/participant.rs, researcher.rs, reward_round.rs and stream.rs write them, and a
// type is named after the server's struct where it has one; a field the server may leave out is
// optional here, one it sends as null is `| null`. A route test (`web_types_name_the_fields_of_the_openapi_document`
// in server/http/src/tests.rs) holds every object type named after a schema of /api/openapi.json
// to that schema's fields, and the stream's messages to the server's `ServerMessage`.

export {};

// ---- the participant API --------------------------------------------------------------------

/**
 * A kind of device, in the protocol's words.
 * @typedef {'desktop' | 'tablet' | 'phone'} Device
 */

/**
 * `GET /api/studies/{slug}`: what the join page needs before anyone joins.
 * @typedef {object} StudyInfo
 * @property {string} slug
 * @property {string} title
 * @property {Device[]} devices the kinds of device that may join
 * @property {string} devices_in_words what to use instead ("a desktop or laptop computer, or a tablet")
 * @property {'open' | 'full' | 'closed'} enrolment whether it takes new participants
 */

/**
 * `POST /api/studies/{slug}/join`, answered 201.
 * @typedef {object} Joined
 * @property {string} token the session's bearer token
 * @property {number} participant the participant's number in the study
 * @property {string} study the study's slug
 * @property {boolean} resumed whether the join's key, or its external id with the resume code, named a participant who had joined before
 * @property {string} resume_code what the participant enters on another device to continue there
 */

/**
 * A round as a step gives it.
 * @typedef {object} RoundInfo
 * @property {string} id the protocol's id of the round ("stove")
 * @property {number} number its place in this participant's order of rounds, from 1
 * @property {number} of how many rounds the study has
 * @property {string} environment what the robot carries ("utensil")
 * @property {string} feature the base feature's key ("stove")
 * @property {string} feature_name the feature in words ("distance to the stove")
 * @property {string} context the context's key ("heat")
 * @property {number[]} context_values the values of the context its models can be shown in, lowest first
 * @property {string[]} varying the contexts that vary in its queries ("heat", "sharpness")
 */

/**
 * The worked example of the last instruction page.
 * @typedef {object} WorkedExample
 * @property {string} environment
 * @property {string} feature
 * @property {string} text
 */

/**
 * What every step may have besides its kind: the key its completion is stored under, for the
 * steps that are completed (sent back with the completion, so that a re-sent one is recognised).
 * @typedef {object} StepBase
 * @property {string} [at]
 * @property {string} [resume_code] what the participant enters on another device to continue there (not once finished)
 * @property {number} [time_left_ms] before the study's time limit ends it, for a study with one
 * @property {number} [warning_ms] how long before the limit to warn, with `time_left_ms`
 */

/** @typedef {StepBase & { kind: 'consent', title: string, text: string }} ConsentStep */
/**
 * @typedef {StepBase & { kind: 'instructions', page: number, pages: number, text: string,
 *   example: WorkedExample | null }} InstructionsStep `page` from 0; the example only on the last page
 */
/**
 * A question of the comprehension quiz (which option is right is never sent).
 * @typedef {object} QuizItem
 * @property {string} question
 * @property {string[]} options
 */
/**
 * A try at the quiz, as the next try shows it.
 * @typedef {object} QuizTry
 * @property {number[]} chosen the option chosen per question, from 0
 * @property {number[]} wrong the questions answered wrongly, from 0
 */
/**
 * @typedef {StepBase & { kind: 'comprehension', attempt: number, tries: number, questions: QuizItem[],
 *   last_try: QuizTry | null, instructions: string[] }} ComprehensionStep `attempt` from 0; the instructions to read again
 */
/** @typedef {StepBase & { kind: 'preference', round: RoundInfo, prompt: string }} PreferenceStep */
/**
 * @typedef {StepBase & { kind: 'attention_check', round: RoundInfo, check: number, answered: number, total: number,
 *   prompt: string, environment: string, feature: string, context: string, states: [number[], number[]] }} AttentionCheckStep
 *   the query screen with a question that says which answer to give; `states` are the last query's
 */
/** @typedef {StepBase & { kind: 'query', round: RoundInfo, index: number, total: number, prompt: string }} QueryStep */
/**
 * @typedef {StepBase & { kind: 'questionnaire', round: RoundInfo, questionnaire: string,
 *   items: string[], min: number, max: number }} QuestionnaireStep `questionnaire`: `sus` or `nasa_tlx`
 */
/** @typedef {StepBase & { kind: 'break', round: RoundInfo, models_ready: number, models_total: number }} BreakStep */
/**
 * @typedef {StepBase & { kind: 'likert', round: RoundInfo, position: number, model_label: string,
 *   models: number, items: string[], min: number, max: number }} LikertStep
 *   `position`: the model rated, from 0, in this participant's order; `models`: how many there are
 */
/** @typedef {StepBase & { kind: 'ranking', round: RoundInfo, models: string[] }} RankingStep `models`: their labels, in order */

/**
 * A reward round as its steps give it: after the feature rounds, the robot learns what the
 * participant wants overall from the features they taught.
 * @typedef {object} RewardRoundInfo
 * @property {string} id the round's id
 * @property {string} environment
 * @property {string[]} taught the features the robot's reward reads that the participant taught, in their words ("distance to the stove")
 * @property {string[]} features the same features by key ("stove"), in the same order
 * @property {number} number its place in this participant's order of rounds, from 1 (after the feature rounds)
 * @property {number} of how many rounds the study has
 */

/**
 * One context element's value, named: which context a reward query or a behaviour is in.
 * @typedef {object} ContextValue
 * @property {string} element the element's key (`heat`, `sharpness`, ...)
 * @property {number} value in [0, 1]
 */

/** @typedef {StepBase & { kind: 'reward_query', round: RewardRoundInfo, index: number, total: number, prompt: string }} RewardQueryStep its states come from `GET /api/session/reward-query` */
/** @typedef {StepBase & { kind: 'reward_break', round: RewardRoundInfo }} RewardBreakStep while the reward is learned and the robot's behaviours found */
/**
 * A behaviour comparison: the robot's motion under two learned rewards in one context, shown
 * unlabelled in the participant's counterbalanced order, the choice of the one that moved as
 * wanted and a rating of each. Completed with `answer` (`state1`: Behaviour 1, `state2`:
 * Behaviour 2, `equal`) and `values` (the rating of Behaviour 1, then of Behaviour 2).
 * @typedef {StepBase & { kind: 'behaviour', round: RewardRoundInfo, context: number, contexts: number,
 *   context_values: ContextValue[], frames: number, frames_per_second: number, labels: string[],
 *   waypoints: number[][][], question: string, items: string[], min: number, max: number }} BehaviourStep
 *   `context` from 0 of `contexts`; `frames` per behaviour, drawn by the stream's behaviour show;
 *   `waypoints`, `labels` and `items` in the order shown
 */
/**
 * How a participant's part in a study ended.
 * @typedef {'completed' | 'declined' | 'screened_out' | 'timed_out' | 'failed_checks' | 'withdrawn'} Outcome
 */

/**
 * An end page: for a participant's last step, or (`GET /api/studies/{slug}/screened-out`) for
 * someone the study turns away before they join.
 * @typedef {object} EndPage
 * @property {Outcome} outcome
 * @property {string} message what the page says
 * @property {string | null} completion_code the code for the recruiting platform, if the protocol gives one
 * @property {string | null} redirect where the page sends them back
 * @property {number} auto_redirect_seconds before following `redirect` on its own; 0: a button only
 */

/** @typedef {StepBase & EndPage & { kind: 'done' }} DoneStep */

/**
 * The step a participant is on (`GET /api/session/step`, and each answer's or completion's reply).
 * @typedef {ConsentStep | InstructionsStep | ComprehensionStep | PreferenceStep | QueryStep | AttentionCheckStep
 *   | QuestionnaireStep | BreakStep | LikertStep | RankingStep | RewardQueryStep | RewardBreakStep | BehaviourStep
 *   | DoneStep} StepView
 */
/** @typedef {StepView['kind']} StepKind */

/**
 * `GET /api/session/step`, and each `step` event of `GET /api/session/events`.
 * @typedef {object} CurrentStep
 * @property {StepView} step
 */

/**
 * `GET /api/session/query`: the current query, marked served.
 * @typedef {object} QueryView
 * @property {string} round the round's id
 * @property {number} index the query, from 0
 * @property {number} total how many queries the round has
 * @property {string} prompt
 * @property {string} environment
 * @property {string} feature
 * @property {string} context the context's key
 * @property {[number[], number[]]} states state 1 and state 2; each ends with its two context values (stove heat first)
 * @property {number} served_ms when the query was first served
 */

/**
 * `GET /api/session/reward-query`: the current reward query, marked served. Answered with `POST
 * /api/session/answer` as a feature query is.
 * @typedef {object} RewardQueryView
 * @property {string} round the reward round's id
 * @property {number} index the query, from 0
 * @property {number} total how many queries the round has
 * @property {string} prompt
 * @property {string} environment
 * @property {ContextValue[]} context_values the context both states are in
 * @property {number[][]} states state 1 and state 2
 * @property {number} served_ms when the query was first served
 */

/**
 * An answer as stored (the acknowledgement of `POST /api/session/answer`, and a row of a
 * participant's answers in the console).
 * @typedef {object} AnswerRecord
 * @property {number} id
 * @property {string} round
 * @property {number} query_index
 * @property {string} answer `state1`, `equal` or `state2`
 * @property {number} server_ms response time measured by the server
 * @property {number | null} client_ms response time the browser measured
 * @property {number} answered_ms
 */

/** @typedef {'state1' | 'equal' | 'state2'} Answer */

/**
 * What the participant did on the query screen before answering, sent with the answer (at
 * most 1000); `t_ms` counts from the query screen being drawn.
 * @typedef {({ kind: 'show', which: 1 | 2, via: string }
 *   | { kind: 'seen', which: 1 | 2 }
 *   | { kind: 'answer', answer: Answer, via: string }
 *   | { kind: 'stream', status: string }
 *   | { kind: 'preset', preset: CameraPreset }
 *   | ({ kind: 'camera', how: string } & Camera)) & { t_ms?: number }} InteractionEvent
 */

/**
 * `POST /api/session/answer`'s body.
 * @typedef {object} AnswerBody
 * @property {string} round
 * @property {number} index
 * @property {Answer} answer
 * @property {number} client_ms
 * @property {InteractionEvent[]} events
 */

/**
 * `POST /api/session/answer`'s reply.
 * @typedef {object} AnswerAck
 * @property {true} acknowledged
 * @property {AnswerRecord} answer the answer as stored (the first one, when it was sent again)
 * @property {StepView} step the step now
 */

/**
 * `POST /api/session/steps`'s body: a step completed. `text` for the preference, `values` for a
 * questionnaire, a Likert page, the ranking (the rank of each model, in model order), a try
 * at the quiz (the option chosen per question) and a behaviour comparison (the rating of
 * Behaviour 1, then of Behaviour 2), `answer` for an attention check and a behaviour comparison
 * (`state1`: Behaviour 1, `state2`: Behaviour 2, `equal`).
 * @typedef {object} Completion
 * @property {'consent' | 'instructions' | 'comprehension' | 'attention_check' | 'preference' | 'questionnaire' | 'likert' | 'ranking' | 'behaviour'} kind
 * @property {string} [text]
 * @property {number[]} [values]
 * @property {Answer} [answer]
 * @property {number} [client_ms] a behaviour comparison's time from drawn to submitted
 * @property {BehaviourEventBody[]} [events] what the participant did on a behaviour comparison
 * @property {string} [at]
 */

/**
 * One thing a participant did on a behaviour comparison.
 * @typedef {object} BehaviourEventBody
 * @property {'select' | 'play' | 'pause' | 'seek' | 'orbit' | 'end'} kind
 * @property {number} which 1 or 2, as shown
 * @property {number} frame 0-based
 * @property {number} t_ms from the comparison drawn
 */

/**
 * `POST /api/session/steps`'s reply.
 * @typedef {object} CompletionAck
 * @property {true} acknowledged
 * @property {true} [repeat] the completion had been stored already
 * @property {StepView} step
 */

/**
 * A refusal's JSON body (with a 4xx or 5xx).
 * @typedef {object} ErrorBody
 * @property {string} error a code (`device_not_accepted`)
 * @property {string} message the problem in words
 */

// ---- the render stream (/api/stream) --------------------------------------------------------

/** @typedef {{ yaw: number, pitch: number, distance: number }} Camera degrees, degrees, metres */
/** @typedef {'front' | 'side' | 'top'} CameraPreset */

/** @typedef {{ kind: 'state', which: 1 | 2 }} StateShow a state of the participant's current query */
/** @typedef {{ kind: 'model', position: number, context: number }} ModelShow the participant's k-th model of the round, in a context (its index) */
/**
 * @typedef {{ kind: 'model', study: string, participant: number, round: string, n_answers: number,
 *   context: number }} LearnedShow a participant's learned model, for a researcher
 */
/** @typedef {{ kind: 'base', study: string, round: string, context: number }} BaseShow a round's base feature, for a researcher */
/**
 * @typedef {{ kind: 'behaviour', which: 1 | 2, frame: number }} BehaviourShow frame `frame` (from 0) of the
 *   behaviour shown as Behaviour `which` on the participant's current comparison
 */
/** @typedef {'calibrated' | 'comparison'} RewardVariant which of a reward round's two rewards */
/**
 * @typedef {{ kind: 'behaviour', study: string, participant: number, round: string, context: number,
 *   reward: RewardVariant, frame: number }} RewardBehaviourShow a frame of a participant's behaviour, for a researcher
 */
/** @typedef {StateShow | ModelShow | BehaviourShow} ParticipantShow */
/** @typedef {LearnedShow | BaseShow | RewardBehaviourShow} ResearcherShow */
/** @typedef {ParticipantShow | ResearcherShow} Show what a view asks the stream to draw */

/**
 * The largest frame the stream draws and the pixel budget of a live view.
 * @typedef {object} FrameLimits
 * @property {number} max_width
 * @property {number} max_height
 * @property {number} max_pixels
 * @property {number} pixel_budget
 */

/**
 * `ready`: the token was accepted.
 * @typedef {object} ReadyMessage
 * @property {'ready'} type
 * @property {FrameLimits} limits
 * @property {number} frame_budget_ms
 */

/**
 * `frame`: the next binary message is the picture answering view message `seq`.
 * @typedef {object} FrameMessage
 * @property {'frame'} type
 * @property {number} seq
 * @property {'jpeg' | 'png'} format
 * @property {number} width the size drawn
 * @property {number} height
 * @property {Camera} camera the camera it was drawn from
 * @property {number} render_ms
 * @property {true} [clamped] the size asked for was beyond the limits
 * @property {{ width: number, height: number }} [requested]
 * @property {true} [reduced] drawn smaller because the server was overloaded (not worth keeping)
 */

/** @typedef {{ type: 'error', seq?: number, message: string }} StreamError a view that could not be drawn */
/** @typedef {{ type: 'unavailable', message: string }} StreamUnavailable this server has no renderer */
/** @typedef {{ type: 'closing', message: string, retry_ms: number | null }} StreamClosing the server closes the stream: idle too long, or restarting (reconnect after `retry_ms`) */
/** @typedef {ReadyMessage | FrameMessage | StreamError | StreamUnavailable | StreamClosing} StreamMessage */

// ---- the researcher API ---------------------------------------------------------------------

/**
 * What the server process is doing for everyone's views (`GET /api/researcher/server`): counters
 * since it started, and what waits now.
 * @typedef {object} ServerLoad
 * @property {number} uptime_ms
 * @property {{ rendering: boolean, backlog: number, ahead_waiting: number, drawn: number, drawn_ahead: number, ahead_dropped: number, busy_ms: number }} render
 * @property {{ frames: number, bytes: number, capacity_bytes: number, hits: number, misses: number, evictions: number, held_ahead: number, ahead_used: number }} frame_cache
 * @property {number} render_streams
 * @property {number} max_render_streams
 * @property {number} overload_backlog
 */

/**
 * A round of a study's protocol, as the console lists it.
 * @typedef {object} RoundOverview
 * @property {string} id
 * @property {number} queries
 * @property {string} environment
 * @property {string} feature
 * @property {string} feature_name
 * @property {string} context
 * @property {number[]} context_values the values of the context its models are shown in
 * @property {string[]} varying the contexts that vary in its queries
 * @property {string | null} shared_pairs the state pair set it shares with other rounds, if any
 * @property {string[]} hidden scene objects not drawn in its views
 * @property {number} reference_states how many states its models are shown over
 * @property {number[]} models_after the answer counts a model is trained after
 */

/**
 * What a researcher token may do: `viewer` (progress, jobs, balance, quality), `analyst` (and
 * answers, models, analyses, exports), `owner` (and the audit log, resume codes).
 * @typedef {'viewer' | 'analyst' | 'owner'} Role
 */

/**
 * The token asking, as `GET /api/researcher/studies` describes it (`{token, studies}`).
 * @typedef {object} TokenView
 * @property {number} id
 * @property {string} label
 * @property {Role} role
 * @property {'real' | 'pseudonymised' | 'hidden'} external_ids which external ids it sees
 * @property {string | null} study the one study it reaches, null for every study
 */

/**
 * A line of `GET .../audit` (`{study, entries}`).
 * @typedef {object} AuditEntry
 * @property {number} id
 * @property {number} at_ms
 * @property {string | null} study null: a line of a token that reaches every study
 * @property {number | null} token_id
 * @property {string} who the token's label, `command line (USER)` or `server`
 * @property {string} action
 * @property {string} detail
 * @property {string | null} address
 */

/**
 * `POST .../participants/{number}/resume-code`.
 * @typedef {object} NewResumeCode
 * @property {string} study
 * @property {number} participant
 * @property {string} resume_code
 */

/**
 * A row of `GET /api/researcher/studies` (`{token, studies}`).
 * @typedef {object} StudyOverview
 * @property {string} slug
 * @property {string} title
 * @property {number} seed
 * @property {number} participants
 * @property {number} finished
 * @property {RoundOverview[]} rounds
 */

/**
 * A participant's current step, as plain data: `index` is the instruction page, the query or
 * the model position, from 0.
 * @typedef {object} StepSummary
 * @property {StepKind} kind
 * @property {string} [round]
 * @property {number} [index]
 * @property {string} [questionnaire]
 */

/**
 * A participant's counterbalanced condition: round ids and model names in their order.
 * @typedef {object} ConditionNames
 * @property {string[]} round_order
 * @property {string[][]} model_orders per round, in protocol order
 */

/**
 * `POST .../pilots`: a pilot session, opened for the researcher.
 * @typedef {object} PilotSession
 * @property {string} study
 * @property {number} participant the pilot's number
 * @property {string} token its session token
 * @property {string} url the join page that opens it (the token after `#`)
 */

/**
 * Participants who ended one way (`GET .../participants` `outcomes`).
 * @typedef {object} OutcomeCount
 * @property {Outcome} outcome
 * @property {number} participants pilots apart
 */

/**
 * A study's joins a minute on this server (`GET .../participants` `joins`).
 * @typedef {object} JoinBursts
 * @property {number} this_minute joins admitted in the current minute
 * @property {number} busiest_minute the most one minute admitted since the server started
 * @property {number} refused joins refused because the study's rate was reached
 * @property {number} per_minute the study's rate (`[study] joins_per_minute`)
 */

/**
 * People turned away before joining for one reason (`GET .../participants` `screened_out`).
 * @typedef {object} ScreeningCount
 * @property {string} reason `device`, `full` or `closed`
 * @property {number} joins
 */

/**
 * A row of `GET .../participants` (`{study, participants}`).
 * @typedef {object} ParticipantOverview
 * @property {number} number
 * @property {string | null} external_id an analyst's token gets its pseudonym, a viewer's null
 * @property {ConditionNames | null} condition null if it could not be read
 * @property {number} joined_ms
 * @property {number | null} finished_ms
 * @property {Outcome | null} outcome how their part ended, once it has
 * @property {number | null} outcome_ms
 * @property {boolean} pilot a researcher's pilot session
 * @property {string | null} device
 * @property {string | null} screen `WIDTHxHEIGHT@DENSITY`
 * @property {number} condition_number what the counterbalanced condition was assigned from
 * @property {number} last_active_ms
 * @property {boolean} idle unfinished and idle past the protocol's time: their condition was given back
 * @property {StepSummary} step
 * @property {{ round: string, answered: number, of: number }[]} answered
 * @property {{ round: string, model: string, error: string }[]} skipped_models training failed for good
 * @property {ParticipantQuality} quality whether to trust their answers
 */

/**
 * Hits of how many: agreeing repeats, held-out answers their model predicts, fast answers.
 * @typedef {object} Tally
 * @property {number} hits
 * @property {number} of
 */

/**
 * A participant's answer quality (`attune_study::quality`).
 * @typedef {object} ParticipantQuality
 * @property {boolean} flagged
 * @property {string[]} reasons in words, empty when not flagged
 * @property {{ round: string, repeats: Tally, held_out: Tally, fast: Tally }[]} rounds
 * @property {Tally} attention attention checks answered as asked, of those answered
 */

/**
 * A row of `GET .../balance`: participants of one condition number or round order.
 * @typedef {object} ConditionCount
 * @property {number | null} condition_number null for a round order
 * @property {string[]} round_order
 * @property {number} finished
 * @property {number} active
 * @property {number} idle
 */

/**
 * `GET .../balance`.
 * @typedef {object} Balance
 * @property {string} study
 * @property {number} idle_minutes
 * @property {ConditionCount[]} round_orders
 * @property {ConditionCount[]} conditions
 */

/**
 * A row of `GET .../jobs` (`{study, jobs}`).
 * @typedef {object} JobView
 * @property {number} participant
 * @property {string} round
 * @property {number} n_answers
 * @property {string} status `queued`, `running`, `done`, `failed`
 * @property {number} attempts
 * @property {string | null} error the last failed try's error
 */

/**
 * Response-time statistics, in ms.
 * @typedef {object} Summary
 * @property {number} n
 * @property {number} mean
 * @property {number} median
 * @property {number} p90
 * @property {number} min
 * @property {number} max
 */

/**
 * A row of `GET .../response-times` (`{study, rounds}`); null where there are no times.
 * @typedef {object} RoundTimes
 * @property {string} round
 * @property {Summary | null} server_ms
 * @property {Summary | null} client_ms
 */

/**
 * `GET .../participants/{number}/answers`.
 * @typedef {object} ParticipantAnswers
 * @property {string} study
 * @property {number} participant
 * @property {string | null} external_id
 * @property {AnswerRecord[]} answers
 */

/**
 * `GET .../participants/{number}/models` (`{study, participant, models}`): a learned model.
 * @typedef {object} ModelView
 * @property {string} round
 * @property {number} n_answers
 * @property {unknown} model its weights
 */

/**
 * `GET .../participants/{number}/rewards`: a participant's reward rounds, every one of the
 * protocol's (none for a study without reward rounds).
 * @typedef {object} ParticipantRewards
 * @property {string} study
 * @property {number} participant
 * @property {RewardRoundView[]} rounds in protocol order
 */

/**
 * One participant's reward round.
 * @typedef {object} RewardRoundView
 * @property {string} round the round's id
 * @property {string} environment
 * @property {string[]} features the environment's features, in the order of the weights
 * @property {number} answered reward queries answered, of `queries`
 * @property {number} queries
 * @property {string | null} job the reward job's status (`queued`, `running`, `done`, `failed`); null before the last answer
 * @property {string | null} error why the job's last try failed, if it did
 * @property {RewardView | null} calibrated the calibrated reward, once learned
 * @property {RewardView | null} comparison the comparison, once learned
 * @property {string} comparison_kind `base` or `models_after_N`
 * @property {ContextView[]} contexts per inspection context
 * @property {number} frames of each behaviour's animation (the stream's researcher behaviour show)
 * @property {number} frames_per_second to play them at
 */

/**
 * One learned reward.
 * @typedef {object} RewardView
 * @property {number[]} weights one per feature of the environment
 * @property {FeatureRead[]} reads the model it read per taught feature (the others read base features)
 * @property {number} pairs reward answers it learned from (ties left out)
 */

/**
 * The model a reward read for one feature.
 * @typedef {object} FeatureRead
 * @property {string} feature
 * @property {string} round the round that taught it
 * @property {number | null} n_answers answers its model was trained on; null: no model was stored, the base feature was read
 */

/**
 * One inspection context of a participant's reward round.
 * @typedef {object} ContextView
 * @property {ContextValue[]} context_values
 * @property {BehaviourView | null} calibrated the calibrated reward's behaviour, once learned
 * @property {BehaviourView | null} comparison the comparison's
 * @property {ChoiceView | null} choice what the participant said, once they compared the two here
 */

/**
 * One behaviour: which trajectory of the context's set its reward chose.
 * @typedef {object} BehaviourView
 * @property {number} chosen the trajectory's index in the set
 * @property {number | null} learned_return its learned return (the highest of the set's); null for an empty set
 * @property {number} of trajectories in the set
 */

/**
 * A participant's comparison in one context.
 * @typedef {object} ChoiceView
 * @property {RewardVariant} shown_first whose behaviour was shown as Behaviour 1
 * @property {'calibrated' | 'comparison' | 'equal'} preferred which moved as they wanted
 * @property {number} calibrated_rating 1-7
 * @property {number} comparison_rating 1-7
 */

/**
 * `GET .../warm-start`: the population priors of the study's warm-started rounds, newest first,
 * and each model trained from one; both empty for a study that starts no round from the crowd.
 * @typedef {object} WarmStartView
 * @property {string} study
 * @property {PriorView[]} priors
 * @property {WarmModelView[]} models
 */

/**
 * A population prior: which answers made it.
 * @typedef {object} PriorView
 * @property {string} version SHA-256 (hex) of the answers, dataset, seed and optimiser that made it
 * @property {string} round
 * @property {string} kind how participants start from it: `pretrained`, `meta`, `outputs`
 * @property {string[]} participants the participant numbers whose answers it pools
 * @property {number} answers their answers in all
 * @property {number} created_ms when it was trained
 */

/**
 * A warm-started model and how far it moved from its prior.
 * @typedef {object} WarmModelView
 * @property {number} participant
 * @property {string} round
 * @property {number} n_answers
 * @property {string} prior the version of the prior it started from
 * @property {number | null} moved mean absolute difference from the prior over the round's reference states (0: the prior itself); null when that prior was erased since
 */

/** @typedef {{ n: number, mean?: number, sd?: number }} Sample a sample's size, and its mean and SD when it has values */

/**
 * A repeated-measures ANOVA across models (null: too few participants rated every model, or no
 * residual variance).
 * @typedef {object} RmAnova
 * @property {number} subjects
 * @property {number} conditions
 * @property {number} f
 * @property {number} df_conditions
 * @property {number} df_error
 * @property {number} p
 * @property {number} partial_eta_squared
 */

/**
 * @typedef {object} LikertItem
 * @property {string} item `S1`…
 * @property {string} text
 * @property {Record<string, Sample>} by_model
 * @property {RmAnova | null} anova
 */

/** @typedef {{ summary: Sample, by_participant: { participant: number, score: number }[] }} Scores */

/**
 * A round of `GET .../analysis`; models are named `base` and `trained_N`.
 * @typedef {object} RoundAnalysis
 * @property {string} round
 * @property {string[]} models
 * @property {Scores} sus
 * @property {Scores} nasa_tlx_raw
 * @property {LikertItem[]} likert
 * @property {Record<string, Sample>} ranking mean rank by model
 * @property {Record<string, Sample>} composite composite Likert score (S2 reversed) by model
 * @property {Record<string, Sample>} nasa_tlx_subscales NASA-TLX per subscale (0-20)
 * @property {Friedman | null} ranking_friedman across the models, participants who ranked every one
 */

/**
 * A Friedman test on ranks.
 * @typedef {object} Friedman
 * @property {number} chi2
 * @property {number} df
 * @property {number} p
 */

/**
 * One effect of the two-way repeated-measures ANOVA.
 * @typedef {object} Effect
 * @property {string} effect `feature`, `query_count` or `feature:query_count`
 * @property {number} df1
 * @property {number} df2
 * @property {number} f
 * @property {number} p
 * @property {number} p_gg Greenhouse-Geisser corrected
 * @property {number} partial_eta_squared
 * @property {number} generalized_eta_squared what the paper's printed values agree with
 * @property {number} gg_epsilon
 * @property {{ w: number, chi2: number, dof: number, p: number } | null} mauchly
 */

/**
 * A Bonferroni-corrected paired t-test between two query counts.
 * @typedef {object} PostHoc
 * @property {string} a
 * @property {string} b
 * @property {number} t
 * @property {number} p
 * @property {number} p_bonferroni
 */

/**
 * `GET .../analysis`.
 * @typedef {object} Analysis
 * @property {string} study
 * @property {number} participants
 * @property {string} notes
 * @property {RoundAnalysis[]} rounds
 * @property {Sample} sus_averaged each participant's SUS averaged over the rounds
 * @property {{ raw: Sample, subscales: Record<string, Sample> }} nasa_tlx_mean each participant's NASA-TLX averaged over the rounds
 * @property {{ round: string, n: number, mean_minutes: number | null, sd_minutes: number | null }[]} time_per_round minutes from a round's first query to its last answer
 * @property {Friedman | null} ranking_friedman on each participant's mean rank per model over the experimental rounds
 * @property {{ subjects: number, effects: Effect[] } | null} two_way_anova
 * @property {PostHoc[]} posthoc
 * @property {number[]} flagged participants whose answers are flagged
 * @property {number[]} left_out participants left out of these numbers (`?without_flagged=true`)
 * @property {RewardRoundAnalysis[]} reward_rounds per reward round (protocol order), which behaviour participants chose
 */

/**
 * One reward round's comparisons in `GET .../analysis`.
 * @typedef {object} RewardRoundAnalysis
 * @property {string} round
 * @property {string} comparison what the calibrated reward was compared with: `base` or `models_after_N`
 * @property {ContextChoices[]} contexts per inspection context, in the round's order
 * @property {OverallChoices} overall over participants
 */

/**
 * The choices in one context: one per participant.
 * @typedef {object} ContextChoices
 * @property {[number, number]} context the context's value of each element
 * @property {number} compared participants who compared here
 * @property {number} calibrated who chose the calibrated reward's behaviour
 * @property {number} comparison who chose the comparison's
 * @property {number} equal who said they moved equally well
 * @property {number} sign_test_p two-sided exact sign test of calibrated against comparison (ties left out)
 * @property {Sample} calibrated_rating
 * @property {Sample} comparison_rating
 */

/**
 * The choices over a round's contexts, per participant.
 * @typedef {object} OverallChoices
 * @property {number} participants who compared in at least one context
 * @property {number} more_calibrated who chose the calibrated reward's behaviour in more contexts
 * @property {number} more_comparison who chose the comparison's in more
 * @property {number} even who chose each as often
 * @property {number} sign_test_p two-sided exact sign test of more_calibrated against more_comparison
 * @property {number} calibrated every comparison pooled: the calibrated reward's behaviour chosen
 * @property {number} comparison the comparison's chosen
 * @property {number} equal neither
 * @property {Sample} rating_difference each participant's mean rating difference (calibrated minus comparison)
 */
