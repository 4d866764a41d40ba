//! The glTF container: a `.glb` (a JSON chunk and a BIN chunk) or a `.gltf` (JSON) with its
//! buffers, read with every length checked before anything is allocated from it.
//!
//! Buffers come from the GLB's BIN chunk, from `data:` URIs (base64, size-checked against
//! `byteLength` before decoding) or from files beside the asset. An external URI must stay inside
//! the asset's folder: an absolute path, a scheme, or a `..` that climbs out (also through a
//! symbolic link) is refused, naming the URI, so a file from another hand cannot make the tools
//! read `/etc/passwd`.

use crate::limits::Limits;
use crate::SkinError;
use base64::Engine;
use gltf::json;
use std::path::{Component, Path, PathBuf};

const GLB_MAGIC: &[u8; 4] = b"glTF";
const CHUNK_JSON: u32 = 0x4E4F_534A;
const CHUNK_BIN: u32 = 0x004E_4942;

/// A parsed glTF document and its buffers' bytes.
pub struct Container {
    pub path: PathBuf,
    pub root: json::Root,
    /// Bytes of each buffer; None for a buffer that holds no data (an EXT_meshopt_compression
    /// fallback buffer, whose views are all compressed elsewhere).
    pub buffers: Vec<Option<Vec<u8>>>,
}

pub(crate) fn gltf_err(path: &Path, message: impl Into<String>) -> SkinError {
    SkinError::Gltf {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

fn u32_at(b: &[u8], o: usize) -> Option<u32> {
    Some(u32::from_le_bytes(b.get(o..o + 4)?.try_into().ok()?))
}

/// Split a .glb into its JSON and BIN chunks (None for a .gltf, whose bytes are the JSON).
fn split_glb<'a>(path: &Path, bytes: &'a [u8]) -> Result<(&'a [u8], Option<&'a [u8]>), SkinError> {
    if bytes.len() < 4 || &bytes[..4] != GLB_MAGIC {
        return Ok((bytes, None));
    }
    let bad = |m: &str| {
        gltf_err(
            path,
            format!("{m}: the .glb is truncated or corrupt; re-export it"),
        )
    };
    let version = u32_at(bytes, 4).ok_or_else(|| bad("no GLB header"))?;
    if version != 2 {
        return Err(gltf_err(
            path,
            format!("GLB container version {version}; only glTF 2.0 (.glb version 2) is read"),
        ));
    }
    let total = u32_at(bytes, 8).ok_or_else(|| bad("no GLB length"))? as usize;
    if total > bytes.len() || total < 20 {
        return Err(bad(&format!(
            "the header says {total} bytes, the file has {}",
            bytes.len()
        )));
    }
    let bytes = &bytes[..total];
    let jlen = u32_at(bytes, 12).ok_or_else(|| bad("no JSON chunk"))? as usize;
    if u32_at(bytes, 16) != Some(CHUNK_JSON) {
        return Err(bad("the first chunk is not JSON"));
    }
    let json = bytes
        .get(20..20usize.saturating_add(jlen))
        .ok_or_else(|| bad("the JSON chunk runs past the end"))?;
    let mut at = (20 + jlen).div_ceil(4) * 4;
    let mut bin = None;
    while at + 8 <= bytes.len() {
        let len = u32_at(bytes, at).unwrap_or(0) as usize;
        let kind = u32_at(bytes, at + 4).unwrap_or(0);
        let data = bytes
            .get(at + 8..(at + 8).saturating_add(len))
            .ok_or_else(|| bad("a chunk runs past the end"))?;
        if kind == CHUNK_BIN && bin.is_none() {
            bin = Some(data);
        }
        at = (at + 8 + len).div_ceil(4) * 4;
    }
    Ok((json, bin))
}

/// Decode `%XX` escapes of a URI (glTF URIs are RFC 3986 references).
fn percent_decode(uri: &str) -> Option<String> {
    let b = uri.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' {
            let hex = std::str::from_utf8(b.get(i + 1..i + 3)?).ok()?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    String::from_utf8(out).ok()
}

/// The file an external URI names, confined to `dir` (the asset's folder).
pub(crate) fn confined_path(
    path: &Path,
    dir: &Path,
    uri: &str,
    what: &str,
) -> Result<PathBuf, SkinError> {
    let refuse = |why: &str| {
        gltf_err(
            path,
            format!("{what} uri `{uri}` {why}; keep external files in the asset's folder (or embed them in a .glb)"),
        )
    };
    let decoded = percent_decode(uri).ok_or_else(|| refuse("is not a valid URI"))?;
    if let Some(colon) = decoded.find(':') {
        if !decoded[..colon].contains('/') {
            return Err(refuse(
                "has a scheme; only relative paths and data: URIs are read",
            ));
        }
    }
    if decoded.starts_with('/') || decoded.starts_with('\\') {
        return Err(refuse(
            "is an absolute path, which leaves the asset's folder",
        ));
    }
    let mut rel = PathBuf::new();
    let mut depth = 0usize;
    for part in decoded.split(['/', '\\']) {
        match part {
            "" | "." => {}
            ".." => {
                if depth == 0 {
                    return Err(refuse("leaves the asset's folder"));
                }
                depth -= 1;
                rel.pop();
            }
            p => {
                depth += 1;
                rel.push(p);
            }
        }
    }
    if rel.components().any(|c| !matches!(c, Component::Normal(_))) {
        return Err(refuse("leaves the asset's folder"));
    }
    let full = dir.join(&rel);
    // A symbolic link inside the folder may still point out of it.
    if let (Ok(real), Ok(real_dir)) = (full.canonicalize(), dir.canonicalize()) {
        if !real.starts_with(&real_dir) {
            return Err(refuse(
                "resolves (through a link) outside the asset's folder",
            ));
        }
    }
    Ok(full)
}

/// Bytes of a `data:` URI whose decoded size must be `expect` bytes at least and at most
/// `limit`: the size is checked from the encoded length before anything is decoded.
pub(crate) fn data_uri(
    path: &Path,
    uri: &str,
    what: &str,
    limit: u64,
) -> Result<Vec<u8>, SkinError> {
    let bad = |m: String| gltf_err(path, format!("{what}: {m}"));
    let rest = &uri[5..];
    let (meta, payload) = rest
        .split_once(',')
        .ok_or_else(|| bad("a data: URI without a comma".into()))?;
    if !meta.ends_with(";base64") {
        return Err(bad(
            "a data: URI that is not base64; embed binary data as base64".into(),
        ));
    }
    let payload = payload.trim_end();
    let pad = payload.bytes().rev().take_while(|&b| b == b'=').count() as u64;
    let decoded_max = (payload.len() as u64).div_ceil(4) * 3 - pad.min(2);
    if decoded_max > limit.saturating_add(3) {
        return Err(bad(format!(
            "a data: URI of up to {decoded_max} bytes, more than the {limit} the item declares"
        )));
    }
    base64::engine::general_purpose::STANDARD
        .decode(payload)
        .map_err(|e| bad(format!("a data: URI that is not valid base64 ({e})")))
}

/// Read a file of at most `limit` bytes, checking the size before reading.
pub(crate) fn read_limited(
    path: &Path,
    file: &Path,
    limit: u64,
    flag: &str,
) -> Result<Vec<u8>, SkinError> {
    let io = |e: std::io::Error| SkinError::Io {
        path: file.to_path_buf(),
        error: e,
    };
    let len = std::fs::metadata(file).map_err(io)?.len();
    if len > limit {
        return Err(gltf_err(
            path,
            format!(
                "{} is {len} bytes, more than the limit of {limit}; raise it with {flag} if the file is genuine",
                file.display()
            ),
        ));
    }
    std::fs::read(file).map_err(io)
}

impl Container {
    /// Read and parse `path` (.glb or .gltf) and load every buffer.
    pub fn open(path: &Path, limits: &Limits) -> Result<Container, SkinError> {
        let bytes = read_limited(path, path, limits.max_file_bytes, "--max-file-mb")?;
        Container::from_bytes(path, &bytes, limits)
    }

    /// Parse bytes that came from `path` (which names the file in errors and anchors URIs).
    pub fn from_bytes(path: &Path, bytes: &[u8], limits: &Limits) -> Result<Container, SkinError> {
        let (json_bytes, bin) = split_glb(path, bytes)?;
        let root = json::Root::from_slice(json_bytes)
            .map_err(|e| gltf_err(path, format!("not valid glTF 2.0 JSON: {e}")))?;
        if root.asset.version.split('.').next() != Some("2") {
            return Err(gltf_err(
                path,
                format!(
                    "asset version {}; only glTF 2.0 is read",
                    root.asset.version
                ),
            ));
        }
        const KNOWN: [&str; 6] = [
            "KHR_mesh_quantization",
            "EXT_meshopt_compression",
            "KHR_lights_punctual",
            "KHR_texture_transform",
            "KHR_materials_emissive_strength",
            "KHR_texture_basisu",
        ];
        for ext in &root.extensions_required {
            if !KNOWN.contains(&ext.as_str()) {
                return Err(gltf_err(
                    path,
                    format!("requires the extension {ext}, which this program cannot read; re-export the asset without it"),
                ));
            }
        }
        let dir = path.parent().unwrap_or(Path::new("."));
        let mut buffers = Vec::with_capacity(root.buffers.len());
        for (i, b) in root.buffers.iter().enumerate() {
            let len = b.byte_length.0;
            let what = format!("buffer {i}");
            if len > limits.max_file_bytes {
                return Err(gltf_err(
                    path,
                    format!("{what} declares {len} bytes, more than the limit of {}; raise it with --max-file-mb if the asset is genuine", limits.max_file_bytes),
                ));
            }
            let fallback = b
                .extensions
                .as_ref()
                .and_then(|e| e.others.get("EXT_meshopt_compression"))
                .and_then(|v| v.get("fallback"))
                .and_then(|v| v.as_bool())
                .unwrap_or(false);
            let data = match b.uri.as_deref() {
                None if i == 0 && bin.is_some() => bin.map(|b| b.to_vec()),
                None if fallback => None,
                None => {
                    return Err(gltf_err(
                        path,
                        format!("{what} has no uri and there is no GLB binary chunk for it"),
                    ))
                }
                Some(uri) if uri.starts_with("data:") => Some(data_uri(path, uri, &what, len)?),
                Some(uri) => {
                    let file = confined_path(path, dir, uri, &what)?;
                    Some(read_limited(
                        path,
                        &file,
                        limits.max_file_bytes,
                        "--max-file-mb",
                    )?)
                }
            };
            if let Some(d) = &data {
                if (d.len() as u64) < len {
                    return Err(gltf_err(
                        path,
                        format!(
                            "{what} holds {} bytes but declares byteLength {len}: truncated",
                            d.len()
                        ),
                    ));
                }
            }
            buffers.push(data);
        }
        Ok(Container {
            path: path.to_path_buf(),
            root,
            buffers,
        })
    }

    pub(crate) fn err(&self, message: impl Into<String>) -> SkinError {
        gltf_err(&self.path, message)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uris_stay_in_the_folder() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.gltf");
        for bad in [
            "../../../etc/passwd",
            "/etc/passwd",
            "sub/../../x.bin",
            "file:///etc/passwd",
            "http://example.com/x.bin",
            "%2e%2e/x.bin",
            "..\\x.bin",
        ] {
            let e = confined_path(&p, dir.path(), bad, "buffer 0")
                .unwrap_err()
                .to_string();
            assert!(e.contains(bad), "{bad}: {e}");
        }
        for good in ["x.bin", "sub/x.bin", "sub/../x.bin", "./x%20y.bin"] {
            assert!(
                confined_path(&p, dir.path(), good, "buffer 0").is_ok(),
                "{good}"
            );
        }
    }

    #[test]
    fn data_uris_are_size_checked_before_decoding() {
        let p = Path::new("a.gltf");
        let ok = data_uri(
            p,
            "data:application/octet-stream;base64,AAECAw==",
            "buffer 0",
            4,
        )
        .unwrap();
        assert_eq!(ok, vec![0, 1, 2, 3]);
        let big = format!("data:application/octet-stream;base64,{}", "A".repeat(4000));
        let e = data_uri(p, &big, "buffer 0", 16).unwrap_err().to_string();
        assert!(e.contains("more than the 16"), "{e}");
        assert!(data_uri(p, "data:text/plain,hello", "buffer 0", 16).is_err());
    }

    #[test]
    fn truncated_glb_is_refused() {
        let p = Path::new("a.glb");
        let mut b = b"glTF".to_vec();
        b.extend_from_slice(&2u32.to_le_bytes());
        b.extend_from_slice(&1000u32.to_le_bytes());
        assert!(split_glb(p, &b).is_err());
    }
}
