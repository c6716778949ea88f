//! A cache of parsed OBJ geometry, so that a large scene loads in the time it takes to read
//! and hash its files rather than to parse them (tobj parses 45–90 MB/s; a 10⁷-triangle OBJ
//! is 800 MB).
//!
//! One entry per OBJ path, `<dir>/<XXH3-64 of the absolute path>.fpsc`, so editing a scene
//! replaces its entry rather than adding one. An entry is used only when it was written by
//! this format and fastpt build (`FASTPT_BUILD_ID`, a hash of the sources, so that a change to
//! the parser cannot hand out geometry the old one made), its checksum holds, and the OBJ's and each of its MTLs'
//! contents have the XXH3-128 hashes it recorded; anything else is a miss, after which the
//! scene is parsed and the entry rewritten. A hit gives the parse's very meshes, so renders
//! are bit-identical with or without the cache. The entries' total size is bounded: writing
//! one removes the least recently used others (`SceneCache::max_bytes`), and the temporaries of
//! writers that were killed.
//!
//! The format (little-endian): `FPSC`, `FORMAT` (u32), the build id (u64 length, bytes),
//! the OBJ's hash (u128); the MTL count (u64), each MTL's path (u64 length, bytes) and hash;
//! then the scene's `Geometry`, each array a u64 count then its elements: the positions (3
//! f32), the normals and texture coordinates (a u8, 1 when present, then 3 or 2 f32), the
//! triangles (3 u32), each triangle's material (u32) and the duplicate triangles (u32); last,
//! the XXH3-128 of everything before it. The geometry is stored as `load` builds it, so a hit
//! reads it straight into the arrays the renderer uses, and skips the duplicate search too.

use super::load::Geometry;
use glam::{Vec2, Vec3A};
use std::ffi::OsString;
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Write};
use std::os::unix::ffi::{OsStrExt, OsStringExt};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::SystemTime;
use xxhash_rust::xxh3::{xxh3_128, xxh3_64, Xxh3Default};

const MAGIC: &[u8; 4] = b"FPSC";
/// Changes whenever the entry layout or the meaning of a parsed mesh does.
const FORMAT: u32 = 2;
/// A writer renews its temporary's modification time with every piece it writes, so one left
/// untouched this long belongs to a fastpt that was killed while writing, and is removed.
const STALE_TEMPORARY: std::time::Duration = std::time::Duration::from_secs(3600);

/// Where parsed OBJ geometry is cached, from what size, and how much of it is kept.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SceneCache {
    pub dir: PathBuf,
    /// OBJ files smaller than this are not cached.
    pub min_bytes: u64,
    /// The entries' total size after a write: the least recently used go first.
    pub max_bytes: u64,
}

/// A file a scene was read from (an MTL, in an entry), and the `content_hash` of the bytes
/// read.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Source {
    pub path: PathBuf,
    pub hash: u128,
}

/// What an entry holds besides the OBJ's hash.
#[derive(Clone, Debug, PartialEq)]
pub struct Entry {
    pub geometry: Geometry,
    /// In the order the OBJ named them.
    pub mtls: Vec<Source>,
}

/// What the cache did for one load.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum CacheUse {
    /// No cache, or an OBJ below its size threshold.
    Unused,
    Hit,
    /// Missed, and wrote the entry.
    Written,
    /// Missed, and could not write the entry (the render goes on; this says why).
    WriteFailed(String),
}

pub fn content_hash(bytes: &[u8]) -> u128 {
    xxh3_128(bytes)
}

/// `content_hash` of the file at `path`, read in pieces: a hit never holds the OBJ in memory.
pub fn file_hash(path: &Path) -> std::io::Result<u128> {
    let mut file = File::open(path)?;
    let (mut hasher, mut buffer) = (Xxh3Default::new(), vec![0; PIECE]);
    loop {
        match file.read(&mut buffer)? {
            0 => return Ok(hasher.digest128()),
            n => hasher.update(&buffer[..n]),
        }
    }
}

/// Bytes read or written at a time.
const PIECE: usize = 1 << 16;

impl SceneCache {
    /// OBJ files smaller than this are parsed every time: they parse in under 0.1 s, and
    /// caching them would fill the cache with every small scene ever rendered.
    pub const DEFAULT_MIN_BYTES: u64 = 4 << 20;
    /// About fourteen 10⁷-triangle scenes (an entry takes 28 bytes a triangle).
    pub const DEFAULT_MAX_BYTES: u64 = 4 << 30;

    /// `$XDG_CACHE_HOME/fastpt`, else `$HOME/.cache/fastpt`; `None` when neither is set.
    pub fn default_dir() -> Option<PathBuf> {
        let home = |var| std::env::var_os(var).filter(|v| !v.is_empty()).map(PathBuf::from);
        home("XDG_CACHE_HOME").or_else(|| home("HOME").map(|h| h.join(".cache"))).map(|d| d.join("fastpt"))
    }

    /// Whether an OBJ of `bytes` bytes is cached at all.
    pub fn covers(&self, bytes: u64) -> bool {
        bytes >= self.min_bytes
    }

    fn entry_path(&self, obj_path: &Path) -> PathBuf {
        let absolute = std::path::absolute(obj_path).unwrap_or_else(|_| obj_path.to_path_buf());
        self.dir.join(format!("{:016x}.fpsc", xxh3_64(absolute.as_os_str().as_bytes())))
    }

    /// The entry for the OBJ at `obj_path`, with the OBJ's hash, if there is a valid one and
    /// the OBJ hash it recorded is what `obj_hash` computes (`None`: no entry). The caller checks its MTLs'
    /// hashes as it reads them. Hashing the OBJ and reading the entry run side by side: on a
    /// hit each reads a file of tens or hundreds of MB.
    pub fn get(&self, obj_path: &Path, obj_hash: impl FnOnce() -> Option<u128> + Send) -> Option<(Entry, u128)> {
        let read = || {
            let file = File::open(self.entry_path(obj_path)).ok()?;
            let len = file.metadata().ok()?.len();
            decode(BufReader::with_capacity(PIECE, file), len)
        };
        // The entry is read on this thread, so that its allocations stay in this thread's heap
        // (read on a rayon worker, they raised the 1.3M sphere's peak memory by 6 MiB).
        let (obj_hash, read) = std::thread::scope(|scope| {
            let hashing = scope.spawn(obj_hash);
            let read = read();
            // A panic while hashing stays a panic, as when the hash ran on this thread.
            (hashing.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic)), read)
        });
        match (obj_hash, read) {
            (Some(obj_hash), Some((entry, hash))) if hash == obj_hash => {
                // A hit marks the entry used, for `evict`; failing to is harmless.
                let _ = File::options().write(true).open(self.entry_path(obj_path)).and_then(|f| f.set_modified(SystemTime::now()));
                Some((entry, obj_hash))
            }
            _ => None,
        }
    }

    /// Writes the entry for the OBJ at `obj_path` atomically: a reader sees the old entry, the
    /// new one or none, never part of one.
    pub fn put(&self, obj_path: &Path, obj_hash: u128, geometry: &Geometry, mtls: &[Source]) -> Result<(), String> {
        let path = self.entry_path(obj_path);
        std::fs::create_dir_all(&self.dir).map_err(|e| format!("{}: {e}", self.dir.display()))?;
        let temporary = path.with_extension(format!("fpsc.{}.tmp", std::process::id()));
        let written = File::create(&temporary)
            .and_then(|file| encode(BufWriter::with_capacity(PIECE, file), obj_hash, geometry, mtls))
            .and_then(|()| std::fs::rename(&temporary, &path));
        if written.is_err() {
            let _ = std::fs::remove_file(&temporary);
        }
        written.map_err(|e| format!("{}: {e}", path.display()))?;
        if self.evict(&path) {
            return Err(format!("{}: the entry alone is larger than the cache's limit of {} MiB", path.display(), self.max_bytes >> 20));
        }
        Ok(())
    }

    /// Makes the entries fit in `max_bytes` after `written` was written: removes `written`
    /// if it alone does not fit (and says so), else the least recently used others (by
    /// modification time, which a hit renews). Best effort: another fastpt may be removing or
    /// writing entries too. Stale temporaries go as well (`STALE_TEMPORARY`).
    fn evict(&self, written: &Path) -> bool {
        let Ok(listing) = std::fs::read_dir(&self.dir) else { return false };
        let mut others: Vec<(SystemTime, u64, PathBuf)> = Vec::new();
        let mut total = 0;
        let now = SystemTime::now();
        for (path, meta) in listing.filter_map(|e| e.ok().and_then(|e| Some((e.path(), e.metadata().ok()?)))) {
            if !meta.is_file() {
                continue;
            }
            if path.extension().is_some_and(|x| x == "tmp") {
                let age = meta.modified().ok().and_then(|modified| now.duration_since(modified).ok());
                if age.is_some_and(|age| age > STALE_TEMPORARY) {
                    let _ = std::fs::remove_file(&path);
                }
                continue;
            }
            if path.extension().is_none_or(|x| x != "fpsc") {
                continue;
            }
            total += meta.len();
            if path == written {
                if meta.len() > self.max_bytes {
                    return std::fs::remove_file(&path).is_ok();
                }
            } else if let Ok(modified) = meta.modified() {
                others.push((modified, meta.len(), path));
            }
        }
        others.sort_unstable();
        for (_, len, path) in others {
            if total <= self.max_bytes {
                break;
            }
            if std::fs::remove_file(&path).is_ok() {
                total -= len;
            }
        }
        false
    }
}

/// Writes through a checksum of everything written.
struct Writer<W: Write> {
    inner: W,
    hasher: Xxh3Default,
}

impl<W: Write> Writer<W> {
    fn put(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.hasher.update(bytes);
        self.inner.write_all(bytes)
    }

    fn bytes(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.put(&(bytes.len() as u64).to_le_bytes())?;
        self.put(bytes)
    }

    /// A count, then each value's `B` bytes, a piece at a time.
    fn records<T, const B: usize>(&mut self, values: &[T], to: fn(&T) -> [u8; B]) -> std::io::Result<()> {
        self.put(&(values.len() as u64).to_le_bytes())?;
        let mut piece = Vec::with_capacity(PIECE);
        for chunk in values.chunks(PIECE / B) {
            piece.clear();
            for value in chunk {
                piece.extend_from_slice(&to(value));
            }
            self.put(&piece)?;
        }
        Ok(())
    }

    /// `records`, after a u8 saying whether there are any (1) or not (0).
    fn optional<T, const B: usize>(&mut self, values: Option<&[T]>, to: fn(&T) -> [u8; B]) -> std::io::Result<()> {
        self.put(&[values.is_some() as u8])?;
        values.map_or(Ok(()), |v| self.records(v, to))
    }
}

fn floats<const N: usize, const B: usize>(values: [f32; N]) -> [u8; B] {
    let mut bytes = [0; B];
    for (chunk, v) in bytes.chunks_exact_mut(4).zip(values) {
        chunk.copy_from_slice(&v.to_le_bytes());
    }
    bytes
}

fn words<const N: usize, const B: usize>(values: [u32; N]) -> [u8; B] {
    floats(values.map(f32::from_bits))
}

fn encode(out: impl Write, obj_hash: u128, geometry: &Geometry, mtls: &[Source]) -> std::io::Result<()> {
    let mut w = Writer { inner: out, hasher: Xxh3Default::new() };
    w.put(MAGIC)?;
    w.put(&FORMAT.to_le_bytes())?;
    w.bytes(env!("FASTPT_BUILD_ID").as_bytes())?;
    w.put(&obj_hash.to_le_bytes())?;
    w.put(&(mtls.len() as u64).to_le_bytes())?;
    for mtl in mtls {
        w.bytes(mtl.path.as_os_str().as_bytes())?;
        w.put(&mtl.hash.to_le_bytes())?;
    }
    let g = geometry;
    w.records(&g.positions, |p| floats::<3, 12>(p.to_array()))?;
    w.optional(g.normals.as_deref().map(Vec::as_slice), |n| floats::<3, 12>(n.to_array()))?;
    w.optional(g.uvs.as_deref(), |t| floats::<2, 8>(t.to_array()))?;
    w.records(&g.triangles, |t| words::<3, 12>(*t))?;
    w.records(&g.triangle_material, |&m| words::<1, 4>([m]))?;
    w.records(&g.duplicates, |&d| words::<1, 4>([d]))?;
    let checksum = w.hasher.digest128();
    w.inner.write_all(&checksum.to_le_bytes())?;
    w.inner.flush()
}

fn read_floats<const N: usize, const B: usize>(bytes: &[u8; B]) -> [f32; N] {
    let mut values = [0.0; N];
    for (v, chunk) in values.iter_mut().zip(bytes.chunks_exact(4)) {
        *v = f32::from_le_bytes([chunk[0], chunk[1], chunk[2], chunk[3]]);
    }
    values
}

fn read_words<const N: usize, const B: usize>(bytes: &[u8; B]) -> [u32; N] {
    read_floats::<N, B>(bytes).map(f32::to_bits)
}

/// The entry and OBJ hash in the `len` bytes of `input`, or `None` for anything but a whole,
/// valid entry of this format and build. No count in it can allocate more than `len` bytes.
fn decode(input: impl Read, len: u64) -> Option<(Entry, u128)> {
    let mut r = Reader { inner: input, hasher: Xxh3Default::new(), left: len.checked_sub(16)? };
    if r.take(4)? != MAGIC || r.u32()? != FORMAT || r.bytes()? != env!("FASTPT_BUILD_ID").as_bytes() {
        return None;
    }
    let obj_hash = r.u128()?;
    let mtls =
        (0..r.u64()?).map(|_| Some(Source { path: PathBuf::from(OsString::from_vec(r.bytes()?)), hash: r.u128()? })).collect::<Option<Vec<_>>>()?;
    let positions = r.records(|b: &[u8; 12]| Vec3A::from_array(read_floats(b)))?;
    let normals = r.optional(|b: &[u8; 12]| Vec3A::from_array(read_floats(b)))?;
    let uvs = r.optional(|b: &[u8; 8]| Vec2::from_array(read_floats(b)))?;
    let triangles = r.records(|b: &[u8; 12]| read_words::<3, 12>(b))?;
    let triangle_material = r.records(|b: &[u8; 4]| read_words::<1, 4>(b)[0])?;
    let duplicates = r.records(|b: &[u8; 4]| read_words::<1, 4>(b)[0])?;
    let geometry = Geometry {
        positions: Arc::new(positions),
        normals: normals.map(Arc::new),
        uvs,
        triangles: Arc::new(triangles),
        triangle_material,
        duplicates,
    };
    let mut checksum = [0; 16];
    (r.left == 0 && r.inner.read_exact(&mut checksum).is_ok() && r.hasher.digest128() == u128::from_le_bytes(checksum) && geometry.is_consistent())
        .then_some((Entry { geometry, mtls }, obj_hash))
}

/// Reads an entry's body front to back, hashing it; every read fails (`None`) past its end.
struct Reader<R: Read> {
    inner: R,
    hasher: Xxh3Default,
    /// Body bytes not read yet.
    left: u64,
}

impl<R: Read> Reader<R> {
    fn fill(&mut self, buffer: &mut [u8]) -> Option<()> {
        self.left = self.left.checked_sub(buffer.len() as u64)?;
        self.inner.read_exact(buffer).ok()?;
        self.hasher.update(buffer);
        Some(())
    }

    fn take(&mut self, n: usize) -> Option<Vec<u8>> {
        if n as u64 > self.left {
            return None;
        }
        let mut bytes = vec![0; n];
        self.fill(&mut bytes)?;
        Some(bytes)
    }

    fn array<const N: usize>(&mut self) -> Option<[u8; N]> {
        let mut bytes = [0; N];
        self.fill(&mut bytes)?;
        Some(bytes)
    }

    fn u32(&mut self) -> Option<u32> {
        self.array().map(u32::from_le_bytes)
    }

    fn u64(&mut self) -> Option<u64> {
        self.array().map(u64::from_le_bytes)
    }

    fn u128(&mut self) -> Option<u128> {
        self.array().map(u128::from_le_bytes)
    }

    fn bytes(&mut self) -> Option<Vec<u8>> {
        let n = usize::try_from(self.u64()?).ok()?;
        self.take(n)
    }

    /// A count, then that many `B`-byte records, read a piece at a time.
    fn records<T, const B: usize>(&mut self, from: fn(&[u8; B]) -> T) -> Option<Vec<T>> {
        let n = self.u64()?;
        if n.checked_mul(B as u64)? > self.left {
            return None;
        }
        let mut values = Vec::with_capacity(n as usize);
        let mut piece = vec![0; PIECE / B * B];
        let mut bytes_left = B * n as usize;
        while bytes_left > 0 {
            let piece = &mut piece[..bytes_left.min(PIECE / B * B)];
            self.fill(piece)?;
            let (records, _) = piece.as_chunks::<B>();
            values.extend(records.iter().map(from));
            bytes_left -= piece.len();
        }
        Some(values)
    }

    /// `Writer::optional`'s records.
    fn optional<T, const B: usize>(&mut self, from: fn(&[u8; B]) -> T) -> Option<Option<Vec<T>>> {
        match self.array::<1>()? {
            [0] => Some(None),
            [1] => self.records(from).map(Some),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry() -> Entry {
        let positions = vec![Vec3A::new(0.0, -0.0, 1.5), Vec3A::new(f32::MIN_POSITIVE, 3.0, 4.0), Vec3A::ONE, Vec3A::NEG_ONE];
        Entry {
            geometry: Geometry {
                normals: Some(Arc::new(vec![Vec3A::Z; positions.len()])),
                uvs: Some(vec![Vec2::new(0.25, 0.5), Vec2::new(0.75, 1.0), Vec2::ZERO, Vec2::ONE]),
                positions: Arc::new(positions),
                triangles: Arc::new(vec![[0, 1, 2], [2, 1, 0], [1, 2, 3]]),
                triangle_material: vec![2, 0, u32::MAX - 1],
                duplicates: vec![1],
            },
            mtls: vec![Source { path: PathBuf::from("a/b c.mtl"), hash: 7 }, Source { path: PathBuf::from("d.mtl"), hash: u128::MAX }],
        }
    }

    fn encoded(obj_hash: u128, entry: &Entry) -> Vec<u8> {
        let mut bytes = Vec::new();
        encode(&mut bytes, obj_hash, &entry.geometry, &entry.mtls).unwrap();
        bytes
    }

    /// The entry `bytes` with its body changed by `change` and the checksum made valid again.
    fn rechecked(bytes: &[u8], change: impl FnOnce(&mut [u8])) -> Vec<u8> {
        let mut body = bytes[..bytes.len() - 16].to_vec();
        change(&mut body);
        let checksum = xxh3_128(&body);
        body.extend_from_slice(&checksum.to_le_bytes());
        body
    }

    fn decoded(bytes: &[u8]) -> Option<(Entry, u128)> {
        decode(bytes, bytes.len() as u64)
    }

    fn bits(entry: &Entry) -> Vec<u32> {
        let g = &entry.geometry;
        let vectors = g.positions.iter().chain(g.normals.iter().flat_map(|n| n.iter()));
        vectors.flat_map(|v| v.to_array()).chain(g.uvs.iter().flatten().flat_map(|t| t.to_array())).map(f32::to_bits).collect()
    }

    #[test]
    fn an_entry_decodes_to_what_was_encoded_bit_for_bit() {
        let (decoded, hash) = decoded(&encoded(42, &entry())).expect("a whole entry decodes");
        assert_eq!(hash, 42);
        assert_eq!(decoded, entry());
        // PartialEq on floats would take -0.0 for 0.0.
        assert_eq!(bits(&decoded), bits(&entry()));
    }

    #[test]
    fn a_damaged_or_truncated_entry_is_a_miss() {
        let bytes = encoded(42, &entry());
        for n in 0..bytes.len() {
            assert!(decoded(&bytes[..n]).is_none(), "truncated to {n} bytes");
        }
        for i in (0..bytes.len()).step_by(7) {
            let mut damaged = bytes.clone();
            damaged[i] ^= 0x10;
            assert!(decoded(&damaged).is_none(), "byte {i} flipped");
        }
        // A valid checksum over a body of another format: rejected by its header alone.
        assert!(decoded(&rechecked(&bytes, |body| body[4] ^= 1)).is_none());
    }

    #[test]
    fn an_entry_written_by_another_build_is_a_miss() {
        let bytes = encoded(42, &entry());
        let id = env!("FASTPT_BUILD_ID").as_bytes();
        let start = MAGIC.len() + 4 + 8;
        assert_eq!(&bytes[start..start + id.len()], id, "the header names this build");
        // The same entry from other sources, its checksum valid.
        let other = rechecked(&bytes, |body| body[start] = if body[start] == b'0' { b'1' } else { b'0' });
        assert!(decoded(&other).is_none());
    }

    #[test]
    fn an_entry_whose_geometry_does_not_hold_together_is_a_miss() {
        let broken: [fn(&mut Geometry); 7] = [
            |g| Arc::make_mut(&mut g.triangles)[2][1] = 4,
            |g| {
                g.triangle_material.pop();
            },
            |g| g.duplicates = vec![3],
            |g| g.duplicates = vec![2, 1],
            |g| g.duplicates = vec![1, 1],
            |g| g.uvs = Some(vec![Vec2::ZERO]),
            |g| g.normals = Some(Arc::new(vec![Vec3A::Z])),
        ];
        assert!(decoded(&encoded(42, &entry())).is_some());
        for (i, breaking) in broken.iter().enumerate() {
            let mut e = entry();
            breaking(&mut e.geometry);
            assert!(decoded(&encoded(42, &e)).is_none(), "breakage {i} decoded");
        }
    }

    #[test]
    fn get_requires_the_recorded_obj_hash_and_path() {
        let dir = std::env::temp_dir().join(format!("fastpt-cache-test-{}", std::process::id()));
        let cache = SceneCache { dir: dir.clone(), min_bytes: 0, max_bytes: u64::MAX };
        let obj = Path::new("scenes/x.obj");
        assert_eq!(cache.get(obj, || Some(42)), None, "an empty cache");
        let put = |hash, e: &Entry| cache.put(obj, hash, &e.geometry, &e.mtls).unwrap();
        put(42, &entry());
        assert_eq!(cache.get(obj, || Some(42)), Some((entry(), 42)));
        assert_eq!(cache.get(obj, || Some(43)), None, "the OBJ changed");
        assert_eq!(cache.get(obj, || None), None, "the OBJ unreadable");
        assert_eq!(cache.get(Path::new("scenes/y.obj"), || Some(42)), None, "another OBJ path");
        // Putting again replaces the entry in place: one file per OBJ path, no temporaries left.
        let mut changed = entry();
        changed.geometry.duplicates.clear();
        put(43, &changed);
        assert_eq!(cache.get(obj, || Some(43)), Some((changed, 43)));
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }
    #[test]
    fn a_full_cache_drops_its_least_recently_used_entries() {
        let dir = std::env::temp_dir().join(format!("fastpt-cache-evict-{}", std::process::id()));
        let e = entry();
        let size = encoded(42, &e).len() as u64;
        // Room for two entries, not three.
        let cache = SceneCache { dir: dir.clone(), min_bytes: 0, max_bytes: 2 * size + size / 2 };
        let objs = ["a.obj", "b.obj", "c.obj"].map(Path::new);
        let put = |obj| cache.put(obj, 42, &e.geometry, &e.mtls);
        let age = |obj, seconds| {
            let t = SystemTime::UNIX_EPOCH + std::time::Duration::from_secs(seconds);
            File::options().write(true).open(cache.entry_path(obj)).unwrap().set_modified(t).unwrap();
        };
        put(objs[0]).unwrap();
        put(objs[1]).unwrap();
        age(objs[0], 1000);
        age(objs[1], 2000);
        // A hit renews a, so b is now the least recently used.
        assert!(cache.get(objs[0], || Some(42)).is_some());
        put(objs[2]).unwrap();
        let present = objs.map(|obj| cache.entry_path(obj).exists());
        assert_eq!(present, [true, false, true], "a (used), b (dropped), c (new)");
        // An entry larger than the whole cache is not kept, and says so; the others stay.
        let small = SceneCache { max_bytes: size - 1, ..cache.clone() };
        let problem = small.put(Path::new("d.obj"), 42, &e.geometry, &e.mtls).unwrap_err();
        assert!(problem.contains("larger than the cache's limit"), "{problem}");
        assert!(!small.entry_path(Path::new("d.obj")).exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_write_removes_the_temporaries_of_killed_writers_only() {
        let dir = std::env::temp_dir().join(format!("fastpt-cache-stale-{}", std::process::id()));
        let cache = SceneCache { dir: dir.clone(), min_bytes: 0, max_bytes: u64::MAX };
        std::fs::create_dir_all(&dir).unwrap();
        let (stale, live) = (dir.join("0123.fpsc.7.tmp"), dir.join("4567.fpsc.8.tmp"));
        for temporary in [&stale, &live] {
            std::fs::write(temporary, b"part of an entry").unwrap();
        }
        let written = SystemTime::now() - STALE_TEMPORARY - std::time::Duration::from_secs(60);
        File::options().write(true).open(&stale).unwrap().set_modified(written).unwrap();
        let e = entry();
        cache.put(Path::new("a.obj"), 42, &e.geometry, &e.mtls).unwrap();
        assert!(!stale.exists(), "untouched for over an hour: its writer is gone");
        assert!(live.exists(), "being written");
        assert!(cache.entry_path(Path::new("a.obj")).exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
