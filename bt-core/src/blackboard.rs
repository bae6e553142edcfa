//! Blackboards: typed entries, one blackboard per tree instance, linked by SubTree remapping.

use rustc_hash::FxHashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

use crate::value::{PortType, Value, json_double, json_string};

/// Index of a blackboard in its [`Blackboards`] arena.
pub type BbId = usize;

/// One entry.
#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    /// The value; `None` for an entry that exists but was never written.
    pub value: Option<Value>,
    /// Declared type; [`PortType::Any`] while not fixed.
    pub ty: PortType,
    /// Incremented on every write (for `WasEntryUpdated` and friends).
    pub sequence: u64,
}

#[derive(Debug, Clone, Default)]
struct Board {
    name: String,
    // FxHash: keys are short and hashed on every port read; SipHash's DoS resistance buys
    // nothing for keys that come from the tree's own XML.
    /// Key → index in [`Blackboards::slots`].
    entries: FxHashMap<String, u32>,
    parent: Option<BbId>,
    remap: FxHashMap<String, String>,
    autoremap: bool,
}

/// All blackboards of a tree. Index 0 is the root blackboard.
#[derive(Debug, Clone)]
pub struct Blackboards {
    boards: Vec<Board>,
    /// Every board's entries. A slot keeps its index for as long as its entry lives, so a
    /// port can remember where its entry is ([`EntryCache`]).
    slots: Vec<Entry>,
    /// Slots of removed entries, for the next new one.
    free: Vec<u32>,
    /// Changes whenever an entry is created or removed, or a remapping or board is added:
    /// whenever a key could resolve to another slot than before.
    epoch: u64,
    max_string_bytes: usize,
}

/// Where a port's entry was found, and when ([`Blackboards::get_cached`]): a tick that reads
/// a port whose entry has not moved skips the hashing and the search through the boards.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct EntryCache {
    /// [`Blackboards::epoch`] of the lookup; 0, which no lookup has, when there was none.
    epoch: u64,
    /// The slot, or `u32::MAX` for an entry that did not exist.
    slot: u32,
}

/// The default limit on a string that a script builds or an entry holds: 1 MiB. BT.CPP has
/// none, so `s := s .. s` in a loop of 40 asks for a terabyte and aborts the process; here it
/// is an error of the node that tried.
pub const MAX_STRING_BYTES: usize = 1 << 20;

impl Default for Blackboards {
    fn default() -> Self {
        Self {
            boards: Vec::new(),
            slots: Vec::new(),
            free: Vec::new(),
            epoch: 1,
            max_string_bytes: MAX_STRING_BYTES,
        }
    }
}

/// Where a key lives once scoping (`@`, remapping, `_autoremap`) is applied.
type Location = (BbId, String);

/// Where an existing entry lives, without copying its name.
enum Located<'m> {
    /// Under the caller's key, less its first `skip` bytes (a leading `@`).
    Caller { bb: BbId, skip: usize },
    /// Under a name that a remapping gave it.
    Renamed { bb: BbId, key: &'m str },
}

impl Blackboards {
    /// Adds a blackboard. `parent` is the blackboard of the enclosing tree instance.
    pub fn add(&mut self, name: &str, parent: Option<BbId>, autoremap: bool) -> BbId {
        self.epoch += 1;
        self.boards.push(Board {
            name: name.to_owned(),
            parent,
            autoremap,
            ..Board::default()
        });
        self.boards.len() - 1
    }

    /// The name of blackboard `bb`: the tree ID for the main tree, the instance path for a
    /// SubTree instance.
    pub fn name(&self, bb: BbId) -> &str {
        self.boards.get(bb).map_or("", |b| b.name.as_str())
    }

    /// Number of blackboards.
    pub fn len(&self) -> usize {
        self.boards.len()
    }

    /// Whether there is none.
    pub fn is_empty(&self) -> bool {
        self.boards.is_empty()
    }

    /// Maps `internal` in `bb` to `external` in its parent.
    pub fn add_remap(&mut self, bb: BbId, internal: &str, external: &str) {
        self.epoch += 1;
        self.boards[bb]
            .remap
            .insert(internal.to_owned(), external.to_owned());
    }

    fn root_of(&self, mut bb: BbId) -> BbId {
        while let Some(p) = self.boards[bb].parent {
            bb = p;
        }
        bb
    }

    /// Where an existing entry `key` seen from `bb` lives.
    pub fn find(&self, bb: BbId, key: &str) -> Option<Location> {
        Some(match self.locate(bb, key)? {
            Located::Caller { bb, skip } => (bb, key[skip..].to_owned()),
            Located::Renamed { bb, key } => (bb, key.to_owned()),
        })
    }

    /// Where `key` seen from `bb` would be created.
    pub fn target(&self, bb: BbId, key: &str) -> Location {
        if let Some(k) = key.strip_prefix('@') {
            return (self.root_of(bb), k.to_owned());
        }
        let b = &self.boards[bb];
        if b.entries.contains_key(key) {
            return (bb, key.to_owned());
        }
        if let Some(parent) = b.parent {
            if let Some(ext) = b.remap.get(key) {
                return self.target(parent, ext);
            }
            if b.autoremap && !key.starts_with('_') {
                return self.target(parent, key);
            }
        }
        (bb, key.to_owned())
    }

    /// Which blackboard holds the existing entry `key` seen from `bb`, and under which key:
    /// the caller's own (less a leading `@`), or a name a remapping gave it.
    fn locate<'m>(&'m self, bb: BbId, key: &str) -> Option<Located<'m>> {
        let (mut bb, mut name): (BbId, Option<&'m str>) = (bb, None);
        loop {
            let k = name.unwrap_or(key);
            if let Some(rest) = k.strip_prefix('@') {
                let root = self.root_of(bb);
                return self.boards[root]
                    .entries
                    .contains_key(rest)
                    .then_some(match name {
                        None => Located::Caller { bb: root, skip: 1 },
                        Some(n) => Located::Renamed {
                            bb: root,
                            key: &n[1..],
                        },
                    });
            }
            let b = &self.boards[bb];
            if b.entries.contains_key(k) {
                return Some(match name {
                    None => Located::Caller { bb, skip: 0 },
                    Some(n) => Located::Renamed { bb, key: n },
                });
            }
            let parent = b.parent?;
            if let Some(ext) = b.remap.get(k) {
                name = Some(ext.as_str());
            } else if !b.autoremap || k.starts_with('_') {
                return None;
            }
            bb = parent;
        }
    }

    /// The entry `key` seen from `bb`.
    #[inline]
    pub fn get(&self, bb: BbId, key: &str) -> Option<&Entry> {
        self.slot(bb, key).map(|i| &self.slots[i as usize])
    }

    /// The entry `key` seen from `bb`, by way of `cache`: where the same key (from the same
    /// `bb`; the caller keeps one cache per key) was found before, if no entry was created or
    /// removed since. `key` is asked for only when the cache cannot answer.
    #[inline]
    pub(crate) fn get_cached<'k>(
        &self,
        bb: BbId,
        key: impl FnOnce() -> &'k str,
        cache: &std::cell::Cell<EntryCache>,
    ) -> Option<&Entry> {
        let c = cache.get();
        let slot = if c.epoch == self.epoch {
            c.slot
        } else {
            let slot = self.slot(bb, key()).unwrap_or(u32::MAX);
            cache.set(EntryCache {
                epoch: self.epoch,
                slot,
            });
            slot
        };
        self.slots.get(slot as usize)
    }

    /// The slot of the entry `key` seen from `bb`.
    fn slot(&self, bb: BbId, key: &str) -> Option<u32> {
        // One map search per blackboard on the way, in a loop rather than by recursion so that
        // it inlines: this runs on every port read.
        if let Some(k) = key.strip_prefix('@') {
            return self.boards[self.root_of(bb)].entries.get(k).copied();
        }
        let (mut bb, mut key) = (bb, key);
        loop {
            let b = &self.boards[bb];
            if let Some(&e) = b.entries.get(key) {
                return Some(e);
            }
            let parent = b.parent?;
            if let Some(ext) = b.remap.get(key) {
                if let Some(k) = ext.strip_prefix('@') {
                    return self.boards[self.root_of(parent)].entries.get(k).copied();
                }
                key = ext;
            } else if !b.autoremap || key.starts_with('_') {
                return None;
            }
            bb = parent;
        }
    }

    /// Adds entry `e` under `key` to board `b` (which has no such key).
    fn insert(&mut self, b: BbId, key: String, e: Entry) -> &mut Entry {
        self.epoch += 1;
        let slot = match self.free.pop() {
            Some(i) => {
                self.slots[i as usize] = e;
                i
            }
            None => {
                // Entries come from the tree's XML and scripts, bounded by the tree's size.
                self.slots.push(e);
                (self.slots.len() - 1) as u32
            }
        };
        self.boards[b].entries.insert(key, slot);
        &mut self.slots[slot as usize]
    }

    /// The value of `key` seen from `bb`, converted to `T` (`None` if the entry is missing or
    /// empty, `Err` if it does not convert).
    ///
    /// ```
    /// let mut bbs = bt_core::Blackboards::default();
    /// let bb = bbs.add("Main", None, false);
    /// bbs.set(bb, "goal", bt_core::Value::Str("0.5;0.1;0.3".into())).unwrap();
    /// assert_eq!(bbs.get_as::<Vec<f64>>(bb, "goal"), Ok(Some(vec![0.5, 0.1, 0.3])));
    /// ```
    pub fn get_as<T: crate::api::FromValue>(
        &self,
        bb: BbId,
        key: &str,
    ) -> Result<Option<T>, String> {
        match self.get(bb, key).and_then(|e| e.value.as_ref()) {
            None => Ok(None),
            Some(v) => T::from_value(v).map(Some),
        }
    }

    /// The entry `key` seen from `bb`, mutably.
    pub fn get_mut(&mut self, bb: BbId, key: &str) -> Option<&mut Entry> {
        match self.locate(bb, key)? {
            // The common case (a script assigning a variable) looks the caller's key up as it
            // is; only a key a remapping renamed is copied, to end the borrow of `self`.
            Located::Caller { bb, skip } => {
                let i = *self.boards[bb].entries.get(&key[skip..])?;
                self.slots.get_mut(i as usize)
            }
            Located::Renamed { bb, key } => {
                let i = *self.boards[bb].entries.get(key)?;
                self.slots.get_mut(i as usize)
            }
        }
    }

    /// Creates `key` (with type `ty`) if it does not exist. An existing untyped entry takes
    /// the type `ty` if that is more specific.
    pub fn create(&mut self, bb: BbId, key: &str, ty: PortType) -> Result<(), String> {
        // Entries are untyped under either of BehaviorTree.CPP's names for "any".
        let ty = if ty == PortType::AnyValue {
            PortType::Any
        } else {
            ty
        };
        let (b, k) = self.target(bb, key);
        let e = match self.boards[b].entries.get(&k) {
            Some(&i) => &mut self.slots[i as usize],
            None => self.insert(
                b,
                k,
                Entry {
                    value: None,
                    ty,
                    sequence: 0,
                },
            ),
        };
        if e.ty == PortType::Any && e.value.is_none() {
            e.ty = ty;
        }
        Ok(())
    }

    /// [`create`](Self::create) for a port remapped to `key` while the tree is made, with
    /// BehaviorTree.CPP 4.10's check: an entry a port created with one type may not be used
    /// by a port of another (both typed; a `string` entry may, as strings convert to any
    /// type).
    pub fn create_for_port(&mut self, bb: BbId, key: &str, ty: PortType) -> Result<(), String> {
        let typed = |t: PortType| !matches!(t, PortType::Any | PortType::AnyValue);
        if let Some(e) = self.get(bb, key)
            && typed(e.ty)
            && typed(ty)
            && e.ty != ty
            && e.ty != PortType::String
        {
            return Err(format!(
                "The creation of the tree failed because the port [{key}] was initially created with type [{}] and, later type [{}] was used somewhere else.",
                e.ty.name(),
                ty.name()
            ));
        }
        self.create(bb, key, ty)
    }

    /// The longest string a script may build or an entry may hold, bytes
    /// ([`MAX_STRING_BYTES`] unless set).
    pub fn max_string_bytes(&self) -> usize {
        self.max_string_bytes
    }

    /// Sets [`max_string_bytes`](Self::max_string_bytes), for trees that really carry large
    /// strings.
    ///
    /// ```
    /// use bt_core::{Blackboards, Value};
    /// let mut bbs = Blackboards::default();
    /// let root = bbs.add("root", None, false);
    /// bbs.set_max_string_bytes(8);
    /// assert!(bbs.set(root, "short", Value::Str("12345678".into())).is_ok());
    /// let e = bbs.set(root, "long", Value::Str("123456789".into())).unwrap_err();
    /// assert!(e.contains("9 bytes") && e.contains("limit of 8"), "{e}");
    /// ```
    pub fn set_max_string_bytes(&mut self, n: usize) {
        self.max_string_bytes = n;
    }

    /// An error unless a string of `len` bytes is within the limit.
    pub fn check_string_len(&self, len: usize) -> Result<(), String> {
        if len > self.max_string_bytes {
            return Err(format!(
                "a string of {len} bytes is over the limit of {} (Blackboards::set_max_string_bytes)",
                self.max_string_bytes
            ));
        }
        Ok(())
    }

    /// Writes `value` under BehaviorTree.CPP's typed-entry rules: a new key gets the value's
    /// type; an entry whose type is not fixed takes the value and its type; a fixed entry gets
    /// the value converted to its type. A string longer than
    /// [`max_string_bytes`](Self::max_string_bytes) is an error, and nothing is written.
    pub fn set(&mut self, bb: BbId, key: &str, value: Value) -> Result<(), String> {
        if let Value::Str(s) = &value {
            self.check_string_len(s.len())
                .map_err(|m| format!("cannot write to entry [{key}]: {m}"))?;
        }
        let (b, k) = self.target(bb, key);
        let natural = natural_type(&value);
        match self.boards[b].entries.get(&k).copied() {
            None => {
                self.insert(
                    b,
                    k,
                    Entry {
                        value: Some(value),
                        ty: natural,
                        sequence: 1,
                    },
                );
            }
            Some(i) => {
                let e = &mut self.slots[i as usize];
                if e.ty == PortType::Any {
                    e.ty = natural;
                    e.value = Some(value);
                } else {
                    let v = value.convert_to(e.ty).map_err(|m| {
                        format!("cannot write to entry [{key}] of type {}: {m}", e.ty.name())
                    })?;
                    e.value = Some(v);
                }
                e.sequence += 1;
            }
        }
        Ok(())
    }

    /// Removes `bb`'s own entry `key`, as BehaviorTree.CPP 4.10's `Blackboard::unset` does:
    /// a key remapped to (or autoremapped from) a parent's entry is not this blackboard's,
    /// and the parent's entry stays.
    pub fn unset(&mut self, bb: BbId, key: &str) {
        if let Some(i) = self.boards[bb].entries.remove(key) {
            self.epoch += 1;
            // The slot's value goes now, not when the slot is reused.
            self.slots[i as usize] = Entry {
                value: None,
                ty: PortType::Any,
                sequence: 0,
            };
            self.free.push(i);
        }
    }

    /// Writes `value` into `bb`'s own entry `key`, past any remapping: a SubTree's literal
    /// port value, which BehaviorTree.CPP 4.10 stores in the subtree's blackboard even with
    /// `_autoremap`.
    pub fn set_own(&mut self, bb: BbId, key: &str, value: Value) -> Result<(), String> {
        if let Value::Str(s) = &value {
            self.check_string_len(s.len())
                .map_err(|m| format!("cannot write to entry [{key}]: {m}"))?;
        }
        let ty = natural_type(&value);
        let e = match self.boards[bb].entries.get(key) {
            Some(&i) => &mut self.slots[i as usize],
            None => self.insert(
                bb,
                key.to_owned(),
                Entry {
                    value: None,
                    ty,
                    sequence: 0,
                },
            ),
        };
        e.value = Some(value);
        e.ty = ty;
        e.sequence += 1;
        Ok(())
    }

    /// Whether the blackboard named `name` has a parent (a subtree instance's), `None` if
    /// there is no such blackboard.
    pub fn board_has_parent(&self, name: &str) -> Option<bool> {
        self.boards
            .iter()
            .find(|b| b.name == name)
            .map(|b| b.parent.is_some())
    }

    /// The entries of the blackboard named `name` (a subtree's instance name, the root tree's
    /// ID), sorted by key; `None` if there is no such blackboard.
    pub fn board_entries(&self, name: &str) -> Option<Vec<(String, Option<Value>)>> {
        let b = self.boards.iter().find(|b| b.name == name)?;
        let mut out: Vec<(String, Option<Value>)> = b
            .entries
            .iter()
            .map(|(k, &i)| (k.clone(), self.slots[i as usize].value.clone()))
            .collect();
        out.sort_by(|x, y| x.0.cmp(&y.0));
        Some(out)
    }

    /// `{"name":{entries...},...}` sorted by blackboard name, as `bt-trace --dump-bb` prints.
    pub fn dump_json(&self) -> String {
        let mut boards: Vec<&Board> = self.boards.iter().collect();
        boards.sort_by(|a, b| a.name.as_bytes().cmp(b.name.as_bytes()));
        let mut out = String::from("{");
        for (i, b) in boards.iter().enumerate() {
            if i > 0 {
                out.push(',');
            }
            json_string(&mut out, &b.name);
            out.push(':');
            if b.entries.is_empty() {
                out.push_str("null");
                continue;
            }
            out.push('{');
            let mut sorted: Vec<(&String, &Entry)> = b
                .entries
                .iter()
                .map(|(k, &i)| (k, &self.slots[i as usize]))
                .collect();
            sorted.sort_by(|x, y| x.0.cmp(y.0));
            for (j, (k, e)) in sorted.into_iter().enumerate() {
                if j > 0 {
                    out.push(',');
                }
                json_string(&mut out, k);
                out.push(':');
                match &e.value {
                    None => out.push_str("null"),
                    Some(Value::Int(v)) => out.push_str(&v.to_string()),
                    Some(Value::Double(d)) => json_double(&mut out, *d),
                    Some(Value::Str(s)) => json_string(&mut out, s),
                }
            }
            out.push('}');
        }
        out.push('}');
        out
    }
}

/// The type a value gets when it creates an entry.
pub fn natural_type(v: &Value) -> PortType {
    match v {
        Value::Int(_) => PortType::Int64,
        Value::Double(_) => PortType::Double,
        Value::Str(_) => PortType::String,
    }
}

/// The blackboards of a tree, shareable with other threads.
///
/// The tree takes the lock for one entry access at a time (a port read, a script), never for a
/// whole tick, so a reader on another thread waits at most that long.
///
/// ```
/// use bt_core::{Factory, TickMode, Value};
/// let mut f = Factory::new();
/// f.load_text(r#"<root BTCPP_format="4"><BehaviorTree ID="M">
///   <Script code="x := 7"/></BehaviorTree></root>"#).unwrap();
/// let mut tree = f.create_tree(None).unwrap();
/// let bb = tree.shared_blackboards();
/// let reader = std::thread::spawn(move || loop {
///     if let Some(v) = bb.lock().get(0, "x").and_then(|e| e.value.clone()) {
///         break v;
///     }
///     std::thread::yield_now();
/// });
/// tree.tick(TickMode::ExactlyOnce).unwrap();
/// assert_eq!(reader.join().unwrap(), Value::Int(7));
/// ```
///
/// Reading through [`SharedBlackboards::read`] leaves the tree's remembered port values valid;
/// a [`lock`](SharedBlackboards::lock), which may write, makes the tree read its ports afresh.
#[derive(Debug, Clone)]
pub struct SharedBlackboards(Arc<Shared>);

impl Default for SharedBlackboards {
    fn default() -> Self {
        Self::new(Blackboards::default())
    }
}

#[derive(Debug)]
struct Shared {
    /// Counts the locks that could have written ([`SharedBlackboards::lock`]): while it has
    /// not changed, a value read before is still the value. Changed only under the lock.
    writes: AtomicU64,
    bbs: Mutex<Blackboards>,
}

/// A locked view of the blackboards.
pub type BlackboardGuard<'a> = MutexGuard<'a, Blackboards>;

/// A locked view of the blackboards, for reading only ([`SharedBlackboards::read`]).
#[derive(Debug)]
pub struct ReadGuard<'a>(MutexGuard<'a, Blackboards>);

impl std::ops::Deref for ReadGuard<'_> {
    type Target = Blackboards;
    fn deref(&self) -> &Blackboards {
        &self.0
    }
}

impl SharedBlackboards {
    /// Shares `bbs`.
    pub fn new(bbs: Blackboards) -> Self {
        Self(Arc::new(Shared {
            // 0 is no count: a port that never read has remembered nothing.
            writes: AtomicU64::new(1),
            bbs: Mutex::new(bbs),
        }))
    }

    /// Locks the blackboards, to read or write. A panic in another holder does not make them
    /// unusable.
    pub fn lock(&self) -> BlackboardGuard<'_> {
        let g = self.0.bbs.lock().unwrap_or_else(PoisonError::into_inner);
        // Under the lock, so no other writer: a load and a store, not a read-modify-write.
        let w = self.0.writes.load(Ordering::Relaxed);
        self.0
            .writes
            .store(w.wrapping_add(1).max(1), Ordering::Release);
        g
    }

    /// Locks the blackboards to read them. The tree's ports keep what they remembered.
    pub fn read(&self) -> ReadGuard<'_> {
        ReadGuard(self.0.bbs.lock().unwrap_or_else(PoisonError::into_inner))
    }

    /// How many locks that could write there have been: the same count, the same values.
    #[inline]
    pub(crate) fn writes(&self) -> u64 {
        self.0.writes.load(Ordering::Acquire)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)] // a failed unwrap is a failed test
    use super::*;

    /// A port that never read remembers the count 0, which no handle ever shows; a read lock
    /// leaves the count as it is, a lock that may write changes it.
    #[test]
    fn the_write_count_starts_above_zero_and_moves_only_for_write_locks() {
        for s in [
            SharedBlackboards::default(),
            SharedBlackboards::new(Blackboards::default()),
        ] {
            let w = s.writes();
            assert_ne!(w, 0);
            drop(s.read());
            assert_eq!(s.writes(), w);
            drop(s.lock());
            assert_ne!(s.writes(), w);
            assert_ne!(s.writes(), 0);
        }
    }

    /// `get_mut` finds the entry `get` finds, through every scoping rule: a local key, `@`,
    /// a remapping (also to `@`), `_autoremap`, and a private key that autoremap skips.
    #[test]
    fn get_mut_resolves_like_get() {
        let mut bbs = Blackboards::default();
        let root = bbs.add("Main", None, false);
        let child = bbs.add("Main/Sub", Some(root), true);
        let remapped = bbs.add("Main/Other", Some(root), false);
        bbs.set(root, "goal", Value::Int(1)).unwrap();
        bbs.set(root, "_hidden", Value::Int(2)).unwrap();
        bbs.set(child, "local", Value::Int(3)).unwrap();
        bbs.add_remap(remapped, "target", "goal");
        bbs.add_remap(remapped, "top", "@goal");
        for (bb, key, want) in [
            (child, "local", Some(3)),
            (child, "goal", Some(1)),
            (child, "@goal", Some(1)),
            (child, "_hidden", None),
            (remapped, "target", Some(1)),
            (remapped, "top", Some(1)),
            (remapped, "goal", None),
            (remapped, "missing", None),
        ] {
            let read = |v: Option<&Entry>| match v.and_then(|e| e.value.as_ref()) {
                Some(Value::Int(i)) => Some(*i),
                _ => None,
            };
            assert_eq!(read(bbs.get(bb, key)), want, "get {key}");
            assert_eq!(
                read(bbs.get_mut(bb, key).map(|e| &*e)),
                want,
                "get_mut {key}"
            );
        }
        bbs.get_mut(remapped, "target").unwrap().value = Some(Value::Int(7));
        assert_eq!(bbs.get(root, "goal").unwrap().value, Some(Value::Int(7)));
    }
}
