//! What one client may take from the server: joins per address, streams per token and in all,
//! how long a request may take to arrive and to be answered. Defaults a paid online study lives
//! with (`attune serve --help` names the flags); each refusal is the JSON error every API failure
//! has, with `Retry-After` where waiting helps.

use crate::error::AppError;
use std::collections::HashMap;
use std::net::IpAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The configurable limits.
#[derive(Clone, Debug)]
pub struct Limits {
    /// Joins per client address per minute (`0`: no limit, for load tests).
    pub joins_per_minute: u32,
    /// Read the client address from the last `X-Forwarded-For` entry (behind a reverse proxy,
    /// where every connection comes from the proxy).
    pub trust_forwarded_for: bool,
    /// Open streams (render WebSockets and event streams, each counted apart) per token.
    pub streams_per_token: usize,
    /// Open streams of each kind in all.
    pub max_streams: usize,
    /// Open connections in all; more are closed as they arrive.
    pub max_connections: usize,
    /// Open connections per client address (IPv6: per /64); more are closed as they arrive
    /// (`0`: no cap, for load tests, and off behind a trusted proxy, whose connections all come
    /// from one address).
    pub max_connections_per_address: usize,
    /// Longest a client may take to send a request's headers (slow-header clients are cut).
    pub header_read_timeout: Duration,
    /// Longest a request may take to be read and answered (streams once they are open, and the
    /// step's long poll up to its own 30 s, are not cut by it).
    pub request_timeout: Duration,
    /// A render WebSocket with no message for this long is closed (the page reopens it).
    pub stream_idle_timeout: Duration,
    /// When every render place is taken, one whose stream has drawn nothing for this long gives
    /// way to a new stream (the longest idle first).
    pub stream_give_way_after: Duration,
    /// Frames waiting for the render thread from which live views are drawn smaller, before
    /// anyone's wait grows (0: never).
    pub overload_backlog: usize,
    /// Each side of a live view drawn under overload, as a share of the size asked for (the
    /// browser scales the picture up; the frame says it was scaled).
    pub overload_scale: f64,
    /// The smallest share of a side a live view is drawn at under overload, however long the
    /// queue (each further `overload_backlog` waiting scales by `overload_scale` again).
    pub overload_min_scale: f64,
    /// Frames drawn ahead that may wait for idle render time (the other state at the camera in
    /// use, the next query's first views); the oldest is dropped for a new one (0: none drawn
    /// ahead).
    pub draw_ahead: usize,
}

impl Default for Limits {
    fn default() -> Limits {
        Limits {
            joins_per_minute: 10,
            trust_forwarded_for: false,
            streams_per_token: 4,
            max_streams: 1000,
            max_connections: 4096,
            max_connections_per_address: 64,
            header_read_timeout: Duration::from_secs(10),
            request_timeout: Duration::from_secs(45),
            stream_idle_timeout: Duration::from_secs(15 * 60),
            stream_give_way_after: Duration::from_secs(60),
            overload_backlog: 6,
            overload_scale: 0.5,
            overload_min_scale: 0.25,
            draw_ahead: 64,
        }
    }
}

/// Joins counted per client address in one-minute windows.
#[derive(Debug, Default)]
pub struct JoinCounter {
    windows: Mutex<HashMap<IpAddr, (Instant, u32)>>,
}

/// Addresses remembered before the oldest windows are dropped.
const JOIN_ADDRESSES: usize = 100_000;

/// What joins are counted by: an IPv4 address, or an IPv6 address's /64. One IPv6 subscriber
/// (a home, a phone, a cloud machine) is given a whole /64, so counting single IPv6 addresses
/// would give one person 2^64 join limits.
pub(crate) fn client_network(address: IpAddr) -> IpAddr {
    match address {
        IpAddr::V4(_) => address,
        IpAddr::V6(v6) => match v6.to_ipv4_mapped() {
            Some(v4) => IpAddr::V4(v4),
            None => IpAddr::V6(std::net::Ipv6Addr::from(u128::from(v6) & !((1u128 << 64) - 1))),
        },
    }
}

impl JoinCounter {
    /// Counts a join from `address` (IPv6: from its /64); a join beyond `per_minute` in that
    /// network's current minute is refused with how long to wait.
    pub fn admit(&self, address: IpAddr, per_minute: u32) -> Result<(), AppError> {
        if per_minute == 0 {
            return Ok(());
        }
        let address = client_network(address);
        let now = Instant::now();
        let minute = Duration::from_secs(60);
        let Ok(mut windows) = self.windows.lock() else { return Ok(()) };
        if windows.len() >= JOIN_ADDRESSES {
            windows.retain(|_, (start, _)| now.duration_since(*start) < minute);
        }
        let (start, count) = windows.entry(address).or_insert((now, 0));
        if now.duration_since(*start) >= minute {
            *start = now;
            *count = 0;
        }
        if *count >= per_minute {
            let wait = minute.saturating_sub(now.duration_since(*start));
            return Err(AppError::TooManyRequests {
                message: format!(
                    "more than {per_minute} joins a minute from this {}; try again shortly",
                    if address.is_ipv6() { "network (/64)" } else { "address" }
                ),
                retry_after_s: wait.as_secs().max(1),
            });
        }
        *count += 1;
        Ok(())
    }
}

/// Open connections per client network (an IPv4 address, an IPv6 /64), for the per-address cap.
#[derive(Default)]
pub struct ConnectionsPerAddress {
    open: Mutex<HashMap<IpAddr, usize>>,
}

/// A connection's place under [`ConnectionsPerAddress`]; given back when dropped.
pub struct AddressSlot {
    counts: Arc<ConnectionsPerAddress>,
    network: IpAddr,
}

impl ConnectionsPerAddress {
    /// A place for a new connection from `address`, or `None` when its network has `max` open
    /// (`max` 0: no cap).
    pub fn take(self: &Arc<Self>, address: IpAddr, max: usize) -> Option<AddressSlot> {
        let network = client_network(address);
        let mut open = self.open.lock().ok()?;
        let n = open.entry(network).or_insert(0);
        if max > 0 && *n >= max {
            return None;
        }
        *n += 1;
        Some(AddressSlot { counts: self.clone(), network })
    }
}

impl Drop for AddressSlot {
    fn drop(&mut self) {
        if let Ok(mut open) = self.counts.open.lock()
            && let Some(n) = open.get_mut(&self.network)
        {
            *n -= 1;
            if *n == 0 {
                open.remove(&self.network);
            }
        }
    }
}

/// Which stream a slot is for: each kind is counted apart.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum StreamKind {
    /// `GET /api/stream`.
    Render,
    /// `GET /api/session/events`.
    Events,
}

impl StreamKind {
    fn name(self) -> &'static str {
        match self {
            StreamKind::Render => "render streams",
            StreamKind::Events => "event streams",
        }
    }
}

/// One open stream's place.
#[derive(Debug)]
struct Place {
    kind: StreamKind,
    token: String,
    /// When it last drew (or when it was taken).
    last_used: Instant,
}

/// The open streams' places, by id.
#[derive(Debug, Default)]
struct Places {
    next: u64,
    by_id: HashMap<u64, Place>,
}

/// Open streams by token and kind.
#[derive(Debug, Default)]
pub struct StreamSlots {
    open: Mutex<Places>,
}

/// A held stream slot; dropping it frees the slot. A render stream's slot can be given to
/// another stream while it is idle ([`StreamSlots::take`]); [`StreamSlot::held`] says so.
#[derive(Debug)]
pub struct StreamSlot {
    slots: Arc<StreamSlots>,
    id: u64,
}

impl StreamSlots {
    /// Takes a slot for a stream of `token` (by its hash), or says which limit it is over. When
    /// every render place is taken, the render stream idle longest (at least
    /// `limits.stream_give_way_after`) gives its place to this one instead of this one being
    /// refused; it takes a place again when it next draws, if there is one.
    pub fn take(self: &Arc<Self>, kind: StreamKind, token_hash: &str, limits: &Limits) -> Result<StreamSlot, AppError> {
        let mut open = self.open.lock().map_err(|_| AppError::Internal("stream slots poisoned".into()))?;
        let mine = open.by_id.values().filter(|p| p.kind == kind && p.token == token_hash).count();
        if mine >= limits.streams_per_token {
            return Err(AppError::TooManyRequests {
                message: format!(
                    "this session has {mine} {} open, its most; close one (another tab?) first",
                    kind.name()
                ),
                retry_after_s: 5,
            });
        }
        let all = open.by_id.values().filter(|p| p.kind == kind).count();
        if all >= limits.max_streams {
            let now = Instant::now();
            let idlest = (kind == StreamKind::Render)
                .then(|| {
                    open.by_id
                        .iter()
                        .filter(|(_, p)| {
                            p.kind == kind && now.duration_since(p.last_used) >= limits.stream_give_way_after
                        })
                        .min_by_key(|(_, p)| p.last_used)
                        .map(|(&id, _)| id)
                })
                .flatten();
            match idlest {
                Some(id) => {
                    open.by_id.remove(&id);
                }
                None => {
                    return Err(AppError::Busy {
                        message: format!("the server has {all} {} open, its most; try again shortly", kind.name()),
                        retry_after_s: 5,
                    });
                }
            }
        }
        let id = open.next;
        open.next += 1;
        open.by_id.insert(id, Place { kind, token: token_hash.to_string(), last_used: Instant::now() });
        Ok(StreamSlot { slots: self.clone(), id })
    }

    /// Streams of `kind` open now.
    pub fn open(&self, kind: StreamKind) -> usize {
        self.open.lock().map(|o| o.by_id.values().filter(|p| p.kind == kind).count()).unwrap_or(0)
    }
}

impl StreamSlot {
    /// Whether the place is still this stream's (not given to another while it was idle).
    pub fn held(&self) -> bool {
        self.slots.open.lock().is_ok_and(|o| o.by_id.contains_key(&self.id))
    }

    /// Marks the place used now (a frame was drawn): the longer a place goes unused, the sooner
    /// it gives way.
    pub fn used(&self) {
        if let Ok(mut o) = self.slots.open.lock()
            && let Some(p) = o.by_id.get_mut(&self.id)
        {
            p.last_used = Instant::now();
        }
    }
}

impl Drop for StreamSlot {
    fn drop(&mut self) {
        if let Ok(mut open) = self.slots.open.lock() {
            open.by_id.remove(&self.id);
        }
    }
}

/// The address a request came from: the connection's peer, or behind a trusted proxy the last
/// `X-Forwarded-For` entry (the one the proxy added; earlier ones are the client's to forge).
pub fn client_address(headers: &axum::http::HeaderMap, peer: Option<IpAddr>, limits: &Limits) -> IpAddr {
    let forwarded = || {
        headers
            .get_all("x-forwarded-for")
            .iter()
            .filter_map(|v| v.to_str().ok())
            .flat_map(|v| v.split(','))
            .last()
            .and_then(|a| a.trim().parse::<IpAddr>().ok())
    };
    let from_proxy = if limits.trust_forwarded_for { forwarded() } else { None };
    from_proxy.or(peer).unwrap_or(IpAddr::V4(std::net::Ipv4Addr::UNSPECIFIED))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joins_beyond_the_limit_wait_for_the_next_minute_and_each_address_counts_apart() {
        let joins = JoinCounter::default();
        let a: IpAddr = "203.0.113.7".parse().unwrap();
        let b: IpAddr = "203.0.113.8".parse().unwrap();
        for _ in 0..3 {
            joins.admit(a, 3).unwrap();
        }
        match joins.admit(a, 3) {
            Err(AppError::TooManyRequests { retry_after_s, .. }) => assert!((1..=60).contains(&retry_after_s)),
            other => panic!("{other:?}"),
        }
        joins.admit(b, 3).unwrap();
        for _ in 0..100 {
            joins.admit(a, 0).unwrap(); // 0: no limit
        }
    }

    #[test]
    fn an_ipv6_64_counts_as_one_address_and_mapped_ipv4_as_its_ipv4() {
        let joins = JoinCounter::default();
        // the same /64, other interface ids: one budget
        for host in ["2001:db8:1:2::1", "2001:db8:1:2::2", "2001:db8:1:2:ffff:ffff:ffff:ffff"] {
            joins.admit(host.parse().unwrap(), 3).unwrap();
        }
        match joins.admit("2001:db8:1:2:abcd::9".parse().unwrap(), 3) {
            Err(AppError::TooManyRequests { message, .. }) => assert!(message.contains("network (/64)"), "{message}"),
            other => panic!("{other:?}"),
        }
        // the next /64 is another subscriber
        joins.admit("2001:db8:1:3::1".parse().unwrap(), 3).unwrap();
        // an IPv4 client seen through an IPv6 socket is its IPv4 address
        for _ in 0..3 {
            joins.admit("::ffff:203.0.113.9".parse().unwrap(), 3).unwrap();
        }
        assert!(joins.admit("203.0.113.9".parse().unwrap(), 3).is_err());
        assert!(joins.admit("203.0.113.10".parse().unwrap(), 3).is_ok());
    }

    #[test]
    fn connections_are_capped_per_network_and_their_places_given_back() {
        let counts = Arc::new(ConnectionsPerAddress::default());
        let a: IpAddr = "203.0.113.7".parse().unwrap();
        let held: Vec<AddressSlot> = (0..2).map(|_| counts.take(a, 2).unwrap()).collect();
        assert!(counts.take(a, 2).is_none(), "a third from the address");
        assert!(counts.take("203.0.113.8".parse().unwrap(), 2).is_some(), "another address");
        let v6 = |s: &str| -> IpAddr { s.parse().unwrap() };
        let _x = counts.take(v6("2001:db8::1"), 1).unwrap();
        assert!(counts.take(v6("2001:db8::2"), 1).is_none(), "the same /64");
        drop(held);
        assert!(counts.take(a, 2).is_some(), "places come back when connections end");
        assert!((0..100).all(|_| counts.take(a, 0).map(std::mem::forget).is_some()), "0: no cap");
    }

    #[test]
    fn stream_slots_are_counted_per_token_and_in_all_and_freed_when_dropped() {
        let slots = Arc::new(StreamSlots::default());
        let limits = Limits { streams_per_token: 2, max_streams: 3, ..Limits::default() };
        let one = slots.take(StreamKind::Render, "t", &limits).unwrap();
        let _two = slots.take(StreamKind::Render, "t", &limits).unwrap();
        assert!(matches!(slots.take(StreamKind::Render, "t", &limits), Err(AppError::TooManyRequests { .. })));
        let _events = slots.take(StreamKind::Events, "t", &limits).unwrap(); // counted apart
        let _other = slots.take(StreamKind::Render, "u", &limits).unwrap();
        assert!(matches!(slots.take(StreamKind::Render, "v", &limits), Err(AppError::Busy { .. })), "3 in all");
        drop(one);
        assert_eq!(slots.open(StreamKind::Render), 2);
        slots.take(StreamKind::Render, "t", &limits).unwrap();
    }

    #[test]
    fn when_every_render_place_is_taken_the_longest_idle_gives_way_and_event_streams_never_do() {
        let slots = Arc::new(StreamSlots::default());
        let limits = Limits { max_streams: 2, stream_give_way_after: Duration::ZERO, ..Limits::default() };
        let idle = slots.take(StreamKind::Render, "a", &limits).unwrap();
        let busy = slots.take(StreamKind::Render, "b", &limits).unwrap();
        idle.used();
        busy.used(); // used after `idle`: `idle` has been idle longest
        let newcomer = slots.take(StreamKind::Render, "c", &limits).unwrap();
        assert!(!idle.held() && busy.held() && newcomer.held(), "the longest idle gave way");
        assert_eq!(slots.open(StreamKind::Render), 2);
        drop(idle); // its place was given away already: nothing more is freed
        assert_eq!(slots.open(StreamKind::Render), 2);
        // a place is given only by a stream idle long enough
        let patient = Limits { stream_give_way_after: Duration::from_secs(3600), ..limits.clone() };
        assert!(matches!(slots.take(StreamKind::Render, "d", &patient), Err(AppError::Busy { .. })));
        // event streams do not look at their place again, so they are never asked to give it up
        let _e1 = slots.take(StreamKind::Events, "a", &limits).unwrap();
        let _e2 = slots.take(StreamKind::Events, "b", &limits).unwrap();
        assert!(matches!(slots.take(StreamKind::Events, "c", &limits), Err(AppError::Busy { .. })));
    }

    #[test]
    fn the_client_address_is_the_proxys_last_entry_only_when_the_proxy_is_trusted() {
        let mut headers = axum::http::HeaderMap::new();
        headers.append("x-forwarded-for", "1.1.1.1, 198.51.100.4".parse().unwrap());
        let peer: IpAddr = "127.0.0.1".parse().unwrap();
        let trusted = Limits { trust_forwarded_for: true, ..Limits::default() };
        assert_eq!(client_address(&headers, Some(peer), &trusted), "198.51.100.4".parse::<IpAddr>().unwrap());
        assert_eq!(client_address(&headers, Some(peer), &Limits::default()), peer);
    }
}

/// The address a request came from (see [`client_address`]); the server puts each connection's
/// peer into the request's extensions.
#[derive(Clone, Copy, Debug)]
pub struct ClientAddress(pub IpAddr);

impl axum::extract::FromRequestParts<crate::AppState> for ClientAddress {
    type Rejection = std::convert::Infallible;
    async fn from_request_parts(
        parts: &mut axum::http::request::Parts,
        app: &crate::AppState,
    ) -> Result<ClientAddress, Self::Rejection> {
        let peer = parts.extensions.get::<axum::extract::ConnectInfo<std::net::SocketAddr>>().map(|c| c.0.ip());
        Ok(ClientAddress(client_address(&parts.headers, peer, &app.limits)))
    }
}
