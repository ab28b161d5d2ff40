//! Why a walk or a benchmark failed: the request and the server's refusal, or what its answers
//! lacked, in words.

use attune_sim::Environment;

/// Why `attune simulate`'s walk failed.
#[derive(Debug, thiserror::Error)]
pub enum SimulateError {
    /// The HTTP client could not be built.
    #[error("building the HTTP client")]
    Client(#[source] reqwest::Error),
    /// A request did not reach the server, or its answer did not come back.
    #[error("requesting {url}")]
    Request {
        /// What was asked for.
        url: String,
        /// Why it failed.
        #[source]
        source: reqwest::Error,
    },
    /// An answer's body could not be read.
    #[error("{url}: reading the answer")]
    Read {
        /// What was asked for.
        url: String,
        /// Why it failed.
        #[source]
        source: reqwest::Error,
    },
    /// The server refused a request.
    #[error("{url}: {status}: {message}")]
    Refused {
        /// What was asked for.
        url: String,
        /// Its status.
        status: reqwest::StatusCode,
        /// The server's message (`no message` when it gave none).
        message: String,
    },
    /// An export answered with an error status.
    #[error("{url}: {status}")]
    Export {
        /// What was asked for.
        url: String,
        /// Its status.
        status: reqwest::StatusCode,
    },
    /// An answer was not what the API documents.
    #[error("{url}: an answer not as documented")]
    Undocumented {
        /// What was asked for.
        url: String,
        /// How it differed.
        #[source]
        source: serde_json::Error,
    },
    /// The study kept refusing the join for its join rate.
    #[error("{url}: still refused for the study's join rate after five waits")]
    JoinRate {
        /// The join's URL.
        url: String,
    },
    /// A value could not be turned into JSON or back (`what` names it).
    #[error("{what}")]
    Json {
        /// The value.
        what: &'static str,
        /// Why.
        #[source]
        source: serde_json::Error,
    },
    /// The ack log could not be opened.
    #[error("cannot open {path}")]
    AckLog {
        /// The log's path.
        path: std::path::PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Writing the ack log failed.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// The reference states of an environment could not be sampled.
    #[error(transparent)]
    States(#[from] attune_sim::SamplingError),
    /// A CSV document could not be written.
    #[error(transparent)]
    Csv(#[from] attune_report::RowError),
    /// A participant's task panicked.
    #[error("a participant task panicked")]
    Panicked(#[from] tokio::task::JoinError),
    /// The concurrency limit was closed under the walk.
    #[error("the concurrency limit closed")]
    Limit(#[from] tokio::sync::AcquireError),
    /// A lock was poisoned by a participant that panicked holding it (`what` names it).
    #[error("{what} lock poisoned")]
    Poisoned {
        /// The lock.
        what: &'static str,
    },
    /// The researcher API does not list the study walked.
    #[error("the researcher API does not list study {study}")]
    StudyNotListed {
        /// The study's slug.
        study: String,
    },
    /// A round the participant was shown is not the study's.
    #[error("no round {round}")]
    NoRound {
        /// The round's id.
        round: String,
    },
    /// A participant who joined is not in the researcher API's list.
    #[error("participant {number} is not listed")]
    ParticipantNotListed {
        /// Their number.
        number: i64,
    },
    /// A participant has no order of the models of a round.
    #[error("participant {number} has no model order")]
    NoModelOrder {
        /// Their number.
        number: i64,
    },
    /// A model the participant was shown is not among their trained models.
    #[error("no model {model} of round {round}")]
    NoModel {
        /// The model.
        model: String,
        /// The round.
        round: String,
    },
    /// A stored model could not be read back.
    #[error("a stored model")]
    Model(#[source] serde_json::Error),
    /// An environment without reference states (never: every environment has them).
    #[error("no preference for {0}")]
    NoPreference(Environment),
    /// A feature the environment does not have.
    #[error("{env} has no feature {feature}")]
    NoFeature {
        /// The environment.
        env: Environment,
        /// The feature's name.
        feature: &'static str,
    },
    /// A context the environment does not have.
    #[error("{env} has no context {context}")]
    NoContext {
        /// The environment.
        env: Environment,
        /// The context's name.
        context: &'static str,
    },
    /// A query without exactly two states.
    #[error("a query has two states, not {0}")]
    QueryStates(usize),
    /// A state of the wrong length.
    #[error("a state must have {} values", attune_sim::STATE_DIM)]
    StateLength,
    /// A line of the trajectories export lacks a field.
    #[error("trajectories.jsonl: a line without a {0}")]
    TrajectoryLine(&'static str),
    /// A context of a participant's rewards without its trajectory set.
    #[error("no trajectories of {round} context {context}")]
    NoTrajectories {
        /// The round.
        round: String,
        /// The context's index.
        context: usize,
    },
    /// Some participants failed.
    #[error("{failed} of {of} participants failed; first: {first}")]
    Participants {
        /// How many failed.
        failed: usize,
        /// Of how many.
        of: u64,
        /// The first failure, with its causes.
        first: String,
    },
}

/// Why a benchmark against a server failed.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// A request failed or was refused.
    #[error(transparent)]
    Http(#[from] reqwest::Error),
    /// The render stream failed.
    #[error(transparent)]
    Stream(#[from] tokio_tungstenite::tungstenite::Error),
    /// The stream closed before its answer.
    #[error("the stream closed")]
    StreamClosed,
    /// The stream answered with something else than asked for (`what` describes it).
    #[error("the stream answered {0}")]
    StreamAnswered(String),
    /// The stream refused a participant.
    #[error("the stream refused: {0}")]
    StreamRefused(String),
    /// A frame's bytes came before its description.
    #[error("a frame's bytes before its description")]
    FrameBeforeMeta,
    /// A file or socket failed.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// A message was not the JSON the API documents.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// The scratch database failed.
    #[error(transparent)]
    Store(#[from] attune_store::StoreError),
    /// The study protocols could not be loaded.
    #[error(transparent)]
    Protocol(#[from] attune_study::protocol::ProtocolError),
    /// The server could not be started over its store.
    #[error(transparent)]
    Start(#[from] attune_http::StartError),
    /// A task panicked.
    #[error("a task panicked")]
    Panicked(#[from] tokio::task::JoinError),
    /// There is no renderer on this machine.
    #[error("no renderer: {0}")]
    NoRenderer(String),
    /// The benchmark's settings are out of range (in words).
    #[error("{0}")]
    Settings(String),
    /// The server or the study did not behave as the benchmark needs (in words).
    #[error("{0}")]
    Unexpected(String),
    /// A file or process the benchmark uses failed (`what` says which, and doing what).
    #[error("{what}")]
    Process {
        /// What was being done.
        what: String,
        /// Why it failed.
        #[source]
        source: std::io::Error,
    },
    /// The exported bundle could not be read back.
    #[error(transparent)]
    Bundle(#[from] attune_report::BundleError),
    /// The simulated walk that fills a study failed.
    #[error(transparent)]
    Simulate(#[from] SimulateError),
    /// Some participants failed.
    #[error("{failed} of {of} participants failed; first: {first}")]
    Participants {
        /// How many failed.
        failed: usize,
        /// Of how many.
        of: u64,
        /// The first failure.
        first: String,
    },
    /// A lock was poisoned by a task that panicked holding it.
    #[error("tally lock poisoned")]
    Poisoned,
}

/// An error with its causes, on one line (`a: b: c`), as the binary prints errors.
pub(crate) fn with_causes(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        text.push_str(": ");
        text.push_str(&s.to_string());
        source = s.source();
    }
    text
}
