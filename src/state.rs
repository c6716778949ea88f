//! Render states (`.fpst` files): a render's per-pixel sums on disk, so that shards of one
//! render (`--samples A..B`) made anywhere merge into the image one render gives, bit for bit
//! (`fastpt merge`), and so that a render can be continued (`--resume`). The sums are exact
//! (`film::ExactSum`), so merging is addition in any order.
//!
//! The layout, all integers little-endian (the README's "Render state format" repeats it):
//!
//! | offset | bytes | field |
//! |---|---|---|
//! | 0 | 8 | magic `FPSTATE` and a zero byte |
//! | 8 | 4 | format version, `VERSION` |
//! | 12 | 4 + 4 | image width, height |
//! | 20 | 4 + 4 | sample range A, B: the state holds sample indices A to B − 1 of every pixel |
//! | 28 | 8 | seed |
//! | 36 | 16 | image hash (`ImageHash`) |
//! | 52 | 4 | the sums' scale exponent e (i32): they hold radiance × 2^−e (`film::sum_exponent`) |
//! | 56 | 156 per pixel | pixels, row-major from the top left (below) |
//! | end − 8 | 8 | XXH3-64 of every byte before it |
//!
//! A pixel is its sample count (u32), the exact sums of R, G, B and then of R², G², B², each sum
//! 24 bytes (`film::ExactSum`: a 192-bit two's complement integer in units of 2^-64, low limb
//! first); then the rays its samples traced (u64).

use crate::error::Error;
use crate::film::{Accumulator, Buffer, ExactSum, PixelSums, SUM_EXPONENT_LIMIT};
use crate::scene::Source;
use std::io::Read;
use std::ops::Range;
use std::path::Path;
use xxhash_rust::xxh3::{xxh3_64, Xxh3Default};

pub const MAGIC: [u8; 8] = *b"FPSTATE\0";
/// The format version this fastpt writes and reads; any other is refused, never guessed at.
pub const VERSION: u32 = 4;
const HEADER_BYTES: usize = 56;
const BUFFER_BYTES: usize = 4 + 6 * 24;
const PIXEL_BYTES: usize = BUFFER_BYTES + 8;
const CHECKSUM_BYTES: usize = 8;

/// What a state's samples are of: its image, its sample range and what made it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Header {
    pub width: u32,
    pub height: u32,
    pub samples: Range<u32>,
    pub seed: u64,
    /// `ImageHash` of everything else that changes the image.
    pub hash: u128,
    /// The exact sums' scale (`film::sum_exponent`), a function of the scene.
    pub exponent: i32,
}

impl Header {
    fn file_bytes(&self) -> u64 {
        HEADER_BYTES as u64 + PIXEL_BYTES as u64 * self.width as u64 * self.height as u64 + CHECKSUM_BYTES as u64
    }
}

/// The checksum of a state whose other bytes are `body`, against truncation and corruption
/// (the fuzz target sets it too): XXH3-64, where FNV-1a 64 took about 0.17 s of a 0.7 s merge
/// of two 57 MB parts.
pub(crate) fn checksum(body: &[u8]) -> u64 {
    xxh3_64(body)
}

/// XXH3-128 over fastpt's build id, the contents of every scene file and a description of
/// the resolved camera, lights and settings: two renders with the same hash, seed and size
/// draw the same samples, so their states may be merged. Each file enters by the XXH3-128 the
/// loader took of the bytes it read (`scene::Source`): the image hash describes what was
/// rendered even if a file changes during the render, and a shard reads no file twice.
pub struct ImageHash(Xxh3Default);

impl ImageHash {
    pub fn new() -> ImageHash {
        ImageHash(Xxh3Default::new())
    }

    /// Adds `bytes`, prefixed by their length so that no two sequences of parts collide.
    pub fn update(&mut self, bytes: &[u8]) {
        self.0.update(&(bytes.len() as u64).to_le_bytes());
        self.0.update(bytes);
    }

    /// Adds the contents of each file, by their hash; not their paths.
    pub fn update_sources(&mut self, sources: &[Source]) {
        for source in sources {
            self.update(&source.hash.to_le_bytes());
        }
    }

    pub fn finish(&self) -> u128 {
        self.0.digest128()
    }
}

impl Default for ImageHash {
    fn default() -> Self {
        ImageHash::new()
    }
}

/// Writes `film`'s sums with `header` to `path` atomically. Every pixel must hold exactly
/// the header's samples.
pub fn write(path: &Path, header: &Header, film: &Accumulator) -> Result<(), Error> {
    assert_eq!((film.width, film.height), (header.width, header.height), "the header describes the film");
    let mut bytes = Vec::with_capacity(header.file_bytes() as usize);
    bytes.extend_from_slice(&MAGIC);
    for v in [VERSION, header.width, header.height, header.samples.start, header.samples.end] {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    bytes.extend_from_slice(&header.seed.to_le_bytes());
    bytes.extend_from_slice(&header.hash.to_le_bytes());
    bytes.extend_from_slice(&header.exponent.to_le_bytes());
    for p in &film.pixels {
        bytes.extend_from_slice(&p.samples.count.to_le_bytes());
        for sum in p.samples.sum.iter().chain(&p.samples.sum_sq) {
            sum.0.iter().for_each(|limb| bytes.extend_from_slice(&limb.to_le_bytes()));
        }
        bytes.extend_from_slice(&p.rays.to_le_bytes());
    }
    let sum = checksum(&bytes);
    bytes.extend_from_slice(&sum.to_le_bytes());
    debug_assert_eq!(bytes.len() as u64, header.file_bytes());
    crate::film::write_atomically(path, |temp| std::fs::write(temp, &bytes).map_err(|e| e.to_string()))
}

fn u32_at(bytes: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes"))
}

fn u64_at(bytes: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(bytes[at..at + 8].try_into().expect("8 bytes"))
}

/// Parses and checks a header, against the file's length too.
fn parse_header(path: &Path, bytes: &[u8], file_len: u64) -> Result<Header, Error> {
    let bad = |problem: String| Err(Error::at(path, problem));
    if bytes.len() < MAGIC.len() || bytes[..MAGIC.len()] != MAGIC {
        return bad("not a fastpt render state (no FPSTATE magic)".into());
    }
    if bytes.len() < 12 {
        return bad(format!("truncated render state: {file_len} bytes, shorter than its header"));
    }
    let version = u32_at(bytes, 8);
    if version != VERSION {
        return bad(format!(
            "render state format version {version}, but this fastpt reads version {VERSION} only: render it again with this version"
        ));
    }
    if bytes.len() < HEADER_BYTES {
        return bad(format!("truncated render state: {file_len} bytes, shorter than its header"));
    }
    let header = Header {
        width: u32_at(bytes, 12),
        height: u32_at(bytes, 16),
        samples: u32_at(bytes, 20)..u32_at(bytes, 24),
        seed: u64_at(bytes, 28),
        hash: u128::from_le_bytes(bytes[36..52].try_into().expect("16 bytes")),
        exponent: u32_at(bytes, 52) as i32,
    };
    if header.width == 0 || header.height == 0 || header.width as u64 * header.height as u64 > crate::cli::MAX_PIXELS {
        return bad(format!("corrupt render state: image size {}x{}", header.width, header.height));
    }
    if header.samples.is_empty() {
        return bad(format!("corrupt render state: empty sample range {}..{}", header.samples.start, header.samples.end));
    }
    if !(-SUM_EXPONENT_LIMIT..=SUM_EXPONENT_LIMIT).contains(&header.exponent) {
        return bad(format!("corrupt render state: sum scale exponent {}, beyond ±{SUM_EXPONENT_LIMIT}", header.exponent));
    }
    let expected = header.file_bytes();
    if file_len < expected {
        return bad(format!("truncated render state: {file_len} bytes of {expected}"));
    }
    if file_len > expected {
        return bad(format!("corrupt render state: {file_len} bytes, {expected} expected for {}x{}", header.width, header.height));
    }
    Ok(header)
}

fn open(path: &Path) -> Result<(std::fs::File, u64), Error> {
    let file = std::fs::File::open(path).map_err(|e| Error::at(path, format!("cannot read render state: {e}")))?;
    let len = file.metadata().map_err(|e| Error::at(path, format!("cannot read render state: {e}")))?.len();
    Ok((file, len))
}

fn read_up_to(path: &Path, file: &mut std::fs::File, len: usize) -> Result<Vec<u8>, Error> {
    let mut bytes = Vec::with_capacity(len);
    file.take(len as u64).read_to_end(&mut bytes).map_err(|e| Error::at(path, format!("cannot read render state: {e}")))?;
    Ok(bytes)
}

/// Reads and checks the header of the state at `path` (and that the file has the length it
/// implies), without reading its pixels.
pub fn read_header(path: &Path) -> Result<Header, Error> {
    let (mut file, len) = open(path)?;
    parse_header(path, &read_up_to(path, &mut file, HEADER_BYTES)?, len)
}

/// Reads the state at `path`, checking everything: magic, version, size, length, checksum
/// and that every pixel holds exactly the header's samples. Nothing is allocated before the
/// file's length has been checked against the header.
pub fn read(path: &Path) -> Result<(Header, Accumulator), Error> {
    let (mut file, len) = open(path)?;
    let head = read_up_to(path, &mut file, HEADER_BYTES)?;
    let header = parse_header(path, &head, len)?;
    let mut bytes = head;
    bytes.extend(read_up_to(path, &mut file, (len - HEADER_BYTES as u64) as usize)?);
    if bytes.len() as u64 != len {
        return Err(Error::at(path, format!("truncated render state: {} bytes read of {len}", bytes.len())));
    }
    let (body, stored) = bytes.split_at(bytes.len() - CHECKSUM_BYTES);
    if checksum(body) != u64::from_le_bytes(stored.try_into().expect("8 bytes")) {
        return Err(Error::at(path, "corrupt render state: checksum mismatch"));
    }
    let count = header.samples.len() as u32;
    let mut film = Accumulator::new(header.width, header.height).with_exponent(header.exponent);
    for (i, (p, record)) in film.pixels.iter_mut().zip(body[HEADER_BYTES..].chunks_exact(PIXEL_BYTES)).enumerate() {
        let buffer = |at: usize| Buffer {
            count: u32_at(record, at),
            sum: std::array::from_fn(|c| exact_at(record, at + 4 + 24 * c)),
            sum_sq: std::array::from_fn(|c| exact_at(record, at + 4 + 72 + 24 * c)),
            exponent: header.exponent,
            ..Buffer::default()
        };
        *p = PixelSums { first: header.samples.start, samples: buffer(0), rays: u64_at(record, BUFFER_BYTES) };
        // Each sample traces fewer than 2^32 rays (`PixelSums::add`), so sums of disjoint
        // sample ranges, which together hold fewer than 2^32 samples, cannot overflow.
        if p.rays > count as u64 * u32::MAX as u64 {
            let (x, y) = (i % header.width as usize, i / header.width as usize);
            return Err(Error::at(path, format!("corrupt render state: pixel ({x}, {y}) traced {} rays in {count} samples", p.rays)));
        }
        if p.samples.count != count {
            let (x, y) = (i % header.width as usize, i / header.width as usize);
            return Err(Error::at(
                path,
                format!(
                    "corrupt render state: pixel ({x}, {y}) holds {} samples, not the {count} of samples {}..{}",
                    p.samples.count, header.samples.start, header.samples.end
                ),
            ));
        }
    }
    Ok((header, film))
}

fn exact_at(record: &[u8], at: usize) -> ExactSum {
    ExactSum(std::array::from_fn(|limb| u64_at(record, at + 8 * limb)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3A;

    fn film(first: u32, samples: u32) -> Accumulator {
        let mut film = Accumulator::new(3, 2);
        for (i, p) in film.pixels.iter_mut().enumerate() {
            p.first = first;
            for s in 0..samples {
                p.add(Vec3A::new(i as f32 * 0.3 + s as f32, 1e-9 * s as f32, 7.0e5), 3);
            }
        }
        film
    }

    #[test]
    fn a_state_round_trips_and_any_damage_is_refused() {
        let dir = std::env::temp_dir().join(format!("fastpt-state-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("a.fpst");
        let header = Header { width: 3, height: 2, samples: 5..12, seed: 9, hash: 0x0123_4567_89ab_cdef_0011_2233_4455_6677, exponent: 0 };
        let original = film(5, 7);
        write(&path, &header, &original).unwrap();
        let (read_header, read_film) = read(&path).unwrap();
        assert_eq!(read_header, header);
        // The sums the state keeps; cubes and fourth powers (adaptive sampling's) it does not.
        for (a, b) in original.pixels.iter().zip(&read_film.pixels) {
            assert_eq!(
                (a.first, a.rays, a.samples.count, a.samples.sum, a.samples.sum_sq),
                (b.first, b.rays, b.samples.count, b.samples.sum, b.samples.sum_sq)
            );
        }
        let good = std::fs::read(&path).unwrap();
        let damaged = dir.join("b.fpst");
        let refusal = |bytes: &[u8]| {
            std::fs::write(&damaged, bytes).unwrap();
            read(&damaged).expect_err("damaged states are refused").to_string()
        };
        assert!(refusal(&good[..good.len() - 1]).contains("truncated render state"));
        assert!(refusal(&good[..30]).contains("truncated render state"));
        assert!(refusal(&[good.as_slice(), b"x"].concat()).contains("expected for 3x2"));
        let mut flipped = good.clone();
        flipped[HEADER_BYTES + 40] ^= 1;
        assert!(refusal(&flipped).contains("checksum mismatch"));
        let mut version = good.clone();
        version[8] = 1;
        assert!(refusal(&version).contains("format version 1, but this fastpt reads version 4"));
        assert!(refusal(b"P6 3 2 255").contains("not a fastpt render state"));
        // A huge size in the header is refused from the header, before anything is allocated.
        let mut huge = good.clone();
        huge[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(refusal(&huge).contains("image size 4294967295x2"));
        huge[12..16].copy_from_slice(&4096u32.to_le_bytes());
        assert!(refusal(&huge).contains("truncated render state"), "a size the file is too short for");
        // The size limit is the CLI's: MAX_PIXELS itself is a size, one pixel more is not.
        huge[12..16].copy_from_slice(&((crate::cli::MAX_PIXELS / 2) as u32).to_le_bytes());
        assert!(refusal(&huge).contains("truncated render state"), "{}", refusal(&huge));
        huge[12..16].copy_from_slice(&((crate::cli::MAX_PIXELS / 2 + 1) as u32).to_le_bytes());
        assert!(refusal(&huge).contains("image size 16777217x2"), "{}", refusal(&huge));
        assert!(refusal(&MAGIC).contains("truncated render state: 8 bytes"), "the magic alone");
        // `good` with its body edited and the checksum made valid again, so that the check
        // behind the checksum is what refuses it.
        let resealed = |edit: &dyn Fn(&mut Vec<u8>)| {
            let mut body = good[..good.len() - CHECKSUM_BYTES].to_vec();
            edit(&mut body);
            let sum = checksum(&body);
            [body, sum.to_le_bytes().to_vec()].concat()
        };
        // A pixel whose count disagrees with the header.
        let miscounted = resealed(&|body| body[HEADER_BYTES + PIXEL_BYTES] += 1);
        assert!(refusal(&miscounted).contains("pixel (1, 0) holds 8 samples, not the 7 of samples 5..12"), "{}", refusal(&miscounted));
        // Rays: at most 2^32 − 1 per sample, which a pixel may reach exactly.
        let with_rays = |rays: u64| {
            let at = HEADER_BYTES + 2 * PIXEL_BYTES + BUFFER_BYTES;
            resealed(&|body| body[at..at + 8].copy_from_slice(&rays.to_le_bytes()))
        };
        std::fs::write(&damaged, with_rays(7 * u32::MAX as u64)).unwrap();
        assert_eq!(read(&damaged).unwrap().1.pixels[2].rays, 7 * u32::MAX as u64, "the most rays 7 samples can trace");
        assert!(refusal(&with_rays(7 * u32::MAX as u64 + 1)).contains("pixel (2, 0) traced 30064771066 rays in 7 samples"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
    #[test]
    fn the_image_hash_follows_each_files_hash_and_their_order_not_their_paths() {
        let source = |path: &str, hash| Source { path: std::path::PathBuf::from(path), hash };
        let hash = |sources: &[Source]| {
            let mut h = ImageHash::new();
            h.update_sources(sources);
            h.finish()
        };
        let (a, b) = (source("a.obj", 1 << 100), source("b.mtl", 7));
        assert_eq!(hash(&[a.clone(), b.clone()]), hash(&[source("elsewhere/copy.obj", 1 << 100), b.clone()]), "contents, not paths");
        assert_ne!(hash(&[a.clone(), b.clone()]), hash(&[source("a.obj", (1 << 100) + 1), b.clone()]), "the lowest bit of a hash");
        assert_ne!(hash(&[a.clone(), b.clone()]), hash(&[b.clone(), a.clone()]), "the files' order");
        assert_ne!(hash(std::slice::from_ref(&a)), hash(&[a, b]), "a file more");
    }
}
