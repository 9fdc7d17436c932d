//! The safetensors format, written and read back with checks: what
//! checkpoints and replays are stored in (learners/src/checkpoint.rs holds
//! what goes into them). Writing is ours (a header with the data's CRC-32,
//! then the little-endian tensors, written atomically); reading parses the
//! header with the format's reference crate and checks the CRC here.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use safetensors::Dtype;
use serde_json::Value;

use crate::error::{LearnError, Result};

/// Borrowed tensor data to write.
pub enum Data<'a> {
    /// 32-bit floats.
    F32(&'a [f32]),
    /// 64-bit floats.
    F64(&'a [f64]),
    /// 64-bit unsigned integers (counters).
    U64(&'a [u64]),
}

/// Writes a safetensors file: 8-byte little-endian header length, a JSON
/// header (dtype, shape, byte offsets per tensor, and `__metadata__`), then
/// the raw little-endian data.
pub fn write_safetensors(
    path: &Path,
    tensors: &[(String, Vec<usize>, Data)],
    metadata: &BTreeMap<String, String>,
) -> Result<()> {
    let mut header = serde_json::Map::new();
    let mut metadata = metadata.clone();
    // A placeholder of the checksum's width, patched once the body is built
    // (one pass over contiguous bytes instead of one hash call per value).
    metadata.insert("data_crc32".into(), CRC_PLACEHOLDER.into());
    header.insert(
        "__metadata__".into(),
        serde_json::to_value(&metadata).unwrap_or(Value::Null),
    );
    let mut offset = 0usize;
    for (name, shape, data) in tensors {
        let (dtype, bytes) = match data {
            Data::F32(d) => ("F32", d.len() * 4),
            Data::F64(d) => ("F64", d.len() * 8),
            Data::U64(d) => ("U64", d.len() * 8),
        };
        header.insert(
            name.clone(),
            serde_json::json!({ "dtype": dtype, "shape": shape, "data_offsets": [offset, offset + bytes] }),
        );
        offset += bytes;
    }
    let mut head =
        serde_json::to_vec(&Value::Object(header)).map_err(|e| ck(path, e.to_string()))?;
    while head.len() % 8 != 0 {
        head.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + head.len() + offset);
    out.extend_from_slice(&(head.len() as u64).to_le_bytes());
    out.extend_from_slice(&head);
    for (_, _, data) in tensors {
        match data {
            Data::F32(d) => d
                .iter()
                .for_each(|v| out.extend_from_slice(&v.to_le_bytes())),
            Data::F64(d) => d
                .iter()
                .for_each(|v| out.extend_from_slice(&v.to_le_bytes())),
            Data::U64(d) => d
                .iter()
                .for_each(|v| out.extend_from_slice(&v.to_le_bytes())),
        }
    }
    let body = 8 + head.len();
    let crc = format!("{:08x}", crc32fast::hash(&out[body..]));
    let slot = format!("\"data_crc32\":\"{CRC_PLACEHOLDER}\"");
    let at = out[..body]
        .windows(slot.len())
        .position(|w| w == slot.as_bytes())
        .ok_or_else(|| ck(path, "checksum placeholder missing from the header"))?
        + slot.len()
        - 1
        - CRC_PLACEHOLDER.len();
    out[at..at + crc.len()].copy_from_slice(crc.as_bytes());
    env_core::files::write_atomically(path, &out)?;
    Ok(())
}

/// Stands for `data_crc32` in the header until the body's checksum is known:
/// as wide as the checksum (8 hex digits), so patching moves nothing.
const CRC_PLACEHOLDER: &str = "________";

/// A [`LearnError::Checkpoint`] for `path`.
pub(crate) fn ck(path: &Path, message: impl Into<String>) -> LearnError {
    LearnError::Checkpoint {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// A safetensors file read back and checked: the header (lengths, JSON,
/// dtypes, shapes, offsets that tile the data) by the `safetensors` crate,
/// the data's CRC-32 here. Tensors are views into the one buffer read.
pub struct SafeTensors {
    pub(crate) path: PathBuf,
    /// The `__metadata__` strings.
    pub metadata: BTreeMap<String, String>,
    header: safetensors::tensor::Metadata,
    bytes: Vec<u8>,
    data_start: usize,
}

impl SafeTensors {
    /// Reads and validates `path`.
    pub fn read(path: &Path) -> Result<Self> {
        let limit = env_core::memory::allocation_limit();
        let bytes =
            env_core::files::read_limited(path, limit).map_err(|source| LearnError::Io {
                action: "could not read checkpoint",
                path: path.to_path_buf(),
                source,
            })?;
        let (n, header) = safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| {
            let said = bytes
                .get(..8)
                .map(|b| u64::from_le_bytes(b.try_into().unwrap_or([0; 8])).to_string())
                .unwrap_or_else(|| "nothing".into());
            ck(
                path,
                format!(
                    "not a valid safetensors file ({e}; its header length field says {said} bytes, the file has {}): truncated or corrupted",
                    bytes.len()
                ),
            )
        })?;
        let data_start = 8 + n;
        let metadata: BTreeMap<String, String> = header
            .metadata()
            .as_ref()
            .map(|m| m.iter().map(|(k, v)| (k.clone(), v.clone())).collect())
            .unwrap_or_default();
        if let Some(want) = metadata.get("data_crc32") {
            // The crate checked that the tensors tile the data: it is the body.
            let got = format!("{:08x}", crc32fast::hash(&bytes[data_start..]));
            if &got != want {
                return Err(ck(
                    path,
                    format!("tensor data checksum is {got}, the file says {want}: the file is corrupted (a flipped byte or a partial copy)"),
                ));
            }
        }
        Ok(Self {
            path: path.to_path_buf(),
            metadata,
            header,
            bytes,
            data_start,
        })
    }

    /// A metadata value, or an error naming the missing key.
    pub fn meta(&self, key: &str) -> Result<&str> {
        self.metadata
            .get(key)
            .map(String::as_str)
            .ok_or_else(|| ck(&self.path, format!("metadata `{key}` is missing")))
    }

    /// A metadata value parsed as `T`.
    pub fn meta_parse<T: std::str::FromStr>(&self, key: &str) -> Result<T> {
        let v = self.meta(key)?;
        v.parse().map_err(|_| {
            ck(
                &self.path,
                format!("metadata `{key}` = `{v}` is not a valid value"),
            )
        })
    }

    /// The dtype of tensor `name`, if it is there.
    pub(crate) fn dtype(&self, name: &str) -> Option<Dtype> {
        self.header.info(name).map(|info| info.dtype)
    }

    fn raw(&self, name: &str, dtype: Dtype, len: usize) -> Result<&[u8]> {
        let info = self
            .header
            .info(name)
            .ok_or_else(|| ck(&self.path, format!("tensor `{name}` is missing")))?;
        let count: usize = info.shape.iter().product();
        if info.dtype != dtype || count != len {
            return Err(ck(
                &self.path,
                format!(
                    "tensor `{name}` is {} {:?}; expected {dtype} with {len} values",
                    info.dtype, info.shape
                ),
            ));
        }
        // The crate checked that the offsets tile the data; `get` keeps a
        // file that fooled it an error rather than a panic.
        let (s, e) = info.data_offsets;
        self.bytes
            .get(self.data_start + s..self.data_start + e)
            .ok_or_else(|| {
                ck(
                    &self.path,
                    format!("tensor `{name}`: offsets [{s}, {e}) lie outside the file"),
                )
            })
    }

    /// How many values tensor `name` holds, if it is there.
    pub(crate) fn count(&self, name: &str) -> Option<usize> {
        self.header
            .info(name)
            .map(|info| info.shape.iter().product())
    }

    /// Tensor `name` as f32 values, which must number `len`.
    pub fn f32s(&self, name: &str, len: usize) -> Result<Vec<f32>> {
        let b = self.raw(name, Dtype::F32, len)?;
        Ok(b.chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect())
    }

    /// Tensor `name` as f64 values, which must number `len`.
    pub fn f64s(&self, name: &str, len: usize) -> Result<Vec<f64>> {
        let b = self.raw(name, Dtype::F64, len)?;
        Ok(b.chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
            .collect())
    }

    /// Tensor `name` as u64 values, which must number `len`.
    pub fn u64s(&self, name: &str, len: usize) -> Result<Vec<u64>> {
        let b = self.raw(name, Dtype::U64, len)?;
        Ok(b.chunks_exact(8)
            .map(|c| u64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
            .collect())
    }
}
