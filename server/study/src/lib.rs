//! The study domain: protocols, counterbalanced conditions, the participant's path through a
//! study, questionnaires, the devices a study accepts, and the analysis of what participants
//! rated.
//!
//! Pure logic, no I/O beyond reading protocol files, and no axum, sqlx, tokio or wgpu: the HTTP
//! server (`attune-http`) and the CLI call it, and every rule of a study runs in a unit test.
//!
//! ```
//! use attune_study::counterbalance::Condition;
//! use attune_study::flow::{Progress, Step, current_step};
//! use attune_study::protocol::Protocol;
//!
//! let demo = Protocol::load(std::path::Path::new("../../studies/demo.toml")).unwrap();
//! let first = Condition::assign(&demo, 0);
//! // a new participant starts with consent
//! assert_eq!(current_step(&demo, &first, &Progress::default()), Step::Consent);
//! ```

#![deny(missing_docs)]

pub mod analysis;
pub mod checks;
pub mod completion;
pub mod counterbalance;
pub mod devices;
pub mod flow;
pub mod interaction;
pub mod outcome;
pub mod protocol;
pub mod quality;
pub mod questionnaires;
pub mod results;
pub mod screen;
pub mod stats;
pub mod step_key;
pub mod step_payload;
