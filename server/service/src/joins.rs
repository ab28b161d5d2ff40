//! A study's joins per minute, over every address (its protocol's `joins_per_minute`): a
//! recruiter's launch arrives in bursts, and a study takes them at the rate it was set to, the
//! rest told when to try again.

use std::sync::Mutex;
use std::time::{Duration, Instant};

/// A join beyond the study's rate this minute.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("this study takes {per_minute} joins a minute and has had them: the page tries again by itself")]
pub struct RateReached {
    /// The study's rate.
    pub per_minute: u32,
    /// When the minute ends (s, at least 1).
    pub retry_after_s: u64,
}

/// A study's joins this minute, and what the console shows of the bursts.
#[derive(Debug, Default)]
pub struct JoinRate {
    state: Mutex<JoinRateState>,
}

#[derive(Debug, Default)]
struct JoinRateState {
    /// The current minute's start and its joins (admitted ones).
    minute: Option<(Instant, u32)>,
    /// The most joins any minute admitted since the server started.
    busiest_minute: u32,
    /// Joins refused for the rate since the server started.
    refused: u64,
}

/// What the console shows of a study's joins in this server process.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct JoinBursts {
    /// Joins admitted in the current minute.
    pub this_minute: u32,
    /// The most joins one minute admitted since the server started.
    pub busiest_minute: u32,
    /// Joins refused since the server started because the study's rate was reached.
    pub refused: u64,
    /// The study's rate: joins a minute, over every address.
    pub per_minute: u32,
}

impl JoinRate {
    /// Admits a join of a study that takes `per_minute` a minute, or refuses it with when to
    /// try again.
    pub fn admit(&self, per_minute: u32) -> Result<(), RateReached> {
        let minute = Duration::from_secs(60);
        let Ok(mut s) = self.state.lock() else { return Ok(()) };
        let now = Instant::now();
        let (start, count) = match s.minute {
            Some((start, count)) if now.duration_since(start) < minute => (start, count),
            _ => (now, 0),
        };
        if count >= per_minute {
            s.refused += 1;
            s.minute = Some((start, count));
            return Err(RateReached {
                per_minute,
                retry_after_s: minute.saturating_sub(now.duration_since(start)).as_secs().max(1),
            });
        }
        s.minute = Some((start, count + 1));
        s.busiest_minute = s.busiest_minute.max(count + 1);
        Ok(())
    }

    /// The bursts so far, for the console.
    pub fn bursts(&self, per_minute: u32) -> JoinBursts {
        let Ok(s) = self.state.lock() else { return JoinBursts { per_minute, ..JoinBursts::default() } };
        let this_minute = match s.minute {
            Some((start, count)) if start.elapsed() < Duration::from_secs(60) => count,
            _ => 0,
        };
        JoinBursts { this_minute, busiest_minute: s.busiest_minute, refused: s.refused, per_minute }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_study_takes_its_rate_and_counts_the_rest() {
        let rate = JoinRate::default();
        for _ in 0..3 {
            rate.admit(3).unwrap();
        }
        assert!(matches!(rate.admit(3), Err(RateReached { per_minute: 3, retry_after_s }) if retry_after_s > 0));
        assert!(rate.admit(3).is_err());
        assert_eq!(rate.bursts(3), JoinBursts { this_minute: 3, busiest_minute: 3, refused: 2, per_minute: 3 });
    }
}
