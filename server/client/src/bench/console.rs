//! `attune bench console`: what the researcher's console costs at a study's full size.
//!
//! One simulated participant walks the study over HTTP against a real `attune serve` (trained
//! models and all); their rows are then copied in the store to N participants, a few of whom
//! are left short of their last answers. The server is started again on that database and
//! every view the console polls is timed, one request at a time, while the unfinished
//! participants answer between polls (so both the kept and the recomputed paths are measured).
//! Last, the bundle is exported while the server's peak memory is watched.

use super::loopback::q;
use crate::{BenchError, NewBar, Ratings, Simulation};
use attune_http::{hash_token, new_token};
use attune_store::{Actor, AnswerRecord, NewAnswer, NewParticipant, NewResearcherToken, ParticipantId, Role, Store};
use attune_study::protocol::Protocol;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Instant;

/// What `attune bench console` measures.
#[derive(Clone, Debug)]
pub struct ConsoleBench {
    /// The `attune` binary, whose `serve` runs the server.
    pub attune: PathBuf,
    /// The study to fill: a protocol of `studies` by slug.
    pub study: String,
    /// Folder of study protocols.
    pub studies: PathBuf,
    /// Participants in the study.
    pub participants: u64,
    /// Of them, still answering while the console polls: each gives one answer between polls.
    pub active: u64,
    /// Polls of every view timed.
    pub polls: u64,
    /// Seed of the simulated participant whose rows are copied.
    pub seed: u64,
}

/// What the console polls (paths under `/api/researcher`, `{s}` the study's slug).
const VIEWS: &[&str] = &[
    "studies",
    "studies/{s}/participants",
    "studies/{s}/jobs",
    "studies/{s}/response-times",
    "studies/{s}/balance",
    "studies/{s}/audit",
    "studies/{s}/analysis",
];

/// What `attune bench console` measured; shown as its report.
#[derive(Clone, Debug)]
pub struct ConsoleReport {
    /// What was measured.
    pub bench: ConsoleBench,
    /// The walk's answers (every finished participant's).
    pub answers: usize,
    /// Participants still answering while polled.
    pub active: usize,
    /// Per view: its path, the first poll's time and every later poll's (ms, sorted).
    pub views: Vec<(String, f64, Vec<f64>)>,
    /// The bundle's export.
    pub bundle: BundleExport,
}

/// The bundle's export.
#[derive(Clone, Debug)]
pub struct BundleExport {
    /// Its size.
    pub bytes: usize,
    /// Seconds to download it.
    pub seconds: f64,
    /// Participants and answers in its manifest.
    pub participants: usize,
    /// Answers in its manifest.
    pub answers: usize,
    /// The server's resident memory before and its peak during the export (bytes).
    pub memory: (u64, u64),
}

/// A running `attune serve`.
struct Server {
    child: Child,
    url: String,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn serve(attune: &Path, db: &str, studies: &Path) -> Result<Server, BenchError> {
    let mut child = Command::new(attune)
        .args(["serve", "--addr", "127.0.0.1:0", "--db", db, "--join-limit", "0", "--max-connections-per-address", "0"])
        .arg("--studies")
        .arg(studies)
        .env("ATTUNE_RENDER_BACKENDS", "none")
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .map_err(|source| BenchError::Process { what: "starting attune serve".into(), source })?;
    let stderr = child.stderr.take().ok_or_else(|| BenchError::Unexpected("no stderr from attune serve".into()))?;
    let mut lines = BufReader::new(stderr).lines();
    let url = loop {
        let Some(line) = lines.next() else {
            return Err(BenchError::Unexpected("attune serve ended before it served".into()));
        };
        if let Some(rest) = line?.strip_prefix("attune serving on ") {
            break rest.split_whitespace().next().unwrap_or_default().to_string();
        }
    };
    // Keep reading, so that the server never blocks on a full pipe.
    std::thread::spawn(move || for _ in lines {});
    Ok(Server { child, url })
}

/// `VmRSS` or `VmHWM` of a process, bytes.
fn memory(pid: u32, field: &str) -> Result<u64, BenchError> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status"))
        .map_err(|source| BenchError::Process { what: "reading the server's memory".into(), source })?;
    let line = status
        .lines()
        .find(|l| l.starts_with(field))
        .ok_or_else(|| BenchError::Unexpected(format!("no {field} for {pid}")))?;
    let kb: u64 = line
        .split_whitespace()
        .nth(1)
        .unwrap_or_default()
        .parse()
        .map_err(|_| BenchError::Unexpected(format!("{field} of {pid} is not a number")))?;
    Ok(kb * 1024)
}

/// Runs `attune bench console` with its database and bundle in the scratch folder `dir`.
pub async fn console(bench: &ConsoleBench, dir: &Path, new_bar: &NewBar) -> Result<ConsoleReport, BenchError> {
    let protocol = Protocol::load_dir(&bench.studies)?
        .into_iter()
        .find(|p| p.slug.as_str() == bench.study)
        .ok_or_else(|| BenchError::Unexpected(format!("no study `{}` in {}", bench.study, bench.studies.display())))?;
    let db = format!("sqlite://{}", dir.join("console.db").display());
    walk_one(bench, &db, new_bar).await?;
    let store = Store::open(&db).await?;
    let copied = copy_participant(bench, &store, &protocol, new_bar).await?;
    let token = owner_token(&store).await?;
    let server = serve(&bench.attune, &db, &bench.studies)?;
    let http = reqwest::Client::new();
    let views = poll_views(bench, &server, &http, &token, &store, &copied, new_bar).await?;
    let bundle = export_bundle(bench, &server, &http, &token, dir).await?;
    let expected = copied.answers_stored(bench.polls as usize);
    if bundle.participants != copied.n || bundle.answers != expected {
        return Err(BenchError::Unexpected(format!(
            "the bundle holds {} participants and {} answers, not {} and {expected}",
            bundle.participants, bundle.answers, copied.n
        )));
    }
    Ok(ConsoleReport { bench: bench.clone(), answers: copied.answers.len(), active: copied.active, views, bundle })
}

/// One simulated participant walks the study (trained models and all) on a server of its own.
async fn walk_one(bench: &ConsoleBench, db: &str, new_bar: &NewBar) -> Result<(), BenchError> {
    eprintln!("one simulated participant walks {} (trained models and all) ...", bench.study);
    let server = serve(&bench.attune, db, &bench.studies)?;
    let simulation = Simulation {
        url: server.url.clone(),
        study: bench.study.clone(),
        participants: 1,
        seed: bench.seed,
        concurrency: None,
        rationality: attune_sim::Rationality::Perfect,
        ack_log: None,
        max_answers: None,
        think_ms: 0,
        ratings: Ratings::Random,
        inattentive: 0.0,
        personal_preferences: false,
        pilot_token: None,
    };
    crate::simulate(&simulation, new_bar).await?.all_walked()?;
    Ok(())
}

/// The walk's participant copied in the store.
struct Copied {
    /// The walk's answers with their events.
    answers: Vec<(AnswerRecord, serde_json::Value)>,
    /// Answers the unfinished copies have not given yet.
    held_back: usize,
    /// The copies still answering.
    unfinished: Vec<ParticipantId>,
    /// Participants in all.
    n: usize,
    active: usize,
}

impl Copied {
    /// The walk's participant and the finished copies, the unfinished ones, and what they added.
    fn answers_stored(&self, polls: usize) -> usize {
        let (n, active, all, held_back) = (self.n, self.active, self.answers.len(), self.held_back);
        (n - active) * all + active * (all - held_back) + active * held_back.min(polls)
    }
}

/// Copies the walk's participant (steps, answers, jobs and models, outcome) to participants
/// 1..N, the last `active` of them short of their last answers.
async fn copy_participant(
    bench: &ConsoleBench,
    store: &Store,
    protocol: &Protocol,
    new_bar: &NewBar,
) -> Result<Copied, BenchError> {
    let study = store.ensure_study(protocol.slug.as_str(), &protocol.title, protocol.seed, &protocol.source).await?;
    let source = store
        .participant_by_number(study, 0)
        .await?
        .ok_or_else(|| BenchError::Unexpected("the walk enrolled no one".into()))?;
    let answers = store.answers_with_events(source.id).await?;
    let steps = store.completed_steps(source.id).await?;
    let models = store.models(source.id).await?;
    let jobs = store.jobs(source.id).await?;
    let held_back = 50.min(answers.len());
    let n = bench.participants as usize;
    let active = (bench.active as usize).min(n - 1);
    let bar = new_bar(n as u64 - 1, "copying the participant");
    let mut unfinished = Vec::new();
    for i in 1..n {
        let still_answering = i >= n - active;
        let external = format!("bench-{i:05}");
        let p = store
            .create_participant(&NewParticipant {
                study,
                token_hash: &hash_token(&new_token()),
                external_id: Some(&external),
                recruiter: Default::default(),
                join_key: None,
                resume_code: None,
                max_participants: None,
                device: source.device,
                screen: source.screen.as_deref(),
                completion_code: &source.completion_code,
                idle_after_ms: protocol.idle_after.as_millis() as i64,
                pilot: false,
            })
            .await?;
        if let Some(condition) = &source.condition {
            store.set_condition(p.id, condition).await?;
        }
        for (key, payload) in &steps {
            store.complete_step(p.id, key, payload).await?;
        }
        let given = if still_answering { answers.len() - held_back } else { answers.len() };
        for (r, events) in &answers[..given] {
            store.record_answer(&copy(p.id, r, events), &[]).await?;
        }
        for j in &jobs {
            store.enqueue_job(p.id, &j.round, j.n_answers).await?;
            let claimed = store
                .claim_job("bench", 60_000)
                .await?
                .ok_or_else(|| BenchError::Unexpected("the copied job was not queued".into()))?;
            // A job that stored no model (it failed) is copied as failed.
            match models.iter().find(|(round, m, _)| *round == j.round && *m == j.n_answers) {
                Some((_, _, model)) => store.finish_job(&claimed, model).await?,
                None => store.fail_job(&claimed, j.error.as_deref().unwrap_or("not trained"), None).await?,
            }
        }
        if still_answering {
            unfinished.push(p.id);
        } else if source.finished_ms.is_some() {
            store.end_participant(p.id, attune_study::outcome::Outcome::Completed, None).await?;
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(Copied { answers, held_back, unfinished, n, active })
}

/// A new owner's researcher token.
async fn owner_token(store: &Store) -> Result<String, BenchError> {
    let token = new_token();
    let new = NewResearcherToken {
        token_hash: &hash_token(&token),
        label: "bench",
        study: None,
        expires_ms: None,
        role: Role::Owner,
        external_ids: false,
    };
    store.create_researcher_token(&new, &Actor::command_line("bench")).await?;
    Ok(token)
}

/// One console view, timed (ms).
async fn view_time(http: &reqwest::Client, server: &Server, token: &str, path: &str) -> Result<f64, BenchError> {
    let request = http.get(format!("{}/api/researcher/{path}", server.url)).bearer_auth(token);
    let started = Instant::now();
    let response = request.send().await?;
    let status = response.status();
    let body = response.bytes().await?;
    if !status.is_success() {
        return Err(BenchError::Unexpected(format!("{path}: {status} {}", String::from_utf8_lossy(&body))));
    }
    Ok(started.elapsed().as_secs_f64() * 1000.0)
}

/// Every view once, then `polls` times with the unfinished participants answering between.
async fn poll_views(
    bench: &ConsoleBench,
    server: &Server,
    http: &reqwest::Client,
    token: &str,
    store: &Store,
    copied: &Copied,
    new_bar: &NewBar,
) -> Result<Vec<(String, f64, Vec<f64>)>, BenchError> {
    let views: Vec<String> = VIEWS.iter().map(|v| v.replace("{s}", &bench.study)).collect();
    let mut first = Vec::new();
    for v in &views {
        first.push(view_time(http, server, token, v).await?);
    }
    let mut times: Vec<Vec<f64>> = vec![Vec::new(); views.len()];
    let bar = new_bar(bench.polls, "polling");
    let answers = &copied.answers;
    for poll in 0..bench.polls as usize {
        // Each unfinished participant answers once between polls, as long as they have answers left.
        let next = answers.len() - copied.held_back + poll;
        if next < answers.len() {
            for &p in &copied.unfinished {
                let (r, events) = &answers[next];
                store.record_answer(&copy(p, r, events), &[]).await?;
            }
        }
        for (k, v) in views.iter().enumerate() {
            times[k].push(view_time(http, server, token, v).await?);
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    for t in &mut times {
        t.sort_by(f64::total_cmp);
    }
    Ok(views.into_iter().zip(first).zip(times).map(|((v, f), t)| (v, f, t)).collect())
}

/// The bundle, with the server's peak memory reset just before it.
async fn export_bundle(
    bench: &ConsoleBench,
    server: &Server,
    http: &reqwest::Client,
    token: &str,
    dir: &Path,
) -> Result<BundleExport, BenchError> {
    let pid = server.child.id();
    std::fs::write(format!("/proc/{pid}/clear_refs"), "5")
        .map_err(|source| BenchError::Process { what: "resetting the server's peak memory".into(), source })?;
    let before = memory(pid, "VmRSS")?;
    let started = Instant::now();
    let mut response = http
        .get(format!("{}/api/researcher/studies/{}/export/bundle.zip", server.url, bench.study))
        .bearer_auth(token)
        .send()
        .await?
        .error_for_status()?;
    let path = dir.join("bundle.zip");
    let mut file = std::fs::File::create(&path)?;
    let mut bytes = 0usize;
    while let Some(chunk) = response.chunk().await? {
        bytes += chunk.len();
        std::io::Write::write_all(&mut file, &chunk)?;
    }
    let seconds = started.elapsed().as_secs_f64();
    let peak = memory(pid, "VmHWM")?;
    let bundle = attune_report::Bundle::read(std::fs::File::open(&path)?)?;
    Ok(BundleExport {
        bytes,
        seconds,
        participants: bundle.manifest.participants,
        answers: bundle.manifest.answers,
        memory: (before, peak),
    })
}

/// The source participant's answer, given by participant `p` (its events as the walk logged
/// them; the bench's own walk logs only what the server takes).
fn copy(p: ParticipantId, r: &AnswerRecord, events: &serde_json::Value) -> NewAnswer {
    NewAnswer {
        participant: p,
        round: r.round.clone(),
        query_index: r.query_index,
        answer: r.answer,
        server_ms: r.server_ms,
        client_ms: r.client_ms,
        events: serde_json::from_value(events.clone()).unwrap_or_default(),
    }
}

impl std::fmt::Display for ConsoleReport {
    fn fmt(&self, out: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let a = &self.bench;
        writeln!(
            out,
            "study {} with {} participants, {} answers each ({} still answering: {} new answers between polls), {} polls",
            a.study, a.participants, self.answers, self.active, self.active, a.polls
        )?;
        writeln!(out, "{:<34} {:>9} {:>9} {:>9} {:>9}", "view", "first ms", "p50 ms", "p95 ms", "max ms")?;
        for (v, first, t) in &self.views {
            writeln!(out, "{:<34} {:>9.1} {:>9.1} {:>9.1} {:>9.1}", v, first, q(t, 0.5), q(t, 0.95), q(t, 1.0))?;
        }
        let b = &self.bundle;
        let (before, peak) = (b.memory.0 as f64, b.memory.1 as f64);
        writeln!(
            out,
            "bundle.zip: {:.1} MB in {:.1} s ({} participants, {} answers); server memory {:.0} MB before, peak {:.0} MB during: {:+.1} MB",
            b.bytes as f64 / 1e6,
            b.seconds,
            b.participants,
            b.answers,
            before / 1e6,
            peak / 1e6,
            (peak - before) / 1e6
        )
    }
}
