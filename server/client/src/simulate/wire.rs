//! The walk's requests as the browser sends them: one call, its answer or the server's refusal,
//! the join page's waits, and the ack log.

use super::SimulateError;
use attune_http::participant::Joined;
use reqwest::Method;
use serde_json::Value;
use std::io::Write;
use std::sync::Mutex;

/// Appends one line to the ack log, flushed at once (a killed server must not lose it).
pub(crate) fn log_line(log: &Option<Mutex<std::fs::File>>, line: &str) -> Result<(), SimulateError> {
    if let Some(log) = log {
        let mut f = log.lock().map_err(|_| SimulateError::Poisoned { what: "ack log" })?;
        f.write_all(line.as_bytes())?;
        f.flush()?;
    }
    Ok(())
}

/// One request of the walk; a refusal is an error naming the server's message.
pub(crate) async fn call<T: serde::de::DeserializeOwned>(
    client: &reqwest::Client,
    method: Method,
    url: String,
    token: Option<&str>,
    body: Option<Value>,
) -> Result<T, SimulateError> {
    let mut req = client.request(method, &url);
    if let Some(t) = token {
        req = req.bearer_auth(t);
    }
    if let Some(b) = body {
        req = req.json(&b);
    }
    let res = req.send().await.map_err(|source| SimulateError::Request { url: url.clone(), source })?;
    answer_of(res, &url).await
}

/// A response's JSON as `T`, or its refusal in one line (status and the server's message).
async fn answer_of<T: serde::de::DeserializeOwned>(res: reqwest::Response, url: &str) -> Result<T, SimulateError> {
    let status = res.status();
    let bytes = res.bytes().await.map_err(|source| SimulateError::Read { url: url.to_string(), source })?;
    if !status.is_success() {
        let message = serde_json::from_slice::<Value>(&bytes).ok();
        let message = message.as_ref().and_then(|v| v["message"].as_str()).unwrap_or("no message");
        return Err(SimulateError::Refused { url: url.to_string(), status, message: message.to_string() });
    }
    serde_json::from_slice(&bytes).map_err(|source| SimulateError::Undocumented { url: url.to_string(), source })
}

/// A join that waits as the join page does when the study has had its joins this minute (429
/// with `Retry-After`), up to five times: a simulated launch larger than the study's
/// `joins_per_minute` is let in over the minutes that takes, as real participants would be.
pub(crate) async fn join_as_the_page_does(
    client: &reqwest::Client,
    url: &str,
    join: &Value,
) -> Result<Joined, SimulateError> {
    for _ in 0..5 {
        let res = client
            .post(url)
            .json(join)
            .send()
            .await
            .map_err(|source| SimulateError::Request { url: url.to_string(), source })?;
        if res.status() == reqwest::StatusCode::TOO_MANY_REQUESTS {
            let wait = res
                .headers()
                .get(reqwest::header::RETRY_AFTER)
                .and_then(|v| v.to_str().ok())
                .and_then(|v| v.parse::<u64>().ok())
                .unwrap_or(10)
                .clamp(1, 60);
            tokio::time::sleep(std::time::Duration::from_secs(wait)).await;
            continue;
        }
        return answer_of(res, url).await;
    }
    Err(SimulateError::JoinRate { url: url.to_string() })
}
