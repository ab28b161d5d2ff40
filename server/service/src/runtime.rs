//! A study as this server runs it: its protocol with what is sampled from it once at start-up
//! (every round's query pairs and reference states, the reward rounds' trajectories), and what
//! is kept about it in memory (its pseudonym key, the console's cache, its joins this minute).

use crate::pseudonym::PseudonymKey;
use attune_learn::{InputSpace, StateScaling};
use attune_sim::{SampledState, State, StateSet};
use attune_store::Store;
use attune_study::protocol::{Protocol, QuerySlot};

/// A loaded study: its protocol, row id, the state pairs of each round and the input space its
/// models are trained in.
pub struct StudyRuntime {
    /// The protocol.
    pub protocol: Protocol,
    /// Row id in the store.
    pub id: attune_store::StudyId,
    /// Per round, the query pairs (the same for every participant).
    pub pairs: Vec<Vec<(SampledState, SampledState)>>,
    /// Per round, the scaling and normalisation models use: over a reference state set of the
    /// round's environment, seeded by the protocol.
    pub inputs: Vec<InputSpace>,
    /// Per round, the reference state set itself: its poses are where learned features are
    /// shown as point clouds.
    pub references: Vec<StateSet>,
    /// Per reward round, its pairs and inspection contexts' trajectories.
    pub rewards: Vec<crate::reward_round::RewardRuntime>,
    /// The key of the study's pseudonyms of external ids (for analysts' views and exports).
    pub pseudonyms: PseudonymKey,
    /// What the console's views computed, kept until the rows they came from change.
    pub console: crate::console::ConsoleCache,
    /// The study's joins this minute, over every address (its protocol's `joins_per_minute`).
    pub joins: crate::joins::JoinRate,
}

/// Why a study (or the server's state) could not be prepared at start-up.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// The store failed, or holds the study with another protocol.
    #[error("{0}")]
    Store(#[from] attune_store::StoreError),
    /// A round's query pairs or reference states could not be sampled.
    #[error("study `{study}`: {source}")]
    Sampling {
        /// The study's slug.
        study: String,
        /// What failed.
        source: attune_sim::SamplingError,
    },
}

impl StudyRuntime {
    /// The two states asked at `position` of round `round`, for a participant with these
    /// active-selection `choices`: the query's pair, sides swapped for a repeat; `None` past the
    /// round's end or for a query not chosen yet.
    pub fn pair_at(
        &self,
        round: usize,
        position: usize,
        choices: &[attune_store::QueryChoice],
    ) -> Option<(SampledState, SampledState)> {
        match self.protocol.rounds.get(round)?.slot(position)? {
            QuerySlot::New(j) => crate::active::new_query_pair(self, round, j, choices),
            QuerySlot::Repeat(j) => crate::active::new_query_pair(self, round, j, choices).map(|(a, b)| (b, a)),
        }
    }

    /// Round `k`'s reference state set: where its models are shown, and what their inputs are
    /// scaled over (seeded by the protocol, so that a bundle's protocol gives it back).
    pub fn reference_set(protocol: &Protocol, k: usize) -> Result<StateSet, attune_sim::SamplingError> {
        let r = &protocol.rounds[k];
        StateSet::sample(r.environment, r.reference_states, protocol.seed ^ 0xfeed, 2, |_| {})
    }

    /// The scaling and normalisation of models over a reference set.
    pub fn inputs_over(set: &StateSet) -> InputSpace {
        let states: Vec<State> = set.states.iter().map(|s| s.state).collect();
        InputSpace { scaling: StateScaling::over(&states), normalization: set.normalization }
    }

    /// Prepares the protocol ([`PreparedStudy::prepare`]) and registers it in the store
    /// ([`StudyRuntime::register`]).
    pub async fn load(store: &Store, protocol: Protocol) -> Result<StudyRuntime, StartError> {
        StudyRuntime::register(store, PreparedStudy::prepare(protocol)?).await
    }

    /// Registers a prepared study in the store: its row (or, for a study the store holds, a check
    /// that it is the same protocol) and its pseudonym key. Nothing is sampled here.
    pub async fn register(store: &Store, prepared: PreparedStudy) -> Result<StudyRuntime, StartError> {
        let PreparedStudy { protocol, pairs, inputs, references, rewards } = prepared;
        let id = store.ensure_study(protocol.slug.as_str(), &protocol.title, protocol.seed, &protocol.source).await?;
        let pseudonyms = match store.lab_pseudonym_key(id) {
            Some(key) => PseudonymKey::lab(&key),
            None => PseudonymKey::new(&store.pseudonym_key(id, &crate::new_token()).await?),
        };
        Ok(StudyRuntime {
            protocol,
            id,
            pairs,
            inputs,
            references,
            rewards,
            pseudonyms,
            console: Default::default(),
            joins: Default::default(),
        })
    }
}

/// What a study's protocol alone gives the server, before any store: every round's query pairs,
/// reference set and input space, and the reward rounds' trajectories. All of it is sampled from
/// the protocol's seed, so it is the same each time it is prepared: what takes a study's start-up
/// its time (thousands of collision-free states per environment) can be done once and registered
/// with as many stores as there are (the route tests share one preparation of `studies/`).
#[derive(Clone, Debug)]
pub struct PreparedStudy {
    /// The protocol.
    pub protocol: Protocol,
    /// Per round, the query pairs (the same for every participant).
    pub pairs: Vec<Vec<(SampledState, SampledState)>>,
    /// Per round, the scaling and normalisation models use.
    pub inputs: Vec<InputSpace>,
    /// Per round, the reference state set.
    pub references: Vec<StateSet>,
    /// Per reward round, its pairs and inspection contexts' trajectories.
    pub rewards: Vec<crate::reward_round::RewardRuntime>,
}

impl PreparedStudy {
    /// Samples the protocol's pairs and reference sets (each once however many rounds share it)
    /// and builds its reward rounds.
    pub fn prepare(protocol: Protocol) -> Result<PreparedStudy, StartError> {
        let mut pairs: Vec<Vec<(SampledState, SampledState)>> = Vec::new();
        let mut inputs = Vec::new();
        let mut references: Vec<StateSet> = Vec::new();
        let sampling = |source| StartError::Sampling { study: protocol.slug.to_string(), source };
        for (k, r) in protocol.rounds.iter().enumerate() {
            let shared =
                protocol.rounds[..k].iter().position(|e| r.pairs.shared.is_some() && e.pairs.shared == r.pairs.shared);
            pairs.push(match shared {
                Some(e) => pairs[e].clone(),
                None => protocol.query_pairs(k).map_err(sampling)?,
            });
            let same = protocol.rounds[..k]
                .iter()
                .position(|e| (e.environment, e.reference_states) == (r.environment, r.reference_states));
            let set = match same {
                Some(e) => references[e].clone(),
                None => StudyRuntime::reference_set(&protocol, k).map_err(sampling)?,
            };
            inputs.push(StudyRuntime::inputs_over(&set));
            references.push(set);
        }
        let rewards = (0..protocol.reward_rounds.len())
            .map(|k| crate::reward_round::RewardRuntime::build(&protocol, k, &references))
            .collect();
        Ok(PreparedStudy { protocol, pairs, inputs, references, rewards })
    }
}
