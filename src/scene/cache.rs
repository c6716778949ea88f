//! A cache of parsed OBJ geometry, so that a large scene loads in the time it takes to read
//! and hash its files rather than to parse them (tobj parses 45–90 MB/s; a 10⁷-triangle OBJ
//! is 800 MB).
//!
//! One entry per OBJ path, `<dir>/<XXH3-64 of the absolute path>.fpsc`, so editing a scene
//! replaces its entry rather than adding one. An entry is used only when it was written by
//! this format and fastpt version, its checksum holds, and the OBJ's and each of its MTLs'
//! contents have the XXH3-128 hashes it recorded; anything else is a miss, after which the
//! scene is parsed and the entry rewritten. A hit gives the parse's very meshes, so renders
//! are bit-identical with or without the cache.
//!
//! The format (little-endian): `FPSC`, `FORMAT` (u32), fastpt's version (u64 length, bytes),
//! the OBJ's hash (u128); the MTL count (u64), each MTL's path (u64 length, bytes) and hash;
//! the mesh count (u64), each mesh's material (u32, `u32::MAX` for none) and its positions,
//! normals, texture coordinates (f32) and indices (u32), each a u64 count then the values;
//! last, the XXH3-128 of everything before it.

use std::ffi::OsString;
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Write};
use std::os::unix::ffi::{OsStrExt, OsStringExt};
use std::path::{Path, PathBuf};
use xxhash_rust::xxh3::{xxh3_128, xxh3_64, Xxh3Default};

const MAGIC: &[u8; 4] = b"FPSC";
/// Changes whenever the entry layout or the meaning of a parsed mesh does.
const FORMAT: u32 = 1;

/// Where parsed OBJ geometry is cached, and from what size.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SceneCache {
    pub dir: PathBuf,
    /// OBJ files smaller than this are not cached.
    pub min_bytes: u64,
}

/// One mesh as the OBJ parse gives it: tobj's arrays (single-indexed, triangulated) and
/// material index into the MTLs' materials in the order read.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ObjMesh {
    pub positions: Vec<f32>,
    pub normals: Vec<f32>,
    pub texcoords: Vec<f32>,
    pub indices: Vec<u32>,
    pub material_id: Option<u32>,
}

/// An MTL the OBJ named, and the hash of its contents.
#[derive(Clone, Debug, PartialEq)]
pub struct MtlSource {
    pub path: PathBuf,
    pub hash: u128,
}

/// What an entry holds besides the OBJ's hash.
#[derive(Clone, Debug, PartialEq)]
pub struct Entry {
    pub meshes: Vec<ObjMesh>,
    /// In the order the OBJ named them.
    pub mtls: Vec<MtlSource>,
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

    /// The entry for the OBJ at `obj_path`, if there is a valid one and the OBJ hash it
    /// recorded is what `obj_hash` computes (`None`: no entry). The caller checks its MTLs'
    /// hashes as it reads them. Hashing the OBJ and reading the entry run side by side: on a
    /// hit each reads a file of tens or hundreds of MB.
    pub fn get(&self, obj_path: &Path, obj_hash: impl FnOnce() -> Option<u128> + Send) -> Option<Entry> {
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
            (Some(obj_hash), Some((entry, hash))) if hash == obj_hash => Some(entry),
            _ => None,
        }
    }

    /// Writes the entry for the OBJ at `obj_path` atomically: a reader sees the old entry, the
    /// new one or none, never part of one.
    pub fn put(&self, obj_path: &Path, obj_hash: u128, entry: &Entry) -> Result<(), String> {
        let path = self.entry_path(obj_path);
        std::fs::create_dir_all(&self.dir).map_err(|e| format!("{}: {e}", self.dir.display()))?;
        let temporary = path.with_extension(format!("fpsc.{}.tmp", std::process::id()));
        let written = File::create(&temporary)
            .and_then(|file| encode(BufWriter::with_capacity(PIECE, file), obj_hash, entry))
            .and_then(|()| std::fs::rename(&temporary, &path));
        if written.is_err() {
            let _ = std::fs::remove_file(&temporary);
        }
        written.map_err(|e| format!("{}: {e}", path.display()))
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

    /// A count, then the values, a piece at a time.
    fn words<T: Copy>(&mut self, values: &[T], to: fn(T) -> [u8; 4]) -> std::io::Result<()> {
        self.put(&(values.len() as u64).to_le_bytes())?;
        let mut piece = Vec::with_capacity(PIECE);
        for chunk in values.chunks(PIECE / 4) {
            piece.clear();
            piece.extend(chunk.iter().flat_map(|&v| to(v)));
            self.put(&piece)?;
        }
        Ok(())
    }
}

fn encode(out: impl Write, obj_hash: u128, entry: &Entry) -> std::io::Result<()> {
    let mut w = Writer { inner: out, hasher: Xxh3Default::new() };
    w.put(MAGIC)?;
    w.put(&FORMAT.to_le_bytes())?;
    w.bytes(env!("CARGO_PKG_VERSION").as_bytes())?;
    w.put(&obj_hash.to_le_bytes())?;
    w.put(&(entry.mtls.len() as u64).to_le_bytes())?;
    for mtl in &entry.mtls {
        w.bytes(mtl.path.as_os_str().as_bytes())?;
        w.put(&mtl.hash.to_le_bytes())?;
    }
    w.put(&(entry.meshes.len() as u64).to_le_bytes())?;
    for mesh in &entry.meshes {
        w.put(&mesh.material_id.unwrap_or(u32::MAX).to_le_bytes())?;
        for floats in [&mesh.positions, &mesh.normals, &mesh.texcoords] {
            w.words(floats, f32::to_le_bytes)?;
        }
        w.words(&mesh.indices, u32::to_le_bytes)?;
    }
    let checksum = w.hasher.digest128();
    w.inner.write_all(&checksum.to_le_bytes())?;
    w.inner.flush()
}

/// The entry and OBJ hash in the `len` bytes of `input`, or `None` for anything but a whole,
/// valid entry of this format and version. No count in it can allocate more than `len` bytes.
fn decode(input: impl Read, len: u64) -> Option<(Entry, u128)> {
    let mut r = Reader { inner: input, hasher: Xxh3Default::new(), left: len.checked_sub(16)? };
    if r.take(4)? != MAGIC || r.u32()? != FORMAT || r.bytes()? != env!("CARGO_PKG_VERSION").as_bytes() {
        return None;
    }
    let obj_hash = r.u128()?;
    let mtls = (0..r.u64()?)
        .map(|_| Some(MtlSource { path: PathBuf::from(OsString::from_vec(r.bytes()?)), hash: r.u128()? }))
        .collect::<Option<Vec<_>>>()?;
    let meshes = (0..r.u64()?)
        .map(|_| {
            let material_id = Some(r.u32()?).filter(|&m| m != u32::MAX);
            let (positions, normals, texcoords) = (r.words(f32::from_le_bytes)?, r.words(f32::from_le_bytes)?, r.words(f32::from_le_bytes)?);
            Some(ObjMesh { positions, normals, texcoords, indices: r.words(u32::from_le_bytes)?, material_id })
        })
        .collect::<Option<Vec<_>>>()?;
    let mut checksum = [0; 16];
    (r.left == 0 && r.inner.read_exact(&mut checksum).is_ok() && r.hasher.digest128() == u128::from_le_bytes(checksum))
        .then_some((Entry { meshes, mtls }, obj_hash))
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

    /// A count, then that many 4-byte values, read a piece at a time.
    fn words<T>(&mut self, from: fn([u8; 4]) -> T) -> Option<Vec<T>> {
        let n = self.u64()?;
        if n.checked_mul(4)? > self.left {
            return None;
        }
        let mut values = Vec::with_capacity(n as usize);
        let mut piece = vec![0; PIECE];
        let mut bytes_left = 4 * n as usize;
        while bytes_left > 0 {
            let piece = &mut piece[..bytes_left.min(PIECE)];
            self.fill(piece)?;
            values.extend(piece.chunks_exact(4).map(|c| from([c[0], c[1], c[2], c[3]])));
            bytes_left -= piece.len();
        }
        Some(values)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry() -> Entry {
        Entry {
            meshes: vec![
                ObjMesh {
                    positions: vec![0.0, -0.0, 1.5, f32::MIN_POSITIVE, 3.0, 4.0],
                    normals: vec![],
                    texcoords: vec![0.25, 0.5, 0.75, 1.0],
                    indices: vec![0, 1, 0],
                    material_id: Some(2),
                },
                ObjMesh { positions: vec![1.0; 9], normals: [0.0, 0.0, 1.0].repeat(3), texcoords: vec![], indices: vec![0, 1, 2], material_id: None },
            ],
            mtls: vec![MtlSource { path: PathBuf::from("a/b c.mtl"), hash: 7 }, MtlSource { path: PathBuf::from("d.mtl"), hash: u128::MAX }],
        }
    }

    fn encoded(obj_hash: u128, entry: &Entry) -> Vec<u8> {
        let mut bytes = Vec::new();
        encode(&mut bytes, obj_hash, entry).unwrap();
        bytes
    }

    fn decoded(bytes: &[u8]) -> Option<(Entry, u128)> {
        decode(bytes, bytes.len() as u64)
    }

    fn bits(entry: &Entry) -> Vec<u32> {
        entry.meshes.iter().flat_map(|m| m.positions.iter().chain(&m.normals).chain(&m.texcoords).map(|v| v.to_bits())).collect()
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
        let mut other = bytes[..bytes.len() - 16].to_vec();
        other[4] ^= 1;
        let checksum = xxh3_128(&other);
        other.extend_from_slice(&checksum.to_le_bytes());
        assert!(decoded(&other).is_none());
    }

    #[test]
    fn get_requires_the_recorded_obj_hash_and_path() {
        let dir = std::env::temp_dir().join(format!("fastpt-cache-test-{}", std::process::id()));
        let cache = SceneCache { dir: dir.clone(), min_bytes: 0 };
        let obj = Path::new("scenes/x.obj");
        assert_eq!(cache.get(obj, || Some(42)), None, "an empty cache");
        cache.put(obj, 42, &entry()).unwrap();
        assert_eq!(cache.get(obj, || Some(42)), Some(entry()));
        assert_eq!(cache.get(obj, || Some(43)), None, "the OBJ changed");
        assert_eq!(cache.get(obj, || None), None, "the OBJ unreadable");
        assert_eq!(cache.get(Path::new("scenes/y.obj"), || Some(42)), None, "another OBJ path");
        // Putting again replaces the entry in place: one file per OBJ path, no temporaries left.
        let mut changed = entry();
        changed.meshes.pop();
        cache.put(obj, 43, &changed).unwrap();
        assert_eq!(cache.get(obj, || Some(43)), Some(changed));
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
