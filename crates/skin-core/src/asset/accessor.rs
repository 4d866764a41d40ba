//! glTF accessors as numbers: every component type the core specification and
//! KHR_mesh_quantization allow (float, signed and unsigned bytes and shorts, normalised or not,
//! unsigned ints), interleaved views (`byteStride`), sparse substitution, and buffer views
//! compressed with EXT_meshopt_compression (decoded once, with their filters applied).
//!
//! Every offset, stride and count is checked against the bytes actually present before any
//! element is read; an accessor that would read past its view is an error naming it.

use super::container::Container;
use crate::limits::Limits;
use crate::SkinError;
use gltf::json;
use gltf::json::accessor::{ComponentType, Type};
use gltf::json::validation::Checked;

/// The bytes of every buffer view, decompressed where EXT_meshopt_compression says so.
pub struct Views<'a> {
    pub container: &'a Container,
    decoded: Vec<Option<Vec<u8>>>,
    limits: Limits,
}

fn comp_size(c: ComponentType) -> usize {
    match c {
        ComponentType::I8 | ComponentType::U8 => 1,
        ComponentType::I16 | ComponentType::U16 => 2,
        ComponentType::U32 | ComponentType::F32 => 4,
    }
}

fn type_dims(t: Type) -> (usize, usize) {
    // (columns, rows): a vector is one column.
    match t {
        Type::Scalar => (1, 1),
        Type::Vec2 => (1, 2),
        Type::Vec3 => (1, 3),
        Type::Vec4 => (1, 4),
        Type::Mat2 => (2, 2),
        Type::Mat3 => (3, 3),
        Type::Mat4 => (4, 4),
    }
}

/// One component at `b` as f32, with glTF's normalisation rules (signed: max(c / max, -1)).
#[inline]
fn component(b: &[u8], c: ComponentType, normalized: bool) -> f32 {
    match c {
        ComponentType::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
        ComponentType::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32,
        ComponentType::I8 => {
            let v = b[0] as i8 as f32;
            if normalized {
                (v / 127.0).max(-1.0)
            } else {
                v
            }
        }
        ComponentType::U8 => {
            let v = b[0] as f32;
            if normalized {
                v / 255.0
            } else {
                v
            }
        }
        ComponentType::I16 => {
            let v = i16::from_le_bytes([b[0], b[1]]) as f32;
            if normalized {
                (v / 32767.0).max(-1.0)
            } else {
                v
            }
        }
        ComponentType::U16 => {
            let v = u16::from_le_bytes([b[0], b[1]]) as f32;
            if normalized {
                v / 65535.0
            } else {
                v
            }
        }
    }
}

#[inline]
fn component_u32(b: &[u8], c: ComponentType) -> u32 {
    match c {
        ComponentType::U8 | ComponentType::I8 => b[0] as u32,
        ComponentType::U16 | ComponentType::I16 => u16::from_le_bytes([b[0], b[1]]) as u32,
        ComponentType::U32 | ComponentType::F32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]),
    }
}

/// An accessor read as floats: `count` elements of `width` components each, row by row.
#[derive(Debug, Clone, PartialEq)]
pub struct Floats {
    pub data: Vec<f32>,
    pub width: usize,
    pub count: usize,
    pub component: ComponentType,
    pub normalized: bool,
}

/// Where an accessor's elements are, after every check.
struct Layout {
    component: ComponentType,
    normalized: bool,
    count: usize,
    width: usize,
    cols: usize,
    rows: usize,
    /// Bytes between consecutive columns of a matrix (rows padded to 4 bytes).
    col_stride: usize,
    stride: usize,
    offset: usize,
    view: Option<usize>,
}

impl<'a> Views<'a> {
    /// Decode every compressed view of `container` once.
    pub fn new(container: &'a Container, limits: &Limits) -> Result<Views<'a>, SkinError> {
        let mut decoded = Vec::with_capacity(container.root.buffer_views.len());
        for (i, v) in container.root.buffer_views.iter().enumerate() {
            decoded.push(super::meshopt::decode_view(container, i, v, limits)?);
        }
        Ok(Views {
            container,
            decoded,
            limits: *limits,
        })
    }

    /// The bytes of view `i` and its byte stride.
    pub fn view(&self, i: usize, what: &str) -> Result<(&[u8], Option<usize>), SkinError> {
        let c = self.container;
        let v = c
            .root
            .buffer_views
            .get(i)
            .ok_or_else(|| c.err(format!("{what}: buffer view {i} does not exist")))?;
        let stride = v.byte_stride.map(|s| s.0);
        if let Some(d) = &self.decoded[i] {
            return Ok((d, stride));
        }
        let b = v.buffer.value();
        let data = c
            .buffers
            .get(b)
            .ok_or_else(|| c.err(format!("{what}: buffer view {i} names buffer {b}, which does not exist")))?
            .as_deref()
            .ok_or_else(|| {
                c.err(format!(
                    "{what}: buffer view {i} reads buffer {b}, which holds no data (a meshopt fallback buffer)"
                ))
            })?;
        let start = v.byte_offset.map_or(0, |o| o.0) as usize;
        let end = start.checked_add(v.byte_length.0 as usize);
        match end.filter(|&e| e <= data.len()) {
            Some(end) => Ok((&data[start..end], stride)),
            None => Err(c.err(format!(
                "{what}: buffer view {i} ({start} + {} bytes) runs past buffer {b} ({} bytes)",
                v.byte_length.0,
                data.len()
            ))),
        }
    }

    fn accessor(&self, index: usize, what: &str) -> Result<&json::Accessor, SkinError> {
        self.container.root.accessors.get(index).ok_or_else(|| {
            self.container
                .err(format!("{what}: accessor {index} does not exist"))
        })
    }

    fn layout(&self, index: usize, what: &str) -> Result<Layout, SkinError> {
        let c = self.container;
        let a = self.accessor(index, what)?;
        let what = format!("{what} (accessor {index})");
        let component = match a.component_type {
            Checked::Valid(t) => t.0,
            Checked::Invalid => return Err(c.err(format!("{what}: unknown componentType"))),
        };
        let ty = match a.type_ {
            Checked::Valid(t) => t,
            Checked::Invalid => return Err(c.err(format!("{what}: unknown type"))),
        };
        let count = a.count.0;
        if count > self.limits.max_accessor_elements {
            return Err(c.err(format!(
                "{what}: {count} elements, more than the limit of {}; raise it with --max-vertices if the asset is genuine",
                self.limits.max_accessor_elements
            )));
        }
        let count = count as usize;
        let (cols, rows) = type_dims(ty);
        let cs = comp_size(component);
        let col_stride = if cols > 1 {
            (rows * cs).div_ceil(4) * 4
        } else {
            rows * cs
        };
        let elem = cols * col_stride;
        let view = a.buffer_view.map(|v| v.value());
        let offset = a.byte_offset.map_or(0, |o| o.0) as usize;
        let mut stride = elem;
        if let Some(v) = view {
            let (bytes, vs) = self.view(v, &what)?;
            if let Some(s) = vs {
                if s < elem {
                    return Err(c.err(format!(
                        "{what}: byteStride {s} is smaller than an element ({elem} bytes)"
                    )));
                }
                stride = s;
            }
            let need = if count == 0 {
                0
            } else {
                offset
                    .checked_add(stride.saturating_mul(count - 1))
                    .and_then(|x| x.checked_add(elem))
                    .unwrap_or(usize::MAX)
            };
            if need > bytes.len() {
                return Err(c.err(format!(
                    "{what}: {count} elements of {elem} bytes (stride {stride}, offset {offset}) need {need} bytes, the view has {}",
                    bytes.len()
                )));
            }
        }
        Ok(Layout {
            component,
            normalized: a.normalized,
            count,
            width: cols * rows,
            cols,
            rows,
            col_stride,
            stride,
            offset,
            view,
        })
    }

    /// Read accessor `index` as floats. `what` names the item in errors; `widths` lists the
    /// element widths the item accepts (3 for a position, 16 for a matrix...).
    pub fn floats(&self, index: usize, what: &str, widths: &[usize]) -> Result<Floats, SkinError> {
        let l = self.layout(index, what)?;
        let c = self.container;
        if !widths.contains(&l.width) {
            return Err(c.err(format!(
                "{what} (accessor {index}): elements of {} components, expected {widths:?}",
                l.width
            )));
        }
        let cs = comp_size(l.component);
        let mut data = vec![0.0f32; l.count * l.width];
        if let Some(v) = l.view {
            let (bytes, _) = self.view(v, what)?;
            for (e, out) in data.chunks_exact_mut(l.width).enumerate() {
                let base = l.offset + e * l.stride;
                for col in 0..l.cols {
                    for row in 0..l.rows {
                        let o = base + col * l.col_stride + row * cs;
                        out[col * l.rows + row] =
                            component(&bytes[o..o + cs], l.component, l.normalized);
                    }
                }
            }
        }
        self.apply_sparse(index, what, &l, |i, b| {
            for k in 0..l.width {
                data[i * l.width + k] =
                    component(&b[k * cs..(k + 1) * cs], l.component, l.normalized);
            }
        })?;
        Ok(Floats {
            data,
            width: l.width,
            count: l.count,
            component: l.component,
            normalized: l.normalized,
        })
    }

    /// Read accessor `index` as unsigned integers (indices, joint numbers): unsigned component
    /// types only, never normalised.
    pub fn uints(
        &self,
        index: usize,
        what: &str,
        widths: &[usize],
    ) -> Result<(Vec<u32>, usize), SkinError> {
        let l = self.layout(index, what)?;
        let c = self.container;
        if !matches!(
            l.component,
            ComponentType::U8 | ComponentType::U16 | ComponentType::U32
        ) || l.normalized
        {
            return Err(c.err(format!(
                "{what} (accessor {index}): component type {:?} where unsigned integers are required",
                l.component
            )));
        }
        if !widths.contains(&l.width) {
            return Err(c.err(format!(
                "{what} (accessor {index}): elements of {} components, expected {widths:?}",
                l.width
            )));
        }
        let cs = comp_size(l.component);
        let mut data = vec![0u32; l.count * l.width];
        if let Some(v) = l.view {
            let (bytes, _) = self.view(v, what)?;
            for (e, out) in data.chunks_exact_mut(l.width).enumerate() {
                let base = l.offset + e * l.stride;
                for (k, o) in out.iter_mut().enumerate() {
                    let at = base + k * cs;
                    *o = component_u32(&bytes[at..at + cs], l.component);
                }
            }
        }
        self.apply_sparse(index, what, &l, |i, b| {
            for k in 0..l.width {
                data[i * l.width + k] = component_u32(&b[k * cs..(k + 1) * cs], l.component);
            }
        })?;
        Ok((data, l.width))
    }

    /// Call `set(element, bytes)` for every sparse substitution of accessor `index`.
    fn apply_sparse(
        &self,
        index: usize,
        what: &str,
        l: &Layout,
        mut set: impl FnMut(usize, &[u8]),
    ) -> Result<(), SkinError> {
        let c = self.container;
        let a = self.accessor(index, what)?;
        let Some(sp) = &a.sparse else { return Ok(()) };
        let what = format!("{what} (accessor {index}, sparse)");
        let n = sp.count.0 as usize;
        if n > l.count {
            return Err(c.err(format!(
                "{what}: {n} substitutions for {} elements",
                l.count
            )));
        }
        let ic = match sp.indices.component_type {
            Checked::Valid(t) => t.0,
            Checked::Invalid => return Err(c.err(format!("{what}: unknown index componentType"))),
        };
        let (ib, _) = self.view(sp.indices.buffer_view.value(), &what)?;
        let io = sp.indices.byte_offset.0 as usize;
        let ics = comp_size(ic);
        let (vb, _) = self.view(sp.values.buffer_view.value(), &what)?;
        let vo = sp.values.byte_offset.0 as usize;
        let elem = l.width * comp_size(l.component);
        if io.saturating_add(n.saturating_mul(ics)) > ib.len()
            || vo.saturating_add(n.saturating_mul(elem)) > vb.len()
        {
            return Err(c.err(format!("{what}: indices or values run past their views")));
        }
        for k in 0..n {
            let at = io + k * ics;
            let i = component_u32(&ib[at..at + ics], ic) as usize;
            if i >= l.count {
                return Err(c.err(format!(
                    "{what}: substitution {k} names element {i} of {}",
                    l.count
                )));
            }
            set(i, &vb[vo + k * elem..vo + (k + 1) * elem]);
        }
        Ok(())
    }
}
