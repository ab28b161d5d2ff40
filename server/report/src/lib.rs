//! A study's data as documents people read: tables as CSV and JSON Lines, the exported bundle
//! (written by the server, read back by `attune analyze`), and the SVG figures.
//!
//! Plain data in, text or bytes out: no database, no HTTP. The server gathers the rows from its
//! store and calls these; the CLI calls the same for its sweeps, so an export and a re-analysis
//! years later agree by construction.

#![deny(missing_docs)]

pub mod bundle;
pub mod figures;
pub mod paired;
pub mod rows;
pub mod scene;
pub mod sweeps;
pub mod tables;

pub use bundle::{Bundle, BundleAnswer, BundleError, BundleWriter, Manifest};
pub use figures::PlotError;
pub use rows::{Row, RowError, cells};
pub use tables::{Format, RowEncoder, Table, csv_document};
