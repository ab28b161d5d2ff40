//! Studies: protocols, counterbalanced conditions and the participant's path through them.
//!
//! Pure logic, no I/O beyond reading protocol files: the routes and the store call it.

pub mod analysis;
pub mod counterbalance;
pub mod devices;
pub mod flow;
pub mod protocol;
pub mod questionnaires;
