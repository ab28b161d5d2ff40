//! `sqlx::migrate!` embeds the migrations when this crate compiles, and cargo does not know it
//! reads them: without this, a new migration is missing from an incremental build until
//! something else changes here.
fn main() {
    println!("cargo:rerun-if-changed=../../migrations");
}
