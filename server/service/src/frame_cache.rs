//! Frames drawn once: a cache of encoded frames shared by every viewer, so that the picture of a
//! view the server already drew (the same query's front camera for every participant of a
//! uniform round, a participant toggling back to state 1) is sent again without the render
//! thread.
//!
//! A frame is keyed by everything that decides its pixels ([`FrameKey`]): what is shown (the
//! state's values and the objects hidden, or the study, round, model and context of a feature's
//! point cloud), the camera, the size and the format. The renderer's own options (smoothing,
//! backend) are the process's and the same for every frame it caches. The cache is bounded in
//! bytes and evicts the least recently used frame first.

use crate::rendering::ImageFormat;
use attune_render::Camera;
use bytes::Bytes;
use sha2::{Digest, Sha256};
use std::collections::{BTreeMap, HashMap};

/// What a frame shows, as a digest of every value that decides it (see [`FrameContent::state`]
/// and [`FrameContent::feature`]); with the camera, size and format it makes a [`FrameKey`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct FrameContent([u8; 32]);

/// One drawn picture's identity: equal keys, equal pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct FrameKey([u8; 32]);

/// A digest over labelled, length-prefixed parts, so that no two different sequences of parts
/// run together into the same bytes.
struct Parts(Sha256);

impl Parts {
    fn new(kind: &str) -> Parts {
        let mut p = Parts(Sha256::new());
        p.part(kind.as_bytes());
        p
    }

    fn part(&mut self, bytes: &[u8]) -> &mut Parts {
        self.0.update((bytes.len() as u64).to_le_bytes());
        self.0.update(bytes);
        self
    }

    fn floats(&mut self, values: &[f32]) -> &mut Parts {
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_bits().to_le_bytes()).collect();
        self.part(&bytes)
    }

    fn finish(self) -> [u8; 32] {
        self.0.finalize().into()
    }
}

impl FrameContent {
    /// A query state: the environment, every state value and joint angle (bit for bit: the arm
    /// is drawn from the joints) and the hidden objects.
    pub fn state(
        env: attune_sim::Environment,
        state: &attune_sim::SampledState,
        hidden: &[impl std::fmt::Debug],
    ) -> FrameContent {
        let mut p = Parts::new("state");
        let joints: Vec<u8> = state.joints.0.iter().flat_map(|v| v.to_bits().to_le_bytes()).collect();
        p.part(env.name().as_bytes())
            .floats(&state.state.to_array())
            .part(&joints)
            .part(format!("{hidden:?}").as_bytes());
        FrameContent(p.finish())
    }

    /// A feature's point cloud: the study and round (their reference poses, context and legend),
    /// the model's stored JSON (`None`: the base feature) and the context value shown.
    pub fn feature(study: &str, round: &str, model: Option<&str>, context: f64) -> FrameContent {
        let mut p = Parts::new("feature");
        p.part(study.as_bytes()).part(round.as_bytes());
        match model {
            Some(json) => p.part(b"model").part(json.as_bytes()),
            None => p.part(b"base"),
        };
        p.part(&context.to_bits().to_le_bytes());
        FrameContent(p.finish())
    }

    /// This content seen from `camera` at `size` in `format`.
    pub fn view(self, camera: &Camera, size: (u32, u32), format: ImageFormat) -> FrameKey {
        let mut p = Parts::new("view");
        p.part(&self.0)
            .floats(&camera.target)
            .floats(&[camera.yaw, camera.pitch, camera.distance, camera.fov_y])
            .part(&size.0.to_le_bytes())
            .part(&size.1.to_le_bytes())
            .part(match format {
                ImageFormat::Jpeg => b"jpeg",
                ImageFormat::Png => b"png",
            });
        FrameKey(p.finish())
    }
}

/// What the cache holds and has done since the server started.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct FrameCacheStats {
    /// Frames held.
    pub frames: u64,
    /// Their bytes.
    pub bytes: u64,
    /// The bound on them.
    pub capacity_bytes: u64,
    /// Views answered from the cache.
    pub hits: u64,
    /// Views the render thread drew.
    pub misses: u64,
    /// Frames evicted to stay within the bound.
    pub evictions: u64,
    /// Frames drawn ahead of anyone asking (the other state at the camera in use, the next
    /// query's front views) and held.
    pub held_ahead: u64,
    /// Of those, frames a viewer then asked for (a hit on a frame drawn ahead, counted once).
    pub ahead_used: u64,
}

#[derive(Default)]
struct Held {
    /// Each frame, when it was last used, and whether it was drawn ahead and not yet asked for.
    frames: HashMap<FrameKey, (Bytes, u64, bool)>,
    /// Frames by last use, oldest first.
    by_use: BTreeMap<u64, FrameKey>,
    clock: u64,
    stats: FrameCacheStats,
}

/// Encoded frames by [`FrameKey`], at most `capacity_bytes` of them, least recently used out
/// first. Shared by every stream; the lock is held for map operations only.
pub struct FrameCache {
    held: std::sync::Mutex<Held>,
}

impl FrameCache {
    /// A cache of at most `capacity_bytes` (0: caches nothing).
    pub fn new(capacity_bytes: u64) -> FrameCache {
        let held = Held { stats: FrameCacheStats { capacity_bytes, ..Default::default() }, ..Default::default() };
        FrameCache { held: std::sync::Mutex::new(held) }
    }

    /// The frame for `key`, if held (counted as a hit, and now the most recently used), else
    /// `None` (counted as a miss).
    pub fn get(&self, key: &FrameKey) -> Option<Bytes> {
        let mut h = self.held.lock().unwrap_or_else(|p| p.into_inner());
        h.clock += 1;
        let now = h.clock;
        let Some((bytes, used, ahead)) = h.frames.get_mut(key) else {
            h.stats.misses += 1;
            return None;
        };
        let (bytes, before, first_use_ahead) =
            (bytes.clone(), std::mem::replace(used, now), std::mem::replace(ahead, false));
        h.by_use.remove(&before);
        h.by_use.insert(now, *key);
        h.stats.hits += 1;
        h.stats.ahead_used += u64::from(first_use_ahead);
        Some(bytes)
    }

    /// Whether `key`'s frame is held; neither a hit nor a miss, and its place in the order of
    /// use is kept (asked by the render thread before it draws a frame ahead).
    pub fn contains(&self, key: &FrameKey) -> bool {
        self.held.lock().unwrap_or_else(|p| p.into_inner()).frames.contains_key(key)
    }

    /// Holds a frame drawn ahead of anyone asking for it, as [`FrameCache::insert`] does,
    /// counted apart so that the console can say how many were then used.
    pub fn insert_ahead(&self, key: FrameKey, bytes: Bytes) {
        self.put(key, bytes, true);
    }

    /// Holds `bytes` as the frame for `key`, evicting the least recently used frames until it
    /// fits; a frame larger than the whole bound is not held.
    pub fn insert(&self, key: FrameKey, bytes: Bytes) {
        self.put(key, bytes, false);
    }

    /// Holds the frame unless it is larger than the whole bound.
    fn put(&self, key: FrameKey, bytes: Bytes, ahead: bool) {
        let mut h = self.held.lock().unwrap_or_else(|p| p.into_inner());
        let size = bytes.len() as u64;
        if size > h.stats.capacity_bytes {
            return;
        }
        if let Some((old, used, _)) = h.frames.remove(&key) {
            h.by_use.remove(&used);
            h.stats.bytes -= old.len() as u64;
        }
        while h.stats.bytes + size > h.stats.capacity_bytes {
            let Some((_, oldest)) = h.by_use.pop_first() else { break };
            if let Some((old, _, _)) = h.frames.remove(&oldest) {
                h.stats.bytes -= old.len() as u64;
                h.stats.evictions += 1;
            }
        }
        h.clock += 1;
        let now = h.clock;
        h.frames.insert(key, (bytes, now, ahead));
        h.by_use.insert(now, key);
        h.stats.bytes += size;
        h.stats.held_ahead += u64::from(ahead);
    }

    /// Writes what it holds and has done to the log, saying `when`.
    pub fn log(&self, when: &str) {
        let s = self.stats();
        let lookups = (s.hits + s.misses).max(1);
        tracing::info!(
            frames = s.frames,
            bytes = s.bytes,
            capacity_bytes = s.capacity_bytes,
            hits = s.hits,
            misses = s.misses,
            hit_rate = s.hits as f64 / lookups as f64,
            evictions = s.evictions,
            held_ahead = s.held_ahead,
            ahead_used = s.ahead_used,
            "frame cache {when}"
        );
    }

    /// What it holds and has done.
    pub fn stats(&self) -> FrameCacheStats {
        let h = self.held.lock().unwrap_or_else(|p| p.into_inner());
        FrameCacheStats { frames: h.frames.len() as u64, ..h.stats }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use attune_render::CameraPreset;
    use attune_sim::{Environment, SampledState, State};

    fn state(x: f32) -> SampledState {
        let mut a = [0.25f32; attune_sim::STATE_DIM];
        a[0] = x;
        SampledState {
            state: State::from_array(&a),
            joints: attune_sim::JointAngles([1.0; attune_sim::JOINTS]),
            ik_residual_m: 0.0,
            targets_drawn: 1,
            ik_starts: 1,
        }
    }

    #[test]
    fn two_views_that_differ_in_anything_visible_never_share_a_frame() {
        let front = CameraPreset::Front.camera();
        let none: [&str; 0] = [];
        let base =
            FrameContent::state(Environment::Cup, &state(0.5), &none).view(&front, (960, 540), ImageFormat::Jpeg);
        // equal views, equal keys
        assert_eq!(
            base,
            FrameContent::state(Environment::Cup, &state(0.5), &none).view(&front, (960, 540), ImageFormat::Jpeg)
        );
        let moved = Camera { yaw: front.yaw + 0.001, ..front };
        let mut bent = state(0.5);
        bent.joints.0[3] += 1e-9;
        let bent = FrameContent::state(Environment::Cup, &bent, &none).view(&front, (960, 540), ImageFormat::Jpeg);
        assert_ne!(base, bent, "a joint angle");
        let others = [
            FrameContent::state(Environment::Cup, &state(0.5 + f32::EPSILON), &none).view(
                &front,
                (960, 540),
                ImageFormat::Jpeg,
            ),
            FrameContent::state(Environment::Block, &state(0.5), &none).view(&front, (960, 540), ImageFormat::Jpeg),
            FrameContent::state(Environment::Cup, &state(0.5), &["laptop"]).view(&front, (960, 540), ImageFormat::Jpeg),
            FrameContent::state(Environment::Cup, &state(0.5), &none).view(&moved, (960, 540), ImageFormat::Jpeg),
            FrameContent::state(Environment::Cup, &state(0.5), &none).view(
                &Camera { fov_y: 40.0, ..front },
                (960, 540),
                ImageFormat::Jpeg,
            ),
            FrameContent::state(Environment::Cup, &state(0.5), &none).view(&front, (960, 541), ImageFormat::Jpeg),
            FrameContent::state(Environment::Cup, &state(0.5), &none).view(&front, (960, 540), ImageFormat::Png),
        ];
        for (k, other) in others.iter().enumerate() {
            assert_ne!(&base, other, "difference {k}");
        }
        // features: another model, context, round, study, or the base feature
        let f = |study: &str, round: &str, model: Option<&str>, c: f64| {
            FrameContent::feature(study, round, model, c).view(&front, (960, 540), ImageFormat::Jpeg)
        };
        let a = f("demo", "stove", Some("{\"w\":1}"), 0.5);
        assert_eq!(a, f("demo", "stove", Some("{\"w\":1}"), 0.5));
        for other in [
            f("demo", "stove", Some("{\"w\":2}"), 0.5),
            f("demo", "stove", None, 0.5),
            f("demo", "stove", Some("{\"w\":1}"), 0.75),
            f("demo", "human", Some("{\"w\":1}"), 0.5),
            f("hri26", "stove", Some("{\"w\":1}"), 0.5),
        ] {
            assert_ne!(a, other);
        }
        // parts do not run together: ("ab", "c") is not ("a", "bc")
        assert_ne!(f("ab", "c", None, 0.5), f("a", "bc", None, 0.5));
    }

    #[test]
    fn the_cache_evicts_the_least_recently_used_within_its_bound() {
        let key = |k: u32| {
            FrameContent::feature("s", "r", None, f64::from(k)).view(
                &CameraPreset::Front.camera(),
                (8, 8),
                ImageFormat::Jpeg,
            )
        };
        let frame = |n: usize| Bytes::from(vec![7u8; n]);
        let cache = FrameCache::new(100);
        cache.insert(key(1), frame(40));
        cache.insert(key(2), frame(40));
        assert_eq!(cache.get(&key(1)).map(|b| b.len()), Some(40), "1 is now the most recent");
        cache.insert(key(3), frame(40));
        // 120 bytes > 100: the least recently used (2) goes, not 1
        assert!(cache.get(&key(2)).is_none());
        assert!(cache.get(&key(1)).is_some() && cache.get(&key(3)).is_some());
        let s = cache.stats();
        assert_eq!((s.frames, s.bytes, s.evictions), (2, 80, 1));
        assert_eq!((s.hits, s.misses), (3, 1));
        // a frame beyond the whole bound is not held, and evicts nothing
        cache.insert(key(4), frame(101));
        assert!(cache.get(&key(4)).is_none());
        assert_eq!(cache.stats().frames, 2);
        // the same key again replaces its frame, counted once
        cache.insert(key(1), frame(10));
        assert_eq!(cache.stats().bytes, 50);
        // many frames: never above the bound
        for k in 10..200 {
            cache.insert(key(k), frame(7 + (k as usize % 13)));
            assert!(cache.stats().bytes <= 100);
        }
        assert!(cache.get(&key(199)).is_some(), "the newest is held");
        // a frame drawn ahead: held like any other, counted once when it is first asked for;
        // asking whether it is held is neither a hit nor a miss
        let (hits, misses) = (cache.stats().hits, cache.stats().misses);
        cache.insert_ahead(key(500), frame(5));
        assert!(cache.contains(&key(500)) && !cache.contains(&key(501)));
        assert_eq!((cache.stats().hits, cache.stats().misses), (hits, misses));
        assert!(cache.get(&key(500)).is_some() && cache.get(&key(500)).is_some());
        let s = cache.stats();
        assert_eq!((s.held_ahead, s.ahead_used), (1, 1));
        // a zero bound caches nothing
        let off = FrameCache::new(0);
        off.insert(key(1), frame(1));
        assert!(off.get(&key(1)).is_none());
    }
}
