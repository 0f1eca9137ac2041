//! `.npy` arrays and `.npz` archives (numpy's `savez`/`savez_compressed`), read through `npyz`
//! and `zip`. Never unpickles: object arrays are refused.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::Path;

use npyz::{DType, NpyFile, Order, TypeChar};

use crate::error::{Result, ViewerError};

/// The values of one array, widened to the types the viewer uses.
#[derive(Debug, Clone, PartialEq)]
pub enum Values {
    /// Any float dtype (`f4`, `f8`), as `f32`.
    Float(Vec<f32>),
    /// Any integer dtype, as `i64`.
    Int(Vec<i64>),
    /// `bool`.
    Bool(Vec<bool>),
    /// Unicode (`U`) or byte (`S`) strings.
    Str(Vec<String>),
}

/// One array: its shape (C order) and values.
#[derive(Debug, Clone, PartialEq)]
pub struct Array {
    /// Shape; empty for a 0-d array.
    pub shape: Vec<usize>,
    /// Values in C order.
    pub values: Values,
}

impl Array {
    /// The values as floats (integers and bools convert exactly enough for the viewer).
    #[must_use]
    pub fn as_f32(&self) -> Option<Vec<f32>> {
        match &self.values {
            Values::Float(v) => Some(v.clone()),
            Values::Int(v) => Some(v.iter().map(|&x| x as f32).collect()),
            Values::Bool(v) => Some(v.iter().map(|&x| f32::from(u8::from(x))).collect()),
            Values::Str(_) => None,
        }
    }

    /// The values as a mask: bools as they are, numbers as "non-zero".
    #[must_use]
    pub fn as_mask(&self) -> Option<Vec<bool>> {
        match &self.values {
            Values::Bool(v) => Some(v.clone()),
            Values::Int(v) => Some(v.iter().map(|&x| x != 0).collect()),
            Values::Float(v) => Some(v.iter().map(|&x| x != 0.0).collect()),
            Values::Str(_) => None,
        }
    }

    /// A 0-d (or one-element) string array as a string.
    #[must_use]
    pub fn as_str(&self) -> Option<&str> {
        match &self.values {
            Values::Str(v) if v.len() == 1 => Some(&v[0]),
            _ => None,
        }
    }

    /// A 0-d (or one-element) numeric array as a number.
    #[must_use]
    pub fn as_scalar(&self) -> Option<f32> {
        let v = self.as_f32()?;
        (v.len() == 1).then(|| v[0])
    }

    /// Shape in words, numpy style: `(196, 22, 3)`.
    #[must_use]
    pub fn shape_text(&self) -> String {
        shape_text(&self.shape)
    }
}

/// `(a, b, c)` the way numpy prints shapes.
#[must_use]
pub fn shape_text(shape: &[usize]) -> String {
    match shape {
        [] => "()".to_string(),
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// Reads one `.npy` file.
///
/// # Errors
/// [`ViewerError::Io`] when the file cannot be read, [`ViewerError::Format`] when it is not a
/// readable npy array.
pub fn read_npy(path: &Path) -> Result<Array> {
    let file = File::open(path).map_err(|e| ViewerError::io(path, e))?;
    let len = file.metadata().map_err(|e| ViewerError::io(path, e))?.len();
    read_array(BufReader::new(file), len, path, "array")
}

/// Reads every array of an `.npz` archive, keyed by name (without `.npy`).
///
/// # Errors
/// [`ViewerError::Format`] when the archive or one of its members is unreadable.
pub fn read_npz(path: &Path) -> Result<BTreeMap<String, Array>> {
    let file = File::open(path).map_err(|e| ViewerError::io(path, e))?;
    let mut archive = zip::ZipArchive::new(BufReader::new(file)).map_err(|e| {
        ViewerError::format(path, format!("not a readable .npz (zip) archive: {e}"))
    })?;
    let mut out = BTreeMap::new();
    for i in 0..archive.len() {
        let mut member = archive
            .by_index(i)
            .map_err(|e| ViewerError::format(path, format!("member {i}: {e}")))?;
        if member.is_dir() {
            continue;
        }
        let name = member.name().to_string();
        let key = name.strip_suffix(".npy").unwrap_or(&name).to_string();
        let size = member.size();
        let mut reader: &mut dyn Read = &mut member;
        let array = read_array(&mut reader, size, path, &key)?;
        out.insert(key, array);
    }
    Ok(out)
}

/// Reads one array from `reader`, which holds at most `available` bytes (header included).
fn read_array<R: Read>(reader: R, available: u64, path: &Path, name: &str) -> Result<Array> {
    let bad = |msg: String| ViewerError::field(path, name, msg);
    let npy = NpyFile::new(reader).map_err(|e| bad(format!("not a readable .npy array: {e}")))?;
    if npy.order() == Order::Fortran {
        return Err(bad(
            "stored in Fortran order; save it with np.ascontiguousarray(...) first".to_string(),
        ));
    }
    let shape: Vec<usize> = npy
        .shape()
        .iter()
        .map(|&d| usize::try_from(d))
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| bad("shape does not fit in memory".to_string()))?;
    let type_str = match npy.dtype() {
        DType::Plain(t) => t,
        other => {
            return Err(bad(format!(
                "structured dtype {} is not supported; expected a plain numeric or string array",
                other.descr()
            )))
        }
    };
    let count = shape
        .iter()
        .try_fold(1u64, |acc, &d| acc.checked_mul(d as u64));
    let item = type_str.num_bytes().unwrap_or(0) as u64;
    // Refuse headers that claim more data than the file holds (no allocation from a lie).
    if count
        .and_then(|c| c.checked_mul(item))
        .is_none_or(|bytes| bytes > available)
    {
        return Err(bad(format!(
            "header claims {} of dtype {type_str}, more than the {available} bytes stored",
            shape_text(&shape)
        )));
    }
    let read_err = |e: std::io::Error| bad(format!("truncated or corrupt data: {e}"));
    let size = type_str.size_field();
    let values = match (type_str.type_char(), size) {
        (TypeChar::Float, 4) => Values::Float(npy.into_vec::<f32>().map_err(read_err)?),
        (TypeChar::Float, 8) => Values::Float(
            npy.into_vec::<f64>()
                .map_err(read_err)?
                .into_iter()
                .map(|x| x as f32)
                .collect(),
        ),
        (TypeChar::Bool, _) => Values::Bool(npy.into_vec::<bool>().map_err(read_err)?),
        (TypeChar::Int, 1) => Values::Int(widen(npy.into_vec::<i8>().map_err(read_err)?)),
        (TypeChar::Int, 2) => Values::Int(widen(npy.into_vec::<i16>().map_err(read_err)?)),
        (TypeChar::Int, 4) => Values::Int(widen(npy.into_vec::<i32>().map_err(read_err)?)),
        (TypeChar::Int, 8) => Values::Int(npy.into_vec::<i64>().map_err(read_err)?),
        (TypeChar::Uint, 1) => Values::Int(widen(npy.into_vec::<u8>().map_err(read_err)?)),
        (TypeChar::Uint, 2) => Values::Int(widen(npy.into_vec::<u16>().map_err(read_err)?)),
        (TypeChar::Uint, 4) => Values::Int(widen(npy.into_vec::<u32>().map_err(read_err)?)),
        (TypeChar::UnicodeStr | TypeChar::ByteStr, _) => {
            Values::Str(npy.into_vec::<String>().map_err(read_err)?)
        }
        (TypeChar::Object, _) => {
            return Err(bad(
                "is a pickled object array; the viewer never unpickles (save plain arrays)"
                    .to_string(),
            ))
        }
        _ => return Err(bad(format!("dtype {type_str} is not supported"))),
    };
    Ok(Array { shape, values })
}

fn widen<T: Into<i64>>(v: Vec<T>) -> Vec<i64> {
    v.into_iter().map(Into::into).collect()
}
