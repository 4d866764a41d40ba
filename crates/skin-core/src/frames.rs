//! Frame numbers on the command line and in file names.
//!
//! A frame list (`--frames`) is comma-separated items, each a frame `12`, a range `1-240`, or a
//! range with a step `1-240x4` (1, 5, 9, ...): `1,5,9-12` is 1, 5, 9, 10, 11, 12. Frames are
//! kept in the order given; a frame listed twice is an error (it would be rendered twice and
//! its outputs overwritten). `--chunk I/N` splits a list into N contiguous parts of near-equal
//! size and keeps part I (1-based): the same split in every command, so a farm's task I of N
//! renders exactly what one process rendering the whole list would render as its I-th part.
//!
//! `####` in a path stands for the zero-padded frame number (as many digits as `#`s).

use std::path::{Path, PathBuf};

/// The most frames one list may name (a typo such as `1-1000000000` would otherwise allocate).
pub const MAX_FRAMES: usize = 1_000_000;

/// Replace the run of `#` in `pattern` by `frame`, zero-padded to the run's length.
pub fn frame_path(pattern: &Path, frame: u32) -> PathBuf {
    let s = pattern.to_string_lossy();
    let Some(start) = s.find('#') else {
        return pattern.to_path_buf();
    };
    let len = s[start..].chars().take_while(|c| *c == '#').count();
    PathBuf::from(format!(
        "{}{:0width$}{}",
        &s[..start],
        frame,
        &s[start + len..],
        width = len
    ))
}

/// Whether `path` holds a `#` run for the frame number.
pub fn has_frame_pattern(path: &Path) -> bool {
    path.to_string_lossy().contains('#')
}

/// Parse a frame list (see the module comment).
pub fn parse_frame_list(s: &str) -> Result<Vec<u32>, String> {
    let bad = |why: &str| {
        format!("--frames `{s}`: {why}; expected a list such as 12, 1-240, 1-240x4 or 1,5,9-12")
    };
    let mut out: Vec<u32> = Vec::new();
    let mut seen = std::collections::HashSet::new();
    for item in s.split(',') {
        let item = item.trim();
        if item.is_empty() {
            return Err(bad("an empty item"));
        }
        let (range, step) = match item.split_once('x') {
            Some((r, st)) => {
                let st: u32 = st
                    .trim()
                    .parse()
                    .map_err(|_| bad(&format!("`{item}` has a step that is not a whole number")))?;
                if st == 0 {
                    return Err(bad(&format!("`{item}` has a step of 0")));
                }
                (r, st)
            }
            None => (item, 1),
        };
        let num = |t: &str| -> Result<u32, String> {
            t.trim()
                .parse()
                .map_err(|_| bad(&format!("`{t}` is not a frame number")))
        };
        let (a, b) = match range.split_once('-') {
            Some((a, b)) => (num(a)?, num(b)?),
            None => {
                let a = num(range)?;
                if step != 1 {
                    return Err(bad(&format!("`{item}` has a step but no range")));
                }
                (a, a)
            }
        };
        if a > b {
            return Err(bad(&format!("`{item}` runs backwards")));
        }
        let n = ((b - a) / step) as usize + 1;
        if out.len() + n > MAX_FRAMES {
            return Err(bad(&format!("more than {MAX_FRAMES} frames")));
        }
        let mut f = a;
        loop {
            if !seen.insert(f) {
                return Err(bad(&format!("frame {f} is listed twice")));
            }
            out.push(f);
            match f.checked_add(step) {
                Some(next) if next <= b => f = next,
                _ => break,
            }
        }
    }
    Ok(out)
}

/// Parse `--chunk I/N` (1 <= I <= N).
pub fn parse_chunk(s: &str) -> Result<(usize, usize), String> {
    let bad = || format!("--chunk `{s}`: expected I/N with 1 <= I <= N, e.g. 3/8");
    let (i, n) = s.split_once('/').ok_or_else(bad)?;
    let (i, n): (usize, usize) = (
        i.trim().parse().map_err(|_| bad())?,
        n.trim().parse().map_err(|_| bad())?,
    );
    if i == 0 || n == 0 || i > n {
        return Err(bad());
    }
    Ok((i, n))
}

/// Part `i` of `n` (1-based) of `frames`: contiguous, sizes differing by at most one, the
/// earlier parts the larger.
pub fn chunk(frames: &[u32], i: usize, n: usize) -> &[u32] {
    let len = frames.len();
    let (base, extra) = (len / n, len % n);
    let start = (i - 1) * base + (i - 1).min(extra);
    let size = base + usize::from(i - 1 < extra);
    &frames[start..start + size]
}

/// Parse `A-B` (or a single `A`) into an inclusive frame range. Kept for callers that need a
/// plain range; prefer [`parse_frame_list`].
pub fn parse_frames(s: &str) -> Result<(u32, u32), String> {
    let bad = || format!("--frames `{s}`: expected A-B with A <= B, e.g. 1-24");
    let (a, b) = match s.split_once('-') {
        Some((a, b)) => (
            a.trim().parse().map_err(|_| bad())?,
            b.trim().parse().map_err(|_| bad())?,
        ),
        None => {
            let a = s.trim().parse().map_err(|_| bad())?;
            (a, a)
        }
    };
    if a > b {
        return Err(bad());
    }
    Ok((a, b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_patterns_pad() {
        assert_eq!(
            frame_path(Path::new("out/head.####.glb"), 7),
            PathBuf::from("out/head.0007.glb")
        );
        assert_eq!(
            frame_path(Path::new("f#.png"), 12),
            PathBuf::from("f12.png")
        );
        assert_eq!(
            frame_path(Path::new("still.png"), 3),
            PathBuf::from("still.png")
        );
        assert_eq!(
            frame_path(Path::new("a.####.csv"), 12345),
            PathBuf::from("a.12345.csv")
        );
    }

    #[test]
    fn frame_lists_parse_as_documented() {
        assert_eq!(parse_frame_list("12"), Ok(vec![12]));
        assert_eq!(parse_frame_list("1-4"), Ok(vec![1, 2, 3, 4]));
        assert_eq!(parse_frame_list("1-12x4"), Ok(vec![1, 5, 9]));
        assert_eq!(parse_frame_list("1,5,9-12"), Ok(vec![1, 5, 9, 10, 11, 12]));
        assert_eq!(parse_frame_list("1-240x4").map(|v| v.len()), Ok(60));
        for bad in [
            "",
            "a",
            "5-1",
            "1-4x0",
            "3x2",
            "1,,2",
            "1-3,2",
            "0-4294967295",
        ] {
            assert!(parse_frame_list(bad).is_err(), "{bad}");
        }
        assert!(parse_frame_list("4294967290-4294967295").is_ok());
    }

    #[test]
    fn chunks_cover_the_list_once_in_order() {
        let frames: Vec<u32> = (1..=10).collect();
        let parts: Vec<&[u32]> = (1..=4).map(|i| chunk(&frames, i, 4)).collect();
        assert_eq!(parts, vec![&[1, 2, 3][..], &[4, 5, 6], &[7, 8], &[9, 10]]);
        assert_eq!(chunk(&frames, 1, 1), &frames[..]);
        // More parts than frames: some parts are empty, none overlap.
        let few = [7u32, 8];
        let all: Vec<u32> = (1..=5).flat_map(|i| chunk(&few, i, 5).to_vec()).collect();
        assert_eq!(all, vec![7, 8]);
        assert_eq!(parse_chunk("3/8"), Ok((3, 8)));
        for bad in ["0/4", "5/4", "x", "1/0", "1-4"] {
            assert!(parse_chunk(bad).is_err(), "{bad}");
        }
    }
}
