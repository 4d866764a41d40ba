//! Where a cache's bytes live: a read-only memory map of the file ([`Cache`]), or an owned,
//! aligned buffer ([`AlignedBuf`]) for caches made in memory.

use super::CacheView;
use crate::SkinError;
use std::path::{Path, PathBuf};

/// An owned, 16-byte-aligned copy of a cache's bytes: what a memory map gives, for caches made
/// in memory (tests, the report, benchmarks) rather than read from a file.
pub struct AlignedBuf {
    words: Vec<u128>,
    len: usize,
}

impl AlignedBuf {
    pub fn new(bytes: &[u8]) -> AlignedBuf {
        let mut words = vec![0u128; bytes.len().div_ceil(16)];
        bytemuck::cast_slice_mut::<u128, u8>(&mut words)[..bytes.len()].copy_from_slice(bytes);
        AlignedBuf {
            words,
            len: bytes.len(),
        }
    }

    pub fn bytes(&self) -> &[u8] {
        &bytemuck::cast_slice::<u128, u8>(&self.words)[..self.len]
    }

    /// The validated view; `name` stands for the file in errors.
    pub fn view(&self, name: &Path) -> Result<CacheView<'_>, SkinError> {
        CacheView::parse(self.bytes(), name)
    }
}

/// A cache file mapped into memory. The map is read-only; the pre-pass replaces files by rename,
/// so the mapped inode never changes under a reader.
pub struct Cache {
    pub path: PathBuf,
    map: memmap2::Mmap,
}

impl Cache {
    /// Maps the file. It is not read yet: [`Cache::view`] validates it (every check, CRCs
    /// included) and hands out the records. Validating here as well read and checked a head's
    /// 54 MB twice in every frame job (7.6 ms with both threads on LeePerrySmith at 512/64,
    /// and the first pass took the mapping's page faults on one).
    pub fn open(path: &Path) -> Result<Cache, SkinError> {
        let file = std::fs::File::open(path).map_err(|e| SkinError::Io {
            path: path.to_path_buf(),
            error: e,
        })?;
        // SAFETY: the map is read-only, and skin-prepass never writes a cache in place (it renames
        // a new file over the old one), so the bytes cannot change while mapped. Another program
        // truncating the file in place could still fault the reader; that is outside our contract.
        let map = unsafe { memmap2::Mmap::map(&file) }.map_err(|e| SkinError::Io {
            path: path.to_path_buf(),
            error: e,
        })?;
        Ok(Cache {
            path: path.to_path_buf(),
            map,
        })
    }

    /// The validated records. Validation (CRCs included) runs on every call: call it once per
    /// process and keep the view.
    pub fn view(&self) -> Result<CacheView<'_>, SkinError> {
        CacheView::parse(&self.map, &self.path)
    }
}
