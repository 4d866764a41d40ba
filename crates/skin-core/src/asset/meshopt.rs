//! EXT_meshopt_compression: a buffer view whose bytes are stored compressed in another buffer
//! (the view's own buffer is often a data-less fallback). The decoders are meshoptimizer's, through
//! the `meshopt` crate; they are safe on untrusted input but assert on parameters the extension
//! forbids, so every parameter is checked here first (stride, count, mode and filter pairings)
//! and a bad one is an error naming the view.

use super::container::Container;
use crate::limits::Limits;
use crate::SkinError;
use gltf::json;

/// The decompressed bytes of view `index`, or None when it is not compressed.
pub fn decode_view(
    c: &Container,
    index: usize,
    view: &json::buffer::View,
    limits: &Limits,
) -> Result<Option<Vec<u8>>, SkinError> {
    let Some(ext) = view
        .extensions
        .as_ref()
        .and_then(|e| e.others.get("EXT_meshopt_compression"))
    else {
        return Ok(None);
    };
    let what = format!("buffer view {index} (EXT_meshopt_compression)");
    let bad = |m: String| c.err(format!("{what}: {m}"));
    let field = |k: &str| ext.get(k).and_then(|v| v.as_u64());
    let buffer = field("buffer").ok_or_else(|| bad("no `buffer`".into()))? as usize;
    let offset = field("byteOffset").unwrap_or(0) as usize;
    let length = field("byteLength").ok_or_else(|| bad("no `byteLength`".into()))? as usize;
    let stride = field("byteStride").ok_or_else(|| bad("no `byteStride`".into()))? as usize;
    let count = field("count").ok_or_else(|| bad("no `count`".into()))? as usize;
    let mode = ext.get("mode").and_then(|v| v.as_str()).unwrap_or("");
    let filter = ext.get("filter").and_then(|v| v.as_str()).unwrap_or("NONE");
    let src = c
        .buffers
        .get(buffer)
        .and_then(|b| b.as_deref())
        .ok_or_else(|| bad(format!("buffer {buffer} does not exist or holds no data")))?;
    let src = offset
        .checked_add(length)
        .filter(|&e| e <= src.len())
        .map(|e| &src[offset..e])
        .ok_or_else(|| {
            bad(format!(
                "{offset} + {length} bytes run past buffer {buffer}"
            ))
        })?;
    let size = count
        .checked_mul(stride)
        .filter(|&s| (s as u64) <= limits.max_file_bytes)
        .ok_or_else(|| {
            bad(format!(
                "{count} elements of {stride} bytes exceed the limit of {} bytes; raise it with --max-file-mb if the asset is genuine",
                limits.max_file_bytes
            ))
        })?;
    let mut out = vec![0u8; size];
    let rc = match mode {
        "ATTRIBUTES" => {
            if stride == 0 || stride > 256 || !stride.is_multiple_of(4) {
                return Err(bad(format!(
                    "ATTRIBUTES with byteStride {stride} (must be 4..=256, a multiple of 4)"
                )));
            }
            // SAFETY: `out` holds count * stride bytes and `src` is a valid slice; the decoder
            // reads at most src.len() bytes and writes at most count * stride.
            unsafe {
                meshopt::ffi::meshopt_decodeVertexBuffer(
                    out.as_mut_ptr().cast(),
                    count,
                    stride,
                    src.as_ptr(),
                    src.len(),
                )
            }
        }
        "TRIANGLES" | "INDICES" => {
            if stride != 2 && stride != 4 {
                return Err(bad(format!(
                    "{mode} with byteStride {stride} (must be 2 or 4)"
                )));
            }
            if mode == "TRIANGLES" && !count.is_multiple_of(3) {
                return Err(bad(format!(
                    "TRIANGLES with count {count}, not a multiple of 3"
                )));
            }
            if filter != "NONE" {
                return Err(bad(format!(
                    "{mode} with filter {filter} (only ATTRIBUTES take filters)"
                )));
            }
            // SAFETY: as above; index size is 2 or 4 and the count a multiple of 3 for triangles.
            unsafe {
                if mode == "TRIANGLES" {
                    meshopt::ffi::meshopt_decodeIndexBuffer(
                        out.as_mut_ptr().cast(),
                        count,
                        stride,
                        src.as_ptr(),
                        src.len(),
                    )
                } else {
                    meshopt::ffi::meshopt_decodeIndexSequence(
                        out.as_mut_ptr().cast(),
                        count,
                        stride,
                        src.as_ptr(),
                        src.len(),
                    )
                }
            }
        }
        other => return Err(bad(format!("unknown mode `{other}`"))),
    };
    if rc != 0 {
        return Err(bad(format!(
            "the compressed data does not decode (meshopt error {rc}); the file is corrupt"
        )));
    }
    match filter {
        "NONE" => {}
        "OCTAHEDRAL" => {
            if stride != 4 && stride != 8 {
                return Err(bad(format!(
                    "OCTAHEDRAL filter with byteStride {stride} (must be 4 or 8)"
                )));
            }
            // SAFETY: `out` holds `count` elements of `stride` bytes.
            unsafe { meshopt::ffi::meshopt_decodeFilterOct(out.as_mut_ptr().cast(), count, stride) }
        }
        "QUATERNION" => {
            if stride != 8 {
                return Err(bad(format!(
                    "QUATERNION filter with byteStride {stride} (must be 8)"
                )));
            }
            // SAFETY: as above.
            unsafe {
                meshopt::ffi::meshopt_decodeFilterQuat(out.as_mut_ptr().cast(), count, stride)
            }
        }
        "EXPONENTIAL" => {
            if stride == 0 || !stride.is_multiple_of(4) {
                return Err(bad(format!(
                    "EXPONENTIAL filter with byteStride {stride} (must be a multiple of 4)"
                )));
            }
            // SAFETY: as above.
            unsafe { meshopt::ffi::meshopt_decodeFilterExp(out.as_mut_ptr().cast(), count, stride) }
        }
        other => return Err(bad(format!("unknown filter `{other}`"))),
    }
    Ok(Some(out))
}
