//! `attune bench console`: what the researcher's console costs at a study's full size.
//!
//! One simulated participant walks the study over HTTP against a real `attune serve` (trained
//! models and all); their rows are then copied in the store to N participants, a few of whom
//! are left short of their last answers. The server is started again on that database and
//! every view the console polls is timed, one request at a time, while the unfinished
//! participants answer between polls (so both the kept and the recomputed paths are measured).
//! Last, the bundle is exported while the server's peak memory is watched.

use anyhow::{Context, anyhow, bail};
use attune_http::{hash_token, new_token};
use attune_store::{Actor, NewAnswer, NewParticipant, NewResearcherToken, Role, Store};
use attune_study::protocol::Protocol;
use clap::Args;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Instant;

/// Arguments of `attune bench console`.
#[derive(Debug, Args)]
pub struct BenchConsoleArgs {
    /// The study to fill: a protocol of `--studies` by slug.
    #[arg(long, default_value = "hri26")]
    pub study: String,
    /// Folder of study protocols.
    #[arg(long, default_value = "studies")]
    pub studies: PathBuf,
    /// Participants in the study.
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(2..=100_000))]
    pub participants: u64,
    /// Of them, still answering while the console polls: each gives one answer between polls.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(0..=1000))]
    pub active: u64,
    /// Polls of every view timed.
    #[arg(long, default_value_t = 40, value_parser = clap::value_parser!(u64).range(1..=10_000))]
    pub polls: u64,
    /// Seed of the simulated participant whose rows are copied.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Leave the scratch folder (the database, the bundle) in place, to look into.
    #[arg(long)]
    pub keep: bool,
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

fn serve(db: &str, studies: &Path) -> anyhow::Result<Server> {
    let exe = std::env::current_exe().context("finding the attune binary")?;
    let mut child = Command::new(exe)
        .args(["serve", "--addr", "127.0.0.1:0", "--db", db, "--join-limit", "0", "--max-connections-per-address", "0"])
        .arg("--studies")
        .arg(studies)
        .env("ATTUNE_RENDER_BACKENDS", "none")
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .context("starting attune serve")?;
    let stderr = child.stderr.take().ok_or_else(|| anyhow!("no stderr from attune serve"))?;
    let mut lines = BufReader::new(stderr).lines();
    let url = loop {
        let Some(line) = lines.next() else { bail!("attune serve ended before it served") };
        let line = line?;
        if let Some(rest) = line.strip_prefix("attune serving on ") {
            break rest.split_whitespace().next().unwrap_or_default().to_string();
        }
    };
    // Keep reading, so that the server never blocks on a full pipe.
    std::thread::spawn(move || for _ in lines {});
    Ok(Server { child, url })
}

/// `VmRSS` or `VmHWM` of a process, bytes.
fn memory(pid: u32, field: &str) -> anyhow::Result<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).context("reading the server's memory")?;
    let line = status.lines().find(|l| l.starts_with(field)).ok_or_else(|| anyhow!("no {field} for {pid}"))?;
    let kb: u64 = line.split_whitespace().nth(1).unwrap_or_default().parse()?;
    Ok(kb * 1024)
}

fn q(sorted: &[f64], p: f64) -> f64 {
    attune_study::stats::quantile_sorted(sorted, p).unwrap_or(0.0)
}

pub fn run(a: BenchConsoleArgs) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    let dir = std::env::temp_dir().join(format!("attune-bench-console-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let result = runtime.block_on(bench(&a, &dir));
    if a.keep {
        eprintln!("the database and the bundle are in {}", dir.display());
    } else {
        let _ = std::fs::remove_dir_all(&dir);
    }
    result
}

async fn bench(a: &BenchConsoleArgs, dir: &Path) -> anyhow::Result<()> {
    let protocol = Protocol::load_dir(&a.studies)?
        .into_iter()
        .find(|p| p.slug.as_str() == a.study)
        .ok_or_else(|| anyhow!("no study `{}` in {}", a.study, a.studies.display()))?;
    let db = format!("sqlite://{}", dir.join("console.db").display());

    eprintln!("one simulated participant walks {} (trained models and all) ...", a.study);
    {
        let server = serve(&db, &a.studies)?;
        let exe = std::env::current_exe()?;
        let out = Command::new(exe)
            .args(["simulate", "--url", &server.url, "--study", &a.study, "--participants", "1"])
            .args(["--seed", &a.seed.to_string()])
            .stdout(Stdio::null())
            .output()
            .context("running attune simulate")?;
        if !out.status.success() {
            bail!("attune simulate failed: {}", String::from_utf8_lossy(&out.stderr).trim());
        }
    }

    let store = Store::open(&db).await?;
    let study = store.ensure_study(protocol.slug.as_str(), &protocol.title, protocol.seed, &protocol.source).await?;
    let source = store.participant_by_number(study, 0).await?.ok_or_else(|| anyhow!("the walk enrolled no one"))?;
    let answers = store.answers_with_events(source.id).await?;
    let steps = store.completed_steps(source.id).await?;
    let models = store.models(source.id).await?;
    let jobs = store.jobs(source.id).await?;
    let held_back = 50.min(answers.len());
    let n = a.participants as usize;
    let active = (a.active as usize).min(n - 1);

    let bar = super::progress_bar(n as u64 - 1, "copying the participant");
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
            let claimed =
                store.claim_job("bench", 60_000).await?.ok_or_else(|| anyhow!("the copied job was not queued"))?;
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

    let server = serve(&db, &a.studies)?;
    let http = reqwest::Client::new();
    let get = |path: String| {
        let request = http.get(format!("{}/api/researcher/{path}", server.url)).bearer_auth(&token);
        async move {
            let started = Instant::now();
            let response = request.send().await?;
            let status = response.status();
            let body = response.bytes().await?;
            if !status.is_success() {
                bail!("{path}: {status} {}", String::from_utf8_lossy(&body));
            }
            Ok::<f64, anyhow::Error>(started.elapsed().as_secs_f64() * 1000.0)
        }
    };
    let views: Vec<String> = VIEWS.iter().map(|v| v.replace("{s}", &a.study)).collect();
    let mut first = Vec::new();
    for v in &views {
        first.push(get(v.clone()).await?);
    }
    let mut times: Vec<Vec<f64>> = vec![Vec::new(); views.len()];
    let bar = super::progress_bar(a.polls, "polling");
    for poll in 0..a.polls as usize {
        // Each unfinished participant answers once between polls, as long as they have answers left.
        let next = answers.len() - held_back + poll;
        if next < answers.len() {
            for &p in &unfinished {
                let (r, events) = &answers[next];
                store.record_answer(&copy(p, r, events), &[]).await?;
            }
        }
        for (k, v) in views.iter().enumerate() {
            times[k].push(get(v.clone()).await?);
        }
        bar.inc(1);
    }
    bar.finish_and_clear();

    // The walk's participant and the finished copies, the unfinished ones, and what they added.
    let answers_stored =
        (n - active) * answers.len() + active * (answers.len() - held_back) + active * held_back.min(a.polls as usize);
    println!(
        "study {} with {n} participants, {} answers each ({active} still answering: {} new answers between polls), {} polls",
        a.study,
        answers.len(),
        active,
        a.polls
    );
    println!("{:<34} {:>9} {:>9} {:>9} {:>9}", "view", "first ms", "p50 ms", "p95 ms", "max ms");
    for (k, v) in views.iter().enumerate() {
        let mut t = times[k].clone();
        t.sort_by(f64::total_cmp);
        println!("{:<34} {:>9.1} {:>9.1} {:>9.1} {:>9.1}", v, first[k], q(&t, 0.5), q(&t, 0.95), q(&t, 1.0));
    }

    // The bundle, with the server's peak memory reset just before it.
    let pid = server.child.id();
    std::fs::write(format!("/proc/{pid}/clear_refs"), "5").context("resetting the server's peak memory")?;
    let before = memory(pid, "VmRSS")?;
    let started = Instant::now();
    let response = http
        .get(format!("{}/api/researcher/studies/{}/export/bundle.zip", server.url, a.study))
        .bearer_auth(&token)
        .send()
        .await?
        .error_for_status()?;
    let path = dir.join("bundle.zip");
    let mut file = std::fs::File::create(&path)?;
    let mut bytes = 0usize;
    let mut response = response;
    while let Some(chunk) = response.chunk().await.context("the bundle's download was cut short")? {
        bytes += chunk.len();
        std::io::Write::write_all(&mut file, &chunk)?;
    }
    let seconds = started.elapsed().as_secs_f64();
    let peak = memory(pid, "VmHWM")?;
    let bundle = attune_report::Bundle::read(std::fs::File::open(&path)?)?;
    if bundle.manifest.participants != n || bundle.manifest.answers != answers_stored {
        bail!(
            "the bundle holds {} participants and {} answers, not {n} and {answers_stored}",
            bundle.manifest.participants,
            bundle.manifest.answers
        );
    }
    println!(
        "bundle.zip: {:.1} MB in {seconds:.1} s ({} participants, {} answers); server memory {:.0} MB before, peak {:.0} MB during: {:+.1} MB",
        bytes as f64 / 1e6,
        bundle.manifest.participants,
        bundle.manifest.answers,
        before as f64 / 1e6,
        peak as f64 / 1e6,
        (peak as f64 - before as f64) / 1e6
    );
    Ok(())
}

/// The source participant's answer, given by participant `p` (its events as the walk logged
/// them; the bench's own walk logs only what the server takes).
fn copy(p: attune_store::ParticipantId, r: &attune_store::AnswerRecord, events: &serde_json::Value) -> NewAnswer {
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
