//! Who may try to come in, and how often: wrong resume codes per client network, and each
//! study's joins per minute.
//!
//! A resume code is limited per participant (five wrong codes lock it, in the store); that alone
//! lets one client try a few codes against every id on a list. Counting wrong codes per client
//! network too bounds what one client learns or guesses, whichever ids it names. A study's join
//! rate bounds what a crowd of addresses costs it: every join beyond it in a minute is refused
//! with when to try again (the join page retries by itself), and the console shows the bursts.

use crate::error::AppError;
use std::collections::HashMap;
use std::net::IpAddr;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Wrong resume codes one client network may give in an hour, over every id it names: more
/// than a participant mistyping their own code needs, far fewer than guessing one takes
/// (48-bit codes).
pub const WRONG_CODES_PER_HOUR: u32 = 10;

/// Client networks remembered before the oldest windows are dropped.
const NETWORKS: usize = 100_000;

/// Wrong resume codes per client network (IPv6: per /64), in hour-long windows.
#[derive(Debug, Default)]
pub struct WrongResumeCodes {
    windows: Mutex<HashMap<IpAddr, (Instant, u32)>>,
}

impl WrongResumeCodes {
    /// Refuses a join that brings a resume code from a network that gave
    /// [`WRONG_CODES_PER_HOUR`] wrong ones this hour: before anything is looked up, so the
    /// answer is the same whichever id it names.
    pub fn admit(&self, address: IpAddr) -> Result<(), AppError> {
        let network = crate::limits::client_network(address);
        let hour = Duration::from_secs(3600);
        let Ok(windows) = self.windows.lock() else { return Ok(()) };
        match windows.get(&network) {
            Some(&(start, count)) if start.elapsed() < hour && count >= WRONG_CODES_PER_HOUR => {
                Err(AppError::TooManyRequests {
                    message: format!(
                        "more than {WRONG_CODES_PER_HOUR} wrong resume codes an hour from this {}: continue on the \
                         device you started on, or write to the researcher",
                        if network.is_ipv6() { "network (/64)" } else { "address" }
                    ),
                    retry_after_s: hour.saturating_sub(start.elapsed()).as_secs().max(1),
                })
            }
            _ => Ok(()),
        }
    }

    /// Counts a wrong resume code given from `address`.
    pub fn record(&self, address: IpAddr) {
        let network = crate::limits::client_network(address);
        let hour = Duration::from_secs(3600);
        let Ok(mut windows) = self.windows.lock() else { return };
        if windows.len() >= NETWORKS {
            windows.retain(|_, (start, _)| start.elapsed() < hour);
        }
        let (start, count) = windows.entry(network).or_insert((Instant::now(), 0));
        if start.elapsed() >= hour {
            *start = Instant::now();
            *count = 0;
        }
        *count += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrong_codes_are_limited_per_network() {
        let codes = WrongResumeCodes::default();
        let a: IpAddr = "127.0.0.7".parse().unwrap();
        for _ in 0..WRONG_CODES_PER_HOUR {
            assert!(codes.admit(a).is_ok());
            codes.record(a);
        }
        let refused = codes.admit(a).unwrap_err();
        assert!(matches!(refused, AppError::TooManyRequests { retry_after_s, .. } if retry_after_s > 3000));
        assert!(codes.admit("127.0.0.8".parse().unwrap()).is_ok(), "another address is its own");
        let v6 = |s: &str| s.parse::<IpAddr>().unwrap();
        for _ in 0..WRONG_CODES_PER_HOUR {
            codes.record(v6("2001:db8::1"));
        }
        assert!(codes.admit(v6("2001:db8::ffff")).is_err(), "one /64 is one client");
        assert!(codes.admit(v6("2001:db8:0:1::1")).is_ok());
    }
}
