//! `attune researcher-token`: issue researcher tokens (printed once, stored hashed), list them,
//! revoke them. A token has a role (owner, analyst, viewer), may be scoped to one study and may
//! expire. Making and revoking are written to the audit log as this machine's user.

use anyhow::Context;
use attune_http::{hash_token, new_token};
use attune_store::{Actor, NewResearcherToken, ResearcherToken, Role, Store, now_ms};
use clap::{Args, Subcommand};

/// Arguments of `attune researcher-token`: a subcommand, or (for `issue`, the default) its
/// options directly.
#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct ResearcherTokenArgs {
    /// What to do (default: issue).
    #[command(subcommand)]
    pub command: Option<TokenCommand>,
    /// `issue`'s options, when no subcommand is named.
    #[command(flatten)]
    pub create: CreateArgs,
}

/// The subcommands.
///
/// Making a token is `issue`, not `create`: `create` read as the `--create-db` flag's old
/// spelling `--create`, which makes the database, not a token. The old name is still taken.
#[derive(Debug, Subcommand)]
pub enum TokenCommand {
    /// Issue a token and print it (once).
    Issue(CreateArgs),
    /// The old name of `issue`: still taken, with a note.
    #[command(hide = true)]
    Create(CreateArgs),
    /// List the tokens: id, label, study, created, expires, state. Never the tokens themselves.
    List(DbArgs),
    /// Revoke a token by the id `list` shows: it stops working at once.
    Revoke(RevokeArgs),
}

/// Where the tokens are.
#[derive(Debug, Args)]
pub struct DbArgs {
    /// Database URL (as for `serve`).
    #[arg(long, env = "DATABASE_URL", default_value = "sqlite://attune.db")]
    pub db: String,
}

/// Options of `issue`.
#[derive(Debug, Args)]
pub struct CreateArgs {
    #[command(flatten)]
    pub db: DbArgs,
    /// A label to recognise the token by (who or where it is used).
    #[arg(long, default_value = "researcher")]
    pub label: String,
    /// The one study (slug) the token reaches; without it, every study.
    #[arg(long)]
    pub study: Option<String>,
    /// What the token may do: `owner` (everything), `analyst` (read and export, external ids
    /// pseudonymised), `viewer` (progress, jobs, balance, quality; no answers, no exports).
    #[arg(long, default_value = "owner", value_parser = parse_role)]
    pub role: Role,
    /// An analyst's token sees the real external ids (e.g. to pay or reject on the recruiting
    /// platform) rather than their pseudonyms.
    #[arg(long)]
    pub external_ids: bool,
    /// How long the token works: a number and a unit, e.g. `30d`, `12h`, `90m`; without it, until
    /// revoked.
    #[arg(long, value_parser = parse_duration_ms)]
    pub expires: Option<i64>,
    /// Create the SQLite database if it does not exist (without it, a mistyped path is an error
    /// rather than a new, empty database the server never reads).
    #[arg(long)]
    pub create_db: bool,
    /// The old spelling of `--create-db`, which read as the `create` subcommand: still taken,
    /// with a note.
    #[arg(long = "create", hide = true)]
    pub create_old_spelling: bool,
}

impl CreateArgs {
    /// Whether to create the database, saying so once when the old spelling asked for it.
    fn create_db(&self) -> bool {
        if self.create_old_spelling {
            eprintln!(
                "note: `--create` is now `--create-db` (it creates the SQLite database; `researcher-token issue` makes \
                 a token)"
            );
        }
        self.create_db || self.create_old_spelling
    }
}

/// Options of `revoke`.
#[derive(Debug, Args)]
pub struct RevokeArgs {
    #[command(flatten)]
    pub db: DbArgs,
    /// The token's id, as `list` shows it.
    pub id: i64,
}

fn parse_role(s: &str) -> Result<Role, String> {
    s.parse().map_err(|e: attune_store::UnknownRole| e.to_string())
}

/// Who runs this command line, for the audit log: the operating system's user.
pub(crate) fn command_line() -> Actor {
    let user = std::env::var("USER").or_else(|_| std::env::var("LOGNAME")).unwrap_or_else(|_| "unknown user".into());
    Actor::command_line(&user)
}

/// `30d`, `12h`, `90m`, `45s` in milliseconds.
fn parse_duration_ms(s: &str) -> Result<i64, String> {
    let bad = || format!("`{s}` is not a duration (a number and d, h, m or s, e.g. 30d)");
    let split = s.find(|c: char| !c.is_ascii_digit()).ok_or_else(bad)?;
    let (n, unit) = s.split_at(split);
    let n: i64 = n.parse().map_err(|_| bad())?;
    let unit_ms = match unit {
        "d" => 86_400_000,
        "h" => 3_600_000,
        "m" => 60_000,
        "s" => 1_000,
        _ => return Err(bad()),
    };
    match n.checked_mul(unit_ms) {
        Some(ms) if ms > 0 => Ok(ms),
        _ => Err(bad()),
    }
}

/// The file of a `sqlite://` URL, unless it is in memory.
fn sqlite_file(url: &str) -> Option<std::path::PathBuf> {
    let rest = url.strip_prefix("sqlite://").or_else(|| url.strip_prefix("sqlite:"))?;
    let path = rest.split('?').next().unwrap_or(rest);
    (!path.is_empty() && !path.contains(":memory:")).then(|| std::path::PathBuf::from(path))
}

/// Opens the store, refusing a SQLite file that does not exist unless `create`.
pub(crate) async fn open(url: &str, create: bool) -> anyhow::Result<Store> {
    let db = super::serve::redacted(url);
    if let Some(file) = sqlite_file(url)
        && !create
        && !file.exists()
    {
        anyhow::bail!("{} does not exist (start `attune serve --db {db}` first, or add --create-db)", file.display());
    }
    Store::open(url).await.with_context(|| format!("opening {db}"))
}

pub fn run(args: ResearcherTokenArgs) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    runtime.block_on(async {
        match args.command {
            None => create(args.create).await,
            Some(TokenCommand::Issue(a)) => create(a).await,
            Some(TokenCommand::Create(a)) => {
                eprintln!("note: `researcher-token create` is now `researcher-token issue`");
                create(a).await
            }
            Some(TokenCommand::List(a)) => list(a).await,
            Some(TokenCommand::Revoke(a)) => revoke(a).await,
        }
    })
}

async fn create(args: CreateArgs) -> anyhow::Result<()> {
    if args.external_ids && args.role != Role::Analyst {
        anyhow::bail!(
            "--external-ids is for an analyst's token: an owner's always shows external ids, a viewer's never does"
        );
    }
    let store = open(&args.db.db, args.create_db()).await?;
    if let Some(slug) = &args.study {
        let known = store.study_slugs().await?;
        if !known.contains(slug) {
            anyhow::bail!(
                "no study `{slug}` in this database (it has: {}; `attune serve` registers a study when it loads its protocol)",
                if known.is_empty() { "none yet".to_string() } else { known.join(", ") }
            );
        }
    }
    let token = new_token();
    let expires_ms = args.expires.map(|ms| now_ms() + ms);
    let new = NewResearcherToken {
        token_hash: &hash_token(&token),
        label: &args.label,
        study: args.study.as_deref(),
        expires_ms,
        role: args.role,
        external_ids: args.external_ids,
    };
    let stored = store.create_researcher_token(&new, &command_line()).await?;
    println!("{token}");
    eprintln!(
        "researcher token {} `{}` ({}) created in {} for {}, {}; it is shown only now: use it as `Authorization: Bearer <token>`",
        stored.id,
        stored.label,
        stored.role,
        super::serve::redacted(&args.db.db),
        stored.study.as_deref().map_or("every study".to_string(), |s| format!("study `{s}` only")),
        stored.expires_ms.map_or("until revoked".to_string(), |e| format!("until {}", utc(e))),
    );
    Ok(())
}

async fn list(args: DbArgs) -> anyhow::Result<()> {
    let store = open(&args.db, false).await?;
    let now = now_ms();
    println!(
        "{:>4}  {:<20}  {:<8}  {:<12}  {:<16}  {:<16}  state",
        "id", "label", "role", "study", "created (UTC)", "expires (UTC)"
    );
    for t in store.researcher_tokens().await? {
        let role = match (t.role, t.external_ids) {
            (Role::Analyst, true) => "analyst+".to_string(),
            (r, _) => r.to_string(),
        };
        println!(
            "{:>4}  {:<20}  {:<8}  {:<12}  {:<16}  {:<16}  {}",
            t.id,
            t.label,
            role,
            t.study.as_deref().unwrap_or("(every)"),
            utc(t.created_ms),
            t.expires_ms.map_or("never".to_string(), utc),
            state(&t, now)
        );
    }
    Ok(())
}

fn state(t: &ResearcherToken, now: i64) -> &'static str {
    match t.refusal_at(now) {
        None => "active",
        Some(_) if t.revoked_ms.is_some() => "revoked",
        Some(_) => "expired",
    }
}

async fn revoke(args: RevokeArgs) -> anyhow::Result<()> {
    let store = open(&args.db.db, false).await?;
    if !store.revoke_researcher_token(args.id, &command_line()).await? {
        anyhow::bail!("no active researcher token {} (`attune researcher-token list` shows them)", args.id);
    }
    eprintln!("researcher token {} revoked", args.id);
    Ok(())
}

/// `YYYY-MM-DD HH:MM` in UTC (days to a civil date: Howard Hinnant's algorithm).
fn utc(ms: i64) -> String {
    let secs = ms.div_euclid(1000);
    let (days, rest) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02} {:02}:{:02}", rest / 3600, rest % 3600 / 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_and_dates_read_as_written() {
        assert_eq!(parse_duration_ms("30d"), Ok(30 * 86_400_000));
        assert_eq!(parse_duration_ms("90m"), Ok(90 * 60_000));
        for bad in ["", "30", "d", "3x", "-1d", "0h", "99999999999999999d"] {
            assert!(parse_duration_ms(bad).is_err(), "{bad}");
        }
        assert_eq!(utc(0), "1970-01-01 00:00");
        assert_eq!(utc(1_797_432_137_751), "2026-12-16 14:42");
        assert_eq!(utc(951_782_400_000), "2000-02-29 00:00");
    }
}
