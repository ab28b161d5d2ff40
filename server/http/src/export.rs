//! A study's data as tables: every participant's rows from the store, each table exportable as
//! CSV or JSON Lines, and all of them in one zip bundle with a manifest (the documents
//! themselves are `attune-report`'s), streamed to the client as they are read.
//!
//! Each table's columns carry their meaning, so the bundle's data dictionary is built from the
//! same list the rows are written by and cannot drift from it.

use crate::auth::Researcher;
use crate::error::AppError;
use crate::{AppState, StudyRuntime};
pub use attune_report::Format;
use attune_report::rows::{Row, columns};
use attune_report::{BundleWriter, RowEncoder};
use attune_service::console::Seen;
use attune_service::export;
use attune_store::Role;
use axum::body::Bytes;
use std::io::Write;
use std::sync::{Arc, Mutex, PoisonError};
use tokio::sync::mpsc;

pub use attune_report::rows::TABLES;

/// What to export: the bundle, or one table in one format.
#[derive(Clone, Copy, Debug)]
pub enum Export {
    /// `bundle.zip`: every table `reader` may see, the protocol and the manifest.
    Bundle,
    /// One table (a name of [`TABLES`]) as CSV or JSON Lines.
    Table(&'static str, Format),
}

/// How many bytes an export gathers before sending them on: big enough for few, large writes,
/// small enough that a study's size never shows in the server's memory.
const CHUNK_BYTES: usize = 256 * 1024;

/// Chunks in flight to a slow client before the export waits for it.
const CHUNKS_IN_FLIGHT: usize = 4;

/// How long a client may take no bytes at all before its export is given up.
const STALLED_AFTER: std::time::Duration = std::time::Duration::from_secs(60);

/// The bytes an export has made and not yet sent (the zip writer writes here).
#[derive(Clone, Default)]
struct Spool(Arc<Mutex<Vec<u8>>>);

impl Spool {
    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<u8>> {
        self.0.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

impl Write for Spool {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.lock().extend_from_slice(buf);
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// Why an export stopped before its end.
enum Stopped {
    /// The client went away: nothing more to do.
    ClientGone,
    /// Reading or writing failed: the response is cut short, so the client sees an incomplete
    /// download rather than a file that looks whole.
    Failed(String),
}

impl From<AppError> for Stopped {
    fn from(e: AppError) -> Stopped {
        Stopped::Failed(e.to_string())
    }
}

impl From<attune_service::ServiceError> for Stopped {
    fn from(e: attune_service::ServiceError) -> Stopped {
        Stopped::Failed(e.to_string())
    }
}

impl From<attune_report::RowError> for Stopped {
    fn from(e: attune_report::RowError) -> Stopped {
        Stopped::Failed(e.to_string())
    }
}

impl From<attune_report::BundleError> for Stopped {
    fn from(e: attune_report::BundleError) -> Stopped {
        Stopped::Failed(e.to_string())
    }
}

/// Where rows go: into the bundle's archive, or straight into one table's document.
enum Sink {
    // Boxed: the zip writer's state is some kilobytes, the encoder's some hundred bytes.
    Bundle(Box<BundleWriter<Spool>>),
    Table(Box<RowEncoder>),
}

/// An export on its way to the client: rows are encoded into the spool and sent on in chunks
/// through a bounded channel, so the export waits for a slow client instead of piling up.
struct Outgoing {
    sink: Sink,
    spool: Spool,
    tx: mpsc::Sender<Result<Bytes, std::io::Error>>,
}

impl Outgoing {
    fn row<R: Row>(&mut self, row: &R) -> Result<(), Stopped> {
        match &mut self.sink {
            Sink::Bundle(bundle) => bundle.typed(row)?,
            Sink::Table(encoder) => encoder.typed(row, &mut self.spool.lock())?,
        }
        Ok(())
    }

    /// Sends what has gathered, once there is a chunk's worth (or anything, with `all`).
    async fn send(&self, all: bool) -> Result<(), Stopped> {
        let chunk = {
            let mut spool = self.spool.lock();
            if spool.is_empty() || (!all && spool.len() < CHUNK_BYTES) {
                return Ok(());
            }
            std::mem::take(&mut *spool)
        };
        match tokio::time::timeout(STALLED_AFTER, self.tx.send(Ok(Bytes::from(chunk)))).await {
            Ok(Ok(())) => Ok(()),
            // Gone, or taking nothing for so long that the export would be held open for it alone.
            Ok(Err(_)) | Err(_) => Err(Stopped::ClientGone),
        }
    }
}

/// An export as a streamed response body: rows are read participant by participant and
/// written as they are read, so the server's memory holds one participant's rows and a few
/// chunks, whatever the study's size. A failure part-way cuts the body short (logged).
pub fn stream(
    app: AppState,
    study: Arc<StudyRuntime>,
    reader: Researcher,
    export: Export,
    include_pilots: bool,
) -> axum::body::Body {
    let (tx, mut rx) = mpsc::channel(CHUNKS_IN_FLIGHT);
    let spool = Spool::default();
    let slug = study.protocol.slug.to_string();
    let sink = match export {
        Export::Bundle => Sink::Bundle(Box::new(BundleWriter::new(spool.clone(), &slug))),
        Export::Table(name, format) => {
            let mut encoder = RowEncoder::new(format, columns(name).unwrap_or_default(), &slug);
            encoder.header(&mut spool.lock());
            Sink::Table(Box::new(encoder))
        }
    };
    let mut out = Outgoing { sink, spool, tx };
    tokio::spawn(async move {
        match produce(&app, &study, &reader, export, include_pilots, &mut out).await {
            Ok(()) | Err(Stopped::ClientGone) => {}
            Err(Stopped::Failed(e)) => {
                tracing::error!(study = %slug, ?export, error = %e, "export failed part-way; the download is cut short");
                let _ = out.tx.send(Err(std::io::Error::other(e))).await;
            }
        }
    });
    // poll_fn, not unfold: a body may be polled again after its end (the compression layer
    // does), and the receiver answers that with its end again.
    let chunks = futures_util::stream::poll_fn(move |cx| rx.poll_recv(cx));
    axum::body::Body::from_stream(chunks)
}

async fn produce(
    app: &AppState,
    study: &Arc<StudyRuntime>,
    reader: &Researcher,
    export: Export,
    include_pilots: bool,
    out: &mut Outgoing,
) -> Result<(), Stopped> {
    // Pilots are the researchers' own tries: in an export only when asked for.
    let mut people = study.console.participants(app, study).await?;
    people.retain(|seen| include_pilots || !seen.participant.pilot);
    match export {
        Export::Table(name, _) => write_table(app, study, reader, name, &people, out).await?,
        Export::Bundle => {
            let mut names: Vec<(&str, Format)> = TABLES
                .iter()
                .filter(|&&t| t != "audit" || reader.role == Role::Owner)
                .map(|&t| (t, Format::Csv))
                .collect();
            names.push(("models", Format::JsonLines));
            for (name, format) in names {
                if let Sink::Bundle(bundle) = &mut out.sink {
                    bundle.table(name, columns(name).unwrap_or_default(), format)?;
                }
                write_table(app, study, reader, name, &people, out).await?;
            }
            let Sink::Bundle(bundle) =
                std::mem::replace(&mut out.sink, Sink::Table(Box::new(RowEncoder::new(Format::Csv, &[], ""))))
            else {
                return Err(Stopped::Failed("the bundle's writer went missing".into()));
            };
            bundle.finish(&study.protocol, app.store.now_ms())?;
        }
    }
    out.send(true).await
}

/// Every row of one table, in join order, as `reader` may see them: external ids as its role
/// shows them, the audit log for owners only.
async fn write_table(
    app: &AppState,
    study: &StudyRuntime,
    reader: &Researcher,
    name: &str,
    people: &[Seen],
    out: &mut Outgoing,
) -> Result<(), Stopped> {
    let store = &app.store;
    match name {
        "pairs" => write_all(out, export::pairs(study)).await,
        "trajectories" => write_all(out, export::trajectories(study)).await,
        "priors" => write_all(out, export::priors(store, study).await?).await,
        "audit" if reader.role != Role::Owner => Err(Stopped::Failed("the audit log is for owners".into())),
        "audit" => write_all(out, export::audit(store, study).await?).await,
        _ => {
            for seen in people {
                export::participant_rows(store, study, reader.external_ids, name, seen, out).await?;
                out.send(false).await?;
            }
            Ok(())
        }
    }
}

/// Rows of a study-wide table, sent on as they gather.
async fn write_all<R: Row>(out: &mut Outgoing, rows: Vec<R>) -> Result<(), Stopped> {
    for row in rows {
        out.row(&row)?;
        out.send(false).await?;
    }
    Ok(())
}

impl export::RowSink for Outgoing {
    type Error = Stopped;

    fn row<R: Row>(&mut self, row: &R) -> Result<(), Stopped> {
        Outgoing::row(self, row)
    }
}
