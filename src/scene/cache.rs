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
use std::os::unix::ffi::{OsStrExt, OsStringExt};
use std::path::{Path, PathBuf};
use xxhash_rust::xxh3::{xxh3_128, xxh3_64};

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
    pub fn covers(&self, bytes: usize) -> bool {
        bytes as u64 >= self.min_bytes
    }

    fn entry_path(&self, obj_path: &Path) -> PathBuf {
        let absolute = std::path::absolute(obj_path).unwrap_or_else(|_| obj_path.to_path_buf());
        self.dir.join(format!("{:016x}.fpsc", xxh3_64(absolute.as_os_str().as_bytes())))
    }

    /// The entry for the OBJ at `obj_path` whose contents hash to `obj_hash`, if there is a
    /// valid one. The caller checks its MTLs' hashes as it reads them.
    pub fn get(&self, obj_path: &Path, obj_hash: u128) -> Option<Entry> {
        let bytes = std::fs::read(self.entry_path(obj_path)).ok()?;
        let (entry, hash) = decode(&bytes)?;
        (hash == obj_hash).then_some(entry)
    }

    /// Writes the entry for the OBJ at `obj_path` atomically: a reader sees the old entry, the
    /// new one or none, never part of one.
    pub fn put(&self, obj_path: &Path, obj_hash: u128, entry: &Entry) -> Result<(), String> {
        let path = self.entry_path(obj_path);
        let describe = |e: std::io::Error| format!("{}: {e}", path.display());
        std::fs::create_dir_all(&self.dir).map_err(|e| format!("{}: {e}", self.dir.display()))?;
        let temporary = path.with_extension(format!("fpsc.{}.tmp", std::process::id()));
        let written = std::fs::write(&temporary, encode(obj_hash, entry)).and_then(|()| std::fs::rename(&temporary, &path));
        if written.is_err() {
            let _ = std::fs::remove_file(&temporary);
        }
        written.map_err(describe)
    }
}

fn encode(obj_hash: u128, entry: &Entry) -> Vec<u8> {
    let values: usize = entry.meshes.iter().map(|m| m.positions.len() + m.normals.len() + m.texcoords.len() + m.indices.len()).sum();
    let mut out = Vec::with_capacity(64 + 4 * values + 40 * entry.meshes.len());
    let bytes = |out: &mut Vec<u8>, b: &[u8]| {
        out.extend_from_slice(&(b.len() as u64).to_le_bytes());
        out.extend_from_slice(b);
    };
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&FORMAT.to_le_bytes());
    bytes(&mut out, env!("CARGO_PKG_VERSION").as_bytes());
    out.extend_from_slice(&obj_hash.to_le_bytes());
    out.extend_from_slice(&(entry.mtls.len() as u64).to_le_bytes());
    for mtl in &entry.mtls {
        bytes(&mut out, mtl.path.as_os_str().as_bytes());
        out.extend_from_slice(&mtl.hash.to_le_bytes());
    }
    out.extend_from_slice(&(entry.meshes.len() as u64).to_le_bytes());
    for mesh in &entry.meshes {
        out.extend_from_slice(&mesh.material_id.unwrap_or(u32::MAX).to_le_bytes());
        for floats in [&mesh.positions, &mesh.normals, &mesh.texcoords] {
            out.extend_from_slice(&(floats.len() as u64).to_le_bytes());
            out.extend(floats.iter().flat_map(|v| v.to_le_bytes()));
        }
        out.extend_from_slice(&(mesh.indices.len() as u64).to_le_bytes());
        out.extend(mesh.indices.iter().flat_map(|v| v.to_le_bytes()));
    }
    let checksum = xxh3_128(&out);
    out.extend_from_slice(&checksum.to_le_bytes());
    out
}

/// The entry and OBJ hash in `bytes`, or `None` for anything but a whole, valid entry of this
/// format and version.
fn decode(bytes: &[u8]) -> Option<(Entry, u128)> {
    let (body, checksum) = bytes.split_at_checked(bytes.len().checked_sub(16)?)?;
    if xxh3_128(body) != u128::from_le_bytes(checksum.try_into().ok()?) {
        return None;
    }
    let mut r = Reader(body);
    if r.take(4)? != MAGIC || r.u32()? != FORMAT || r.bytes()? != env!("CARGO_PKG_VERSION").as_bytes() {
        return None;
    }
    let obj_hash = r.u128()?;
    let mtls = (0..r.u64()?)
        .map(|_| Some(MtlSource { path: PathBuf::from(OsString::from_vec(r.bytes()?.to_vec())), hash: r.u128()? }))
        .collect::<Option<Vec<_>>>()?;
    let meshes = (0..r.u64()?)
        .map(|_| {
            let material_id = Some(r.u32()?).filter(|&m| m != u32::MAX);
            let (positions, normals, texcoords) = (r.words(f32::from_le_bytes)?, r.words(f32::from_le_bytes)?, r.words(f32::from_le_bytes)?);
            Some(ObjMesh { positions, normals, texcoords, indices: r.words(u32::from_le_bytes)?, material_id })
        })
        .collect::<Option<Vec<_>>>()?;
    r.0.is_empty().then_some((Entry { meshes, mtls }, obj_hash))
}

/// Reads an entry front to back; every read fails (`None`) past its end.
struct Reader<'a>(&'a [u8]);

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let (head, rest) = self.0.split_at_checked(n)?;
        self.0 = rest;
        Some(head)
    }

    fn u32(&mut self) -> Option<u32> {
        Some(u32::from_le_bytes(self.take(4)?.try_into().ok()?))
    }

    fn u64(&mut self) -> Option<u64> {
        Some(u64::from_le_bytes(self.take(8)?.try_into().ok()?))
    }

    fn u128(&mut self) -> Option<u128> {
        Some(u128::from_le_bytes(self.take(16)?.try_into().ok()?))
    }

    fn bytes(&mut self) -> Option<&'a [u8]> {
        let n = usize::try_from(self.u64()?).ok()?;
        self.take(n)
    }

    /// A count, then that many 4-byte values.
    fn words<T>(&mut self, from: fn([u8; 4]) -> T) -> Option<Vec<T>> {
        let n = usize::try_from(self.u64()?).ok()?;
        let bytes = self.take(n.checked_mul(4)?)?;
        Some(bytes.chunks_exact(4).map(|c| from([c[0], c[1], c[2], c[3]])).collect())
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

    fn bits(entry: &Entry) -> Vec<u32> {
        entry.meshes.iter().flat_map(|m| m.positions.iter().chain(&m.normals).chain(&m.texcoords).map(|v| v.to_bits())).collect()
    }

    #[test]
    fn an_entry_decodes_to_what_was_encoded_bit_for_bit() {
        let (decoded, hash) = decode(&encode(42, &entry())).expect("a whole entry decodes");
        assert_eq!(hash, 42);
        assert_eq!(decoded, entry());
        // PartialEq on floats would take -0.0 for 0.0.
        assert_eq!(bits(&decoded), bits(&entry()));
    }

    #[test]
    fn a_damaged_or_truncated_entry_is_a_miss() {
        let bytes = encode(42, &entry());
        for n in 0..bytes.len() {
            assert!(decode(&bytes[..n]).is_none(), "truncated to {n} bytes");
        }
        for i in (0..bytes.len()).step_by(7) {
            let mut damaged = bytes.clone();
            damaged[i] ^= 0x10;
            assert!(decode(&damaged).is_none(), "byte {i} flipped");
        }
        // A valid checksum over a body of another format: rejected by its header alone.
        let mut other = bytes[..bytes.len() - 16].to_vec();
        other[4] ^= 1;
        let checksum = xxh3_128(&other);
        other.extend_from_slice(&checksum.to_le_bytes());
        assert!(decode(&other).is_none());
    }

    #[test]
    fn get_requires_the_recorded_obj_hash_and_path() {
        let dir = std::env::temp_dir().join(format!("fastpt-cache-test-{}", std::process::id()));
        let cache = SceneCache { dir: dir.clone(), min_bytes: 0 };
        let obj = Path::new("scenes/x.obj");
        assert_eq!(cache.get(obj, 42), None, "an empty cache");
        cache.put(obj, 42, &entry()).unwrap();
        assert_eq!(cache.get(obj, 42), Some(entry()));
        assert_eq!(cache.get(obj, 43), None, "the OBJ changed");
        assert_eq!(cache.get(Path::new("scenes/y.obj"), 42), None, "another OBJ path");
        // Putting again replaces the entry in place: one file per OBJ path, no temporaries left.
        let mut changed = entry();
        changed.meshes.pop();
        cache.put(obj, 43, &changed).unwrap();
        assert_eq!(cache.get(obj, 43), Some(changed));
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
