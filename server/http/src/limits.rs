//! What one client may take from the server: joins per address, connections per address (but
//! for trusted networks), streams per token and in all, how long a request may take to arrive and
//! to be answered. Defaults a paid online study lives with, and a lab of thirty computers behind
//! one address too (`attune serve --help` names the flags); each refusal is the JSON error every
//! API failure has, with `Retry-After` where waiting helps.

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
    /// from one address). The default, [`CONNECTIONS_PER_ADDRESS`], lets a lab of thirty
    /// computers behind one NAT in.
    pub max_connections_per_address: usize,
    /// Networks that are many people behind one address (a campus, a lab with more computers
    /// than the cap allows for): connections from them are held to `max_connections` only, not
    /// to `max_connections_per_address` ([`Limits::connections_per_address_for`]).
    pub trusted_networks: Vec<TrustedNetwork>,
    /// Longest a client may take to send a request's headers (slow-header clients are cut).
    pub header_read_timeout: Duration,
    /// Longest a request may take to be read and answered (streams once they are open, and the
    /// step's long poll up to its own 30 s, are not cut by it).
    pub request_timeout: Duration,
    /// A render WebSocket that has drawn a frame and none since for this long is closed (the page
    /// reopens it).
    pub stream_idle_timeout: Duration,
    /// A render WebSocket that has shown nothing for this long (no frame since it authenticated,
    /// or since a view of it found nothing to draw) is closed: it holds a place under its
    /// token's `streams_per_token` all the while, and a socket that never draws must not hold
    /// it, and its connection, for `stream_idle_timeout`.
    pub stream_show_within: Duration,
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
            max_connections_per_address: CONNECTIONS_PER_ADDRESS,
            trusted_networks: Vec::new(),
            header_read_timeout: Duration::from_secs(10),
            request_timeout: Duration::from_secs(45),
            stream_idle_timeout: Duration::from_secs(15 * 60),
            stream_show_within: Duration::from_secs(60),
            stream_give_way_after: Duration::from_secs(60),
            overload_backlog: 6,
            overload_scale: 0.5,
            overload_min_scale: 0.25,
            draw_ahead: 64,
        }
    }
}

/// The default cap on open connections per client address: a lab of thirty computers behind one
/// NAT, each a browser with its six HTTP/1.1 connections to a host (what browsers open at most),
/// an event stream and a render socket, holds 30 x 8 = 240. One address still cannot hold more
/// than a sixteenth of `max_connections` (4,096), and a campus behind one address names itself
/// with `--trusted-network` instead ([`Limits::trusted_networks`]).
pub const CONNECTIONS_PER_ADDRESS: usize = 256;

impl Limits {
    /// How live views are drawn smaller under load ([`attune_service::rendering::Overload`]).
    pub fn overload(&self) -> attune_service::rendering::Overload {
        let (backlog, scale, min_scale) = (self.overload_backlog, self.overload_scale, self.overload_min_scale);
        attune_service::rendering::Overload { backlog, scale, min_scale }
    }

    /// Whether `address` is in one of [`Limits::trusted_networks`].
    pub fn is_trusted(&self, address: IpAddr) -> bool {
        self.trusted_networks.iter().any(|n| n.contains(address))
    }

    /// The most connections the network of `peer` (a connection's own address, as the listener
    /// sees it) may hold open; 0 for no cap. None behind a trusted proxy (every connection is the
    /// proxy's: the proxy caps its clients, nginx with `limit_conn`), and none from a trusted
    /// network: its one address is a whole campus, for which any number per address would be a
    /// guess, and `max_connections` still bounds them all. Everyone else gets
    /// `max_connections_per_address`.
    pub fn connections_per_address_for(&self, peer: IpAddr) -> usize {
        if self.trust_forwarded_for || self.is_trusted(peer) { 0 } else { self.max_connections_per_address }
    }
}

/// A network given with `--trusted-network CIDR`: an address and how many of its leading bits
/// name the network (`192.0.2.0/24`, `2001:db8::/48`; an address alone is itself, `/32` or
/// `/128`). IPv4 clients seen through an IPv6 socket (`::ffff:192.0.2.7`) are in the IPv4
/// networks that hold their IPv4 address.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TrustedNetwork {
    base: IpAddr,
    prefix: u8,
}

/// Why a `--trusted-network` value is not a network.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum NetworkError {
    /// The part before the `/` is not an IPv4 or IPv6 address.
    NotAnAddress(String),
    /// The part after the `/` is not a number of bits.
    NotAPrefix(String),
    /// More bits than the address has.
    PrefixTooLong {
        /// The bits given.
        prefix: u32,
        /// The address's bits (32 or 128).
        most: u8,
    },
    /// The address has bits set beyond the prefix, so it is not the network's first address:
    /// a typo, or a host meant as its network.
    HostBitsSet {
        /// The network the prefix names.
        network: TrustedNetwork,
    },
}

impl std::fmt::Display for NetworkError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            NetworkError::NotAnAddress(a) => write!(
                f,
                "`{a}` is not an IPv4 or IPv6 address (a network is ADDRESS/BITS, e.g. 192.0.2.0/24 or 2001:db8::/48)"
            ),
            NetworkError::NotAPrefix(p) => write!(f, "`{p}` is not a prefix length (the bits after the `/`)"),
            NetworkError::PrefixTooLong { prefix, most } => {
                write!(f, "/{prefix} is longer than the address's {most} bits")
            }
            NetworkError::HostBitsSet { network } => {
                write!(f, "the address has bits set beyond its prefix; the network is {network}")
            }
        }
    }
}

impl std::error::Error for NetworkError {}

/// The address's bits as a `u128` (an IPv4 address in the low 32), and how many it has.
fn bits(address: IpAddr) -> (u128, u8) {
    match address {
        IpAddr::V4(v4) => (u128::from(u32::from(v4)), 32),
        IpAddr::V6(v6) => (u128::from(v6), 128),
    }
}

/// The mask of the leading `prefix` bits of a `width`-bit address, in its low `width` bits.
fn network_mask(prefix: u8, width: u8) -> u128 {
    let all = if width == 128 { u128::MAX } else { (1u128 << width) - 1 };
    all & !all.checked_shr(u32::from(prefix)).unwrap_or(0)
}

/// An IPv4 client seen through an IPv6 socket is its IPv4 address.
fn unmapped(address: IpAddr) -> IpAddr {
    match address {
        IpAddr::V6(v6) => v6.to_ipv4_mapped().map_or(address, IpAddr::V4),
        IpAddr::V4(_) => address,
    }
}

impl TrustedNetwork {
    /// Whether `address` is in this network.
    pub fn contains(&self, address: IpAddr) -> bool {
        let address = unmapped(address);
        if address.is_ipv4() != self.base.is_ipv4() {
            return false;
        }
        let ((a, width), (b, _)) = (bits(address), bits(self.base));
        let mask = network_mask(self.prefix, width);
        a & mask == b & mask
    }
}

impl std::str::FromStr for TrustedNetwork {
    type Err = NetworkError;

    /// Reads `ADDRESS/BITS` or a bare `ADDRESS`. An IPv4-mapped IPv6 network of at least 96
    /// bits (`::ffff:192.0.2.0/120`) is read as the IPv4 network it maps, the one its clients
    /// are matched against.
    fn from_str(s: &str) -> Result<TrustedNetwork, NetworkError> {
        let s = s.trim();
        let (address, prefix) = match s.split_once('/') {
            Some((a, p)) => (a, Some(p)),
            None => (s, None),
        };
        let base: IpAddr = address.parse().map_err(|_| NetworkError::NotAnAddress(address.to_string()))?;
        let most = bits(base).1;
        let prefix = match prefix {
            None => u32::from(most),
            Some(p) if !p.is_empty() && p.bytes().all(|b| b.is_ascii_digit()) => {
                p.parse::<u32>().map_err(|_| NetworkError::NotAPrefix(p.to_string()))?
            }
            Some(p) => return Err(NetworkError::NotAPrefix(p.to_string())),
        };
        if prefix > u32::from(most) {
            return Err(NetworkError::PrefixTooLong { prefix, most });
        }
        let (base, prefix) = match base {
            IpAddr::V6(v6) if prefix >= 96 && v6.to_ipv4_mapped().is_some() => (unmapped(base), prefix - 96),
            _ => (base, prefix),
        };
        let prefix = prefix as u8; // at most 128, checked above
        let (value, width) = bits(base);
        let mask = network_mask(prefix, width);
        if value & !mask != 0 {
            let first = match base {
                IpAddr::V4(_) => IpAddr::V4(std::net::Ipv4Addr::from((value & mask) as u32)),
                IpAddr::V6(_) => IpAddr::V6(std::net::Ipv6Addr::from(value & mask)),
            };
            return Err(NetworkError::HostBitsSet { network: TrustedNetwork { base: first, prefix } });
        }
        Ok(TrustedNetwork { base, prefix })
    }
}

impl std::fmt::Display for TrustedNetwork {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.base, self.prefix)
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
    /// A place for a new connection from `peer`, or `None` when its network has as many open
    /// as `limits` allow it ([`Limits::connections_per_address_for`]: none for a trusted network).
    pub fn admit(self: &Arc<Self>, peer: IpAddr, limits: &Limits) -> Option<AddressSlot> {
        self.take(peer, limits.connections_per_address_for(peer))
    }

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

/// What an open connection holds: its place under `max_connections` and under its address's cap.
/// Shared between the connection and what outlives it: hyper's connection ends when it is
/// upgraded to a WebSocket, and the socket, which goes on over the same TCP connection, keeps
/// both places until it closes (the server puts them in each request's extensions), so render
/// sockets count under both caps like every other connection.
#[derive(Clone)]
pub struct ConnectionPlaces {
    /// Held for their `Drop`, which gives the places back.
    _held: Arc<(AddressSlot, tokio::sync::OwnedSemaphorePermit)>,
}

impl ConnectionPlaces {
    /// The places of a connection just accepted: under its address's cap, and under
    /// `max_connections` (a permit of the listener's semaphore).
    pub fn new(address: AddressSlot, permit: tokio::sync::OwnedSemaphorePermit) -> ConnectionPlaces {
        ConnectionPlaces { _held: Arc::new((address, permit)) }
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
    /// Whether it holds one of the server's places (`max_streams`) as well as its token's: an
    /// event stream always, a render stream only while it has something to draw.
    in_all: bool,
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

/// A held stream slot: a place under its token's `streams_per_token`, and while
/// [`StreamSlot::held`] one of the server's `max_streams` too. Dropping it frees both. A render
/// stream's server place can be given to another stream while it is idle ([`StreamSlots::take`]);
/// its token's place stays its own.
#[derive(Debug)]
pub struct StreamSlot {
    slots: Arc<StreamSlots>,
    id: u64,
}

/// The refusal of a stream beyond its token's `streams_per_token`.
fn over_token(kind: StreamKind, mine: usize) -> AppError {
    AppError::TooManyRequests {
        message: format!("this session has {mine} {} open, its most; close one (another tab?) first", kind.name()),
        retry_after_s: 5,
    }
}

impl Places {
    /// Gives the place `id` one of the server's places of its kind, or says that they are all
    /// taken. When every render place is taken, the render stream idle longest (at least
    /// `limits.stream_give_way_after`) gives its server place to this one; it keeps its token's.
    fn claim(&mut self, id: u64, limits: &Limits) -> Result<(), AppError> {
        let Some(kind) = self.by_id.get(&id).map(|p| p.kind) else {
            return Err(AppError::Internal("a stream's place went missing".into()));
        };
        if self.by_id.get(&id).is_some_and(|p| p.in_all) {
            return Ok(());
        }
        let all = self.by_id.values().filter(|p| p.kind == kind && p.in_all).count();
        if all >= limits.max_streams {
            let now = Instant::now();
            let idlest = (kind == StreamKind::Render)
                .then(|| {
                    self.by_id
                        .iter()
                        .filter(|(_, p)| {
                            p.kind == kind
                                && p.in_all
                                && now.duration_since(p.last_used) >= limits.stream_give_way_after
                        })
                        .min_by_key(|(_, p)| p.last_used)
                        .map(|(&id, _)| id)
                })
                .flatten();
            match idlest.and_then(|idlest| self.by_id.get_mut(&idlest)) {
                Some(idlest) => idlest.in_all = false,
                None => {
                    return Err(AppError::Busy {
                        message: format!("the server has {all} {} open, its most; try again shortly", kind.name()),
                        retry_after_s: 5,
                    });
                }
            }
        }
        if let Some(p) = self.by_id.get_mut(&id) {
            p.in_all = true;
            p.last_used = Instant::now();
        }
        Ok(())
    }
}

impl StreamSlots {
    /// Takes a place for a stream of `token` (by its hash) under its token's count only, holding
    /// none of the server's places yet, or says that the token has its most open. A render
    /// socket is counted from the moment it authenticates, so one that never draws still takes
    /// one of its viewer's few sockets; it takes a server place ([`StreamSlot::claim`]) when it
    /// has something to draw.
    pub fn admit(
        self: &Arc<Self>,
        kind: StreamKind,
        token_hash: &str,
        limits: &Limits,
    ) -> Result<StreamSlot, AppError> {
        let mut open = self.open.lock().map_err(|_| AppError::Internal("stream slots poisoned".into()))?;
        let mine = open.by_id.values().filter(|p| p.kind == kind && p.token == token_hash).count();
        if mine >= limits.streams_per_token {
            return Err(over_token(kind, mine));
        }
        let id = open.next;
        open.next += 1;
        let place = Place { kind, token: token_hash.to_string(), in_all: false, last_used: Instant::now() };
        open.by_id.insert(id, place);
        Ok(StreamSlot { slots: self.clone(), id })
    }

    /// Takes a slot for a stream of `token` (by its hash), under its token's count and among the
    /// server's places at once, or says which limit it is over. When every render place is
    /// taken, the render stream idle longest (at least `limits.stream_give_way_after`) gives its
    /// place to this one instead of this one being refused; it takes a place again when it next
    /// draws, if there is one.
    pub fn take(self: &Arc<Self>, kind: StreamKind, token_hash: &str, limits: &Limits) -> Result<StreamSlot, AppError> {
        let slot = self.admit(kind, token_hash, limits)?;
        slot.claim(limits)?;
        Ok(slot)
    }

    /// Streams of `kind` holding one of the server's places now.
    pub fn open(&self, kind: StreamKind) -> usize {
        self.open.lock().map(|o| o.by_id.values().filter(|p| p.kind == kind && p.in_all).count()).unwrap_or(0)
    }

    /// Streams of `kind` open now for `token_hash`, with a server place or without.
    pub fn open_for(&self, kind: StreamKind, token_hash: &str) -> usize {
        self.open
            .lock()
            .map(|o| o.by_id.values().filter(|p| p.kind == kind && p.token == token_hash).count())
            .unwrap_or(0)
    }
}

impl StreamSlot {
    /// Whether the stream holds one of the server's places (not given to another while it was
    /// idle, nor given back with [`StreamSlot::release`]).
    pub fn held(&self) -> bool {
        self.slots.open.lock().is_ok_and(|o| o.by_id.get(&self.id).is_some_and(|p| p.in_all))
    }

    /// Takes one of the server's places for this stream, unless it holds one already (see
    /// [`StreamSlots::take`] for who gives way when all are taken).
    pub fn claim(&self, limits: &Limits) -> Result<(), AppError> {
        let mut open = self.slots.open.lock().map_err(|_| AppError::Internal("stream slots poisoned".into()))?;
        open.claim(self.id, limits)
    }

    /// Gives back the server's place (the stream has nothing to draw), keeping its token's.
    pub fn release(&self) {
        if let Ok(mut o) = self.slots.open.lock()
            && let Some(p) = o.by_id.get_mut(&self.id)
        {
            p.in_all = false;
        }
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

    #[test]
    fn a_socket_counts_against_its_token_from_admission_and_holds_a_server_place_only_once_claimed() {
        let slots = Arc::new(StreamSlots::default());
        let limits = Limits { streams_per_token: 2, max_streams: 1, ..Limits::default() };
        // two authenticated sockets that draw nothing: the token's two places, none of the server's
        let waiting = slots.admit(StreamKind::Render, "t", &limits).unwrap();
        let drawing = slots.admit(StreamKind::Render, "t", &limits).unwrap();
        assert_eq!((slots.open_for(StreamKind::Render, "t"), slots.open(StreamKind::Render)), (2, 0));
        match slots.admit(StreamKind::Render, "t", &limits) {
            Err(AppError::TooManyRequests { message, .. }) => {
                assert!(message.contains("2 render streams"), "{message}")
            }
            other => panic!("a third socket of the token: {other:?}"),
        }
        // drawing takes the server's one place; another token's socket is admitted all the same
        drawing.claim(&limits).unwrap();
        assert!(drawing.held() && !waiting.held());
        let other = slots.admit(StreamKind::Render, "u", &limits).unwrap();
        let patient = Limits { stream_give_way_after: Duration::from_secs(3600), ..limits.clone() };
        assert!(matches!(other.claim(&patient), Err(AppError::Busy { .. })), "the one place is taken");
        // nothing to draw: the server's place goes back, the token's stays
        drawing.release();
        assert_eq!((slots.open_for(StreamKind::Render, "t"), slots.open(StreamKind::Render)), (2, 0));
        other.claim(&patient).unwrap();
        assert!(slots.admit(StreamKind::Render, "t", &limits).is_err(), "released, still counted for its token");
        drop(waiting);
        let _again = slots.admit(StreamKind::Render, "t", &limits).unwrap();
    }

    #[test]
    fn a_stream_that_gives_way_keeps_its_tokens_place() {
        let slots = Arc::new(StreamSlots::default());
        let limits =
            Limits { streams_per_token: 1, max_streams: 1, stream_give_way_after: Duration::ZERO, ..Limits::default() };
        let idle = slots.take(StreamKind::Render, "a", &limits).unwrap();
        let newcomer = slots.take(StreamKind::Render, "b", &limits).unwrap();
        assert!(!idle.held() && newcomer.held());
        assert_eq!(slots.open_for(StreamKind::Render, "a"), 1, "still a's socket");
        assert!(slots.admit(StreamKind::Render, "a", &limits).is_err(), "a's one socket is still open");
        idle.claim(&limits).unwrap();
        assert!(idle.held() && !newcomer.held(), "it takes a place again from the idlest");
    }

    fn network(s: &str) -> TrustedNetwork {
        s.parse().unwrap_or_else(|e| panic!("{s}: {e}"))
    }

    fn ip(s: &str) -> IpAddr {
        s.parse().unwrap()
    }

    #[test]
    fn trusted_networks_are_read_from_cidr_and_hold_the_addresses_under_their_prefix() {
        let lab = network("192.0.2.0/24");
        assert!(lab.contains(ip("192.0.2.0")) && lab.contains(ip("192.0.2.255")));
        assert!(!lab.contains(ip("192.0.3.1")) && !lab.contains(ip("2001:db8::1")));
        assert!(lab.contains(ip("::ffff:192.0.2.9")), "an IPv4 client seen through an IPv6 socket");
        let campus = network("2001:db8:40::/44");
        assert!(campus.contains(ip("2001:db8:4f:ffff::1")) && !campus.contains(ip("2001:db8:50::1")));
        assert!(!campus.contains(ip("192.0.2.1")));
        // an address alone is itself; /0 is everyone
        assert!(network("198.51.100.7").contains(ip("198.51.100.7")));
        assert!(!network("198.51.100.7").contains(ip("198.51.100.8")));
        assert!(
            network("2001:db8::7").contains(ip("2001:db8::7")) && !network("2001:db8::7").contains(ip("2001:db8::8"))
        );
        assert!(network("0.0.0.0/0").contains(ip("203.0.113.1")) && network("::/0").contains(ip("2001:db8::1")));
        assert!(network("10.0.0.0/31").contains(ip("10.0.0.1")) && !network("10.0.0.0/31").contains(ip("10.0.0.2")));
        // a mapped IPv6 network is its IPv4 one; written back as CIDR
        assert_eq!(network("::ffff:192.0.2.0/120"), lab);
        assert_eq!(lab.to_string(), "192.0.2.0/24");
        assert_eq!(network(" 2001:db8::/32 ").to_string(), "2001:db8::/32");
    }

    #[test]
    fn what_is_not_a_network_is_refused_with_what_is_wrong() {
        let refused = |s: &str| s.parse::<TrustedNetwork>().expect_err(s);
        assert_eq!(refused("192.0.2/24"), NetworkError::NotAnAddress("192.0.2".into()));
        assert_eq!(refused("lab"), NetworkError::NotAnAddress("lab".into()));
        assert_eq!(refused("192.0.2.0/"), NetworkError::NotAPrefix("".into()));
        assert_eq!(refused("192.0.2.0/+24"), NetworkError::NotAPrefix("+24".into()));
        assert_eq!(refused("192.0.2.0/24/8"), NetworkError::NotAPrefix("24/8".into()));
        assert_eq!(refused("192.0.2.0/33"), NetworkError::PrefixTooLong { prefix: 33, most: 32 });
        assert_eq!(refused("2001:db8::/129"), NetworkError::PrefixTooLong { prefix: 129, most: 128 });
        assert_eq!(
            refused("10.0.0.0/99999999999").to_string(),
            "`99999999999` is not a prefix length (the bits after the `/`)"
        );
        let host = refused("192.0.2.7/24");
        assert_eq!(host, NetworkError::HostBitsSet { network: network("192.0.2.0/24") });
        assert_eq!(host.to_string(), "the address has bits set beyond its prefix; the network is 192.0.2.0/24");
        assert!(refused("2001:db8::1/64").to_string().ends_with("2001:db8::/64"));
        assert!(refused("lab").to_string().contains("ADDRESS/BITS"));
    }

    #[test]
    fn a_trusted_network_and_a_trusted_proxy_are_not_held_to_the_per_address_cap() {
        let counts = Arc::new(ConnectionsPerAddress::default());
        let limits = Limits {
            max_connections_per_address: 2,
            trusted_networks: vec![network("10.1.0.0/16"), network("2001:db8:1::/48")],
            ..Limits::default()
        };
        let held: Vec<AddressSlot> = (0..2).map(|_| counts.admit(ip("192.0.2.1"), &limits).unwrap()).collect();
        assert!(counts.admit(ip("192.0.2.1"), &limits).is_none(), "an address outside them is capped");
        assert!((0..50).all(|_| counts.admit(ip("10.1.200.3"), &limits).map(std::mem::forget).is_some()));
        assert!((0..50).all(|_| counts.admit(ip("2001:db8:1:2::9"), &limits).map(std::mem::forget).is_some()));
        let _untrusted: Vec<AddressSlot> = (0..2).map(|_| counts.admit(ip("10.2.0.1"), &limits).unwrap()).collect();
        assert!(counts.admit(ip("10.2.0.1"), &limits).is_none(), "10.2/16 is not trusted");
        assert_eq!(limits.connections_per_address_for(ip("10.1.0.1")), 0);
        assert_eq!(limits.connections_per_address_for(ip("::ffff:10.1.0.1")), 0);
        assert_eq!(limits.connections_per_address_for(ip("10.2.0.1")), 2);
        let proxied = Limits { trust_forwarded_for: true, ..limits };
        assert_eq!(proxied.connections_per_address_for(ip("192.0.2.1")), 0, "the proxy's own connections");
        drop(held);
    }

    #[test]
    fn the_default_cap_lets_in_a_lab_of_thirty_computers_behind_one_address() {
        let counts = Arc::new(ConnectionsPerAddress::default());
        let limits = Limits::default();
        // each a browser: six page connections, an event stream, a render socket
        let lab: Vec<AddressSlot> = (0..30 * 8).map(|_| counts.admit(ip("198.51.100.1"), &limits).unwrap()).collect();
        assert_eq!(lab.len(), 240);
        assert!(limits.max_connections_per_address * 16 <= limits.max_connections, "one address, a sixteenth at most");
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
