//! Limits on what an input may make the tools allocate, checked before the allocation: a file
//! from another hand (a corrupt export, a hostile asset on a farm) gets an error that names the
//! limit and the flag that raises it, never an out-of-memory kill.
//!
//! The defaults are far above any character a studio renders (a 16-million-vertex mesh, a 4 GiB
//! file) and far below what would exhaust a render node.

/// Upper bounds on input sizes. Every binary exposes them as `--max-*` flags.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Bytes of a glTF file, a buffer, an image file, a cache (`--max-file-mb`).
    pub max_file_bytes: u64,
    /// Vertices of the whole mesh (`--max-vertices`).
    pub max_vertices: u64,
    /// Triangles of the whole mesh (`--max-triangles`).
    pub max_triangles: u64,
    /// Elements of one glTF accessor (also bounded by `max_file_bytes` through its buffer).
    pub max_accessor_elements: u64,
    /// Pixels of one texture image (`--max-image-pixels`).
    pub max_image_pixels: u64,
    /// Front probes or back rays per shading point (`--max-samples`).
    pub max_samples_per_point: u64,
    /// N of `--points texels:N` (`--max-texels`).
    pub max_texels_per_side: u64,
    /// Bytes of a cache, to write or to map (`--max-cache-mb`).
    pub max_cache_bytes: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_file_bytes: 4 << 30,
            max_vertices: 16 << 20,
            max_triangles: 32 << 20,
            max_accessor_elements: 64 << 20,
            max_image_pixels: 1 << 28,
            max_samples_per_point: 1 << 16,
            max_texels_per_side: 16384,
            max_cache_bytes: 16 << 30,
        }
    }
}

impl Limits {
    /// `Err` naming `what`, the limit and the flag that raises it when `value` exceeds `limit`.
    pub fn check(value: u64, limit: u64, what: &str, flag: &str) -> Result<(), String> {
        if value > limit {
            Err(format!(
                "{what}: {value}, more than the limit of {limit}; raise it with {flag} if this is intended"
            ))
        } else {
            Ok(())
        }
    }
}

/// The memory available now (Linux `MemAvailable`, in bytes), for warnings and choices that a
/// run's size may not fit; `None` where `/proc` does not tell.
pub fn memory_available() -> Option<u64> {
    proc_kb_field(
        &std::fs::read_to_string("/proc/meminfo").ok()?,
        "MemAvailable",
    )
}

/// This process's peak resident memory so far (Linux `VmHWM`, in bytes); `None` where `/proc`
/// does not tell.
pub fn peak_resident() -> Option<u64> {
    proc_kb_field(&std::fs::read_to_string("/proc/self/status").ok()?, "VmHWM")
}

/// The value of field `name` (`MemAvailable`, `VmHWM`) of a Linux `/proc/meminfo` or
/// `/proc/self/status` text, in bytes; `None` where it is missing or not in kB.
pub fn proc_kb_field(text: &str, name: &str) -> Option<u64> {
    let line = text.lines().find(|l| {
        l.strip_prefix(name)
            .is_some_and(|rest| rest.starts_with(':'))
    })?;
    let mut words = line[name.len() + 1..].split_whitespace();
    let kb: u64 = words.next()?.parse().ok()?;
    (words.next() == Some("kB") && words.next().is_none()).then(|| kb.saturating_mul(1024))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `/proc` fields are read by name, whole, in kB: `MemAvailable` is not `MemAvailableX`, a
    /// field missing, unparsable or in another unit is none. Mutations that fail it: matching the
    /// name as a prefix, or reading the value as bytes.
    #[test]
    fn proc_fields_are_read_by_name_in_kilobytes() {
        let meminfo = "MemTotal:       24576000 kB\nMemFree:         1000 kB\nMemAvailableX:  5 kB\nMemAvailable:   20000000 kB\nVmHWM:\t  308 kB\nOdd: 12 MB\nBad: x kB\n";
        assert_eq!(
            proc_kb_field(meminfo, "MemAvailable"),
            Some(20_000_000 * 1024)
        );
        assert_eq!(proc_kb_field(meminfo, "VmHWM"), Some(308 * 1024));
        assert_eq!(proc_kb_field(meminfo, "MemFree"), Some(1000 * 1024));
        assert_eq!(proc_kb_field(meminfo, "Odd"), None);
        assert_eq!(proc_kb_field(meminfo, "Bad"), None);
        assert_eq!(proc_kb_field(meminfo, "SwapFree"), None);
        assert_eq!(proc_kb_field("", "MemAvailable"), None);
    }
}
