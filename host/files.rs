//! Files raywave reads and keeps: input files read whole but only if they are regular
//! files (a FIFO or `/dev/zero` would block or fill memory), and the self-verifying
//! envelope of the on-disk caches (SPIR-V and pipeline cache).
//!
//! Envelope layout: an 8-byte magic naming the kind of file, the data's length (u64 LE),
//! its FNV-1a hash (u64 LE), the key the file belongs to (its length fixed by the kind,
//! empty for some), then the data. A file is used only when all of these agree, so a
//! truncated, overwritten or misplaced file is rejected (and rewritten by its owner)
//! instead of reaching the driver.

use crate::error::{Error, Result};
use std::io::Read;
use std::path::Path;

/// FNV-1a, 64 bits (a checksum against truncation and corruption, and a stable cache
/// key; not for security).
pub(crate) fn fnv1a(bytes: &[u8]) -> u64 {
    fnv1a_continue(FNV_OFFSET, bytes)
}

/// FNV-1a of several byte strings, each followed by a separator byte so that moving bytes
/// from one part to the next changes the hash.
pub(crate) fn fnv1a_parts(parts: &[&[u8]]) -> u64 {
    parts.iter().fold(FNV_OFFSET, |h, p| fnv1a_continue(fnv1a_continue(h, p), &[0xff]))
}

const FNV_OFFSET: u64 = 0xcbf29ce484222325;

/// FNV-1a of text written into it (`write!`), without holding the text: the key of a
/// render's parts hashes a scene's `Debug` form this way.
pub(crate) struct Fnv(pub u64);

impl Default for Fnv {
    fn default() -> Fnv {
        Fnv(FNV_OFFSET)
    }
}

impl std::fmt::Write for Fnv {
    fn write_str(&mut self, s: &str) -> std::fmt::Result {
        self.0 = fnv1a_continue(self.0, s.as_bytes());
        Ok(())
    }
}

fn fnv1a_continue(h: u64, bytes: &[u8]) -> u64 {
    bytes.iter().fold(h, |h, &b| (h ^ b as u64).wrapping_mul(0x100000001b3))
}

/// The fixed part of an envelope: magic, length, hash (the key follows).
pub(crate) const ENVELOPE: usize = 24;

/// `data` in an envelope of kind `magic` for `key`.
pub(crate) fn seal(magic: &[u8; 8], key: &[u8], data: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(ENVELOPE + key.len() + data.len());
    out.extend_from_slice(magic);
    out.extend_from_slice(&(data.len() as u64).to_le_bytes());
    out.extend_from_slice(&fnv1a(data).to_le_bytes());
    out.extend_from_slice(key);
    out.extend_from_slice(data);
    out
}

/// The data of an envelope of kind `magic` made for `key`, or why the file is unusable.
pub(crate) fn unseal<'a>(file: &'a [u8], magic: &[u8; 8], key: &[u8]) -> std::result::Result<&'a [u8], &'static str> {
    if file.len() < ENVELOPE + key.len() || &file[..8] != magic {
        return Err("not a raywave cache file of this kind");
    }
    let word64 = |at: usize| u64::from_le_bytes(file[at..at + 8].try_into().expect("8 bytes"));
    if &file[ENVELOPE..ENVELOPE + key.len()] != key {
        return Err("made for another key (a file moved or copied over another)");
    }
    let data = &file[ENVELOPE + key.len()..];
    if word64(8) != data.len() as u64 {
        return Err("data length does not match (truncated file?)");
    }
    if word64(16) != fnv1a(data) {
        return Err("checksum does not match (corrupt file)");
    }
    Ok(data)
}

/// Read a whole input file (`what` names it in errors, e.g. "ray file"): only a regular
/// file (a FIFO would block, a device such as /dev/zero never ends), and never more bytes
/// than its size when opened.
pub fn read_input(path: &Path, what: &str) -> Result<Vec<u8>> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    check_regular(path, what, &meta)?;
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let meta = file.metadata().map_err(|e| Error::io(path, e))?;
    check_regular(path, what, &meta)?; // replaced between the two looks
    let len = meta.len();
    let mut bytes = Vec::with_capacity(usize::try_from(len).unwrap_or(0));
    file.take(len).read_to_end(&mut bytes).map_err(|e| Error::io(path, e))?;
    Ok(bytes)
}

fn check_regular(path: &Path, what: &str, meta: &std::fs::Metadata) -> Result<()> {
    if meta.is_file() {
        return Ok(());
    }
    let kind = file_kind(meta);
    Err(Error::Invalid(format!("{}: the {what} is {kind}, not a regular file: give a file", path.display())))
}

/// What a file that is not a regular file is, for messages.
fn file_kind(meta: &std::fs::Metadata) -> &'static str {
    let t = meta.file_type();
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_fifo() {
            return "a FIFO (named pipe)";
        }
        if t.is_char_device() || t.is_block_device() {
            return "a device";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    if t.is_dir() {
        "a directory"
    } else {
        "not a regular file"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a_matches_the_reference_values() {
        // The FNV test vectors (draft-eastlake-fnv): "" and "a".
        assert_eq!(fnv1a(b""), 0xcbf29ce484222325);
        assert_eq!(fnv1a(b"a"), 0xaf63dc4c8601ec8c);
        assert_ne!(fnv1a_parts(&[b"ab", b"c"]), fnv1a_parts(&[b"a", b"bc"]));
    }

    #[test]
    fn an_envelope_opens_only_whole_and_for_its_key() {
        let (magic, key) = (b"RWTEST01", 7u64.to_le_bytes());
        let good = seal(magic, &key, b"some data bytes");
        assert_eq!(unseal(&good, magic, &key), Ok(&b"some data bytes"[..]));
        assert!(unseal(&good, b"RWTEST02", &key).is_err(), "another kind");
        assert!(unseal(&good, magic, &8u64.to_le_bytes()).unwrap_err().contains("another key"));
        assert!(unseal(&good[..good.len() - 1], magic, &key).unwrap_err().contains("length"));
        let mut longer = good.clone();
        longer.push(0);
        assert!(unseal(&longer, magic, &key).unwrap_err().contains("length"));
        let mut flipped = good.clone();
        flipped[ENVELOPE + 8 + 3] ^= 1;
        assert!(unseal(&flipped, magic, &key).unwrap_err().contains("checksum"));
        let garbage = vec![0x5a; good.len()];
        assert!(unseal(&garbage, magic, &key).is_err());
        assert!(unseal(b"", magic, &key).is_err() && unseal(&good[..ENVELOPE], magic, &key).is_err());
        // An empty key: magic, length, hash, data.
        assert_eq!(unseal(&seal(magic, &[], b"x"), magic, &[]), Ok(&b"x"[..]));
    }

    #[test]
    fn inputs_must_be_regular_files() {
        let e = read_input(Path::new("/dev/zero"), "ray file").unwrap_err().to_string();
        assert_eq!(e, "/dev/zero: the ray file is a device, not a regular file: give a file");
        let e = read_input(Path::new("/"), "mesh").unwrap_err().to_string();
        assert!(e.contains("is a directory"), "{e}");
        assert!(matches!(read_input(Path::new("/nonexistent/r.csv"), "ray file"), Err(Error::Io { .. })));
        let path = std::env::temp_dir().join(format!("raywave-files-{}.txt", std::process::id()));
        std::fs::write(&path, b"0,0,0,0,0,1\n").unwrap();
        assert_eq!(read_input(&path, "ray file").unwrap(), b"0,0,0,0,0,1\n");
        std::fs::remove_file(&path).unwrap();
    }
}
