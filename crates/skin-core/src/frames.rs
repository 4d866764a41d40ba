//! Frame numbers on the command line and in file names: `####` in a path stands for the
//! zero-padded frame number.

use std::path::{Path, PathBuf};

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

/// Parse `A-B` (or a single `A`) into an inclusive frame range.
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
    fn frame_patterns_pad_and_ranges_parse() {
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
        assert_eq!(parse_frames("1-24"), Ok((1, 24)));
        assert_eq!(parse_frames("5"), Ok((5, 5)));
        assert!(parse_frames("9-3").is_err());
        assert!(parse_frames("a-b").is_err());
    }
}
